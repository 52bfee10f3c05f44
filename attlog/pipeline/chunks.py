"""The pieces a run's estimate travels in between its stages (estimate → write, count, draw)."""
from __future__ import annotations

from dataclasses import dataclass

from ..estimation.measurements import AccelMagMeasurements
from ..types import AttitudeTrack, EkfResult


@dataclass(frozen=True)
class EstimateChunk:
    """A run's estimate over consecutive IMU samples (a chunk of the log, or all of it)."""

    offset: int  # index of the first IMU sample in the log
    ekf: EkfResult  # the forward EKF's rows
    gyro: AttitudeTrack  # gyro-only attitude on the same samples
    measurements: AccelMagMeasurements | None  # the magnetometer samples attached here (imu_index into the chunk)
    accel_mag: AttitudeTrack | None  # their accel+mag attitude
    smoothed: EkfResult | None = None

    @property
    def result(self) -> EkfResult:
        """The estimate written out: the smoothed one when there is one, else the forward EKF's."""
        return self.smoothed if self.smoothed is not None else self.ekf


def result_rows(r: EkfResult, a: int, b: int) -> EkfResult:
    """Rows a:b of an estimate (the whole result itself when that is all of it)."""
    if a == 0 and b == len(r):
        return r
    return EkfResult(r.t[a:b], r.q_nb[a:b], r.bias_b[a:b], r.scale_b[a:b], r.sigma_att[a:b], r.sigma_bias[a:b],
                     r.sigma_scale[a:b], r.flags[a:b], r.x_final, r.P_final)
