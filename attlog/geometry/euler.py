"""Aerospace ZYX Euler angles (docs/conventions.md): C_nb = Rz(ψ)·Ry(θ)·Rx(φ).

Near θ = ±90° (gimbal lock) only ψ − φ (θ = +90°) or ψ + φ (θ = −90°) is defined; the
conversion stays finite there: pitch comes from atan2 (exact at ±90°), and when cos θ is
below 1e-9 roll is set to 0 and the whole rotation about the vertical goes into yaw.
"""
from __future__ import annotations

import numpy as np

from .quaternion import quat_multiply, quat_positive

_LOCK = 1e-9


def quat_to_euler(q_nb: np.ndarray) -> np.ndarray:
    """(..., 3) [roll φ, pitch θ, yaw ψ] in rad from unit quaternions; roll and yaw in (−π, π]."""
    q = np.asarray(q_nb, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    c20 = 2.0 * (x * z - w * y)  # = −sin θ
    c21 = 2.0 * (y * z + w * x)  # = sin φ cos θ
    c22 = 1.0 - 2.0 * (x * x + y * y)  # = cos φ cos θ
    c10 = 2.0 * (x * y + w * z)  # = cos θ sin ψ
    c00 = 1.0 - 2.0 * (y * y + z * z)  # = cos θ cos ψ
    cos_theta = np.hypot(c21, c22)
    pitch = np.arctan2(-c20, cos_theta)
    roll = np.arctan2(c21, c22)
    yaw = np.arctan2(c10, c00)
    lock = cos_theta < _LOCK
    if np.any(lock):
        # C01 = sinφ sinθ cosψ − cosφ sinψ, C11 = sinφ sinθ sinψ + cosφ cosψ; with φ = 0: −sinψ, cosψ
        c01 = 2.0 * (x * y - w * z)
        c11 = 1.0 - 2.0 * (x * x + z * z)
        roll = np.where(lock, 0.0, roll)
        yaw = np.where(lock, np.arctan2(-c01, c11), yaw)
    yaw = np.where(yaw <= -np.pi, yaw + 2 * np.pi, yaw)
    roll = np.where(roll <= -np.pi, roll + 2 * np.pi, roll)
    return np.stack([roll, pitch, yaw], axis=-1)


def euler_to_quat(euler: np.ndarray) -> np.ndarray:
    """Unit quaternion (w ≥ 0) of ZYX Euler angles [roll, pitch, yaw] in rad."""
    e = np.asarray(euler, dtype=float)
    half = 0.5 * e
    zeros = np.zeros_like(half[..., 0])
    qx = np.stack([np.cos(half[..., 0]), np.sin(half[..., 0]), zeros, zeros], -1)
    qy = np.stack([np.cos(half[..., 1]), zeros, np.sin(half[..., 1]), zeros], -1)
    qz = np.stack([np.cos(half[..., 2]), zeros, zeros, np.sin(half[..., 2])], -1)
    return quat_positive(quat_multiply(qz, quat_multiply(qy, qx)))
