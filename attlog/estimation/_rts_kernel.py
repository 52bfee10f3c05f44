"""The compiled Rauch–Tung–Striebel backward pass over a stored forward EKF run (numba)."""
from __future__ import annotations

import numpy as np
from numba import njit
from numba import types as nbt

from ._ekf_kernel import inflate_attitude, propagate_covariance, state_sigmas
from .ekf_model import HELPER_OPTIONS, KERNEL_OPTIONS, N_STATE, SUMMED_HELPER_OPTIONS, measurement_basis, predict_blocks


@njit(**SUMMED_HELPER_OPTIONS)
def upper_symmetric(P: np.ndarray, out: np.ndarray) -> None:
    """out = P's upper triangle mirrored (the smoother reads only that half of a stored P)."""
    for i in range(N_STATE):
        for j in range(i, N_STATE):
            out[i, j] = P[i, j]
            out[j, i] = P[i, j]


@njit(**SUMMED_HELPER_OPTIONS)
def cholesky_solve(S: np.ndarray, B: np.ndarray, m: int, L: np.ndarray) -> bool:
    """B ← S⁻¹ B on the leading m×m block (S symmetric positive definite, B m×m), by the Cholesky
    factor L (scratch); False, with B unchanged, when S is not numerically positive definite."""
    for j in range(m):
        d = S[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, m):
            v = S[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    for c in range(m):
        for i in range(m):  # L y = b
            v = B[i, c]
            for k in range(i):
                v -= L[i, k] * B[k, c]
            B[i, c] = v / L[i, i]
        for i in range(m - 1, -1, -1):  # Lᵀ x = y
            v = B[i, c]
            for k in range(i + 1, m):
                v -= L[k, i] * B[k, c]
            B[i, c] = v / L[i, i]
    return True


@njit(**HELPER_OPTIONS)
def pivot_row(W: np.ndarray, c: int, m: int) -> int:
    """The row r ≥ c of column c with the largest |W[r, c]| among rows c..m−1 (partial pivoting)."""
    p = c
    best = abs(W[c, c])
    for r in range(c + 1, m):
        if abs(W[r, c]) > best:
            best = abs(W[r, c])
            p = r
    return p


@njit(**HELPER_OPTIONS)
def swap_rows(M: np.ndarray, a: int, b: int, m: int) -> None:
    """Exchange rows a and b of M over its first m columns."""
    for j in range(m):
        v = M[a, j]
        M[a, j] = M[b, j]
        M[b, j] = v


@njit(**HELPER_OPTIONS)
def lu_solve(S: np.ndarray, B: np.ndarray, m: int, W: np.ndarray) -> bool:
    """B ← S⁻¹ B on the leading m×m block for any nonsingular S (symmetric indefinite too), by
    Gaussian elimination with partial pivoting (PS = LU) on a copy of S in W (scratch); False,
    with B unusable, when a pivot is zero (S singular)."""
    for i in range(m):
        for j in range(m):
            W[i, j] = S[i, j]
    for c in range(m):
        p = pivot_row(W, c, m)
        if not abs(W[p, c]) > 0.0:
            return False
        if p != c:
            swap_rows(W, p, c, m)
            swap_rows(B, p, c, m)
        inv = 1.0 / W[c, c]
        for r in range(c + 1, m):
            f = W[r, c] * inv
            for j in range(c + 1, m):
                W[r, j] -= f * W[c, j]
            for j in range(m):
                B[r, j] -= f * B[c, j]
    for c in range(m - 1, -1, -1):  # U x = y
        for j in range(m):
            v = B[c, j]
            for k in range(c + 1, m):
                v -= W[c, k] * B[k, j]
            B[c, j] = v / W[c, c]
    return True


_V, _M = nbt.float64[::1], nbt.float64[:, ::1]
#: The argument types smoother.run_rts gives rts_loop (C-contiguous, writeable; one compilation):
#: omega_m, x_post, P_post, prop, params, calibrate, E, x_s, P_s, out_x, out_sigma.
RTS_LOOP_ARGS = (_M, _M, nbt.float64[:, :, ::1], _M, _V, nbt.boolean, _M, _V, _M, _M, _M)


@njit(**KERNEL_OPTIONS)
def rts_loop(omega_m: np.ndarray, x_post: np.ndarray, P_post: np.ndarray, prop: np.ndarray, params: np.ndarray,
             calibrate: bool, E: np.ndarray, x_s: np.ndarray, P_s: np.ndarray, out_x: np.ndarray,
             out_sigma: np.ndarray) -> None:
    """Smoothed states: x_s(k) = x(k) + C_k (x_s(k+1) − x⁻(k+1)), P_s(k) = P(k) + C_k (P_s(k+1) − P⁻(k+1)) C_kᵀ,
    C_k = P(k) F_kᵀ P⁻(k+1)⁻¹, with the prediction x⁻, P⁻, F recomputed exactly as the forward pass
    made it (prop[k+1] = [Δt used, attitude variance added after it]). Without online calibration only the q block is
    smoothed (b and s are constants with zero covariance). Over the m rows of a chunk, backwards:
    omega_m and prop have m + 1 rows when a chunk follows (row m is its first sample, whose
    smoothed x_s, P_s are given), m rows for the log's last chunk (x_s, P_s then start from its
    last row). x_s, P_s are left at the smoothed state of row 0. Only the upper triangle of each
    P_post[k] is read."""
    n = x_post.shape[0]
    nact = N_STATE if calibrate else 4
    h = np.empty(4)
    k0 = n - 1
    if omega_m.shape[0] == n:  # the log's last sample: smoothed = filtered
        k0 = n - 2
        upper_symmetric(P_post[n - 1], P_s)
        for i in range(N_STATE):
            x_s[i] = x_post[n - 1, i]
            out_x[n - 1, i] = x_s[i]
        state_sigmas(x_s, P_s, h, out_sigma[n - 1])
    Pk = np.empty((N_STATE, N_STATE))
    Ct = np.empty((N_STATE, N_STATE))
    Lc = np.empty((N_STATE, N_STATE))
    W = np.empty((N_STATE, N_STATE))
    dP = np.empty((N_STATE, N_STATE))
    dx = np.empty(N_STATE)
    x_pred = np.empty(N_STATE)
    A = np.empty((4, 4))
    G = np.empty((4, 3))
    omega = np.empty(3)
    dq = np.empty(4)
    jac = np.empty((4, 3))
    T = np.empty((4, N_STATE))
    B = np.empty((4, 6))
    F = np.empty((N_STATE, N_STATE))
    P_pred = np.empty((N_STATE, N_STATE))
    basis = np.empty((4, 4))
    for k in range(k0, -1, -1):
        xk = x_post[k]
        upper_symmetric(P_post[k], Pk)
        for i in range(N_STATE):
            for j in range(N_STATE):
                P_pred[i, j] = Pk[i, j]
                F[i, j] = 1.0 if i == j else 0.0
        dt = prop[k + 1, 0]
        if dt > 0.0:
            predict_blocks(xk, omega_m[k + 1], dt, x_pred, A, G, omega, dq, jac)
            propagate_covariance(P_pred, A, G, x_pred, omega, dt, params, calibrate, T, B, omega_m[k + 1])
            for i in range(4):
                for j in range(4):
                    F[i, j] = A[i, j]
                for j in range(3):
                    F[i, 4 + j] = -G[i, j] / xk[7 + j]
                    F[i, 7 + j] = -G[i, j] * omega[j] / xk[7 + j]
        else:
            for i in range(N_STATE):
                x_pred[i] = xk[i]
        if prop[k + 1, 1] > 0.0:  # a gap, or the end of a run at a gyro's rail
            measurement_basis(x_pred[0:4], E, basis)
            inflate_attitude(P_pred, basis[0:3], prop[k + 1, 1])
        if dt == 0.0 and prop[k + 1, 1] == 0.0:
            pass  # the forward pass did not move from k to k+1 (skipped sample, bad step): the same state
        else:
            # Cᵀ = P⁻⁻¹ (F P) on the active block; F differs from I in its first 4 rows only
            for i in range(nact):
                for j in range(nact):
                    if i < 4:
                        v = 0.0
                        for a in range(nact):
                            v += F[i, a] * Pk[a, j]
                        Ct[i, j] = v
                    else:
                        Ct[i, j] = Pk[i, j]
            # P⁻ not numerically positive definite (Ct then unchanged): the pivoted solve; P⁻
            # singular: no gain, the filtered state stands at this row
            if not cholesky_solve(P_pred, Ct, nact, Lc) and not lu_solve(P_pred, Ct, nact, Lc):
                for i in range(nact):
                    for j in range(nact):
                        Ct[i, j] = 0.0
            for i in range(nact):
                dx[i] = x_s[i] - x_pred[i]
                for j in range(nact):
                    dP[i, j] = P_s[i, j] - P_pred[i, j]
            # x_s = x + C dx;  P_s = P + C dP Cᵀ (symmetrised), C = Ctᵀ
            for i in range(nact):
                v = xk[i]
                for a in range(nact):
                    v += Ct[a, i] * dx[a]
                x_s[i] = v
            for i in range(nact, N_STATE):
                x_s[i] = xk[i]
            for i in range(nact):
                for j in range(nact):
                    v = 0.0
                    for a in range(nact):
                        v += dP[i, a] * Ct[a, j]
                    W[i, j] = v  # dP Ct
            for i in range(N_STATE):
                for j in range(N_STATE):
                    P_s[i, j] = Pk[i, j]
            for i in range(nact):
                for j in range(i, nact):
                    v = 0.0
                    w = 0.0
                    for a in range(nact):
                        v += Ct[a, i] * W[a, j]
                        w += Ct[a, j] * W[a, i]
                    c = 0.5 * (v + w)
                    P_s[i, j] += c
                    if j != i:
                        P_s[j, i] += c
        for i in range(N_STATE):
            out_x[k, i] = x_s[i]
        state_sigmas(x_s, P_s, h, out_sigma[k])
