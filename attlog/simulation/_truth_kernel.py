"""Compiled loops of the simulator's truth attitude (numba): composing the substeps of each IMU
period, chaining the periods, and advancing to magnetometer times.

Every loop is sequential, sample after sample, and no fast-math is allowed, so a flight cut
into chunks at any sample gives the same bits as one pass (the chain's last quaternion is
carried from chunk to chunk). The formulas are those of attlog.geometry.quaternion.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Below this rotation angle (rad) sin(θ/2)/θ is taken from its series (as rotvec_to_quat).
SMALL_ANGLE = 1e-6

_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")


@njit(inline="always", **_OPTIONS)
def _mul(a: np.ndarray, b0: float, b1: float, b2: float, b3: float) -> None:
    """a ← a ⊗ b (Hamilton), in place."""
    a0, a1, a2, a3 = a[0], a[1], a[2], a[3]
    a[0] = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    a[1] = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    a[2] = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    a[3] = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0


@njit(inline="always", **_OPTIONS)
def _step(a: np.ndarray, x: float, y: float, z: float) -> None:
    """a ← a ⊗ exp(r/2) for the rotation vector r = (x, y, z) rad."""
    theta = math.sqrt(x * x + y * y + z * z)
    half = 0.5 * theta
    k = 0.5 - theta * theta / 48.0 if theta < SMALL_ANGLE else math.sin(half) / theta
    _mul(a, math.cos(half), k * x, k * y, k * z)


@njit(**_OPTIONS)
def compose_substeps(w: np.ndarray, h: float, substeps: int, out: np.ndarray) -> None:
    """out[k] = ⊗_j exp(w[k·substeps + j]·h/2): the increment of IMU period k from the body
    rates w (n·substeps, 3) rad/s held for h s each."""
    a = np.empty(4)
    for k in range(out.shape[0]):
        a[0], a[1], a[2], a[3] = 1.0, 0.0, 0.0, 0.0
        for j in range(substeps):
            r = k * substeps + j
            _step(a, w[r, 0] * h, w[r, 1] * h, w[r, 2] * h)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = a[0], a[1], a[2], a[3]


@njit(**_OPTIONS)
def chain(q: np.ndarray, dq: np.ndarray, start: int, out: np.ndarray) -> None:
    """out[k] = q ← normalise(q ⊗ dq[k]) for k ≥ start (out[k] = q before that); q (4,) is
    updated in place, so that the next chunk continues from it."""
    for k in range(dq.shape[0]):
        if k >= start:
            _mul(q, dq[k, 0], dq[k, 1], dq[k, 2], dq[k, 3])
            s = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
            q[0], q[1], q[2], q[3] = q[0] / s, q[1] / s, q[2] / s, q[3] / s
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = q[0], q[1], q[2], q[3]


@njit(**_OPTIONS)
def advance(q0: np.ndarray, tau: np.ndarray, w: np.ndarray, h: float, substeps: int, out: np.ndarray) -> None:
    """out[i] = normalise(q0[i] ⊗ ⊗_j exp(w[i·substeps + j]·s_j/2)), s_j = clip(tau[i] − j·h, 0, h):
    the truth τ s after the IMU sample of q0[i], with its period's substep rates w."""
    a = np.empty(4)
    for i in range(out.shape[0]):
        a[0], a[1], a[2], a[3] = q0[i, 0], q0[i, 1], q0[i, 2], q0[i, 3]
        for j in range(substeps):
            s = min(max(tau[i] - j * h, 0.0), h)
            r = i * substeps + j
            _step(a, w[r, 0] * s, w[r, 1] * s, w[r, 2] * s)
        n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + a[3] * a[3])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = a[0] / n, a[1] / n, a[2] / n, a[3] / n
