"""EKF initialisation (paper §3): relative (q = [1,0,0,0], P_q = 0) or in NED from the
accel+mag attitude at start; gyro biases from the still start-up period."""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from ..calibration.still import StartScanner, StillPeriod, StillScanner
from ..conventions import magnetic_reference_ned
from ..types import ImuSamples, MagSamples
from .config import EkfConfig
from .ekf_model import N_STATE, measurement_basis
from ..geometry.quaternion import quat_normalize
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
    gravity_norm: float  # ‖f‖ the accelerometer reads for gravity at start (gate and tilt noise)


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


def initialise(imu: ImuSamples, mag: MagSamples | None, config: EkfConfig) -> EkfInit:
    """Initial x, P from the still start-up period (biases) and the configured mode (attitude)."""
    dt = float(np.median(np.diff(imu.t))) if len(imu) >= 2 else 1.0
    return initialise_chunks(lambda: iter([(imu, mag)]), config, n_imu=len(imu), dt_median=dt,
                             n_mag=0 if mag is None else len(mag))


def initialise_chunks(chunks: Callable[[], Iterable[tuple[ImuSamples, MagSamples | None]]], config: EkfConfig, *,
                      n_imu: int, dt_median: float, n_mag: int) -> EkfInit:
    """initialise over a log given as chunks (`chunks()` iterates them from the start; a chunk
    is (imu, mag) with the magnetometer samples up to its last IMU time): only the chunks up to
    the end of the still start-up period are read, and only the current partial window of
    them is held (calibration.still.StillScanner). n_imu, dt_median (the median IMU step) and
    n_mag are the whole log's (estimation.logstats.LogStats)."""
    still_sc = StillScanner(n_imu, dt_median, window_s=config.still_window_s, min_duration_s=config.still_min_s)
    start_sc = StartScanner(need_mag=n_mag > 0)
    it = chunks()
    try:
        for imu, mag in it:
            mt, mm = (mag.t, mag.m_b) if mag is not None and len(mag) else (None, None)
            still_done = still_sc.feed(imu.t, imu.omega_b, imu.f_b, mt, mm)
            start_sc.feed(imu.t, imu.f_b, mt, mm)
            if still_done:
                found = still_sc.still()
                if found is not None and (n_mag == 0 or still_sc.m_n > 0 or start_sc.m_first is not None):
                    break
                if found is None and start_sc.done:
                    break
    finally:
        close = getattr(it, "close", None)
        if close is not None:
            close()
    still = still_sc.still()
    if still is not None:
        bias0, bias_sd = still_sc.gyro_bias()
        bias_sigma = np.maximum(bias_sd, np.radians(config.init_bias_sigma_dps))
        if not np.all(np.isfinite(bias_sigma)):
            bias0, bias_sigma = np.zeros(3), np.full(3, np.radians(config.no_still_bias_sigma_dps))
        f0 = still_sc.mean_specific_force()
        m0 = still_sc.mean_field()
        if m0 is None:
            m0 = start_sc.m_first
    else:
        bias0 = np.zeros(3)
        bias_sigma = np.full(3, np.radians(config.no_still_bias_sigma_dps))
        f0, _, m0 = start_sc.vectors()
    # gravity as this accelerometer reads it: the still period's mean, else the start's median
    g_norm = float(np.linalg.norm(f0)) if still is not None else start_sc.gravity_norm()
    return _initial_state(config, still, bias0, bias_sigma, f0, m0, g_norm)


def _initial_state(config: EkfConfig, still: StillPeriod | None, bias0: np.ndarray, bias_sigma: np.ndarray,
                   f0: np.ndarray, m0: np.ndarray | None, g_norm: float | None) -> EkfInit:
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
            m_ref = magnetic_reference_ned(inclination, config.declination_deg or 0.0)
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
    # an accelerometer off by more than 20 % is broken, not uncalibrated: keep the configured g
    g = g_norm if g_norm is not None and abs(g_norm / config.gravity_mps2 - 1.0) < 0.2 else config.gravity_mps2
    return EkfInit(x0, P0, g_ref, m_ref, world_axes(g_ref), field_norm, still, bias_sigma, inclination, config.init,
                   g)
