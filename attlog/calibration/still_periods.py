"""Every still period of a log (not only the start-up one of `still.py`), with times and means.

Detection works on time windows of `window_s` seconds (so bursty or jittery timestamps do not
matter) and uses, per window, the mean and spread of the gyro and accelerometer:

1. *quiet*: the per-axis standard deviation of the gyro and of the accelerometer stays below
   a threshold. By default the threshold adapts to the sensor: 4 × the noise floor (the 10th
   percentile of the window spreads over the log), never above `gyro_std_cap` / `accel_std_cap`
   (so a log that moves all the time is not taken for a noisy still one);
2. *not turning*: the window's mean rate is within `gyro_tol` (per axis) of the gyro bias
   (the median mean rate of the quiet windows), and that bias is below `max_bias` — a slow
   steady turn has a small spread but a mean rate away from the bias;
3. consecutive still windows form a period; a period is split when the accelerometer mean
   departs by more than `accel_tol` (per axis) from the period's running mean (the board was
   tilted slowly between two quiet windows), and one window is trimmed at each end of a
   period of four or more windows (the settling tail of the motion). Periods shorter than
   `min_duration_s` are dropped.

Units are those of the log: rad/s and m/s² (specific force).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .still import StillPeriod

__all__ = ["StillInfo", "detect_still_periods", "window_stats"]


@dataclass(frozen=True)
class StillInfo:
    """A still period and its statistics over the finite IMU samples inside it.

    gyro_mean / gyro_std (3,) rad/s, accel_mean / accel_std (3,) m/s², n_good samples used."""

    period: StillPeriod
    gyro_mean: np.ndarray
    gyro_std: np.ndarray
    accel_mean: np.ndarray
    accel_std: np.ndarray
    n_good: int

    @property
    def t_start(self) -> float:
        return self.period.t_start

    @property
    def t_end(self) -> float:
        return self.period.t_end

    @property
    def duration(self) -> float:
        return self.period.duration

    def to_json_dict(self) -> dict:
        return {
            "t_start_s": self.t_start,
            "t_end_s": self.t_end,
            "duration_s": self.duration,
            "samples": self.n_good,
            "gyro_mean_dps": np.degrees(self.gyro_mean).tolist(),
            "accel_mean_mps2": self.accel_mean.tolist(),
        }


def _window_edges(t: np.ndarray, window_s: float) -> np.ndarray:
    """Start indices of consecutive time windows [t0 + k·w, t0 + (k+1)·w) that hold samples,
    plus len(t) at the end."""
    k = np.floor((t - t[0]) / window_s).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    return np.r_[starts, t.shape[0]]


def window_stats(a: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per window (rows a[edges[i]:edges[i+1]]): mean (m, d), std (m, d) and count of finite
    rows (m,). Windows with fewer than two finite rows get NaN."""
    good = np.all(np.isfinite(a), axis=1)
    x = np.where(good[:, None], a, 0.0)
    c = np.add.reduceat(good.astype(float), edges[:-1])
    s1 = np.add.reduceat(x, edges[:-1], axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / c[:, None]
        # Second pass about the window mean (numerically safer than E[x²] − E[x]²).
        idx = np.repeat(np.arange(c.shape[0]), np.diff(edges))
        dev = np.where(good[:, None], a - mean[idx], 0.0)
        var = np.add.reduceat(dev * dev, edges[:-1], axis=0) / (c[:, None] - 1.0)
    bad = c < 2
    mean[bad] = np.nan
    var[bad] = np.nan
    return mean, np.sqrt(var), c


def _floor(std: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanpercentile(std, 10.0, axis=0)


def quantisation_step(a: np.ndarray, max_samples: int = 200_000) -> np.ndarray:
    """Per axis, the smallest step between the distinct values a sensor reports (0 for a
    continuous signal): a quantised sensor at rest reads one or two values, so its spread in a
    still window can be zero or one step, whatever its noise."""
    out = np.zeros(a.shape[1])
    for k in range(a.shape[1]):
        v = np.unique(a[:max_samples, k][np.isfinite(a[:max_samples, k])])
        if v.size > 1:
            d = np.diff(v)
            out[k] = float(np.percentile(d, 5.0))
    return out


def detect_still_periods(
    t: np.ndarray,
    omega_b: np.ndarray,
    f_b: np.ndarray,
    *,
    window_s: float = 0.5,
    min_duration_s: float = 2.0,
    gyro_std_max: float | None = None,
    accel_std_max: float | None = None,
    gyro_std_cap: float = np.radians(1.5),
    accel_std_cap: float = 0.3,
    gyro_tol: float = np.radians(0.5),
    accel_tol: float = 0.15,
    max_bias: float = np.radians(30.0),
    trim: bool = True,
) -> list[StillInfo]:
    """All still periods of an IMU stream, in time order (see the module docstring).

    t (n,) s increasing; omega_b (n, 3) rad/s; f_b (n, 3) m/s². gyro_std_max / accel_std_max
    fix the spread thresholds (rad/s, m/s²) instead of adapting them to the noise floor.
    Returns an empty list when nothing is still for `min_duration_s`.
    """
    t = np.asarray(t, dtype=float)
    omega_b = np.asarray(omega_b, dtype=float)
    f_b = np.asarray(f_b, dtype=float)
    if not window_s > 0:
        raise ValueError(f"window_s must be > 0, got {window_s!r}")
    if t.shape[0] < 4:
        return []
    edges = _window_edges(t, window_s)
    g_mean, g_std, count = window_stats(omega_b, edges)
    a_mean, a_std, _ = window_stats(f_b, edges)
    valid = np.all(np.isfinite(g_std), axis=1) & np.all(np.isfinite(a_std), axis=1) & (count >= 4)
    if not np.any(valid):
        return []
    # spread thresholds from the noise floor, never below one quantisation step
    g_q, a_q = quantisation_step(omega_b), quantisation_step(f_b)
    g_thr = (np.minimum(np.maximum(4.0 * _floor(g_std[valid]), g_q), gyro_std_cap)
             if gyro_std_max is None else np.full(3, gyro_std_max))
    a_thr = (np.minimum(np.maximum(4.0 * _floor(a_std[valid]), a_q), accel_std_cap)
             if accel_std_max is None else np.full(3, accel_std_max))
    with np.errstate(invalid="ignore"):
        quiet = valid & np.all(g_std < g_thr, axis=1) & np.all(a_std < a_thr, axis=1)
    if not np.any(quiet):
        return []
    bias = np.median(g_mean[quiet], axis=0)
    if np.max(np.abs(bias)) > max_bias:
        return []
    still = quiet & np.all(np.abs(g_mean - bias) < gyro_tol, axis=1)

    # Runs of still windows, split where the accelerometer mean drifts from the run's mean.
    runs: list[tuple[int, int]] = []
    i, m = 0, still.shape[0]
    while i < m:
        if not still[i]:
            i += 1
            continue
        j, acc, k = i + 1, a_mean[i].copy(), 1
        while j < m and still[j] and np.all(np.abs(a_mean[j] - acc / k) < accel_tol):
            acc += a_mean[j]
            k += 1
            j += 1
        runs.append((i, j))
        i = j
    out: list[StillInfo] = []
    for w0, w1 in runs:
        if trim and w1 - w0 >= 4:
            w0, w1 = w0 + 1, w1 - 1
        s0, s1 = int(edges[w0]), int(edges[w1])
        if s1 - s0 < 2 or t[s1 - 1] - t[s0] < min_duration_s:
            continue
        seg_g = omega_b[s0:s1]
        seg_a = f_b[s0:s1]
        good = np.all(np.isfinite(seg_g), axis=1) & np.all(np.isfinite(seg_a), axis=1)
        if good.sum() < 2:
            continue
        out.append(StillInfo(
            period=StillPeriod(s0, s1, float(t[s0]), float(t[s1 - 1])),
            gyro_mean=seg_g[good].mean(axis=0),
            gyro_std=seg_g[good].std(axis=0, ddof=1),
            accel_mean=seg_a[good].mean(axis=0),
            accel_std=seg_a[good].std(axis=0, ddof=1),
            n_good=int(good.sum()),
        ))
    return out
