"""Custom binary layouts: round trips within the field precision, resynchronisation after
garbage, checksum failures and truncated frames counted exactly, every checksum kind against
the standard library, clock wrap, validation errors naming the key."""
from __future__ import annotations

import binascii
import dataclasses
import io
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from attlog.errors import ConfigError, LogFormatError
from attlog.io.binary_layout import frame_checksums, read_binary_layout, write_binary_layout
from attlog.io.layout import layout_from_dict, load_layout
from attlog.types import ImuLog, ImuSamples, LogMeta, MagSamples, RawImuLog

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "layout-examples" / "binary_aa55_board.toml"
DEG = np.pi / 180
G = 9.80665
IMU_SIZE, MAG_SIZE = 22, 15


def _log(n: int = 200, seed: int = 4) -> ImuLog:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    mt = t[::4] + 0.005
    return ImuLog(
        ImuSamples(t, rng.normal(0, 1.0, (n, 3)), rng.normal(0, 5, (n, 3))),
        MagSamples(mt, rng.normal(0, 40, (mt.size, 3))),
    )


def _imu_only(n: int = 100) -> ImuLog:
    log = _log(n)
    return ImuLog(log.imu)


def _close(back: ImuLog, log: ImuLog, keep: np.ndarray | None = None) -> None:
    """Equal within the example layout's precision (f32 time, i16 with its scales)."""
    imu_t, w, f = log.imu.t, log.imu.omega_b, log.imu.f_b
    if keep is not None:
        imu_t, w, f = imu_t[keep], w[keep], f[keep]
    t0 = back.meta.extra["t_first_s"]  # times are relative to the first kept sample
    np.testing.assert_allclose(back.imu.t + t0, imu_t, atol=1e-6)
    np.testing.assert_allclose(back.imu.omega_b, w, atol=0.0625 / 2 * DEG + 1e-12)
    np.testing.assert_allclose(back.imu.f_b, f, atol=G / 4096 / 2 + 1e-12)
    if log.mag is not None:
        np.testing.assert_allclose(back.mag.t + t0, log.mag.t, atol=1e-6)
        np.testing.assert_allclose(back.mag.m_b, log.mag.m_b, atol=0.1 / 2 + 1e-12)


def _frames(data: bytes) -> list[int]:
    """Start offsets of the frames of a clean dump of the example layout."""
    out, pos = [], 0
    while pos < len(data):
        out.append(pos)
        pos += IMU_SIZE if data[pos + 2] == 1 else MAG_SIZE
    return out


def test_example_round_trip(tmp_path: Path) -> None:
    log = _log()
    stats = write_binary_layout(tmp_path / "d.bin", log, EXAMPLE)
    assert stats == {"frames imu": 200, "frames mag": 50}
    data = (tmp_path / "d.bin").read_bytes()
    assert len(data) == 200 * IMU_SIZE + 50 * MAG_SIZE
    assert data[:4] == b"\xaa\x55\x01\x16"
    assert data[21] == np.bitwise_xor.reduce(np.frombuffer(data[2:21], np.uint8))  # xor8 after the sync
    back = read_binary_layout(tmp_path / "d.bin", EXAMPLE)
    _close(back, log)
    assert back.report.skipped == {}
    assert back.report.counts["frames imu"] == 200 and back.report.counts["frames mag"] == 50
    assert back.report.rows == 250


def test_resync_after_garbage_between_frames() -> None:
    log = _log()
    data = write_and_read_bytes(log)
    starts = _frames(data)
    rng = np.random.default_rng(8)
    pieces, prev, inserted = [b"\x13\x37\x00garbage at start"], 0, len(b"\x13\x37\x00garbage at start")
    for s in starts[10::23]:
        junk = rng.integers(0, 0xAA, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()  # no 0xAA: no sync
        pieces += [data[prev:s], junk]
        prev, inserted = s, inserted + len(junk)
    pieces.append(data[prev:])
    back = read_binary_layout(b"".join(pieces), EXAMPLE)
    _close(back, log)
    assert back.report.skipped == {"bytes skipped": inserted}


def test_capture_starting_mid_frame() -> None:
    log = _log()
    data = write_and_read_bytes(log)
    back = read_binary_layout(data[7:], EXAMPLE)  # the first IMU frame lost its head
    _close(back, log, keep=np.arange(1, 200))
    assert back.report.skipped == {"bytes skipped": IMU_SIZE - 7}


def test_checksum_failures_counted_and_dropped() -> None:
    log = _imu_only()
    data = bytearray(write_and_read_bytes(log))
    damaged = [3, 17, 18, 60]
    for k, i in enumerate(damaged):
        data[i * IMU_SIZE + 8 + k] ^= 0x10  # a payload byte: the xor8 no longer matches
    back = read_binary_layout(bytes(data), EXAMPLE)
    keep = np.setdiff1d(np.arange(100), damaged)
    _close(back, log, keep=keep)
    assert back.report.skipped == {"checksum failures": 4, "bytes skipped": 4 * IMU_SIZE}
    assert back.report.rows == 100


def test_garbage_inside_a_frame_and_truncated_last_frame() -> None:
    log = _imu_only()
    data = write_and_read_bytes(log)
    i = 40 * IMU_SIZE + 9
    cut = data[:i] + b"\x01\x02\x03" + data[i:-5]  # frame 40 holds 3 extra bytes; frame 99 lost 5
    back = read_binary_layout(cut, EXAMPLE)
    keep = np.setdiff1d(np.arange(100), [40, 99])
    _close(back, log, keep=keep)
    assert back.report.skipped == {
        "checksum failures": 1,
        "truncated frame": 1,
        "bytes skipped": IMU_SIZE + 3 + IMU_SIZE - 5,
    }


def test_frame_cut_short_by_lost_bytes() -> None:
    log = _imu_only()
    data = write_and_read_bytes(log)
    i = 30 * IMU_SIZE
    lossy = data[: i + 10] + data[i + IMU_SIZE :]  # frame 30 lost its last 12 bytes
    back = read_binary_layout(lossy, EXAMPLE)
    _close(back, log, keep=np.setdiff1d(np.arange(100), [30]))
    assert back.report.skipped == {"truncated frame": 1, "bytes skipped": 10}


def test_bad_length_and_unknown_type() -> None:
    log = _imu_only()
    data = bytearray(write_and_read_bytes(log))
    data[5 * IMU_SIZE + 3] = 99  # length byte
    data[5 * IMU_SIZE + 21] ^= 22 ^ 99  # keep the xor8 right: only the length is wrong
    data[7 * IMU_SIZE + 2] = 9  # type byte: not a frame kind → just skipped bytes
    back = read_binary_layout(bytes(data), EXAMPLE)
    _close(back, log, keep=np.setdiff1d(np.arange(100), [5, 7]))
    assert back.report.skipped == {"bad length": 1, "bytes skipped": 2 * IMU_SIZE}


def test_random_bytes_and_empty_are_errors() -> None:
    rng = np.random.default_rng(1)
    with pytest.raises(LogFormatError, match=r"<bytes>: 0 IMU sample"):
        read_binary_layout(rng.integers(0, 256, 100_000, dtype=np.uint8).tobytes(), EXAMPLE)
    with pytest.raises(LogFormatError):
        read_binary_layout(b"", EXAMPLE)


def test_gzip_and_stdin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    log = _log()
    write_binary_layout(tmp_path / "d.bin.gz", log, EXAMPLE)
    assert (tmp_path / "d.bin.gz").read_bytes()[:2] == b"\x1f\x8b"
    back = read_binary_layout(tmp_path / "d.bin.gz", EXAMPLE)
    _close(back, log)
    assert back.meta.format == "binary-layout.gz"
    raw = write_and_read_bytes(log)
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(raw)))
    _close(read_binary_layout("-", EXAMPLE), log)


# ------------------------------------------------------------------------------------------
# Checksums, byte order, counts, clock wrap
# ------------------------------------------------------------------------------------------


def _counts_layout(checksum: str, **extra: object) -> dict:
    fields = [
        {"name": "length", "type": "u16", "value": 0},
        {"name": "t", "type": "u32"},
        *[{"name": n, "type": "i16"} for n in ("gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz")],
    ]
    if checksum != "none":
        fields.append({"name": "checksum", "type": {"xor8": "u8", "sum8": "u8", "crc16-ccitt": "u16", "crc32": "u32"}[checksum]})
    size = 3 + 2 + 4 + 18 + {"none": 0, "xor8": 1, "sum8": 1, "crc16-ccitt": 2, "crc32": 4}[checksum]
    fields[0]["value"] = size
    return {"binary": {"endianness": "big", "values": "counts", "time_unit": "us", "checksum": checksum,
                       "frames": [{"name": "all", "sync": "0xB5 62 01", "fields": fields}], **extra}}


def _raw_log(n: int = 150, t0_us: int = 0) -> RawImuLog:
    rng = np.random.default_rng(2)
    t_us = t0_us + np.arange(n) * 10_000
    t = (t_us - t_us[0]) * 1e-6
    return RawImuLog(t, rng.integers(-500, 500, (n, 3)), rng.integers(-500, 500, (n, 3)), t, rng.integers(-900, 900, (n, 3)),
                     meta=LogMeta(extra={"t_first_s": t0_us * 1e-6}))


@pytest.mark.parametrize("checksum", ["none", "xor8", "sum8", "crc16-ccitt", "crc32"])
def test_every_checksum_kind_round_trips_big_endian_counts(tmp_path: Path, checksum: str) -> None:
    layout = _counts_layout(checksum)
    raw = _raw_log()
    write_binary_layout(tmp_path / "c.bin", raw, layout)
    data = (tmp_path / "c.bin").read_bytes()
    size = layout["binary"]["frames"][0]["fields"][0]["value"]
    assert len(data) == 150 * size and data[:3] == b"\xb5\x62\x01"
    assert data[3:5] == size.to_bytes(2, "big")
    assert int.from_bytes(data[5 + 4 + 2 : 5 + 4 + 4], "big", signed=True) == raw.gyro[0, 1]  # big-endian i16
    back = read_binary_layout(data, layout)
    assert isinstance(back, RawImuLog)
    np.testing.assert_allclose(back.imu_t, raw.imu_t, atol=1e-12)
    np.testing.assert_array_equal(back.gyro, raw.gyro)
    np.testing.assert_array_equal(back.accel, raw.accel)
    np.testing.assert_array_equal(back.mag, raw.mag)
    frame = data[:size]
    body = frame[: size - {"none": 0, "xor8": 1, "sum8": 1, "crc16-ccitt": 2, "crc32": 4}[checksum]]
    stored = frame[len(body) :]
    expected = {
        "none": b"",
        "xor8": bytes([np.bitwise_xor.reduce(np.frombuffer(body, np.uint8))]),
        "sum8": bytes([sum(body) & 0xFF]),
        "crc16-ccitt": binascii.crc_hqx(body, 0xFFFF).to_bytes(2, "big"),
        "crc32": zlib.crc32(body).to_bytes(4, "big"),
    }[checksum]
    assert stored == expected
    if checksum != "none":  # one flipped bit is caught by every checksum kind
        bad = bytearray(data)
        bad[size * 10 + 12] ^= 0x04
        assert read_binary_layout(bytes(bad), layout).report.skipped["checksum failures"] == 1


def test_crc16_ccitt_check_value() -> None:
    layout = layout_from_dict({"binary": {"checksum": "crc16-ccitt", "checksum_start": 1, "frames": [
        {"name": "f", "sync": "7E", "fields": [*[{"name": "_", "type": "u8"}] * 9, {"name": "t", "type": "u8"},
         *[{"name": n, "type": "i8"} for n in ("gx", "gy", "gz", "ax", "ay", "az")], {"name": "checksum", "type": "u16"}]}]}})
    frame = layout.binary.frames[0]
    rows = np.zeros((1, frame.size), np.uint8)
    rows[0, 1:10] = np.frombuffer(b"123456789", np.uint8)
    assert (frame.checksum_start, frame.checksum_end) == (1, frame.size - 2)
    assert frame_checksums(rows, dataclasses.replace(frame, checksum_end=10))[0] == 0x29B1  # CRC-16/CCITT-FALSE check value
    assert frame_checksums(rows, dataclasses.replace(frame, checksum_end=10, crc_init=0))[0] == 0x31C3  # XMODEM


def test_u32_microsecond_clock_wrap(tmp_path: Path) -> None:
    layout = _counts_layout("crc16-ccitt", time_wrap_bits=32)
    raw = _raw_log(300, t0_us=2**32 - 1_500_000)  # wraps after 150 samples
    write_binary_layout(tmp_path / "w.bin", raw, layout)
    data = (tmp_path / "w.bin").read_bytes()
    size = layout["binary"]["frames"][0]["fields"][0]["value"]
    t_field = [int.from_bytes(data[i * size + 5 : i * size + 9], "big") for i in (149, 150, 151)]
    assert t_field == [2**32 - 10_000, 0, 10_000]
    back = read_binary_layout(data, layout)
    assert back.report.counts["clock wraps"] == 1
    np.testing.assert_allclose(back.imu_t, raw.imu_t, atol=1e-12)
    assert back.meta.extra["t_first_s"] == pytest.approx(raw.meta.extra["t_first_s"])
    # without the wrap setting the reader sees time jump back and drops everything after it
    plain = read_binary_layout(data, _counts_layout("crc16-ccitt"))
    assert len(plain.imu_t) == 150 and plain.report.skipped["time not increasing"] == 150


def test_si_layout_scale_and_offset_by_hand() -> None:
    layout = {"binary": {"gyro_unit": "deg/s", "accel_unit": "g", "mag_unit": "nT", "time_unit": "ms", "frames": [
        {"name": "imu", "sync": "FF", "fields": [
            {"name": "t", "type": "u16"},
            {"name": "gx", "type": "i16", "scale": 0.5}, {"name": "gy", "type": "i16", "offset": -10}, {"name": "gz", "type": "i16"},
            {"name": "ax", "type": "i8", "scale": 0.25}, {"name": "ay", "type": "i8"}, {"name": "az", "type": "i8"},
            {"name": "mx", "type": "f32"}, {"name": "my", "type": "f32"}, {"name": "mz", "type": "f64"}]}]}}
    frames = b""
    for t, gx in ((100, 360), (110, -360)):
        frames += b"\xff" + np.array([t], "<u2").tobytes() + np.array([gx, 100, 0], "<i2").tobytes()
        frames += np.array([4, 0, -1], "i1").tobytes() + np.array([1000, 0], "<f4").tobytes() + np.array([-500], "<f8").tobytes()
    log = read_binary_layout(frames, layout)
    np.testing.assert_allclose(log.imu.t, [0, 0.01])
    np.testing.assert_allclose(log.imu.omega_b[0], [180 * DEG, 90 * DEG, 0])  # 360 × 0.5; 100 − 10
    np.testing.assert_allclose(log.imu.omega_b[1, 0], -np.pi)
    np.testing.assert_allclose(log.imu.f_b[0], [G, 0, -G])  # 4 × 0.25 g
    np.testing.assert_allclose(log.mag.m_b[0], [1.0, 0, -0.5])  # nT → µT
    np.testing.assert_array_equal(log.mag.t, log.imu.t)  # mag in the IMU frame: same time base


def test_values_out_of_range_are_clipped_and_counted(tmp_path: Path) -> None:
    log = _imu_only(20)
    big = ImuLog(ImuSamples(log.imu.t, log.imu.omega_b * 1e4, log.imu.f_b))
    stats = write_binary_layout(tmp_path / "x.bin", big, EXAMPLE)
    assert stats["clipped values"] > 0


# ------------------------------------------------------------------------------------------
# Validation
# ------------------------------------------------------------------------------------------


def _base(**frame: object) -> dict:
    f = {"name": "imu", "sync": "AA55", "fields": [{"name": n, "type": "i16"} for n in ("t", "gx", "gy", "gz", "ax", "ay", "az")]}
    f.update(frame)
    return {"binary": {"frames": [f]}}


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"binary": {"endian": "little", "frames": []}}, "unknown key 'endian'"),
        ({"binary": {"frames": []}}, "key 'frames'"),
        (_base(sync="XYZ"), "'sync': not a hex string"),
        (_base(fields=[{"name": "t", "type": "i24"}]), r"fields\[0\].*'type': unknown type 'i24'"),
        (_base(fields=[{"name": "t", "type": "u8", "scael": 2}]), r"fields\[0\].*unknown key 'scael'"),
        (_base(fields=[{"name": "temp", "type": "u8"}]), "unknown field 'temp'"),
        (_base(fields=[{"name": "t", "type": "u8", "scale": 0}]), "'scale': must not be zero"),
        (_base(fields=[{"name": n, "type": "i16"} for n in ("t", "gx", "gy", "gz")]), "gyro and accelerometer fields belong in the same frame"),
        (_base(fields=[{"name": n, "type": "i16"} for n in ("t", "mx", "my", "mz")]), "exactly one frame must carry"),
        (_base(fields=[{"name": n, "type": "i16"} for n in ("gx", "gy", "gz", "ax", "ay", "az")]), "need a 't' column"),
        (_base(checksum="md5"), "'checksum': unknown value 'md5'"),
        (_base(checksum="xor8"), "needs a field named 'checksum'"),
        (_base(checksum="crc16-ccitt", fields=[{"name": n, "type": "i16"} for n in ("t", "gx", "gy", "gz", "ax", "ay", "az")] + [{"name": "checksum", "type": "u8"}]), "crc16-ccitt needs a u16 checksum field"),
        (_base(fields=[{"name": "type", "type": "u8"}]), "missing key 'value'"),
        (_base(fields=[{"name": "type", "type": "f32", "value": 1}]), "needs an integer type"),
        (_base(fields=[{"name": "length", "type": "u8", "value": 300}]), "'value': expected an integer in"),
        (_base(name=""), "missing key 'name'"),
    ],
)
def test_binary_layout_errors_name_the_key(data: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        layout_from_dict(data, source="board.toml")


def test_frames_sharing_a_sync_need_type_values() -> None:
    lay = load_layout(EXAMPLE)
    data = {"binary": {"sync": "AA55", "frames": [
        {"name": "imu", "fields": [{"name": n, "type": "i16"} for n in ("t", "gx", "gy", "gz", "ax", "ay", "az")]},
        {"name": "mag", "fields": [{"name": n, "type": "i16"} for n in ("t", "mx", "my", "mz")]}]}}
    with pytest.raises(ConfigError, match="share a sync"):
        layout_from_dict(data)
    assert [f.name for f in lay.binary.frames] == ["imu", "mag"]
    with pytest.raises(ConfigError, match="no default binary layout"):
        read_binary_layout(b"", None)
    with pytest.raises(ConfigError, match=r"has no \[binary\] table"):
        read_binary_layout(b"", EXAMPLE.parent / "text_imu_mag_counts.toml")


def write_and_read_bytes(log: ImuLog, layout: object = EXAMPLE, raw: bool = False) -> bytes:
    """The bytes write_binary_layout writes (``raw``: a RawImuLog of _raw_log instead)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.bin"
        write_binary_layout(p, _raw_log() if raw else log, layout)
        return p.read_bytes()


def test_sniffing_a_binary_layout(tmp_path: Path) -> None:
    from attlog.io.binary_layout import looks_like_binary_layout

    data = write_and_read_bytes(_log())
    assert looks_like_binary_layout(data[:4096], EXAMPLE)
    assert looks_like_binary_layout(data[5:4096], EXAMPLE)  # starts mid-frame
    assert looks_like_binary_layout(gzip_bytes(data)[:2048], EXAMPLE)
    rng = np.random.default_rng(3)
    assert not looks_like_binary_layout(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(), EXAMPLE)
    assert not looks_like_binary_layout(b"0,1,2,3,4,5,6\n" * 100, EXAMPLE)
    assert not looks_like_binary_layout(b"", EXAMPLE)
    other = write_and_read_bytes(ImuLog(_log().imu), _counts_layout("crc32"), raw=True)
    assert not looks_like_binary_layout(other[:4096], EXAMPLE)
    assert looks_like_binary_layout(other[:4096], _counts_layout("crc32"))


def gzip_bytes(data: bytes) -> bytes:
    import gzip

    return gzip.compress(data, mtime=0)
