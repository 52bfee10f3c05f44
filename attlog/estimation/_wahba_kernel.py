"""Compiled TRIAD over rows (numba): the hot path of the accel+mag attitude on every
magnetometer sample. `attlog.estimation.wahba.triad` is the friendly API (broadcasting, checks);
the formulas are the same as its numpy helpers (docs/wahba.md)."""
from __future__ import annotations

import numpy as np
from numba import njit

from .ekf_model import HELPER_OPTIONS, KERNEL_OPTIONS


@njit(**HELPER_OPTIONS)
def _unit_pair(a: np.ndarray, b: np.ndarray, min_sin: float, out: np.ndarray) -> bool:
    """out rows: unit a, unit normal (a × b)/|a × b|, and their cross product (the TRIAD triad);
    False when a or b is not finite or zero, or they are within min_sin of parallel. Each vector
    is scaled by its largest component first (no overflow or underflow in the norm)."""
    for v, r in ((a, 0), (b, 1)):
        s = max(abs(v[0]), abs(v[1]), abs(v[2]))
        if not (np.isfinite(v[0]) and np.isfinite(v[1]) and np.isfinite(v[2])) or not s > 0.0:
            return False
        w0, w1, w2 = v[0] / s, v[1] / s, v[2] / s
        n = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        out[r, 0] = w0 / n
        out[r, 1] = w1 / n
        out[r, 2] = w2 / n
    c0 = out[0, 1] * out[1, 2] - out[0, 2] * out[1, 1]
    c1 = out[0, 2] * out[1, 0] - out[0, 0] * out[1, 2]
    c2 = out[0, 0] * out[1, 1] - out[0, 1] * out[1, 0]
    sn = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    if not sn > min_sin:
        return False
    out[1, 0] = c0 / sn
    out[1, 1] = c1 / sn
    out[1, 2] = c2 / sn
    out[2, 0] = out[0, 1] * out[1, 2] - out[0, 2] * out[1, 1]
    out[2, 1] = out[0, 2] * out[1, 0] - out[0, 0] * out[1, 2]
    out[2, 2] = out[0, 0] * out[1, 1] - out[0, 1] * out[1, 0]
    return True


@njit(**KERNEL_OPTIONS)
def triad_rows(b1: np.ndarray, b2: np.ndarray, r1: np.ndarray, r2: np.ndarray, min_sin: float,
               q_out: np.ndarray, ok_out: np.ndarray) -> None:
    """TRIAD per row: C_nb = [r̂₁, n̂_r, r̂₁ × n̂_r]·[b̂₁, n̂_b, b̂₁ × n̂_b]ᵀ, then Shepperd's quaternion
    (pivot on the largest of tr, C₀₀, C₁₁, C₂₂), unit norm, w ≥ 0; NaN and False where invalid."""
    tb = np.empty((3, 3))
    tr_ = np.empty((3, 3))
    C = np.empty((3, 3))
    for i in range(b1.shape[0]):
        ok = _unit_pair(b1[i], b2[i], min_sin, tb) and _unit_pair(r1[i], r2[i], min_sin, tr_)
        ok_out[i] = ok
        if not ok:
            for j in range(4):
                q_out[i, j] = np.nan
            continue
        for j in range(3):
            for k in range(3):
                C[j, k] = tr_[0, j] * tb[0, k] + tr_[1, j] * tb[1, k] + tr_[2, j] * tb[2, k]
        t = C[0, 0] + C[1, 1] + C[2, 2]
        if t >= C[0, 0] and t >= C[1, 1] and t >= C[2, 2]:
            w, x, y, z = 1 + t, C[2, 1] - C[1, 2], C[0, 2] - C[2, 0], C[1, 0] - C[0, 1]
        elif C[0, 0] >= C[1, 1] and C[0, 0] >= C[2, 2]:
            w, x, y, z = C[2, 1] - C[1, 2], 1 + 2 * C[0, 0] - t, C[0, 1] + C[1, 0], C[0, 2] + C[2, 0]
        elif C[1, 1] >= C[2, 2]:
            w, x, y, z = C[0, 2] - C[2, 0], C[0, 1] + C[1, 0], 1 + 2 * C[1, 1] - t, C[1, 2] + C[2, 1]
        else:
            w, x, y, z = C[1, 0] - C[0, 1], C[0, 2] + C[2, 0], C[1, 2] + C[2, 1], 1 + 2 * C[2, 2] - t
        n = np.sqrt(w * w + x * x + y * y + z * z)
        if w < 0.0:
            n = -n
        q_out[i, 0] = w / n
        q_out[i, 1] = x / n
        q_out[i, 2] = y / n
        q_out[i, 3] = z / n
