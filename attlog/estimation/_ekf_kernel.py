"""The compiled EKF loop (numba). Contiguous float64 arrays and scalars in, no validation:
`attlog.estimation.ekf.run_ekf` is the friendly API that prepares the inputs."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..types import FLAG_BAD_DT, FLAG_GATED, FLAG_INVALID_MEAS, FLAG_MAG_USED, FLAG_SKIPPED
from .ekf_model import N_STATE, measurement_basis, norm_observation, predict_blocks

# Layout of the `params` vector handed to the kernel.
P_GYRO_PSD = 0  # 3 entries: gyro white-noise density² per axis (rad²/s)
P_BIAS_RW = 3  # bias random-walk variance rate ((rad/s)²/s)
P_SCALE_RW = 4  # scale random-walk variance rate (1/s)
P_NORM_RW = 5  # radial (norm) process variance per step
P_NORM_OBS = 6  # variance of the norm pseudo-observation
P_TILT = 7  # accel+mag measurement variance about N and E (rad²)
P_HEADING = 8  # accel+mag measurement variance about D (rad²)
P_MEAS_NORM = 9  # accel+mag measurement variance along q
P_MAX_DT = 10  # longest step propagated (s); longer is a gap
P_GAP_RATE = 11  # attitude variance rate added over a gap ((rad/s)²)
N_PARAMS = 12

MEAS_NONE = 0
MEAS_VALID = 1
MEAS_GATED = 2
MEAS_INVALID = 3


@njit(cache=True)
def scalar_update(x: np.ndarray, P: np.ndarray, h: np.ndarray, innov: float, r: float,
                  u: np.ndarray, K: np.ndarray) -> float:
    """Scalar measurement on the q block (row h, 4 entries), Joseph form
    P⁺ = (I − K hᵀ) P (I − K hᵀ)ᵀ + r K Kᵀ expanded for rank one; returns the NIS ν²/S."""
    for i in range(N_STATE):
        u[i] = P[i, 0] * h[0] + P[i, 1] * h[1] + P[i, 2] * h[2] + P[i, 3] * h[3]
    s0 = u[0] * h[0] + u[1] * h[1] + u[2] * h[2] + u[3] * h[3]
    S = s0 + r
    for i in range(N_STATE):
        K[i] = u[i] / S
        x[i] += K[i] * innov
    for i in range(N_STATE):
        for j in range(i, N_STATE):
            v = P[i, j] - K[i] * u[j] - u[i] * K[j] + S * K[i] * K[j]
            P[i, j] = v
            P[j, i] = v
    return innov * innov / S


@njit(cache=True)
def propagate_covariance(P: np.ndarray, A: np.ndarray, G: np.ndarray, x: np.ndarray, omega: np.ndarray,
                         dt: float, params: np.ndarray, calibrate: bool, T: np.ndarray, B: np.ndarray) -> None:
    """P⁺ = F P Fᵀ + Q using the structure F = [[A, B_b, B_s], [0, I, 0], [0, 0, I]]; x is the
    predicted state (its q spans the radial process-noise term)."""
    # B holds [∂q/∂b | ∂q/∂s] (4×6)
    for i in range(4):
        for k in range(3):
            gb = -G[i, k] / x[7 + k]
            B[i, k] = gb
            B[i, 3 + k] = gb * omega[k]
    nb = 6 if calibrate else 0
    # T = F_q P  (4×10)
    for i in range(4):
        for j in range(N_STATE):
            v = A[i, 0] * P[0, j] + A[i, 1] * P[1, j] + A[i, 2] * P[2, j] + A[i, 3] * P[3, j]
            for k in range(nb):
                v += B[i, k] * P[4 + k, j]
            T[i, j] = v
    # P_qq = T F_qᵀ + Q_qq ; P_q,bs = T[:, 4:]
    for i in range(4):
        for j in range(i, 4):
            v = T[i, 0] * A[j, 0] + T[i, 1] * A[j, 1] + T[i, 2] * A[j, 2] + T[i, 3] * A[j, 3]
            for k in range(nb):
                v += T[i, 4 + k] * B[j, k]
            for k in range(3):
                v += G[i, k] * G[j, k] * params[P_GYRO_PSD + k] / (dt * x[7 + k] * x[7 + k])
            v += params[P_NORM_RW] * x[i] * x[j]
            P[i, j] = v
            P[j, i] = v
        for j in range(4, N_STATE):
            P[i, j] = T[i, j]
            P[j, i] = T[i, j]
    if calibrate:
        for k in range(3):
            P[4 + k, 4 + k] += params[P_BIAS_RW] * dt
            P[7 + k, 7 + k] += params[P_SCALE_RW] * dt


@njit(cache=True)
def ekf_loop(t: np.ndarray, omega_m: np.ndarray, meas_q: np.ndarray, meas_code: np.ndarray,
             x: np.ndarray, P: np.ndarray, t_prev: float, params: np.ndarray, calibrate: bool,
             out_x: np.ndarray, out_sigma: np.ndarray, out_flags: np.ndarray, out_nis: np.ndarray) -> float:
    """Run the EKF over every IMU sample; x and P are updated in place (state carried across calls).
    t_prev is the time of the last propagated sample (−inf before the first). Returns the new t_prev.
    out_x (n,10) state, out_sigma (n,9) 1σ of [attitude about body x,y,z (rad), b, s],
    out_flags (n,) FLAG_* bits, out_nis (n,) NIS of the accel+mag update (NaN where none)."""
    n = t.shape[0]
    x_new = np.empty(N_STATE)
    A = np.empty((4, 4))
    G = np.empty((4, 3))
    omega = np.empty(3)
    dq = np.empty(4)
    jac = np.empty((4, 3))
    T = np.empty((4, N_STATE))
    B = np.empty((4, 6))
    h = np.empty(4)
    u = np.empty(N_STATE)
    K = np.empty(N_STATE)
    z = np.empty(4)
    basis = np.empty((4, 4))
    rvar = np.empty(4)
    rvar[0] = params[P_TILT] / 4.0
    rvar[1] = params[P_TILT] / 4.0
    rvar[2] = params[P_HEADING] / 4.0
    rvar[3] = params[P_MEAS_NORM]
    max_dt = params[P_MAX_DT]
    for k in range(n):
        flags = 0
        finite = True
        for a in range(3):
            if not np.isfinite(omega_m[k, a]):
                finite = False
        if not finite:
            flags |= FLAG_SKIPPED
        elif t_prev == -np.inf:
            t_prev = t[k]
        else:
            dt = t[k] - t_prev
            if dt <= 0.0:
                flags |= FLAG_BAD_DT
            elif dt > max_dt:
                # gap: hold the attitude, let its uncertainty grow as if rotating at an unknown rate
                flags |= FLAG_BAD_DT
                var = params[P_GAP_RATE] * dt * dt
                if var > 1.0:
                    var = 1.0
                measurement_basis(x[0:4], basis)
                for i in range(4):
                    for j in range(4):
                        P[i, j] += 0.25 * var * (basis[0, i] * basis[0, j] + basis[1, i] * basis[1, j]
                                                 + basis[2, i] * basis[2, j])
                t_prev = t[k]
            else:
                predict_blocks(x, omega_m[k], dt, x_new, A, G, omega, dq, jac)
                for i in range(N_STATE):
                    x[i] = x_new[i]
                propagate_covariance(P, A, G, x, omega, dt, params, calibrate, T, B)
                t_prev = t[k]
        # norm pseudo-observation at every step (paper eq. 3): z = 1 observed through ‖q‖
        e = norm_observation(x, h)
        scalar_update(x, P, h, e, params[P_NORM_OBS], u, K)
        code = meas_code[k]
        out_nis[k] = np.nan
        if code == 1 and finite:
            dot = 0.0
            for i in range(4):
                z[i] = meas_q[k, i]
                dot += z[i] * x[i]
            if dot < 0.0:
                for i in range(4):
                    z[i] = -z[i]
            measurement_basis(z, basis)
            nis = 0.0
            for r in range(4):
                for i in range(4):
                    h[i] = basis[r, i]
                innov = h[0] * (z[0] - x[0]) + h[1] * (z[1] - x[1]) + h[2] * (z[2] - x[2]) + h[3] * (z[3] - x[3])
                nis += scalar_update(x, P, h, innov, rvar[r], u, K)
            out_nis[k] = nis
            flags |= FLAG_MAG_USED
        elif code == MEAS_GATED:
            flags |= FLAG_GATED
        elif code == MEAS_INVALID:
            flags |= FLAG_INVALID_MEAS
        # outputs
        for i in range(N_STATE):
            out_x[k, i] = x[i]
        # attitude error about body axes: q_true = q ⊗ [1, δθ/2]  →  δθ_i = 2·(L(q) e_i)ᵀ δq / ‖q‖²
        qn2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3]
        for a in range(3):
            # column a+1 of L(q)
            if a == 0:
                h[0] = -x[1]; h[1] = x[0]; h[2] = x[3]; h[3] = -x[2]
            elif a == 1:
                h[0] = -x[2]; h[1] = -x[3]; h[2] = x[0]; h[3] = x[1]
            else:
                h[0] = -x[3]; h[1] = x[2]; h[2] = -x[1]; h[3] = x[0]
            v = 0.0
            for i in range(4):
                for j in range(4):
                    v += h[i] * P[i, j] * h[j]
            out_sigma[k, a] = 2.0 * np.sqrt(max(v, 0.0)) / qn2
        for a in range(6):
            out_sigma[k, 3 + a] = np.sqrt(max(P[4 + a, 4 + a], 0.0))
        out_flags[k] = flags
    return t_prev
