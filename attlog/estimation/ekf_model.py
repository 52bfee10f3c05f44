"""The 10-state EKF model of the paper (docs/ekf.md), one formula per function.

State x = [q_w, q_x, q_y, q_z, b_x, b_y, b_z, s_x, s_y, s_z]: q = q_nb (not forced to unit
norm, the norm pseudo-observation keeps it there), b the gyro biases (rad/s), s the gyro scale
factors. Gyro model (paper eq. 4): ω̃ = s·ω + b + η, so the rate used is ω = (ω̃ − b)/s.

These functions are compiled with numba and shared by the fast kernel (`_ekf_kernel`) and by
Python callers (tests, finite differences): each formula exists once. They write into
caller-supplied arrays so that the kernel allocates nothing per step.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

N_STATE = 10

#: numba options of the compiled filter: cached; numpy's error model (no zero-division checks:
#: the friendly API validates the inputs); floating-point contraction and reassociation, but no
#: assumption that values are finite (the kernel tests for NaN and inf itself).
KERNEL_OPTIONS = dict(cache=True, error_model="numpy", fastmath={"nsz", "arcp", "contract", "reassoc"})
#: numba options of the kernels' helpers: LLVM inlines each one into its callers (``alwaysinline``),
#: so the machine code is that of one loop, while numba types and lowers each helper once
#: rather than once per call site (numba's ``inline="always"`` copies a helper's IR into every
#: caller: the first compilation took several times longer).
HELPER_OPTIONS = dict(KERNEL_OPTIONS, forceinline=True)
#: numba options of the helpers whose sums and products over P (its propagation and
#: inflation, the σ and Cholesky accumulations) LLVM reassociates differently when it optimises
#: them on their own: numba copies them into each kernel, so that the results stay bit for bit
#: those of one loop.
SUMMED_HELPER_OPTIONS = dict(KERNEL_OPTIONS, inline="always")
#: numba options of the parts a kernel's loop is written in (each called once, from the loop):
#: numba copies them into it, so that the loop compiles to the same bits as when they were
#: written out in it. (Split further — the time step, the low-pass, the outputs — the loop
#: ran about a fifth slower, whether numba or LLVM inlined them.)
LOOP_PART_OPTIONS = SUMMED_HELPER_OPTIONS


def kernel_array(a: np.ndarray, dtype: Any = np.float64) -> np.ndarray:
    """An input of a compiled kernel as the one array type it is compiled for: C-contiguous,
    aligned, writeable (numba compiles a read-only or strided array, or another dtype, anew)."""
    return np.require(a, dtype=dtype, requirements=("C", "A", "W"))


@njit(**HELPER_OPTIONS)
def step_quaternion(w0: float, w1: float, w2: float, dt: float, dq: np.ndarray, jac: np.ndarray) -> None:
    """Exact step dq = [cos(|ω|Δt/2), sin(|ω|Δt/2)·ω/|ω|] (paper eq. 2) and J = ∂dq/∂ω (4×3)."""
    a2 = w0 * w0 + w1 * w1 + w2 * w2
    th2 = 0.25 * a2 * dt * dt  # (|ω|Δt/2)²
    if th2 < 2.5e-3:
        # |ω|Δt/2 < 0.05: Taylor series to the 8th order (truncation < 1e-15), no sqrt or trig
        cos_th = 1.0 - th2 * (0.5 - th2 * (1.0 / 24.0 - th2 * (1.0 / 720.0 - th2 / 40320.0)))
        k = 0.5 * dt * (1.0 - th2 * (1.0 / 6.0 - th2 * (1.0 / 120.0 - th2 * (1.0 / 5040.0 - th2 / 362880.0))))
        c = 0.125 * dt * dt * dt * (-1.0 / 3.0 + th2 * (1.0 / 30.0 - th2 * (1.0 / 840.0 - th2 / 45360.0)))
    else:
        a = np.sqrt(a2)
        th = 0.5 * a * dt
        sin_th = np.sin(th)
        cos_th = np.cos(th)
        k = sin_th / a
        c = (cos_th * 0.5 * dt - k) / a2
    dq[0] = cos_th
    dq[1] = k * w0
    dq[2] = k * w1
    dq[3] = k * w2
    h = -0.5 * dt * k
    jac[0, 0] = h * w0
    jac[0, 1] = h * w1
    jac[0, 2] = h * w2
    jac[1, 0] = k + c * w0 * w0
    jac[1, 1] = c * w0 * w1
    jac[1, 2] = c * w0 * w2
    jac[2, 0] = c * w1 * w0
    jac[2, 1] = k + c * w1 * w1
    jac[2, 2] = c * w1 * w2
    jac[3, 0] = c * w2 * w0
    jac[3, 1] = c * w2 * w1
    jac[3, 2] = k + c * w2 * w2


@njit(**HELPER_OPTIONS)
def quat_mul_into(p: np.ndarray, q: np.ndarray, out: np.ndarray) -> None:
    """Hamilton product out = p ⊗ q (out must not alias p or q)."""
    out[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    out[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    out[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    out[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]


@njit(**HELPER_OPTIONS)
def left_matrix_times(q: np.ndarray, m: np.ndarray, out: np.ndarray) -> None:
    """out (4×3) = L(q)·m for m (4×3), where q ⊗ p = L(q)·p."""
    for j in range(3):
        out[0, j] = q[0] * m[0, j] - q[1] * m[1, j] - q[2] * m[2, j] - q[3] * m[3, j]
        out[1, j] = q[1] * m[0, j] + q[0] * m[1, j] - q[3] * m[2, j] + q[2] * m[3, j]
        out[2, j] = q[2] * m[0, j] + q[3] * m[1, j] + q[0] * m[2, j] - q[1] * m[3, j]
        out[3, j] = q[3] * m[0, j] - q[2] * m[1, j] + q[1] * m[2, j] + q[0] * m[3, j]


@njit(**HELPER_OPTIONS)
def right_matrix(p: np.ndarray, out: np.ndarray) -> None:
    """out (4×4) = R(p) with q ⊗ p = R(p)·q: the Jacobian ∂(q ⊗ dq)/∂q."""
    out[0, 0] = p[0]
    out[0, 1] = -p[1]
    out[0, 2] = -p[2]
    out[0, 3] = -p[3]
    out[1, 0] = p[1]
    out[1, 1] = p[0]
    out[1, 2] = p[3]
    out[1, 3] = -p[2]
    out[2, 0] = p[2]
    out[2, 1] = -p[3]
    out[2, 2] = p[0]
    out[2, 3] = p[1]
    out[3, 0] = p[3]
    out[3, 1] = p[2]
    out[3, 2] = -p[1]
    out[3, 3] = p[0]


@njit(**HELPER_OPTIONS)
def predict_blocks(
    x: np.ndarray, omega_m: np.ndarray, dt: float, x_new: np.ndarray,
    A: np.ndarray, G: np.ndarray, omega: np.ndarray, dq: np.ndarray, jac: np.ndarray,
) -> None:
    """Prediction x_new = f(x, ω̃, Δt) and the blocks of F = ∂f/∂x (docs/ekf.md):
    A = ∂q⁺/∂q = R(dq) (4×4), G = ∂q⁺/∂ω = L(q)·J (4×3), with ω = (ω̃ − b)/s written to `omega`.
    Then ∂q⁺/∂b_k = −G[:, k]/s_k and ∂q⁺/∂s_k = −G[:, k]·ω_k/s_k; b and s carry over."""
    for k in range(3):
        omega[k] = (omega_m[k] - x[4 + k]) / x[7 + k]
    step_quaternion(omega[0], omega[1], omega[2], dt, dq, jac)
    quat_mul_into(x[0:4], dq, x_new[0:4])
    for k in range(4, N_STATE):
        x_new[k] = x[k]
    right_matrix(dq, A)
    left_matrix_times(x[0:4], jac, G)


def transition_matrix(x: np.ndarray, omega_m: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Dense (x_new, F) for tests and notebooks; the kernel uses the blocks directly."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    omega_m = np.ascontiguousarray(omega_m, dtype=np.float64)
    x_new = np.empty(N_STATE)
    A = np.empty((4, 4))
    G = np.empty((4, 3))
    omega = np.empty(3)
    dq = np.empty(4)
    jac = np.empty((4, 3))
    predict_blocks(x, omega_m, float(dt), x_new, A, G, omega, dq, jac)
    F = np.eye(N_STATE)
    F[0:4, 0:4] = A
    F[0:4, 4:7] = -G / x[7:10]
    F[0:4, 7:10] = -G * (omega / x[7:10])
    return x_new, F


def process_noise(x: np.ndarray, omega_m: np.ndarray, dt: float, gyro_psd: np.ndarray,
                  bias_rw_var: float, scale_rw_var: float, norm_rw_var: float) -> np.ndarray:
    """Dense discrete Q (10×10): gyro white noise of density² `gyro_psd` (rad²/s, per-sample
    variance psd/Δt) through G/s: Q_qq = Σ_k G_k G_kᵀ psd_k/(Δt s²_k); a radial term
    norm_rw_var·q⁺q⁺ᵀ for the integration error of the norm; random walks σ²Δt on b and s."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    x_new = np.empty(N_STATE)
    A = np.empty((4, 4))
    G = np.empty((4, 3))
    predict_blocks(x, np.ascontiguousarray(omega_m, dtype=np.float64), float(dt), x_new, A, G,
                   np.empty(3), np.empty(4), np.empty((4, 3)))
    Gs = G / x[7:10]
    Q = np.zeros((N_STATE, N_STATE))
    Q[0:4, 0:4] = Gs @ np.diag(np.asarray(gyro_psd) / dt) @ Gs.T + norm_rw_var * np.outer(x_new[0:4], x_new[0:4])
    Q[4:7, 4:7] = np.eye(3) * bias_rw_var * dt
    Q[7:10, 7:10] = np.eye(3) * scale_rw_var * dt
    return Q


@njit(**HELPER_OPTIONS)
def norm_observation(x: np.ndarray, h: np.ndarray) -> float:
    """Norm pseudo-observation (paper eq. 3): returns e = 1 − ‖q‖ and writes H = ∂‖q‖/∂q = qᵀ/‖q‖ into h (4)."""
    n = np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3])
    for i in range(4):
        h[i] = x[i] / n
    return 1.0 - n


@njit(**HELPER_OPTIONS)
def decorrelate_radial(P: np.ndarray, h: np.ndarray, w: np.ndarray) -> None:
    """P ← Π̃ P Π̃ + H̃ P H̃, Π̃ = diag(I₄ − h hᵀ, I₆), H̃ = diag(h hᵀ, 0), for the unit radial
    direction h of q: the correlation between q's norm and everything else is removed before
    the norm pseudo-observation, which then narrows the norm alone (docs/ekf.md §Norm). An
    additive update that moves q off the unit sphere turns attitude variance partly radial;
    conditioning on a norm known to 1e-4 would then wipe that attitude variance out. w: scratch
    (≥ 10)."""
    for j in range(N_STATE):
        w[j] = h[0] * P[0, j] + h[1] * P[1, j] + h[2] * P[2, j] + h[3] * P[3, j]  # (hᵀP)_j
    c = w[0] * h[0] + w[1] * h[1] + w[2] * h[2] + w[3] * h[3]
    for i in range(4):
        for j in range(i, 4):
            v = P[i, j] - h[i] * w[j] - w[i] * h[j] + 2.0 * c * h[i] * h[j]
            P[i, j] = v
            P[j, i] = v
        for j in range(4, N_STATE):
            v = P[i, j] - h[i] * w[j]
            P[i, j] = v
            P[j, i] = v


@njit(**HELPER_OPTIONS)
def measurement_basis(z: np.ndarray, E: np.ndarray, basis: np.ndarray) -> None:
    """Orthonormal basis (rows) of the quaternion measurement z = q (H = [I₄ 0 0]) for the world
    axes e_i = rows of E (e₃ vertical; NED: E = I gives N, E, D): rows 0–2 are [0, e_i] ⊗ z, the
    directions in which z moves under a small world-frame rotation δθ about e_i (δz = ½[0, δθ] ⊗ z);
    row 3 is z (the norm direction). In this basis the measurement covariance
    R = Σ_i r_i u_i u_iᵀ is diagonal (docs/ekf.md)."""
    # [0, N] ⊗ z = (−x, w, −z, y), [0, E] ⊗ z = (−y, z, w, −x), [0, D] ⊗ z = (−z, −y, x, w)
    for i in range(3):
        a = E[i, 0]
        b = E[i, 1]
        c = E[i, 2]
        basis[i, 0] = -a * z[1] - b * z[2] - c * z[3]
        basis[i, 1] = a * z[0] + b * z[3] - c * z[2]
        basis[i, 2] = -a * z[3] + b * z[0] + c * z[1]
        basis[i, 3] = a * z[2] - b * z[1] + c * z[0]
    for i in range(4):
        basis[3, i] = z[i]


def measurement_covariance(z: np.ndarray, tilt_var: float, heading_var: float, norm_var: float,
                           E: np.ndarray | None = None) -> np.ndarray:
    """Dense R (4×4) of the accel+mag quaternion: ¼·Γ diag(σ²_tilt, σ²_tilt, σ²_head) Γᵀ + σ²_n z zᵀ,
    where σ are the attitude errors (rad) about the world axes e₁, e₂ (tilt) and e₃ (heading)."""
    u = np.empty((4, 4))
    E = np.eye(3) if E is None else np.ascontiguousarray(E, dtype=np.float64)
    measurement_basis(np.ascontiguousarray(z, dtype=np.float64), E, u)
    r = np.array([tilt_var / 4.0, tilt_var / 4.0, heading_var / 4.0, norm_var])
    return u.T @ np.diag(r) @ u
