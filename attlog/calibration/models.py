"""Sensor models: raw readings (ADC counts, or uncalibrated SI) → calibrated SI.

One form serves every sensor and every source of parameters (a device profile's datasheet
values, a fitted calibration): si = M · (raw − offset), with M a 3×3 matrix (scale, axis
misalignment, soft iron, unit conversion) and offset a 3-vector (zero level, bias, hard iron)
in raw units. A device profile is three such models plus a mounting rotation body ← sensor.

Where it lives: here, beside the fits that produce its parameters, and imported by attlog.io
too (a raw log read with a profile is turned into SI by the reader's caller, the one path from
counts to SI). It and device_profile import only the bottom layer (types, errors, conventions)
and attlog.toml_file, never the fitting code, so io gets the sensor models without
calibration's fits; tests/test_layers.py holds both to that. A package of its own below io and
calibration would hold just these two modules, with the calibration file still importing them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..types import ImuLog, ImuSamples, MagSamples, RawImuLog


def rows_times(v: np.ndarray, m: np.ndarray) -> np.ndarray:
    """v @ m.T for (..., 3) rows v, as out[..., i] = (v0·m[i,0] + v1·m[i,1]) + v2·m[i,2] in every
    row (BLAS gives a one-row product other bits than a many-row one)."""
    v = np.asarray(v, dtype=np.float64)
    out = np.empty(v.shape)
    for i in range(3):
        out[..., i] = v[..., 0] * m[i, 0] + v[..., 1] * m[i, 1] + v[..., 2] * m[i, 2]
    return out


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
        """Calibrated values (n, 3) of raw readings (n, 3). Row by row in a fixed order of
        operations (no BLAS): a row's result does not depend on how many rows are converted at
        once, so a log converted chunk by chunk gives the same bits as converted whole."""
        d = np.asarray(raw, dtype=np.float64) - self.offset
        return rows_times(d, self.matrix)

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

    def to_si(self, imu_t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, mag_t: np.ndarray,
              mag: np.ndarray) -> tuple[ImuSamples, MagSamples | None]:
        """Raw readings (all of a log, or a chunk of it) → SI samples: the one path from counts
        to SI; row by row, so a chunk converts to the rows of the whole."""
        r = np.asarray(self.body_from_sensor, dtype=np.float64)
        imu = ImuSamples(imu_t, rows_times(self.gyro.apply(gyro), r), rows_times(self.accel.apply(accel), r))
        m = MagSamples(mag_t, rows_times(self.mag.apply(mag), r)) if np.shape(mag_t)[0] else None
        return imu, m

    def to_imu_log(self, raw: RawImuLog) -> ImuLog:
        """Apply the models to a raw log (to_si)."""
        imu, mag = self.to_si(raw.imu_t, raw.gyro, raw.accel, raw.mag_t, raw.mag)
        return ImuLog(imu, mag, None, raw.meta, raw.report)
