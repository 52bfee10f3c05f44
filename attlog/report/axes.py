"""Helpers that draw on axes they are given: styles per source, decimation, wrap breaks, bands.

Nothing here creates a figure or touches matplotlib's global state (no pyplot); the figure
functions in :mod:`attlog.report.figures` compose these. All data preparation (decimation,
breaking wrapped angles, spans from flags) is pure, vectorised numpy and usable on its own.
"""
from __future__ import annotations

import os
import zlib
from typing import Any, Callable, Sequence

import numpy as np

#: Default cap on the number of points drawn per line.
DEFAULT_MAX_POINTS = 20000
#: The cap for vector figures (SVG, PDF), whose size grows with every point kept: 2000 per
#: line (min/max-preserving) is still finer than the figure's width in print.
VECTOR_MAX_POINTS = 2000

#: Fixed styles of the sources attlog produces (label shown in legends, colour, width, dash).
SOURCE_STYLES: dict[str, dict[str, Any]] = {
    "gyro": {"label": "gyro integration", "color": "tab:orange", "linewidth": 1.2, "linestyle": "-"},
    "accel+mag": {"label": "accel+mag", "color": "tab:green", "linewidth": 1.0, "linestyle": "-"},
    "ekf": {"label": "EKF", "color": "tab:blue", "linewidth": 1.5, "linestyle": "-"},
    "reference": {"label": "reference", "color": "black", "linewidth": 0.9, "linestyle": "--"},
    "truth": {"label": "truth", "color": "black", "linewidth": 0.9, "linestyle": "--"},
}

_ALIASES = {
    "gyro integration": "gyro",
    "gyro_integration": "gyro",
    "gyro-integration": "gyro",
    "accel_mag": "accel+mag",
    "accelmag": "accel+mag",
    "accel-mag": "accel+mag",
    "wahba": "accel+mag",
    "ref": "reference",
}

# Colours for sources without a fixed style; chosen from the name so a source keeps its colour
# across figures and runs.
_EXTRA_COLORS = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")

#: Colour of shaded spans (e.g. samples where the accelerometer gate rejected the measurement).
SPAN_COLOR = "tab:red"


def source_style(source: str) -> dict[str, Any]:
    """Line style (label, color, linewidth, linestyle) of a track source, consistent everywhere.

    "gyro" → "gyro integration", "accel+mag", "ekf" → "EKF"; "reference" and "truth" are thin
    black dashed lines; any other name keeps its own label and gets a colour derived from it.
    """
    key = source.strip().lower()
    key = _ALIASES.get(key, key)
    if key in SOURCE_STYLES:
        return dict(SOURCE_STYLES[key])
    color = _EXTRA_COLORS[zlib.crc32(key.encode("utf-8")) % len(_EXTRA_COLORS)]
    return {"label": source, "color": color, "linewidth": 1.0, "linestyle": "-"}


def is_reference_source(source: str) -> bool:
    """True for sources drawn as the reference (thin black dashed): "reference", "truth"."""
    key = _ALIASES.get(source.strip().lower(), source.strip().lower())
    return key in ("reference", "truth")


# --------------------------------------------------------------------------- decimation


def _check_xy(x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 1 or y.shape != x.shape:
        raise ValueError(f"x and y must be 1-D of the same length, got {x.shape} and {y.shape}")
    return x, y


def bucket_size(n: int, max_points: int) -> int:
    """Samples per bucket used by :func:`decimate_minmax` for n samples and a cap of max_points.

    Buckets are consecutive runs of ``bucket_size`` samples from the start (the last one may be
    shorter); there are at most ``max_points // 2`` of them, each drawn as two points.
    """
    if max_points < 2:
        raise ValueError("max_points must be at least 2")
    if n <= max_points:
        return 1
    return -(-n // (max_points // 2))


def _minmax_index(y: np.ndarray, size: int) -> np.ndarray:
    """Indices (into y) of each size-bucket's min and max sample, two per bucket in time order;
    an all-NaN bucket gives its first sample twice."""
    n = y.shape[0]
    nb = -(-n // size)
    pad = nb * size - n
    finite = np.isfinite(y)
    lo_src = np.where(finite, y, np.inf)
    hi_src = np.where(finite, y, -np.inf)
    if pad:
        lo_src = np.concatenate([lo_src, np.full(pad, np.inf)])
        hi_src = np.concatenate([hi_src, np.full(pad, -np.inf)])
    starts = np.arange(nb) * size
    imin = starts + np.argmin(lo_src.reshape(nb, size), axis=1)
    imax = starts + np.argmax(hi_src.reshape(nb, size), axis=1)
    # an all-NaN bucket gives argmin = argmax = its first sample, which is NaN: kept as a gap
    return np.stack([np.minimum(imin, imax), np.maximum(imin, imax)], axis=1).ravel()


def _envelope(lower: np.ndarray, upper: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Each size-bucket's smallest lower and largest upper limit (NaN ignored)."""
    n = lower.shape[0]
    nb = -(-n // size)
    pad = nb * size - n
    lo = np.concatenate([lower, np.full(pad, np.nan)]).reshape(nb, size)
    hi = np.concatenate([upper, np.full(pad, np.nan)]).reshape(nb, size)
    with np.errstate(invalid="ignore"):
        return np.fmin.reduce(lo, axis=1), np.fmax.reduce(hi, axis=1)


def decimate_minmax(x: Any, y: Any, max_points: int = DEFAULT_MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """At most ``max_points`` points of the line (x, y), keeping every bucket's min and max.

    Short lines (n ≤ max_points) come back unchanged (as float copies). Longer ones are cut into
    buckets of :func:`bucket_size` consecutive samples; each bucket contributes its minimum and
    its maximum sample (ignoring NaN), in time order, so spikes stay visible. A bucket that is all
    NaN contributes two NaN points, so long gaps still break the line (gaps shorter than a bucket
    are below the plot's resolution and are not kept).
    """
    x, y = _check_xy(x, y)
    size = bucket_size(x.shape[0], max_points)
    if size == 1:
        return x.copy(), y.copy()
    idx = _minmax_index(y, size)
    return x[idx], y[idx]


def bucket_envelope(
    x: Any, lower: Any, upper: Any, max_points: int = DEFAULT_MAX_POINTS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decimate a band (x, lower, upper) to at most ``max_points`` points, never narrowing it.

    Short bands come back unchanged. Otherwise each bucket (as in :func:`decimate_minmax`) gives
    two points, at its first and last x, both with the bucket's smallest lower and largest upper
    limit (NaN ignored; NaN if the bucket has no finite value).
    """
    x, lower = _check_xy(x, lower)
    _, upper = _check_xy(x, upper)
    n = x.shape[0]
    size = bucket_size(n, max_points)
    if size == 1:
        return x.copy(), lower.copy(), upper.copy()
    lo_b, hi_b = _envelope(lower, upper, size)
    return _bucket_edges(x, size), np.repeat(lo_b, 2), np.repeat(hi_b, 2)


def _bucket_edges(x: np.ndarray, size: int) -> np.ndarray:
    """x at each bucket's first and last sample, interleaved (two per bucket)."""
    n = x.shape[0]
    starts = np.arange(-(-n // size)) * size
    ends = np.minimum(starts + size - 1, n - 1)
    return np.stack([x[starts], x[ends]], axis=1).ravel()


# --------------------------------------------------------------------------- long series in chunks

#: Samples per chunk when a long series is computed and decimated piece by piece.
CHUNK_SAMPLES = 1 << 16


def _chunk_bounds(n: int, size: int, chunk: int = CHUNK_SAMPLES) -> list[tuple[int, int]]:
    """(start, stop) of consecutive chunks of about ``chunk`` samples, each a whole number of
    buckets of ``size`` (only the last may end in a partial bucket)."""
    step = max(size, chunk // size * size)
    return [(a, min(n, a + step)) for a in range(0, n, step)]


def _map_chunks(fn: Any, bounds: list[tuple[int, int]]) -> list[Any]:
    """fn(start, stop) over the chunks, in order; on a few threads when there are many chunks
    (numpy releases the GIL in its loops)."""
    workers = min(4, os.cpu_count() or 1, len(bounds))
    if workers <= 1 or len(bounds) < 4:
        return [fn(a, b) for a, b in bounds]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(lambda ab: fn(*ab), bounds))


def decimate_computed(
    x: Any, compute: Any, max_points: int = DEFAULT_MAX_POINTS
) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`decimate_minmax` of every column of ``compute(start, stop)`` — an (stop − start, k)
    array of values on ``x[start:stop]`` — without ever holding all n rows: the values are
    computed chunk by chunk (whole buckets per chunk, so the result is exactly that of
    decimate_minmax on the full columns). Returns one (x, y) pair per column.

    This is how the figures draw long logs: e.g. the Euler angles of 86 M quaternions are
    computed a few hundred thousand rows at a time and only each bucket's extremes are kept.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"x must be 1-D, got shape {x.shape}")
    n = x.shape[0]
    size = bucket_size(n, max_points)

    def one(a: int, b: int) -> list[tuple[np.ndarray, np.ndarray]]:
        v = np.asarray(compute(a, b), dtype=float)
        if v.ndim != 2 or v.shape[0] != b - a:
            raise ValueError(f"compute({a}, {b}) must return ({b - a}, k) values, got shape {v.shape}")
        cols = [np.ascontiguousarray(v[:, k]) for k in range(v.shape[1])]
        if size == 1:
            return [(np.arange(a, b), c) for c in cols]
        return [(i + a, c[i]) for c, i in ((c, _minmax_index(c, size)) for c in cols)]

    parts = _map_chunks(one, _chunk_bounds(n, size))
    if not parts:
        return []
    out = []
    for k in range(len(parts[0])):
        idx = np.concatenate([p[k][0] for p in parts])
        out.append((x[idx], np.concatenate([p[k][1] for p in parts])))
    return out


def envelope_computed(
    x: Any, compute: Any, max_points: int = DEFAULT_MAX_POINTS
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """A band and its centre line from ``compute(start, stop)`` → (lower, centre, upper) rows,
    chunk by chunk: ((x, lower, upper) as :func:`bucket_envelope`, (x, centre) as
    :func:`decimate_minmax`), identical to those on the full arrays."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    size = bucket_size(n, max_points)

    def one(a: int, b: int) -> tuple[np.ndarray, ...]:
        lo, centre, hi = (np.ascontiguousarray(v, dtype=float) for v in compute(a, b))
        if size == 1:
            return lo, hi, np.arange(a, b), centre
        lo_b, hi_b = _envelope(lo, hi, size)
        i = _minmax_index(centre, size)
        return lo_b, hi_b, i + a, centre[i]

    parts = _map_chunks(one, _chunk_bounds(n, size))
    if not parts:
        empty = np.zeros(0)
        return (empty, empty, empty), (empty, empty)
    lo_b, hi_b, idx, cval = (np.concatenate([p[j] for p in parts]) for j in range(4))
    if size == 1:
        return (x.copy(), lo_b, hi_b), (x.copy(), cval)
    return (_bucket_edges(x, size), np.repeat(lo_b, 2), np.repeat(hi_b, 2)), (x[idx], cval)


def break_wraps(x: Any, y: Any, threshold: float = 180.0) -> tuple[np.ndarray, np.ndarray]:
    """Insert a NaN point wherever y jumps by more than ``threshold`` between neighbours.

    Used for yaw wrapped to (−180, 180]: the line is broken at the wrap instead of drawing a
    vertical stroke across the panel. The NaN point sits at the midpoint of the two x values.
    """
    x, y = _check_xy(x, y)
    if x.shape[0] < 2:
        return x.copy(), y.copy()
    with np.errstate(invalid="ignore"):
        jump = np.abs(np.diff(y)) > threshold
    at = np.flatnonzero(jump) + 1
    if at.size == 0:
        return x.copy(), y.copy()
    xm = 0.5 * (x[at - 1] + x[at])
    return np.insert(x, at, xm), np.insert(y, at, np.nan)


def flag_spans(t: Any, flags: Any, mask: int) -> list[tuple[float, float]]:
    """Time spans (start, end) of consecutive samples whose flags have any bit of ``mask`` set.

    Each span reaches halfway to the neighbouring unflagged samples (so a single flagged sample
    still gets a visible width); at the ends of the log it stops at the first/last time.
    """
    t = np.asarray(t, dtype=float)
    on = (np.asarray(flags).astype(np.int64) & int(mask)) != 0
    if t.ndim != 1 or on.shape != t.shape:
        raise ValueError("t and flags must be 1-D of the same length")
    if not on.any():
        return []
    edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    first = np.flatnonzero(edges == 1)
    last = np.flatnonzero(edges == -1) - 1
    mid = 0.5 * (t[1:] + t[:-1])  # mid[i] lies between t[i] and t[i+1]
    start = t[first].copy()
    inner = first > 0
    start[inner] = mid[first[inner] - 1]
    end = t[last].copy()
    inner = last < t.size - 1
    end[inner] = mid[last[inner]]
    return [(float(a), float(b)) for a, b in zip(start, end)]


# --------------------------------------------------------------------------- drawing


def plot_line(
    ax: Any,
    x: Any,
    y: Any,
    *,
    wrap_deg: float | None = None,
    max_points: int = DEFAULT_MAX_POINTS,
    **style: Any,
) -> Any:
    """Draw one decimated line on ``ax``; with ``wrap_deg`` (e.g. 180) break it at wrap jumps.

    Returns the Line2D. ``style`` goes to ``ax.plot`` (label, color, linewidth, linestyle, ...).
    """
    xd, yd = decimate_minmax(x, y, max_points)
    if wrap_deg is not None:
        xd, yd = break_wraps(xd, yd, wrap_deg)
    (line,) = ax.plot(xd, yd, **style)
    return line


def band_envelope(
    x: Any,
    center: Any,
    sigma: Any,
    *,
    n_sigma: float = 1.0,
    max_points: int = DEFAULT_MAX_POINTS,
    convert: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The decimated band ((x, center − n_sigma·sigma, center + n_sigma·sigma), (x, center)) that
    :func:`plot_band` draws; ``convert`` (e.g. np.degrees) is applied to center and sigma first.
    Long series are converted and decimated chunk by chunk (:func:`envelope_computed`)."""
    x = np.asarray(x, dtype=float)
    center = np.asarray(center)
    sigma = np.asarray(sigma)
    if x.ndim != 1 or center.shape != x.shape or sigma.shape != x.shape:
        raise ValueError(f"x, center and sigma must be 1-D of the same length, got {x.shape}, "
                         f"{center.shape} and {sigma.shape}")

    def rows(a: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = np.asarray(center[a:b], dtype=float)
        s = np.asarray(sigma[a:b], dtype=float)
        if convert is not None:
            c, s = convert(c), convert(s)
        return c - n_sigma * s, c, c + n_sigma * s

    return envelope_computed(x, rows, max_points)


def draw_band(
    ax: Any,
    envelope: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    *,
    max_points: int = DEFAULT_MAX_POINTS,
    color: str = "tab:blue",
    label: str | None = None,
    band_label: str | None = None,
    alpha: float = 0.25,
) -> tuple[Any, Any]:
    """Draw a decimated band (:func:`band_envelope`, or attlog.report.streaming's): the centre line
    and the band (fill_between), each at most max_points (the band never narrowed). Returns
    (Line2D, PolyCollection)."""
    (xb, lob, hib), (xc, yc) = envelope
    xb, lob, hib = bucket_envelope(xb, lob, hib, max_points)
    ok = np.isfinite(lob) & np.isfinite(hib)
    band = ax.fill_between(xb, lob, hib, where=ok, color=color, alpha=alpha, linewidth=0, label=band_label)
    line = plot_line(ax, xc, yc, max_points=max_points, color=color, linewidth=1.3, label=label)
    return line, band


def plot_band(
    ax: Any,
    x: Any,
    center: Any,
    sigma: Any,
    *,
    n_sigma: float = 1.0,
    max_points: int = DEFAULT_MAX_POINTS,
    color: str = "tab:blue",
    label: str | None = None,
    band_label: str | None = None,
    alpha: float = 0.25,
    convert: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[Any, Any]:
    """Draw ``center`` with a ±n_sigma·sigma band (fill_between). Returns (Line2D, PolyCollection).

    ``convert`` (e.g. np.degrees) is applied to center and sigma first. Long series are
    converted and decimated chunk by chunk (:func:`envelope_computed`): no full-length
    temporary arrays."""
    env = band_envelope(x, center, sigma, n_sigma=n_sigma, max_points=max_points, convert=convert)
    return draw_band(ax, env, max_points=max_points, color=color, label=label, band_label=band_label, alpha=alpha)


#: Above this many spans, :func:`shade_spans` draws them as one collection, not one patch each.
MAX_SPAN_PATCHES = 50


def shade_spans(
    ax: Any,
    spans: Sequence[tuple[float, float]],
    *,
    label: str | None = None,
    color: str = SPAN_COLOR,
    alpha: float = 0.15,
) -> list[Any]:
    """Shade each (start, end) time span on ``ax`` over the full height; only the first one
    carries ``label``. Up to MAX_SPAN_PATCHES spans are one ``axvspan`` patch each; more (a
    long log's gate rejections) become a single PolyCollection of the same look, which draws
    in milliseconds instead of seconds. Returns the artists."""
    ordered = [(min(float(a), float(b)), max(float(a), float(b))) for a, b in spans]
    if len(ordered) > MAX_SPAN_PATCHES:
        from matplotlib.collections import PolyCollection  # this module draws on given axes, never imports matplotlib at the top

        verts = [((a, 0.0), (a, 1.0), (b, 1.0), (b, 0.0)) for a, b in ordered]
        coll = PolyCollection(verts, transform=ax.get_xaxis_transform(), facecolors=color, alpha=alpha,
                              linewidths=0, label=label)
        ax.add_collection(coll, autolim=False)
        ax.update_datalim([(min(a for a, _ in ordered), 0.0), (max(b for _, b in ordered), 0.0)], updatey=False)
        ax.autoscale_view(scaley=False)
        return [coll]
    out = []
    for i, (a, b) in enumerate(ordered):
        out.append(ax.axvspan(a, b, color=color, alpha=alpha, linewidth=0, label=label if i == 0 else None))
    return out


def style_axes(ax: Any, ylabel: str, xlabel: str | None = None, title: str | None = None) -> None:
    """Label, grid and tidy an axes."""
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel(xlabel)
    if title:
        ax.set_title(title, fontsize="medium")
    ax.grid(True, linewidth=0.5, alpha=0.6)
    ax.margins(x=0)


def add_legend(ax: Any, **kwargs: Any) -> Any:
    """A legend if anything on ``ax`` has a label; otherwise None."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    kwargs.setdefault("loc", "best")
    kwargs.setdefault("fontsize", "small")
    kwargs.setdefault("framealpha", 0.8)
    return ax.legend(handles, labels, **kwargs)
