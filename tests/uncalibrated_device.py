"""The simulated uncalibrated device the calibration tests share: the accelerometer errors of the
six-position scenario and the magnetometer's hard and soft iron of the mag-sweep scenario, so
that every scenario simulates the same board."""
from __future__ import annotations

from attlog.simulation import SensorSpec
from attlog.simulation.trajectory import (
    MAG_SWEEP_HARD_IRON_UT,
    MAG_SWEEP_SOFT_IRON,
    SIX_POSITION_ACCEL_BIAS,
    SIX_POSITION_ACCEL_MATRIX,
)

DEVICE = SensorSpec(accel_matrix=SIX_POSITION_ACCEL_MATRIX, accel_bias_ms2=SIX_POSITION_ACCEL_BIAS,
                    mag_hard_iron_ut=MAG_SWEEP_HARD_IRON_UT, mag_soft_iron=MAG_SWEEP_SOFT_IRON)
