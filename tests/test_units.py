"""Units are told by the readings, never guessed silently: a log written in deg/s, g or mG gives
the SI log's attitude with one warning per converted sensor; raw counts stop with one line."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from attlog.cli import app
from attlog.io.tables.reader import read_attitude_table
from attlog.io.readers import read_log
from attlog.io.units import check_units, gyro_scale_fit
from attlog.types import ImuLog, ImuSamples

SAMPLE_CSV = Path(__file__).resolve().parents[1] / "sample_logs" / "paper_flight.csv.gz"
GYRO, ACCEL, MAG = ["gx", "gy", "gz"], ["ax", "ay", "az"], ["mx", "my", "mz"]


@pytest.fixture(scope="module")
def flight() -> pd.DataFrame:
    return pd.read_csv(SAMPLE_CSV, comment="#").iloc[:6000]  # 60 s: still start, then turns


def _run(df: pd.DataFrame, path: Path) -> tuple[int, dict | None, str]:
    df.to_csv(path, index=False, na_rep="", float_format="%.17g")
    out = path.with_suffix(".out.csv")
    r = CliRunner().invoke(app, ["run", str(path), "-o", str(out), "--no-plots", "-q"])
    return r.exit_code, (read_attitude_table(out)[0] if r.exit_code == 0 else None), r.stderr


@pytest.fixture(scope="module")
def si_output(flight, tmp_path_factory) -> dict:
    code, cols, err = _run(flight, tmp_path_factory.mktemp("si") / "si.csv")
    assert code == 0 and "read as" not in err
    return cols


def test_deg_per_s_and_g_are_converted_with_one_warning_each(flight, si_output, tmp_path):
    df = flight.copy()
    df[GYRO] = np.degrees(df[GYRO])
    df[ACCEL] = df[ACCEL] / 9.80665
    code, cols, err = _run(df, tmp_path / "degg.csv")
    assert code == 0
    assert err.count("attlog: warning: accelerometer read as g") == 1
    assert err.count("attlog: warning: gyro read as deg/s") == 1
    for name in ("q_w", "q_x", "q_y", "q_z"):
        np.testing.assert_allclose(cols[name], si_output[name], atol=1e-6)


def test_field_in_milligauss_is_converted(flight, si_output, tmp_path):
    df = flight.copy()
    df[MAG] = df[MAG] * 10.0
    code, cols, err = _run(df, tmp_path / "mg.csv")
    assert code == 0 and "magnetometer read as mG" in err and "gyro read as" not in err
    np.testing.assert_allclose(cols["yaw_deg"], si_output["yaw_deg"], atol=1e-6)


def test_raw_counts_stop_with_one_line_naming_the_fix(flight, tmp_path):
    df = flight.copy()
    df[ACCEL] = df[ACCEL] * (4096 / 9.80665)  # a ±8 g part's counts
    code, cols, err = _run(df, tmp_path / "counts.csv")
    assert code == 1 and cols is None
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "neither m/s²" in lines[0] and "mapping file" in lines[0]
    assert not (tmp_path / "counts.out.csv").exists()


def test_a_still_log_claims_no_gyro_unit():
    """At rest the directions do not turn: the gyro's unit cannot be told, so nothing is converted."""
    rng = np.random.default_rng(7)
    n = 3000
    t = np.arange(n) * 0.01
    w = np.radians(rng.normal(0.0, 0.3, (n, 3)))  # noise only, as deg/s would still be 'small'
    f = np.array([0.0, 0.0, -9.80665]) + rng.normal(0.0, 0.02, (n, 3))
    log = ImuLog(ImuSamples(t, np.degrees(w), f))
    k, se = gyro_scale_fit(log.imu, None)
    assert not (k > 0 and se < 0.1 * k)
    assert check_units(log) is log


def test_gyro_scale_fit_on_a_turning_log_by_hand():
    """Turning at 0.5 rad/s about body x from level: gravity's direction turns at exactly that rate."""
    n, dt, rate = 2000, 0.01, 0.5
    t = np.arange(n) * dt
    phi = rate * t
    # rolled by phi (right wing down) the down direction reads (0, sin φ, cos φ) in FRD, f = −g × that
    f = 9.80665 * np.column_stack([np.zeros(n), -np.sin(phi), -np.cos(phi)])
    w = np.tile([rate, 0.0, 0.0], (n, 1))
    k, se = gyro_scale_fit(ImuSamples(t, w, f), None)
    assert k == pytest.approx(1.0, rel=0.02) and se < 0.01
    k_deg, _ = gyro_scale_fit(ImuSamples(t, np.degrees(w), f), None)
    assert k_deg == pytest.approx(math.pi / 180.0, rel=0.02)


def test_real_recordings_keep_their_units(shared_data):
    """The BROAD and consumer recordings are in rad/s, m/s² and µT: nothing is converted."""
    for p in sorted(shared_data.glob("*/*.csv.gz")):
        log = read_log(str(p))
        assert "units_converted" not in log.meta.extra, p.name
