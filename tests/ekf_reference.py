"""A slow, obviously correct plain-numpy EKF step (dense matrices, batch update, textbook
Joseph form) that the compiled kernel must reproduce."""
from __future__ import annotations

import numpy as np

from attlog.estimation.ekf_model import measurement_covariance, process_noise, transition_matrix


def reference_step(x, P, omega_m, dt, z, *, gyro_psd, bias_rw_var, scale_rw_var, norm_rw_var,
                   norm_var, tilt_var, heading_var, meas_norm_var):
    """One predict + update; z is the accel+mag quaternion or None (norm pseudo-observation only)."""
    x_pred, F = transition_matrix(x, omega_m, dt)
    Q = process_noise(x, omega_m, dt, gyro_psd, bias_rw_var, scale_rw_var, norm_rw_var)
    P_pred = F @ P @ F.T + Q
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
