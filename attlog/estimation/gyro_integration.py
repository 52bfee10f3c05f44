"""Gyro-only attitude (dead reckoning, paper eq. 2): Fig. 5's first source."""
from __future__ import annotations

import numpy as np
from numba import njit
from numba import types as nbt

from ..types import AttitudeTrack, ImuSamples
from . import ekf_model
from .ekf_model import kernel_array

#: The filter's step and product as this module compiles them: copied into _integrate by numba
#: (its options, no fastmath), not the filter's fastmath versions inlined by LLVM.
step_quaternion = njit(inline="always")(ekf_model.step_quaternion.py_func)
quat_mul_into = njit(inline="always")(ekf_model.quat_mul_into.py_func)


_V, _M = nbt.float64[::1], nbt.float64[:, ::1]
#: The argument types GyroIntegrator.step gives _integrate (C-contiguous, writeable; one
#: compilation): t, omega_m, state, bias, scale, max_dt, out.
INTEGRATE_ARGS = (_V, _M, _V, _V, _V, nbt.float64, _M)


@njit(cache=True)
def _integrate(t: np.ndarray, omega_m: np.ndarray, state: np.ndarray, bias: np.ndarray, scale: np.ndarray,
               max_dt: float, out: np.ndarray) -> None:
    """q(k) = q(k−1) ⊗ exp(ω_k Δt_k / 2) with ω = (ω̃ − b)/s; non-finite samples and gaps hold q.
    state [q (4), time of the last finite sample (−inf before the first)] is carried in place,
    so that a log integrated chunk by chunk gives the same result as in one pass."""
    q = state[0:4].copy()
    q_new = np.empty(4)
    dq = np.empty(4)
    jac = np.empty((4, 3))
    t_prev = state[4]
    for k in range(t.shape[0]):
        ok = np.isfinite(omega_m[k, 0]) and np.isfinite(omega_m[k, 1]) and np.isfinite(omega_m[k, 2])
        if ok:
            if t_prev != -np.inf:
                dt = t[k] - t_prev
                if 0.0 < dt <= max_dt:
                    step_quaternion((omega_m[k, 0] - bias[0]) / scale[0], (omega_m[k, 1] - bias[1]) / scale[1],
                                    (omega_m[k, 2] - bias[2]) / scale[2], dt, dq, jac)
                    quat_mul_into(q, dq, q_new)
                    n = np.sqrt(q_new[0] ** 2 + q_new[1] ** 2 + q_new[2] ** 2 + q_new[3] ** 2)
                    for i in range(4):
                        q[i] = q_new[i] / n
            t_prev = t[k]
        for i in range(4):
            out[k, i] = q[i]
    for i in range(4):
        state[i] = q[i]
    state[4] = t_prev


class GyroIntegrator:
    """Gyro-only attitude chunk by chunk (the integration's state carried across calls)."""

    def __init__(self, q0: np.ndarray, bias_b: np.ndarray | None = None, scale_b: np.ndarray | None = None,
                 *, max_dt: float = np.inf) -> None:
        self.state = np.concatenate([np.asarray(q0, dtype=np.float64), [-np.inf]])
        self.bias = np.zeros(3) if bias_b is None else np.asarray(bias_b, dtype=np.float64)
        self.scale = np.ones(3) if scale_b is None else np.asarray(scale_b, dtype=np.float64)
        self.max_dt = float(max_dt)

    def step(self, imu: ImuSamples) -> AttitudeTrack:
        """The attitude at each sample of the next chunk."""
        out = np.empty((len(imu), 4))
        _integrate(kernel_array(imu.t), kernel_array(imu.omega_b), self.state, kernel_array(self.bias),
                   kernel_array(self.scale), self.max_dt, out)
        return AttitudeTrack(imu.t, out, "gyro")


def integrate_gyro(
    imu: ImuSamples,
    q0: np.ndarray,
    bias_b: np.ndarray | None = None,
    scale_b: np.ndarray | None = None,
    *,
    max_dt: float = np.inf,
) -> AttitudeTrack:
    """Dead-reckoned attitude from q0 with fixed gyro bias (rad/s) and scale corrections."""
    return GyroIntegrator(q0, bias_b, scale_b, max_dt=max_dt).step(imu)
