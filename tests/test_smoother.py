"""RTS smoother: on simulated truth it beats the forward filter, its σ never exceeds the forward σ."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.estimation.ekf import run_ekf
from attlog.estimation.quaternion import quat_angle
from attlog.estimation.smoother import smooth
from attlog.simulation import DEFAULT_DECLINATION_DEG, simulate


@pytest.fixture(scope="module")
def flight():
    return simulate("paper-flight", duration=120.0, seed=3)


@pytest.mark.parametrize("calibrate", [True, False])
def test_smoother_beats_forward_on_truth(flight, calibrate):
    cfg = EkfConfig(declination_deg=DEFAULT_DECLINATION_DEG, online_calibration=calibrate)
    run = run_ekf(flight.log.imu, flight.log.mag, cfg, store_covariance=True)
    sm = smooth(flight.log.imu, run, cfg)
    err_f = np.degrees(quat_angle(run.result.q_nb, flight.truth.q_nb))
    err_s = np.degrees(quat_angle(sm.q_nb, flight.truth.q_nb))
    # with the scale errors left uncalibrated the model is wrong and smoothing helps less
    gain = 0.8 if calibrate else 1.0
    assert np.sqrt(np.mean(err_s**2)) < gain * np.sqrt(np.mean(err_f**2))
    assert np.all(sm.sigma_att <= run.result.sigma_att * (1 + 1e-9) + 1e-12)
    # the last sample is the forward estimate
    np.testing.assert_allclose(sm.q_nb[-1], run.result.q_nb[-1], atol=1e-12)
    assert np.all(np.isfinite(sm.q_nb))
    if calibrate:
        # the smoothed scale factors know, from the start, what the whole flight taught the filter
        err_f = np.abs(run.result.scale_b - flight.truth.scale_b).mean()
        err_s = np.abs(sm.scale_b - flight.truth.scale_b).mean()
        assert err_s < 0.5 * err_f


def test_smoother_needs_stored_covariances(flight):
    cfg = EkfConfig()
    run = run_ekf(flight.log.imu, flight.log.mag, cfg)
    with pytest.raises(ValueError):
        smooth(flight.log.imu, run, cfg)
