"""attlog on the real recordings of ../shared/data (skipped where that folder is absent)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.io.csv_log import read_csv_log
from attlog.pipeline import estimate, summarize

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from broad import score_trial  # noqa: E402

# Gyro bias of the consumer board at rest, as its README states (°/s).
CONSUMER_BIAS_DPS = np.array([-4.5, 0.0, 1.1])


#: Known shortfall: without a still start, on this uncalibrated board (accelerometer off by 4 %),
#: online calibration under the default 5 s low-pass ends at −1.6 / −2.8 °/s on x (true −4.5).
NO_STILL_START = pytest.mark.xfail(strict=True, reason="online x-bias learning without a still start "
                                   "falls short on the uncalibrated consumer board")


@pytest.mark.parametrize("name", ["unmoved-with-x-pointing-forward",
                                  pytest.param("full-sphere", marks=NO_STILL_START),
                                  pytest.param("rotate-ccw-around-z-pointing-up", marks=NO_STILL_START),
                                  "roll-and-tilt-at-45-90"])
def test_consumer_board_bias_found_and_output_finite(shared_data, name):
    log = read_csv_log(shared_data / "consumer-imu" / f"{name}.csv.gz")
    # this magnetometer is uncalibrated (its dip swings by ±10° with orientation), so the
    # default dip check rejects most of it and the z bias is then unobservable; with the
    # check relaxed, online calibration finds all three biases
    for config, axes in ((EkfConfig(), [0, 1]), (EkfConfig(dip_tol_deg=90.0), [0, 1, 2])):
        est = estimate(log, config)
        r = est.ekf.result
        assert np.all(np.isfinite(r.q_nb)) and np.all(np.isfinite(r.bias_b))
        s = summarize(est, name)
        # from the still start where there is one, from online calibration otherwise
        np.testing.assert_allclose(np.array(s.bias_dps)[axes], CONSUMER_BIAS_DPS[axes], atol=0.6)
        assert np.all(np.abs(np.array(s.scale) - 1) < 0.1)


def test_consumer_still_log_is_detected_as_still(shared_data):
    log = read_csv_log(shared_data / "consumer-imu" / "unmoved-with-x-pointing-forward.csv.gz")
    est = estimate(log)
    assert est.ekf.init.still is not None
    assert est.ekf.init.still.duration > 100.0


# Floors on BROAD trials (total RMSE, °, movement rows): regressions, not targets.
BROAD_FLOORS = {
    "01_undisturbed_slow_rotation_A": 4.0,
    "06_undisturbed_fast_rotation_A": 7.0,
    "10_undisturbed_slow_translation_A": 4.0,
    "15_undisturbed_fast_translation_A": 4.0,
    "24_disturbed_tapping_A": 3.0,
    "26_disturbed_phone_vibration_A": 3.0,
    "28_disturbed_stationary_magnet_A": 7.0,
    "33_disturbed_attached_magnet_2cm": 6.0,
}


@pytest.mark.parametrize("trial", sorted(BROAD_FLOORS))
def test_broad_trials(shared_data, trial):
    path = shared_data / "broad-dev" / f"{trial}.csv.gz"
    log = read_csv_log(path)
    est = estimate(log)
    score = score_trial(path, est.ekf.result.q_nb, est.ekf.result.t, log)
    assert score.total < BROAD_FLOORS[trial], score
