"""attlog on the real recordings of ../shared/data (skipped where that folder is absent)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.io.tables.reader import read_csv_log
from attlog.pipeline import estimate, summarize

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from broad import score_trial  # noqa: E402

# Gyro bias of the consumer board at rest, as its README states (°/s).
CONSUMER_BIAS_DPS = np.array([-4.5, 0.0, 1.1])


CONSUMER_LOGS = ["unmoved-with-x-pointing-forward", "full-sphere", "rotate-ccw-around-z-pointing-up",
                 "roll-and-tilt-at-45-90"]
#: Known shortfall: without a still start, the z bias comes from the heading alone, and this
#: uncalibrated magnetometer's dip swings by ±10°: 0.25 / −0.16 °/s found against 1.1.
Z_WITHOUT_STILL = pytest.mark.xfail(strict=True, reason="z bias from an uncalibrated magnetometer "
                                    "without a still start")


@pytest.mark.parametrize("name", CONSUMER_LOGS)
def test_consumer_board_bias_found_and_output_finite(shared_data, name):
    """x and y biases: from the still start where there is one, from online calibration otherwise
    (the accelerometer reads 3.5 % high: the gate and tilt noise take its own reading of g)."""
    log = read_csv_log(shared_data / "consumer-imu" / f"{name}.csv.gz")
    est = estimate(log, EkfConfig())
    r = est.ekf.result
    assert np.all(np.isfinite(r.q_nb)) and np.all(np.isfinite(r.bias_b))
    s = summarize(est, name)
    np.testing.assert_allclose(np.array(s.bias_dps)[:2], CONSUMER_BIAS_DPS[:2], atol=0.8)
    assert np.all(np.abs(np.array(s.scale) - 1) < 0.1)


@pytest.mark.parametrize("name", [CONSUMER_LOGS[0], pytest.param(CONSUMER_LOGS[1], marks=Z_WITHOUT_STILL),
                                  pytest.param(CONSUMER_LOGS[2], marks=Z_WITHOUT_STILL), CONSUMER_LOGS[3]])
def test_consumer_board_z_bias_with_the_dip_check_relaxed(shared_data, name):
    """This magnetometer is uncalibrated (its dip swings by ±10° with orientation), so the default
    dip check rejects most of it and the z bias is then unobservable; with the check relaxed the
    z bias is found too."""
    log = read_csv_log(shared_data / "consumer-imu" / f"{name}.csv.gz")
    s = summarize(estimate(log, EkfConfig(dip_tol_deg=90.0)), name)
    np.testing.assert_allclose(np.array(s.bias_dps), CONSUMER_BIAS_DPS, atol=0.6)


def test_consumer_still_log_is_detected_as_still(shared_data):
    log = read_csv_log(shared_data / "consumer-imu" / "unmoved-with-x-pointing-forward.csv.gz")
    est = estimate(log)
    assert est.ekf.init.still is not None
    assert est.ekf.init.still.duration > 100.0


README = Path(__file__).resolve().parents[1] / "README.md"
#: How far a BROAD score may move before the README's table has to say so (°).
README_TOLERANCE = 0.05


def readme_broad_table() -> dict[str, tuple[float, float]]:
    """The README's BROAD dev table: trial number (e.g. "01", and "mean") → (attlog EKF, attlog +
    RTS), the two last columns, in degrees."""
    rows = {}
    for line in README.read_text(encoding="utf-8").splitlines():
        cells = [c.strip().strip("*") for c in line.strip().strip("|").split("|")]
        if len(cells) != 7 or not cells[5].endswith("°"):
            continue
        key = cells[0].replace("*", "").split()[0]
        if key.isdigit() or key == "mean":
            rows[key] = (float(cells[5].rstrip("°")), float(cells[6].rstrip("°")))
    return rows


@pytest.fixture(scope="module")
def broad_scores(shared_data):
    """Causal and smoothed total RMSE (°, movement rows) of every BROAD dev trial, default settings."""
    scores = {}
    for path in sorted((shared_data / "broad-dev").glob("*.csv.gz")):
        log = read_csv_log(path)
        est = estimate(log, smooth=True)
        causal = score_trial(path, est.ekf.result.q_nb, est.ekf.result.t, log).total
        smoothed = score_trial(path, est.result.q_nb, est.result.t, log).total
        scores[path.name[:2]] = (causal, smoothed)
    return scores


def test_broad_scores_are_the_readmes(broad_scores):
    """Every BROAD dev trial scores what the README's table says, causal and smoothed, to
    ±0.05°, and so do the means: a change that moves them must change the README (and say why)."""
    table = readme_broad_table()
    assert set(broad_scores) | {"mean"} == set(table), sorted(table)
    for key, (causal, smoothed) in broad_scores.items():
        assert abs(causal - table[key][0]) <= README_TOLERANCE, (key, causal, table[key])
        assert abs(smoothed - table[key][1]) <= README_TOLERANCE, (key, smoothed, table[key])
    means = np.mean(list(broad_scores.values()), axis=0)
    assert abs(means[0] - table["mean"][0]) <= README_TOLERANCE, means
    assert abs(means[1] - table["mean"][1]) <= README_TOLERANCE, means
