"""Quaternion primitives (docs/conventions.md): Hamilton product, scalar first [w, x, y, z].

`q_nb` rotates body vectors into the navigation frame: v_n = q ⊗ [0, v_b] ⊗ q*.
All functions take arrays of shape (..., 4) / (..., 3) and broadcast over leading axes.
"""
from __future__ import annotations

import numpy as np

_SMALL_ANGLE = 1e-6


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p ⊗ q."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate q* = [w, -x, -y, -z] (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """q / ‖q‖; zero or non-finite quaternions come back as NaN."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = q / n
    return np.where(n > 0, out, np.nan)


def quat_positive(q: np.ndarray) -> np.ndarray:
    """The representative of ±q with w ≥ 0 (same attitude)."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0, -q, q)


def quat_left_matrix(q: np.ndarray) -> np.ndarray:
    """4×4 matrix L(q) with q ⊗ p = L(q) p."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([w, -x, -y, -z], -1),
            np.stack([x, w, -z, y], -1),
            np.stack([y, z, w, -x], -1),
            np.stack([z, -y, x, w], -1),
        ],
        axis=-2,
    )


def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """Rotation matrix C_nb = R(q_nb) of a unit quaternion (v_n = C_nb v_b)."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def dcm_to_quat(c: np.ndarray) -> np.ndarray:
    """Unit quaternion (w ≥ 0) of a rotation matrix, Shepperd's method (stable for every angle)."""
    c = np.asarray(c, dtype=float)
    tr = c[..., 0, 0] + c[..., 1, 1] + c[..., 2, 2]
    # Four candidate forms; each is accurate where its pivot is largest.
    cand = np.stack(
        [
            np.stack([1 + tr, c[..., 2, 1] - c[..., 1, 2], c[..., 0, 2] - c[..., 2, 0], c[..., 1, 0] - c[..., 0, 1]], -1),
            np.stack([c[..., 2, 1] - c[..., 1, 2], 1 + 2 * c[..., 0, 0] - tr, c[..., 0, 1] + c[..., 1, 0], c[..., 0, 2] + c[..., 2, 0]], -1),
            np.stack([c[..., 0, 2] - c[..., 2, 0], c[..., 0, 1] + c[..., 1, 0], 1 + 2 * c[..., 1, 1] - tr, c[..., 1, 2] + c[..., 2, 1]], -1),
            np.stack([c[..., 1, 0] - c[..., 0, 1], c[..., 0, 2] + c[..., 2, 0], c[..., 1, 2] + c[..., 2, 1], 1 + 2 * c[..., 2, 2] - tr], -1),
        ],
        axis=-2,
    )
    pivots = np.stack([tr, c[..., 0, 0], c[..., 1, 1], c[..., 2, 2]], -1)
    best = np.argmax(np.where(np.isfinite(pivots), pivots, -np.inf), axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    return quat_positive(quat_normalize(q))


def rotvec_to_quat(rv: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation vector (axis × angle, rad): [cos(θ/2), sin(θ/2)·axis]."""
    rv = np.asarray(rv, dtype=float)
    theta = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = 0.5 * theta
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    # sin(θ/2)/θ with its series near zero
    k = np.where(small, 0.5 - theta**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([np.cos(half), k * rv], axis=-1)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a unit quaternion, angle in [0, π]."""
    q = quat_positive(np.asarray(q, dtype=float))
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    small = s < _SMALL_ANGLE
    k = np.where(small, 2.0 / np.where(small, q[..., :1], 1.0), angle / np.where(small, 1.0, s))
    return k * v


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v by q: the vector part of q ⊗ [0, v] ⊗ q* (body → world for q_nb)."""
    return np.einsum("...ij,...j->...i", quat_to_dcm(q), np.asarray(v, dtype=float))


def quat_step(q: np.ndarray, omega_b: np.ndarray, dt: np.ndarray | float) -> np.ndarray:
    """Exact discrete propagation for constant body rate (paper eq. 2, conventions):
    q(k+1) = q(k) ⊗ [cos(|ω|Δt/2), sin(|ω|Δt/2)·ω/|ω|]."""
    dt = np.asarray(dt, dtype=float)
    return quat_multiply(q, rotvec_to_quat(np.asarray(omega_b, dtype=float) * dt[..., None]))


def quat_angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle (rad, in [0, π]) of the rotation between two attitudes: 2·atan2(‖v‖, |w|) of q1* ⊗ q2
    (accurate for small angles, unlike 2·acos|⟨q1, q2⟩|)."""
    d = quat_multiply(quat_conj(quat_normalize(q1)), quat_normalize(q2))
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))


def quat_slerp(t_out: np.ndarray, t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of a quaternion track q(t) at times t_out (NaN outside)."""
    t_out = np.asarray(t_out, dtype=float)
    i = np.clip(np.searchsorted(t, t_out, side="right") - 1, 0, len(t) - 2)
    span = t[i + 1] - t[i]
    u = np.where(span > 0, (t_out - t[i]) / np.where(span > 0, span, 1.0), 0.0)
    q0 = q[i]
    q1 = q[i + 1]
    q1 = np.where(np.sum(q0 * q1, axis=-1, keepdims=True) < 0, -q1, q1)
    delta = quat_to_rotvec(quat_multiply(quat_conj(q0), q1))
    out = quat_multiply(q0, rotvec_to_quat(delta * u[:, None]))
    outside = (t_out < t[0]) | (t_out > t[-1])
    out[outside] = np.nan
    return out
