"""Damaged and hostile MCAP input: decompression bombs, impossible time stamps, terminal escapes
in file text, and random damage (attlog.io.mcap; docs/mcap.md, "What each kind of damage
does").

Files are written with the mcap package's Writer, then taken apart into top-level records and
put together again around the damage (with a fresh data-section CRC, no summary), so that the
damage is the only thing wrong with them.
"""
from __future__ import annotations

import io
import json
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import lz4.frame
import numpy as np
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk, DataEnd, Footer
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from attlog.errors import LogFormatError
from attlog.io.mcap import ros_cdr
from attlog.io.mcap.decoders import JSON_SCHEMAS
from attlog.io.mcap.info import mcap_info
from attlog.io.mcap.reader import read_mcap_log
from attlog.io.mcap.records import MCAP_MAGIC
from attlog.io.text import printable

T0 = 1_700_000_000_000_000_000
DT = 10_000_000
GIB = 1 << 30
MIB = 1 << 20


# --------------------------------------------------------------------------------------------
# Building files
# --------------------------------------------------------------------------------------------


_AUTO = object()


def _imu_json(i: int, sec: object = _AUTO) -> dict:
    t = T0 + i * DT
    return {"header": {"stamp": {"sec": t // 10**9 if sec is _AUTO else sec, "nanosec": t % 10**9}, "frame_id": "imu"},
            "angular_velocity": {"x": 0.01 * i, "y": -0.02 * i, "z": 0.5},
            "linear_acceleration": {"x": 0.1, "y": 0.0, "z": 9.81 + 0.001 * i}}


def json_mcap(n: int = 40, *, msg=_imu_json, topics=("/imu",), schema: str = "sensor_msgs/msg/Imu",
              compression: CompressionType = CompressionType.NONE, chunk_size: int = 2048, log_time=None,
              extra=None, **writer_kw) -> bytes:
    """A JSON-encoded Imu MCAP (mcap's Writer), every message `msg(i)` on every topic; `extra(writer)` adds more."""
    fh = io.BytesIO()
    w = McapWriter(fh, chunk_size=chunk_size, compression=compression, **writer_kw)
    w.start()
    if extra is not None:
        extra(w)
    sid = w.register_schema(schema, "jsonschema", json.dumps(JSON_SCHEMAS["sensor_msgs/msg/Imu"]).encode())
    chans = [w.register_channel(t, "json", sid) for t in topics]
    for i in range(n):
        t = T0 + i * DT if log_time is None else log_time(i)
        for c in chans:
            w.add_message(c, t, json.dumps(msg(i)).encode(), t, i)
    w.finish()
    return fh.getvalue()


def cdr_mcap(n: int = 40, *, sec=None, nanosec=None, log_time=None, compression=CompressionType.NONE,
             chunk_size: int = 4096, const: bool = False) -> bytes:
    """A ROS 2 CDR Imu MCAP with the payloads of ros_cdr.encode_batch; `sec` / `nanosec` override the stamps."""
    ns = T0 + np.arange(n, dtype=np.int64) * DT
    s = ns // 10**9 if sec is None else sec
    nsec = ns % 10**9 if nanosec is None else nanosec
    cov = np.zeros((n, 9))
    rows = ros_cdr.encode_batch("imu", s, nsec, "imu", {
        "orientation": np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), "orientation_covariance": cov,
        "angular_velocity": np.outer(np.ones(n) if const else np.arange(n), [0.01, 0.02, 0.03]),
        "linear_acceleration": np.ones((n, 3))})
    fh = io.BytesIO()
    w = McapWriter(fh, chunk_size=chunk_size, compression=compression)
    w.start(profile="ros2")
    c = w.register_channel("/imu", "cdr", w.register_schema(ros_cdr.IMU_SCHEMA, "ros2msg", ros_cdr.IMU_MSGDEF.encode()))
    for i in range(n):
        t = int(ns[i]) if log_time is None else log_time(i)
        w.add_message(c, t, rows[i].tobytes(), t, i)
    w.finish()
    return fh.getvalue()


def records(data: bytes) -> list[tuple[int, bytes]]:
    """The top-level records of an MCAP file as (opcode, record bytes), magic bytes left out."""
    out, pos = [], 8
    while pos + 9 <= len(data) - 8:
        op, length = struct.unpack_from("<BQ", data, pos)
        out.append((op, data[pos:pos + 9 + length]))
        pos += 9 + length
    return out


def assemble(recs: list[tuple[int, bytes]]) -> bytes:
    """Magic, the data-section records of `recs` (up to DataEnd), DataEnd with the right CRC, a footer without summary, magic."""
    data = MCAP_MAGIC
    for op, rec in recs:
        if op == 0x0F:
            break
        data += rec
    b = RecordBuilder()
    DataEnd(zlib.crc32(data)).write(b)
    Footer(0, 0, 0).write(b)
    return data + b.end() + MCAP_MAGIC


def chunk(compression: str, payload: bytes, size: int, crc: int = 0) -> bytes:
    """A Chunk record holding `payload` and declaring `size` bytes uncompressed."""
    b = RecordBuilder()
    Chunk(compression, payload, T0, T0, crc, size).write(b)
    return b.end()


def with_chunk(blob: bytes, base: bytes | None = None, replace: bool = False) -> bytes:
    """`base` (default json_mcap()) with the chunk record `blob` before its second chunk, or instead of every chunk."""
    recs = records(base if base is not None else json_mcap())
    at = [i for i, (op, _) in enumerate(recs) if op == 6]
    if replace:
        recs = [r for r in recs if r[0] not in (6, 7)]
        recs.insert(at[0], (6, blob))
    else:
        recs.insert(at[1], (6, blob))
    return assemble(recs)


def zstd_of(pattern: bytes, n: int, content_size: bool = True) -> bytes:
    """zstd of `pattern` repeated to n bytes, compressed in 1 MiB steps (never all in memory)."""
    step = pattern * (MIB // len(pattern))
    obj = zstandard.ZstdCompressor(write_content_size=content_size).compressobj(size=n if content_size else -1)
    out = [obj.compress(step) for _ in range(n // len(step))]
    return b"".join(out) + obj.compress(step[:n % len(step)]) + obj.flush()


def lz4_of(pattern: bytes, n: int) -> bytes:
    """lz4 frame of `pattern` repeated to n bytes."""
    step = pattern * (MIB // len(pattern))
    comp = lz4.frame.LZ4FrameCompressor()
    out = [comp.begin(source_size=n)] + [comp.compress(step) for _ in range(n // len(step))]
    return b"".join(out) + comp.compress(step[:n % len(step)]) + comp.flush()


def _times(k: np.ndarray | range) -> np.ndarray:
    return np.asarray(k, dtype=np.int64) * DT / 1e9


# --------------------------------------------------------------------------------------------
# Decompression bombs
# --------------------------------------------------------------------------------------------

_READ_ALL = r"""
import json, resource, sys
from attlog.errors import LogFormatError
from attlog.io.mcap.reader import read_mcap_log
out = {}
for path in sys.argv[1:]:
    try:
        log = read_mcap_log(path)
        out[path] = {"imu": len(log.imu), "skipped": log.report.skipped, "findings": log.meta.extra["findings"]}
    except LogFormatError as exc:
        out[path] = {"error": str(exc)}
out["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""

_UNKNOWN_RECORD = b"\x80" + bytes(8)  # an empty record of a private opcode, 9 bytes


@pytest.fixture(scope="module")
def bombs() -> dict[str, tuple[bytes, str, str]]:
    """name → (chunk record, the one reason it is counted under, words in its finding)."""
    zeros = bytes(1)
    limit, corrupt = "chunk beyond the expansion limit", "corrupt chunk"
    zstd_gib, lz4_gib = zstd_of(zeros, GIB), lz4_of(zeros, GIB)  # 33 kB and 4.4 MB
    return {
        "zstd declares 1 GiB": (chunk("zstd", zstd_gib, GIB), limit, "256 MiB limit"),
        "lz4 declares 1 GiB": (chunk("lz4", lz4_gib, GIB), limit, "256 MiB limit"),
        "zstd frame of 1 GiB, chunk says 1 MiB": (chunk("zstd", zstd_gib, MIB), corrupt, "zstd frame declares"),
        "zstd 1 GiB without size, chunk says 1 MiB": (chunk("zstd", zstd_of(zeros, GIB, False), MIB), corrupt,
                                                      "more than the 1048576 bytes"),
        "lz4 of 1 GiB, chunk says 1 MiB": (chunk("lz4", lz4_gib, MIB), corrupt, "more than the 1048576 bytes"),
        "zstd 200 MiB at 30000:1": (chunk("zstd", zstd_of(zeros, 200 * MIB), 200 * MIB), limit, "times its"),
        "lz4 64 MiB of zeros": (chunk("lz4", lz4_of(zeros, 64 * MIB), 64 * MIB), corrupt, "opcode 0x00"),
        "lz4 16 MiB of empty records": (chunk("lz4", lz4_of(_UNKNOWN_RECORD, 16 * MIB), 16 * MIB), limit, "records"),
    }


def test_decompression_bombs_are_skipped_and_counted_in_bounded_memory(tmp_path, bombs):
    paths = {}
    for i, (name, (blob, _, _)) in enumerate(bombs.items()):
        paths[name] = tmp_path / f"bomb{i}.mcap"
        paths[name].write_bytes(with_chunk(blob))
        assert paths[name].stat().st_size < 5 * MIB
    run = subprocess.run([sys.executable, "-c", _READ_ALL, *map(str, paths.values())], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    for name, (_, reason, words) in bombs.items():
        r = out[str(paths[name])]
        assert r["imu"] == 40 - r["skipped"].get("unknown channel", 0), (name, r)
        assert r["skipped"] == {reason: 1}, (name, r)
        assert len(r["findings"]) == 1 and words in r["findings"][0], (name, r)
    assert out["peak_mb"] < 1000, out["peak_mb"]


def test_nothing_left_but_a_bomb_is_one_line_error(tmp_path, bombs):
    p = tmp_path / "only.mcap"
    p.write_bytes(with_chunk(bombs["zstd declares 1 GiB"][0], replace=True))
    with pytest.raises(LogFormatError) as err:
        read_mcap_log(str(p))
    msg = str(err.value)
    assert "\n" not in msg and "no IMU channel found" in msg and "256 MiB limit" in msg
    info = mcap_info(str(p))
    assert info["chunk_crc"] == {"too large": 1} and info["corrupt_chunks"][0]["reason"].startswith("declares 1073741824")


def test_legit_chunks_are_not_refused(tmp_path):
    # a 22 MB zstd chunk of constant CDR Imu messages (~30:1) is above the ratio floor and well below the ratio limit
    n = 60_000
    p = tmp_path / "const.mcap"
    p.write_bytes(cdr_mcap(n, compression=CompressionType.ZSTD, chunk_size=32 * MIB, const=True))
    log = read_mcap_log(str(p))
    assert len(log.imu) == n and not log.report.skipped
    assert mcap_info(str(p))["chunks"] == 1
    # a black 10 MiB camera frame beside the IMU messages: 4000:1 in a chunk below the 16 MiB floor

    def frame(w):
        sid = w.register_schema("sensor_msgs/msg/Image", "jsonschema", b"{}")
        w.add_message(w.register_channel("/camera", "json", sid), T0, bytes(10 * MIB), T0, 0)

    p.write_bytes(json_mcap(40, compression=CompressionType.ZSTD, chunk_size=32 * MIB, extra=frame))
    log = read_mcap_log(str(p))
    assert len(log.imu) == 40 and not log.report.skipped


def test_records_too_large_to_load_are_stepped_over(tmp_path, monkeypatch):
    from attlog.io.mcap import records as mcap_records

    monkeypatch.setattr(mcap_records, "MAX_RECORD_BYTES", 20_000)

    def attachment(w):
        w.add_attachment(T0, T0, "video.bin", "application/octet-stream", bytes(50_000))

    p = tmp_path / "att.mcap"
    p.write_bytes(json_mcap(200, chunk_size=4096, extra=attachment))
    log = read_mcap_log(str(p))
    assert len(log.imu) == 200 and not log.report.skipped
    info = mcap_info(str(p))
    assert info["attachments"] == 1 and info["data_section_crc"] == "not checked" and info["complete"]
    assert info["findings"][0].startswith("Attachment record of 500") and "larger than 20000" in info["findings"][0]
    # uncompressed chunks of ~30 kB are each beyond the 20 kB limit: skipped, counted, the rest read
    recs = records(json_mcap(400, chunk_size=4096))
    big = records(json_mcap(400, chunk_size=30_000))
    first = next(r for op, r in big if op == 6)
    at = [i for i, (op, _) in enumerate(recs) if op == 6]
    p.write_bytes(assemble(recs[:at[0]] + [(6, first)] + recs[at[0]:]))
    log = read_mcap_log(str(p))
    assert log.report.skipped == {"chunk beyond the expansion limit": 1} and len(log.imu) == 400


# --------------------------------------------------------------------------------------------
# Time stamps beyond int64, negative, or with nanosec ≥ 1e9
# --------------------------------------------------------------------------------------------


def _read(tmp_path: Path, data: bytes, **kw):
    p = tmp_path / "t.mcap"
    p.write_bytes(data)
    return read_mcap_log(str(p), **kw)


@pytest.mark.parametrize("sec", [2**63, 2**40 * 10**9, -1, -2**62, None, "x", 1e300])
def test_json_stamp_out_of_range_is_skipped_and_counted(tmp_path, sec):
    log = _read(tmp_path, json_mcap(msg=lambda i: _imu_json(i, sec=sec) if i == 5 else _imu_json(i)))
    assert log.report.skipped == {"invalid time stamp": 1}
    assert np.array_equal(log.imu.t, _times([k for k in range(40) if k != 5]))
    assert log.report.rows == 40


def test_every_stamp_invalid_is_one_line_error(tmp_path):
    with pytest.raises(LogFormatError, match=r"^\S+: 0 IMU samples on /imu \(invalid time stamp: 40\); at least 2"):
        _read(tmp_path, json_mcap(msg=lambda i: _imu_json(i, sec=2**63)))


@pytest.mark.parametrize("fast", [True, False])
def test_cdr_stamp_with_a_flipped_high_bit(tmp_path, monkeypatch, fast):
    if not fast:
        monkeypatch.setattr(ros_cdr, "fast_layout", lambda *a: None)
    ns = T0 + np.arange(40, dtype=np.int64) * DT
    sec, nsec = ns // 10**9, ns % 10**9
    sec[5] -= 2**31  # int32 sec high bit set: 1901, before any ROS 2 time
    nsec[9] |= 1 << 31  # nanosec ≥ 1e9
    log = _read(tmp_path, cdr_mcap(sec=sec, nanosec=nsec))
    assert log.report.skipped == {"invalid time stamp": 2}
    assert np.array_equal(log.imu.t, _times([k for k in range(40) if k not in (5, 9)]))
    assert log.meta.t0_utc_ns == T0
    path = "fast CDR path" if fast else "generic decoder"
    assert log.report.counts[f"imu messages ({path})"] == 40


def test_protobuf_seconds_with_a_flipped_high_bit(tmp_path):
    from mcap_protobuf.writer import Writer as ProtoWriter
    from test_mcap import _proto_classes

    imu, _ = _proto_classes()
    p = tmp_path / "p.mcap"
    with open(p, "wb") as fh, ProtoWriter(fh) as w:
        for i in range(40):
            m = imu()
            ns = T0 + i * DT
            m.timestamp.seconds, m.timestamp.nanos = divmod(ns, 10**9)
            if i == 7:
                m.timestamp.seconds -= 2**63
            m.angular_velocity.x = 0.01 * i
            m.linear_acceleration.z = 9.81
            w.write_message("/imu", m, log_time=ns, publish_time=ns, sequence=i)
    log = read_mcap_log(str(p))
    assert log.report.skipped == {"invalid time stamp": 1}
    assert np.array_equal(log.imu.t, _times([k for k in range(40) if k != 7]))


@pytest.mark.parametrize("chunked", [True, False])
def test_log_time_beyond_int64(tmp_path, chunked):
    def log_time(i):
        return (T0 + i * DT) | (1 << 63) if i == 3 else T0 + i * DT

    data = cdr_mcap(log_time=log_time) if chunked else json_mcap(log_time=log_time, use_chunking=False)
    assert _read(tmp_path, data).report.skipped == {}  # header stamps are fine
    log = _read(tmp_path, data, time="log")
    assert log.report.skipped == {"invalid time stamp": 1}
    assert np.array_equal(log.imu.t, _times([k for k in range(40) if k != 3]))
    info = mcap_info(str(tmp_path / "t.mcap"))
    assert info["duration_s"] == pytest.approx(0.39) and "1 messages with a log time beyond 2**63" in info["findings"][0]


def test_damaged_attlog_time_base_falls_back_to_the_stamps(tmp_path):
    def meta(w):
        w.add_metadata("attlog", {"t_first_s": "1e400", "t0_utc_ns": "9" * 30})

    fh = io.BytesIO()
    w = McapWriter(fh)
    w.start()
    meta(w)
    sid = w.register_schema("sensor_msgs/msg/Imu", "jsonschema", b"{}")
    c = w.register_channel("/imu", "json", sid)
    for i in range(5):
        w.add_message(c, T0 + i * DT, json.dumps(_imu_json(i)).encode(), T0 + i * DT, i)
    w.finish()
    log = _read(tmp_path, fh.getvalue())
    assert log.meta.t0_utc_ns == T0 and log.meta.extra["t_first_s"] == T0 / 1e9


# --------------------------------------------------------------------------------------------
# File text in messages is escaped
# --------------------------------------------------------------------------------------------

_EVIL = "\x1b[2J\x1b]0;owned\x07/imu\u202e"


def test_printable_escapes_control_characters():
    assert printable("/imu/data") == "/imu/data"
    assert printable("ünïcödé 日本") == "ünïcödé 日本"
    assert printable(_EVIL) == "\\x1b[2J\\x1b]0;owned\\x07/imu\\u202e"
    assert printable("a\nb\tc\x00\x7f\U000e0001") == "a\\x0ab\\x09c\\x00\\x7f\\U000e0001"
    assert printable("x" * 500, limit=10) == "xxxxxxxxxx... (490 more characters)"
    assert printable(b"\x1b") == "b'\\x1b'"


def _no_raw_control(text: str) -> None:
    assert text.isprintable(), repr(text)
    assert "\\x1b[2J" in text


def test_topic_and_schema_names_are_escaped_in_messages(tmp_path):
    with pytest.raises(LogFormatError) as err:  # two IMU topics, one named with escapes
        _read(tmp_path, json_mcap(topics=("/imu", _EVIL)))
    _no_raw_control(str(err.value))
    with pytest.raises(LogFormatError) as err:  # no IMU channel: the topics and schema names are listed
        _read(tmp_path, json_mcap(topics=(_EVIL,), schema=_EVIL))
    _no_raw_control(str(err.value))
    with pytest.raises(LogFormatError) as err:
        _read(tmp_path, json_mcap(topics=(_EVIL,)), imu_topic="/nope")
    _no_raw_control(str(err.value))
    log = _read(tmp_path, json_mcap(topics=(_EVIL,)))
    assert log.meta.extra["imu_topic"] == _EVIL  # the data keep the name as it is
    _no_raw_control(log.meta.extra["topics"][0])
    info = mcap_info(str(tmp_path / "t.mcap"))
    assert info["channels"][0]["topic"] == _EVIL


def test_damage_reasons_are_escaped(tmp_path):
    p = tmp_path / "c.mcap"
    p.write_bytes(with_chunk(chunk(_EVIL, b"abc", 3)))
    log = read_mcap_log(str(p))
    assert log.report.skipped == {"corrupt chunk": 1}
    finding = log.meta.extra["findings"][0]
    assert finding.isprintable() and "unknown compression" in finding and "\\x1b[2J" in finding


# --------------------------------------------------------------------------------------------
# Random damage (hypothesis): what is kept is what was written, and every loss is counted
# --------------------------------------------------------------------------------------------

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies


def _mag_json(i: int) -> dict:
    t = T0 + 5_000_000 + 4 * i * DT
    return {"header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}},
            "magnetic_field": {"x": 2e-5 + 1e-7 * i, "y": -1e-6, "z": -4e-5}}


def _with_mag(w) -> None:
    sid = w.register_schema("sensor_msgs/msg/MagneticField", "jsonschema", b"{}")
    c = w.register_channel("/mag", "json", sid)
    for i in range(8):
        t = T0 + 5_000_000 + 4 * i * DT
        w.add_message(c, t, json.dumps(_mag_json(i)).encode(), t, i)


_BASES = {
    "cdr, no compression": lambda: cdr_mcap(30, chunk_size=1500),
    "json + mag, no compression": lambda: json_mcap(30, chunk_size=1200, extra=_with_mag),
    "json, zstd": lambda: json_mcap(30, chunk_size=1200, compression=CompressionType.ZSTD),
    "json, lz4": lambda: json_mcap(30, chunk_size=1200, compression=CompressionType.LZ4),
}


@pytest.fixture(scope="module")
def intact(tmp_path_factory) -> dict[str, tuple[bytes, dict[int, np.ndarray], dict[int, np.ndarray]]]:
    """Each base file with its intact samples: absolute time (ns) → values, for the IMU and the magnetometer."""
    out = {}
    for name, make in _BASES.items():
        data = make()
        p = tmp_path_factory.mktemp("intact") / "f.mcap"
        p.write_bytes(data)
        log = read_mcap_log(str(p))
        assert not log.report.skipped and mcap_info(str(p))["chunks"] >= 3
        out[name] = (data, *_samples(log))
    return out


def _samples(log) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """(IMU, magnetometer) samples of a log as absolute time (ns) → value row."""
    t0 = log.meta.t0_utc_ns

    def table(t, vals):
        return {t0 + int(round(x * 1e9)): v for x, v in zip(t, vals)}

    imu = table(log.imu.t, np.hstack([log.imu.omega_b, log.imu.f_b]))
    mag = table(log.mag.t, log.mag.m_b) if log.mag is not None else {}
    return imu, mag


_DAMAGE = st.one_of(
    st.tuples(st.just("flip"), st.floats(0, 1, exclude_max=True), st.integers(0, 7)),
    st.tuples(st.just("truncate"), st.floats(0, 1, exclude_max=True)),
    st.tuples(st.just("garbage"), st.floats(0, 1), st.binary(min_size=1, max_size=48)),
    st.tuples(st.just("cut"), st.floats(0, 1, exclude_max=True), st.integers(1, 300)),
    st.tuples(st.just("duplicate chunk"), st.integers(0, 50), st.integers(0, 50)),
)


def _damage(data: bytes, op: tuple) -> bytes:
    """`data` with one damage applied (positions given as fractions of the length)."""
    kind, *args = op
    at = int(args[0] * len(data)) if kind != "duplicate chunk" else 0
    if kind == "flip":
        if not data:
            return data
        b = bytearray(data)
        b[at] ^= 1 << args[1]
        return bytes(b)
    if kind == "truncate":
        return data[:at]
    if kind == "garbage":
        return data[:at] + args[1] + data[at:]
    if kind == "cut":
        return data[:at] + data[at + args[1]:]
    recs = records(data)
    chunks = [r for op_, r in recs if op_ == 6]
    if not chunks:
        return data
    starts = np.cumsum([8] + [len(r) for _, r in recs])
    pos = int(starts[args[1] % len(starts)])
    return data[:pos] + chunks[args[0] % len(chunks)] + data[pos:]


def _check_subset(kept: dict[int, np.ndarray], whole: dict[int, np.ndarray]) -> int:
    """Every kept sample is an intact sample with the same values; returns how many intact ones are missing."""
    for t, v in kept.items():
        assert t in whole, f"sample at {t} ns was never written"
        assert np.array_equal(v, whole[t], equal_nan=True), f"values at {t} ns differ"
    return len(set(whole) - set(kept))


@hypothesis.settings(max_examples=250, deadline=None, derandomize=True, database=None,
                     suppress_health_check=list(hypothesis.HealthCheck))
@hypothesis.given(base=st.sampled_from(sorted(_BASES)), damage=st.lists(_DAMAGE, min_size=1, max_size=4))
def test_random_damage_keeps_only_written_samples_and_counts_losses(tmp_path_factory, intact, base, damage):
    data, imu0, mag0 = intact[base]
    for op in damage:
        data = _damage(data, op)
    p = tmp_path_factory.getbasetemp() / "fuzz.mcap"
    p.write_bytes(data)
    try:
        info = mcap_info(str(p))
    except LogFormatError as exc:
        assert "\n" not in str(exc)
        return
    assert all(f.isprintable() for f in info["findings"])
    try:
        log = read_mcap_log(str(p))
    except LogFormatError as exc:
        assert "\n" not in str(exc) and str(exc).isprintable()
        return
    for t in (log.imu.t, log.mag.t if log.mag is not None else np.zeros(0)):
        assert np.isfinite(t).all() and np.all(np.diff(t) > 0)
    imu, mag = _samples(log)
    missing = _check_subset(imu, imu0) + _check_subset(mag, mag0)
    if missing:
        assert log.report.total_skipped > 0, (missing, log.report)
    assert log.report.rows >= len(imu) + len(mag)


def test_info_prints_a_hostile_topic_name_escaped(tmp_path):
    """`attlog info` lists the channels: a topic that is a terminal control sequence is shown escaped."""
    from typer.testing import CliRunner

    from attlog.cli import app

    p = tmp_path / "hostile.mcap"
    p.write_bytes(json_mcap(60, topics=("/imu\x1b[2J\x1b]0;owned\x07",)))
    r = CliRunner().invoke(app, ["info", str(p)])
    assert r.exit_code == 0, r.output
    assert "\x1b" not in r.stdout and "\x07" not in r.stdout
    assert "/imu\\x1b[2J" in r.stdout
