"""The paper's Fig. 5–8 in one call: `make_paper_figures(out_dir)` (PAPER.md, "Results the
paper shows"), and the runs behind each figure, so that tests check what the figures show.

* fig5_attitude — Fig. 5: roll, pitch, yaw from gyro integration, accel+mag alone and the EKF,
  on the sample flight, the EKF WITHOUT online calibration (biases from the still start-up),
  as in the paper;
* fig6_gyro_calibration — Fig. 6: gyro biases and scale factors estimated online, same flight;
* fig7_wrong_bias — Fig. 7, scenario `wrong-bias`: a wrongly estimated initial gyro bias; gyro
  integration drifts away, the EKF holds, and its bias estimate goes from the wrong start to
  the truth;
* fig8_inertial_accel — Fig. 8, scenario `inertial-accel`: inertial acceleration while f_b is
  used as g_b; accel+mag is corrupted, the EKF is not (the spans the gate rejected shaded).

The sample flight is `sample_logs/flight.bin` (the paper-flight scenario as a lightly damaged
serial dump of the paper's board, 10-bit ADC counts) with its truth `paper_flight_truth.csv.gz`;
when they are not there it is simulated with the call of `sample_logs/make_samples.sh` (same
bytes). Fig. 7 and Fig. 8 read `wrong_bias.csv.gz` / `inertial_accel.csv.gz` and their
`*_truth.csv.gz` from the sample directory when shipped there, and otherwise simulate them
(`SAMPLES`: scenario, 120 s, seed 0 — what `attlog simulate --scenario ... --duration 120
--seed 0` writes). Truth is drawn in every figure. The EKF runs with the `paper` preset (the
method as published) unless another preset is asked for; the declination is the simulator's
site (`attlog.simulation.DEFAULT_DECLINATION_DEG`) because all the sample logs come from it.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .estimation.config import EkfConfig
from .estimation.presets import preset_config
from .geometry.quaternion import quat_normalize
from .io.readers import read_log
from .metrics import attitude_errors_deg
from .pipeline import Estimate, estimate
from .report import attitude_deg, figure_attitude, figure_gyro_calibration, save_figure
from .report.axes import (
    add_legend,
    flag_spans,
    is_reference_source,
    plot_band,
    plot_line,
    shade_spans,
    source_style,
    style_axes,
)
from .simulation.dump import write_simulation_dump
from .simulation.files import read_truth
from .simulation.simulate import DEFAULT_DECLINATION_DEG, Truth, simulate
from .types import FLAG_GATED, AttitudeTrack, ImuLog

__all__ = [
    "FIGURE_NAMES",
    "SAMPLES",
    "PaperRun",
    "default_sample_dir",
    "figure_inertial_accel",
    "figure_wrong_bias",
    "inertial_accel_run",
    "load_paper_flight",
    "make_paper_figures",
    "paper_config",
    "paper_flight_runs",
    "wrong_bias_run",
]

#: Stems of the files make_paper_figures writes, in order.
FIGURE_NAMES = ("fig5_attitude", "fig6_gyro_calibration", "fig7_wrong_bias", "fig8_inertial_accel")

#: The sample flight of Fig. 5 and 6: sample_logs/make_samples.sh's flight.bin line.
PAPER_FLIGHT_SAMPLE = {"file": "flight.bin", "truth": "paper_flight_truth.csv.gz", "scenario": "paper-flight",
                       "duration": 120.0, "seed": 0, "faults": "loss=1e-5,flips=1e-6"}

#: Fig. 7 / Fig. 8 logs: (file stem in the sample directory, scenario, duration s, seed).
SAMPLES: dict[str, tuple[str, str, float, int]] = {
    "fig7": ("wrong_bias", "wrong-bias", 120.0, 0),
    "fig8": ("inertial_accel", "inertial-accel", 120.0, 0),
}

_FORMATS = ("png", "svg", "pdf")


@dataclass(frozen=True)
class PaperRun:
    """One figure's data: the estimate (EKF, gyro-only, accel+mag), the truth, and where the log
    came from (a file path, or "simulate:<scenario> ...")."""

    estimate: Estimate
    truth: Truth
    source: str

    def truth_at(self, t: np.ndarray) -> np.ndarray:
        """Truth q_nb at times t (component-wise linear interpolation, normalised)."""
        return truth_at(self.truth, t)

    def errors(self, track: AttitudeTrack) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(total, heading, inclination) error in ° of a track against the truth."""
        return attitude_errors_deg(track.q_nb, self.truth_at(track.t))

    @property
    def ekf(self) -> AttitudeTrack:
        r = self.estimate.ekf.result
        return AttitudeTrack(r.t, r.q_nb, "ekf")


def truth_at(truth: Truth, t: np.ndarray) -> np.ndarray:
    """Truth q_nb (continuous, no sign flips) at times t, interpolated and normalised."""
    t = np.asarray(t, dtype=float)
    if t.shape == truth.t.shape and np.array_equal(t, truth.t):
        return truth.q_nb
    q = np.column_stack([np.interp(t, truth.t, truth.q_nb[:, i]) for i in range(4)])
    return quat_normalize(q)


def default_sample_dir() -> Path | None:
    """The repository's sample_logs/ when attlog runs from a checkout, else None."""
    d = Path(__file__).resolve().parents[1] / "sample_logs"
    return d if d.is_dir() else None


def paper_config(log: ImuLog, *, online_calibration: bool = True, preset: str = "paper") -> EkfConfig:
    """The figures' EKF settings: `preset` with the log's declination (simulated logs record it;
    otherwise the simulator's default site, where every sample log was made)."""

    extra = log.meta.extra or {}
    decl = float(extra.get("declination_deg", DEFAULT_DECLINATION_DEG))
    return preset_config(preset, EkfConfig(declination_deg=decl, online_calibration=online_calibration))


def _sample_dir(sample_dir: str | Path | None) -> Path | None:
    return default_sample_dir() if sample_dir is None else Path(sample_dir)


def load_paper_flight(sample_dir: str | Path | None = None) -> tuple[ImuLog, Truth, str]:
    """The Fig. 5/6 flight: (log, truth, source). sample_dir/flight.bin (default directory:
    `default_sample_dir()`) with its truth file; simulated with make_samples.sh's call when
    either is missing."""

    spec = PAPER_FLIGHT_SAMPLE
    d = _sample_dir(sample_dir)
    if d is not None and (d / spec["file"]).is_file() and (d / spec["truth"]).is_file():
        path = d / spec["file"]
        return read_log(str(path)), read_truth(d / spec["truth"]), str(path)

    with tempfile.TemporaryDirectory(prefix="attlog-fig-") as tmp:
        dump, truth_file = Path(tmp) / spec["file"], Path(tmp) / spec["truth"]
        write_simulation_dump(dump, scenario=spec["scenario"], duration=spec["duration"], seed=spec["seed"],
                              faults=spec["faults"], truth_path=truth_file)
        log, truth = read_log(str(dump)), read_truth(truth_file)
    source = (f"simulate:{spec['scenario']} --duration {spec['duration']:g} --seed {spec['seed']} "
              f"--format bin --faults {spec['faults']}")
    return log, truth, source


def paper_flight_runs(sample_dir: str | Path | None = None, *, preset: str = "paper") -> tuple[PaperRun, PaperRun]:
    """(Fig. 5 run without online calibration, Fig. 6 run with it) on the sample flight."""
    log, truth, source = load_paper_flight(sample_dir)
    runs = []
    for online in (False, True):
        runs.append(PaperRun(estimate(log, paper_config(log, online_calibration=online, preset=preset)), truth, source))
    return runs[0], runs[1]


def _scenario_run(key: str, sample_dir: str | Path | None, preset: str) -> PaperRun:
    stem, scenario, duration, seed = SAMPLES[key]
    d = _sample_dir(sample_dir)
    log_file = d / f"{stem}.csv.gz" if d is not None else None
    truth_file = d / f"{stem}_truth.csv.gz" if d is not None else None
    if log_file is not None and log_file.is_file() and truth_file is not None and truth_file.is_file():
        log, truth, source = read_log(str(log_file)), read_truth(truth_file), str(log_file)
    else:
        flight = simulate(scenario, duration=duration, seed=seed)
        log, truth = flight.log, flight.truth
        source = f"simulate:{scenario} --duration {duration:g} --seed {seed}"
    return PaperRun(estimate(log, paper_config(log, preset=preset)), truth, source)


def wrong_bias_run(sample_dir: str | Path | None = None, *, preset: str = "paper") -> PaperRun:
    """The Fig. 7 run: scenario `wrong-bias` (start-up too short: biases start at 0)."""
    return _scenario_run("fig7", sample_dir, preset)


def inertial_accel_run(sample_dir: str | Path | None = None, *, preset: str = "paper") -> PaperRun:
    """The Fig. 8 run: scenario `inertial-accel` (sustained a_b ≠ 0: acceleration, then a turn)."""
    return _scenario_run("fig8", sample_dir, preset)


# --------------------------------------------------------------------------- figures


def _gated_spans(est: Estimate) -> list[tuple[float, float]]:
    meas = est.ekf.measurements
    if meas is None:
        return []
    flags = est.ekf.result.flags[meas.imu_index]
    return flag_spans(meas.t, (flags & FLAG_GATED).astype(np.uint16), FLAG_GATED)


def _attitude_panels(axes: Any, tracks: list[AttitudeTrack], gated: list[tuple[float, float]] | None = None) -> None:
    """Roll, pitch, yaw of tracks on three axes (as figure_attitude draws them)."""

    names = ("roll φ (°)", "pitch θ (°)", "yaw ψ (°)")
    if gated:
        for ax in axes:
            shade_spans(ax, gated, label="accel gate rejected: (‖f‖ − g)² > ε²")
    for track in tracks:
        eul = attitude_deg(track)
        style = source_style(track.source)
        for k, ax in enumerate(axes):
            plot_line(ax, track.t, eul[:, k], wrap_deg=180.0 if k == 2 else None,
                      zorder=3 if is_reference_source(track.source) else 2, **style)
    for k, ax in enumerate(axes):
        style_axes(ax, names[k])
    axes[2].set_ylim(-185.0, 185.0)
    axes[2].set_yticks(np.arange(-180.0, 181.0, 90.0))


def _source_label(source: str) -> str:
    return Path(source).name if not source.startswith("simulate:") else source


def figure_wrong_bias(run: PaperRun) -> Figure:
    """Fig. 7: left, roll/pitch/yaw of gyro integration (started with the wrong biases), the EKF
    and the truth; right, the EKF's gyro bias estimate (±σ) per axis from the wrong start, the
    bias gyro integration keeps, and the true bias."""

    est = run.estimate
    r = est.ekf.result
    fig = Figure(figsize=(13.0, 7.5), dpi=120, layout="tight")
    axes = fig.subplots(3, 2, sharex=True, squeeze=False)
    truth_track = AttitudeTrack(run.truth.t, run.truth.q_nb, "truth")
    _attitude_panels(axes[:, 0], [est.gyro, run.ekf, truth_track])
    b0 = np.degrees(est.ekf.init.x0[4:7])
    ekf_color = source_style("ekf")["color"]
    gyro_style = source_style("gyro") | {"label": "bias used by gyro integration"}
    for c, ax in enumerate(axes[:, 1]):
        plot_band(ax, r.t, np.degrees(r.bias_b[:, c]), np.degrees(r.sigma_bias[:, c]), color=ekf_color,
                  label="EKF estimate", band_label="±σ")
        plot_line(ax, r.t[[0, -1]], np.full(2, b0[c]), **gyro_style)
        plot_line(ax, run.truth.t, np.degrees(run.truth.bias_b[:, c]), zorder=3, **source_style("truth"))
        style_axes(ax, f"gyro bias {'xyz'[c]} (°/s)")
    for ax in axes[2]:
        ax.set_xlabel("time (s)")
    add_legend(axes[0, 0], loc="lower left", bbox_to_anchor=(0.0, 1.01), ncols=3, borderaxespad=0.0, frameon=False)
    add_legend(axes[0, 1], loc="lower left", bbox_to_anchor=(0.0, 1.01), ncols=4, borderaxespad=0.0, frameon=False)
    tb = np.degrees(run.truth.bias_b[0])
    fig.suptitle("Paper Fig. 7: wrongly estimated initial gyro bias — gyro integration drifts, the EKF holds\n"
                 f"start-up too short: biases start at ({b0[0]:.1f}, {b0[1]:.1f}, {b0[2]:.1f}) °/s, true "
                 f"({tb[0]:.1f}, {tb[1]:.1f}, {tb[2]:.1f}) °/s; {_source_label(run.source)}", fontsize="medium")
    return fig


def figure_inertial_accel(run: PaperRun) -> Figure:
    """Fig. 8: roll/pitch/yaw of accel+mag alone, the EKF and the truth, and the tilt
    (inclination) error of accel+mag and of the EKF against the truth; the spans where the
    accelerometer gate rejected the measurement are shaded."""

    est = run.estimate
    fig = Figure(figsize=(11.0, 9.0), dpi=120, layout="tight")
    axes = fig.subplots(4, 1, sharex=True, squeeze=False)[:, 0]
    gated = _gated_spans(est)
    truth_track = AttitudeTrack(run.truth.t, run.truth.q_nb, "truth")
    tracks = ([est.accel_mag] if est.accel_mag is not None else []) + [run.ekf, truth_track]
    _attitude_panels(axes[:3], tracks, gated)
    ax = axes[3]
    shade_spans(ax, gated)
    for track in tracks[:-1]:
        plot_line(ax, track.t, run.errors(track)[2], **source_style(track.source))
    style_axes(ax, "tilt error (°)", xlabel="time (s)")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.axhline(1.0, color="0.4", linewidth=0.7, linestyle=":")
    labels = {"inertial_accel": "a_b = 3 m/s² fwd + 2 m/s² up", "turn": "30° coordinated turn"}
    for name, text in labels.items():
        if name in run.truth.segments:
            a, b = run.truth.segments[name]
            axes[0].annotate(text, xy=(0.5 * (a + b), 1.0), xycoords=("data", "axes fraction"), ha="center",
                             va="top", fontsize="small", xytext=(0, -3), textcoords="offset points")
    add_legend(axes[0], loc="lower left", bbox_to_anchor=(0.0, 1.01), ncols=4, borderaxespad=0.0, frameon=False)
    fig.suptitle("Paper Fig. 8: inertial acceleration (a_b ≠ 0) while f_b is used as g_b — accel+mag corrupted, "
                 f"the gated EKF is not\n{_source_label(run.source)}", fontsize="medium")
    return fig


def make_paper_figures(out_dir: str | Path, *, fmt: str = "png", sample_dir: str | Path | None = None,
                       preset: str = "paper") -> list[Path]:
    """Write the paper's Fig. 5–8 (`FIGURE_NAMES` + "." + fmt: png, svg or pdf) into out_dir;
    returns their paths in order. sample_dir holds the sample logs (default: the repository's
    sample_logs/); what is not there is simulated. preset names the EKF settings
    (attlog.estimation.presets; default "paper", the method as published)."""

    fmt = fmt.lower().lstrip(".")
    if fmt not in _FORMATS:
        raise ValueError(f"unsupported figure format {fmt!r}; use png, svg or pdf")
    out = Path(out_dir)
    fig5_run, fig6_run = paper_flight_runs(sample_dir, preset=preset)
    src = _source_label(fig5_run.source)
    paths = []

    est = fig5_run.estimate
    tracks = [est.gyro] + ([est.accel_mag] if est.accel_mag is not None else [])
    tracks += [fig5_run.ekf, AttitudeTrack(fig5_run.truth.t, fig5_run.truth.q_nb, "truth")]
    fig = figure_attitude(tracks, gated_spans=_gated_spans(est),
                          title="Paper Fig. 5: attitude by source — EKF WITHOUT online gyro calibration (as in the "
                                f"paper: biases from the still start-up)\n{src}")
    paths.append(save_figure(fig, out / f"{FIGURE_NAMES[0]}.{fmt}"))

    r, tr = fig6_run.estimate.ekf.result, fig6_run.truth
    note = ""
    if fig6_run.estimate.log.meta.format == "attlog-serial":
        note = (" — 10-bit ADC, 1.6 °/s per count on x and y: the bias read through it is off the analog "
                "truth by up to half a count")
    fig = figure_gyro_calibration(r, truth_t=tr.t, truth_bias_b=tr.bias_b, truth_scale_b=tr.scale_b,
                                  title=f"Paper Fig. 6: gyro biases and scale factors, EKF with online calibration\n"
                                        f"{src}{note}")
    paths.append(save_figure(fig, out / f"{FIGURE_NAMES[1]}.{fmt}"))

    paths.append(save_figure(figure_wrong_bias(wrong_bias_run(sample_dir, preset=preset)),
                             out / f"{FIGURE_NAMES[2]}.{fmt}"))
    paths.append(save_figure(figure_inertial_accel(inertial_accel_run(sample_dir, preset=preset)),
                             out / f"{FIGURE_NAMES[3]}.{fmt}"))
    return paths
