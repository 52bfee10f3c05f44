"""Still-period detection from gyro and accelerometer windows (used for the initial gyro biases)."""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StillPeriod:
    """A span of IMU samples [start, stop) during which the device did not move."""

    start: int
    stop: int
    t_start: float
    t_end: float

    @property
    def n(self) -> int:
        return self.stop - self.start

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


def _window_stats(a: np.ndarray, w: int, nwin: int) -> tuple[np.ndarray, np.ndarray]:
    blocks = a[: nwin * w].reshape(nwin, w, a.shape[1])
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows: not still
        return np.nanmean(blocks, axis=1), np.nanstd(blocks, axis=1)


def detect_still_start(
    t: np.ndarray,
    omega_b: np.ndarray,
    f_b: np.ndarray,
    *,
    window_s: float = 0.5,
    gyro_tol: float = np.radians(0.5),
    accel_tol: float = 0.1,
    gyro_std_max: float = np.radians(5.0),
    accel_std_max: float = 1.0,
    min_duration_s: float = 1.0,
) -> StillPeriod | None:
    """Longest still prefix of the log, or None when shorter than `min_duration_s`.

    The log is cut into windows of `window_s`; a window is still when its mean gyro rate
    (rad/s) and mean specific force (m/s²) stay within `gyro_tol` / `accel_tol` per axis of the
    mean of the still windows before it, and its spread stays below `gyro_std_max` /
    `accel_std_max` (rejects vibration). Comparing window means rather than raw samples makes
    the test independent of the sample rate and of the sensor's white noise.
    """
    n = t.shape[0]
    if n < 4:
        return None
    dt = float(np.median(np.diff(t)))
    w = max(2, int(round(window_s / dt)))
    nwin = n // w
    if nwin < 1:
        return None
    g_mean, g_std = _window_stats(omega_b, w, nwin)
    a_mean, a_std = _window_stats(f_b, w, nwin)
    ok = (
        np.all(np.isfinite(g_mean), axis=1)
        & np.all(np.isfinite(a_mean), axis=1)
        & np.all(g_std < gyro_std_max, axis=1)
        & np.all(a_std < accel_std_max, axis=1)
    )
    count = 0
    g_sum = np.zeros(3)
    a_sum = np.zeros(3)
    for i in range(nwin):
        if not ok[i]:
            break
        if count:
            if np.any(np.abs(g_mean[i] - g_sum / count) > gyro_tol) or np.any(
                np.abs(a_mean[i] - a_sum / count) > accel_tol
            ):
                break
        g_sum += g_mean[i]
        a_sum += a_mean[i]
        count += 1
    stop = count * w
    if stop == 0 or t[stop - 1] - t[0] < min_duration_s:
        return None
    return StillPeriod(0, stop, float(t[0]), float(t[stop - 1]))


def gyro_bias_from_still(omega_b: np.ndarray, still: StillPeriod) -> tuple[np.ndarray, np.ndarray]:
    """Mean gyro rate over the still period (the bias, rad/s) and its 1σ (std/√n, rad/s)."""
    seg = omega_b[still.start : still.stop]
    good = seg[np.all(np.isfinite(seg), axis=1)]
    if good.shape[0] < 2:
        return np.zeros(3), np.full(3, np.inf)
    return good.mean(axis=0), good.std(axis=0, ddof=1) / np.sqrt(good.shape[0])
