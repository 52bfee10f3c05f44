"""`attlog run` as a Python function: read → estimate → write → plot. No printing here."""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .conventions import QUATERNION_CONVENTION
from .estimation.config import EkfConfig
from .estimation.ekf import EkfRun, nominal_step, run_ekf
from .estimation.gyro_integration import integrate_gyro
from .estimation.measurements import accel_mag_track
from .simulation.simulate import Truth
from .types import (
    FLAG_BAD_DT,
    FLAG_GATED,
    FLAG_HEADING_REJECTED,
    FLAG_INVALID_MEAS,
    FLAG_MAG_DISTURBED,
    FLAG_MAG_USED,
    FLAG_SKIPPED,
    FLAG_TILT_REJECTED,
    AttitudeTrack,
    EkfResult,
    ImuLog,
)


@dataclass(frozen=True)
class Estimate:
    """Everything estimated from one log: the EKF run and Fig. 5's other two sources."""

    log: ImuLog
    config: EkfConfig
    ekf: EkfRun
    gyro: AttitudeTrack
    accel_mag: AttitudeTrack | None
    smoothed: EkfResult | None = None

    @property
    def result(self) -> EkfResult:
        """The estimate written out: the smoothed one when there is one, else the forward EKF's."""
        return self.smoothed if self.smoothed is not None else self.ekf.result


@dataclass
class RunSummary:
    """What a run did, for people (`attlog run`) and scripts (`--json`)."""

    input: str
    samples: int
    duration_s: float
    imu_rate_hz: float
    mag_samples: int
    mag_rate_hz: float
    mag_used_pct: float
    tilt_used_pct: float
    heading_used_pct: float
    gated_pct: float
    tilt_rejected_pct: float
    heading_rejected_pct: float
    mag_disturbed_pct: float
    invalid_accel_mag: int
    skipped_samples: int
    bad_time_steps: int
    still_start_s: float
    init: str
    inclination_deg: float | None
    bias_dps: list[float]
    bias_sigma_dps: list[float]
    scale: list[float]
    scale_sigma: list[float]
    smoothed: bool = False
    tuning: dict[str, Any] | None = None
    read_skipped: dict[str, int] = field(default_factory=dict)
    input_rows: int = 0
    outputs: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def estimate(log: ImuLog, config: EkfConfig | None = None, *, smooth: bool = False) -> Estimate:
    """Run the EKF (and, with smooth, the RTS smoother after it) and the two single-source
    attitudes (gyro-only from the EKF's initial state, accel+mag alone) on a log."""
    config = config or EkfConfig()
    ekf = run_ekf(log.imu, log.mag, config, store_covariance=smooth)
    x0 = ekf.init.x0
    gyro = integrate_gyro(log.imu, x0[:4], x0[4:7], x0[7:10],
                          max_dt=config.max_dt_factor * nominal_step(log.imu.t))
    am = accel_mag_track(ekf.measurements) if ekf.measurements is not None else None
    smoothed = None
    if smooth:
        from .estimation.smoother import smooth as rts

        smoothed = rts(log.imu, ekf, config)
        ekf = replace(ekf, x_post=None, P_post=None, prop=None)  # release the stored covariances
    return Estimate(log, config, ekf, gyro, am, smoothed)


def summarize(est: Estimate, input_name: str = "") -> RunSummary:
    """Counts and final estimates of a run (samples, rates, % magnetometer updates used, % gated,
    final bias and scale with 1σ)."""
    r = est.result
    imu = est.log.imu
    n = len(imu)
    duration = float(imu.t[-1] - imu.t[0])
    meas = est.ekf.measurements
    n_mag = 0 if est.log.mag is None else len(est.log.mag)
    invalid = int(np.count_nonzero(~meas.valid)) if meas is not None else 0
    # shares of the IMU intervals that held a magnetometer sample
    rows = np.unique(meas.imu_index) if meas is not None else np.zeros(0, dtype=int)
    f = r.flags[rows]
    used = f & FLAG_MAG_USED > 0

    def pct(mask: np.ndarray) -> float:
        return 100.0 * float(np.count_nonzero(mask)) / rows.size if rows.size else 0.0

    bad_tilt = (f & (FLAG_GATED | FLAG_TILT_REJECTED | FLAG_INVALID_MEAS)) > 0
    bad_heading = (f & (FLAG_HEADING_REJECTED | FLAG_MAG_DISTURBED | FLAG_INVALID_MEAS)) > 0
    if est.config.measurement_model == "quaternion":  # the paper's measurement: both or nothing
        bad_tilt = bad_heading = ~used
    warnings = []
    if est.log.mag is None or n_mag == 0:
        warnings.append("no magnetometer samples: attitude from gyro integration only (no correction)")
    if rows.size and np.count_nonzero(f & FLAG_MAG_DISTURBED) > 0.5 * rows.size:
        warnings.append(f"the magnetometer disagreed with the start-up field on {pct(f & FLAG_MAG_DISTURBED > 0):.0f} % "
                        "of its samples (heading from the gyros there): calibrate it or check for magnetic disturbance")
    still = est.ekf.init.still
    if still is None:
        warnings.append("no still start-up period found: initial gyro biases set to 0")
    last = -1
    return RunSummary(
        input=input_name,
        samples=n,
        duration_s=duration,
        imu_rate_hz=(n - 1) / duration if duration > 0 else 0.0,
        mag_samples=n_mag,
        mag_rate_hz=est.ekf.update_rate_hz,
        mag_used_pct=pct(used),
        tilt_used_pct=pct(used & ~bad_tilt),
        heading_used_pct=pct(used & ~bad_heading),
        gated_pct=pct(f & FLAG_GATED > 0),
        tilt_rejected_pct=pct(f & FLAG_TILT_REJECTED > 0),
        heading_rejected_pct=pct(f & FLAG_HEADING_REJECTED > 0),
        mag_disturbed_pct=pct(f & FLAG_MAG_DISTURBED > 0),
        invalid_accel_mag=invalid,
        skipped_samples=int(np.count_nonzero(r.flags & FLAG_SKIPPED)),
        bad_time_steps=int(np.count_nonzero(r.flags & FLAG_BAD_DT)),
        still_start_s=still.duration if still is not None else 0.0,
        init=est.ekf.init.mode,
        inclination_deg=est.ekf.init.inclination_deg,
        bias_dps=np.degrees(r.bias_b[last]).tolist(),
        bias_sigma_dps=np.degrees(r.sigma_bias[last]).tolist(),
        scale=r.scale_b[last].tolist(),
        scale_sigma=r.sigma_scale[last].tolist(),
        smoothed=est.smoothed is not None,
        read_skipped=dict(est.log.report.skipped),
        input_rows=int(est.log.report.rows),
        warnings=warnings,
    )


def output_metadata(est: Estimate, input_name: str, world: str = "ned") -> dict[str, str]:
    """Metadata written beside the output table: frames, quaternion convention, provenance."""
    if est.ekf.init.mode == "ned":
        world = world.upper()
    else:
        world = "start frame (attitude relative to the first sample)"
    return {
        "attlog_version": __version__,
        "input": input_name,
        "world_frame": world,
        "body_frame": est.log.meta.body_frame,
        "quaternion": QUATERNION_CONVENTION,
        "euler": "ZYX aerospace: C_nb = Rz(yaw) Ry(pitch) Rx(roll), degrees",
        "time": "seconds since the log's first sample",
        "estimate": "RTS-smoothed EKF (uses the whole log)" if est.smoothed is not None else "forward EKF (causal)",
        "config": repr(est.config),
    } | {k: str(v) for k, v in (("t0_utc_ns", est.log.meta.t0_utc_ns),
                                ("t_first_s", est.log.meta.extra.get("t_first_s"))) if v is not None}


def default_output_path(log_path: str) -> Path:
    """`flight.csv.gz` → `flight.attlog.csv` beside the input (never the input itself)."""
    p = Path(log_path)
    name = p.name
    for suffix in (".gz", ".csv", ".bin", ".txt", ".mcap", ".parquet"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return p.with_name(name + ".attlog.csv")


def check_columns(columns: str | Sequence[str] | None, output: str | Path | None) -> tuple[str, ...] | None:
    """The checked column selection (attlog.schema.select_columns) for an output path, or None
    for all columns. ValueError for unknown names or a selection with an .mcap output."""
    if columns is None:
        return None
    from .schema import select_columns

    chosen = select_columns(columns)
    if output is not None and str(output).endswith(".mcap"):
        raise ValueError("a column selection is for .csv, .csv.gz, .parquet and stdout outputs, not .mcap")
    return chosen


def write_outputs(est: Estimate, output: str | Path, input_name: str, *, include_raw: bool = False,
                  world: str = "ned", columns: Sequence[str] | None = None, label: str | None = None) -> str:
    """Write the output table (.csv, .csv.gz, .parquet, or '-' for CSV on stdout) or a
    Foxglove-viewable .mcap (include_raw: copy an MCAP input's sensor channels), atomically.
    input_name is the input's path (never overwritten); label, when given, names it in the
    metadata instead. columns: write only these table columns, in this order
    (attlog.schema.select_columns; not for .mcap)."""
    from .io.csv_log import write_attitude_csv, write_attitude_parquet
    from .schema import result_columns

    columns = check_columns(columns, output)

    if world == "enu" and est.ekf.init.mode != "ned":
        from .errors import ConfigError

        raise ConfigError("--world enu needs an absolute attitude (init ned), not one relative to the start")
    meta = output_metadata(est, input_name if label is None else label, world)
    out = str(output)
    protect = [input_name] if input_name and input_name != "-" else []
    if out.endswith(".mcap"):
        from .io.mcap_writer import write_mcap_result

        raw = input_name if include_raw else None
        write_mcap_result(out, est, include_raw_from=raw, world=world, metadata=meta, protect=protect)
        return out
    meas = est.ekf.measurements
    cols = result_columns(est.result, est.gyro, est.accel_mag,
                          meas.imu_index if meas is not None else None, world)
    if columns is not None:
        cols = {name: cols[name] for name in columns}
    if out.endswith(".parquet"):
        write_attitude_parquet(out, cols, meta, protect=protect)
    else:
        write_attitude_csv(out, cols, meta, protect=protect)
    return out


def write_plots(est: Estimate, plots_dir: str | Path, stem: str, fmt: str = "png",
                truth: Truth | None = None) -> list[str]:
    """Fig. 5-style attitude comparison and Fig. 6-style gyro calibration figures (truth drawn when given)."""
    from .report import figure_attitude, figure_gyro_calibration, save_figure
    from .report.axes import flag_spans

    r = est.result
    tracks = [est.gyro]
    if est.accel_mag is not None:
        tracks.append(est.accel_mag)
    tracks.append(AttitudeTrack(est.ekf.result.t, est.ekf.result.q_nb, "ekf"))
    if est.smoothed is not None:
        tracks.append(AttitudeTrack(r.t, r.q_nb, "ekf smoothed"))
    if est.log.reference is not None and est.ekf.init.mode == "ned":
        tracks.append(est.log.reference)
    if truth is not None:
        tracks.append(AttitudeTrack(truth.t, truth.q_nb, "truth"))
    path5, path6 = plot_paths(plots_dir, stem, fmt)
    paths = []
    meas = est.ekf.measurements
    gated = flag_spans(meas.t, meas.gated.astype(np.uint8), 1) if meas is not None else []
    fig5 = figure_attitude(tracks, title=f"{stem}: attitude by source (paper Fig. 5)", gated_spans=gated)
    paths.append(str(save_figure(fig5, path5)))
    kw = {}
    if truth is not None:
        kw = dict(truth_t=truth.t, truth_bias_b=truth.bias_b, truth_scale_b=truth.scale_b)
    fig6 = figure_gyro_calibration(r, title=f"{stem}: gyro bias and scale factor (paper Fig. 6)", **kw)
    paths.append(str(save_figure(fig6, path6)))
    return paths


def plot_paths(plots_dir: str | Path, stem: str, fmt: str = "png") -> tuple[Path, Path]:
    """The two figures write_plots writes: PLOTS_DIR/STEM_attitude.FMT, STEM_gyro_calibration.FMT."""
    d = Path(plots_dir)
    return d / f"{stem}_attitude.{fmt}", d / f"{stem}_gyro_calibration.{fmt}"


def output_stem(output: str | Path) -> str:
    """The figures' name stem of an output: `out/f.attlog.csv` → `f` ('-' → `attlog`)."""
    return Path(output).name.split(".")[0] if str(output) != "-" else "attlog"


#: The stages pipeline.run reports to its progress callback, in order ("tuning" only with tune,
#: "plotting" only with plots_dir).
STAGES = ("reading", "tuning", "filtering", "writing", "plotting")


def run(log_path: str, output: str | None = None, plots_dir: str | None = None, *,
        config: EkfConfig | None = None, plot_format: str = "png", truth_path: str | None = None,
        smooth: bool = False, calibration: Any = None, read_options: dict[str, Any] | None = None,
        include_raw: bool = False, world: str = "ned", tune: bool = False,
        columns: Sequence[str] | None = None, progress: Callable[[str], None] | None = None,
        name: str | None = None) -> RunSummary:
    """Read a log, apply a calibration (attlog.calibration.calfile.Calibration) when given, run
    the EKF (then the RTS smoother with smooth), write the filtered log and (when plots_dir is
    given) the figures; a simulator truth file, when given, is drawn in them. read_options go
    to attlog.io.readers.read_log (fmt, layout, profile, MCAP topics...). tune chooses the noise
    settings from the log itself first (attlog.estimation.tuning, docs/tuning.md). columns
    selects the table's columns (see write_outputs). progress, when given, is called with the
    name of each stage as it starts (one of STAGES). name, when given, is how the input is
    called in the summary and the output's metadata instead of log_path (a batch worker that
    reads an absolute path reports the path as the user gave it)."""
    from .io.readers import read_log
    from .simulation.files import read_truth

    def stage(name: str) -> None:
        if progress is not None:
            progress(name)

    columns = check_columns(columns, output)  # a bad selection fails before the work, not after it
    truth = read_truth(truth_path) if truth_path is not None else None

    start = time.perf_counter()
    stage("reading")
    log = read_log(log_path, **(read_options or {}))
    if calibration is not None:
        from .calibration.calfile import apply_calibration

        log = apply_calibration(log, calibration)
    tune_skipped = None
    tuning = None
    if tune:
        from .estimation.tuning import tune as tune_noise

        stage("tuning")
        try:
            tuned = tune_noise(log.imu, log.mag, config or EkfConfig())
            config, tuning = tuned.config, tuned.to_dict()
        except ValueError as exc:  # nothing to tune against (no magnetometer updates)
            tune_skipped = f"--tune skipped: {exc}"
    stage("filtering")
    est = estimate(log, config, smooth=smooth)
    summary = summarize(est, log_path if name is None else name)
    summary.tuning = tuning
    if tune_skipped:
        summary.warnings.append(tune_skipped)
    out = output if output is not None else str(default_output_path(log_path))
    stage("writing")
    summary.outputs.append(write_outputs(est, out, log_path, include_raw=include_raw, world=world,
                                         columns=columns, label=name))
    if plots_dir is not None:
        stage("plotting")
        summary.outputs.extend(write_plots(est, plots_dir, output_stem(out), plot_format, truth))
    summary.elapsed_s = time.perf_counter() - start
    return summary
