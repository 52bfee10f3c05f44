"""Slow, obviously correct plain-numpy EKF steps (dense matrices, textbook Joseph form, the
formulas of docs/ekf.md with their trigonometry) that the compiled kernel must reproduce.

`reference_step` is one predict + batch update of the paper's model with the gates off.
`reference_run` is the whole filter over prepared kernel inputs, step by step, each part its
own function: `reference_predict` (F P Fᵀ + Q, the saturation term), `reference_inflate`
(gaps, re-acquisition), `reference_scalar_update` (one row, Joseph form, the 3σ clip of the
calibration states),
`reference_lowpass_step` (the specific-force low-passes in the non-turning frame),
`reference_tilt_gravity` (the accelerometer gate on the low-passed force),
`reference_quaternion_measurement` and `reference_decoupled_measurement` (the two models),
`reference_innovation_gates` (tilt and heading gates, re-acquisition).
"""
from __future__ import annotations

import numpy as np

from attlog.estimation import _ekf_kernel as kern
from attlog.estimation.ekf_model import measurement_covariance, process_noise, transition_matrix
from attlog.types import (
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


def reference_step(x, P, omega_m, dt, z, *, gyro_psd, bias_rw_var, scale_rw_var, norm_rw_var,
                   norm_var, tilt_var, heading_var, meas_norm_var):
    """One predict + update; z is the accel+mag quaternion or None (norm pseudo-observation only)."""
    x_pred, F = transition_matrix(x, omega_m, dt)
    Q = process_noise(x, omega_m, dt, gyro_psd, bias_rw_var, scale_rw_var, norm_rw_var)
    P_pred = decorrelated_norm(F @ P @ F.T + Q, x_pred)
    q = x_pred[:4]
    nq = np.linalg.norm(q)
    H_rows = [np.concatenate([q / nq, np.zeros(6)])]
    innov = [1.0 - nq]
    R_blocks = [np.array([[norm_var]])]
    if z is not None:
        z = z if np.dot(z, q) >= 0 else -z
        H_rows.extend(np.hstack([np.eye(4), np.zeros((4, 6))]))
        innov.extend(z - q)
        R_blocks.append(measurement_covariance(z, tilt_var, heading_var, meas_norm_var))
    H = np.vstack(H_rows)
    m = H.shape[0]
    R = np.zeros((m, m))
    R[0, 0] = R_blocks[0][0, 0]
    if z is not None:
        R[1:, 1:] = R_blocks[1]
    S = H @ P_pred @ H.T + R
    K = P_pred @ H.T @ np.linalg.inv(S)
    x_new = x_pred + K @ np.asarray(innov)
    I_KH = np.eye(10) - K @ H
    P_new = I_KH @ P_pred @ I_KH.T + K @ R @ K.T
    return x_new, P_new


# ---------------------------------------------------------------- quaternion algebra, dense


def quat_mul(p, q):
    """Hamilton product p ⊗ q."""
    w0, v0 = p[0], np.asarray(p[1:4])
    w1, v1 = q[0], np.asarray(q[1:4])
    return np.concatenate([[w0 * w1 - v0 @ v1], w0 * v1 + w1 * v0 + np.cross(v0, v1)])


def left_matrix(q):
    """L(q): q ⊗ p = L(q) p."""
    w, x, y, z = q
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


def dcm(q):
    """C(q) (body → world) by the unit-quaternion formula (also used for a nearly unit q, as the kernel)."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def rotation(r):
    """exp(r): the unit quaternion of rotation vector r, [cos(|r|/2), sin(|r|/2)·r/|r|]."""
    a = np.linalg.norm(r)
    if a == 0.0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[np.cos(a / 2)], np.sin(a / 2) * r / a])


def basis(z, E):
    """The whitened measurement basis (rows): [0, e_i] ⊗ z for the world axes e_i (rows of E), then z."""
    return np.vstack([quat_mul(np.concatenate([[0.0], E[i]]), z) for i in range(3)] + [z])


# ---------------------------------------------------------------- the filter's parts


def reference_predict(x, P, omega_m, dt, params, calibrate):
    """x⁻ = f(x, ω̃, Δt) and P⁻ = F P Fᵀ + Q (dense), plus the attitude variance of every gyro
    axis at its saturation level: ¼(½·level·Δt)²/‖q‖² · ℓℓᵀ with ℓ = L(q⁻) e_a."""
    x_pred, F = transition_matrix(x, omega_m, dt)
    gyro_psd = params[kern.P_GYRO_PSD:kern.P_GYRO_PSD + 3]
    rw_b, rw_s = (params[kern.P_BIAS_RW], params[kern.P_SCALE_RW]) if calibrate else (0.0, 0.0)
    if not calibrate:
        F[0:4, 4:10] = 0.0  # b and s held: their columns multiply a zero covariance
    Q = process_noise(x, omega_m, dt, gyro_psd, rw_b, rw_s, params[kern.P_NORM_RW])
    P_pred = F @ P @ F.T + Q
    q = x_pred[:4]
    for a in range(3):
        level = params[kern.P_SAT + a]
        if abs(omega_m[a]) >= level:
            ell = left_matrix(q)[:, a + 1]
            P_pred[:4, :4] += 0.25 * (0.5 * level * dt) ** 2 / (q @ q) * np.outer(ell, ell)
    return x_pred, P_pred


def reference_inflate(P, rows, angle_var):
    """P_qq += ¼·angle_var·Σ u uᵀ over the basis rows u: attitude variance about those world axes."""
    P = P.copy()
    for u in rows:
        P[:4, :4] += 0.25 * angle_var * np.outer(u, u)
    return P


def reference_scalar_update(x, P, h, innov, r):
    """One scalar row H = [h, 0] with variance r: K = P Hᵀ/S, x + Kν with each bias and scale
    correction limited to 3σ of P, P = (I − K H) P (I − K H)ᵀ + r K Kᵀ; returns x, P, ν²/S."""
    H = np.concatenate([h, np.zeros(6)])
    S = H @ P @ H + r
    K = P @ H / S
    dx = K * innov
    for i in range(4, 10):
        if dx[i] ** 2 > 9.0 * P[i, i]:
            dx[i] = np.copysign(3.0 * np.sqrt(max(P[i, i], 0.0)), dx[i])
    I_KH = np.eye(10) - np.outer(K, H)
    return x + dx, I_KH @ P @ I_KH.T + r * np.outer(K, K), innov * innov / S


def decorrelated_norm(P, x):
    """P with the correlation of q's norm with the rest removed: Π̃PΠ̃ + H̃PH̃, Π̃ = diag(I − hhᵀ, I),
    H̃ = diag(hhᵀ, 0), h = q/‖q‖."""
    h = x[:4] / np.linalg.norm(x[:4])
    Pi = np.eye(10)
    Pi[:4, :4] -= np.outer(h, h)
    H = np.zeros((10, 10))
    H[:4, :4] = np.outer(h, h)
    return Pi @ P @ Pi + H @ P @ H


def reference_norm_update(x, P, r):
    """The norm pseudo-observation (paper eq. 3): ν = 1 − ‖q‖, h = qᵀ/‖q‖, after decorrelated_norm."""
    nq = np.linalg.norm(x[:4])
    x, P, _ = reference_scalar_update(x, decorrelated_norm(P, x), x[:4] / nq, 1.0 - nq, r)
    return x, P


def reference_lowpass_step(lp, f, dq, a_long, a_quiet):
    """The specific-force low-passes in the non-turning frame q_s (docs/ekf.md): q_s ← q_s ⊗ Δq
    brought back to unit norm to first order (q·(3 − ‖q‖²)/2; Δq NaN: not turned, a NaN q_s
    starts at identity), then, for a finite f, f̄ ← f̄ + α(C(q_s) f − f̄) for the quiet one and
    twice in cascade for the long one; α ≥ 1 or an empty filter restarts them at C(q_s) f."""
    lp = lp.copy()
    if np.isnan(lp[0]):
        lp[0:4] = [1.0, 0.0, 0.0, 0.0]
    elif not np.isnan(dq[0]):
        q = quat_mul(lp[0:4], dq)
        lp[0:4] = q * (1.5 - 0.5 * (q @ q))
    if not np.all(np.isfinite(f)):
        return lp
    v = dcm(lp[0:4]) @ f
    if np.isnan(lp[4]):
        a_long = a_quiet = 1.0
    if a_long >= 1.0:
        lp[17:20] = v
        lp[4:7] = v
    else:
        lp[17:20] = lp[17:20] + a_long * (v - lp[17:20])
        lp[4:7] = lp[4:7] + a_long * (lp[17:20] - lp[4:7])
    lp[7:10] = v if a_quiet >= 1.0 else lp[7:10] + a_quiet * (v - lp[7:10])
    return lp


def reference_lowpass(lp, f, x, omega_m, dt_used, gap_var, params):
    """The low-pass part of one step: turned by the gyro with the frame's own calibration after
    a propagated step (its bias then follows the estimate's, its scale every 16 steps with the
    lag P_LP_CAL_TAU), restarted after a gap or the end of a run at a gyro's rail, only fed
    otherwise."""
    nan4 = np.full(4, np.nan)
    if dt_used > 0.0:
        inv = [1.0 / params[i] if params[i] > 0.0 else np.inf for i in (kern.P_LP_TAU, kern.P_LP_QUIET)]
        dq = np.concatenate([[1.0], 0.5 * dt_used * (omega_m - lp[10:13]) * lp[13:16]])
        a = (1.0, 1.0) if gap_var > 0.0 else (dt_used * inv[0], dt_used * inv[1])  # a rail's run ended: restart
        lp = reference_lowpass_step(lp, f, dq, *a)
        lp[10:13] = x[4:7]
        lp[16] += 1.0
        if lp[16] >= 16.0:
            inv_cal = 1.0 / params[kern.P_LP_CAL_TAU] if params[kern.P_LP_CAL_TAU] > 0.0 else np.inf
            beta = min(1.0, 16.0 * dt_used * inv_cal)
            lp[13:16] = lp[13:16] + beta * (1.0 / x[7:10] - lp[13:16])
            lp[16] = 0.0
        return lp
    if gap_var > 0.0:
        return reference_lowpass_step(lp, f, nan4, 1.0, 1.0)
    a0 = 1.0 if np.isnan(lp[4]) else 0.0
    return reference_lowpass_step(lp, f, nan4, a0, a0)


def reference_tilt_gravity(lp, params):
    """The accelerometer's gravity direction and gate (paper §3 on the low-passed force): the
    quiet low-pass while it passes (‖f̄‖ − g)² ≤ ε², else the long one; g_b = −C(q_s)ᵀ f̄/‖f̄‖
    (an empty low-pass has ‖f̄‖ = 0). Returns (usable, gated, g_b, tilt variance per update)."""
    g, gate2 = params[kern.P_GRAVITY], params[kern.P_GATE] ** 2

    def norm(v):
        n = np.linalg.norm(v)
        return n if n > 0.0 else 0.0

    f_bar = lp[7:10]
    if not (norm(f_bar) - g) ** 2 <= gate2:
        f_bar = lp[4:7]
    nf = norm(f_bar)
    if not nf > 0.0:
        return False, False, None, None
    if (nf - g) ** 2 > gate2:
        return False, True, None, None
    r = params[kern.P_TILT] / 4.0 + params[kern.P_TILT_DYN] * (nf - g) ** 2 / 4.0
    return True, False, -dcm(lp[0:4]).T @ f_bar / nf, r


def reference_quaternion_measurement(q_m, x):
    """The paper's model: the Wahba quaternion as a whole in the predicted hemisphere, four rows."""
    return (q_m if q_m @ x[:4] >= 0.0 else -q_m), np.ones(4, dtype=bool)


def reference_decoupled_measurement(qn, g_b, m_b, use_tilt, use_heading, E, m_ref_h, dip_ref, dip_tol):
    """The decoupled model with its trigonometry (docs/ekf.md): z = exp(ψ e₃) ⊗ exp(δθ_t) ⊗ q̂,
    δθ_t the rotation taking d = C(q̂) g_b onto e₃ (axis d × e₃, angle atan2(‖d × e₃‖, d·e₃)), ψ
    the angle about e₃ from the horizontal part of C(q̂) m_b to m_ref_h, after the dip check
    |arcsin(C(q̂) m_b · e₃) − δ_ref| ≤ dip_tol. Returns z, the rows and whether the dip was off."""
    e3 = E[2]
    z = qn.copy()
    if use_tilt:
        d = dcm(qn) @ g_b
        axis = np.cross(d, e3)
        s = np.linalg.norm(axis)
        if s * s > 1e-30 and d @ e3 > -1.0 + 1e-12:
            z = quat_mul(rotation(np.arctan2(s, d @ e3) * axis / s), z)
    heading = False
    dip_off = False
    if use_heading:
        v = dcm(qn) @ m_b
        up = v @ e3
        if dip_tol < np.pi and abs(np.arcsin(np.clip(up, -1.0, 1.0)) - dip_ref) > dip_tol:
            dip_off = True
        else:
            h = v - up * e3
            if np.linalg.norm(h) >= 1e-6:
                psi = np.arctan2(e3 @ np.cross(h, m_ref_h), h @ m_ref_h)
                z = quat_mul(rotation(psi * e3), z)
                heading = True
    return z, np.array([use_tilt, use_tilt, heading, False]), dip_off


def reference_stretch(stretch, t, a, tol):
    """The stretch of steady rejected innovations of one group, stretch = [start, [innovations]]
    (start inf: none), after the rejected innovation a (2 angles, rad): it continues the stretch
    when within tol of the mean of those before it, else starts a new one at t. Returns how long
    the stretch has lasted, or −1 while it holds fewer than STEADY_MIN innovations."""
    a = np.asarray(a, dtype=float)
    if stretch[0] == np.inf or np.linalg.norm(a - np.mean(stretch[1], axis=0)) > tol:
        stretch[0], stretch[1] = t, [a]
        return -1.0
    stretch[1].append(a)
    return t - stretch[0] if len(stretch[1]) >= kern.STEADY_MIN else -1.0


def reference_innovation_gates(x, P, z, U, Uq, rows, t, stretches, at_rest, params):
    """The tilt and heading innovation gates (once every gyro bias is known to GATE_BIAS_VAR): a
    rotation angle 2‖U(z − q)‖ about the tilt axes beyond tilt_gate + 3σ of P, about e₃ beyond
    heading_gate + 3σ, rejects those rows, unless the rejection is re-acquired (the tilt at
    rest; either after a steady stretch of rejections, each within half its gate of the mean of
    those before, longer than P_REACQUIRE / P_HEAD_REACQUIRE), which widens P about those axes
    by the angle² and keeps the rows. An accepted innovation ends its group's stretch.
    σ of P along the basis at the prediction, Uq. Returns rows, P, flags and the innovations
    U(z − q); stretches {"tilt": [start, innovations], "heading": ...} is updated."""
    rows = rows.copy()
    flags = 0
    nu = U @ (z - x[:4])
    sig = np.array([2.0 * np.sqrt(max(Uq[r] @ P[:4, :4] @ Uq[r], 0.0)) for r in range(3)])
    known = max(P[4, 4], P[5, 5], P[6, 6]) < kern.GATE_BIAS_VAR
    if rows[0]:
        ang = 2.0 * np.hypot(nu[0], nu[1])
        gate = params[kern.P_TILT_GATE]
        if known and ang > gate + 3.0 * np.hypot(sig[0], sig[1]):
            if at_rest or reference_stretch(stretches["tilt"], t, 2.0 * nu[0:2], 0.5 * gate) > params[kern.P_REACQUIRE]:
                P = reference_inflate(P, U[0:2], ang * ang)
                flags |= FLAG_REACQUIRED
                stretches["tilt"] = [np.inf, []]
            else:
                rows[0] = rows[1] = False
                flags |= FLAG_TILT_REJECTED
        else:
            stretches["tilt"] = [np.inf, []]
    if rows[2]:
        ang = abs(2.0 * nu[2])
        gate = params[kern.P_HEAD_GATE]
        if known and ang > gate + 3.0 * sig[2]:
            if reference_stretch(stretches["heading"], t, [2.0 * nu[2], 0.0], 0.5 * gate) > params[kern.P_HEAD_REACQUIRE]:
                P = reference_inflate(P, U[2:3], ang * ang)
                flags |= FLAG_REACQUIRED
                stretches["heading"] = [np.inf, []]
            else:
                rows[2] = False
                flags |= FLAG_HEADING_REJECTED
        else:
            stretches["heading"] = [np.inf, []]
    return rows, P, flags, nu


def reference_rotate_toward(x, P, z, Uq, e3, tilt, heading, r_tilt, r_head):
    """A large correction on the rotation itself: δ = z ⊗ q̂* = T ⊗ S (T about e₃, S about a
    horizontal axis), q ← T_f ⊗ S_f ⊗ q̂, each turned by f = v/(v + r) of its angle, v = P
    along those rows of Uq (the basis at the prediction)."""
    x = x.copy()
    nq = np.linalg.norm(x[:4])
    q = x[:4] / nq
    d = quat_mul(z, q * np.array([1.0, -1.0, -1.0, -1.0]))
    d = -d if d[0] < 0 else d
    T = np.concatenate([[d[0]], (d[1:] @ e3) * e3])
    T = T / np.linalg.norm(T) if np.linalg.norm(T) > 1e-12 else np.array([1.0, 0.0, 0.0, 0.0])
    S = quat_mul(T * np.array([1.0, -1.0, -1.0, -1.0]), d)
    var = [max(Uq[r] @ P[:4, :4] @ Uq[r], 0.0) for r in range(3)]
    if tilt and np.linalg.norm(S[1:]) > 1e-15:
        v = 0.5 * (var[0] + var[1])
        angle = 2.0 * np.arctan2(np.linalg.norm(S[1:]), S[0])
        q = quat_mul(rotation(v / (v + r_tilt) * angle * S[1:] / np.linalg.norm(S[1:])), q)
    if heading:
        angle = 2.0 * np.arctan2(T[1:] @ e3, T[0])
        q = quat_mul(rotation(var[2] / (var[2] + r_head) * angle * e3), q)
    x[:4] = q * nq
    return x


def reference_sigmas(x, P):
    """1σ of [attitude about body x, y, z, b, s]: 2√(ℓᵀP_qqℓ)/‖q‖² with ℓ = L(q) e_i; √P_ii."""
    q = x[:4]
    L = left_matrix(q)
    att = [2.0 * np.sqrt(max(L[:, i] @ P[:4, :4] @ L[:, i], 0.0)) / (q @ q) for i in (1, 2, 3)]
    return np.concatenate([att, np.sqrt(np.maximum(np.diag(P)[4:], 0.0))])


def reference_learn_field(field, candidate, t, qn, m_b, ratio, e3, params, turn):
    """A field off the reference (norm or dip) followed as a candidate: its readings (norm ratio,
    dip, unit horizontal direction in the world seen with the predicted attitude qn) continue
    it while the ratio stays within P_NORM_TOL of their mean ratio and the dip within P_DIP_TOL
    of their mean sin(dip)'s; else it starts again at this one. After P_NEW_FIELD seconds, with
    the body turned through NEW_FIELD_TURN since it started, the mean of the horizontal
    directions at least NEW_FIELD_COHERENCE long and the means more than twice a tolerance off
    the reference's, the means become the reference field."""
    v = dcm(qn) @ m_b
    up = v @ e3
    h = v - up * e3
    if np.linalg.norm(h) < 1e-6 or not np.isfinite(ratio):
        candidate.clear()
        return False
    if candidate:
        mean_ratio = candidate["ratio_mean"]
        mean_up = candidate["up_mean"]
        if (abs(ratio - mean_ratio) > params[kern.P_NORM_TOL] * mean_ratio
                or abs(np.arcsin(np.clip(up, -1, 1)) - np.arcsin(np.clip(mean_up, -1, 1))) > params[kern.P_DIP_TOL]):
            candidate.clear()
    if not candidate:
        candidate.update(t0=t, turn0=turn, ratio=[], up=[], h=[], ratio_mean=0.0, up_mean=0.0)
    candidate["ratio"].append(ratio)
    candidate["up"].append(up)
    candidate["h"].append(h / np.linalg.norm(h))
    # running means, as the kernel keeps them (the same rounding as np.mean to ~1e-16)
    n = len(candidate["ratio"])
    candidate["ratio_mean"] += (ratio - candidate["ratio_mean"]) / n
    candidate["up_mean"] += (up - candidate["up_mean"]) / n
    h_sum = np.sum(candidate["h"], axis=0)
    if (t - candidate["t0"] < params[kern.P_NEW_FIELD] or turn - candidate["turn0"] < kern.NEW_FIELD_TURN
            or np.linalg.norm(h_sum) < kern.NEW_FIELD_COHERENCE * n):
        return False
    dip = float(np.arcsin(np.clip(candidate["up_mean"], -1, 1)))
    if (abs(candidate["ratio_mean"] / field["ratio"] - 1.0) <= 2.0 * params[kern.P_NORM_TOL]
            and abs(dip - field["dip"]) <= 2.0 * params[kern.P_DIP_TOL]):
        return False  # within twice the tolerances of the reference: that field, wandering
    field.update(ratio=candidate["ratio_mean"], dip=dip, h=h_sum / np.linalg.norm(h_sum), learnt=True)
    candidate.clear()
    return True


def reference_bound_scales(x, P, bound):
    """Each scale factor beyond 1 ± bound projected onto it: the estimate that minimises
    (x' − x)ᵀ P⁻¹ (x' − x) with s_i' at the bound, x' = x + P e_i (d − s_i) / P_ii."""
    x = x.copy()
    for i in range(7, 10):
        d = np.clip(x[i], 1.0 - bound, 1.0 + bound)
        if d != x[i] and P[i, i] > 0.0:
            x = x + P[:, i] * (d - x[i]) / P[i, i]
            x[i] = d
    x[7:10] = np.clip(x[7:10], 1.0 - bound, 1.0 + bound)  # one projection may push another out
    return x


def reference_run(t, omega_m, f_m, meas_q, m_dir, code, x, P, params, calibrate, model, E, m_ref_h,
                  clock=None, lp=None):
    """The filter over prepared kernel inputs (as _ekf_kernel.ekf_loop takes them), one sample
    at a time with the functions above. Returns per sample x, P (after all updates), flags,
    NIS (NaN where no accel+mag row) and the tilt variance used (NaN where none)."""
    n = t.shape[0]
    x = np.array(x, dtype=float)
    P = np.array(P, dtype=float)
    # [time of the last step, seconds at each gyro's rail]
    clock = np.array([-np.inf, 0.0, 0.0, 0.0]) if clock is None else np.array(clock, dtype=float)
    stretches = {"tilt": [np.inf, []], "heading": [np.inf, []]}
    # the reference field (norm ratio, dip, world horizontal direction) and a changed one seen
    start_field = {"ratio": 1.0, "dip": params[kern.P_DIP_REF], "h": np.array(m_ref_h, dtype=float), "learnt": False}
    field = dict(start_field)
    candidate: dict = {}
    turn = 0.0
    if lp is None:
        lp = np.full(kern.N_LP, np.nan)
        lp[10:13] = x[4:7]
        lp[13:16] = 1.0 / x[7:10]
        lp[16] = 0.0
    out_x, out_P = np.empty((n, 10)), np.empty((n, 10, 10))
    out_sigma = np.empty((n, 9))
    out_flags = np.zeros(n, dtype=np.uint16)
    out_nis, out_rtilt = np.full(n, np.nan), np.full(n, np.nan)
    rvar = np.array([params[kern.P_TILT] / 4, params[kern.P_TILT] / 4, params[kern.P_HEADING] / 4,
                     params[kern.P_MEAS_NORM]])
    for k in range(n):
        flags = 0
        dt_used = 0.0
        gap_var = 0.0
        finite = bool(np.all(np.isfinite(omega_m[k])))
        if not finite:
            flags |= FLAG_SKIPPED
        elif clock[0] == -np.inf:
            clock[0] = t[k]
        else:
            dt = t[k] - clock[0]
            if dt <= 0.0:
                flags |= FLAG_BAD_DT
            elif dt > params[kern.P_MAX_DT]:
                flags |= FLAG_BAD_DT
                var = min(params[kern.P_GAP_RATE] * dt * dt, 1.0)
                P = reference_inflate(P, basis(x[:4], E)[0:3], var)
                gap_var = var
                clock[0] = t[k]
            else:
                turn += np.linalg.norm((omega_m[k] - x[4:7]) / x[7:10]) * dt  # the angle turned through
                x, P = reference_predict(x, P, omega_m[k], dt, params, calibrate)
                dt_used = dt
                clock[0] = t[k]
                level = params[kern.P_SAT:kern.P_SAT + 3]
                at_rail = np.abs(omega_m[k]) >= level
                if at_rail.any():
                    flags |= FLAG_SATURATED
                ended = ~at_rail & (clock[1:4] > 0)
                sat_var = float(np.sum((level[ended] * clock[1:4][ended]) ** 2))
                clock[1:4] = np.where(at_rail, clock[1:4] + dt, 0.0)
                if sat_var > 0:  # the run at a rail ended: one rail rate over the run, 1σ
                    gap_var = min(sat_var, 1.0)
                    P = reference_inflate(P, basis(x[:4], E)[0:3], gap_var)
        if finite:
            lp = reference_lowpass(lp, f_m[k], x, omega_m[k], dt_used, gap_var, params)
        x, P = reference_norm_update(x, P, params[kern.P_NORM_OBS])
        c = int(code[k])
        if c & kern.MC_INVALID:
            flags |= FLAG_INVALID_MEAS
        tilt_ok = bool(c & kern.MC_TILT)
        head_ok = bool(c & kern.MC_HEADING)
        ratio = m_dir[k, 3]
        if head_ok and finite and field["learnt"] and abs(ratio - 1.0) <= params[kern.P_NORM_TOL]:
            # the start-up field is back (norm and dip): the learnt reference gives way to it
            up = (dcm(x[:4] / np.linalg.norm(x[:4])) @ m_dir[k, :3]) @ E[2]
            if params[kern.P_DIP_TOL] >= np.pi or abs(np.arcsin(np.clip(up, -1, 1)) - params[kern.P_DIP_REF]) \
                    <= params[kern.P_DIP_TOL]:
                field.update(start_field)
        if head_ok and abs(ratio / field["ratio"] - 1.0) > params[kern.P_NORM_TOL]:
            head_ok = False  # the field-norm check against the reference field's norm
            flags |= FLAG_MAG_DISTURBED
        r_tilt = rvar[0]
        g_b = None
        if tilt_ok:
            tilt_ok, gated, g_b, r = reference_tilt_gravity(lp, params)
            if gated:
                flags |= FLAG_GATED
            if tilt_ok:
                r_tilt = r
        z = None
        if finite and (tilt_ok or head_ok):
            if model == kern.QUATERNION and tilt_ok and head_ok:
                z, rows = reference_quaternion_measurement(meas_q[k], x)
            elif model == kern.DECOUPLED:
                qn = x[:4] / np.linalg.norm(x[:4])
                z, rows, dip_off = reference_decoupled_measurement(
                    qn, g_b, m_dir[k, :3], tilt_ok, head_ok, E, field["h"], field["dip"], params[kern.P_DIP_TOL])
                if dip_off:
                    flags |= FLAG_MAG_DISTURBED
                if not rows.any():
                    z = None
        if finite and c & kern.MC_HEADING and params[kern.P_NEW_FIELD] < np.inf:
            if flags & FLAG_MAG_DISTURBED:
                if reference_learn_field(field, candidate, t[k], x[:4] / np.linalg.norm(x[:4]), m_dir[k, :3], ratio,
                                         E[2], params, turn):
                    flags |= FLAG_NEW_FIELD
            else:
                candidate.clear()  # the reference field is back
        if flags & FLAG_MAG_DISTURBED:
            stretches["heading"] = [np.inf, []]  # a disturbed field ends the heading's stretch
        if z is not None:
            U = basis(z, E)
            Uq = basis(x[:4], E)
            rows, P, gate_flags, nu = reference_innovation_gates(x, P, z, U, Uq, rows, t[k], stretches,
                                                                 bool(c & kern.MC_REST), params)
            flags |= gate_flags
            if model == kern.QUATERNION and gate_flags & (FLAG_TILT_REJECTED | FLAG_HEADING_REJECTED):
                rows[:] = False  # the paper's quaternion: whole or not at all
            # a large accepted correction on the rotation itself, then the covariance alone
            turned = np.array([rows[0] and 2.0 * np.hypot(nu[0], nu[1]) > kern.LARGE_CORRECTION] * 2
                              + [rows[2] and 2.0 * abs(nu[2]) > kern.LARGE_CORRECTION, False])
            if turned.any():
                x = reference_rotate_toward(x, P, z, Uq, E[2], turned[0], turned[2], r_tilt, rvar[2])
            nis = 0.0
            for r in np.flatnonzero(rows):
                nu_r = 0.0 if turned[r] else U[r] @ (z - x[:4])
                x, P, e = reference_scalar_update(x, P, U[r], nu_r, r_tilt if r < 2 else rvar[r])
                nis += e
            if rows.any():
                out_nis[k] = nis
                if rows[0]:
                    out_rtilt[k] = r_tilt
                flags |= FLAG_MAG_USED
        if calibrate:
            x = reference_bound_scales(x, P, params[kern.P_SCALE_BOUND])
        out_x[k] = x
        out_P[k] = P
        out_sigma[k] = reference_sigmas(x, P)
        out_flags[k] = flags
    return out_x, out_P, out_sigma, out_flags, out_nis, out_rtilt
