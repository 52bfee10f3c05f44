"""Readings no sensor can give are skipped and counted, never a NaN output with exit 0:
one absurd gyro value, an all-zero first accelerometer sample (a sensor not ready yet)."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from attlog.cli import app
from attlog.io.tables.reader import read_attitude_table
from attlog.io.validity import ALL_ZERO, MAX_RATE_RADPS, OUT_OF_RANGE, invalid_readings
from attlog.types import ImuLog, ImuSamples, MagSamples

SAMPLE_CSV = Path(__file__).resolve().parents[1] / "sample_logs" / "paper_flight.csv.gz"


@pytest.fixture(scope="module")
def flight() -> pd.DataFrame:
    return pd.read_csv(SAMPLE_CSV, comment="#").iloc[:6000]  # 60 s, with the 20 s still start


def _run(df: pd.DataFrame, tmp_path: Path, name: str) -> tuple[dict, str]:
    src, out = tmp_path / f"{name}.csv", tmp_path / f"{name}.out.csv"
    df.to_csv(src, index=False, na_rep="", float_format="%.17g")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no numpy overflow / invalid-value warnings
        r = CliRunner().invoke(app, ["run", str(src), "-o", str(out), "--no-plots"])
    assert r.exit_code == 0, r.output
    cols, _ = read_attitude_table(out)
    return cols, r.stderr


@pytest.fixture(scope="module")
def intact(flight, tmp_path_factory) -> dict:
    return _run(flight, tmp_path_factory.mktemp("intact"), "intact")[0]


def _first_imu_row(df: pd.DataFrame, k: int = 0) -> int:
    return int(df.index[df.gx.notna()][k])


def test_one_absurd_gyro_value_is_skipped_and_counted(flight, intact, tmp_path):
    bad = flight.copy()
    bad.loc[_first_imu_row(bad, 2500), "gx"] = 1e155  # a flipped exponent bit
    cols, err = _run(bad, tmp_path, "absurd")
    for name in ("q_w", "roll_deg", "pitch_deg", "yaw_deg", "sigma_att_z_deg", "bias_x_dps"):
        assert np.all(np.isfinite(cols[name])), name
    assert int(cols["skipped"].sum()) == 1
    assert f"{OUT_OF_RANGE}: 1" in err
    assert np.max(np.abs(cols["roll_deg"] - intact["roll_deg"])) < 0.01


def test_zero_first_accelerometer_sample_gives_the_intact_attitude(flight, intact, tmp_path):
    bad = flight.copy()
    bad.loc[_first_imu_row(bad), ["ax", "ay", "az"]] = 0.0  # not ready yet
    cols, err = _run(bad, tmp_path, "zero")
    assert np.all(np.isfinite(cols["q_w"])) and np.all(np.isfinite(cols["yaw_deg"]))
    assert f"{ALL_ZERO}: 1" in err
    # the still start-up period is still found: the same biases and attitude within 0.1°
    for name in ("roll_deg", "pitch_deg", "yaw_deg"):
        assert np.max(np.abs(cols[name] - intact[name])) < 0.1, name


def test_bounds_by_hand():
    t = np.arange(6) * 0.01
    w = np.zeros((6, 3))
    w[1, 0] = MAX_RATE_RADPS * 0.99  # fast, but a sensor can read it
    w[2, 1] = -MAX_RATE_RADPS * 1.01
    w[3, 2] = np.inf  # non-finite: the readers count it, the filter skips it
    f = np.tile([0.0, 0.0, -9.8], (6, 1))
    f[4] = 0.0
    m = np.tile([20.0, 0.0, 40.0], (6, 1))
    m[5] = [0.0, 0.0, 0.0]
    log = invalid_readings(ImuLog(ImuSamples(t, w, f), MagSamples(t, m)))
    assert log.report.skipped == {OUT_OF_RANGE: 1, ALL_ZERO: 2}
    assert np.isfinite(log.imu.omega_b[1]).all() and np.isnan(log.imu.omega_b[2]).all()
    assert np.isinf(log.imu.omega_b[3, 2])
    assert np.isnan(log.imu.f_b[4]).all() and np.isfinite(log.imu.omega_b[4]).all()
    assert np.isnan(log.mag.m_b[5]).all() and np.isfinite(log.mag.m_b[:5]).all()
    clean = ImuLog(ImuSamples(t, np.zeros((6, 3)), np.tile([0.0, 0.0, -9.8], (6, 1))))
    assert invalid_readings(clean) is clean
