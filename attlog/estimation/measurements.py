"""The accel+mag measurement stream: each magnetometer sample paired with the IMU sample whose
interval contains it, its directions, the Wahba quaternion, and the checks that decide whether
the accelerometer (gate, paper §3) and the magnetometer (field norm) can be trusted."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..types import AttitudeTrack, ImuSamples, MagSamples
from ..geometry.quaternion import quat_conj, quat_rotate, rotvec_to_quat
from .wahba import accel_mag_quaternion


@dataclass(frozen=True)
class AccelMagMeasurements:
    """Per magnetometer sample j: the IMU index k it attaches to (t_imu[k−1] < t_mag[j] ≤ t_imu[k]),
    the body gravity and field directions, the accel+mag quaternion (NaN where invalid), and
    the decisions: valid (a quaternion could be formed), gated ((‖f‖ − g)² > ε²: accelerometer
    not trusted); field_ratio ‖m‖ over the start-up field norm (NaN where unknown), which the
    filter checks against its reference field."""

    imu_index: np.ndarray  # (m,) int
    t: np.ndarray  # (m,) magnetometer times
    g_dir_b: np.ndarray  # (m, 3) unit gravity direction in the body (−f/‖f‖), NaN where undefined
    m_dir_b: np.ndarray  # (m, 3) unit field direction in the body at the IMU instant t_imu[k]
    q_nb: np.ndarray  # (m, 4)
    valid: np.ndarray  # (m,) bool
    gated: np.ndarray  # (m,) bool
    field_ratio: np.ndarray  # (m,) ‖m‖ / start-up norm

    def rows(self, i: int, j: int, imu_offset: int = 0) -> "AccelMagMeasurements":
        """Samples i..j−1, their imu_index less imu_offset (the piece of a log starting there)."""
        parts = {f.name: getattr(self, f.name)[i:j] for f in fields(self)}
        parts["imu_index"] = parts["imu_index"] - imu_offset
        return AccelMagMeasurements(**parts)

    @classmethod
    def concat(cls, parts: list[tuple[int, "AccelMagMeasurements"]]) -> "AccelMagMeasurements":
        """The measurements of consecutive chunks as one, each imu_index shifted by its chunk's offset."""
        if len(parts) == 1 and parts[0][0] == 0:
            return parts[0][1]
        if not parts:
            z, e = np.zeros((0, 3)), np.zeros(0, dtype=bool)
            return cls(np.zeros(0, dtype=np.int64), np.zeros(0), z, z, np.zeros((0, 4)), e, e, e)
        out = {f.name: np.concatenate([getattr(m, f.name) for _, m in parts]) for f in fields(cls)}
        out["imu_index"] = np.concatenate([m.imu_index + off for off, m in parts])
        return cls(**out)


def attach_to_imu(t_imu: np.ndarray, t_mag: np.ndarray) -> np.ndarray:
    """Index of the IMU sample whose interval (t[k−1], t[k]] holds each magnetometer time; −1 past the end."""
    k = np.searchsorted(t_imu, t_mag, side="left")
    return np.where(k < t_imu.shape[0], k, -1)


def carry_field(m_b: np.ndarray, omega_b: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """m_b(t + τ) = exp(−[ω τ]×) m_b(t): a fixed world vector seen from a body turning at ω for τ
    (ṁ_b = −ω × m_b; the body's step q_step = exp(ωτ/2), m ← q_step* m q_step), rows (n, 3). A
    row whose ω is not finite stays as it is."""
    rv = np.where(np.isfinite(omega_b).all(axis=1, keepdims=True), omega_b * tau[:, None], 0.0)
    return quat_rotate(quat_conj(rotvec_to_quat(rv)), m_b)


def _unit_rows(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = v / n
    return np.where((n > 0) & np.isfinite(n), u, np.nan)


def update_instants(t: np.ndarray, max_rate_hz: float, next_t: float | None = None) -> np.ndarray:
    """Mask of the samples kept when updates may happen at most max_rate_hz: the last sample of
    each interval [i, i+1)/max_rate_hz of absolute time; all of them when max_rate_hz is inf.
    next_t: the time of the sample after the last one (None at the end of the log), so that a
    log cut into chunks keeps the same ones."""
    if not np.isfinite(max_rate_hz):
        return np.ones(t.shape[0], dtype=bool)
    b = np.floor(t * max_rate_hz)
    keep = np.ones(t.shape[0], dtype=bool)
    keep[:-1] = b[1:] != b[:-1]
    if next_t is not None and t.shape[0]:
        keep[-1] = np.floor(next_t * max_rate_hz) != b[-1]
    return keep


def accel_mag_measurements(
    imu: ImuSamples,
    mag: MagSamples,
    g_ref: np.ndarray,
    m_ref: np.ndarray,
    *,
    gravity: float,
    gate: float,
    method: str,
    field_norm: float | None = None,
    max_carry_s: float = np.inf,
) -> AccelMagMeasurements:
    """Accel+mag attitude at every magnetometer sample (paper §2.2), the gate (‖f‖ − g)² > ε²
    (paper §3), and the field's norm over field_norm (the filter's field-norm check). Each field
    reading is carried by the gyro from its own time to the IMU instant t[k] it is used at
    (`carry_field`), so that it and the accelerometer describe the same attitude; not over more
    than max_carry_s (a reading before the first IMU sample or across a gap: one gyro sample
    does not tell the turn over that span)."""
    k = attach_to_imu(imu.t, mag.t)
    keep = k >= 0
    k = k[keep]
    f = imu.f_b[k]
    tau = imu.t[k] - mag.t[keep]
    m = carry_field(mag.m_b[keep], imu.omega_b[k], np.where(tau <= max_carry_s, tau, 0.0))
    q, valid = accel_mag_quaternion(f, m, m_ref, method=method, g_ref_n=g_ref)
    with np.errstate(invalid="ignore"):
        gated = (np.linalg.norm(f, axis=1) - gravity) ** 2 > gate**2
        ratio = np.linalg.norm(m, axis=1) / field_norm if field_norm else np.full(k.shape[0], np.nan)
    return AccelMagMeasurements(k, mag.t[keep], _unit_rows(-f), _unit_rows(m), q, valid,
                                gated & valid, ratio)


def accel_mag_track(meas: AccelMagMeasurements) -> AttitudeTrack:
    """The accel+mag attitude alone (Fig. 5's second source), on the magnetometer's time base."""
    return AttitudeTrack(meas.t, meas.q_nb, "accel+mag")
