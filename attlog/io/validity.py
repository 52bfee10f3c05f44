"""Sensor readings no sensor can give: invalidated (made NaN, which the filter skips) and counted.

A reading beyond these bounds is not a measurement but damage (a flipped exponent bit, a
corrupt cell): left in, one such value would poison every later state. The bounds sit far
outside every MEMS part's range, so no real reading is touched: the widest gyros read
±4000 °/s (70 rad/s), high-g accelerometers ±400 g, magnetometers saturate by 1.6 mT
(16 G). An accelerometer or magnetometer reading of exactly (0, 0, 0) is a sensor not ready
yet, or a message without that field (a ROS Imu without linear_acceleration), never a
field or a specific force measured with noise.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..types import ImuLog, ImuSamples, MagSamples

#: |reading| per axis beyond which a value is not a measurement (SI units, field in µT).
MAX_RATE_RADPS = 200.0
MAX_SPECIFIC_FORCE_MPS2 = 2.0e4
MAX_FIELD_UT = 1.0e4
#: ReadReport.skipped keys of what invalid_readings counts (sensor samples made NaN).
OUT_OF_RANGE = "out-of-range values"
ALL_ZERO = "all-zero readings"


def implausible_rows(v: np.ndarray, bound: float, zero_invalid: bool) -> tuple[np.ndarray, np.ndarray]:
    """(rows with a finite value beyond ±bound, rows reading exactly (0, 0, 0) when zero_invalid)."""
    beyond = np.any(np.isfinite(v) & (np.abs(v) > bound), axis=1)  # NaN and inf: counted by the readers
    zero = np.all(v == 0.0, axis=1) if zero_invalid else np.zeros(v.shape[0], bool)
    return beyond, zero


def invalid_readings(log: ImuLog) -> ImuLog:
    """The log with every sensor sample beyond MAX_* (or an all-zero accelerometer or magnetometer
    reading) set to NaN, counted in its ReadReport under OUT_OF_RANGE and ALL_ZERO; the same
    object when there is none."""
    imu, mag = log.imu, log.mag
    g_far, _ = implausible_rows(imu.omega_b, MAX_RATE_RADPS, False)
    f_far, f_zero = implausible_rows(imu.f_b, MAX_SPECIFIC_FORCE_MPS2, True)
    m_far = m_zero = np.zeros(0, bool)
    if mag is not None:
        m_far, m_zero = implausible_rows(mag.m_b, MAX_FIELD_UT, True)
    far = int(np.count_nonzero(g_far | f_far)) + int(np.count_nonzero(m_far))
    zero = int(np.count_nonzero(f_zero & ~g_far)) + int(np.count_nonzero(m_zero))
    if far == 0 and zero == 0:
        return log
    omega = np.where(g_far[:, None], np.nan, imu.omega_b)
    f = np.where((f_far | f_zero)[:, None], np.nan, imu.f_b)
    new_mag = mag
    if mag is not None and (m_far.any() or m_zero.any()):
        new_mag = MagSamples(mag.t, np.where((m_far | m_zero)[:, None], np.nan, mag.m_b))
    skipped = dict(log.report.skipped)
    for key, n in ((OUT_OF_RANGE, far), (ALL_ZERO, zero)):
        if n:
            skipped[key] = skipped.get(key, 0) + n
    return replace(log, imu=ImuSamples(imu.t, omega, f), mag=new_mag, report=replace(log.report, skipped=skipped))
