"""Wahba solvers: attitude from two vector observations (docs/wahba.md).

Every solver takes two direction vectors measured in the body frame (v1_b, v2_b) and the same
two directions known in the reference frame (v1_n, v2_n), and returns ``(q_nb, valid)``:

* ``q_nb`` (..., 4): unit quaternion, Hamilton, scalar first, w ≥ 0, rotating body vectors into
  the reference frame (v_n = R(q_nb) v_b);
* ``valid`` (...,) bool.

Inputs have shape (..., 3) and broadcast against each other (a single reference vector of
shape (3,) against a batch (n, 3) of measurements, for instance). Only directions matter: the
vectors need not be unit. A row whose vectors are zero, not finite, or (nearly) parallel or
anti-parallel in either frame (sine of their angle below ``MIN_SIN_ANGLE``) comes back as NaN
with valid=False; no exception is raised and no floating-point warning is emitted for it.

Solvers:

* :func:`triad` — classic TRIAD, the first vector trusted exactly (Black 1964).
* :func:`improved_triad` — optimised TRIAD (Bar-Itzhack & Harman 1997): both TRIAD solutions
  blended with variance weights and re-orthonormalised (in closed form).
* :func:`davenport` — Davenport's q-method, the optimal solution of Wahba's problem.
* :func:`accel_mag_quaternion` — the accelerometer + magnetometer attitude used by the EKF.
"""
from __future__ import annotations

import numpy as np

from ..geometry.quaternion import dcm_to_quat, quat_conj, quat_multiply, quat_positive, quat_rotate

__all__ = [
    "MIN_SIN_ANGLE",
    "SIGMA_GRAVITY_RAD",
    "SIGMA_MAG_RAD",
    "ACCEL_MAG_METHODS",
    "DEFAULT_ACCEL_MAG_METHOD",
    "triad",
    "improved_triad",
    "davenport",
    "accel_mag_quaternion",
    "wahba_loss",
]

#: Two vectors are treated as parallel when the sine of their angle is below this
#: (about 0.06°): the rotation about them is then undetermined (or dominated by noise).
MIN_SIN_ANGLE = 1e-3

#: Default 1σ direction error (rad, per axis) of the gravity direction from the accelerometer:
#: 350 µg/√Hz over a 50 Hz bandwidth is about 2.5 mg per axis, i.e. 2.5e-3 rad ≈ 0.15°.
SIGMA_GRAVITY_RAD = float(np.radians(0.15))

#: Default 1σ direction error (rad, per axis) of the magnetometer field direction after hard/soft
#: iron calibration: 1°, the pessimistic end of the 0.5–1° that a calibrated low-cost
#: magnetometer reaches (local disturbances make it worse, never better).
SIGMA_MAG_RAD = float(np.radians(1.0))

#: Methods accepted by :func:`accel_mag_quaternion`.
ACCEL_MAG_METHODS = ("triad", "improved", "davenport")

#: Default method of :func:`accel_mag_quaternion`, chosen from benchmarks/bench_wahba.py
#: (docs/wahba.md): TRIAD anchored on gravity keeps tilt free of magnetometer error.
DEFAULT_ACCEL_MAG_METHOD = "triad"


# --------------------------------------------------------------------------- helpers


def _prepare(*vectors: np.ndarray) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """Broadcast (..., 3) inputs together and flatten them to (n, 3) float arrays."""
    arrs = [np.asarray(v, dtype=float) for v in vectors]
    for a in arrs:
        if a.ndim == 0 or a.shape[-1] != 3:
            raise ValueError(f"vectors must have shape (..., 3), got {a.shape}")
    arrs = np.broadcast_arrays(*arrs)
    batch = arrs[0].shape[:-1]
    return batch, [np.ascontiguousarray(a.reshape(-1, 3)) for a in arrs]


def _finish(batch: tuple[int, ...], q: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NaN the invalid rows and restore the broadcast batch shape."""
    q = np.where(valid[:, None], q, np.nan)
    return q.reshape(batch + (4,)), valid.reshape(batch)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors of (n, 3) rows and a mask of rows that were finite and non-zero.

    Rows are scaled by their largest component first, so that neither huge nor tiny (but
    non-zero) vectors overflow or underflow in the norm. Bad rows come back as NaN.
    """
    finite = np.all(np.isfinite(v), axis=-1)
    scale = np.max(np.abs(np.where(finite[:, None], v, 0.0)), axis=-1)
    ok = finite & (scale > 0)
    s = np.where(ok, scale, 1.0)[:, None]
    w = np.where(ok[:, None], v, 0.0) / s
    n = np.sqrt(np.sum(w * w, axis=-1))
    u = w / np.where(ok, n, 1.0)[:, None]
    return np.where(ok[:, None], u, np.nan), ok


def _pair(a: np.ndarray, b: np.ndarray, min_sin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit a, unit b, unit normal (a × b)/|a × b| and a validity mask for (n, 3) rows."""
    ua, oka = _unit(a)
    ub, okb = _unit(b)
    c = np.cross(ua, ub)
    s = np.sqrt(np.sum(c * c, axis=-1))
    ok = oka & okb & (s > min_sin)  # False for NaN s too
    normal = c / np.where(ok, s, 1.0)[:, None]
    return ua, ub, np.where(ok[:, None], normal, np.nan), ok


def _triad_dcm(a_b: np.ndarray, n_b: np.ndarray, a_n: np.ndarray, n_n: np.ndarray) -> np.ndarray:
    """C_nb = [a_n, n_n, a_n × n_n] · [a_b, n_b, a_b × n_b]ᵀ for unit anchors a and unit normals n."""
    m_b = np.stack([a_b, n_b, np.cross(a_b, n_b)], axis=-1)  # columns
    m_n = np.stack([a_n, n_n, np.cross(a_n, n_n)], axis=-1)
    return m_n @ np.swapaxes(m_b, -1, -2)


def _safe_dcm_to_quat(c: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """dcm_to_quat with invalid rows replaced by the identity (no NaN enters the math)."""
    c = np.where(ok[:, None, None], c, np.eye(3))
    return dcm_to_quat(c)


def _check_positive(name: str, value: float, allow_zero: bool) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        need = "finite and >= 0" if allow_zero else "finite and > 0"
        raise ValueError(f"{name} must be {need}, got {value!r}")
    return v


def wahba_loss(
    q_nb: np.ndarray,
    v1_b: np.ndarray,
    v2_b: np.ndarray,
    v1_n: np.ndarray,
    v2_n: np.ndarray,
    w1: float = 1.0,
    w2: float = 1.0,
) -> np.ndarray:
    """Wahba 1965 loss ½ Σ wᵢ ‖v̂ᵢ_n − R(q) v̂ᵢ_b‖² over unit-normalised vectors (NaN where invalid)."""
    q = np.asarray(q_nb, dtype=float)
    vs = [np.asarray(v, dtype=float) for v in (v1_b, v2_b, v1_n, v2_n)]
    batch = np.broadcast_shapes(q.shape[:-1], *(v.shape[:-1] for v in vs))
    q = np.broadcast_to(q, batch + (4,)).reshape(-1, 4)
    b1, b2, r1, r2 = (_unit(np.broadcast_to(v, batch + (3,)).reshape(-1, 3))[0] for v in vs)
    with np.errstate(invalid="ignore"):
        e1 = r1 - quat_rotate(q, b1)
        e2 = r2 - quat_rotate(q, b2)
        loss = 0.5 * (w1 * np.sum(e1 * e1, axis=-1) + w2 * np.sum(e2 * e2, axis=-1))
    return loss.reshape(batch)


# --------------------------------------------------------------------------- solvers


def triad(
    v1_b: np.ndarray,
    v2_b: np.ndarray,
    v1_n: np.ndarray,
    v2_n: np.ndarray,
    *,
    min_sin: float = MIN_SIN_ANGLE,
) -> tuple[np.ndarray, np.ndarray]:
    """TRIAD (Black 1964; Shuster & Oh 1981): v1 is matched exactly, v2 only fixes the rotation about v1."""
    from ._wahba_kernel import triad_rows  # numba: estimation.config imports this module, and info does not need numba

    batch, rows = _prepare(v1_b, v2_b, v1_n, v2_n)
    b1, b2, r1, r2 = (np.array(a, order="C") for a in rows)  # own, writeable copies (no broadcast views)
    q = np.empty((b1.shape[0], 4))
    ok = np.empty(b1.shape[0], dtype=bool)
    triad_rows(b1, b2, r1, r2, float(min_sin), q, ok)  # compiled: the rows of _triad_dcm + dcm_to_quat
    return _finish(batch, q, ok)


def improved_triad(
    v1_b: np.ndarray,
    v2_b: np.ndarray,
    v1_n: np.ndarray,
    v2_n: np.ndarray,
    sigma1: float = SIGMA_GRAVITY_RAD,
    sigma2: float = SIGMA_MAG_RAD,
    *,
    min_sin: float = MIN_SIN_ANGLE,
) -> tuple[np.ndarray, np.ndarray]:
    """Optimised TRIAD (Bar-Itzhack & Harman 1997): (σ2² C₁ + σ1² C₂)/(σ1² + σ2²), orthonormalised exactly.

    C₁ is TRIAD anchored on v1, C₂ TRIAD anchored on v2. The polar factor of their weighted mean
    is computed in closed form (docs/wahba.md): both share the plane normal, so C₁ᵀC₂ is a turn δ
    about the body normal and the blend is C₁ turned by φ = atan2(a₂ sin δ, a₁ + a₂ cos δ) about
    it. Defaults σ1, σ2 are for v1 = gravity (accelerometer) and v2 = magnetic field.
    """
    s1 = _check_positive("sigma1", sigma1, allow_zero=True)
    s2 = _check_positive("sigma2", sigma2, allow_zero=True)
    if s1 == 0 and s2 == 0:
        raise ValueError("sigma1 and sigma2 cannot both be zero")
    a1 = s2 * s2 / (s1 * s1 + s2 * s2)
    a2 = s1 * s1 / (s1 * s1 + s2 * s2)
    batch, (b1, b2, r1, r2) = _prepare(v1_b, v2_b, v1_n, v2_n)
    with np.errstate(all="ignore"):
        ub1, ub2, nb, okb = _pair(b1, b2, min_sin)
        ur1, ur2, nr, okr = _pair(r1, r2, min_sin)
        ok = okb & okr
        # Same normals in both TRIADs (the sign of the normal cancels in the product).
        q1 = _safe_dcm_to_quat(_triad_dcm(ub1, nb, ur1, nr), ok)
        q2 = _safe_dcm_to_quat(_triad_dcm(ub2, nb, ur2, nr), ok)
        # d = q1* ⊗ q2 = [cos δ/2, sin δ/2 · n_b]; |δ| < π, so the w ≥ 0 representative is unique.
        d = quat_positive(quat_multiply(quat_conj(q1), q2))
        half_delta = np.arctan2(np.sqrt(np.sum(d[:, 1:] ** 2, axis=-1)), d[:, 0])
        delta = 2.0 * half_delta
        phi = np.arctan2(a2 * np.sin(delta), a1 + a2 * np.cos(delta))
        # Correction turn [cos φ/2, sin φ/2 · axis]; write the axis part as k·d_v with
        # k = sin(φ/2)/sin(δ/2), whose limit for δ → 0 is a2 (φ ≈ a2 δ).
        sin_half = np.sin(half_delta)
        tiny = sin_half < 1e-12
        k = np.where(tiny, a2, np.sin(0.5 * phi) / np.where(tiny, 1.0, sin_half))
        corr = np.concatenate([np.cos(0.5 * phi)[:, None], k[:, None] * d[:, 1:]], axis=-1)
        corr = corr / np.linalg.norm(corr, axis=-1, keepdims=True)
        q = quat_positive(quat_multiply(q1, corr))
    return _finish(batch, q, ok)


def davenport(
    v1_b: np.ndarray,
    v2_b: np.ndarray,
    v1_n: np.ndarray,
    v2_n: np.ndarray,
    w1: float = SIGMA_MAG_RAD**2 / (SIGMA_GRAVITY_RAD**2 + SIGMA_MAG_RAD**2),
    w2: float = SIGMA_GRAVITY_RAD**2 / (SIGMA_GRAVITY_RAD**2 + SIGMA_MAG_RAD**2),
    *,
    min_sin: float = MIN_SIN_ANGLE,
) -> tuple[np.ndarray, np.ndarray]:
    """Davenport q-method (Davenport 1968; Wahba 1965): eigenvector of the largest eigenvalue of K(B).

    Minimises ½ Σ wᵢ ‖v̂ᵢ_n − R(q) v̂ᵢ_b‖² over unit-normalised vectors; with B = Σ wᵢ v̂ᵢ_n v̂ᵢ_bᵀ,
    z = Σ wᵢ v̂ᵢ_b × v̂ᵢ_n, K = [[tr B, zᵀ], [z, B + Bᵀ − tr B · I]] and q_nb (Hamilton, scalar
    first) maximises qᵀKq. Default weights are the inverse variances of the accelerometer
    gravity direction (v1) and magnetic field direction (v2), normalised to sum to one.
    """
    w1 = _check_positive("w1", w1, allow_zero=False)
    w2 = _check_positive("w2", w2, allow_zero=False)
    batch, (b1, b2, r1, r2) = _prepare(v1_b, v2_b, v1_n, v2_n)
    with np.errstate(all="ignore"):
        ub1, ub2, _, okb = _pair(b1, b2, min_sin)
        ur1, ur2, _, okr = _pair(r1, r2, min_sin)
        ok = okb & okr
        z0 = np.zeros_like(ub1)
        ub1, ub2, ur1, ur2 = (np.where(ok[:, None], x, z0) for x in (ub1, ub2, ur1, ur2))
        B = w1 * ur1[:, :, None] * ub1[:, None, :] + w2 * ur2[:, :, None] * ub2[:, None, :]
        z = w1 * np.cross(ub1, ur1) + w2 * np.cross(ub2, ur2)
        tr = np.trace(B, axis1=1, axis2=2)
        K = np.empty((B.shape[0], 4, 4))
        K[:, 0, 0] = tr
        K[:, 0, 1:] = z
        K[:, 1:, 0] = z
        K[:, 1:, 1:] = B + np.swapaxes(B, 1, 2) - tr[:, None, None] * np.eye(3)
        K[~ok] = np.diag([1.0, 0.0, 0.0, 0.0])  # placeholder for invalid rows
        _, vecs = np.linalg.eigh(K)
        q = vecs[:, :, -1]
        q = quat_positive(q / np.linalg.norm(q, axis=-1, keepdims=True))
    return _finish(batch, q, ok)


# --------------------------------------------------------------------------- accel + mag

def accel_mag_quaternion(
    f_b: np.ndarray,
    m_b: np.ndarray,
    m_ref_n: np.ndarray,
    method: str = DEFAULT_ACCEL_MAG_METHOD,
    g_ref_n: np.ndarray = (0.0, 0.0, 1.0),
    *,
    sigma_g: float = SIGMA_GRAVITY_RAD,
    sigma_m: float = SIGMA_MAG_RAD,
    min_sin: float = MIN_SIN_ANGLE,
) -> tuple[np.ndarray, np.ndarray]:
    """Accelerometer + magnetometer attitude (paper §accel+mag; Wahba 1965 with v1 = gravity, v2 = field).

    The body gravity direction is −f_b/‖f_b‖ (f_b is specific force: level at rest it reads
    [0, 0, −g]); it is matched to ``g_ref_n`` (NED down, (0, 0, 1), by default) and the
    magnetometer direction m_b to ``m_ref_n`` (e.g. NED [cos I, 0, sin I] rotated by the
    declination). Only directions are used, in any unit.

    For an attitude *relative* to a start-up frame, pass the start-up body directions as
    references: ``g_ref_n = -f_b0`` and ``m_ref_n = m_b0`` (any two non-parallel vectors work).

    method: "triad" (gravity anchored exactly), "improved" (optimised TRIAD with sigma_g,
    sigma_m) or "davenport" (q-method with weights 1/sigma²); unknown names raise ValueError.
    """
    if method not in ACCEL_MAG_METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {ACCEL_MAG_METHODS}")
    g_b = -np.asarray(f_b, dtype=float)
    if method == "triad":
        return triad(g_b, m_b, g_ref_n, m_ref_n, min_sin=min_sin)
    if method == "improved":
        return improved_triad(g_b, m_b, g_ref_n, m_ref_n, sigma1=sigma_g, sigma2=sigma_m, min_sin=min_sin)
    sg = _check_positive("sigma_g", sigma_g, allow_zero=False)
    sm = _check_positive("sigma_m", sigma_m, allow_zero=False)
    total = 1.0 / sg**2 + 1.0 / sm**2
    return davenport(g_b, m_b, g_ref_n, m_ref_n, w1=(1.0 / sg**2) / total, w2=(1.0 / sm**2) / total, min_sin=min_sin)
