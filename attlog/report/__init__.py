"""Plots of attlog's results, one function per figure of the paper (no pyplot, no global state).

Example::

    fig = figure_attitude([ekf_track, gyro_track, reference_track], title="run 1")
    save_figure(fig, "out/attitude.png")
"""
from __future__ import annotations

from .axes import (
    DEFAULT_MAX_POINTS,
    SOURCE_STYLES,
    break_wraps,
    bucket_envelope,
    bucket_size,
    decimate_minmax,
    flag_spans,
    source_style,
)
from .figures import (
    attitude_deg,
    figure_attitude,
    figure_errors,
    figure_gyro_calibration,
    save_figure,
)

__all__ = [
    "DEFAULT_MAX_POINTS",
    "SOURCE_STYLES",
    "attitude_deg",
    "break_wraps",
    "bucket_envelope",
    "bucket_size",
    "decimate_minmax",
    "figure_attitude",
    "figure_errors",
    "figure_gyro_calibration",
    "flag_spans",
    "save_figure",
    "source_style",
]
