"""Figure data of a log seen chunk by chunk: each line is min/max-decimated as its chunks arrive
(the buckets of :func:`attlog.report.axes.bucket_size` over the whole line, the partial bucket at
a chunk's end carried to the next), so the figures of a 24-hour log never need its arrays. The
results are exactly those of :func:`~attlog.report.axes.decimate_computed`,
:func:`~attlog.report.axes.envelope_computed` and :func:`~attlog.report.axes.flag_spans` on the
whole arrays (tests/test_streaming.py)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .axes import DEFAULT_MAX_POINTS, _envelope, _minmax_index, bucket_size


class LineDecimator:
    """decimate_computed of k columns on a line of n samples, fed in consecutive pieces."""

    def __init__(self, n: int, ncols: int, max_points: int = DEFAULT_MAX_POINTS) -> None:
        self.size = bucket_size(n, max_points)
        self.ncols = ncols
        self._x = np.zeros(0)
        self._v = np.zeros((0, ncols))
        self._xs: list[list[np.ndarray]] = [[] for _ in range(ncols)]
        self._ys: list[list[np.ndarray]] = [[] for _ in range(ncols)]

    def add(self, x: np.ndarray, values: np.ndarray) -> None:
        """The next samples: x (m,), values (m, k)."""
        x = np.concatenate([self._x, np.asarray(x, dtype=float)])
        v = np.concatenate([self._v, np.asarray(values, dtype=float).reshape(-1, self.ncols)])
        whole = x.shape[0] // self.size * self.size
        self._take(x[:whole], v[:whole])
        self._x, self._v = x[whole:], v[whole:]

    def _take(self, x: np.ndarray, v: np.ndarray) -> None:
        if x.shape[0] == 0:
            return
        for k in range(self.ncols):
            c = np.ascontiguousarray(v[:, k])
            if self.size == 1:
                self._xs[k].append(x)
                self._ys[k].append(c)
            else:
                i = _minmax_index(c, self.size)
                self._xs[k].append(x[i])
                self._ys[k].append(c[i])

    def lines(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(x, y) per column, once every sample has been added."""
        self._take(self._x, self._v)
        self._x, self._v = np.zeros(0), np.zeros((0, self.ncols))
        e = np.zeros(0)
        return [(np.concatenate(xs) if xs else e, np.concatenate(ys) if ys else e) for xs, ys in zip(self._xs, self._ys)]


class EnvelopeDecimator:
    """envelope_computed on a band of n samples, fed in consecutive pieces of (lower, centre, upper)."""

    def __init__(self, n: int, max_points: int = DEFAULT_MAX_POINTS) -> None:
        self.size = bucket_size(n, max_points)
        self._buf = [np.zeros(0) for _ in range(4)]  # x, lower, centre, upper of the partial bucket
        self._parts: list[tuple[np.ndarray, ...]] = []

    def add(self, x: np.ndarray, lower: np.ndarray, centre: np.ndarray, upper: np.ndarray) -> None:
        cols = [np.concatenate([b, np.asarray(a, dtype=float)]) for b, a in zip(self._buf, (x, lower, centre, upper))]
        whole = cols[0].shape[0] // self.size * self.size
        self._take([c[:whole] for c in cols])
        self._buf = [c[whole:] for c in cols]

    def _take(self, cols: list[np.ndarray]) -> None:
        x, lo, centre, hi = cols
        if x.shape[0] == 0:
            return
        if self.size == 1:
            self._parts.append((x, lo, hi, x, centre))
            return
        lo_b, hi_b = _envelope(lo, hi, self.size)
        starts = np.arange(lo_b.shape[0]) * self.size
        ends = np.minimum(starts + self.size - 1, x.shape[0] - 1)
        i = _minmax_index(centre, self.size)
        self._parts.append((np.stack([x[starts], x[ends]], axis=1).ravel(), np.repeat(lo_b, 2), np.repeat(hi_b, 2),
                            x[i], centre[i]))

    def envelope(self) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """((x, lower, upper), (x, centre)) as envelope_computed, once every sample has been added."""
        self._take(self._buf)
        self._buf = [np.zeros(0) for _ in range(4)]
        if not self._parts:
            e = np.zeros(0)
            return (e, e, e), (e, e)
        xb, lo, hi, xc, yc = (np.concatenate([p[j] for p in self._parts]) for j in range(5))
        return (xb, lo, hi), (xc, yc)


class SpanAccumulator:
    """flag_spans(t, on, 1) of a flag series fed in consecutive pieces: a sample's span edges
    are decided once its successor is known, so the last sample of each piece is held back."""

    def __init__(self) -> None:
        self.spans: list[tuple[float, float]] = []
        self._prev: tuple[float, bool] | None = None  # the sample before the held one (None: none yet)
        self._held: tuple[float, bool] | None = None
        self._start: float | None = None

    def _edges(self, t: np.ndarray, on: np.ndarray, upto: int) -> None:
        """Decide the span edges at samples 0..upto−1 of (t, on); sample 0 follows _prev."""
        p_on = np.concatenate([[self._prev[1] if self._prev else False], on[:-1]])
        p_t = np.concatenate([[self._prev[0] if self._prev else np.nan], t[:-1]])
        n_t = np.concatenate([t[1:], [np.nan]])
        n_on = np.concatenate([on[1:], [False]])
        starts = np.flatnonzero(on[:upto] & ~p_on[:upto])
        ends = np.flatnonzero(on[:upto] & ~n_on[:upto])
        for i, kind in sorted([(int(i), 0) for i in starts] + [(int(i), 1) for i in ends]):
            if kind == 0:
                self._start = float(t[i]) if np.isnan(p_t[i]) else float(0.5 * (p_t[i] + t[i]))
            else:
                end = float(t[i]) if np.isnan(n_t[i]) else float(0.5 * (t[i] + n_t[i]))
                self.spans.append((self._start if self._start is not None else float(t[i]), end))
                self._start = None

    def add(self, t: np.ndarray, on: np.ndarray) -> None:
        t = np.asarray(t, dtype=float)
        on = np.asarray(on, dtype=bool)
        if t.shape[0] == 0:
            return
        if self._held is not None:
            t = np.concatenate([[self._held[0]], t])
            on = np.concatenate([[self._held[1]], on])
        if t.shape[0] >= 2:
            self._edges(t, on, t.shape[0] - 1)
            self._prev = (float(t[-2]), bool(on[-2]))
        self._held = (float(t[-1]), bool(on[-1]))

    def finish(self) -> list[tuple[float, float]]:
        """The spans, once every sample has been added."""
        if self._held is not None:
            self._edges(np.array([self._held[0]]), np.array([self._held[1]]), 1)
            self._held = None
        return self.spans


@dataclass(frozen=True)
class DecimatedTrack:
    """An attitude source already decimated: (x, y) of roll, pitch and yaw in degrees."""

    source: str
    lines: list[tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class CalibrationBands:
    """Fig. 6's data already decimated: per (row, axis) — rows bias (°/s) and scale — the band
    ((x, lower, upper), (x, centre)); t0, t1 the log's first and last time."""

    bands: dict[tuple[int, int], tuple[tuple[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]]
    t0: float
    t1: float
