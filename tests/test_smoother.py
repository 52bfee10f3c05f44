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


def test_smoother_over_skipped_samples_in_relative_mode(flight):
    from dataclasses import replace

    from attlog.types import ImuSamples

    imu = flight.log.imu
    w = imu.omega_b.copy()
    w[0] = np.nan  # the first step is never propagated
    w[500:505] = np.nan
    log = replace(flight.log, imu=ImuSamples(imu.t, w, imu.f_b))
    cfg = EkfConfig(init="relative")
    run = run_ekf(log.imu, log.mag, cfg, store_covariance=True)
    sm = smooth(log.imu, run, cfg)
    assert np.all(np.isfinite(sm.q_nb)) and np.all(np.isfinite(sm.sigma_att))
    # where the forward pass held still, the smoothed state is carried back unchanged
    # (samples 500–504 are skipped, so the steps into 500…504 did not move: rows 499–504 agree)
    np.testing.assert_array_equal(sm.q_nb[499:505], np.broadcast_to(sm.q_nb[504], (6, 4)))
    np.testing.assert_allclose(sm.x_final, run.x_post[-1])
