"""`attlog run` as a Python function: read → estimate → write → plot. No printing here."""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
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
from .types import FLAG_BAD_DT, FLAG_SKIPPED, AttitudeTrack, ImuLog


@dataclass(frozen=True)
class Estimate:
    """Everything estimated from one log: the EKF run and Fig. 5's other two sources."""

    log: ImuLog
    config: EkfConfig
    ekf: EkfRun
    gyro: AttitudeTrack
    accel_mag: AttitudeTrack | None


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
    gated_pct: float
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
    read_skipped: dict[str, int] = field(default_factory=dict)
    input_rows: int = 0
    outputs: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def estimate(log: ImuLog, config: EkfConfig | None = None) -> Estimate:
    """Run the EKF and the two single-source attitudes (gyro-only from the EKF's initial state,
    accel+mag alone) on a log."""
    config = config or EkfConfig()
    ekf = run_ekf(log.imu, log.mag, config)
    x0 = ekf.init.x0
    gyro = integrate_gyro(log.imu, x0[:4], x0[4:7], x0[7:10],
                          max_dt=config.max_dt_factor * nominal_step(log.imu.t))
    am = accel_mag_track(ekf.measurements) if ekf.measurements is not None else None
    return Estimate(log, config, ekf, gyro, am)


def summarize(est: Estimate, input_name: str = "") -> RunSummary:
    """Counts and final estimates of a run (samples, rates, % magnetometer updates used, % gated,
    final bias and scale with 1σ)."""
    r = est.ekf.result
    imu = est.log.imu
    n = len(imu)
    duration = float(imu.t[-1] - imu.t[0])
    meas = est.ekf.measurements
    n_mag = 0 if est.log.mag is None else len(est.log.mag)
    used = int(np.count_nonzero(r.flags & 1))
    gated = int(np.count_nonzero(meas.gated)) if meas is not None else 0
    invalid = int(np.count_nonzero(~meas.valid)) if meas is not None else 0
    warnings = []
    if est.log.mag is None or n_mag == 0:
        warnings.append("no magnetometer samples: attitude from gyro integration only (no correction)")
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
        mag_used_pct=100.0 * used / n_mag if n_mag else 0.0,
        gated_pct=100.0 * gated / n_mag if n_mag else 0.0,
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
        read_skipped=dict(est.log.report.skipped),
        input_rows=int(est.log.report.rows),
        warnings=warnings,
    )


def output_metadata(est: Estimate, input_name: str) -> dict[str, str]:
    """Metadata written beside the output table: frames, quaternion convention, provenance."""
    world = "NED" if est.ekf.init.mode == "ned" else "start frame (attitude relative to the first sample)"
    return {
        "attlog_version": __version__,
        "input": input_name,
        "world_frame": world,
        "body_frame": est.log.meta.body_frame,
        "quaternion": QUATERNION_CONVENTION,
        "euler": "ZYX aerospace: C_nb = Rz(yaw) Ry(pitch) Rx(roll), degrees",
        "time": "seconds since the log's first sample",
        "config": repr(est.config),
    }


def default_output_path(log_path: str) -> Path:
    """`flight.csv.gz` → `flight.attlog.csv` beside the input (never the input itself)."""
    p = Path(log_path)
    name = p.name
    for suffix in (".gz", ".csv", ".bin", ".txt", ".mcap", ".parquet"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return p.with_name(name + ".attlog.csv")


def write_outputs(est: Estimate, output: str | Path, input_name: str) -> str:
    """Write the output table (.csv, .csv.gz, .parquet, or '-' for CSV on stdout), atomically."""
    from .io.csv_log import write_attitude_csv, write_attitude_parquet
    from .schema import result_columns

    meas = est.ekf.measurements
    cols = result_columns(est.ekf.result, est.gyro, est.accel_mag,
                          meas.imu_index if meas is not None else None)
    meta = output_metadata(est, input_name)
    out = str(output)
    protect = [input_name] if input_name and input_name != "-" else []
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

    r = est.ekf.result
    tracks = [est.gyro]
    if est.accel_mag is not None:
        tracks.append(est.accel_mag)
    tracks.append(AttitudeTrack(r.t, r.q_nb, "ekf"))
    if est.log.reference is not None and est.ekf.init.mode == "ned":
        tracks.append(est.log.reference)
    if truth is not None:
        tracks.append(AttitudeTrack(truth.t, truth.q_nb, "truth"))
    d = Path(plots_dir)
    paths = []
    meas = est.ekf.measurements
    gated = flag_spans(meas.t, meas.gated.astype(np.uint8), 1) if meas is not None else []
    fig5 = figure_attitude(tracks, title=f"{stem}: attitude by source (paper Fig. 5)", gated_spans=gated)
    paths.append(str(save_figure(fig5, d / f"{stem}_attitude.{fmt}")))
    kw = {}
    if truth is not None:
        kw = dict(truth_t=truth.t, truth_bias_b=truth.bias_b, truth_scale_b=truth.scale_b)
    fig6 = figure_gyro_calibration(r, title=f"{stem}: gyro bias and scale factor (paper Fig. 6)", **kw)
    paths.append(str(save_figure(fig6, d / f"{stem}_gyro_calibration.{fmt}")))
    return paths


def run(log_path: str, output: str | None = None, plots_dir: str | None = None, *,
        config: EkfConfig | None = None, plot_format: str = "png", truth_path: str | None = None) -> RunSummary:
    """Read a log, run the EKF, write the filtered log and (when plots_dir is given) the figures;
    a simulator truth file, when given, is drawn in the figures."""
    from .io.readers import read_log
    from .simulation.files import read_truth

    truth = read_truth(truth_path) if truth_path is not None else None

    start = time.perf_counter()
    log = read_log(log_path)
    est = estimate(log, config)
    summary = summarize(est, log_path)
    out = output if output is not None else str(default_output_path(log_path))
    summary.outputs.append(write_outputs(est, out, log_path))
    if plots_dir is not None:
        stem = Path(out).name.split(".")[0] if out != "-" else "attlog"
        summary.outputs.extend(write_plots(est, plots_dir, stem, plot_format, truth))
    summary.elapsed_s = time.perf_counter() - start
    return summary
