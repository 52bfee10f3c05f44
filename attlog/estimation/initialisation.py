"""EKF initialisation (paper §3): relative (q = [1,0,0,0], P_q = 0) or in NED from the
accel+mag attitude at start; gyro biases from the still start-up period."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..calibration.still import StillPeriod, detect_still_start, gyro_bias_from_still
from ..conventions import magnetic_reference_ned
from ..types import ImuSamples, MagSamples
from .config import EkfConfig
from .ekf_model import N_STATE, measurement_basis
from .quaternion import quat_normalize
from .wahba import accel_mag_quaternion


@dataclass(frozen=True)
class EkfInit:
    """Initial state and covariance, with what they were derived from."""

    x0: np.ndarray  # (10,)
    P0: np.ndarray  # (10, 10)
    g_ref: np.ndarray  # (3,) reference gravity direction (NED down, or the body's at start)
    m_ref: np.ndarray | None  # (3,) unit reference field direction, None without magnetometer
    world_axes: np.ndarray  # (3, 3) rows e1, e2, e3 of the world frame, e3 = g_ref (NED: identity)
    field_norm: float | None  # field strength at start (magnetometer units)
    still: StillPeriod | None
    bias_sigma0: np.ndarray  # (3,) rad/s
    inclination_deg: float | None  # of m_ref in NED, given or measured
    mode: str


def tilt_quaternion(g_dir_b: np.ndarray) -> np.ndarray:
    """Smallest rotation q_nb taking the body's gravity direction onto NED down (heading 0)."""
    g = g_dir_b / np.linalg.norm(g_dir_b)
    down = np.array([0.0, 0.0, 1.0])
    axis = np.cross(g, down)
    c = float(np.dot(g, down))
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.concatenate([[1.0 + c], axis])
    return quat_normalize(q)


def world_axes(g_ref: np.ndarray) -> np.ndarray:
    """Rows e1, e2, e3 of a right-handed world frame with e3 = g_ref (identity for NED down);
    e1 is the start frame's x made horizontal (its y when x is vertical)."""
    e3 = np.asarray(g_ref, dtype=float) / np.linalg.norm(g_ref)
    for seed in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        e1 = seed - np.dot(seed, e3) * e3
        if np.linalg.norm(e1) > 0.1:
            break
    e1 /= np.linalg.norm(e1)
    return np.vstack([e1, np.cross(e3, e1), e3])


def attitude_covariance(q: np.ndarray, sigma_world: np.ndarray) -> np.ndarray:
    """P_qq (4×4) for attitude errors σ (rad) about the world N, E, D axes: ¼ Σ σ_i² u_i u_iᵀ."""
    u = np.empty((4, 4))
    measurement_basis(np.ascontiguousarray(q, dtype=np.float64), np.eye(3), u)
    return 0.25 * (u[:3].T * np.asarray(sigma_world) ** 2) @ u[:3]


def _start_vectors(imu: ImuSamples, mag: MagSamples | None, still: StillPeriod | None) -> tuple[np.ndarray, np.ndarray | None]:
    if still is not None:
        f0 = np.nanmean(imu.f_b[still.start : still.stop], axis=0)
        t_end = still.t_end
    else:
        good = np.flatnonzero(np.all(np.isfinite(imu.f_b), axis=1))
        f0 = imu.f_b[good[0]] if good.size else np.array([0.0, 0.0, -1.0])
        t_end = imu.t[good[0]] if good.size else imu.t[0]
    m0 = None
    if mag is not None and len(mag):
        finite = np.all(np.isfinite(mag.m_b), axis=1)
        sel = finite & (mag.t <= t_end)
        if not np.any(sel):
            sel = finite & (np.arange(len(mag)) == np.argmax(finite))
        if np.any(sel):
            m0 = mag.m_b[sel].mean(axis=0)
    return f0, m0


def initialise(imu: ImuSamples, mag: MagSamples | None, config: EkfConfig) -> EkfInit:
    """Initial x, P from the still start-up period (biases) and the configured mode (attitude)."""
    still = detect_still_start(imu.t, imu.omega_b, imu.f_b, window_s=config.still_window_s,
                               min_duration_s=config.still_min_s)
    if still is not None:
        bias0, bias_sd = gyro_bias_from_still(imu.omega_b, still)
        bias_sigma = np.maximum(bias_sd, np.radians(config.init_bias_sigma_dps))
        if not np.all(np.isfinite(bias_sigma)):
            bias0, bias_sigma = np.zeros(3), np.full(3, np.radians(config.no_still_bias_sigma_dps))
    else:
        bias0 = np.zeros(3)
        bias_sigma = np.full(3, np.radians(config.no_still_bias_sigma_dps))
    f0, m0 = _start_vectors(imu, mag, still)
    g_dir0 = -f0 / np.linalg.norm(f0)
    inclination = None
    m_ref = None
    if config.init == "relative":
        q0 = np.array([1.0, 0.0, 0.0, 0.0])
        P_qq = np.zeros((4, 4))
        g_ref = g_dir0
        if m0 is not None:
            m_ref = m0 / np.linalg.norm(m0)
    else:
        g_ref = np.array([0.0, 0.0, 1.0])
        if m0 is None:
            q0 = tilt_quaternion(g_dir0)
            sig = np.radians([config.init_tilt_sigma_deg, config.init_tilt_sigma_deg, 180.0])
        else:
            if config.inclination_deg is not None:
                inclination = float(config.inclination_deg)
            else:
                m_dir = m0 / np.linalg.norm(m0)
                inclination = float(np.degrees(np.arcsin(np.clip(np.dot(m_dir, g_dir0), -1.0, 1.0))))
            m_ref = magnetic_reference_ned(inclination, config.declination_deg)
            q, ok = accel_mag_quaternion(f0[None], m0[None], m_ref, method=config.wahba_method, g_ref_n=g_ref)
            q0 = q[0] if ok[0] else tilt_quaternion(g_dir0)
            sig = np.radians([config.init_tilt_sigma_deg, config.init_tilt_sigma_deg,
                              config.init_heading_sigma_deg if ok[0] else 180.0])
        P_qq = attitude_covariance(q0, sig)
    x0 = np.concatenate([q0, bias0, np.ones(3)])
    P0 = np.zeros((N_STATE, N_STATE))
    P0[:4, :4] = P_qq
    if config.online_calibration:
        P0[4:7, 4:7] = np.diag(bias_sigma**2)
        P0[7:10, 7:10] = np.eye(3) * config.init_scale_sigma**2
    field_norm = float(np.linalg.norm(m0)) if m0 is not None else None
    return EkfInit(x0, P0, g_ref, m_ref, world_axes(g_ref), field_norm, still, bias_sigma, inclination, config.init)
