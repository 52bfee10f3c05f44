"""Sensor models: raw readings (ADC counts, or uncalibrated SI) → calibrated SI.

One form serves every sensor and every source of parameters (a device profile's datasheet
values, a fitted calibration): si = M · (raw − offset), with M a 3×3 matrix (scale, axis
misalignment, soft iron, unit conversion) and offset a 3-vector (zero level, bias, hard iron)
in raw units. A device profile is three such models plus a mounting rotation body ← sensor.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..types import ImuLog, ImuSamples, MagSamples, RawImuLog


@dataclass(frozen=True)
class LinearSensorModel:
    """si = matrix · (raw − offset); `unit` names the SI unit of the result ("rad/s", "m/s2", "uT")."""

    offset: np.ndarray
    matrix: np.ndarray
    unit: str

    def __post_init__(self) -> None:
        off = np.asarray(self.offset, dtype=np.float64).reshape(3)
        mat = np.asarray(self.matrix, dtype=np.float64).reshape(3, 3)
        if not (np.all(np.isfinite(off)) and np.all(np.isfinite(mat))):
            raise ValueError("sensor model offset and matrix must be finite")
        if abs(np.linalg.det(mat)) < 1e-300:
            raise ValueError("sensor model matrix is singular")
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "matrix", mat)

    @classmethod
    def per_axis(cls, zero: Any, sensitivity: Any, unit: str) -> "LinearSensorModel":
        """Independent axes: si = (raw − zero) / sensitivity (sensitivity in raw units per SI unit)."""
        sens = np.broadcast_to(np.asarray(sensitivity, dtype=np.float64), (3,))
        return cls(np.broadcast_to(np.asarray(zero, dtype=np.float64), (3,)), np.diag(1.0 / sens), unit)

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """Calibrated values (n, 3) of raw readings (n, 3)."""
        return (np.asarray(raw, dtype=np.float64) - self.offset) @ self.matrix.T

    def then(self, outer: "LinearSensorModel") -> "LinearSensorModel":
        """The model `outer ∘ self` (apply self, then outer): one affine map again."""
        mat = outer.matrix @ self.matrix
        # outer.M (self.M (raw − o1) − o2) = mat (raw − o1 − self.M⁻¹ o2)
        off = self.offset + np.linalg.solve(self.matrix, outer.offset)
        return LinearSensorModel(off, mat, outer.unit)


@dataclass(frozen=True)
class DeviceModel:
    """Raw → SI for a whole board: gyro, accelerometer and magnetometer models, and the fixed
    mounting rotation C_body_sensor applied after them (identity when the axes agree)."""

    gyro: LinearSensorModel
    accel: LinearSensorModel
    mag: LinearSensorModel
    body_from_sensor: np.ndarray = field(default_factory=lambda: np.eye(3))
    name: str = ""

    def to_imu_log(self, raw: RawImuLog) -> ImuLog:
        """Apply the models to a raw log: the one path from counts to SI."""
        r = np.asarray(self.body_from_sensor, dtype=np.float64)
        imu = ImuSamples(raw.imu_t, self.gyro.apply(raw.gyro) @ r.T, self.accel.apply(raw.accel) @ r.T)
        mag = MagSamples(raw.mag_t, self.mag.apply(raw.mag) @ r.T) if raw.mag_t.shape[0] else None
        return ImuLog(imu, mag, None, raw.meta, raw.report)
