"""Tests of attlog.estimation.wahba (TRIAD, optimised TRIAD, Davenport q-method, accel + mag)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from attlog.conventions import STANDARD_GRAVITY, magnetic_reference_ned
from attlog.geometry.quaternion import (
    dcm_to_quat,
    quat_conj,
    quat_multiply,
    quat_rotate,
    quat_to_dcm,
)
from attlog.estimation.wahba import (
    ACCEL_MAG_METHODS,
    DEFAULT_ACCEL_MAG_METHOD,
    SIGMA_GRAVITY_RAD,
    SIGMA_MAG_RAD,
    accel_mag_quaternion,
    davenport,
    improved_triad,
    triad,
    wahba_loss,
)

G = STANDARD_GRAVITY
DIP = np.radians(60.0)
M_REF = magnetic_reference_ned(60.0)
SOLVERS = [triad, improved_triad, davenport]
SOLVER_IDS = ["triad", "improved_triad", "davenport"]


def scipy_to_q(rot: Rotation) -> np.ndarray:
    """scipy (scalar last) → attlog (scalar first, w ≥ 0)."""
    q = np.atleast_2d(rot.as_quat())[:, [3, 0, 1, 2]]
    return np.where(q[:, :1] < 0, -q, q)


def random_case(n: int, seed: int, min_angle_deg: float = 20.0):
    """Random attitudes (scipy oracle) and two reference vectors per sample, separated by at
    least min_angle_deg from parallel/anti-parallel, with arbitrary lengths; body vectors exact."""
    rng = np.random.default_rng(seed)
    rot = Rotation.random(n, random_state=seed)
    v1_n = rng.standard_normal((n, 3))
    v2_n = rng.standard_normal((n, 3))
    u1 = v1_n / np.linalg.norm(v1_n, axis=1, keepdims=True)
    u2 = v2_n / np.linalg.norm(v2_n, axis=1, keepdims=True)
    sin = np.linalg.norm(np.cross(u1, u2), axis=1)
    keep = sin > np.sin(np.radians(min_angle_deg))
    rot, v1_n, v2_n = rot[keep], v1_n[keep] * rng.uniform(0.1, 10, (keep.sum(), 1)), v2_n[keep] * 50.0
    v1_b = rot.inv().apply(v1_n)
    v2_b = rot.inv().apply(v2_n)
    return rot, v1_b, v2_b, v1_n, v2_n


def assert_unit_positive(q: np.ndarray) -> None:
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-14)
    assert np.all(q[..., 0] >= 0)


@pytest.fixture
def no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


# --------------------------------------------------------------------------- exact recovery


@pytest.mark.parametrize("solver", SOLVERS, ids=SOLVER_IDS)
def test_recovers_random_rotation_batch(solver, no_warnings):
    rot, v1_b, v2_b, v1_n, v2_n = random_case(2000, seed=1)
    q, valid = solver(v1_b, v2_b, v1_n, v2_n)
    assert q.shape == (len(rot), 4) and valid.shape == (len(rot),)
    assert valid.all()
    assert_unit_positive(q)
    np.testing.assert_allclose(quat_to_dcm(q), rot.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(q, scipy_to_q(rot), atol=1e-12)


@pytest.mark.parametrize("solver", SOLVERS, ids=SOLVER_IDS)
def test_recovers_random_rotation_single(solver, no_warnings):
    rot, v1_b, v2_b, v1_n, v2_n = random_case(50, seed=2)
    for i in range(len(rot)):
        q, valid = solver(v1_b[i], v2_b[i], v1_n[i], v2_n[i])
        assert q.shape == (4,) and valid.shape == () and bool(valid)
        np.testing.assert_allclose(q, scipy_to_q(rot[i])[0], atol=1e-12)


@pytest.mark.parametrize("solver", SOLVERS, ids=SOLVER_IDS)
def test_reference_vectors_broadcast_against_batch(solver):
    rot = Rotation.random(300, random_state=3)
    r1, r2 = np.array([0.0, 0.0, 1.0]), M_REF
    q, valid = solver(rot.inv().apply(r1), rot.inv().apply(r2), r1, r2)
    assert q.shape == (300, 4) and valid.all()
    np.testing.assert_allclose(q, scipy_to_q(rot), atol=1e-12)


@pytest.mark.parametrize("solver", SOLVERS, ids=SOLVER_IDS)
def test_multi_dimensional_batch(solver):
    rot, v1_b, v2_b, v1_n, v2_n = random_case(400, seed=4)
    m = (len(rot) // 4) * 4
    shape = (4, m // 4, 3)
    q, valid = solver(*(v[:m].reshape(shape) for v in (v1_b, v2_b, v1_n, v2_n)))
    assert q.shape == (4, m // 4, 4) and valid.shape == (4, m // 4)
    np.testing.assert_allclose(q.reshape(-1, 4), scipy_to_q(rot[:m]), atol=1e-12)


@pytest.mark.parametrize("method", ACCEL_MAG_METHODS)
def test_accel_mag_recovers_random_rotation(method, no_warnings):
    rot = Rotation.random(1000, random_state=5)
    f_b = rot.inv().apply([0.0, 0.0, -G])
    m_b = rot.inv().apply(48.0 * M_REF)  # µT: magnitude is irrelevant
    q, valid = accel_mag_quaternion(f_b, m_b, M_REF, method=method)
    assert valid.all()
    np.testing.assert_allclose(q, scipy_to_q(rot), atol=1e-12)


# --------------------------------------------------------------------------- degenerate input

BAD_PAIRS = {
    "parallel": ([0.0, 0.0, 1.0], [0.0, 0.0, 3.0]),
    "anti-parallel": ([0.0, 0.0, 1.0], [0.0, 0.0, -2.0]),
    "nearly parallel": ([0.0, 0.0, 1.0], [1e-5, 0.0, 1.0]),
    "zero v1": ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
    "zero v2": ([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]),
    "nan": ([np.nan, 0.0, 1.0], [1.0, 0.0, 0.0]),
    "inf": ([0.0, 0.0, 1.0], [np.inf, 0.0, 0.0]),
}


@pytest.mark.parametrize("solver", SOLVERS, ids=SOLVER_IDS)
@pytest.mark.parametrize("side", ["body", "reference"])
@pytest.mark.parametrize("case", list(BAD_PAIRS))
def test_degenerate_rows_are_nan_and_invalid(solver, side, case, no_warnings):
    good1, good2 = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.5])
    bad1, bad2 = (np.array(v) for v in BAD_PAIRS[case])
    # a batch of 3: the bad row in the middle, good rows around it
    v1 = np.stack([good1, bad1, good1])
    v2 = np.stack([good2, bad2, good2])
    g1 = np.stack([good1] * 3)
    g2 = np.stack([good2] * 3)
    args = (v1, v2, g1, g2) if side == "body" else (g1, g2, v1, v2)
    q, valid = solver(*args)
    assert valid.tolist() == [True, False, True]
    assert np.all(np.isnan(q[1]))
    np.testing.assert_allclose(q[[0, 2]], [[1.0, 0, 0, 0]] * 2, atol=1e-13)
    # and as a single sample
    single = (bad1, bad2, good1, good2) if side == "body" else (good1, good2, bad1, bad2)
    q1, valid1 = solver(*single)
    assert q1.shape == (4,) and not bool(valid1) and np.all(np.isnan(q1))


@pytest.mark.parametrize("method", ACCEL_MAG_METHODS)
def test_accel_mag_degenerate(method, no_warnings):
    f_b = np.array([[0, 0, -G], [0, 0, 0], [np.nan, 0, -G], [0, 0, -G], [0, 0, -G]])
    m_b = np.array([[1.0, 0, 1], [1.0, 0, 1], [1.0, 0, 1], [0, 0, 5.0], [0, 0, 0]])
    q, valid = accel_mag_quaternion(f_b, m_b, M_REF, method=method)
    assert valid.tolist() == [True, False, False, False, False]
    assert np.all(np.isnan(q[1:])) and np.all(np.isfinite(q[0]))


def test_huge_and_tiny_vectors_are_fine(no_warnings):
    rot, v1_b, v2_b, v1_n, v2_n = random_case(100, seed=6)
    for solver in SOLVERS:
        q, valid = solver(v1_b * 1e200, v2_b * 1e-200, v1_n * 1e-300, v2_n * 1e300)
        assert valid.all()
        np.testing.assert_allclose(q, scipy_to_q(rot), atol=1e-12)


def test_bad_arguments_raise():
    v = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    with pytest.raises(ValueError):
        accel_mag_quaternion([0, 0, -G], [1, 0, 1], M_REF, method="quest")
    with pytest.raises(ValueError):
        improved_triad(*v, *v, sigma1=0.0, sigma2=0.0)
    with pytest.raises(ValueError):
        improved_triad(*v, *v, sigma1=-1.0)
    with pytest.raises(ValueError):
        davenport(*v, *v, w1=0.0)
    with pytest.raises(ValueError):
        davenport(*v, *v, w2=np.nan)
    with pytest.raises(ValueError):
        triad([1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, 1.0])


# --------------------------------------------------------------------------- hand cases


@pytest.mark.parametrize("method", ACCEL_MAG_METHODS)
def test_level_north_at_rest_is_identity(method):
    m_b = np.array([np.cos(DIP), 0.0, np.sin(DIP)])
    q, valid = accel_mag_quaternion([0.0, 0.0, -G], m_b, M_REF, method=method)
    assert bool(valid)
    np.testing.assert_allclose(q, [1.0, 0.0, 0.0, 0.0], atol=1e-13)


@pytest.mark.parametrize("method", ACCEL_MAG_METHODS)
def test_yaw_90_body_x_east(method):
    # heading east: the field (north, down) appears to the body's left (−y) and down
    m_b = np.array([0.0, -np.cos(DIP), np.sin(DIP)])
    q, valid = accel_mag_quaternion([0.0, 0.0, -G], m_b, M_REF, method=method)
    c = np.cos(np.radians(45.0))
    np.testing.assert_allclose(q, [c, 0.0, 0.0, c], atol=1e-13)
    np.testing.assert_allclose(quat_rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-13)


@pytest.mark.parametrize("method", ACCEL_MAG_METHODS)
def test_gravity_sign_convention(method):
    # nose up 30°, heading north: specific force has +g sin θ on x (f_b = C_bn (−g_n))
    th = np.radians(30.0)
    f_b = np.array([G * np.sin(th), 0.0, -G * np.cos(th)])
    m_n = M_REF
    c_bn = np.array([[np.cos(th), 0, -np.sin(th)], [0, 1, 0], [np.sin(th), 0, np.cos(th)]])
    m_b = c_bn @ m_n
    q, valid = accel_mag_quaternion(f_b, m_b, m_n, method=method)
    np.testing.assert_allclose(q, [np.cos(th / 2), 0.0, np.sin(th / 2), 0.0], atol=1e-14)
    # feeding the gravity vector (+g down) instead of specific force turns the board upside down
    q_wrong, _ = accel_mag_quaternion([0.0, 0.0, G], [np.cos(DIP), 0, -np.sin(DIP)], m_n, method=method)
    np.testing.assert_allclose(q_wrong, [0.0, 1.0, 0.0, 0.0], atol=1e-14)


@pytest.mark.parametrize("method", ACCEL_MAG_METHODS)
def test_relative_reference_frame(method):
    rng = np.random.default_rng(7)
    q0 = scipy_to_q(Rotation.random(random_state=8))[0]  # start-up attitude (unknown to the user)
    q = scipy_to_q(Rotation.random(200, random_state=9))
    f_b0 = quat_rotate(quat_conj(q0), [0.0, 0.0, -G])
    m_b0 = quat_rotate(quat_conj(q0), M_REF)
    f_b = quat_rotate(quat_conj(q), [0.0, 0.0, -G])
    m_b = quat_rotate(quat_conj(q), M_REF) * rng.uniform(0.5, 2, (200, 1))
    q_rel, valid = accel_mag_quaternion(f_b, m_b, m_b0, method=method, g_ref_n=-f_b0)
    assert valid.all()
    expected = quat_multiply(quat_conj(q0), q)
    expected = np.where(expected[:, :1] < 0, -expected, expected)
    np.testing.assert_allclose(q_rel, expected, atol=1e-12)
    # at start-up the relative attitude is the identity
    q_start, _ = accel_mag_quaternion(f_b0, m_b0, m_b0, method=method, g_ref_n=-f_b0)
    np.testing.assert_allclose(q_start, [1.0, 0, 0, 0], atol=1e-13)


def test_default_method():
    assert DEFAULT_ACCEL_MAG_METHOD == "triad"
    rng = np.random.default_rng(10)
    f_b = rng.standard_normal((50, 3))
    m_b = rng.standard_normal((50, 3))
    q_default, _ = accel_mag_quaternion(f_b, m_b, M_REF)
    q_triad, _ = accel_mag_quaternion(f_b, m_b, M_REF, method="triad")
    np.testing.assert_array_equal(q_default, q_triad)


# --------------------------------------------------------------------------- noisy data


def noisy_case(n: int, seed: int, s1: float = 0.02, s2: float = 0.05):
    rng = np.random.default_rng(seed)
    rot, v1_b, v2_b, v1_n, v2_n = random_case(n, seed)
    v1_b = v1_b / np.linalg.norm(v1_b, axis=1, keepdims=True) + s1 * rng.standard_normal(v1_b.shape)
    v2_b = v2_b / np.linalg.norm(v2_b, axis=1, keepdims=True) + s2 * rng.standard_normal(v2_b.shape)
    return rot, v1_b, v2_b, v1_n, v2_n


def test_triad_matches_anchor_exactly():
    _, v1_b, v2_b, v1_n, v2_n = noisy_case(500, seed=11)
    q, _ = triad(v1_b, v2_b, v1_n, v2_n)
    u1_b = v1_b / np.linalg.norm(v1_b, axis=1, keepdims=True)
    u1_n = v1_n / np.linalg.norm(v1_n, axis=1, keepdims=True)
    np.testing.assert_allclose(quat_rotate(q, u1_b), u1_n, atol=1e-13)
    # the body plane normal goes onto the reference plane normal
    nb = np.cross(v1_b, v2_b)
    nn = np.cross(v1_n, v2_n)
    nb /= np.linalg.norm(nb, axis=1, keepdims=True)
    nn /= np.linalg.norm(nn, axis=1, keepdims=True)
    np.testing.assert_allclose(quat_rotate(q, nb), nn, atol=1e-13)


@pytest.mark.parametrize("sigmas", [(0.01, 0.03), (0.2, 0.1), (1.0, 1.0)])
def test_improved_triad_is_polar_factor_of_weighted_mean(sigmas):
    s1, s2 = sigmas
    _, v1_b, v2_b, v1_n, v2_n = noisy_case(500, seed=12, s1=0.1, s2=0.2)
    q, valid = improved_triad(v1_b, v2_b, v1_n, v2_n, sigma1=s1, sigma2=s2)
    assert valid.all()
    c1 = quat_to_dcm(triad(v1_b, v2_b, v1_n, v2_n)[0])
    c2 = quat_to_dcm(triad(v2_b, v1_b, v2_n, v1_n)[0])
    m = (s2**2 * c1 + s1**2 * c2) / (s1**2 + s2**2)
    u, _, vt = np.linalg.svd(m)
    d = np.ones((len(m), 3))
    d[:, 2] = np.linalg.det(u @ vt)
    polar = (u * d[:, None, :]) @ vt
    np.testing.assert_allclose(q, dcm_to_quat(polar), atol=1e-12)


def test_improved_triad_limits_are_the_two_triads():
    _, v1_b, v2_b, v1_n, v2_n = noisy_case(300, seed=13)
    q1, _ = triad(v1_b, v2_b, v1_n, v2_n)
    q2, _ = triad(v2_b, v1_b, v2_n, v1_n)
    np.testing.assert_allclose(improved_triad(v1_b, v2_b, v1_n, v2_n, sigma1=0.0, sigma2=1.0)[0], q1, atol=1e-14)
    np.testing.assert_allclose(improved_triad(v1_b, v2_b, v1_n, v2_n, sigma1=1.0, sigma2=0.0)[0], q2, atol=1e-14)


def test_improved_triad_equals_davenport_with_inverse_variance_weights():
    # for two vectors the optimal attitude maps the body plane normal onto the reference one
    # and splits the in-plane mismatch exactly as the optimised TRIAD does
    s1, s2 = 0.02, 0.05
    _, v1_b, v2_b, v1_n, v2_n = noisy_case(1000, seed=14, s1=s1, s2=s2)
    qi, _ = improved_triad(v1_b, v2_b, v1_n, v2_n, sigma1=s1, sigma2=s2)
    qd, _ = davenport(v1_b, v2_b, v1_n, v2_n, w1=1 / s1**2, w2=1 / s2**2)
    np.testing.assert_allclose(qi, qd, atol=1e-10)


def test_davenport_minimises_wahba_loss():
    w1, w2 = 0.8, 0.2
    rot, v1_b, v2_b, v1_n, v2_n = noisy_case(2000, seed=15, s1=0.05, s2=0.2)
    loss = {}
    loss["davenport"] = wahba_loss(davenport(v1_b, v2_b, v1_n, v2_n, w1=w1, w2=w2)[0], v1_b, v2_b, v1_n, v2_n, w1, w2)
    loss["triad"] = wahba_loss(triad(v1_b, v2_b, v1_n, v2_n)[0], v1_b, v2_b, v1_n, v2_n, w1, w2)
    loss["triad2"] = wahba_loss(triad(v2_b, v1_b, v2_n, v1_n)[0], v1_b, v2_b, v1_n, v2_n, w1, w2)
    for s in [(0.05, 0.2), (1.0, 0.1), SIGMA_GRAVITY_RAD, SIGMA_MAG_RAD]:
        s1, s2 = s if isinstance(s, tuple) else (s, 2 * s)
        q, _ = improved_triad(v1_b, v2_b, v1_n, v2_n, sigma1=s1, sigma2=s2)
        loss[f"improved{s}"] = wahba_loss(q, v1_b, v2_b, v1_n, v2_n, w1, w2)
    loss["truth"] = wahba_loss(scipy_to_q(rot), v1_b, v2_b, v1_n, v2_n, w1, w2)
    # small random perturbations of the optimum
    rng = np.random.default_rng(16)
    q_opt = davenport(v1_b, v2_b, v1_n, v2_n, w1=w1, w2=w2)[0]
    for k in range(3):
        dq = Rotation.from_rotvec(1e-3 * rng.standard_normal((len(q_opt), 3)))
        loss[f"perturbed{k}"] = wahba_loss(quat_multiply(q_opt, scipy_to_q(dq)), v1_b, v2_b, v1_n, v2_n, w1, w2)
    for name, other in loss.items():
        assert np.all(loss["davenport"] <= other + 1e-12), name
    # and the matching optimised TRIAD reaches the same minimum
    qi, _ = improved_triad(v1_b, v2_b, v1_n, v2_n, sigma1=np.sqrt(1 / w1), sigma2=np.sqrt(1 / w2))
    np.testing.assert_allclose(wahba_loss(qi, v1_b, v2_b, v1_n, v2_n, w1, w2), loss["davenport"], atol=1e-13)


def test_tilt_is_independent_of_magnetometer_with_triad():
    # the default method: a magnetometer error changes heading only, never the gravity direction
    rot = Rotation.random(500, random_state=17)
    f_b = rot.inv().apply([0.0, 0.0, -G])
    m_b = rot.inv().apply(M_REF)
    m_bad = Rotation.from_rotvec(np.radians(10.0) * np.random.default_rng(18).standard_normal((500, 3))).apply(m_b)
    q, valid = accel_mag_quaternion(f_b, m_bad, M_REF)
    assert valid.all()
    down_b_est = quat_rotate(quat_conj(q), [0.0, 0.0, 1.0])
    np.testing.assert_allclose(down_b_est, -f_b / G, atol=1e-13)
