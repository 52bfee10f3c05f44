"""One function per figure of the paper, each returning a new matplotlib ``Figure``.

Figures are built with ``matplotlib.figure.Figure`` directly (no pyplot), so nothing global is
touched: no backend is selected, no window opens, nothing accumulates in pyplot's registry.
Angles are drawn in degrees, rates in °/s, time in s (docs/conventions.md).

- :func:`figure_attitude` — paper Fig. 5 (and 7, 8): roll, pitch, yaw of several sources.
- :func:`figure_gyro_calibration` — paper Fig. 6: gyro biases and scale factors with ±σ.
- :func:`figure_errors` — error of each source against a reference over time.
- :func:`save_figure` — atomic PNG/SVG/PDF writer.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from ..atomic import new_temporary, release_temporary
from ..conventions import Q_ENU_NED
from ..errors import AttlogError
from ..geometry.euler import quat_to_euler
from ..geometry.quaternion import quat_conj, quat_multiply, quat_normalize
from ..types import AttitudeTrack, EkfResult
from .axes import (
    DEFAULT_MAX_POINTS,
    add_legend,
    band_envelope,
    decimate_computed,
    draw_band,
    is_reference_source,
    plot_line,
    shade_spans,
    source_style,
    style_axes,
)
from .streaming import CalibrationBands, DecimatedTrack

FIGSIZE = (10.0, 7.0)
DPI = 120
TIME_LABEL = "time (s)"
AXIS_NAMES = ("x", "y", "z")
_FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}


#: Margins around the panels, in inches (left, right, bottom, top): room for the y tick labels
#: and label, the x label, the suptitle.
MARGINS_IN = (0.95, 0.2, 0.55, 0.45)


def _new_figure(nrows: int, ncols: int, *, figsize: tuple[float, float] = FIGSIZE, dpi: int = DPI,
                top_in: float = MARGINS_IN[3], hspace_in: float = 0.15,
                wspace_in: float = 0.9) -> tuple[Figure, np.ndarray]:
    """A figure of nrows × ncols panels sharing x, laid out by fixed margins in inches (top_in
    above the panels, hspace_in / wspace_in between them) whatever its size: no layout engine,
    whose text measurements would draw the figure twice for each save."""
    fig = Figure(figsize=figsize, dpi=dpi)
    w, h = figsize
    left, right, bottom, _ = MARGINS_IN
    span_w, span_h = w - left - right, h - bottom - top_in
    ax_w = (span_w - (ncols - 1) * wspace_in) / ncols
    ax_h = (span_h - (nrows - 1) * hspace_in) / nrows
    if ax_w <= 0 or ax_h <= 0:
        raise ValueError(f"a figure of {w:g} × {h:g} in is too small for {nrows} × {ncols} panels")
    grid = dict(left=left / w, right=1.0 - right / w, bottom=bottom / h, top=1.0 - top_in / h,
                wspace=wspace_in / ax_w, hspace=hspace_in / ax_h)
    axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False, gridspec_kw=grid)
    return fig, axes


def attitude_deg(track: AttitudeTrack) -> np.ndarray:
    """(n, 3) [roll φ, pitch θ, yaw ψ] in degrees of a track, yaw in (−180, 180].

    The quaternions are normalised first; NaN (or zero) rows give NaN rows. A track whose world
    is "enu" is turned into NED first (q_nb = q_ned_enu ⊗ q_enu_b) so that its angles are the
    aerospace ones of every other track.
    """
    return _euler_deg(track.q_nb, track.world)


def _euler_deg(q_nb: np.ndarray, world: str) -> np.ndarray:
    q = quat_normalize(q_nb)
    if world == "enu":
        q = quat_multiply(quat_conj(Q_ENU_NED), q)
    return np.degrees(quat_to_euler(q))


def attitude_lines(track: AttitudeTrack, max_points: int = DEFAULT_MAX_POINTS) -> list[tuple[np.ndarray, np.ndarray]]:
    """(x, y) of roll, pitch, yaw in degrees, decimated as figure_attitude draws them: the Euler
    angles are computed chunk by chunk and only each bucket's extremes kept (long logs: no
    (n, 3) array)."""
    return decimate_computed(track.t, lambda a, b, q=track.q_nb, w=track.world: _euler_deg(q[a:b], w), max_points)


def figure_attitude(
    tracks: Sequence[AttitudeTrack | DecimatedTrack],
    *,
    title: str = "",
    gated_spans: Sequence[tuple[float, float]] = (),
    gated_label: str = "accel gate rejected",
    max_points: int = DEFAULT_MAX_POINTS,
    figsize: tuple[float, float] = FIGSIZE,
) -> Figure:
    """Paper Fig. 5: roll φ, pitch θ, yaw ψ (degrees) vs time, one line per track (figsize in inches).

    Sources get fixed styles (:func:`attlog.report.axes.source_style`): "gyro" is labelled
    "gyro integration"; "reference"/"truth" are thin black dashed lines drawn on top. Roll and
    yaw stay wrapped to (−180, 180] and their lines are broken (NaN point) where they jump by
    more than 180° (a board upside down rolls about ±180°), so a wrap draws no vertical stroke. NaN rows of a track leave gaps. ``gated_spans``
    (start, end) in s are shaded on every panel, labelled ``gated_label`` once. Each line has at
    most ``max_points`` points (min/max-preserving decimation) plus its wrap breaks. A
    :class:`~attlog.report.streaming.DecimatedTrack` brings its lines already decimated (a log
    seen chunk by chunk).
    """
    fig, axes2d = _new_figure(3, 1, figsize=figsize, top_in=0.8)  # the suptitle, then the legend's rows
    axes = axes2d[:, 0]
    names = ("roll φ (°)", "pitch θ (°)", "yaw ψ (°)")
    if gated_spans:
        for ax in axes:
            shade_spans(ax, gated_spans, label=gated_label)
    for track in tracks:
        if isinstance(track, DecimatedTrack):
            lines = track.lines
            if not lines or lines[0][0].shape[0] == 0:
                continue
        elif len(track) == 0:
            continue
        else:
            lines = attitude_lines(track, max_points)
        style = source_style(track.source)
        ref = is_reference_source(track.source)
        for k, ax in enumerate(axes):
            plot_line(
                ax,
                *lines[k],
                wrap_deg=180.0 if k != 1 else None,  # roll and yaw wrap at ±180°, pitch never
                max_points=max_points,
                zorder=3 if ref else 2,
                **style,
            )
    for k, ax in enumerate(axes):
        style_axes(ax, names[k], xlabel=TIME_LABEL if k == 2 else None)
    axes[2].set_ylim(-185.0, 185.0)
    axes[2].set_yticks(np.arange(-180.0, 181.0, 90.0))
    # the legend in rows above the panels, as many entries a row as fit the width (an entry is
    # about 0.55 in of handle and padding plus 0.065 in a character at the legend's size)
    labels = axes[0].get_legend_handles_labels()[1]
    if labels:
        span = figsize[0] - MARGINS_IN[0] - MARGINS_IN[1]
        entry = 0.55 + 0.065 * max(len(label) for label in labels)
        ncols = max(1, min(len(labels), int(span // entry)))
        rows = -(-len(labels) // ncols)
        fig.subplots_adjust(top=1.0 - (0.55 + 0.25 * rows) / figsize[1])
        add_legend(axes[0], loc="lower left", bbox_to_anchor=(0.0, 1.01), ncols=ncols, borderaxespad=0.0,
                   frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def _truth_series(
    t: np.ndarray, truth_t: Any, truth: Any, what: str
) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, (m, 3)) of a truth given as constant (3,) or per-sample (m, 3) on truth_t or t."""
    if truth is None:
        return None
    a = np.asarray(truth, dtype=float)
    if a.ndim == 1:
        if a.shape != (3,):
            raise ValueError(f"{what} must have shape (3,) or (m, 3), got {a.shape}")
        tt = np.asarray([t[0], t[-1]], dtype=float) if truth_t is None else np.asarray(truth_t, dtype=float)
        return tt, np.broadcast_to(a, (tt.shape[0], 3))
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{what} must have shape (3,) or (m, 3), got {a.shape}")
    tt = t if truth_t is None else np.asarray(truth_t, dtype=float)
    if tt.ndim != 1 or tt.shape[0] != a.shape[0]:
        raise ValueError(f"{what}: {a.shape[0]} rows for {tt.shape[0]} truth times")
    return tt, a


def calibration_bands(result: EkfResult, *, n_sigma: float = 1.0,
                      max_points: int = DEFAULT_MAX_POINTS) -> CalibrationBands:
    """Fig. 6's bands of an EkfResult (bias in °/s, scale), decimated as figure_gyro_calibration
    draws them."""
    t = np.asarray(result.t, dtype=float)
    bands = {}
    for r, (est, sig, to_deg) in enumerate(((np.asarray(result.bias_b), np.asarray(result.sigma_bias), True),
                                            (np.asarray(result.scale_b), np.asarray(result.sigma_scale), False))):
        for c in range(3):
            # converted to °/s chunk by chunk inside band_envelope (long logs: no full copies)
            bands[(r, c)] = band_envelope(t, est[:, c], sig[:, c], n_sigma=n_sigma, max_points=max_points,
                                          convert=np.degrees if to_deg else None)
    return CalibrationBands(bands, float(t[0]) if t.size else 0.0, float(t[-1]) if t.size else 0.0)


def figure_gyro_calibration(
    result: EkfResult | CalibrationBands,
    *,
    truth_t: Any = None,
    truth_bias_b: Any = None,
    truth_scale_b: Any = None,
    title: str = "",
    n_sigma: float = 1.0,
    max_points: int = DEFAULT_MAX_POINTS,
    figsize: tuple[float, float] = FIGSIZE,
) -> Figure:
    """Paper Fig. 6: gyro bias (°/s, top row) and scale factor (bottom row) per body axis x, y, z
    (figsize in inches).

    Each panel shows the EKF estimate with a ±n_sigma·σ band (``fill_between``; sigma_bias is
    converted from rad/s to °/s like the bias). Truth, when given, is a thin black dashed line:
    ``truth_bias_b`` in rad/s and ``truth_scale_b`` either constant (3,) — drawn over the whole
    log — or per-sample (m, 3) on ``truth_t`` (default: the result's times, then m = n).
    ``result`` may also be the bands already decimated (:func:`calibration_bands`, or a log
    seen chunk by chunk; per-sample truth then needs truth_t).
    """
    bands = result if isinstance(result, CalibrationBands) else calibration_bands(result, n_sigma=n_sigma,
                                                                                   max_points=max_points)
    t = np.asarray(result.t, dtype=float) if isinstance(result, EkfResult) else np.array([bands.t0, bands.t1])
    fig, axes = _new_figure(2, 3, figsize=figsize, top_in=0.7, hspace_in=0.4)  # room for each panel's title
    ref_style = source_style("truth")
    ekf_color = source_style("ekf")["color"]
    band_name = "±σ" if n_sigma == 1.0 else f"±{n_sigma:g}σ"
    rows = (
        (_truth_series(t, truth_t, truth_bias_b, "truth_bias_b"), True, "bias {ax} (°/s)"),
        (_truth_series(t, truth_t, truth_scale_b, "truth_scale_b"), False, "scale factor {ax} (–)"),
    )
    for r, (truth, to_deg, ylabel) in enumerate(rows):
        for c in range(3):
            ax = axes[r, c]
            env = bands.bands.get((r, c))
            if env is not None and env[1][0].size:
                draw_band(ax, env, max_points=max_points, color=ekf_color, label="EKF estimate", band_label=band_name)
            if truth is not None:
                tt, tv = truth
                vals = np.degrees(tv[:, c]) if to_deg else tv[:, c]
                plot_line(ax, tt, vals, max_points=max_points, zorder=3, **ref_style)
            style_axes(
                ax, ylabel.format(ax=AXIS_NAMES[c]),
                xlabel=TIME_LABEL if r == 1 else None,
                title=f"{'bias' if r == 0 else 'scale factor'} {AXIS_NAMES[c]}",
            )
            ax.ticklabel_format(axis="y", useOffset=False)
    add_legend(axes[0, 0])
    if title:
        fig.suptitle(title)
    return fig


def _group_errors(
    errors_deg: Mapping[str, Any], groups: Mapping[str, Sequence[str]] | None, default_group: str
) -> dict[str, list[tuple[str, str]]]:
    """group → [(key, source label)]."""
    out: dict[str, list[tuple[str, str]]] = {}
    if groups is not None:
        for g, keys in groups.items():
            for key in keys:
                if key not in errors_deg:
                    raise KeyError(f"groups[{g!r}] names unknown series {key!r}")
                src = key.split("/", 1)[0] if "/" in key else key
                out.setdefault(g, []).append((key, src))
        return out
    for key in errors_deg:
        if "/" in key:
            src, g = key.split("/", 1)
        else:
            src, g = key, default_group
        out.setdefault(g, []).append((key, src))
    return out


def figure_errors(
    t: Any,
    errors_deg: Mapping[str, Any],
    *,
    groups: Mapping[str, Sequence[str]] | None = None,
    title: str = "",
    ylabel: str = "error (°)",
    max_points: int = DEFAULT_MAX_POINTS,
) -> Figure:
    """Error (degrees) of each source against a reference over time, one panel per group.

    ``errors_deg`` maps a name to an (n,) array on the times ``t``. Names "source/quantity"
    (e.g. "ekf/tilt", "gyro/heading") are grouped by quantity, one panel each, one line per
    source styled like the source; plain names all go on one panel. ``groups`` (panel title →
    names) overrides the grouping.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ValueError("t must be 1-D")
    for key, v in errors_deg.items():
        if np.shape(v) != t.shape:
            raise ValueError(f"errors_deg[{key!r}] has shape {np.shape(v)}, expected {t.shape}")
    grouped = _group_errors(errors_deg, groups, "")
    n = max(1, len(grouped))
    figsize = FIGSIZE if n > 1 else (FIGSIZE[0], 4.0)
    fig, axes2d = _new_figure(n, 1, figsize=figsize)
    axes = axes2d[:, 0]
    for i, (g, members) in enumerate(grouped.items()):
        ax = axes[i]
        for key, src in members:
            style = source_style(src)
            plot_line(ax, t, np.asarray(errors_deg[key], dtype=float), max_points=max_points, **style)
        lab = f"{g} {ylabel}" if g else ylabel
        style_axes(ax, lab)
        add_legend(ax, loc="upper right")
    for ax in axes[len(grouped):]:
        style_axes(ax, ylabel)
    style_axes(axes[-1], axes[-1].get_ylabel(), xlabel=TIME_LABEL)
    if title:
        fig.suptitle(title)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike[str], *, fmt: str | None = None, dpi: float | None = None) -> Path:
    """Write ``fig`` to ``path`` as PNG, SVG or PDF (from ``fmt`` or the extension), atomically.

    The figure goes to a temporary file in the target's directory (created if missing) which then
    replaces ``path`` (``os.replace``): a reader never sees a half-written file, and if saving
    fails the temporary file is removed and an existing ``path`` is left untouched. Returns path.
    """
    path = Path(path)
    if fmt is None:
        fmt = _FORMATS.get(path.suffix.lower())
        if fmt is None:
            raise ValueError(f"cannot tell the figure format from {path.name!r}; use .png, .svg, .pdf or fmt=")
    else:
        fmt = fmt.lower().lstrip(".")
        if fmt not in _FORMATS.values():
            raise ValueError(f"unsupported figure format {fmt!r}; use png, svg or pdf")
    try:
        _make_parent(path)
        try:
            mode = path.stat().st_mode & 0o777
        except FileNotFoundError:
            mode = 0o644
        tmp = new_temporary(path)  # .NAME.HOST-PID.RANDOM.tmp: a killed run's is removed by the next
    except OSError as exc:
        raise AttlogError(f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        with open(tmp, "wb") as fh:
            fig.savefig(fh, format=fmt, dpi=dpi if dpi is not None else fig.dpi)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise AttlogError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise
    finally:
        release_temporary(tmp)
    return path


def _make_parent(path: Path) -> None:
    """Create ``path``'s directory; an OSError saying which ancestor is a file, if one is."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        anc = path.parent
        while anc != anc.parent and not anc.exists():
            anc = anc.parent
        raise NotADirectoryError(0, f"{anc} is not a directory") from None
