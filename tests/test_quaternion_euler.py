"""Conventions (docs/conventions.md) checked on cases whose answer is known by hand, and scipy as oracle."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from attlog.conventions import C_ENU_NED, Q_ENU_NED, magnetic_reference_ned
from attlog.geometry.euler import euler_to_quat, quat_to_euler
from attlog.geometry.quaternion import (
    dcm_to_quat, quat_angle, quat_conj, quat_multiply, quat_normalize, quat_rotate, quat_slerp, quat_step,
    quat_to_dcm, quat_to_rotvec, rotvec_to_quat,
)


def to_scipy(q):
    return Rotation.from_quat(np.roll(q, -1, axis=-1))  # scipy is scalar-last


def test_yaw_90_maps_body_x_to_east():
    q = euler_to_quat(np.radians([0.0, 0.0, 90.0]))
    np.testing.assert_allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-15)
    np.testing.assert_allclose(quat_rotate(q, [1.0, 0, 0]), [0, 1, 0], atol=1e-15)  # north→east


def test_pitch_up_30_points_nose_up():
    q = euler_to_quat(np.radians([0.0, 30.0, 0.0]))
    nose = quat_rotate(q, [1.0, 0, 0])  # NED: up is −z
    np.testing.assert_allclose(nose, [np.cos(np.radians(30)), 0, -0.5], atol=1e-15)


def test_roll_right_40_drops_right_wing():
    q = euler_to_quat(np.radians([40.0, 0.0, 0.0]))
    wing = quat_rotate(q, [0, 1.0, 0])
    np.testing.assert_allclose(wing, [0, np.cos(np.radians(40)), np.sin(np.radians(40))], atol=1e-15)


def test_hamilton_product_matches_scipy():
    rng = np.random.default_rng(0)
    p = quat_normalize(rng.normal(size=(50, 4)))
    q = quat_normalize(rng.normal(size=(50, 4)))
    ours = quat_multiply(p, q)
    ref = (to_scipy(p) * to_scipy(q)).as_quat()
    ref = np.roll(ref, 1, axis=-1)
    np.testing.assert_allclose(np.abs(np.sum(ours * ref, axis=1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_to_dcm(p), to_scipy(p).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ours, axis=1), 1.0, atol=1e-12)


def test_dcm_round_trip_including_180_degrees():
    rng = np.random.default_rng(1)
    q = quat_normalize(rng.normal(size=(200, 4)))
    q = np.vstack([q, [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0]])
    back = dcm_to_quat(quat_to_dcm(q))
    np.testing.assert_allclose(quat_angle(back, q), 0.0, atol=2e-8)
    C = quat_to_dcm(q)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", C, C), np.broadcast_to(np.eye(3), C.shape), atol=1e-12)


def test_rotvec_round_trip_and_small_angles():
    rng = np.random.default_rng(2)
    rv = rng.normal(size=(100, 3))
    rv = rv / np.linalg.norm(rv, axis=1, keepdims=True) * rng.uniform(0, np.pi - 1e-3, size=(100, 1))
    np.testing.assert_allclose(quat_to_rotvec(rotvec_to_quat(rv)), rv, atol=1e-10)
    tiny = np.array([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(rotvec_to_quat(tiny), [1, 0.5e-9, -1e-9, 1.5e-9], atol=1e-18)


def test_exact_step_is_body_frame_rotation():
    # constant body rate about z for 1 s at 90°/s from identity: yaw 90°
    q = np.array([1.0, 0, 0, 0])
    for _ in range(100):
        q = quat_step(q, [0, 0, np.pi / 2], 0.01)
    np.testing.assert_allclose(np.degrees(quat_to_euler(q)), [0, 0, 90], atol=1e-10)
    # pitched up 90°, body z points north: a body-z rate turns about north (body rates act on the right)
    q0 = euler_to_quat(np.radians([0.0, 90.0 - 1e-7, 0.0]))
    q1 = quat_step(q0, [0, 0, 0.1], 1.0)
    axis_n = quat_to_rotvec(quat_multiply(q1, quat_conj(q0)))  # world-frame increment
    np.testing.assert_allclose(axis_n / np.linalg.norm(axis_n), [1, 0, 0], atol=1e-6)  # body z points north


def test_euler_round_trip_away_from_lock():
    rng = np.random.default_rng(3)
    e = np.column_stack([rng.uniform(-np.pi, np.pi, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(-np.pi, np.pi, 500)])
    np.testing.assert_allclose(quat_to_euler(euler_to_quat(e)), e, atol=1e-10)
    ref = to_scipy(euler_to_quat(e)).as_euler("ZYX")[:, ::-1]
    np.testing.assert_allclose(quat_to_euler(euler_to_quat(e)), ref, atol=1e-9)


@pytest.mark.parametrize("pitch_deg", [90.0, -90.0])
def test_euler_at_gimbal_lock_is_finite_and_represents_the_attitude(pitch_deg):
    q = euler_to_quat(np.radians([25.0, pitch_deg, 70.0]))
    e = quat_to_euler(q)
    assert np.all(np.isfinite(e))
    assert np.degrees(e[1]) == pytest.approx(pitch_deg, abs=1e-6)
    assert e[0] == 0.0
    np.testing.assert_allclose(quat_angle(euler_to_quat(e), q), 0.0, atol=1e-7)


def test_yaw_wraps_into_half_open_interval():
    e = quat_to_euler(euler_to_quat(np.radians([0.0, 0.0, 180.0])))
    assert np.degrees(e[2]) == pytest.approx(180.0)


def test_enu_ned_constants_agree():
    np.testing.assert_allclose(quat_to_dcm(Q_ENU_NED), C_ENU_NED, atol=1e-15)
    np.testing.assert_allclose(C_ENU_NED @ [1.0, 0, 0], [0, 1, 0])  # north is ENU y
    np.testing.assert_allclose(C_ENU_NED @ [0, 0, 1.0], [0, 0, -1])  # down is ENU −z


def test_magnetic_reference_hand_case():
    np.testing.assert_allclose(magnetic_reference_ned(90.0), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(magnetic_reference_ned(0.0, 90.0), [0, 1, 0], atol=1e-15)


def test_slerp_midpoint():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = euler_to_quat(np.radians([0, 0, 90.0]))
    mid = quat_slerp(np.array([0.5, 2.0]), np.array([0.0, 1.0]), np.vstack([q0, -q1]))
    np.testing.assert_allclose(np.abs(mid[0] @ euler_to_quat(np.radians([0, 0, 45.0]))), 1.0, atol=1e-12)
    assert np.all(np.isnan(mid[1]))
