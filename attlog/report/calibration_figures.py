"""Figures of `attlog calibrate` (no pyplot, no global state): magnetometer before/after on the
three coordinate planes against the fitted sphere, accelerometer residuals per orientation,
and the Allan deviation of the gyro and accelerometer axes on log-log axes.

Each figure function takes the part of a `CalibrationResult` it draws and returns a
matplotlib Figure; `calibration_report_figures(result, dir, fmt)` writes all that apply.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .axes import add_legend, style_axes
from .figures import save_figure

__all__ = ["calibration_figure_paths", "calibration_report_figures", "figure_accel_residuals", "figure_allan", "figure_mag_calibration"]

_AXES = ("x", "y", "z")
_COLORS = ("tab:red", "tab:green", "tab:blue")
_PLANES = ((0, 1), (0, 2), (1, 2))


def figure_mag_calibration(mag: Any, *, title: str | None = None, max_points: int = 5000) -> Figure:
    """Raw (top row) and calibrated (bottom row) magnetometer samples projected on the xy, xz
    and yz planes. Top: the raw points with the fitted hard-iron centre and the plain sphere
    fit's circle; bottom: the calibrated points with the circle of the calibrated field
    strength about the origin (a perfect calibration puts the outline of the points on it)."""
    raw = np.asarray(mag.samples_raw, dtype=float)
    if raw.shape[0] > max_points:
        raw = raw[:: int(np.ceil(raw.shape[0] / max_points))]
    cal = (raw - mag.offset) @ np.asarray(mag.matrix).T
    fig = Figure(figsize=(12.0, 8.0), dpi=110, layout="tight")
    axes = fig.subplots(2, 3, squeeze=False)
    phi = np.linspace(0.0, 2 * np.pi, 361)
    for j, (a, b) in enumerate(_PLANES):
        ax = axes[0, j]
        ax.plot(raw[:, a], raw[:, b], ".", ms=1.5, color="tab:gray", alpha=0.5, label="raw")
        c, r = mag.sphere_center, mag.sphere_radius
        ax.plot(c[a] + r * np.cos(phi), c[b] + r * np.sin(phi), "-", color="tab:orange", lw=1.2,
                label=f"sphere fit (r {r:.1f}, rms {mag.sphere_residual_ut:.2f})")
        ax.plot([mag.offset[a]], [mag.offset[b]], "+", color="tab:red", ms=10, mew=2, label="hard iron")
        ax.set_aspect("equal", adjustable="datalim")
        style_axes(ax, f"{_AXES[b]} (µT)", xlabel=f"{_AXES[a]} (µT)", title=f"raw, {_AXES[a]}{_AXES[b]} plane")
        ax = axes[1, j]
        ax.plot(cal[:, a], cal[:, b], ".", ms=1.5, color="tab:blue", alpha=0.5, label="calibrated")
        r = mag.field_ut
        ax.plot(r * np.cos(phi), r * np.sin(phi), "-", color="black", lw=1.2,
                label=f"fitted sphere (r {r:.1f}, rms {mag.residual_ut:.2f})")
        ax.set_aspect("equal", adjustable="datalim")
        style_axes(ax, f"{_AXES[b]} (µT)", xlabel=f"{_AXES[a]} (µT)", title=f"calibrated, {_AXES[a]}{_AXES[b]} plane")
    add_legend(axes[0, 0], loc="upper right", fontsize="small")
    add_legend(axes[1, 0], loc="upper right", fontsize="small")
    fig.suptitle(title or f"magnetometer: ‖m‖ std {mag.norm_std_before:.2f} → {mag.norm_std_after:.2f} µT, "
                          f"coverage {mag.coverage:.0%}")
    return fig


def figure_accel_residuals(accel: Any, *, title: str | None = None) -> Figure:
    """‖f‖ − g per still orientation before (raw, top) and after calibration (bottom, on its
    own scale), in m/s², bars labelled with the orientation ("+z": the z axis up, "tilted")."""
    k = len(accel.orientations)
    fig = Figure(figsize=(max(6.0, 0.6 * k + 3.0), 6.5), dpi=110, layout="tight")
    top, bottom = fig.subplots(2, 1, sharex=True)
    x = np.arange(k)
    top.bar(x, accel.residual_before, width=0.6, color="tab:gray")
    bottom.bar(x, accel.residual_after, width=0.6, color="tab:blue")
    for ax in (top, bottom):
        ax.axhline(0.0, color="black", lw=0.8)
    bottom.set_xticks(x, [f"{i + 1}\n{o.label}" for i, o in enumerate(accel.orientations)])
    style_axes(top, "‖f‖ − g (m/s²)", title=f"before: raw, rms {accel.residual_before_mps2:.4f} m/s²")
    style_axes(bottom, "‖f‖ − g (m/s²)", xlabel="still orientation",
               title=f"after: calibrated, rms {accel.residual_mps2:.5f} m/s²")
    top.margins(x=0.02)
    fig.suptitle(title or f"accelerometer residuals per orientation ({accel.method} fit)")
    return fig


def figure_allan(noise: dict[str, Any], *, title: str | None = None) -> Figure:
    """Allan deviation per axis, log-log: gyro (°/s) and accelerometer (m/s²) panels, with the
    fitted white-noise line N/√τ and random-walk line K·√(τ/3) of each axis (dashed)."""
    names = [n for n in ("gyro", "accel") if n in noise]
    fig = Figure(figsize=(7.0 * len(names), 5.5), dpi=110, layout="tight")
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, name in zip(axes, names):
        nz = noise[name]
        conv = np.degrees if name == "gyro" else (lambda v: v)
        unit = "°/s" if name == "gyro" else "m/s²"
        tau = nz.curve.tau
        for i in range(3):
            ax.loglog(tau, conv(nz.curve.adev[:, i]), "-", color=_COLORS[i], lw=1.4, label=f"{_AXES[i]}")
            tr = nz.terms[i]
            if tr.white > 0:
                ax.loglog(tau, conv(tr.white / np.sqrt(tau)), "--", color=_COLORS[i], lw=0.8)
            if tr.random_walk > 0:
                ax.loglog(tau, conv(tr.random_walk * np.sqrt(tau / 3.0)), ":", color=_COLORS[i], lw=0.8)
        ax.axvline(1.0, color="tab:gray", lw=0.6)
        label = "ARW" if name == "gyro" else "VRW"
        style_axes(ax, f"Allan deviation ({unit})", xlabel="τ (s)",
                   title=f"{name}: {label} = σ(τ = 1 s) on the −½ line (dashed); random walk: dotted")
        ax.grid(True, which="both", alpha=0.3)
        add_legend(ax, loc="upper right")
    fig.suptitle(title or "Allan deviation of a still stretch")
    return fig


def calibration_figure_paths(directory: str | os.PathLike[str], fmt: str = "png") -> list[Path]:
    """Every figure calibration_report_figures may write into `directory` (mag_calibration,
    accel_residuals, allan), whether or not it applies: what must not be an input."""
    fmt = fmt.lower().lstrip(".")
    return [Path(directory) / f"{name}.{fmt}" for name in ("mag_calibration", "accel_residuals", "allan")]


def calibration_report_figures(result: Any, directory: str | os.PathLike[str], fmt: str = "png") -> list[Path]:
    """Write the figures that apply to `result` (a CalibrationResult) into `directory`:
    mag_calibration, accel_residuals, allan (each .{fmt}: png, svg or pdf). Returns the paths."""
    mag_path, accel_path, allan_path = calibration_figure_paths(directory, fmt)
    paths = []
    if result.mag is not None:
        paths.append(save_figure(figure_mag_calibration(result.mag), mag_path))
    if result.accel is not None:
        paths.append(save_figure(figure_accel_residuals(result.accel), accel_path))
    if result.noise:
        paths.append(save_figure(figure_allan(result.noise), allan_path))
    return paths
