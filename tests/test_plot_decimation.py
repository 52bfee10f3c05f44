"""Figures of long logs: values computed and decimated chunk by chunk (on threads) are exactly the
whole-array min/max decimation, the extremes survive, and many shaded spans are one artist."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.geometry.euler import quat_to_euler
from attlog.report import (DEFAULT_MAX_POINTS, bucket_envelope, bucket_size, decimate_minmax, figure_attitude,
                           figure_gyro_calibration)
from attlog.report.axes import CHUNK_SAMPLES, MAX_SPAN_PATCHES, decimate_computed, envelope_computed
from attlog.types import AttitudeTrack, EkfResult

N = 3_000_007  # several chunks, not a whole number of buckets


@pytest.fixture(scope="module")
def big():
    rng = np.random.default_rng(7)
    t = np.arange(N) / 1000.0
    y = np.column_stack([np.sin(t / 50.0), rng.normal(size=N), np.cos(t / 7.0)])
    y[1_234_567, 0] = 9.0   # one-sample spikes, far inside a chunk and next to a chunk edge
    size = bucket_size(N, DEFAULT_MAX_POINTS)
    y[CHUNK_SAMPLES // size * size - 1, 2] = -7.0  # the last sample of the first chunk
    y[2_000_000:2_001_000, 1] = np.nan  # a gap longer than a bucket
    return t, y


def test_chunked_equals_whole_array_and_keeps_extremes(big):
    t, y = big
    assert N > 4 * CHUNK_SAMPLES  # the threaded path
    lines = decimate_computed(t, lambda a, b: y[a:b])
    for k, (xd, yd) in enumerate(lines):
        xw, yw = decimate_minmax(t, y[:, k])
        np.testing.assert_array_equal(xd, xw)
        np.testing.assert_array_equal(yd, yw)
        assert xd.size <= DEFAULT_MAX_POINTS and np.all(np.diff(xd) >= 0)
        assert np.nanmax(yd) == np.nanmax(y[:, k]) and np.nanmin(yd) == np.nanmin(y[:, k])
    assert 9.0 in lines[0][1] and -7.0 in lines[2][1]
    assert np.isnan(lines[1][1]).any()  # the long gap still breaks the line


def test_band_chunked_equals_whole_array(big):
    t, y = big
    c, s = y[:, 0], np.abs(y[:, 2])
    (xb, lo, hi), (xc, yc) = envelope_computed(t, lambda a, b: (c[a:b] - s[a:b], c[a:b], c[a:b] + s[a:b]))
    xw, low, hiw = bucket_envelope(t, c - s, c + s)
    np.testing.assert_array_equal(xb, xw)
    np.testing.assert_array_equal(lo, low)
    np.testing.assert_array_equal(hi, hiw)
    np.testing.assert_array_equal(np.stack([xc, yc]), np.stack(decimate_minmax(t, c)))


def test_short_series_unchanged():
    t = np.linspace(0, 1, 101)
    y = np.column_stack([t, -t])
    (x0, y0), (x1, y1) = decimate_computed(t, lambda a, b: y[a:b])
    np.testing.assert_array_equal(x0, t)
    np.testing.assert_array_equal(y1, -t)
    assert decimate_computed(np.zeros(0), lambda a, b: np.zeros((b - a, 2))) == []


def test_long_figures_keep_the_extremes():
    n = 2_000_000
    t = np.arange(n) / 1000.0
    half = 0.5 * np.column_stack([0.4 * np.sin(t / 30.0), 0.1 * np.cos(t / 11.0), t / 100.0])
    half[777_777, 0] = 0.8  # a roll spike
    cr, sr, cp, sp, cy, sy = (f(half[:, i]) for i in range(3) for f in (np.cos, np.sin))
    q = np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])
    fig = figure_attitude([AttitudeTrack(t, q, "ekf")], gated_spans=[(a, a + 1.0) for a in range(0, 2000, 10)])
    euler = np.degrees(quat_to_euler(q))
    for k, ax in enumerate(fig.get_axes()):
        y = np.asarray(ax.get_lines()[0].get_ydata(), dtype=float)
        assert np.isfinite(y).sum() <= DEFAULT_MAX_POINTS
        assert np.nanmax(y) == pytest.approx(euler[:, k].max(), abs=1e-9)
        assert np.nanmin(y) == pytest.approx(euler[:, k].min(), abs=1e-9)
        assert not ax.patches and len(ax.collections) == 1  # 200 spans: one collection
    texts = {tx.get_text() for tx in fig.get_axes()[0].get_legend().get_texts()}
    assert "accel gate rejected" in texts
    assert 200 > MAX_SPAN_PATCHES

    bias = np.column_stack([np.sin(t / 100.0), np.cos(t / 100.0), t / 2000.0]) * 1e-2
    bias[1_500_000, 1] = 0.05
    sig = np.full((n, 3), 1e-4)
    res = EkfResult(t=t, q_nb=q, bias_b=bias, scale_b=1.0 + bias, sigma_att=sig, sigma_bias=sig, sigma_scale=sig,
                    flags=np.zeros(n, dtype=np.uint16), x_final=np.zeros(10), P_final=np.eye(10))
    fig6 = figure_gyro_calibration(res)
    ax = fig6.get_axes()[1]  # bias y
    y = np.asarray(ax.get_lines()[0].get_ydata(), dtype=float)
    assert y.size <= DEFAULT_MAX_POINTS and y.max() == pytest.approx(np.degrees(0.05), rel=1e-12)
