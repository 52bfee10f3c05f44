"""The EKF on the simulated paper flight: better than either source alone, gyro calibration
recovered, the inertial-acceleration segment gated (simulated truth)."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.geometry.quaternion import quat_conj, quat_multiply, quat_slerp
from attlog.pipeline import estimate
from attlog.simulation import DEFAULT_DECLINATION_DEG
from attlog.types import FLAG_GATED, ImuLog, ImuSamples


def tilt_heading_deg(q, q_true):
    """Inclination and heading parts of the world-frame error q ⊗ q_true* (BROAD's split)."""
    e = quat_multiply(q, quat_conj(q_true))
    w, z = e[:, 0], e[:, 3]
    heading = 2 * np.degrees(np.arctan(np.abs(z / w)))
    tilt = 2 * np.degrees(np.arccos(np.clip(np.sqrt(w**2 + z**2), 0, 1)))
    return tilt, heading


def rms(a):
    return float(np.sqrt(np.nanmean(a**2)))


@pytest.fixture(scope="module")
def flight(simulated):
    return simulated("paper-flight", duration=300.0, seed=7)


@pytest.fixture(scope="module")
def est(flight):
    return estimate(flight.log, EkfConfig(declination_deg=DEFAULT_DECLINATION_DEG))


def test_ekf_beats_gyro_only_and_accel_mag(flight, est):
    tr = flight.truth
    scores = {}
    for name, track in [("ekf", (est.ekf.result.t, est.ekf.result.q_nb)), ("gyro", (est.gyro.t, est.gyro.q_nb)),
                        ("am", (est.accel_mag.t, est.accel_mag.q_nb))]:
        t, q = track
        tilt, head = tilt_heading_deg(q, quat_slerp(t, tr.t, tr.q_nb))
        scores[name] = (rms(tilt), rms(head))
    ekf_tilt, ekf_head = scores["ekf"]
    for other in ("gyro", "am"):
        assert ekf_tilt < scores[other][0], scores
        assert ekf_head < scores[other][1], scores
    # and by a wide margin: the fusion is not marginal
    # the defaults were chosen on real recordings (leave-one-out over BROAD): they trust the
    # accelerometer and magnetometer less than this simulator, whose errors are the filter's own
    # model, would want (0.3° / 0.6° with tilt 1, heading 4 °/√Hz)
    assert ekf_tilt < 0.4 and ekf_head < 0.6, scores


def test_online_calibration_recovers_bias_and_scale(flight, est):
    r = est.ekf.result
    tr = flight.truth
    # average over the last 10 s against the truth there
    last = r.t > r.t[-1] - 10
    bias_err = np.degrees(np.abs(r.bias_b[last].mean(0) - tr.bias_b[last].mean(0)))
    scale_err = np.abs(r.scale_b[last].mean(0) - tr.scale_b[last].mean(0))
    assert np.all(bias_err < 0.05), bias_err
    assert np.all(scale_err < 0.0075), scale_err  # 0.005 with the heading trusted more (tilt 1, heading 4 °/√Hz)
    # the scale factors really moved from 1 towards the truth (a few %)
    assert np.all(np.abs(r.scale_b[-1] - 1) > 0.5 * np.abs(tr.scale_b[-1] - 1))
    # the stated 1σ is honest: errors within 3σ
    assert np.all(np.abs(r.scale_b[-1] - tr.scale_b[-1]) < 3 * r.sigma_scale[-1])


def test_gate_covers_the_inertial_acceleration_segment(flight, est):
    r = est.ekf.result
    a, b = flight.truth.segments["inertial_accel"]
    rows = np.zeros(len(r), bool)
    rows[est.ekf.measurements.imu_index] = True
    # the long low-pass (5 s) sees a sustained acceleration within a few seconds
    plateau = rows & (r.t > a + 3.0) & (r.t < b - 1.0)
    outside = rows & ((r.t < a - 1.0) | (r.t > b + 1.0))
    gated = (r.flags & FLAG_GATED) > 0
    assert gated[plateau].mean() > 0.95
    assert gated[outside].mean() < 0.01


def test_without_online_calibration_the_states_stay_put(flight):
    est = estimate(flight.log, EkfConfig(online_calibration=False, declination_deg=DEFAULT_DECLINATION_DEG))
    r = est.ekf.result
    np.testing.assert_array_equal(r.scale_b, 1.0)
    np.testing.assert_array_equal(r.bias_b, np.broadcast_to(est.ekf.init.x0[4:7], r.bias_b.shape))


def test_relative_init_starts_at_identity_and_follows_the_motion(flight):
    est = estimate(flight.log, EkfConfig(init="relative"))
    r = est.ekf.result
    np.testing.assert_allclose(r.q_nb[0], [1, 0, 0, 0], atol=1e-6)
    tr = flight.truth
    # relative truth: q_true(0)* ⊗ q_true(t)
    q_rel = quat_multiply(quat_conj(tr.q_nb[0]), tr.q_nb)
    err = tilt_heading_deg(r.q_nb, q_rel)
    total = np.hypot(*err)
    assert rms(total) < 1.0


def test_bad_samples_never_give_nan_and_are_counted(flight):
    imu = flight.log.imu
    w = imu.omega_b.copy()
    f = imu.f_b.copy()
    w[5000:5010] = np.nan
    w[6000, 1] = np.inf
    f[7000] = np.nan
    t = imu.t.copy()
    t[12000:] += 5.0  # a 5 s gap
    log = ImuLog(ImuSamples(t, w, f), None)
    est = estimate(log)
    r = est.ekf.result
    assert np.all(np.isfinite(r.q_nb)) and np.all(np.isfinite(r.sigma_att))
    assert np.count_nonzero(r.flags & 4) == 11
    # the 5 s gap, and the 0.11 s step over the ten skipped samples (> 10 median steps)
    assert np.count_nonzero(r.flags & 8) == 2
    assert np.all(np.isfinite(est.gyro.q_nb))
