"""Attitude error metrics (BROAD benchmark, Laidig et al. 2021): the error quaternion
q_err = q_est ⊗ q_ref* in the world frame split into heading and inclination."""
from __future__ import annotations

import numpy as np

from .geometry.quaternion import quat_conj, quat_multiply, quat_normalize


def attitude_errors_deg(q_est: np.ndarray, q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(total, heading, inclination) errors in degrees of two body→world quaternion tracks
    (same world frame, z vertical): total 2·acos|w|, heading 2·atan|z/w|, inclination
    2·acos√(w² + z²) of q_err = q_est ⊗ q_ref*. NaN where either input is NaN."""
    e = quat_multiply(quat_normalize(q_est), quat_conj(quat_normalize(q_ref)))
    w = np.abs(e[..., 0])
    z = np.abs(e[..., 3])
    total = 2.0 * np.degrees(np.arctan2(np.linalg.norm(e[..., 1:], axis=-1), w))
    heading = 2.0 * np.degrees(np.arctan2(z, w))
    # = 2·acos√(w² + z²), written with atan2 to stay exact near zero
    inclination = 2.0 * np.degrees(np.arctan2(np.hypot(e[..., 1], e[..., 2]), np.hypot(w, z)))
    return total, heading, inclination


def rmse(a: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Root mean square over the finite entries (and the mask, when given)."""
    a = np.asarray(a, dtype=float)
    sel = np.isfinite(a) if mask is None else (np.isfinite(a) & mask)
    return float(np.sqrt(np.mean(a[sel] ** 2))) if np.any(sel) else float("nan")
