"""A serial buffer sent a second time after an overrun (the same frames: sequence numbers, clock,
bytes) is duplicates, dropped and counted, not a clock reset followed by new samples."""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from attlog.io.serial_protocol import encode_imu_frames
from attlog.io.serial_reader import frame_spans, read_serial_log, read_serial_raw


@pytest.fixture(scope="module")
def intact_dump(sim_file) -> bytes:
    return sim_file("f.bin", duration=60.0, seed=3).read_bytes()


def _resend(data: bytes, at_frame: int, count: int) -> bytes:
    """The dump with frames [at_frame, at_frame + count) sent again right after themselves."""
    sp = frame_spans(data)
    a = int(sp["start"][at_frame])
    b = int(sp["start"][at_frame + count])
    return data[:b] + data[a:b] + data[b:]


@pytest.mark.parametrize("count", [2, 20, 200])
def test_a_resent_block_is_duplicates(intact_dump, tmp_path, count):
    intact = read_serial_log(_write(tmp_path / "intact.bin", intact_dump))
    damaged = read_serial_log(_write(tmp_path / "resent.bin", _resend(intact_dump, 3000, count)))
    assert len(damaged.imu) == len(intact.imu) and len(damaged.mag) == len(intact.mag)
    np.testing.assert_array_equal(damaged.imu.t, intact.imu.t)
    np.testing.assert_array_equal(damaged.imu.omega_b, intact.imu.omega_b)
    np.testing.assert_array_equal(damaged.mag.t, intact.mag.t)
    assert damaged.report.skipped.get("duplicates") == count
    assert "clock resets" not in damaged.report.skipped  # a real reset still is one: test_serial.py


def _write(p: Path, data: bytes) -> str:
    p.write_bytes(data)
    return str(p)


# ---------------------------------------------------------------- first copy damaged, or a real reset

T0, STEP = 1_000_000, 20_000  # µs: device time of frame 0, and between frames


def _frame(k: int, seq: int | None = None, t_us: int | None = None) -> bytes:
    """IMU frame k (seq 100 + k at T0 + k·STEP unless given; gyro x = k, the frame's tag)."""
    seq = 100 + k if seq is None else seq
    t_us = T0 + k * STEP if t_us is None else t_us
    return encode_imu_frames([seq], [t_us], [[k, 0, 0]], [[0, 0, 0]]).tobytes()


def _flipped(k: int) -> bytes:
    """Frame k with a payload bit flipped: its CRC fails."""
    b = bytearray(_frame(k))
    b[12] ^= 0x10
    return bytes(b)


def _run(*ks) -> bytes:
    return b"".join(_frame(k) for k in ks)


def _bad(*ks) -> bytes:
    return b"".join(_flipped(k) for k in ks)


def _cut(a: int, b: int) -> bytes:
    """Frames a..b with their middle lost: frame a's first half and frame b's last half."""
    return _frame(a)[:12] + _frame(b)[12:]


# stream, kept frames (tags), duplicates, crc failures, lost frames
DAMAGED_FIRST_COPY = {
    "inside the re-sent block": (_run(*range(10)) + _bad(10) + _run(*range(11, 20)) + _run(*range(8, 15))
                                 + _run(*range(20, 30)),
                                 [k for k in range(30) if k != 10], 7, 1, 1),
    "the stream's first frame": (_bad(0) + _run(*range(1, 10)) + _run(*range(0, 4)) + _run(*range(10, 20)),
                                 list(range(1, 20)), 4, 1, 0),
    "re-sent alone, then the stream goes on": (_bad(0) + _run(*range(1, 10)) + _run(0) + _run(*range(10, 20)),
                                               list(range(1, 20)), 1, 1, 0),
    "the stream's first ten frames": (_bad(*range(10)) + _run(*range(10, 20)) + _run(*range(12))
                                      + _run(*range(20, 25)), list(range(10, 25)), 12, 10, 0),
    "cut": (_run(*range(5)) + _cut(5, 7) + _run(*range(8, 13)) + _run(*range(4, 9)) + _run(*range(13, 20)),
            [k for k in range(20) if k not in (5, 6, 7)], 5, 1, 3),
    "twelve frames": (_run(*range(3)) + _bad(*range(3, 15)) + _run(*range(15, 21)) + _run(*range(2, 16))
                      + _run(*range(21, 30)), [k for k in range(30) if not 3 <= k < 15], 14, 12, 12),
    "at the dump's end": (_run(*range(10)) + _bad(10) + _run(*range(11, 20)) + _run(*range(8, 11)),
                          [k for k in range(20) if k != 10], 3, 1, 1),
    "the block's last frames": (_run(*range(17)) + _bad(17, 18) + _run(*range(19, 25)) + _run(*range(15, 19))
                                + _run(*range(25, 30)), [k for k in range(30) if k not in (17, 18)], 4, 2, 2),
}


def _read_all_ways(data: bytes):
    """The dump read whole and in small chunks: the same samples and counts."""
    raw = read_serial_raw(io.BytesIO(data))
    for chunk in (1, 7, 100):
        other = read_serial_raw(io.BytesIO(data), chunk_size=chunk)
        assert np.array_equal(other.imu_t, raw.imu_t) and np.array_equal(other.gyro, raw.gyro), chunk
        assert other.report == raw.report, chunk
    return raw


@pytest.mark.parametrize("case", list(DAMAGED_FIRST_COPY))
def test_a_resent_block_whose_first_copy_was_damaged_is_duplicates(case):
    data, kept, dups, crc, lost = DAMAGED_FIRST_COPY[case]
    raw = _read_all_ways(data)
    assert raw.gyro[:, 0].astype(int).tolist() == kept
    np.testing.assert_allclose(raw.imu_t, (np.array(kept) - kept[0]) * STEP * 1e-6, rtol=0, atol=1e-12)
    s = raw.report.skipped
    assert (s["duplicates"], s["crc failures"], s["lost frames"]) == (dups, crc, lost)
    assert "clock resets" not in s and "time not increasing" not in s and s["truncated frame"] == 0


# stream (frames 0..10, then the device restarts), times of the frames after the reset
NOMINAL = 10_000  # µs: the bridge over a reset when no HEADER gave the IMU rate
RESETS = {
    # seq restarts at 0 and time at a little before the last frame's, then passes it
    "seq and time restart": (_run(*range(11)) + b"".join(_frame(11 + j, seq=j, t_us=T0 + 150_000 + j * STEP)
                                                         for j in range(6)), 6),
    # the first frames again (seq 100 + j) at other times: a reset, not a re-send
    "seq restarts where it began": (_run(*range(11)) + b"".join(_frame(11 + j, seq=100 + j, t_us=T0 + 5_000 + j * STEP)
                                                                for j in range(6)), 6),
    # seq goes on, the clock restarts near zero
    "clock restarts": (_run(*range(11)) + b"".join(_frame(11 + j, seq=111 + j, t_us=1_000 + j * STEP)
                                                   for j in range(6)), 6),
    # the last frame of the dump
    "in the last frame": (_run(*range(11)) + _frame(11, seq=0, t_us=500), 1),
}


@pytest.mark.parametrize("case", list(RESETS))
def test_a_clock_reset_is_still_one(case):
    data, after = RESETS[case]
    raw = _read_all_ways(data)
    assert raw.gyro[:, 0].astype(int).tolist() == list(range(11 + after))
    bridge = 10 * STEP + NOMINAL
    expected = np.r_[np.arange(11) * STEP, bridge + np.arange(after) * STEP] * 1e-6
    np.testing.assert_allclose(raw.imu_t, expected, rtol=0, atol=1e-12)
    s = raw.report.skipped
    assert s["clock resets"] == 1 and s["duplicates"] == 0 and s["lost frames"] == 0


@pytest.mark.parametrize("data", [c[0] for c in DAMAGED_FIRST_COPY.values()] + [c[0] for c in RESETS.values()])
def test_python_and_compiled_scanner_agree(monkeypatch, data):
    from attlog.io import serial_reader as sr

    def decode(kernel, chunk):
        monkeypatch.setattr(sr, "_KERNEL", kernel)
        dec = sr._Decoder()
        for _ in sr._decode_stream(io.BytesIO(data), dec, chunk, "x"):
            pass
        return dec

    compiled = sr._kernel()
    for chunk in (5, 1 << 16):
        a, b = decode(compiled, chunk), decode(sr._decode_py, chunk)
        assert np.array_equal(a.counts, b.counts) and np.array_equal(a.state, b.state)
        assert a.n_imu == b.n_imu and np.array_equal(a.imu_t[:a.n_imu], b.imu_t[:b.n_imu])
        assert np.array_equal(a.gyro[:a.n_imu], b.gyro[:b.n_imu])
