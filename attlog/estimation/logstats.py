"""The whole-log statistics the filter needs before its first step, exactly, also for a log read
chunk by chunk (docs/ekf.md §Logs larger than memory).

Four settings of a run depend on the whole log, not on the samples up to the current one: the
nominal IMU step (the gap threshold, the still windows; the larger of the median and the mean
step), the measurement update rate (the measurement noise is a density × that rate: the IMU
samples holding a measurement instant, after thinning to max_update_hz, per second), the gyro
saturation levels (a rail is only known once the whole log has been seen) and whether a stream
has bursty host time stamps (it is then re-timed). :class:`LogStats` holds them.

``LogStats.of(imu, mag)`` computes them from whole arrays with the direct definitions
(:func:`nominal_step`, :func:`saturation_levels`, :func:`attlog.timebase.is_bursty`). :class:`StatsAccumulator` computes the same numbers from a
first pass over the log's chunks, with bounded memory: the median step from a table of the
distinct steps and their counts (a device clock in µs has a few hundred), the saturation levels
from the distinct |rates| within 10 % of the running top per axis. Both are exact order
statistics, so the two give identical values (tests/test_streaming.py). When a table would grow
past its cap (time stamps or rates that take millions of distinct values) or the saturation rule
needs readings more than 10 % below the top (a rail fewer than 50 quantisation steps above the
rest of the signal), :class:`NotStreamable` is raised and the caller reads the log whole instead.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..timebase import BURSTY_RATIO, is_bursty, steady_mean_step
from ..types import ImuSamples, LogChunk, MagSamples
from .measurements import attach_to_imu, update_instants


def nominal_step(t: np.ndarray) -> float:
    """The IMU's nominal sample step: the larger of the median and the mean step, so that a log
    with bursty (host-side) timestamps is not read as full of gaps."""
    if t.shape[0] < 2:
        return 1.0
    return max(float(np.median(np.diff(t))), float(t[-1] - t[0]) / (t.shape[0] - 1))


def saturation_levels(omega_m: np.ndarray, min_repeats: int = 3) -> np.ndarray:
    """Per gyro axis, the level at which it saturates (rad/s), or inf. A clipped signal piles up
    on its rail: its largest |reading| recurs in at least `min_repeats` samples, more often than
    all readings just below it (within 2 % of the top, or 5 quantisation steps) — a smooth peak
    of a continuous or quantised signal does not."""
    levels = np.full(3, np.inf)
    with np.errstate(invalid="ignore"):
        a = np.abs(omega_m)
        for k in range(3):
            col = a[:, k][np.isfinite(a[:, k])]
            if col.size == 0:
                continue
            top = col.max()
            at_top = np.count_nonzero(col >= top * (1 - 1e-9))
            below = col[col < top * (1 - 1e-9)]
            step = top - below.max() if below.size else 0.0
            band = max(0.02 * top, 5.0 * step)
            near = np.count_nonzero(below >= top - band)
            if top > 0 and at_top >= min_repeats and at_top > near:
                levels[k] = top * (1 - 1e-6)
    return levels


class NotStreamable(Exception):
    """The streaming statistics cannot give the whole-log answer exactly with bounded memory."""


@dataclass(frozen=True)
class LogStats:
    """Whole-log numbers fixed before the filter's first step."""

    n_imu: int
    t_first: float  # first and last IMU time (s)
    t_last: float
    dt_median: float  # median IMU step (s); 1.0 for fewer than two samples
    n_usable: int  # IMU samples whose gyro and accelerometer values are all finite
    saturation: np.ndarray  # (3,) gyro saturation level per axis (rad/s), inf where none
    n_mag: int  # magnetometer samples
    n_mag_attached: int  # of them at or before the last IMU time (attached to an IMU interval)
    mag_update_rows: int  # IMU intervals holding a magnetometer sample kept by the thinning to max_update_hz
    imu_update_instants: int  # IMU samples kept by that thinning (the instants without a magnetometer)
    imu_bursty: bool
    mag_bursty: bool

    @property
    def span(self) -> float:
        return self.t_last - self.t_first

    @property
    def nominal_step(self) -> float:
        """As nominal_step: the larger of the median and the mean step."""
        if self.n_imu < 2:
            return 1.0
        return max(self.dt_median, float(self.t_last - self.t_first) / (self.n_imu - 1))

    @classmethod
    def of(cls, imu: ImuSamples, mag: MagSamples | None, max_update_hz: float = np.inf) -> "LogStats":
        """The statistics of whole arrays (direct definitions); max_update_hz as EkfConfig's."""
        t = imu.t
        n = t.shape[0]
        dt_median = float(np.median(np.diff(t))) if n >= 2 else 1.0
        usable = int(np.count_nonzero(np.isfinite(imu.omega_b).all(axis=1) & np.isfinite(imu.f_b).all(axis=1)))
        n_mag = 0 if mag is None else len(mag)
        attached = rows = 0
        if n_mag:
            k = attach_to_imu(t, mag.t)
            keep = k >= 0
            attached = int(np.count_nonzero(keep))
            rows = int(np.unique(k[keep][update_instants(mag.t[keep], max_update_hz)]).size)
        instants = int(np.count_nonzero(update_instants(t, max_update_hz)))
        return cls(n, float(t[0]), float(t[-1]), dt_median, usable, saturation_levels(imu.omega_b), n_mag,
                   attached, rows, instants, is_bursty(t), bool(n_mag and is_bursty(mag.t)))


class _CountTable:
    """Distinct values seen and how often, sorted (values already in the table are counted with
    a binary search, so a quantised stream costs no sorting after its first chunk)."""

    def __init__(self) -> None:
        self.values = np.zeros(0)
        self.counts = np.zeros(0, dtype=np.int64)

    def add(self, v: np.ndarray) -> None:
        if v.shape[0] == 0:
            return
        if self.values.shape[0]:
            i = np.searchsorted(self.values, v)
            i_c = np.minimum(i, self.values.shape[0] - 1)
            found = self.values[i_c] == v
            self.counts += np.bincount(i_c[found], minlength=self.values.shape[0])
            v = v[~found]
            if v.shape[0] == 0:
                return
        u, c = np.unique(v, return_counts=True)
        allv = np.concatenate([self.values, u])
        order = np.argsort(allv, kind="stable")
        self.values = allv[order]
        self.counts = np.concatenate([self.counts, c])[order]

    def keep_from(self, floor: float) -> bool:
        """Drop the values below floor; True if any was dropped."""
        k = int(np.searchsorted(self.values, floor, side="left"))
        if k:
            self.values, self.counts = self.values[k:], self.counts[k:]
        return k > 0

    @property
    def size(self) -> int:
        return self.values.shape[0]


class _MedianTable(_CountTable):
    """The exact median of a stream of numbers from the table of its distinct values."""

    def __init__(self, cap: int) -> None:
        super().__init__()
        self.cap = cap

    def add(self, v: np.ndarray) -> None:
        super().add(v)
        if self.size > self.cap:
            raise NotStreamable(f"more than {self.cap} distinct time steps")

    def median(self) -> float:
        """np.median of the values added (the mean of the two middle ones for an even count)."""
        m = int(self.counts.sum())
        cum = np.cumsum(self.counts)
        upper = self.values[np.searchsorted(cum, m // 2 + 1)]  # the value of rank m // 2 (0-based)
        if m % 2:
            return float(upper)
        lower = self.values[np.searchsorted(cum, m // 2)]  # rank m // 2 − 1
        return float(np.mean(np.array([lower, upper])))


class _TopValues(_CountTable):
    """Per gyro axis, the distinct |readings| and their counts, for saturation_levels' rule.
    A quantised gyro has a few thousand distinct readings: all are kept. Past `cap` distinct
    values only those within 10 % of the running top are kept, enough for the rule unless the
    rail stands out from the rest of the signal by more than 2 % of it."""

    KEEP = 0.9

    def __init__(self, cap: int) -> None:
        super().__init__()
        self.top = -np.inf
        self.dropped = False  # readings below KEEP · top were dropped
        self.cap = cap

    def add(self, col: np.ndarray) -> None:
        col = col[np.isfinite(col)]
        if col.shape[0] == 0:
            return
        self.top = max(self.top, float(col.max()))
        if self.dropped:
            keep = col >= self.KEEP * self.top
            col = col[keep]
        super().add(col)
        if self.dropped or self.size > self.cap:
            self.dropped |= self.keep_from(self.KEEP * self.top)
            if self.size > self.cap:
                raise NotStreamable(f"more than {self.cap} distinct gyro readings near the top")

    def level(self, min_repeats: int = 3) -> float:
        """saturation_levels' rule on the table (see there)."""
        if self.size == 0:
            return np.inf
        v, c = self.values, self.counts
        top = float(v[-1])
        thr = top * (1 - 1e-9)
        at_top = int(c[v >= thr].sum())
        if not (top > 0 and at_top >= min_repeats):
            return np.inf
        below = v < thr
        if np.any(below):
            step = top - float(v[below][-1])
        elif not self.dropped:
            step = 0.0
        else:
            raise NotStreamable("the readings below the top are more than 10 % below it")
        band = max(0.02 * top, 5.0 * step)
        if self.dropped and top - band < self.KEEP * top:
            raise NotStreamable("the saturation rule needs readings more than 10 % below the top")
        near = int(c[below & (v >= top - band)].sum())
        return top * (1 - 1e-6) if at_top > near else np.inf


class _StreamClock:
    """One stream's time stamps over the chunks: count, first and last time, the table of its steps."""

    def __init__(self, cap: int) -> None:
        self.n = 0
        self.first = np.nan
        self.last = np.nan
        self.dt = _MedianTable(cap)

    def add(self, t: np.ndarray) -> None:
        if t.shape[0] == 0:
            return
        prev = t[:0] if self.n == 0 else np.array([self.last])
        self.dt.add(np.diff(np.concatenate([prev, t])))
        if self.n == 0:
            self.first = float(t[0])
        self.last = float(t[-1])
        self.n += t.shape[0]

    def bursty(self) -> bool:
        """timebase.is_bursty's rule on the counted steps."""
        if self.n < 10:
            return False
        mean = float(self.last - self.first) / (self.n - 1)
        return mean > 0 and self.dt.median() < BURSTY_RATIO * steady_mean_step(self.dt.values, self.dt.counts, mean)


class StatsAccumulator:
    """LogStats from a first pass over the log's chunks (add each chunk in order, then finish).

    Chunks are LogChunks (types.LogChunk: the IMU samples, the magnetometer samples that attach
    to them, the look-ahead times)."""

    def __init__(self, max_update_hz: float = np.inf, cap: int = 1 << 20) -> None:
        self.max_update_hz = max_update_hz
        self.instants = 0
        self.imu = _StreamClock(cap)
        self.usable = 0
        self.top = [_TopValues(cap) for _ in range(3)]
        self.mag = _StreamClock(cap)
        self.attached = 0
        self.rows = 0

    def add(self, chunk: LogChunk) -> None:
        imu, mag = chunk.imu, chunk.mag
        t = imu.t
        self.instants += int(np.count_nonzero(update_instants(t, self.max_update_hz, chunk.next_t_imu)))
        if t.shape[0]:
            self.imu.add(t)
            self.usable += int(np.count_nonzero(np.isfinite(imu.omega_b).all(axis=1) & np.isfinite(imu.f_b).all(axis=1)))
            with np.errstate(invalid="ignore"):
                a = np.abs(imu.omega_b)
            for k in range(3):
                self.top[k].add(a[:, k])
        if mag is not None and len(mag):
            tm = mag.t
            self.mag.add(tm)
            k = np.searchsorted(t, tm, side="left")
            keep = k < t.shape[0]
            k = k[keep][update_instants(tm[keep], self.max_update_hz, chunk.next_t_mag)]
            self.attached += int(np.count_nonzero(keep))
            if k.shape[0]:
                self.rows += int(np.count_nonzero(np.diff(k))) + 1

    def finish(self) -> LogStats:
        imu = self.imu
        sat = np.array([tv.level() for tv in self.top])
        dt_median = imu.dt.median() if imu.n >= 2 else 1.0
        return LogStats(imu.n, imu.first, imu.last, dt_median, self.usable, sat, self.mag.n, self.attached,
                        self.rows, self.instants, imu.bursty(), self.mag.bursty())
