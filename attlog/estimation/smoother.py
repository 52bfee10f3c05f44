"""Rauch–Tung–Striebel smoothing of a forward EKF run (docs/ekf.md §Smoother): every sample gets
the benefit of the whole log. Offline only; the forward run must have stored its covariances."""
from __future__ import annotations

import numpy as np

from ..types import EkfResult, ImuSamples
from ._rts_kernel import rts_loop
from .config import EkfConfig
from .ekf import EkfRun
from .quaternion import quat_positive


def smooth(imu: ImuSamples, run: EkfRun, config: EkfConfig) -> EkfResult:
    """Smoothed attitude, biases and scale factors with smoothed 1σ; flags as the forward run's."""
    if run.P_post is None or run.x_post is None or run.prop is None:
        raise ValueError("the forward run did not store its covariances (run_ekf(..., store_covariance=True))")
    n = len(imu)
    out_x = np.empty((n, 10))
    out_sigma = np.empty((n, 9))
    rts_loop(imu.omega_b, run.x_post, run.P_post, run.prop, run.params, config.online_calibration,
             run.init.world_axes, out_x, out_sigma)
    q = out_x[:, :4] / np.linalg.norm(out_x[:, :4], axis=1, keepdims=True)
    fwd = run.result
    return EkfResult(
        t=fwd.t, q_nb=quat_positive(q), bias_b=out_x[:, 4:7], scale_b=out_x[:, 7:10],
        sigma_att=out_sigma[:, 0:3], sigma_bias=out_sigma[:, 3:6], sigma_scale=out_sigma[:, 6:9],
        flags=fwd.flags, x_final=out_x[-1].copy(), P_final=fwd.P_final,
    )
