"""The filter is never locked out by its own overconfidence: a large correction is made on the
rotation itself, the norm pseudo-observation cannot wipe out attitude variance, a gyro at its
rail widens the attitude by what it may have missed, and the filter comes back with a σ that
covered its error meanwhile (hand-derived cases and a simulated saturating flight)."""
from __future__ import annotations

import numpy as np
import pytest

import attlog
from attlog.estimation import _ekf_kernel as kern
from attlog.estimation.ekf_model import decorrelate_radial, measurement_basis, norm_observation
from attlog.geometry.quaternion import quat_multiply, rotvec_to_quat
from attlog.metrics import attitude_errors_deg
from attlog.simulation import simulate


def _turn(axis, deg):
    return rotvec_to_quat(np.radians(deg) * np.asarray(axis, dtype=float))


def _rotate(q0, z, P, *, tilt, heading, r=1e-6):
    x = np.concatenate([q0, np.zeros(3), np.ones(3)])
    basis = np.empty((4, 4))
    measurement_basis(x[:4], np.eye(3), basis)
    kern.rotate_toward(x, P, z, basis, np.array([0.0, 0.0, 1.0]), tilt, heading, r, r, np.empty(4), np.empty(4))
    return x[:4]


def test_a_confident_large_heading_correction_is_the_whole_turn_about_the_vertical():
    q0 = _turn([1, 0, 0], 20.0)  # rolled 20°, heading north
    z = quat_multiply(_turn([0, 0, 1], 150.0), q0)  # the same tilt, heading 150° away
    P = np.eye(10)  # the prediction knows nothing: f = 1
    q = _rotate(q0, z, P, tilt=False, heading=True)
    np.testing.assert_allclose(np.abs(q @ z), 1.0, atol=1e-12)


def test_an_equal_weight_correction_turns_half_way_and_leaves_the_tilt():
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    z = _turn([0, 0, 1], 80.0)
    r = 0.01
    P = np.zeros((10, 10))
    P[:4, :4] = r * np.eye(4)  # along every basis row u (unit): uᵀPu = r, f = ½
    q = _rotate(q0, z, P, tilt=True, heading=True, r=r)
    np.testing.assert_allclose(q, _turn([0, 0, 1], 40.0), atol=1e-12)


def test_a_tilt_correction_is_the_swing_and_keeps_the_heading():
    q0 = _turn([0, 0, 1], 60.0)  # level, heading 60°
    z = quat_multiply(_turn([1, 0, 0], 35.0), q0)  # tilted 35° about north
    q = _rotate(q0, z, np.eye(10), tilt=True, heading=True)
    np.testing.assert_allclose(np.abs(q @ z), 1.0, atol=1e-12)
    q_tilt_only = _rotate(q0, quat_multiply(_turn([0, 0, 1], 90.0), z), np.eye(10), tilt=True, heading=False)
    np.testing.assert_allclose(np.abs(q_tilt_only @ z), 1.0, atol=1e-12)  # the heading part is left alone


def test_norm_observation_cannot_wipe_out_attitude_variance():
    # a huge variance about the vertical, and q a little off the unit sphere after an additive step
    q = _turn([1, 0, 0], 3.0)
    x = np.concatenate([q * 1.001, np.zeros(3), np.ones(3)])
    basis = np.empty((4, 4))
    measurement_basis(q, np.eye(3), basis)
    P = 1e-8 * np.eye(10)
    P[:4, :4] += 0.25 * np.outer(basis[2], basis[2])  # (1 rad)² about D, along the basis at q
    x[:4] += 0.05 * basis[0]  # the additive step: q leaves the tangent plane of P's variance
    h = np.empty(4)
    e = norm_observation(x, h)
    u, K = np.empty(10), np.empty(10)
    decorrelate_radial(P, h, u)
    kern.scalar_update(x, P, h, e, 1e-8, u, K)
    measurement_basis(x[:4] / np.linalg.norm(x[:4]), np.eye(3), basis)
    sigma_d = 2.0 * np.sqrt(basis[2] @ P[:4, :4] @ basis[2])
    assert sigma_d > 0.99  # rad: still about 1, not the 1e-4 the norm's σ would leave
    assert np.all(np.linalg.eigvalsh(P) > -1e-12)


def test_gyro_saturation_widens_sigma_and_the_filter_recovers():
    flight = simulate("saturation", duration=150.0, seed=23)
    est = attlog.run(flight.log)
    r = est.ekf.result
    total, _, _ = attitude_errors_deg(r.q_nb, flight.truth.q_nb)
    assert not np.isnan(r.q_nb).any()
    # after each yaw turn (trajectory.saturation) the filter is back within a few degrees once
    # the accelerometer and the field can be used again (the second turn falls in the flight's
    # 12 s inertial acceleration, when the accelerometer is gated: back soon after it)
    for t0 in (0.3 * 150.0, 0.55 * 150.0, 0.8 * 150.0):
        assert np.min(total[(r.t > t0 + 2.0) & (r.t < t0 + 12.0)]) < 3.0, t0
    assert np.max(total[r.t > 140.0]) < 3.0
    # where the error is large, the filter says so once the run at the rail has ended (during
    # the run σ grows by the rail rate per step only: the run's length is known at its end)
    big = (total > 10.0) & ((r.flags & kern.FLAG_SATURATED) == 0)
    assert big.any()
    three_sigma = 3.0 * np.degrees(np.linalg.norm(r.sigma_att[big], axis=1))
    assert np.mean(total[big] <= three_sigma) > 0.9


@pytest.mark.parametrize("scenario", ["paper-flight", "magnet-pass"])
def test_sigma_covers_the_error_on_held_in_scenarios(scenario):
    flight = simulate(scenario, duration=120.0, seed=31)
    est = attlog.run(flight.log)
    r = est.ekf.result
    total, _, _ = attitude_errors_deg(r.q_nb, flight.truth.q_nb)
    rows = r.t > 30.0
    assert np.sqrt(np.mean(total[rows] ** 2)) < 2.5
    three_sigma = 3.0 * np.degrees(np.linalg.norm(r.sigma_att[rows], axis=1))
    assert np.mean(total[rows] <= three_sigma) > 0.9
