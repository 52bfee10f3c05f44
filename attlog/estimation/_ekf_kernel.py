"""The compiled EKF loop (numba). Contiguous float64 arrays and scalars in, no validation: its
one door is `attlog.estimation.stream.run_kernel` (the inputs prepared by `stream.kernel_settings`
and `stream.chunk_inputs`), and `attlog.estimation.ekf.run_ekf` the friendly API over a log."""
from __future__ import annotations

import numpy as np
from numba import njit
from numba import types as nbt

from ..types import (
    FLAG_BAD_DT,
    FLAG_GATED,
    FLAG_HEADING_REJECTED,
    FLAG_INVALID_MEAS,
    FLAG_MAG_DISTURBED,
    FLAG_MAG_USED,
    FLAG_NEW_FIELD,
    FLAG_REACQUIRED,
    FLAG_SATURATED,
    FLAG_SKIPPED,
    FLAG_TILT_REJECTED,
)
from .ekf_model import (
    HELPER_OPTIONS,
    KERNEL_OPTIONS,
    LOOP_PART_OPTIONS,
    N_STATE,
    SUMMED_HELPER_OPTIONS,
    decorrelate_radial,
    measurement_basis,
    norm_observation,
    predict_blocks,
)
from .measurement_models import (  # noqa: F401 - the MC_* bits are the kernel's inputs
    DECOUPLED,
    MC_HEADING,
    MC_INVALID,
    MC_REST,
    MC_TILT,
    QUATERNION,
)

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
P_TILT_GATE = 12  # tilt innovation gate (rad, widened by 3σ of P); inf disables
P_HEAD_GATE = 13  # heading innovation gate (rad, widened by 3σ of P); inf disables
P_REACQUIRE = 14  # after a steady stretch of rejected tilt innovations this long (s), trust them again
P_SCALE_BOUND = 15  # the scale factors are kept within 1 ± this (inf: unbounded)
P_DIP_REF = 16  # dip of the reference field (rad, + down)
P_DIP_TOL = 17  # the field is disturbed when its dip (seen with the predicted tilt) is off by more (rad)
P_SAT = 18  # 3 entries: gyro saturation level per axis (rad/s, inf when none)
P_HEAD_REACQUIRE = 21  # the same for the heading (from a field that passed the norm and dip checks)
P_LP_TAU = 22  # time constant (s) of each of the two stages of the long specific-force low-pass; 0 = raw
P_GATE = 23  # accelerometer gate ε (m/s²): tilt not measured when (‖f̄‖ − g)² > ε²
P_GRAVITY = 24  # g (m/s²)
P_TILT_DYN = 25  # tilt variance per update added per (m/s²)² of low-passed ‖f̄‖ − g
P_LP_CAL_TAU = 26  # time constant (s) with which the frame's calibration follows the estimate
P_LP_QUIET = 27  # time constant (s) of the quiet low-pass, used when it passes the gate
P_NORM_TOL = 28  # the field is disturbed when |‖m‖/‖m_ref‖ − 1| exceeds this (inf disables)
P_NEW_FIELD = 29  # a changed field steady and fixed in the world this long (s) becomes the reference (inf: never)
N_PARAMS = 30

# Layout of the low-pass state `lp` carried across calls: the non-turning frame q_s (body → s,
# never corrected by measurements) [0:4], the long and the quiet low-passed specific force in
# that frame [4:7], [7:10] (NaN before the first sample), the gyro bias [10:13] and reciprocal
# scale factors [13:16] the frame is propagated with — the estimate's bias, and its scale factors
# followed slowly (P_LP_CAL_TAU, every 16 steps), so that the tilt measured while turning fast
# does not feed back at once on the scale factors it corrects — and [16] the steps since they
# were last followed; [17:20] the first stage of the long (second-order) low-pass.
N_LP = 20

#: The innovation gates apply once every gyro bias is known to 0.2 °/s (1σ): before that a large
#: innovation more likely means the prediction drifted than that the measurement is wrong.
GATE_BIAS_VAR = (0.2 * np.pi / 180.0) ** 2

#: Layout of the kernel's `clock` (N_CLOCK,): [0] the time of the last propagated sample (−inf
#: before the first); [CLOCK_TILT : +4] and [CLOCK_HEAD : +4] the current stretch of steady
#: rejected tilt / heading innovations: its start (inf: none), count and mean (2 entries, rad;
#: steady_stretch); [CLOCK_SAT : +3] seconds each gyro axis has read its saturation level in the
#: current run (0: none); [CLOCK_FIELD : +5] the reference field: its norm (as a ratio to the
#: start-up norm), dip (rad) and unit horizontal direction in the world (NaN before the first
#: call: then the settings'); [CLOCK_CAND : +8] the changed field seen since (inf: none), its
#: count, mean norm ratio and sin(dip), the sum of its unit horizontal directions in the world
#: (3) and CLOCK_TURN when it started; [CLOCK_TURN] the angle the body has turned through
#: since the first sample (rad, ∫‖ω − b‖dt); [CLOCK_LEARNT] 1 while the reference is a learnt one.
CLOCK_TILT = 1
CLOCK_HEAD = 5
CLOCK_SAT = 9
CLOCK_FIELD = 12
CLOCK_CAND = 17
CLOCK_TURN = 25
CLOCK_LEARNT = 26
N_CLOCK = 27
#: A changed field becomes the reference only after the body turned through this much while it
#: held (rad): a field fixed to the body (a magnet on the board) keeps its norm when still,
#: but not its direction in the world when the body turns.
NEW_FIELD_TURN = 0.5 * np.pi
#: ... and only when its directions in the world agree: the mean of their unit horizontal
#: directions at least this long (cos 10°).
NEW_FIELD_COHERENCE = np.cos(10.0 * np.pi / 180.0)
#: A stretch of rejected innovations is steady once it holds this many, each within half the
#: gate of their running mean.
STEADY_MIN = 10

HEADING_OK = 0
HEADING_UNDEFINED = 1  # field along the vertical
HEADING_DIP_OFF = 2  # field dip differs from the reference's




@njit(**HELPER_OPTIONS)
def scalar_update(x: np.ndarray, P: np.ndarray, h: np.ndarray, innov: float, r: float,
                  u: np.ndarray, K: np.ndarray) -> float:
    """Scalar measurement on the q block (row h, 4 entries) with the optimal gain K = P h / S,
    for which the Joseph form P⁺ = (I − K hᵀ) P (I − K hᵀ)ᵀ + r K Kᵀ reduces to P − u uᵀ/S
    (u = P h, S = hᵀu + r); returns the NIS ν²/S. Corrections of the bias and scale states are
    limited to 3σ per update (the covariance keeps the optimal gain's)."""
    for i in range(N_STATE):
        u[i] = P[i, 0] * h[0] + P[i, 1] * h[1] + P[i, 2] * h[2] + P[i, 3] * h[3]
    S = u[0] * h[0] + u[1] * h[1] + u[2] * h[2] + u[3] * h[3] + r
    inv_s = 1.0 / S
    for i in range(N_STATE):
        K[i] = u[i] * inv_s
        dx = K[i] * innov
        # a calibration state never jumps by more than 3σ in one update: an innovation that
        # large means the linearisation failed (e.g. after a long outage), not new information
        if i >= 4 and dx * dx > 9.0 * P[i, i]:
            lim = 3.0 * np.sqrt(max(P[i, i], 0.0))
            dx = lim if dx > 0.0 else -lim
        x[i] += dx
    for i in range(N_STATE):
        ki = K[i]
        for j in range(i, N_STATE):
            v = P[i, j] - ki * u[j]
            P[i, j] = v
            P[j, i] = v
    return innov * innov * inv_s


@njit(**SUMMED_HELPER_OPTIONS)
def propagate_covariance(P: np.ndarray, A: np.ndarray, G: np.ndarray, x: np.ndarray, omega: np.ndarray,
                         dt: float, params: np.ndarray, calibrate: bool, T: np.ndarray, B: np.ndarray,
                         omega_m: np.ndarray) -> None:
    """P⁺ = F P Fᵀ + Q using the structure F = [[A, B_b, B_s], [0, I, 0], [0, 0, I]] with
    B_s[:, k] = B_b[:, k]·ω_k, so that [B_b B_s]·M = B_b·(M_b + ω ∘ M_s); x is the predicted state
    (its q spans the radial process-noise term). Scratch: T (4×10), B (4×6). A gyro axis
    at its saturation level (omega_m, the measured rate) read less than the true rate: the
    attitude variance about that body axis grows by (½·level·Δt)², the rate it may have missed."""
    # B[:, 0:3] = ∂q/∂b (∂q/∂s_k = ∂q/∂b_k · ω_k); zero when the calibration is held
    i7 = -1.0 / x[7] if calibrate else 0.0
    i8 = -1.0 / x[8] if calibrate else 0.0
    i9 = -1.0 / x[9] if calibrate else 0.0
    for i in range(4):
        B[i, 0] = G[i, 0] * i7
        B[i, 1] = G[i, 1] * i8
        B[i, 2] = G[i, 2] * i9
    # T = F_q P (4×10), column by column with F_q's entries in registers:
    # F_q P = A P_q + B_b·(P_b + ω ∘ P_s)
    a00, a01, a02, a03 = A[0, 0], A[0, 1], A[0, 2], A[0, 3]
    a10, a11, a12, a13 = A[1, 0], A[1, 1], A[1, 2], A[1, 3]
    a20, a21, a22, a23 = A[2, 0], A[2, 1], A[2, 2], A[2, 3]
    a30, a31, a32, a33 = A[3, 0], A[3, 1], A[3, 2], A[3, 3]
    b00, b01, b02 = B[0, 0], B[0, 1], B[0, 2]
    b10, b11, b12 = B[1, 0], B[1, 1], B[1, 2]
    b20, b21, b22 = B[2, 0], B[2, 1], B[2, 2]
    b30, b31, b32 = B[3, 0], B[3, 1], B[3, 2]
    w0, w1, w2 = omega[0], omega[1], omega[2]
    for j in range(N_STATE):
        p0 = P[0, j]
        p1 = P[1, j]
        p2 = P[2, j]
        p3 = P[3, j]
        y0 = P[4, j] + w0 * P[7, j]
        y1 = P[5, j] + w1 * P[8, j]
        y2 = P[6, j] + w2 * P[9, j]
        T[0, j] = a00 * p0 + a01 * p1 + a02 * p2 + a03 * p3 + b00 * y0 + b01 * y1 + b02 * y2
        T[1, j] = a10 * p0 + a11 * p1 + a12 * p2 + a13 * p3 + b10 * y0 + b11 * y1 + b12 * y2
        T[2, j] = a20 * p0 + a21 * p1 + a22 * p2 + a23 * p3 + b20 * y0 + b21 * y1 + b22 * y2
        T[3, j] = a30 * p0 + a31 * p1 + a32 * p2 + a33 * p3 + b30 * y0 + b31 * y1 + b32 * y2
    # Z = T_b + ω ∘ T_s (4×3, in B[:, 3:6]); P_qq = T F_qᵀ + Q_qq ; P_q,bs = T[:, 4:]
    for i in range(4):
        for k in range(3):
            B[i, 3 + k] = T[i, 4 + k] + omega[k] * T[i, 7 + k]
    inv_dt = 1.0 / dt
    c0 = params[P_GYRO_PSD] * inv_dt / (x[7] * x[7])
    c1 = params[P_GYRO_PSD + 1] * inv_dt / (x[8] * x[8])
    c2 = params[P_GYRO_PSD + 2] * inv_dt / (x[9] * x[9])
    rw = params[P_NORM_RW]
    for i in range(4):
        for j in range(i, 4):
            v = (T[i, 0] * A[j, 0] + T[i, 1] * A[j, 1] + T[i, 2] * A[j, 2] + T[i, 3] * A[j, 3]
                 + B[i, 3] * B[j, 0] + B[i, 4] * B[j, 1] + B[i, 5] * B[j, 2]
                 + G[i, 0] * G[j, 0] * c0 + G[i, 1] * G[j, 1] * c1 + G[i, 2] * G[j, 2] * c2
                 + rw * x[i] * x[j])
            P[i, j] = v
            P[j, i] = v
        for j in range(4, N_STATE):
            P[i, j] = T[i, j]
            P[j, i] = T[i, j]
    if calibrate:
        for k in range(3):
            P[4 + k, 4 + k] += params[P_BIAS_RW] * dt
            P[7 + k, 7 + k] += params[P_SCALE_RW] * dt
    for a in range(3):
        level = params[P_SAT + a]
        if abs(omega_m[a]) >= level:
            qn2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3]
            var = (0.5 * level * dt) ** 2 / qn2
            # column a+1 of L(q): the direction of a rotation about body axis a
            if a == 0:
                h0, h1, h2, h3 = -x[1], x[0], x[3], -x[2]
            elif a == 1:
                h0, h1, h2, h3 = -x[2], -x[3], x[0], x[1]
            else:
                h0, h1, h2, h3 = -x[3], x[2], -x[1], x[0]
            hv = (h0, h1, h2, h3)
            for i in range(4):
                for j in range(4):
                    P[i, j] += 0.25 * var * hv[i] * hv[j]


@njit(**SUMMED_HELPER_OPTIONS)
def state_sigmas(x: np.ndarray, P: np.ndarray, h: np.ndarray, out: np.ndarray) -> None:
    """1σ of [attitude about body x, y, z (rad), b (3), s (3)] from P: with q_true = q ⊗ [1, δθ/2],
    δθ_i = 2·(L(q) e_i)ᵀ δq / ‖q‖² (h is a 4-element scratch array)."""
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
        out[a] = 2.0 * np.sqrt(max(v, 0.0)) / qn2
    for a in range(6):
        out[3 + a] = np.sqrt(max(P[4 + a, 4 + a], 0.0))


@njit(**SUMMED_HELPER_OPTIONS)
def inflate_attitude(P: np.ndarray, rows: np.ndarray, angle_var: float) -> None:
    """P_qq += ¼·angle_var·Σ_r u_r u_rᵀ over the rows u_r of `rows` (measurement_basis rows, e.g.
    basis[0:3]): attitude variance about those world axes."""
    for r in range(rows.shape[0]):
        for i in range(4):
            for j in range(4):
                P[i, j] += 0.25 * angle_var * rows[r, i] * rows[r, j]


@njit(**HELPER_OPTIONS)
def rotate_into(q: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out = C(q)·v for a unit quaternion q (body → world)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = (1 - 2 * (y * y + z * z)) * v[0] + 2 * (x * y - w * z) * v[1] + 2 * (x * z + w * y) * v[2]
    out[1] = 2 * (x * y + w * z) * v[0] + (1 - 2 * (x * x + z * z)) * v[1] + 2 * (y * z - w * x) * v[2]
    out[2] = 2 * (x * z - w * y) * v[0] + 2 * (y * z + w * x) * v[1] + (1 - 2 * (x * x + y * y)) * v[2]


@njit(**HELPER_OPTIONS)
def lowpass_step(lp: np.ndarray, f: np.ndarray, dq: np.ndarray, a_long: float, a_quiet: float,
                 v: np.ndarray) -> None:
    """One step of the specific-force low-passes in the non-turning frame (docs/ekf.md): q_s ← q_s ⊗ Δq
    (Δq unnormalised is fine; NaN: not turned), then f̄ ← f̄ + α(C(q_s)·f − f̄) for the quiet
    low-pass and the same twice in cascade (second order, critically damped) for the long one;
    α ≥ 1 (and a NaN state) restarts them at this sample."""
    if lp[0] != lp[0]:
        lp[0] = 1.0
        lp[1] = 0.0
        lp[2] = 0.0
        lp[3] = 0.0
    elif dq[0] == dq[0]:
        a0 = lp[0] * dq[0] - lp[1] * dq[1] - lp[2] * dq[2] - lp[3] * dq[3]
        a1 = lp[0] * dq[1] + lp[1] * dq[0] + lp[2] * dq[3] - lp[3] * dq[2]
        a2 = lp[0] * dq[2] - lp[1] * dq[3] + lp[2] * dq[0] + lp[3] * dq[1]
        a3 = lp[0] * dq[3] + lp[1] * dq[2] - lp[2] * dq[1] + lp[3] * dq[0]
        # back to unit norm to first order (the step's norm differs from 1 by (|ω|Δt/2)²)
        nq = 1.5 - 0.5 * (a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3)
        lp[0] = a0 * nq
        lp[1] = a1 * nq
        lp[2] = a2 * nq
        lp[3] = a3 * nq
    if not (np.isfinite(f[0]) and np.isfinite(f[1]) and np.isfinite(f[2])):
        return
    rotate_into(lp[0:4], f, v)
    if lp[4] != lp[4]:
        a_long = 1.0
        a_quiet = 1.0
    for i in range(3):
        lp[17 + i] = v[i] if a_long >= 1.0 else lp[17 + i] + a_long * (v[i] - lp[17 + i])
        lp[4 + i] = v[i] if a_long >= 1.0 else lp[4 + i] + a_long * (lp[17 + i] - lp[4 + i])
        lp[7 + i] = v[i] if a_quiet >= 1.0 else lp[7 + i] + a_quiet * (v[i] - lp[7 + i])


@njit(**HELPER_OPTIONS)
def lowpassed_gravity(q_s: np.ndarray, f_bar: np.ndarray, g_b: np.ndarray, qc: np.ndarray) -> float:
    """The body gravity direction g_b = −C(q_s)ᵀ f̄/‖f̄‖ = −C(q_s*)·f̄/‖f̄‖ from a low-passed specific
    force f̄ (lp[4:7] the long, lp[7:10] the quiet one) in the non-turning frame q_s (lp[0:4]);
    returns ‖f̄‖ (0 when undefined). qc: 4-element scratch."""
    nf = np.sqrt(f_bar[0] * f_bar[0] + f_bar[1] * f_bar[1] + f_bar[2] * f_bar[2])
    if not nf > 0.0:
        return 0.0
    qc[0] = q_s[0]
    for i in range(1, 4):
        qc[i] = -q_s[i]
    rotate_into(qc, f_bar, g_b)
    for i in range(3):
        g_b[i] = -g_b[i] / nf
    return nf


@njit(**HELPER_OPTIONS)
def turn_by(p0: float, p1: float, p2: float, p3: float, q: np.ndarray, out: np.ndarray) -> None:
    """out = p ⊗ q for an unnormalised rotation quaternion p = (p0, p1, p2, p3) (normalised here)."""
    n = 1.0 / np.sqrt(p0 * p0 + p1 * p1 + p2 * p2 + p3 * p3)
    p0 *= n
    p1 *= n
    p2 *= n
    p3 *= n
    out[0] = p0 * q[0] - p1 * q[1] - p2 * q[2] - p3 * q[3]
    out[1] = p0 * q[1] + p1 * q[0] + p2 * q[3] - p3 * q[2]
    out[2] = p0 * q[2] - p1 * q[3] + p2 * q[0] + p3 * q[1]
    out[3] = p0 * q[3] + p1 * q[2] - p2 * q[1] + p3 * q[0]


@njit(**SUMMED_HELPER_OPTIONS)
def unit_attitude(x: np.ndarray, qn: np.ndarray) -> None:
    """qn = x's attitude quaternion brought to unit norm."""
    qnorm = np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3])
    for i in range(4):
        qn[i] = x[i] / qnorm


@njit(**SUMMED_HELPER_OPTIONS)
def seen_up(qn: np.ndarray, m_b: np.ndarray, E: np.ndarray, v: np.ndarray) -> float:
    """The body field direction m_b seen in the world with the attitude qn (into v) and its
    vertical component e₃·v, the sine of its dip."""
    rotate_into(qn, m_b, v)
    return v[0] * E[2, 0] + v[1] * E[2, 1] + v[2] * E[2, 2]


@njit(**SUMMED_HELPER_OPTIONS)
def decoupled_measurement(qn: np.ndarray, g_b: np.ndarray, m_b: np.ndarray, use_tilt: bool, use_heading: bool,
                          E: np.ndarray, m_ref_h: np.ndarray, up_lo: float, up_hi: float,
                          v: np.ndarray, tmp: np.ndarray, z: np.ndarray) -> int:
    """Tilt/heading-decoupled accel+mag quaternion (docs/ekf.md): z = q_h ⊗ q_t ⊗ q̂, with q_t the
    shortest world rotation taking the measured gravity direction d = C(q̂)·g_b onto the vertical
    e₃, [1 + d·e₃, d × e₃] normalised, and q_h the rotation about e₃ taking the horizontal part h
    of the field seen with the predicted attitude, C(q̂)·m_b, onto the reference's m_h,
    [‖h‖ + h·m_h, h × m_h] normalised (no trigonometry). The magnetometer can only turn the
    estimate about the vertical; the accelerometer only tilts it. The field's dip is off when
    its vertical component sin(dip) = C(q̂)·m_b · e₃ lies outside [up_lo, up_hi]. Returns
    HEADING_OK, HEADING_DIP_OFF or HEADING_UNDEFINED (field along the vertical)."""
    for i in range(4):
        z[i] = qn[i]
    if use_tilt:
        rotate_into(qn, g_b, v)
        ax = v[1] * E[2, 2] - v[2] * E[2, 1]
        ay = v[2] * E[2, 0] - v[0] * E[2, 2]
        az = v[0] * E[2, 1] - v[1] * E[2, 0]
        cs = v[0] * E[2, 0] + v[1] * E[2, 1] + v[2] * E[2, 2]
        if ax * ax + ay * ay + az * az > 1e-30 and cs > -1.0 + 1e-12:
            for i in range(4):
                tmp[i] = z[i]
            turn_by(1.0 + cs, ax, ay, az, tmp, z)
    if use_heading:
        up = seen_up(qn, m_b, E, v)  # the predicted tilt, so that accelerometer errors stay out of heading
        if up < up_lo or up > up_hi:
            return HEADING_DIP_OFF
        hx = v[0] - up * E[2, 0]
        hy = v[1] - up * E[2, 1]
        hz = v[2] - up * E[2, 2]
        hn = np.sqrt(hx * hx + hy * hy + hz * hz)
        if hn < 1e-6:
            return HEADING_UNDEFINED
        # (h × m_h) is along e₃; its component and h·m_h give the half-angle quaternion
        cz = (hy * m_ref_h[2] - hz * m_ref_h[1]) * E[2, 0] + (hz * m_ref_h[0] - hx * m_ref_h[2]) * E[2, 1] \
            + (hx * m_ref_h[1] - hy * m_ref_h[0]) * E[2, 2]
        dot = hx * m_ref_h[0] + hy * m_ref_h[1] + hz * m_ref_h[2]
        w = hn + dot
        if w < 1e-12 * hn:  # h opposite to m_h: half a turn about e₃
            w = 0.0
            cz = hn
        for i in range(4):
            tmp[i] = z[i]
        turn_by(w, cz * E[2, 0], cz * E[2, 1], cz * E[2, 2], tmp, z)
    return HEADING_OK


@njit(**HELPER_OPTIONS)
def quaternion_measurement(q_m: np.ndarray, x: np.ndarray, usable: bool, z: np.ndarray, use_row: np.ndarray) -> bool:
    """The paper's accel+mag measurement (docs/ekf.md): the Wahba quaternion q_m as a whole,
    flipped to the predicted hemisphere (z = −q_m if q_mᵀq < 0), all four rows; only when both
    the tilt and the heading are usable. Returns whether there is a measurement."""
    if not usable:
        return False
    dot = 0.0
    for i in range(4):
        z[i] = q_m[i]
        dot += z[i] * x[i]
    if dot < 0.0:
        for i in range(4):
            z[i] = -z[i]
    for i in range(4):
        use_row[i] = True
    return True


@njit(**LOOP_PART_OPTIONS)
def accel_gate(lp: np.ndarray, grav: float, gate2: float, r_tilt: float, tilt_dyn: float, g_b: np.ndarray,
               tmp: np.ndarray) -> tuple[bool, bool, float]:
    """The accelerometer at a tilt instant (paper §3 on the low-passed force): the gravity
    direction g_b from the quiet low-pass while it passes the gate (‖f̄‖ − g)² ≤ ε², else from
    the long one. Returns (tilt usable, gated, the tilt rows' variance: r_tilt grown by
    tilt_dyn·(‖f̄‖ − g)²/4 with what the low-pass left)."""
    nf = lowpassed_gravity(lp[0:4], lp[7:10], g_b, tmp)
    if not (nf - grav) ** 2 <= gate2:
        nf = lowpassed_gravity(lp[0:4], lp[4:7], g_b, tmp)
    if not nf > 0.0:
        return False, False, r_tilt
    if (nf - grav) ** 2 > gate2:
        return False, True, r_tilt
    return True, False, r_tilt + tilt_dyn * (nf - grav) ** 2 / 4.0


@njit(**LOOP_PART_OPTIONS)
def accel_mag_measurement(model: int, q_m: np.ndarray, m_b: np.ndarray, x: np.ndarray, g_b: np.ndarray,
                          tilt_ok: bool, head_ok: bool, E: np.ndarray, m_ref_h: np.ndarray, up_lo: float,
                          up_hi: float, qn: np.ndarray, v3: np.ndarray, tmp: np.ndarray, z: np.ndarray,
                          use_row: np.ndarray) -> tuple[bool, bool, bool]:
    """The accel+mag measurement z of the model (measurement_models.py; one branch per model
    code) and the basis rows of it to apply (use_row), from the Wahba quaternion q_m or the
    low-passed gravity direction g_b and the field direction m_b, at the state x after the norm
    update. Returns (a measurement, used whole or not at all, the field's dip was off)."""
    if model == QUATERNION:
        return quaternion_measurement(q_m, x, tilt_ok and head_ok, z, use_row), True, False
    if model == DECOUPLED:
        unit_attitude(x, qn)
        status = decoupled_measurement(qn, g_b, m_b, tilt_ok, head_ok, E, m_ref_h, up_lo, up_hi, v3, tmp, z)
        use_row[0] = tilt_ok
        use_row[1] = tilt_ok
        use_row[2] = head_ok and status == HEADING_OK
        use_row[3] = False
        return tilt_ok or use_row[2], False, head_ok and status == HEADING_DIP_OFF
    return False, False, False


#: Above this correction angle (rad) an accepted accel+mag correction is made on the rotation
#: itself (rotate_toward) instead of by adding to q, which is only right for small angles.
LARGE_CORRECTION = 10.0 * np.pi / 180.0


@njit(**HELPER_OPTIONS)
def _row_variance(P: np.ndarray, basis: np.ndarray, r: int) -> float:
    """u_rᵀ P_qq u_r: P's variance along measurement-basis row r (quaternion units)."""
    v = 0.0
    for i in range(4):
        for j in range(4):
            v += basis[r, i] * P[i, j] * basis[r, j]
    return max(v, 0.0)


@njit(**HELPER_OPTIONS)
def rotate_toward(x: np.ndarray, P: np.ndarray, z: np.ndarray, basis: np.ndarray, e3: np.ndarray, tilt: bool,
                  heading: bool, r_tilt: float, r_head: float, q: np.ndarray, d: np.ndarray) -> None:
    """Turn x's attitude toward the measurement z on the rotation itself (docs/ekf.md §Large
    corrections): δ = z ⊗ q̂* = T ⊗ S with T about the vertical e₃ (heading) and S about a
    horizontal axis (tilt); q ← T_f ⊗ S_f ⊗ q̂ where each is turned by the gain's share
    f = v/(v + r) of its angle (v: P along those rows of `basis`, the measurement basis at the
    prediction q̂; r: the rows' measurement variance),
    the part the additive update would move for a small angle. q, d: 4-element scratch."""
    qn = np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3])
    for i in range(4):
        q[i] = x[i] / qn
    # d = z ⊗ q*, the shorter way round
    d[0] = z[0] * q[0] + z[1] * q[1] + z[2] * q[2] + z[3] * q[3]
    d[1] = q[0] * z[1] - z[0] * q[1] - (z[2] * q[3] - z[3] * q[2])
    d[2] = q[0] * z[2] - z[0] * q[2] - (z[3] * q[1] - z[1] * q[3])
    d[3] = q[0] * z[3] - z[0] * q[3] - (z[1] * q[2] - z[2] * q[1])
    if d[0] < 0.0:
        for i in range(4):
            d[i] = -d[i]
    # twist about e3: T = (d0, (dv·e3) e3)/norm; swing S = T* ⊗ d
    s = d[1] * e3[0] + d[2] * e3[1] + d[3] * e3[2]
    nt = np.sqrt(d[0] * d[0] + s * s)
    t0, ts = (d[0] / nt, s / nt) if nt > 1e-12 else (1.0, 0.0)
    s0 = t0 * d[0] + ts * s
    s1 = t0 * d[1] - ts * e3[0] * d[0] - ts * (e3[1] * d[3] - e3[2] * d[2])
    s2 = t0 * d[2] - ts * e3[1] * d[0] - ts * (e3[2] * d[1] - e3[0] * d[3])
    s3 = t0 * d[3] - ts * e3[2] * d[0] - ts * (e3[0] * d[2] - e3[1] * d[1])
    if tilt:
        f = 0.5 * (_row_variance(P, basis, 0) + _row_variance(P, basis, 1))
        f = f / (f + r_tilt)
        sv = np.sqrt(s1 * s1 + s2 * s2 + s3 * s3)
        if sv > 1e-15:
            half = f * np.arctan2(sv, s0)
            c = np.sin(half) / sv
            turn_by(np.cos(half), c * s1, c * s2, c * s3, q, d)
            for i in range(4):
                q[i] = d[i]
    if heading:
        f = _row_variance(P, basis, 2)
        f = f / (f + r_head)
        half = f * np.arctan2(ts, t0)
        c = np.sin(half)
        turn_by(np.cos(half), c * e3[0], c * e3[1], c * e3[2], q, d)
        for i in range(4):
            q[i] = d[i]
    for i in range(4):
        x[i] = q[i] * qn


@njit(**HELPER_OPTIONS)
def dip_bounds(dip: float, tol: float) -> tuple[float, float]:
    """The dip check's bounds on sin(dip) (monotonic on ±90°: no arcsin per sample) for the
    reference dip ± tol (rad); no bounds when tol ≥ π."""
    if tol >= np.pi:
        return -2.0, 2.0
    return np.sin(max(dip - tol, -0.5 * np.pi)), np.sin(min(dip + tol, 0.5 * np.pi))


@njit(**HELPER_OPTIONS)
def learn_field(clock: np.ndarray, t_k: float, qn: np.ndarray, m_b: np.ndarray, ratio: float, E: np.ndarray,
                norm_tol: float, dip_tol: float, hold_s: float, v: np.ndarray) -> bool:
    """Follow a field that departs from the reference (docs/ekf.md §A field that changes and
    stays changed): the candidate in clock[CLOCK_CAND:] continues while each reading's norm
    ratio stays within norm_tol of the candidate's mean and its dip (seen with the predicted
    attitude qn) within dip_tol, else starts again at this one. When it has held for hold_s,
    while the body turned through NEW_FIELD_TURN, with its horizontal directions in the world
    agreeing (NEW_FIELD_COHERENCE), and differing from the reference by more than twice a
    tolerance in norm or dip, it becomes the reference in clock[CLOCK_FIELD:] — its mean norm,
    dip and horizontal direction (the heading the gyro carried through the change) — and True
    is returned. v: 3-element scratch."""
    up = seen_up(qn, m_b, E, v)
    hx = v[0] - up * E[2, 0]
    hy = v[1] - up * E[2, 1]
    hz = v[2] - up * E[2, 2]
    hn = np.sqrt(hx * hx + hy * hy + hz * hz)
    if hn < 1e-6 or ratio != ratio:
        clock[CLOCK_CAND] = np.inf
        return False
    c = CLOCK_CAND
    n = clock[c + 1]
    fresh = clock[c] == np.inf
    if not fresh:
        fresh = (abs(ratio - clock[c + 2]) > norm_tol * clock[c + 2]
                 or abs(np.arcsin(min(max(up, -1.0), 1.0)) - np.arcsin(min(max(clock[c + 3], -1.0), 1.0))) > dip_tol)
    if fresh:
        clock[c] = t_k
        n = 0.0
        clock[c + 2] = 0.0
        clock[c + 3] = 0.0
        clock[c + 4] = 0.0
        clock[c + 5] = 0.0
        clock[c + 6] = 0.0
        clock[c + 7] = clock[CLOCK_TURN]
    n += 1.0
    clock[c + 1] = n
    clock[c + 2] += (ratio - clock[c + 2]) / n
    clock[c + 3] += (up - clock[c + 3]) / n
    clock[c + 4] += hx / hn
    clock[c + 5] += hy / hn
    clock[c + 6] += hz / hn
    if t_k - clock[c] < hold_s or clock[CLOCK_TURN] - clock[c + 7] < NEW_FIELD_TURN:
        return False
    sn = np.sqrt(clock[c + 4] ** 2 + clock[c + 5] ** 2 + clock[c + 6] ** 2)
    if sn < NEW_FIELD_COHERENCE * n:
        return False
    # a field within twice the checks' tolerances of the reference is that field wandering,
    # which the reference outlasts: only a clear change is learnt
    f = CLOCK_FIELD
    dip = np.arcsin(min(max(clock[c + 3], -1.0), 1.0))
    if abs(clock[c + 2] / clock[f] - 1.0) <= 2.0 * norm_tol and abs(dip - clock[f + 1]) <= 2.0 * dip_tol:
        return False
    clock[f] = clock[c + 2]
    clock[f + 1] = dip
    for i in range(3):
        clock[f + 2 + i] = clock[c + 4 + i] / sn
    clock[c] = np.inf
    return True


@njit(**HELPER_OPTIONS)
def steady_stretch(clock: np.ndarray, c: int, t_k: float, a0: float, a1: float, tol: float) -> float:
    """Extend the stretch of steady rejected innovations kept in clock[c] (its start),
    clock[c + 1] (its count) and clock[c + 2 : c + 4] (their running mean, rad): the rejected
    innovation (a0, a1) continues it when within tol of the mean, else starts a new one at t_k.
    Returns how long the stretch has lasted (s), or −1 while it holds fewer than STEADY_MIN."""
    n = clock[c + 1]
    d0 = a0 - clock[c + 2]
    d1 = a1 - clock[c + 3]
    if clock[c] == np.inf or d0 * d0 + d1 * d1 > tol * tol:
        clock[c] = t_k
        clock[c + 1] = 1.0
        clock[c + 2] = a0
        clock[c + 3] = a1
        return -1.0
    n += 1.0
    clock[c + 1] = n
    clock[c + 2] += d0 / n
    clock[c + 3] += d1 / n
    return t_k - clock[c] if n >= STEADY_MIN else -1.0


@njit(**LOOP_PART_OPTIONS)
def innovation_gates(x: np.ndarray, P: np.ndarray, z: np.ndarray, basis: np.ndarray, E: np.ndarray,
                     use_row: np.ndarray, t_k: float, at_rest: bool, params: np.ndarray, clock: np.ndarray,
                     innov: np.ndarray, sig_p: np.ndarray, basis_q: np.ndarray) -> int:
    """The innovation gates (docs/ekf.md §Innovation gates): the world-frame correction angles
    2·basis·(z − q) about the tilt axes and about e₃, against tilt / heading gate + 3σ of P,
    once the gyro biases are known. A rejected row is dropped (use_row), unless the prediction
    is taken to be lost — the tilt at rest; either after a steady stretch of rejections
    (steady_stretch, within half its gate of their mean) longer than P_REACQUIRE (tilt) or
    P_HEAD_REACQUIRE (heading) — and P is widened about those axes instead. The stretches are
    kept in clock[CLOCK_TILT:] and clock[CLOCK_HEAD:] (start inf: none); an accepted
    innovation ends its group's (and a disturbed field the heading's, in ekf_loop). Returns the
    FLAG_* bits."""
    flags = 0
    # innovation gates on the world-frame rotation angles (2·basis·(z − q)), widened by 3σ of P
    for r in range(4):
        innov[r] = (basis[r, 0] * (z[0] - x[0]) + basis[r, 1] * (z[1] - x[1])
                    + basis[r, 2] * (z[2] - x[2]) + basis[r, 3] * (z[3] - x[3]))
    # the prediction's σ about the world axes, along the basis at the prediction q̂ (basis_q: at
    # a measurement far from q̂ the basis there would see little of the prediction's variance)
    measurement_basis(x[0:4], E, basis_q)
    for r in range(3):
        sig_p[r] = 2.0 * np.sqrt(_row_variance(P, basis_q, r))
    # a prediction is only worth gating against once the gyro biases are known
    known = max(P[4, 4], max(P[5, 5], P[6, 6])) < GATE_BIAS_VAR
    if use_row[0]:
        ang = 2.0 * np.sqrt(innov[0] * innov[0] + innov[1] * innov[1])
        gate = params[P_TILT_GATE]
        if known and ang > gate + 3.0 * np.sqrt(sig_p[0] * sig_p[0] + sig_p[1] * sig_p[1]):
            # at rest the accelerometer is right: a large tilt innovation means the prediction
            # is lost; so does a steady one that lasts (the measurement agrees with itself)
            if at_rest or steady_stretch(clock, CLOCK_TILT, t_k, 2.0 * innov[0], 2.0 * innov[1],
                                         0.5 * gate) > params[P_REACQUIRE]:
                inflate_attitude(P, basis[0:2], ang * ang)
                flags |= FLAG_REACQUIRED
                clock[CLOCK_TILT] = np.inf
            else:
                use_row[0] = False
                use_row[1] = False
                flags |= FLAG_TILT_REJECTED
        else:
            clock[CLOCK_TILT] = np.inf
    if use_row[2]:
        ang = abs(2.0 * innov[2])
        gate = params[P_HEAD_GATE]
        if known and ang > gate + 3.0 * sig_p[2]:
            # the field passed the norm and dip checks: a steady heading innovation that lasts
            # means the heading prediction, not the field, is wrong
            if steady_stretch(clock, CLOCK_HEAD, t_k, 2.0 * innov[2], 0.0, 0.5 * gate) > params[P_HEAD_REACQUIRE]:
                inflate_attitude(P, basis[2:3], ang * ang)
                flags |= FLAG_REACQUIRED
                clock[CLOCK_HEAD] = np.inf
            else:
                use_row[2] = False
                flags |= FLAG_HEADING_REJECTED
        else:
            clock[CLOCK_HEAD] = np.inf
    return flags


@njit(**HELPER_OPTIONS)
def bound_scales(x: np.ndarray, P: np.ndarray, bound: float) -> None:
    """Keep each scale factor within 1 ± bound (docs/ekf.md §Scale-factor bound): one beyond it
    is projected onto the bound with the states correlated with it (x += P e_s (d − s)/P_ss, the
    estimate projection of a constrained Kalman filter); P is kept. One projection can move
    another scale factor past its bound: that one is then set on it."""
    for a in range(3):
        i = 7 + a
        s = x[i]
        d = min(max(s, 1.0 - bound), 1.0 + bound)
        if d != s and P[i, i] > 0.0:
            c = (d - s) / P[i, i]
            for j in range(N_STATE):
                x[j] += P[j, i] * c
            x[i] = d
    for i in range(7, 10):
        x[i] = min(max(x[i], 1.0 - bound), 1.0 + bound)


@njit(**LOOP_PART_OPTIONS)
def apply_rows(x: np.ndarray, P: np.ndarray, z: np.ndarray, basis: np.ndarray, use_row: np.ndarray, r_tilt: float,
               rvar: np.ndarray, h: np.ndarray, u: np.ndarray, K: np.ndarray, turned_tilt: bool,
               turned_heading: bool) -> tuple[float, bool]:
    """The accel+mag rows kept, one scalar update each (docs/ekf.md: the batch update of those
    rows), the innovation u_rᵀ(z − q) at the current q; the tilt rows with variance r_tilt.
    Rows whose correction rotate_toward made (turned_tilt: rows 0, 1; turned_heading: row 2)
    update the covariance only. Returns (NIS summed over them, whether any was applied)."""
    nis = 0.0
    applied = False
    for r in range(4):
        if not use_row[r]:
            continue
        for i in range(4):
            h[i] = basis[r, i]
        iv = h[0] * (z[0] - x[0]) + h[1] * (z[1] - x[1]) + h[2] * (z[2] - x[2]) + h[3] * (z[3] - x[3])
        if (r < 2 and turned_tilt) or (r == 2 and turned_heading):
            iv = 0.0
        nis += scalar_update(x, P, h, iv, r_tilt if r < 2 else rvar[r], u, K)
        applied = True
    return nis, applied


_V, _M = nbt.float64[::1], nbt.float64[:, ::1]
#: The argument types ekf.run_kernel gives ekf_loop (C-contiguous, writeable; one compilation):
#: t, omega_m, f_m, meas_q, m_dir, meas_code, x, P, clock, lp, params, calibrate, model, E,
#: m_ref_h, out_x, out_sigma, out_flags, out_nis, out_rtilt, out_P, out_prop.
EKF_LOOP_ARGS = (_V, _M, _M, _M, _M, nbt.int8[::1], _V, _M, _V, _V, _V, nbt.boolean, nbt.int64, _M, _V,
                 _M, _M, nbt.uint16[::1], _V, _V, nbt.float64[:, :, ::1], _M)


_F = nbt.float64
#: The argument types ekf_loop calls the helpers it types last with (the LLVM-inlined ones after
#: the prediction), last first: on a cold cache attlog.compiled compiles them here while another
#: process starts on ekf_loop, which then finds them in the cache.
LATE_HELPER_ARGS = {
    "turn_by": (_F, _F, _F, _F, _V, _V),
    "quaternion_measurement": (_V, _V, nbt.boolean, _V, nbt.boolean[::1]),
    "lowpassed_gravity": (_V, _V, _V, _V),
    "scalar_update": (_V, _M, _V, _F, _F, _V, _V),
    "norm_observation": (_V, _V),
    "lowpass_step": (_V, _V, _V, _F, _F, _V),
}


@njit(**KERNEL_OPTIONS)
def ekf_loop(t: np.ndarray, omega_m: np.ndarray, f_m: np.ndarray, meas_q: np.ndarray, m_dir: np.ndarray,
             meas_code: np.ndarray, x: np.ndarray, P: np.ndarray, clock: np.ndarray, lp: np.ndarray,
             params: np.ndarray, calibrate: bool, model: int, E: np.ndarray, m_ref_h: np.ndarray,
             out_x: np.ndarray, out_sigma: np.ndarray, out_flags: np.ndarray, out_nis: np.ndarray,
             out_rtilt: np.ndarray, out_P: np.ndarray, out_prop: np.ndarray) -> float:
    """Run the EKF over every IMU sample; x, P and clock are updated in place, so that a log can
    be run in chunks with the same result as in one pass. Per sample: the time step (prediction,
    or a skipped, bad or gap step), the specific-force low-passes, the norm pseudo-observation,
    accel_gate, accel_mag_measurement of the measurement model `model` (its code in
    measurement_models.MODELS), innovation_gates, apply_rows, the outputs.

    clock (N_CLOCK,): the time of the last propagated sample, the stretches of steady rejected
    innovations, the runs at a gyro's rail (layout at N_CLOCK); returns clock[0].
    lp (N_LP,): the specific-force low-pass state (lowpass_step), carried like clock.
    Measurement inputs per IMU sample: f_m the specific force, meas_code bits (MC_*), meas_q the
    Wahba quaternion (paper model), m_dir (n, 4) the unit body field direction (decoupled model) and
    the field's norm as a ratio to the start-up norm (NaN: unknown); E (3×3) the
    world axes (rows, e₃ vertical) and m_ref_h the unit horizontal reference field. The tilt is
    measured from the low-passed specific force, gated on its norm (paper §3).
    Outputs: out_x (n,10) state, out_sigma (n,9) 1σ of [attitude about body x,y,z (rad), b, s],
    out_flags (n,) FLAG_* bits, out_nis (n,) NIS of the applied accel+mag rows (NaN where none),
    out_rtilt (n,) the variance of each applied tilt row (NaN where none);
    for the smoother (pass empty arrays otherwise): out_P (n,10,10) the updated covariance and
    out_prop (n,2) how the step was propagated: [Δt used (0: not propagated), attitude variance
    added after it (a gap, or the end of a run at a gyro's rail)]."""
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
    qn = np.empty(4)
    v3 = np.empty(3)
    tmp = np.empty(4)
    basis = np.empty((4, 4))
    basis_q = np.empty((4, 4))
    innov = np.empty(4)
    sig_p = np.empty(3)
    g_b = np.empty(3)
    no_turn = np.full(4, np.nan)
    use_row = np.empty(4, dtype=np.bool_)
    rvar = np.empty(4)
    rvar[0] = params[P_TILT] / 4.0
    rvar[1] = params[P_TILT] / 4.0
    rvar[2] = params[P_HEADING] / 4.0
    rvar[3] = params[P_MEAS_NORM]
    inv_tau = 1.0 / params[P_LP_TAU] if params[P_LP_TAU] > 0.0 else np.inf
    inv_tau_quiet = 1.0 / params[P_LP_QUIET] if params[P_LP_QUIET] > 0.0 else np.inf
    # the reference field: the settings' before the first sample, then the one carried in clock
    if clock[CLOCK_FIELD] != clock[CLOCK_FIELD]:
        clock[CLOCK_FIELD] = 1.0
        clock[CLOCK_FIELD + 1] = params[P_DIP_REF]
        for i in range(3):
            clock[CLOCK_FIELD + 2 + i] = m_ref_h[i]
    m_ref = clock[CLOCK_FIELD + 2:CLOCK_FIELD + 5].copy()
    up_lo, up_hi = dip_bounds(clock[CLOCK_FIELD + 1], params[P_DIP_TOL])
    inv_cal = 1.0 / params[P_LP_CAL_TAU] if params[P_LP_CAL_TAU] > 0.0 else np.inf
    gate2 = params[P_GATE] ** 2
    grav = params[P_GRAVITY]
    max_dt = params[P_MAX_DT]
    t_prev = clock[0]
    sat_run = clock[CLOCK_SAT:CLOCK_SAT + 3].copy()
    store = out_P.shape[0] == n
    for k in range(n):
        # the time step (docs/ekf.md §Time steps): skipped, time origin, bad, gap or prediction
        flags = 0
        dt_used = 0.0
        gap_var = 0.0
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
                measurement_basis(x[0:4], E, basis)
                inflate_attitude(P, basis[0:3], var)
                gap_var = var
                t_prev = t[k]
            else:
                predict_blocks(x, omega_m[k], dt, x_new, A, G, omega, dq, jac)
                for i in range(N_STATE):
                    x[i] = x_new[i]
                propagate_covariance(P, A, G, x, omega, dt, params, calibrate, T, B, omega_m[k])
                dt_used = dt
                t_prev = t[k]
                clock[CLOCK_TURN] += np.sqrt(omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2]) * dt
                # a run of readings at a gyro's rail missed a rotation that grows with the run,
                # not with its square root: when the run ends, widen the attitude by one rail
                # rate over the run (1σ: a true rate up to twice the rail)
                sat_var = 0.0
                for a in range(3):
                    if abs(omega_m[k, a]) >= params[P_SAT + a]:
                        flags |= FLAG_SATURATED
                        sat_run[a] += dt
                    elif sat_run[a] > 0.0:
                        sat_var += (params[P_SAT + a] * sat_run[a]) ** 2
                        sat_run[a] = 0.0
                if sat_var > 0.0:
                    gap_var = min(sat_var, 1.0)
                    measurement_basis(x[0:4], E, basis)
                    inflate_attitude(P, basis[0:3], gap_var)
        # the specific-force low-passes in the non-turning frame (docs/ekf.md §Accelerometer low-pass)
        if finite:
            if dt_used > 0.0:
                # first-order step of the rate with the frame's calibration (normalised in lowpass_step)
                dq[0] = 1.0
                for a in range(3):
                    dq[1 + a] = 0.5 * dt_used * (omega_m[k, a] - lp[10 + a]) * lp[13 + a]
                # restarted where the frame's turn is unknown (the end of a run at a gyro's rail)
                restart = gap_var > 0.0
                lowpass_step(lp, f_m[k], dq, 1.0 if restart else dt_used * inv_tau,
                             1.0 if restart else dt_used * inv_tau_quiet, v3)
                for a in range(3):
                    lp[10 + a] = x[4 + a]
                lp[16] += 1.0
                if lp[16] >= 16.0:
                    # the lagged scale factors (kept as 1/s), followed every 16 steps
                    beta = min(1.0, 16.0 * dt_used * inv_cal)
                    for a in range(3):
                        lp[13 + a] += beta * (1.0 / x[7 + a] - lp[13 + a])
                    lp[16] = 0.0
            elif gap_var > 0.0:
                lowpass_step(lp, f_m[k], no_turn, 1.0, 1.0, v3)
            else:
                a0 = 1.0 if lp[4] != lp[4] else 0.0
                lowpass_step(lp, f_m[k], no_turn, a0, a0, v3)
        # norm pseudo-observation at every step (paper eq. 3): z = 1 observed through ‖q‖
        e = norm_observation(x, h)
        decorrelate_radial(P, h, u)
        scalar_update(x, P, h, e, params[P_NORM_OBS], u, K)
        code = meas_code[k]
        out_nis[k] = np.nan
        out_rtilt[k] = np.nan
        if code & MC_INVALID:
            flags |= FLAG_INVALID_MEAS
        tilt_ok = (code & MC_TILT) != 0
        head_ok = (code & MC_HEADING) != 0
        ratio = m_dir[k, 3]
        if head_ok and finite and clock[CLOCK_LEARNT] > 0.0 and abs(ratio - 1.0) <= params[P_NORM_TOL]:
            # a learnt reference gives way to the start-up field whenever that one is back
            unit_attitude(x, qn)
            up = seen_up(qn, m_dir[k], E, v3)
            lo0, hi0 = dip_bounds(params[P_DIP_REF], params[P_DIP_TOL])
            if lo0 <= up <= hi0:
                clock[CLOCK_FIELD] = 1.0
                clock[CLOCK_FIELD + 1] = params[P_DIP_REF]
                for i in range(3):
                    clock[CLOCK_FIELD + 2 + i] = m_ref_h[i]
                    m_ref[i] = m_ref_h[i]
                clock[CLOCK_LEARNT] = 0.0
                up_lo, up_hi = lo0, hi0
        # the field-norm check against the reference's norm (docs/ekf.md §Magnetic disturbance checks)
        norm_off = head_ok and abs(ratio / clock[CLOCK_FIELD] - 1.0) > params[P_NORM_TOL]
        if norm_off:
            head_ok = False
            flags |= FLAG_MAG_DISTURBED
        r_tilt = rvar[0]
        if tilt_ok:
            tilt_ok, gated, r_tilt = accel_gate(lp, grav, gate2, rvar[0], params[P_TILT_DYN], g_b, tmp)
            if gated:
                flags |= FLAG_GATED
        have = False
        whole = False
        if finite and (tilt_ok or head_ok):
            have, whole, dip_off = accel_mag_measurement(model, meas_q[k], m_dir[k], x, g_b, tilt_ok, head_ok, E,
                                                         m_ref, up_lo, up_hi, qn, v3, tmp, z, use_row)
            if dip_off:
                flags |= FLAG_MAG_DISTURBED
        if finite and code & MC_HEADING and params[P_NEW_FIELD] < np.inf:
            if flags & FLAG_MAG_DISTURBED:
                # a field that departs from the reference may be a new one (learn_field)
                unit_attitude(x, qn)
                if learn_field(clock, t[k], qn, m_dir[k], ratio, E, params[P_NORM_TOL], params[P_DIP_TOL],
                               params[P_NEW_FIELD], v3):
                    flags |= FLAG_NEW_FIELD
                    clock[CLOCK_LEARNT] = 1.0
                    for i in range(3):
                        m_ref[i] = clock[CLOCK_FIELD + 2 + i]
                    up_lo, up_hi = dip_bounds(clock[CLOCK_FIELD + 1], params[P_DIP_TOL])
            else:
                clock[CLOCK_CAND] = np.inf  # the reference field is back
        if flags & FLAG_MAG_DISTURBED:
            clock[CLOCK_HEAD] = np.inf  # a disturbed field ends a stretch of steady headings
        if have:
            measurement_basis(z, E, basis)
            gate_flags = innovation_gates(x, P, z, basis, E, use_row, t[k], (code & MC_REST) != 0, params, clock,
                                          innov, sig_p, basis_q)
            flags |= gate_flags
            if whole and gate_flags & (FLAG_TILT_REJECTED | FLAG_HEADING_REJECTED):
                for r in range(4):
                    use_row[r] = False  # a measurement used whole or not at all (the paper's quaternion)
            # a large accepted correction is made on the rotation, then the covariance updated
            turned_tilt = use_row[0] and 4.0 * (innov[0] * innov[0] + innov[1] * innov[1]) > LARGE_CORRECTION ** 2
            turned_heading = use_row[2] and 2.0 * abs(innov[2]) > LARGE_CORRECTION
            if turned_tilt or turned_heading:
                rotate_toward(x, P, z, basis_q, E[2], turned_tilt, turned_heading, r_tilt, rvar[2], qn, tmp)
            nis, applied = apply_rows(x, P, z, basis, use_row, r_tilt, rvar, h, u, K, turned_tilt, turned_heading)
            if applied:
                out_nis[k] = nis
                if use_row[0]:
                    out_rtilt[k] = r_tilt
                flags |= FLAG_MAG_USED
        if calibrate:
            bound_scales(x, P, params[P_SCALE_BOUND])
        # outputs
        for i in range(N_STATE):
            out_x[k, i] = x[i]
        state_sigmas(x, P, h, out_sigma[k])
        out_flags[k] = flags
        if store:
            for i in range(N_STATE):
                for j in range(N_STATE):
                    out_P[k, i, j] = P[i, j]
            out_prop[k, 0] = dt_used
            out_prop[k, 1] = gap_var
    clock[0] = t_prev
    for a in range(3):
        clock[CLOCK_SAT + a] = sat_run[a]
    return t_prev
