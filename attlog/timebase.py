"""Host-side timestamps: a sensor that samples at a steady rate but whose samples a PC stamps
when its serial buffer is read comes in bursts (many samples microseconds apart, then a long
step). Integrating the gyro over such steps turns the right rates into wrong angles, so a
bursty stream is given back its steady time base."""
from __future__ import annotations

import numpy as np

#: A stream is bursty when its median step is below this fraction of its mean step.
BURSTY_RATIO = 0.5
#: Steps longer than this many mean steps are real gaps (samples lost), not bursts.
GAP_STEPS = 20.0


def steady_mean_step(steps: np.ndarray, counts: np.ndarray, mean: float) -> float:
    """The mean of the steps (distinct values with their counts) that are not gaps, i.e. not
    longer than GAP_STEPS mean steps: a long gap (samples lost) is not a burst."""
    keep = steps <= GAP_STEPS * mean
    total = float(counts[keep].sum())
    return float((steps[keep] * counts[keep]).sum()) / total if total > 0 else mean


def is_bursty(t: np.ndarray) -> bool:
    """True when the time stamps come in bursts: the median step is below BURSTY_RATIO times the
    mean step, gaps left out of the mean (steady_mean_step)."""
    if t.shape[0] < 10:
        return False
    dt = np.diff(t)
    mean = float(t[-1] - t[0]) / (t.shape[0] - 1)
    return mean > 0 and float(np.median(dt)) < BURSTY_RATIO * steady_mean_step(dt, np.ones(dt.shape[0]), mean)


def regular_time_base(t: np.ndarray) -> np.ndarray:
    """Steady time stamps for a bursty stream: between real gaps (steps over GAP_STEPS mean
    steps), the least-squares line through (sample index, time stamp), kept strictly increasing
    and ending before the next segment starts."""
    t = np.asarray(t, dtype=np.float64)
    n = t.shape[0]
    mean = float(t[-1] - t[0]) / (n - 1)
    cuts = np.flatnonzero(np.diff(t) > GAP_STEPS * mean) + 1
    out = np.empty(n)
    bounds = np.concatenate([[0], cuts, [n]])
    for a, b in zip(bounds[:-1], bounds[1:]):
        k = np.arange(b - a, dtype=np.float64)
        if b - a >= 2:
            slope, icpt = np.polyfit(k, t[a:b], 1)
            if not slope > 0:
                slope = mean
        else:
            slope, icpt = mean, t[a]
        out[a:b] = icpt + slope * k
    # a fitted segment may start before the previous one ends: shift it to keep time increasing
    for a in cuts:
        if out[a] <= out[a - 1]:
            out[a:] += out[a - 1] - out[a] + mean
    return out
