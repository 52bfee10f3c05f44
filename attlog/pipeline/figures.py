"""A run's Fig. 5 and Fig. 6-style figures: their data decimated chunk by chunk (FigureSink),
drawn and saved by attlog.report."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..types import AttitudeTrack
from .chunks import EstimateChunk
from .outputs import WRITE_ROWS

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..simulation.simulate import Truth
    from .estimate import Estimate


class FigureSink:
    """The data of the Fig. 5 and Fig. 6-style figures of a run, decimated chunk by chunk
    (attlog.report.streaming): nothing of the log's length is kept."""

    def __init__(self, n_imu: int, n_accel_mag: int, smoothed: bool, max_points: int | None = None) -> None:
        # attlog.report loads matplotlib: only a run that draws its figures imports it
        from ..report.axes import DEFAULT_MAX_POINTS
        from ..report.streaming import EnvelopeDecimator, LineDecimator, SpanAccumulator

        mp = max_points or DEFAULT_MAX_POINTS
        self.max_points = mp
        self.lines = {"gyro": LineDecimator(n_imu, 3, mp), "ekf": LineDecimator(n_imu, 3, mp)}
        if n_accel_mag:
            self.lines["accel+mag"] = LineDecimator(n_accel_mag, 3, mp)
        if smoothed:
            self.lines["ekf smoothed"] = LineDecimator(n_imu, 3, mp)
        self.bands = {(r, c): EnvelopeDecimator(n_imu, mp) for r in range(2) for c in range(3)}
        self.gated = SpanAccumulator()
        self.t0: float | None = None
        self.t1 = 0.0

    def add(self, piece: EstimateChunk) -> None:
        from ..report.figures import _euler_deg  # matplotlib: as in __init__

        r = piece.result
        t = r.t
        if self.t0 is None and len(t):
            self.t0 = float(t[0])
        if len(t):
            self.t1 = float(t[-1])
        tracks = [("gyro", piece.gyro), ("ekf", AttitudeTrack(piece.ekf.t, piece.ekf.q_nb, "ekf"))]
        if piece.accel_mag is not None and "accel+mag" in self.lines:
            tracks.append(("accel+mag", piece.accel_mag))
        if piece.smoothed is not None and "ekf smoothed" in self.lines:
            tracks.append(("ekf smoothed", AttitudeTrack(r.t, r.q_nb, "ekf smoothed")))
        for name, track in tracks:
            if len(track):
                self.lines[name].add(track.t, _euler_deg(track.q_nb, track.world))
        for c in range(3):
            b, sb = np.degrees(r.bias_b[:, c]), np.degrees(r.sigma_bias[:, c])
            self.bands[(0, c)].add(t, b - sb, b, b + sb)
            s_, ss = r.scale_b[:, c], r.sigma_scale[:, c]
            self.bands[(1, c)].add(t, s_ - ss, s_, s_ + ss)
        if piece.measurements is not None:
            self.gated.add(piece.measurements.t, piece.measurements.gated)

    def draw(self, plots_dir: str | Path, stem: str, fmt: str = "png", *, reference: AttitudeTrack | None = None,
             truth: Truth | None = None, dpi: float | None = None,
             figsize: tuple[float, float] | None = None) -> list[str]:
        """Save both figures (plot_paths); reference and truth tracks are drawn whole; a vector
        format (svg, pdf) with at most VECTOR_MAX_POINTS a line, so that its size stays small
        for any log length. dpi and figsize (inches): the report's defaults when None."""
        from ..report import save_figure  # matplotlib: as in __init__
        from ..report.axes import VECTOR_MAX_POINTS

        paths = []
        cap = min(self.max_points, VECTOR_MAX_POINTS) if fmt.lower() in ("svg", "pdf") else None
        figures = self.figures(stem, reference=reference, truth=truth, max_points=cap, figsize=figsize)
        for fig, path in zip(figures, plot_paths(plots_dir, stem, fmt)):
            paths.append(str(save_figure(fig, path, dpi=dpi)))
        return paths

    def figures(self, stem: str, *, reference: AttitudeTrack | None = None, truth: Truth | None = None,
                max_points: int | None = None, figsize: tuple[float, float] | None = None) -> tuple[Figure, Figure]:
        """The Fig. 5-style attitude and Fig. 6-style gyro calibration figures (matplotlib), each
        line at most max_points (default: the cap the data were decimated to), figsize inches."""
        from ..report.figures import FIGSIZE

        mp = max_points or self.max_points
        size = figsize or FIGSIZE
        from ..report import figure_attitude, figure_gyro_calibration  # matplotlib: as in __init__
        from ..report.streaming import CalibrationBands, DecimatedTrack

        tracks: list[Any] = [DecimatedTrack("gyro", self.lines["gyro"].lines())]
        if "accel+mag" in self.lines:
            tracks.append(DecimatedTrack("accel+mag", self.lines["accel+mag"].lines()))
        tracks.append(DecimatedTrack("ekf", self.lines["ekf"].lines()))
        if "ekf smoothed" in self.lines:
            tracks.append(DecimatedTrack("ekf smoothed", self.lines["ekf smoothed"].lines()))
        if reference is not None:
            tracks.append(reference)
        if truth is not None:
            tracks.append(AttitudeTrack(truth.t, truth.q_nb, "truth"))
        fig5 = figure_attitude(tracks, title=f"{stem}: attitude by source (paper Fig. 5)",
                               gated_spans=self.gated.finish(), max_points=mp, figsize=size)
        kw = {}
        if truth is not None:
            kw = dict(truth_t=truth.t, truth_bias_b=truth.bias_b, truth_scale_b=truth.scale_b)
        bands = CalibrationBands({k: e.envelope() for k, e in self.bands.items()}, self.t0 or 0.0, self.t1)
        fig6 = figure_gyro_calibration(bands, title=f"{stem}: gyro bias and scale factor (paper Fig. 6)",
                                       max_points=mp, figsize=size, **kw)
        return fig5, fig6


def figure_sink(est: Estimate) -> FigureSink:
    """The figures' data of an estimate in memory (FigureSink), added piece by piece."""
    n_am = len(est.accel_mag) if est.accel_mag is not None else 0
    figs = FigureSink(len(est.ekf.result), n_am, est.smoothed is not None)
    for piece in est.pieces(WRITE_ROWS):
        figs.add(piece)
    return figs


def write_plots(est: Estimate, plots_dir: str | Path, stem: str, fmt: str = "png",
                truth: Truth | None = None, *, dpi: float | None = None,
                figsize: tuple[float, float] | None = None) -> list[str]:
    """Fig. 5-style attitude comparison and Fig. 6-style gyro calibration figures (truth drawn
    when given; dpi and figsize in inches as FigureSink.draw)."""
    return figure_sink(est).draw(plots_dir, stem, fmt, reference=est.drawn_reference, truth=truth, dpi=dpi,
                                 figsize=figsize)


def plot_paths(plots_dir: str | Path, stem: str, fmt: str = "png") -> tuple[Path, Path]:
    """The two figures write_plots writes: PLOTS_DIR/STEM_attitude.FMT, STEM_gyro_calibration.FMT."""
    d = Path(plots_dir)
    return d / f"{stem}_attitude.{fmt}", d / f"{stem}_gyro_calibration.{fmt}"
