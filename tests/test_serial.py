"""attlog serial protocol: encoder bytes, the resynchronising chunked reader (property tests),
clock wraps and gaps, bad inputs, the device profile, faults, and a simulated flight through a
serial dump and the EKF."""
from __future__ import annotations

import binascii
import io
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from attlog.calibration.device_profile import (
    device_model_from_counts,
    device_model_to_counts,
    load_device_profile,
    load_device_profile_info,
    paper_profile_path,
    quantisation_steps,
)
from attlog.conventions import STANDARD_GRAVITY
from attlog.errors import ConfigError, LogFormatError
from attlog.io.serial_protocol import (
    FRAME_EVENT,
    FRAME_HEADER,
    FRAME_IMU,
    FRAME_MAG,
    SYNC,
    HeaderInfo,
    crc16,
    crc16_rows,
    encode_event_frame,
    encode_frames,
    encode_header_frame,
    encode_imu_frames,
    encode_mag_frames,
    iter_frames,
)
from attlog.io.serial_reader import frame_spans, looks_like_serial, read_serial, read_serial_log, read_serial_raw
from attlog.io.serial_writer import encode_serial_dump, write_serial_dump
from attlog.simulation.dump import write_simulation_dump
from attlog.simulation.faults import inject_faults, parse_fault_spec
from attlog.types import RawImuLog

DOCS = Path(__file__).resolve().parents[1] / "docs"
PROPS = settings(max_examples=150, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
PAPER = load_device_profile_info()


def _hex(s: str) -> bytes:
    return bytes.fromhex(s)


# ---------------------------------------------------------------- protocol bytes

def test_crc_is_ccitt_false_and_vectorised_form_agrees():
    assert crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE check value
    rng = np.random.default_rng(1)
    rows = rng.integers(0, 256, size=(200, 37), dtype=np.uint8)
    assert [int(c) for c in crc16_rows(rows)] == [binascii.crc_hqx(r.tobytes(), 0xFFFF) for r in rows]


def test_sync_word_differs_from_dataflash_and_mcap():
    assert SYNC != b"\xa3\x95" and SYNC != b"\x89M"
    assert all(b >= 0x80 for b in SYNC)  # never in ASCII text


WORKED = {
    "imu": "A5 9C 02 0C 34 12 80 96 98 00 D1 01 D1 01 84 01 00 02 00 02 08 01 68 D7",
    "header": "A5 9C 01 1A 33 12 80 96 98 00 01 0A E4 0C 31 50 41 50 A0 86 01 00 20 4E 00 00 F4 01 F4 01 "
              "96 00 DC 05 4C 04 A7 2A",
    "mag": "A5 9C 03 06 35 12 08 AA 98 00 22 01 06 FF 9C FF 9A D5",
    "event": "A5 9C 04 09 36 12 90 BD 98 00 01 00 74 61 6B 65 6F 66 66 6E 8D",
}


def test_worked_examples_match_encoder_and_docs():
    imu = encode_imu_frames([0x1234], [10_000_000], [[465, 465, 388]], [[512, 512, 264]])[0].tobytes()
    hdr = encode_header_frame(0x1233, 10_000_000, HeaderInfo(device_id=0x50415031))[0].tobytes()
    mag = encode_mag_frames([0x1235], [10_005_000], [[290, -250, -100]])[0].tobytes()
    ev = encode_event_frame(0x1236, 10_010_000, 1, "takeoff")
    assert (imu, hdr, mag, ev) == tuple(_hex(WORKED[k]) for k in ("imu", "header", "mag", "event"))
    assert crc16(imu[2:-2]) == 0xD768
    doc = (DOCS / "serial-protocol.md").read_text(encoding="utf-8")
    for text in WORKED.values():
        assert text in doc
    # the worked IMU frame is the paper board at rest: 0 °/s, f_b ≈ [0, 0, −g]
    w, f, _ = device_model_from_counts(PAPER, [[465, 465, 388]], [[512, 512, 264]])
    assert np.all(np.abs(np.degrees(w)) < 0.5 * np.array(quantisation_steps(PAPER)["gyro_dps"]) + 1e-9)
    assert np.allclose(f, [[0, 0, -STANDARD_GRAVITY]], atol=0.03)


def test_header_roundtrip_and_iter_frames():
    info = HeaderInfo(device_id=7, adc_ref_mv=2500, adc_bits=12, imu_rate_hz=200.0, mag_rate_hz=12.5,
                      gyro_range_dps=(250, 250, 300), accel_range_mg=2000, mag_range_ut=900)
    assert HeaderInfo.unpack(info.pack()) == info
    assert HeaderInfo.unpack(info.pack() + b"later fields") == info
    data = encode_header_frame(3, 4, info).tobytes() + b"junk" + encode_event_frame(4, 5, 9, "é" * 200)
    frames = list(iter_frames(data))
    assert [f.type for f in frames] == [FRAME_HEADER, FRAME_EVENT]
    assert len(frames[1].payload) <= 255  # text cut at a character boundary
    frames[1].payload[2:].decode("utf-8")
    with pytest.raises(ValueError, match="unknown HEADER fields: bogus"):
        HeaderInfo.from_dict({"bogus": 1})


# ---------------------------------------------------------------- property tests: damaged streams

@st.composite
def frame_streams(draw):
    """(frames, copies) — frames: list of dicts with bytes; copies: frame index per copy sent."""
    n = draw(st.integers(2, 30))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    kinds = rng.choice([FRAME_IMU] * 5 + [FRAME_MAG, FRAME_MAG, FRAME_HEADER, FRAME_EVENT, 0x7E], size=n)
    seq = (draw(st.integers(0, 65535)) + np.arange(n)) & 0xFFFF
    t0 = draw(st.one_of(st.integers(0, 2**32 - 1), st.integers(2**32 - 200_000, 2**32 - 1)))
    t = (t0 + np.cumsum(rng.integers(1, 40_000, size=n))) & 0xFFFFFFFF
    frames = []
    for k in range(n):
        kind = int(kinds[k])
        if kind == FRAME_IMU:
            b = encode_imu_frames([seq[k]], [t[k]], rng.integers(0, 1024, (1, 3)), rng.integers(0, 1024, (1, 3)))
        elif kind == FRAME_MAG:
            b = encode_mag_frames([seq[k]], [t[k]], rng.integers(-32768, 32768, (1, 3)))
        elif kind == FRAME_HEADER:
            b = encode_header_frame(seq[k], t[k], HeaderInfo(device_id=int(rng.integers(0, 2**32))))
        elif kind == FRAME_EVENT:
            b = np.frombuffer(encode_event_frame(int(seq[k]), int(t[k]), int(rng.integers(0, 65536)), "mark"),
                              dtype=np.uint8)[None]
        else:  # a frame type from a later protocol version
            b = encode_frames(kind, [seq[k]], [t[k]], rng.integers(0, 256, (1, int(rng.integers(0, 40)))))
        frames.append({"type": kind, "seq": int(seq[k]), "t": int(t[k]), "bytes": b[0].tobytes()})
    dup = rng.random(n) < draw(st.sampled_from([0.0, 0.0, 0.2]))
    copies = [k for k in range(n) for _ in range(2 if dup[k] else 1)]
    return frames, copies


def _damage(frames, copies, ops, cut):
    """Apply byte operations; return (data, intact copy mask). Every byte carries its copy id
    and offset; a copy is intact when its bytes are all there, in order, contiguous, unchanged."""
    data: list[int] = []
    owner: list[tuple[int, int]] = []
    for c, k in enumerate(copies):
        data += list(frames[k]["bytes"])
        owner += [(c, i) for i in range(len(frames[k]["bytes"]))]
    for kind, where, value in ops:
        if kind == "insert":
            i = where % (len(data) + 1)
            data.insert(i, value)
            owner.insert(i, (-1, 0))
        elif data:
            i = where % len(data)
            if kind == "delete":
                del data[i]
                del owner[i]
            else:  # flip: XOR with a nonzero mask
                data[i] ^= (value % 255) + 1
    if cut is not None:
        c = cut % (len(data) + 1)
        data, owner = data[:c], owner[:c]
    intact = np.zeros(len(copies), dtype=bool)
    pos: dict[int, list[int]] = {}
    for j, (c, _) in enumerate(owner):
        pos.setdefault(c, []).append(j)
    for c, k in enumerate(copies):
        js = pos.get(c, [])
        orig = frames[k]["bytes"]
        intact[c] = (len(js) == len(orig) and js[-1] - js[0] == len(orig) - 1
                     and bytes(data[js[0]:js[-1] + 1]) == orig)
    return bytes(data), intact


def _expected(frames, copies, intact):
    got = [copies[c] for c in range(len(copies)) if intact[c]]
    decoded = [k for i, k in enumerate(got) if i == 0 or got[i - 1] != k]
    dups = len(got) - len(decoded)
    lost = sum(b - a - 1 for a, b in zip(decoded, decoded[1:]))
    kept_bytes = sum(len(frames[k]["bytes"]) for k in got)
    return decoded, dups, lost, kept_bytes


ops_strategy = st.lists(
    st.tuples(st.sampled_from(["insert", "delete", "flip"]), st.integers(0, 10**6), st.integers(0, 255)),
    max_size=10,
)


@PROPS
@given(frame_streams(), ops_strategy, st.one_of(st.none(), st.integers(0, 10**6)),
       st.sampled_from([1, 7, 64, 1000, 8 << 20]))
def test_damaged_stream_decodes_to_exactly_the_undamaged_frames(stream, ops, cut, chunk):
    frames, copies = stream
    data, intact = _damage(frames, copies, ops, cut)
    decoded, dups, lost, kept_bytes = _expected(frames, copies, intact)

    # every CRC-valid frame found is an original, untouched copy — and every untouched copy is found
    spans = frame_spans(data)
    found = [data[s:s + z] for s, z in zip(spans["start"], spans["size"])]
    assert found == [frames[copies[c]]["bytes"] for c in range(len(copies)) if intact[c]]
    assert [f.offset for f in iter_frames(data)] == list(spans["start"])  # pure-Python reference agrees

    imu = [k for k in decoded if frames[k]["type"] == FRAME_IMU]
    event(f"damaged copies: {min(int((~intact).sum()), 3)}{'+' if (~intact).sum() > 3 else ''}")
    event("decoded" if decoded and len(imu) >= 2 else "LogFormatError")
    if not decoded or len(imu) < 2:
        with pytest.raises(LogFormatError, match="not an attlog serial dump|IMU frame"):
            read_serial_raw(io.BytesIO(data), chunk_size=chunk)
        return
    raw = read_serial_raw(io.BytesIO(data), chunk_size=chunk)
    rep = raw.report
    assert rep.skipped["duplicates"] == dups
    assert rep.skipped["lost frames"] == lost
    assert rep.skipped["bytes skipped"] == len(data) - kept_bytes
    assert rep.rows == len(spans["start"])
    assert rep.skipped["unknown frame types"] == sum(frames[k]["type"] == 0x7E for k in decoded)
    if data and intact.any() and data.endswith(frames[copies[int(np.flatnonzero(intact)[-1])]]["bytes"]):
        assert rep.skipped["truncated frame"] == 0
    # the samples are exactly those of the undamaged IMU and MAG frames, on the unwrapped clock
    t_first = frames[decoded[0]]["t"]
    exp_t = np.array([(frames[k]["t"] - t_first) % 2**32 for k in imu]) * 1e-6
    exp_counts = np.array([np.frombuffer(frames[k]["bytes"][10:22], "<u2") for k in imu])
    np.testing.assert_allclose(raw.imu_t, exp_t, rtol=0, atol=1e-9)
    assert np.array_equal(np.hstack([raw.gyro, raw.accel]), exp_counts)
    mags = [k for k in decoded if frames[k]["type"] == FRAME_MAG]
    assert rep.counts["frames MAG"] == len(mags)
    assert np.array_equal(raw.mag, np.array([np.frombuffer(frames[k]["bytes"][10:16], "<i2") for k in mags]
                                            ).reshape(-1, 3))
    assert rep.counts["frames EVENT"] == sum(frames[k]["type"] == FRAME_EVENT for k in decoded)
    assert np.all(np.diff(raw.imu_t) > 0)


@PROPS
@given(frame_streams(), st.integers(0, 10**6))
def test_cut_at_any_byte_reports_the_truncated_frame(stream, cut):
    frames, copies = stream
    data = b"".join(frames[k]["bytes"] for k in copies)
    c = cut % (len(data) + 1)
    starts = np.cumsum([0] + [len(frames[k]["bytes"]) for k in copies])
    j = int(np.searchsorted(starts, c, side="right") - 1)
    inside = c - starts[j]  # bytes of copy j kept (0 = cut on a frame boundary)
    spans = frame_spans(data[:c])
    assert len(spans["start"]) == j
    from attlog.io.serial_reader import C_SKIPPED, C_TRUNC, _Decoder  # report without the ≥ 2 IMU rule

    dec = _Decoder()
    dec.run(np.frombuffer(data[:c], dtype=np.uint8), c, True)
    assert int(dec.counts[C_TRUNC]) == (1 if inside >= 2 else 0)  # truncated frame: its sync word arrived
    assert int(dec.counts[C_SKIPPED]) == inside  # bytes skipped: exactly the partial frame


# ---------------------------------------------------------------- clock, gaps, versions

def _raw_log(n=2000, rate=100.0, n_mag=None, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    n_mag = n // 5 if n_mag is None else n_mag
    tm = 0.5 / rate + np.arange(n_mag) * 5 / rate
    return RawImuLog(t, rng.integers(0, 1024, (n, 3)), rng.integers(0, 1024, (n, 3)), tm,
                     rng.integers(-2000, 2000, (n_mag, 3)), events=((1.234, 3, "go"),))


def test_roundtrip_and_header_repeats():
    raw = _raw_log()
    data = encode_serial_dump(raw, {"device_id": PAPER.device_id}, header_every_s=5.0, seed=3)
    back = read_serial_raw(io.BytesIO(data))
    assert np.array_equal(back.gyro, raw.gyro) and np.array_equal(back.accel, raw.accel)
    assert np.array_equal(back.mag, raw.mag)
    np.testing.assert_allclose(back.imu_t, raw.imu_t, atol=1e-9, rtol=0)
    np.testing.assert_allclose(back.mag_t, raw.mag_t, atol=1e-9, rtol=0)
    assert back.events == ((pytest.approx(1.234), 3, "go"),)
    assert back.report.counts["frames HEADER"] == 4  # t = 0, 5, 10, 15 s
    assert back.report.total_skipped == 0
    assert next(iter_frames(data)).type == FRAME_HEADER
    assert back.meta.extra["header"]["device_id"] == PAPER.device_id


@pytest.mark.parametrize("rate, n, start, wraps", [(100.0, 3000, 2**32 - 10_000_000, 1),
                                                    (0.5, 5000, 2**32 - 1, 3)])
def test_clock_wrap_gives_monotonic_time(rate, n, start, wraps):
    raw = _raw_log(n=n, rate=rate, n_mag=0)
    data = encode_serial_dump(raw, {}, clock_start_us=start, seq_start=65530)
    back = read_serial_raw(io.BytesIO(data), chunk_size=4096)
    assert back.report.counts["clock wraps"] == wraps
    assert back.meta.extra["clock_wraps"] == wraps
    assert np.all(np.diff(back.imu_t) > 0)
    np.testing.assert_allclose(back.imu_t, raw.imu_t, atol=1e-9, rtol=0)
    assert back.report.skipped["lost frames"] == 0  # seq wrapped too, without a false gap


def test_lost_frames_leave_a_real_time_step_not_a_zero_sample():
    raw = _raw_log(n=500, n_mag=0)
    data = encode_serial_dump(raw, {}, seed=1, header_every_s=1000.0)
    spans = frame_spans(data)
    imu = np.flatnonzero(spans["type"] == FRAME_IMU)
    a, b = int(spans["start"][imu[200]]), int(spans["start"][imu[210]])  # drop IMU frames 200..209
    back = read_serial_raw(io.BytesIO(data[:a] + data[b:]))
    assert back.report.skipped["lost frames"] == 10
    assert len(back.imu_t) == 490
    dt = np.diff(back.imu_t)
    assert dt[199] == pytest.approx(0.11) and np.allclose(np.delete(dt, 199), 0.01)
    keep = np.r_[0:200, 210:500]
    assert np.array_equal(back.gyro, raw.gyro[keep])  # no zero-rate (or any invented) sample
    log = read_serial_log(io.BytesIO(data[:a] + data[b:]))
    assert np.array_equal(log.imu.t, back.imu_t)


def test_later_versions_longer_payloads_unknown_types_and_malformed_frames():
    pay = np.zeros((1, 16), np.uint8)
    pay[0, :12] = np.frombuffer(np.array([1, 2, 3, 4, 5, 6], "<u2").tobytes(), np.uint8)
    pay[0, 12:] = 0xEE  # a field added by a later version
    longer = encode_frames(FRAME_IMU, [1], [100], pay).tobytes()
    unknown = encode_frames(0x42, [2], [150], np.full((1, 30), 0xA5, np.uint8)).tobytes()
    short = encode_frames(FRAME_IMU, [3], [200], np.zeros((1, 4), np.uint8)).tobytes()
    normal = encode_imu_frames([4], [300], [[7, 8, 9]], [[10, 11, 12]]).tobytes()
    raw = read_serial_raw(io.BytesIO(longer + unknown + short + normal))
    assert raw.gyro.tolist() == [[1, 2, 3], [7, 8, 9]] and raw.accel.tolist() == [[4, 5, 6], [10, 11, 12]]
    assert raw.report.skipped["unknown frame types"] == 1
    assert raw.report.skipped["malformed frames"] == 1
    assert raw.report.skipped["lost frames"] == 0 and raw.report.skipped["crc failures"] == 0


def test_clock_reset_and_repeated_time_are_counted_not_fatal():
    f = [encode_header_frame(0, 0, HeaderInfo(imu_rate_hz=50.0)).tobytes()]
    f += [encode_imu_frames([k], [k * 20_000], [[k, k, k]], [[0, 0, 0]]).tobytes() for k in range(1, 5)]
    f += [encode_imu_frames([5], [80_000], [[9, 9, 9]], [[0, 0, 0]]).tobytes()]  # same time, new seq
    f += [encode_imu_frames([0], [1000], [[7, 7, 7]], [[0, 0, 0]]).tobytes()]  # device reset
    f += [encode_imu_frames([1], [21_000], [[8, 8, 8]], [[0, 0, 0]]).tobytes()]
    raw = read_serial_raw(io.BytesIO(b"".join(f)))
    assert raw.report.skipped["clock resets"] == 1  # time across it is lost: in the warning and --strict
    assert raw.report.skipped["time not increasing"] == 1
    assert raw.gyro[:, 0].tolist() == [1, 2, 3, 4, 7, 8]
    np.testing.assert_allclose(raw.imu_t, [0.02, 0.04, 0.06, 0.08, 0.10, 0.12], atol=1e-12)


# ---------------------------------------------------------------- sources and bad inputs

PNG = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x01\x00\x00\x00\x01\x00\x08\x06\x00\x00\x00\x5c\x72\xa8\x66"


@pytest.mark.parametrize("content", [
    b"", np.random.default_rng(5).integers(0, 256, 200_000, dtype=np.uint8).tobytes(),
    ("t,gx,gy,gz,ax,ay,az\n" + "0.01,0,0,0,0,0,-9.8\n" * 500).encode(), PNG,
], ids=["empty", "random", "text", "png"])
def test_not_a_dump_is_one_clear_error(tmp_path, content):
    p = tmp_path / "x.bin"
    p.write_bytes(content)
    with pytest.raises(LogFormatError) as err:
        read_serial_log(str(p))
    msg = str(err.value)
    assert msg.startswith(str(p)) and "not an attlog serial dump" in msg and "\n" not in msg
    assert not looks_like_serial(content[:65536])


def test_missing_file_and_too_few_imu_frames(tmp_path):
    with pytest.raises(LogFormatError, match="no such file"):
        read_serial_raw(str(tmp_path / "nope.bin"))
    p = tmp_path / "one.bin"
    p.write_bytes(encode_imu_frames([0], [0], [[1, 2, 3]], [[4, 5, 6]]).tobytes())
    with pytest.raises(LogFormatError, match=r"one.bin: 1 IMU frame\(s\).*at least 2"):
        read_serial_raw(str(p))


def test_stdin_and_stdout(monkeypatch, tmp_path):
    raw = _raw_log(n=300)
    out = io.BytesIO()
    monkeypatch.setattr(sys, "stdout", io.TextIOWrapper(out))
    assert write_serial_dump("-", raw, {}, seed=2) is None
    data = out.getvalue()
    assert looks_like_serial(data[:4096])
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data)))
    back = read_serial_raw("-")
    assert back.meta.source == "<stdin>" and np.array_equal(back.gyro, raw.gyro)
    assert read_serial_log(io.BytesIO(data), label="<pipe>").meta.source == "<pipe>"
    p = write_serial_dump(tmp_path / "d.bin", raw, {}, seed=2)
    assert p.read_bytes() == data
    assert [x.name for x in tmp_path.iterdir()] == ["d.bin"]  # atomic: no temporary left


# ---------------------------------------------------------------- device profile

def _counts_z(v_sensor_mv):  # ADXRS150 volts at the sensor pin → ADC counts (through the divider)
    return 0.5 * v_sensor_mv / (3300.0 / 1024)


def test_profile_hand_values():
    m = load_device_profile()
    assert m.name == "paper-board"

    def gyro_dps(cx, cy, cz):
        return np.degrees(m.gyro.apply(np.array([[cx, cy, cz]])))[0]

    lsb = 3300.0 / 1024
    # ADXRS150: 2.5 V ↔ 0 °/s, +12.5 mV ↔ +1 °/s; IDG300: 1.5 V ↔ 0, +2 mV ↔ +1 °/s
    assert gyro_dps(1500 / lsb, 1500 / lsb, _counts_z(2500)) == pytest.approx([0, 0, 0], abs=1e-9)
    assert gyro_dps(1502 / lsb, 1498 / lsb, _counts_z(2512.5)) == pytest.approx([1, -1, 1], abs=1e-9)
    # MMA7260QT at 1.5 g: 1.65 V ↔ 0 g, +800 mV ↔ 1 g; MicroMag3: 16.667 counts ↔ 1 µT
    f = m.accel.apply(np.array([[1650 / lsb, 2450 / lsb, 850 / lsb]]))[0] / STANDARD_GRAVITY
    assert f == pytest.approx([0, 1, -1], abs=1e-12)
    assert m.mag.apply(np.array([[16.667, -33.334, 0]]))[0] == pytest.approx([1, -2, 0])
    q = quantisation_steps(PAPER)
    assert q["gyro_dps"] == pytest.approx([1.611328125, 1.611328125, 0.515625])  # 3.22 mV / 2 mV/(°/s)
    assert q["accel_mg"] == pytest.approx([4.0283203125] * 3)


def test_counts_roundtrip_rounding_and_saturation():
    rng = np.random.default_rng(3)
    w = np.radians(rng.uniform(-140, 140, (1000, 3)))
    f = rng.uniform(-1.4, 1.4, (1000, 3)) * STANDARD_GRAVITY
    m = rng.uniform(-60, 60, (200, 3))
    c = device_model_to_counts(PAPER, w, f, m)
    assert c.saturated == {"gyro": 0, "accel": 0, "mag": 0}
    assert c.gyro.dtype == np.int64 and c.gyro.min() >= 0 and c.gyro.max() <= 1023
    w2, f2, m2 = device_model_from_counts(PAPER, c.gyro, c.accel, c.mag)
    q = quantisation_steps(PAPER)
    assert np.all(np.abs(np.degrees(w2 - w)) <= 0.5 * np.array(q["gyro_dps"]) + 1e-9)
    assert np.all(np.abs(f2 - f) <= 0.5 * np.array(q["accel_ms2"]) + 1e-12)
    assert np.all(np.abs(m2 - m) <= 0.5 * np.array(q["mag_ut"]) + 1e-12)
    big = device_model_to_counts(PAPER, np.radians([[2000.0, -2000.0, 400.0]]), f[:1], None)
    assert big.gyro.tolist() == [[1023, 0, 1023]] and big.saturated["gyro"] == 3
    with pytest.raises(ValueError, match="adc_bits"):
        device_model_to_counts(PAPER.model, w, f, m)


def test_profile_file_copy_and_errors(tmp_path):
    text = paper_profile_path().read_text(encoding="utf-8")
    copy = tmp_path / "board.toml"
    copy.write_text(text)
    a, b = load_device_profile(copy), load_device_profile(None)
    assert np.allclose(a.gyro.matrix, b.gyro.matrix) and np.allclose(a.mag.offset, b.mag.offset)
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[gyro]\n", "[gyro]\nbogus_key = 1\nother = 2\n"))
    with pytest.raises(ConfigError, match=r"bad.toml: unknown keys in \[gyro\]: bogus_key, other"):
        load_device_profile(bad)
    bad.write_text(text.replace("name = ", "colour = \"red\"\nname = "))
    with pytest.raises(ConfigError, match="unknown key in the top level: colour"):
        load_device_profile(bad)
    bad.write_text(text.replace("axis_sign = [1, 1, 1]\n\n[accel]", "axis_sign = [1, 2, 1]\n\n[accel]"))
    with pytest.raises(ConfigError, match="axis_sign"):
        load_device_profile(bad)
    bad.write_text(text.replace("[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]", "[[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]"))
    with pytest.raises(ConfigError, match="rotation"):
        load_device_profile(bad)
    bad.write_text("not = [toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_device_profile(bad)
    with pytest.raises(ConfigError, match="no such device profile"):
        load_device_profile(tmp_path / "missing.toml")


def test_profile_from_header_device_id():
    raw = _raw_log(n=100)
    known = encode_serial_dump(raw, {"device_id": PAPER.device_id}, seed=0)
    other = encode_serial_dump(raw, {"device_id": 1234, "adc_bits": 12}, seed=0)
    _, log = read_serial(io.BytesIO(known))
    assert log.meta.extra["profile"] == "paper-board" and log.meta.extra["profile_notes"] == []
    _, log2 = read_serial(io.BytesIO(other))
    notes = " ".join(log2.meta.extra["profile_notes"])
    assert "0x000004D2 has no profile" in notes and "12-bit" in notes


# ---------------------------------------------------------------- faults

@pytest.mark.parametrize("spec", ["loss=1e-3,flips=1e-4,dups=0.01,truncate", "flips=3e-4", "loss=2e-3,seed=9",
                                  "dups=0.05,nogarbage", "none"])
def test_injected_faults_are_predicted_exactly(spec):
    raw = _raw_log(n=3000, seed=4)
    clean = encode_serial_dump(raw, {}, seed=5)
    kw = {"seed": 11} | parse_fault_spec(spec)
    data, flog = inject_faults(clean, **kw)
    exp = flog.expected()
    back = read_serial_raw(io.BytesIO(data), chunk_size=10_000)
    rep = back.report
    for key in ("lost frames", "duplicates", "bytes skipped"):
        assert rep.skipped[key] == exp[key], key
    if exp["truncated frame"] is not None:
        assert rep.skipped["truncated frame"] == exp["truncated frame"]
    spans = frame_spans(clean)
    imu_idx = np.flatnonzero(spans["type"] == FRAME_IMU)  # frame index of IMU sample i
    survivors = np.isin(imu_idx, exp["frames"])
    assert np.array_equal(back.gyro, raw.gyro[survivors])
    if spec == "none":
        assert data == clean and rep.total_skipped == 0
    else:
        assert flog.damaged_copies + flog.garbage_prefix + flog.duplicated > 0 and "faults:" in flog.summary()


def test_fault_spec_parser():
    assert parse_fault_spec("loss=1e-4,flips=1e-5,truncate") == {"byte_loss": 1e-4, "bit_flips": 1e-5,
                                                                  "truncate": True}
    assert parse_fault_spec("dups=0.1, garbage=0, seed=3") == {"duplicates": 0.1, "garbage_prefix": False,
                                                                "seed": 3}
    assert parse_fault_spec("") == {}
    for bad, msg in [("loss=2", "probability"), ("colour=1", "unknown item 'colour'"), ("flips", "needs a value"),
                     ("truncate=maybe", "0/1")]:
        with pytest.raises(ConfigError, match=msg):
            parse_fault_spec(bad)
    with pytest.raises(ValueError, match="clean attlog serial dump"):
        inject_faults(b"hello world")


# ---------------------------------------------------------------- a simulated flight, end to end

def _angle_deg(qa, qb):
    return np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(qa * qb, axis=1)), 0, 1)))


def test_simulated_flight_through_bin_matches_si_within_quantisation(tmp_path, simulated):
    flight = simulated("paper-flight", duration=60.0, seed=0)
    info = write_simulation_dump(tmp_path / "f.bin", duration=60.0, seed=0, truth_path=tmp_path / "truth.csv")
    assert info.paths == [tmp_path / "f.bin", tmp_path / "truth.csv"]
    assert info.saturated == {"gyro": 0, "accel": 0, "mag": 0}
    log = read_serial_log(str(tmp_path / "f.bin"))
    q = info.quantisation
    np.testing.assert_allclose(log.imu.t, flight.log.imu.t, atol=1e-9, rtol=0)
    np.testing.assert_allclose(log.mag.t, flight.log.mag.t, atol=1e-9, rtol=0)
    assert np.all(np.degrees(np.abs(log.imu.omega_b - flight.log.imu.omega_b)) <= 0.5 * np.array(q["gyro_dps"]) + 1e-9)
    assert np.all(np.abs(log.imu.f_b - flight.log.imu.f_b) <= 0.5 * np.array(q["accel_ms2"]) + 1e-12)
    assert np.all(np.abs(log.mag.m_b - flight.log.mag.m_b) <= 0.5 * np.array(q["mag_ut"]) + 1e-12)
    assert log.report.total_skipped == 0
    from attlog.simulation.files import write_simulation

    write_simulation(tmp_path / "f.csv", tmp_path / "truth2.csv", duration=60.0, seed=0)
    assert (tmp_path / "truth.csv").read_bytes() == (tmp_path / "truth2.csv").read_bytes()
    with pytest.raises(ValueError, match="unknown dump format 'txt'"):
        write_simulation_dump(tmp_path / "f.txt", fmt="txt")


def test_ekf_on_the_serial_dump_matches_the_csv_path(tmp_path):
    from attlog.io.tables.reader import read_csv_log
    from attlog.io.tables.writers import write_log_csv
    from attlog.pipeline import estimate
    from attlog.simulation.files import write_simulation

    write_simulation(tmp_path / "f.csv", duration=120.0, seed=0)
    write_simulation_dump(tmp_path / "f.bin", duration=120.0, seed=0, faults="loss=1e-5,flips=1e-6")
    from attlog.estimation.config import EkfConfig

    same_world = EkfConfig(declination_deg=0.0)  # the CSV records the simulated world's declination
    from_csv = estimate(read_csv_log(tmp_path / "f.csv"), same_world).ekf.result.q_nb
    bin_log = read_serial_log(str(tmp_path / "f.bin"))
    from_bin = estimate(bin_log, same_world).ekf.result.q_nb
    t_csv = read_csv_log(tmp_path / "f.csv").imu.t
    idx = np.searchsorted(t_csv, bin_log.imu.t - 1e-9)  # the same samples (a damaged frame is missing)
    assert np.allclose(t_csv[idx], bin_log.imu.t, atol=1e-9, rtol=0)
    d = _angle_deg(from_csv[idx], from_bin)
    # 10-bit quantisation of the IDG300 gyros (1.6 °/s per count) is the difference: measured
    # mean 0.84°, max 2.5° on this flight (seed 0, 120 s)
    assert d.mean() < 1.5 and d.max() < 4.5
    # the bin's own SI log written as CSV gives the same attitude to float tolerance
    write_log_csv(tmp_path / "b.csv", bin_log)
    again = estimate(read_csv_log(tmp_path / "b.csv")).ekf.result.q_nb
    assert _angle_deg(again, from_bin).max() < 1e-4
    assert math.isfinite(float(d.max()))
