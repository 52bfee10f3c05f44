"""Tests of attlog.report: figure contents read back from the artists, decimation, saving."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

from attlog.conventions import Q_ENU_NED
from attlog.geometry.euler import euler_to_quat, quat_to_euler
from attlog.geometry.quaternion import quat_multiply
from attlog.report import (
    break_wraps,
    bucket_envelope,
    bucket_size,
    decimate_minmax,
    figure_attitude,
    figure_errors,
    figure_gyro_calibration,
    flag_spans,
    save_figure,
    source_style,
)
from attlog.types import FLAG_GATED, FLAG_MAG_USED, AttitudeTrack, EkfResult


# --------------------------------------------------------------------------- synthetic motion


def _motion(n: int = 2001, rate_hz: float = 100.0):
    """Yaw ramp 30 °/s from 170° (crosses ±180° several times), roll sine, small pitch."""
    t = np.arange(n) / rate_hz
    roll = np.radians(20.0 * np.sin(2 * np.pi * 0.5 * t))
    pitch = np.radians(10.0 * np.cos(2 * np.pi * 0.2 * t))
    yaw = np.radians(170.0 + 30.0 * t)
    q = euler_to_quat(np.stack([roll, pitch, yaw], axis=1))
    return t, q


def _finite_xy(line):
    x = np.asarray(line.get_xdata(), dtype=float)
    y = np.asarray(line.get_ydata(), dtype=float)
    ok = np.isfinite(y)
    return x[ok], y[ok]


def _line(ax, label):
    for ln in ax.get_lines():
        if ln.get_label() == label:
            return ln
    raise AssertionError(f"no line labelled {label!r}; have {[l.get_label() for l in ax.get_lines()]}")


# --------------------------------------------------------------------------- figure_attitude


def test_attitude_lines_equal_quat_to_euler():
    t, q = _motion()
    q_ref = euler_to_quat(quat_to_euler(q) + np.radians([1.0, -0.5, 2.0]))
    tracks = [AttitudeTrack(t, q, "ekf"), AttitudeTrack(t, q_ref, "reference")]
    fig = figure_attitude(tracks, title="synthetic")
    assert isinstance(fig, Figure)
    axes = fig.get_axes()
    assert len(axes) == 3
    for trk, label in ((tracks[0], "EKF"), (tracks[1], "reference")):
        expected = np.degrees(quat_to_euler(trk.q_nb))
        for k, ax in enumerate(axes):
            x, y = _finite_xy(_line(ax, label))
            np.testing.assert_allclose(x, t, rtol=0, atol=0)
            np.testing.assert_allclose(y, expected[:, k], rtol=0, atol=1e-9)
    assert axes[0].get_ylabel().startswith("roll")
    assert axes[1].get_ylabel().startswith("pitch")
    assert axes[2].get_ylabel().startswith("yaw")
    assert "(s)" in axes[2].get_xlabel()
    assert all("°" in ax.get_ylabel() for ax in axes)
    # reference drawn as a thin black dashed line, EKF in its fixed colour
    ref = _line(axes[0], "reference")
    assert ref.get_color() == "black" and ref.get_linestyle() == "--"
    assert ref.get_linewidth() < _line(axes[0], "EKF").get_linewidth()
    legend = axes[0].get_legend()
    assert legend is not None
    assert {tx.get_text() for tx in legend.get_texts()} == {"EKF", "reference"}


def test_yaw_wrap_is_broken_not_drawn():
    t, q = _motion()
    fig = figure_attitude([AttitudeTrack(t, q, "ekf")])
    yaw_line = fig.get_axes()[2].get_lines()[0]
    y = np.asarray(yaw_line.get_ydata(), dtype=float)
    d = np.diff(y)
    assert np.all(np.abs(d[np.isfinite(d)]) <= 180.0)
    yaw = np.degrees(quat_to_euler(q)[:, 2])
    n_wraps = int(np.sum(np.abs(np.diff(yaw)) > 180.0))
    assert n_wraps >= 2  # the synthetic ramp really crosses ±180° (at 180° and 540°)
    assert int(np.sum(np.isnan(y))) == n_wraps
    assert np.all((y[np.isfinite(y)] > -180.0) & (y[np.isfinite(y)] <= 180.0))
    # roll (±20° here) and pitch are not broken
    assert not np.any(np.isnan(fig.get_axes()[0].get_lines()[0].get_ydata()))
    assert not np.any(np.isnan(fig.get_axes()[1].get_lines()[0].get_ydata()))


def test_roll_wrap_of_an_upside_down_board_is_broken_not_drawn():
    """A board upside down rolls about ±180°: the roll line is broken where it wraps (no vertical
    strokes across the panel), one break per wrap, values kept in (−180, 180]."""
    t = np.arange(2000) / 100.0
    roll = np.radians(180.0 + 5.0 * np.sin(2 * np.pi * 0.3 * t))  # wraps every half period
    q = euler_to_quat(np.stack([roll, np.zeros_like(t), np.zeros_like(t)], axis=1))
    fig = figure_attitude([AttitudeTrack(t, q, "ekf")])
    y = np.asarray(fig.get_axes()[0].get_lines()[0].get_ydata(), dtype=float)
    d = np.diff(y)
    assert np.all(np.abs(d[np.isfinite(d)]) <= 180.0)
    n_wraps = int(np.sum(np.abs(np.diff(np.degrees(quat_to_euler(q)[:, 0]))) > 180.0))
    assert n_wraps >= 10 and int(np.sum(np.isnan(y))) == n_wraps


def test_nan_rows_leave_gaps_and_sources_named():
    t, q = _motion(500)
    q_nan = q.copy()
    q_nan[100:120] = np.nan
    fig = figure_attitude(
        [AttitudeTrack(t, q, "gyro"), AttitudeTrack(t, q_nan, "accel+mag"), AttitudeTrack(t, q, "truth")]
    )
    ax_roll = fig.get_axes()[0]
    labels = [ln.get_label() for ln in ax_roll.get_lines()]
    assert labels == ["gyro integration", "accel+mag", "truth"]
    y = np.asarray(_line(ax_roll, "accel+mag").get_ydata(), dtype=float)
    assert np.all(np.isnan(y[100:120])) and np.all(np.isfinite(y[:100])) and np.all(np.isfinite(y[120:]))
    x, yf = _finite_xy(_line(ax_roll, "accel+mag"))
    keep = np.isfinite(q_nan[:, 0])
    np.testing.assert_allclose(yf, np.degrees(quat_to_euler(q[keep]))[:, 0], atol=1e-9)
    truth = _line(ax_roll, "truth")
    assert truth.get_color() == "black" and truth.get_linestyle() == "--"
    # colours are fixed per source, the same in every panel and every figure
    fig2 = figure_attitude([AttitudeTrack(t, q, "accel+mag")])
    c = fig2.get_axes()[1].get_lines()[0].get_color()
    assert c == _line(fig.get_axes()[1], "accel+mag").get_color() == source_style("accel+mag")["color"]


def test_empty_tracks_and_enu_world():
    fig = figure_attitude([])
    assert len(fig.get_axes()) == 3 and fig.get_axes()[0].get_legend() is None
    t, q = _motion(300)
    q_enu = quat_multiply(Q_ENU_NED, q)  # same attitude, expressed in an ENU world
    fig = figure_attitude([AttitudeTrack(t, q_enu, "ekf", world="enu")])
    expected = np.degrees(quat_to_euler(q))
    for k, ax in enumerate(fig.get_axes()):
        _, y = _finite_xy(ax.get_lines()[0])
        d = (y - expected[:, k] + 180.0) % 360.0 - 180.0
        np.testing.assert_allclose(d, 0.0, atol=1e-8)


def test_gated_spans_shaded_and_labelled():
    t, q = _motion(400)
    spans = [(0.5, 0.8), (2.0, 2.5)]
    fig = figure_attitude([AttitudeTrack(t, q, "ekf")], gated_spans=spans)
    for ax in fig.get_axes():
        shaded = [p for p in ax.patches]
        assert len(shaded) == 2
        xs = []
        for p in shaded:
            ext = p.get_path().transformed(p.get_patch_transform()).vertices[:, 0]
            xs.append((float(ext.min()), float(ext.max())))
        xs.sort()
        np.testing.assert_allclose(xs, spans)
    texts = {tx.get_text() for tx in fig.get_axes()[0].get_legend().get_texts()}
    assert "accel gate rejected" in texts and "EKF" in texts


def test_flag_spans():
    t = np.arange(10, dtype=float)
    flags = np.zeros(10, np.uint8)
    flags[[0, 1, 4, 9]] = FLAG_GATED
    flags[6] = FLAG_MAG_USED
    assert flag_spans(t, flags, FLAG_GATED) == [(0.0, 1.5), (3.5, 4.5), (8.5, 9.0)]
    assert flag_spans(t, flags, FLAG_MAG_USED) == [(5.5, 6.5)]
    assert flag_spans(t, np.zeros(10), FLAG_GATED) == []


def test_long_track_is_decimated_in_figure():
    t, q = _motion(60001, rate_hz=1000.0)
    fig = figure_attitude([AttitudeTrack(t, q, "ekf")], max_points=2000)
    for k, ax in enumerate(fig.get_axes()):
        y = np.asarray(ax.get_lines()[0].get_ydata(), dtype=float)
        assert np.sum(np.isfinite(y)) <= 2000
        if k == 2:
            d = np.diff(y)
            assert np.all(np.abs(d[np.isfinite(d)]) <= 180.0)
    roll = np.degrees(quat_to_euler(q)[:, 0])
    _, y = _finite_xy(fig.get_axes()[0].get_lines()[0])
    assert y.max() == pytest.approx(roll.max(), abs=1e-9) and y.min() == pytest.approx(roll.min(), abs=1e-9)


# --------------------------------------------------------------------------- decimation


def test_decimate_keeps_bucket_extremes_and_caps_points():
    rng = np.random.default_rng(1)
    n, cap = 100_003, 1000
    x = np.arange(n) * 0.01
    y = rng.normal(size=n)
    y[54_321] = 50.0  # a one-sample spike
    y[7] = -40.0
    y[30_000:30_500] = np.nan  # a gap longer than a bucket
    xd, yd = decimate_minmax(x, y, cap)
    assert xd.shape == yd.shape and xd.size <= cap
    assert np.all(np.diff(xd) >= 0)
    size = bucket_size(n, cap)
    assert size == -(-n // (cap // 2))
    for s in range(0, n, size):
        seg = y[s : s + size]
        xs = x[s : s + size]
        inside = (xd >= xs[0]) & (xd <= xs[-1])
        if np.all(np.isnan(seg)):
            assert np.all(np.isnan(yd[inside]))
            continue
        vals = yd[inside]
        assert np.nanmax(vals) == np.nanmax(seg) and np.nanmin(vals) == np.nanmin(seg)
        # the points kept are real samples (x and y of the same index)
        for xv, yv in zip(xd[inside], vals):
            i = int(round(xv / 0.01))
            assert y[i] == yv or (np.isnan(y[i]) and np.isnan(yv))
    assert 50.0 in yd and -40.0 in yd
    assert np.any(np.isnan(yd))  # the long gap still breaks the line


def test_decimate_short_is_identity_and_validates():
    x = np.linspace(0, 1, 50)
    y = np.sin(x)
    xd, yd = decimate_minmax(x, y, 100)
    np.testing.assert_array_equal(xd, x)
    np.testing.assert_array_equal(yd, y)
    assert xd is not x
    with pytest.raises(ValueError):
        decimate_minmax(x, y, 1)
    with pytest.raises(ValueError):
        decimate_minmax(x, y[:-1], 100)


def test_bucket_envelope_never_narrows():
    rng = np.random.default_rng(2)
    n = 10_001
    x = np.arange(n, dtype=float)
    c = rng.normal(size=n)
    s = rng.uniform(0.1, 1.0, size=n)
    xb, lo, hi = bucket_envelope(x, c - s, c + s, 200)
    assert xb.size <= 200
    size = bucket_size(n, 200)
    for b, start in enumerate(range(0, n, size)):
        seg = slice(start, start + size)
        assert lo[2 * b] == np.min((c - s)[seg]) and hi[2 * b] == np.max((c + s)[seg])


def test_break_wraps():
    x = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([170.0, 179.0, -179.0, -170.0])
    xb, yb = break_wraps(x, y)
    np.testing.assert_array_equal(xb, [0.0, 1.0, 1.5, 2.0, 3.0])
    assert np.isnan(yb[2]) and yb[3] == -179.0


# --------------------------------------------------------------------------- gyro calibration


def _ekf_result(n: int = 600):
    t = np.arange(n) * 0.01
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    decay = np.exp(-t / 1.5)[:, None]
    bias = np.radians([0.5, -0.3, 0.1]) * (1.0 - decay)
    scale = 1.0 + np.array([0.02, -0.01, 0.005]) * (1.0 - decay)
    sigma_bias = np.radians(0.2) * decay + np.radians(0.01)
    sigma_bias = np.repeat(sigma_bias, 3, axis=1) * np.array([1.0, 2.0, 0.5])
    sigma_scale = np.repeat(0.01 * decay + 1e-4, 3, axis=1)
    return EkfResult(
        t=t, q_nb=q, bias_b=bias, scale_b=scale,
        sigma_att=np.full((n, 3), 0.01), sigma_bias=sigma_bias, sigma_scale=sigma_scale,
        flags=np.zeros(n, np.uint8), x_final=np.zeros(10), P_final=np.eye(10),
    )


def _band_limits(collection, x):
    """Lowest and highest vertex y at each x of a fill_between PolyCollection."""
    verts = np.concatenate([p.vertices for p in collection.get_paths()])
    lo = np.full(x.shape, np.inf)
    hi = np.full(x.shape, -np.inf)
    idx = np.searchsorted(x, verts[:, 0])
    idx = np.clip(idx, 0, x.size - 1)
    on = np.isclose(x[idx], verts[:, 0], rtol=0, atol=1e-12)
    np.minimum.at(lo, idx[on], verts[on, 1])
    np.maximum.at(hi, idx[on], verts[on, 1])
    return lo, hi


def test_gyro_calibration_bands_and_truth():
    res = _ekf_result()
    truth_bias = np.radians([0.5, -0.3, 0.1])
    truth_scale = np.tile([1.02, 0.99, 1.005], (len(res), 1))
    fig = figure_gyro_calibration(res, truth_bias_b=truth_bias, truth_scale_b=truth_scale)
    axes = fig.get_axes()
    assert len(axes) == 6
    for c in range(3):
        ax_b, ax_s = axes[c], axes[3 + c]
        assert "°/s" in ax_b.get_ylabel()
        assert "scale" in ax_s.get_ylabel()
        # estimate line in °/s and as is
        _, yb = _finite_xy(_line(ax_b, "EKF estimate"))
        np.testing.assert_allclose(yb, np.degrees(res.bias_b[:, c]), atol=1e-12)
        _, ys = _finite_xy(_line(ax_s, "EKF estimate"))
        np.testing.assert_allclose(ys, res.scale_b[:, c], atol=1e-15)
        # ±1σ band: sigma_bias converted rad/s → °/s
        assert len(ax_b.collections) == 1
        lo, hi = _band_limits(ax_b.collections[0], res.t)
        b = np.degrees(res.bias_b[:, c])
        sb = np.degrees(res.sigma_bias[:, c])
        np.testing.assert_allclose(lo, b - sb, atol=1e-9)
        np.testing.assert_allclose(hi, b + sb, atol=1e-9)
        lo, hi = _band_limits(ax_s.collections[0], res.t)
        np.testing.assert_allclose(lo, res.scale_b[:, c] - res.sigma_scale[:, c], atol=1e-12)
        np.testing.assert_allclose(hi, res.scale_b[:, c] + res.sigma_scale[:, c], atol=1e-12)
        # truth: dashed black, constant bias spans the log, per-sample scale on result.t
        tb = _line(ax_b, "truth")
        assert tb.get_color() == "black" and tb.get_linestyle() == "--"
        np.testing.assert_allclose(tb.get_ydata(), np.degrees(truth_bias[c]))
        assert tb.get_xdata()[0] == res.t[0] and tb.get_xdata()[-1] == res.t[-1]
        ts = _line(ax_s, "truth")
        np.testing.assert_allclose(ts.get_ydata(), truth_scale[:, c])
    texts = {tx.get_text() for tx in axes[0].get_legend().get_texts()}
    assert {"EKF estimate", "±σ", "truth"} <= texts


def test_gyro_calibration_without_truth_and_bad_truth():
    res = _ekf_result(50)
    fig = figure_gyro_calibration(res)
    assert all(len(ax.get_lines()) == 1 for ax in fig.get_axes())
    with pytest.raises(ValueError):
        figure_gyro_calibration(res, truth_bias_b=np.zeros((10, 3)))


# --------------------------------------------------------------------------- figure_errors


def test_figure_errors_groups():
    t = np.linspace(0, 10, 300)
    errs = {
        "ekf/tilt": 0.5 * np.sin(t),
        "gyro/tilt": 0.1 * t,
        "ekf/heading": np.cos(t),
        "gyro/heading": 0.2 * t,
    }
    fig = figure_errors(t, errs, title="errors")
    axes = fig.get_axes()
    assert len(axes) == 2
    assert axes[0].get_ylabel().startswith("tilt") and axes[1].get_ylabel().startswith("heading")
    np.testing.assert_allclose(_line(axes[0], "EKF").get_ydata(), errs["ekf/tilt"])
    np.testing.assert_allclose(_line(axes[1], "gyro integration").get_ydata(), errs["gyro/heading"])
    assert "(s)" in axes[1].get_xlabel()
    fig = figure_errors(t, {"ekf": np.sin(t), "accel+mag": np.cos(t)})
    assert len(fig.get_axes()) == 1 and len(fig.get_axes()[0].get_lines()) == 2
    fig = figure_errors(t, errs, groups={"total": ["ekf/tilt", "ekf/heading"]})
    assert len(fig.get_axes()) == 1
    with pytest.raises(ValueError):
        figure_errors(t, {"ekf": np.zeros(5)})


# --------------------------------------------------------------------------- save_figure


def _small_fig():
    t, q = _motion(200)
    return figure_attitude([AttitudeTrack(t, q, "ekf")])


@pytest.mark.parametrize(
    "name, magic",
    [("a.png", b"\x89PNG\r\n\x1a\n"), ("a.pdf", b"%PDF-"), ("a.svg", None)],
)
def test_save_figure_formats(tmp_path, name, magic):
    out = tmp_path / "sub" / "dir" / name
    ret = save_figure(_small_fig(), out)
    assert ret == out and out.is_file()
    data = out.read_bytes()
    if magic is not None:
        assert data.startswith(magic)
    else:
        assert b"<svg" in data[:2000]
    assert [p.name for p in out.parent.iterdir()] == [name]  # no temp file left


def test_save_figure_fmt_overrides_extension(tmp_path):
    out = tmp_path / "plot.bin"
    save_figure(_small_fig(), out, fmt="PNG")
    assert out.read_bytes().startswith(b"\x89PNG")
    with pytest.raises(ValueError):
        save_figure(_small_fig(), tmp_path / "plot.xyz")
    with pytest.raises(ValueError):
        save_figure(_small_fig(), tmp_path / "plot.png", fmt="tiff")


def test_save_figure_failure_leaves_nothing(tmp_path, monkeypatch):
    fig = _small_fig()

    def boom(*args, **kwargs):
        fh = args[0]
        fh.write(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", boom)
    with pytest.raises(RuntimeError):
        save_figure(fig, tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == []
    # an existing file is left untouched
    old = tmp_path / "y.png"
    old.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        save_figure(fig, old)
    assert old.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["y.png"]


# --------------------------------------------------------------------------- isolation


def test_report_imports_no_io_pandas_or_pyplot():
    code = (
        "import sys, attlog.report, attlog.report.figures, attlog.report.axes\n"
        "bad = [m for m in ('pandas', 'attlog.io', 'matplotlib.pyplot') if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    env = dict(os.environ)
    env.pop("MPLBACKEND", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == ""


# --------------------------------------------------------------------------- layout


def _drawn_texts(fig: Figure) -> list:
    """(text, its window extent, the axes it belongs to or None) of every text drawn on fig: the
    suptitle, and each panel's titles, axis labels, drawn tick labels and legend entries."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    out = [(fig._suptitle, None)] if fig._suptitle is not None else []
    for ax in fig.get_axes():
        mine = [ax.title, ax._left_title, ax._right_title, ax.xaxis.label, ax.yaxis.label]
        for axis in (ax.xaxis, ax.yaxis):  # the labels of the ticks inside the view only
            lo, hi = sorted(axis.get_view_interval())
            span = 1e-9 * (hi - lo)
            mine += [lab for loc, lab in zip(axis.get_majorticklocs(), axis.get_majorticklabels())
                     if lo - span <= loc <= hi + span]
        if ax.get_legend() is not None:
            mine += ax.get_legend().get_texts()
        out += [(tx, ax) for tx in mine]
    return [(tx, tx.get_window_extent(r), ax) for tx, ax in out if tx.get_visible() and tx.get_text().strip()]


@pytest.mark.parametrize("figsize", [(10.0, 7.0), (16.0, 9.0), (8.0, 6.0), (6.0, 4.5)])
@pytest.mark.parametrize("which", ["attitude", "calibration", "errors"])
def test_every_text_fits_the_figure_and_covers_no_other_panel(which, figsize):
    """Fixed margins, no layout engine: the suptitle, legend, titles, labels and tick labels of
    each run figure lie inside the canvas and over no panel but their own; the suptitle
    overlaps no other text."""
    t, q = _motion(3001)
    res = _ekf_result(400)
    title = "a_fairly_long_flight_name_2026-12-20: attitude by source (paper Fig. 5)"
    if which == "attitude":
        tracks = [AttitudeTrack(t, q, "gyro"), AttitudeTrack(t, q, "accel+mag"), AttitudeTrack(t, q, "ekf"),
                  AttitudeTrack(t, q, "ekf smoothed"), AttitudeTrack(t, q, "reference")]
        fig = figure_attitude(tracks, title=title, gated_spans=[(1.0, 2.0)], figsize=figsize)
    elif which == "calibration":
        fig = figure_gyro_calibration(res, truth_bias_b=np.radians([0.5, -0.3, 0.1]), truth_scale_b=[1.02, 0.99, 1.0],
                                      title=title, figsize=figsize)
    else:
        fig = figure_errors(res.t, {"ekf/tilt": np.full(len(res), 1234.5), "gyro/heading": np.linspace(0, 1e3, len(res))},
                            title=title)
    assert fig.get_layout_engine() is None  # one draw per save
    W, H = fig.bbox.width, fig.bbox.height
    texts = _drawn_texts(fig)
    assert len(texts) > 20
    panels = [(ax, ax.get_window_extent()) for ax in fig.get_axes()]
    suptitle = fig._suptitle
    assert suptitle is not None and suptitle.get_text() == title
    for tx, bb, own in texts:
        name = repr(tx.get_text())
        assert bb.x0 >= -0.5 and bb.y0 >= -0.5 and bb.x1 <= W + 0.5 and bb.y1 <= H + 0.5, (name, bb, W, H)
        for ax, pb in panels:
            if ax is not own:
                assert not bb.overlaps(pb), (name, "over another panel")
        if tx is not suptitle and suptitle is not None:
            assert not bb.overlaps(suptitle.get_window_extent()), (name, "under the suptitle")


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_vector_figures_stay_small_whatever_the_log_length(paper_flight_300s, tmp_path, fmt):
    """A vector figure keeps every point it is given, so the run's figures are drawn with at
    most VECTOR_MAX_POINTS a line (min/max-preserving, a band never narrowed): on 30 000 samples
    each line and band has at most that many points (plus its wrap breaks), and each file is
    under 1 MB; a PNG keeps the finer DEFAULT_MAX_POINTS."""
    from attlog.pipeline import estimate
    from attlog.pipeline.figures import figure_sink
    from attlog.report.axes import DEFAULT_MAX_POINTS, VECTOR_MAX_POINTS

    est = estimate(paper_flight_300s.log)
    sink = figure_sink(est)
    paths = sink.draw(tmp_path, "f", fmt)
    assert len(paths) == 2
    for p in paths:
        assert os.path.getsize(p) < 1_000_000, (p, os.path.getsize(p))
    for max_points in (VECTOR_MAX_POINTS, None):
        cap = max_points or DEFAULT_MAX_POINTS
        figs = sink.figures("f", max_points=max_points)
        longest = 0
        for fig in figs:
            for ax in fig.get_axes():
                for line in ax.get_lines():
                    n = np.count_nonzero(np.isfinite(np.asarray(line.get_ydata(), dtype=float)))
                    longest = max(longest, n)
                    assert n <= cap + 2, n
                for coll in ax.collections:
                    for path in coll.get_paths():
                        assert len(path.vertices) <= 2 * cap + 10, len(path.vertices)
        if max_points:
            assert longest > VECTOR_MAX_POINTS // 2  # the lines are really decimated to the cap, not emptied
        else:
            assert longest > VECTOR_MAX_POINTS  # the PNG keeps more than the vector cap
