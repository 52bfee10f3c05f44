"""The accel+mag measurement stream: each magnetometer sample paired with the IMU sample whose
interval contains it, turned into a quaternion by a Wahba solver, and gated (paper §3)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import AttitudeTrack, ImuSamples, MagSamples
from .wahba import accel_mag_quaternion


@dataclass(frozen=True)
class AccelMagMeasurements:
    """Per magnetometer sample j: the IMU index k it attaches to (t_imu[k−1] < t_mag[j] ≤ t_imu[k]),
    the accel+mag quaternion (NaN where invalid), validity and the accelerometer gate decision."""

    imu_index: np.ndarray  # (m,) int
    t: np.ndarray  # (m,) magnetometer times
    q_nb: np.ndarray  # (m, 4)
    valid: np.ndarray  # (m,) bool: the solver produced a quaternion
    gated: np.ndarray  # (m,) bool: (‖f‖ − g)² > ε² (ignored by the EKF)


def attach_to_imu(t_imu: np.ndarray, t_mag: np.ndarray) -> np.ndarray:
    """Index of the IMU sample whose interval (t[k−1], t[k]] holds each magnetometer time; −1 past the end."""
    k = np.searchsorted(t_imu, t_mag, side="left")
    return np.where(k < t_imu.shape[0], k, -1)


def accel_mag_measurements(
    imu: ImuSamples,
    mag: MagSamples,
    g_ref: np.ndarray,
    m_ref: np.ndarray,
    *,
    gravity: float,
    gate: float,
    method: str,
) -> AccelMagMeasurements:
    """Accel+mag quaternions at every magnetometer sample (paper §2.2) and the gate (‖f‖ − g)² > ε²."""
    k = attach_to_imu(imu.t, mag.t)
    keep = k >= 0
    k = k[keep]
    f = imu.f_b[k]
    q, valid = accel_mag_quaternion(f, mag.m_b[keep], m_ref, method=method, g_ref_n=g_ref)
    with np.errstate(invalid="ignore"):
        gated = (np.linalg.norm(f, axis=1) - gravity) ** 2 > gate**2
    return AccelMagMeasurements(k, mag.t[keep], q, valid, gated & valid)


def accel_mag_track(meas: AccelMagMeasurements) -> AttitudeTrack:
    """The accel+mag attitude alone (Fig. 5's second source), on the magnetometer's time base."""
    return AttitudeTrack(meas.t, meas.q_nb, "accel+mag")
