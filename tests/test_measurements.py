"""The accel+mag measurement stream (attlog.estimation.measurements): which IMU instant a field
reading is used at, and how it is carried there by the gyro."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.estimation.measurements import accel_mag_measurements, attach_to_imu, carry_field
from attlog.geometry.quaternion import quat_slerp, quat_to_dcm
from attlog.simulation import simulate


def test_a_quarter_turn_about_down_carries_north_to_body_minus_y():
    """FRD body yawing right by 90° (ω = 90 °/s about z for 1 s): the world vector that was
    straight ahead (body x) is now on the body's left, −y. Hand case of ṁ_b = −ω × m_b."""
    out = carry_field(np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, np.pi / 2]]), np.array([1.0]))
    np.testing.assert_allclose(out, [[0.0, -1.0, 0.0]], atol=1e-15)


def test_carrying_keeps_the_length_and_matches_the_first_order_step():
    rng = np.random.default_rng(1)
    m = rng.normal(size=(50, 3)) * 20
    w = rng.normal(size=(50, 3))
    tau = rng.uniform(0, 0.01, 50)
    out = carry_field(m, w, tau)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), np.linalg.norm(m, axis=1), rtol=1e-12)
    first = m - tau[:, None] * np.cross(w, m)
    assert np.abs(out - first).max() < np.abs(tau[:, None] * w).max() ** 2 * np.abs(m).max()
    np.testing.assert_array_equal(carry_field(m, np.zeros((50, 3)), tau), m)  # no turn, no change


def test_each_field_reading_describes_the_attitude_at_its_imu_instant():
    """Simulated magnetometer on its own time base, half an IMU period before each IMU sample:
    the measurement's field direction is the truth's at the IMU time t[k] it is used at, to
    the magnetometer's noise, not the truth's at the reading's own time."""
    f = simulate("paper-flight", duration=120.0, seed=0)
    imu, mag = f.log.imu, f.log.mag
    meas = accel_mag_measurements(imu, mag, np.array([0.0, 0.0, 1.0]), f.m_ref_n, gravity=9.80665,
                                  gate=0.5, method="improved")
    k = attach_to_imu(imu.t, mag.t)
    assert np.array_equal(meas.imu_index, k[k >= 0]) and np.all(imu.t[k] > mag.t)

    def truth_dir(t: np.ndarray) -> np.ndarray:
        m = np.einsum("nji,j->ni", quat_to_dcm(quat_slerp(t, f.truth.t, f.truth.q_nb)), f.m_ref_n)
        return m / np.linalg.norm(m, axis=1, keepdims=True)

    def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))

    at_imu = angle_deg(meas.m_dir_b, truth_dir(imu.t[meas.imu_index]))
    at_reading = angle_deg(meas.m_dir_b, truth_dir(meas.t))
    turning = np.linalg.norm(imu.omega_b[meas.imu_index], axis=1) > np.radians(20)
    noise_deg = np.degrees(np.sqrt(2.0) * 0.08 / 23.0)  # 0.08 µT on each axis across a 23 µT field
    assert np.sqrt(np.mean(at_imu[turning] ** 2)) < 1.1 * noise_deg
    assert np.sqrt(np.mean(at_reading[turning] ** 2)) > np.sqrt(np.mean(at_imu[turning] ** 2)) + 0.05


def test_no_carry_without_a_finite_rate_or_over_a_gap():
    """A reading attached to a NaN gyro sample, or further than max_carry_s from its IMU instant
    (before the first sample, across a gap), is used as read; the others are carried."""
    from attlog.types import ImuSamples, MagSamples

    t = np.array([0.0, 0.01, 0.02, 5.0])
    w = np.tile([0.0, 0.0, 1.0], (4, 1))
    w[2] = np.nan
    f = np.tile([0.0, 0.0, -9.80665], (4, 1))
    tm = np.array([-1.0, 0.005, 0.015, 4.0])  # → IMU samples 0 (τ 1 s), 1 (5 ms), 2 (NaN rate), 3 (τ 1 s)
    m = np.tile([20.0, 0.0, 40.0], (4, 1))
    meas = accel_mag_measurements(ImuSamples(t, w, f), MagSamples(tm, m), np.array([0.0, 0.0, 1.0]),
                                  np.array([20.0, 0.0, 40.0]), gravity=9.80665, gate=0.5, method="improved",
                                  max_carry_s=0.1)
    assert list(meas.imu_index) == [0, 1, 2, 3]
    raw = m[0] / np.linalg.norm(m[0])
    for j in (0, 2, 3):
        np.testing.assert_array_equal(meas.m_dir_b[j], raw)
    np.testing.assert_allclose(meas.m_dir_b[1], carry_field(m[:1], w[1:2], np.array([0.005]))[0] / np.linalg.norm(m[0]))
    assert abs(meas.m_dir_b[1, 1] - (-0.005 * raw[0])) < 1e-6  # turned 5 mrad: the field moves to −y
    assert meas.valid.all()


def test_summary_counts_per_update_instant_and_reports_both_rates():
    """A 100 Hz magnetometer on a 200 Hz IMU with updates capped at 25 Hz: the summary gives the
    magnetometer's own rate (100 Hz), the update rate (25 Hz) and the share of update instants
    used (all of them in this clean flight, not the 25 % of samples the cap keeps)."""
    from attlog.estimation.config import EkfConfig
    from attlog.pipeline import estimate, summarize
    from attlog.simulation import DEFAULT_DECLINATION_DEG

    f = simulate("paper-flight", duration=60.0, rate=200.0, mag_rate=100.0, seed=1)
    s = summarize(estimate(f.log, EkfConfig(declination_deg=DEFAULT_DECLINATION_DEG)))
    assert abs(s.mag_rate_hz - 100.0) < 0.5 and abs(s.update_rate_hz - 25.0) < 0.5
    assert s.mag_used_pct > 99.0
    # every instant's tilt was used, gated or rejected: shares of the same count
    assert s.tilt_used_pct + s.gated_pct + s.tilt_rejected_pct == pytest.approx(100.0, abs=0.2)
    assert 0 < s.gated_pct < 30


def test_summary_of_a_six_axis_log_counts_its_tilt_updates():
    """Without a magnetometer the tilt is measured at the IMU samples thinned to max_update_hz:
    the summary counts those instants (300 s at 25 Hz), every one used, gated or rejected, and
    says so, instead of 0 % of magnetometer updates."""
    from dataclasses import replace

    from attlog.estimation.config import EkfConfig
    from attlog.pipeline import estimate, summarize
    from attlog.types import FLAG_GATED, FLAG_MAG_USED, FLAG_TILT_REJECTED

    f = simulate("paper-flight", duration=300.0, seed=2)
    est = estimate(replace(f.log, mag=None), EkfConfig(declination_deg=0.0))
    s = summarize(est)
    flags = est.result.flags
    instants = np.count_nonzero(flags & (FLAG_MAG_USED | FLAG_GATED | FLAG_TILT_REJECTED))
    assert abs(instants - 300.0 * 25.0) <= 2
    assert s.tilt_used_pct + s.gated_pct + s.tilt_rejected_pct == pytest.approx(100.0, abs=0.05)
    assert s.tilt_used_pct == pytest.approx(100.0 * np.count_nonzero(flags & FLAG_MAG_USED) / instants, abs=0.05)
    assert s.tilt_used_pct > 80.0
    assert "tilt updates used" in str(s) and "magnetometer updates used" not in str(s)


def _stream(valid, ratio, m_dir, imu_index, t):
    from attlog.estimation.measurements import AccelMagMeasurements

    m = len(valid)
    q = np.where(np.asarray(valid)[:, None], [1.0, 0.0, 0.0, 0.0], np.nan)
    return AccelMagMeasurements(np.asarray(imu_index), np.asarray(t, dtype=float), np.full((m, 3), np.nan),
                                np.asarray(m_dir, dtype=float), q, np.asarray(valid), np.zeros(m, dtype=bool),
                                np.asarray(ratio, dtype=float))


def test_each_model_prepares_its_own_kernel_inputs():
    """measurement_models: the paper's model measures at the magnetometer samples where a Wahba
    quaternion was formed, the decoupled one the tilt at every magnetometer sample (the heading
    only with a finite field direction) and without a magnetometer the tilt at the IMU samples;
    the last magnetometer sample of an IMU interval wins; rest marks only measurement instants
    when there is a magnetometer."""
    from attlog.estimation.measurement_models import (
        MC_HEADING,
        MC_INVALID,
        MC_REST,
        MC_TILT,
        MODELS,
        measurement_inputs,
    )

    t_imu = np.arange(6) * 0.01
    rest = np.array([True, True, False, False, True, True])
    nan3 = [np.nan] * 3
    meas = _stream(valid=[True, False, True, True], ratio=[1.0, 1.01, 1.5, 0.98],
                   m_dir=[[1, 0, 0], [0, 1, 0], [1, 0, 0], nan3], imu_index=[1, 2, 3, 3],
                   t=[0.005, 0.015, 0.021, 0.029])
    q, m, code = measurement_inputs(t_imu, meas, "quaternion", rest)
    np.testing.assert_array_equal(code, [0, MC_TILT | MC_HEADING | MC_REST, MC_INVALID, MC_TILT | MC_HEADING, 0, 0])
    np.testing.assert_array_equal(q[1], [1, 0, 0, 0])
    assert np.isnan(q[2]).all() and np.isnan(q[0]).all()
    # the decoupled model: the second sample has a field direction (no Wahba quaternion), the
    # fourth (which wins at IMU sample 3) none
    _, m, code = measurement_inputs(t_imu, meas, MODELS["decoupled"], rest)
    np.testing.assert_array_equal(code, [0, MC_TILT | MC_HEADING | MC_REST, MC_TILT | MC_HEADING,
                                         MC_TILT | MC_INVALID, 0, 0])
    np.testing.assert_array_equal(m[1], [1, 0, 0, 1.0])  # direction, then the norm ratio
    without = measurement_inputs(t_imu, None, "decoupled", rest)[2]
    np.testing.assert_array_equal(without, MC_TILT | np.where(rest, MC_REST, 0))
    np.testing.assert_array_equal(measurement_inputs(t_imu, None, "quaternion", rest)[2], np.where(rest, MC_REST, 0))
    assert m[3, 3] == 0.98 and np.isnan(m[0]).all()  # the last sample of IMU interval 3 wins
    from attlog.errors import ConfigError

    with pytest.raises(ConfigError, match="measurement_model must be one of quaternion, decoupled"):
        measurement_inputs(t_imu, None, "dcm")
