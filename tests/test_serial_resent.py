"""A serial buffer sent a second time after an overrun (the same frames: sequence numbers, clock,
bytes) is duplicates, dropped and counted, not a clock reset followed by new samples."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from attlog.io.serial_reader import frame_spans, read_serial_log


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
