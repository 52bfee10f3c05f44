"""`attlog run` as a Python function: read → estimate → write → plot. No printing here.

A run is a stream of chunks (io.sources.LogSource → EstimateStream → EstimateChunk), each
written (TableSink), counted (SummaryCounts) and decimated for the figures (FigureSink) as it
comes, so that memory does not grow with the log (docs/ekf.md §Logs larger than memory);
--smooth streams too, in three passes (smoothed_stream). An estimate held in memory
(estimate(), the Python API, and runs with --tune or .mcap output) goes through the same sinks
as one or a few chunks (Estimate.pieces).
"""
from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import __version__
from .conventions import QUATERNION_CONVENTION
from .estimation.config import EkfConfig
from .estimation.ekf import EkfRun, nominal_step, run_ekf
from .estimation.gyro_integration import integrate_gyro
from .estimation.logstats import LogStats
from .estimation.measurements import AccelMagMeasurements, accel_mag_track
from .io.sources import LogSource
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
    LogMeta,
    ReadReport,
)
from .world import declination_text, resolve_declination

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from .estimation.initialisation import EkfInit
    from .estimation.smoother import SmootherStore
    from .simulation.simulate import Truth


@dataclass(frozen=True)
class EstimateChunk:
    """A run's estimate over consecutive IMU samples (a chunk of the log, or all of it)."""

    offset: int  # index of the first IMU sample in the log
    ekf: EkfResult  # the forward EKF's rows
    gyro: AttitudeTrack  # gyro-only attitude on the same samples
    measurements: AccelMagMeasurements | None  # the magnetometer samples attached here (imu_index into the chunk)
    accel_mag: AttitudeTrack | None  # their accel+mag attitude
    smoothed: EkfResult | None = None

    @property
    def result(self) -> EkfResult:
        """The estimate written out: the smoothed one when there is one, else the forward EKF's."""
        return self.smoothed if self.smoothed is not None else self.ekf


@dataclass(frozen=True)
class Estimate:
    """Everything estimated from one log: the EKF run and Fig. 5's other two sources."""

    log: ImuLog
    config: EkfConfig
    ekf: EkfRun
    gyro: AttitudeTrack
    accel_mag: AttitudeTrack | None
    smoothed: EkfResult | None = None
    name: str = ""  # how the input is called in the summary and the outputs' metadata
    declination_source: str = "default"  # of config.declination_deg: "given", "log" or "default" (world)

    @property
    def result(self) -> EkfResult:
        """The estimate written out: the smoothed one when there is one, else the forward EKF's."""
        return self.smoothed if self.smoothed is not None else self.ekf.result

    @functools.cached_property
    def summary(self) -> RunSummary:
        """What the run did (RunSummary); its str is what `attlog run` prints."""
        return summarize(self, self.name)

    def to_dataframe(self, *, world: str = "ned", columns: str | Sequence[str] | None = None) -> pd.DataFrame:
        """The output table as a pandas DataFrame, one row per IMU sample: the columns, names and
        units of the CSV that `attlog run` writes (attlog.schema.COLUMNS; angles in degrees, rates
        in °/s). attrs["units"] maps each column to its unit, attrs["metadata"] holds the lines
        the CSV carries (frames, quaternion convention, provenance). world "enu" as --world."""
        import pandas as pd

        from .schema import COLUMNS, result_columns

        chosen = check_columns(columns, None)
        _check_world(world, self.ekf.init.mode)
        meas = self.ekf.measurements
        cols = result_columns(self.result, self.gyro, self.accel_mag, meas.imu_index if meas is not None else None,
                              world)
        if chosen is not None:
            cols = {name: cols[name] for name in chosen}
        df = pd.DataFrame(cols, copy=False)
        units = dict((name, unit) for name, unit, _ in COLUMNS)
        df.attrs["units"] = {name: units[name] for name in df.columns}
        df.attrs["metadata"] = output_metadata(self, self.name, world)
        return df

    def figures(self, *, truth: Truth | None = None) -> tuple[Figure, Figure]:
        """The Fig. 5-style attitude comparison and the Fig. 6-style gyro calibration figures as
        matplotlib Figures, as `attlog run --plots` draws them (truth drawn when given)."""
        stem = output_stem(self.name) if self.name else "attlog"
        return figure_sink(self).figures(stem, reference=self.drawn_reference, truth=truth)

    def write(self, output: str | Path, *, plots: str | Path | None = None, plot_format: str = "png",
              world: str = "ned", columns: str | Sequence[str] | None = None,
              include_raw: bool = False) -> list[str]:
        """Write the output table as `attlog run` does (.csv, .csv.gz, .parquet, .mcap, or '-' for
        CSV on stdout; atomically, never over the input) and, with plots, the two figures into that
        directory; returns the paths written."""
        paths = [write_outputs(self, output, self.name, include_raw=include_raw, world=world,
                               columns=columns)]
        if plots is not None:
            paths += write_plots(self, plots, output_stem(output), plot_format)
        return paths

    @property
    def drawn_reference(self) -> AttitudeTrack | None:
        """The log's reference attitude when the figures can draw it (an absolute attitude, init ned)."""
        return self.log.reference if self.ekf.init.mode == "ned" else None

    def pieces(self, size: int | None = None) -> Iterator[EstimateChunk]:
        """The estimate as EstimateChunks of `size` IMU samples (default: one), views of its arrays."""
        n = len(self.ekf.result)
        size = max(1, int(size or n))
        meas = self.ekf.measurements
        for a in range(0, n, size):
            b = min(n, a + size)
            part = None
            am = None
            if meas is not None:
                i, j = np.searchsorted(meas.imu_index, [a, b], side="left")
                part = meas.rows(i, j, a)
                if self.accel_mag is not None:
                    am = AttitudeTrack(self.accel_mag.t[i:j], self.accel_mag.q_nb[i:j], self.accel_mag.source)
            gyro = AttitudeTrack(self.gyro.t[a:b], self.gyro.q_nb[a:b], self.gyro.source)
            yield EstimateChunk(a, _result_rows(self.ekf.result, a, b), gyro, part, am,
                                _result_rows(self.smoothed, a, b) if self.smoothed is not None else None)


def _result_rows(r: EkfResult, a: int, b: int) -> EkfResult:
    if a == 0 and b == len(r):
        return r
    return EkfResult(r.t[a:b], r.q_nb[a:b], r.bias_b[a:b], r.scale_b[a:b], r.sigma_att[a:b], r.sigma_bias[a:b],
                     r.sigma_scale[a:b], r.flags[a:b], r.x_final, r.P_final)


class EstimateStream:
    """The estimate of a log given as chunks (io.sources.LogSource), chunk by chunk: the EKF
    (estimation.stream.EkfStream), the gyro-only integration and the accel+mag attitudes, each
    carrying its state across chunks. Initialisation reads the chunks up to the end of the
    still start-up period first. Iterating gives one EstimateChunk per chunk of the source.
    smoothed: a SmootherStore whose backward pass has run; its rows are attached as each chunk's
    smoothed rows. init: the initialisation already made for this source (a second pass)."""

    def __init__(self, source: LogSource, config: EkfConfig, *, smoothed: SmootherStore | None = None,
                 init: EkfInit | None = None) -> None:
        from .estimation.gyro_integration import GyroIntegrator
        from .estimation.initialisation import initialise_chunks
        from .estimation.stream import EkfStream

        stats = source.stats
        self.source = source
        self.config = config
        self.smoothed = smoothed
        self.init = init if init is not None else initialise_chunks(
            source.init_chunks, config, n_imu=stats.n_imu, dt_median=stats.dt_median, n_mag=stats.n_mag)
        self.ekf = EkfStream(config, self.init, stats)
        x0 = self.init.x0
        self.gyro = GyroIntegrator(x0[:4], x0[4:7], x0[7:10], max_dt=config.max_dt_factor * stats.nominal_step)

    @property
    def update_rate_hz(self) -> float:
        return self.ekf.settings.update_rate_hz

    def __iter__(self) -> Iterator[EstimateChunk]:
        for chunk in self.source.chunks():
            step = self.ekf.step(chunk)
            am = accel_mag_track(step.measurements) if step.measurements is not None else None
            sm = self.smoothed.rows(chunk.offset, step.result) if self.smoothed is not None else None
            yield EstimateChunk(chunk.offset, step.result, self.gyro.step(chunk.imu), step.measurements, am, sm)


def estimate_stream(source: LogSource, config: EkfConfig) -> EstimateStream:
    """The estimate of a log source, chunk by chunk (EstimateStream)."""
    return EstimateStream(source, config)


def smoothed_stream(forward: EstimateStream,
                    progress: Callable[[str], None] | None = None) -> tuple[EstimateStream, SmootherStore]:
    """The RTS-smoothed estimate of a log source, chunk by chunk, from its (not yet iterated)
    forward stream, in three passes over the source: the forward EKF with its covariances kept
    on disk (estimation.smoother.SmootherStore), the backward pass from the end, then the
    forward EKF again with the smoothed rows attached (the returned stream). Memory holds a
    chunk; the disk holds 712 bytes per sample until the store is closed (the caller's job).
    progress, when given, is called with "smoothing" as the backward pass starts."""
    from .estimation.ekf import KernelOutputs
    from .estimation.ekf_model import N_STATE
    from .estimation.smoother import SmootherStore

    source, ekf = forward.source, forward.ekf
    s = ekf.settings
    store = SmootherStore(source.stats.n_imu, s.params, s.calibrate, s.world_axes)
    try:
        for chunk in source.chunks():
            m = len(chunk.imu)
            step = ekf.step(chunk, KernelOutputs.allocate(m, np.empty((m, N_STATE, N_STATE))))
            store.add(chunk.imu.omega_b, step.out)
        if progress is not None:
            progress("smoothing")
        store.backward(source.chunk_samples)
        return EstimateStream(source, forward.config, smoothed=store, init=forward.init), store
    except BaseException:
        store.close()
        raise


@dataclass
class RunSummary:
    """What a run did, for people (`attlog run`) and scripts (`--json`). The *_pct counts are
    percentages of the magnetometer's update instants: the IMU samples holding a magnetometer
    sample the filter updates with (at most max_update_hz per second)."""

    input: str
    samples: int
    duration_s: float
    imu_rate_hz: float
    mag_samples: int
    mag_rate_hz: float  # the magnetometer's mean rate over the log
    update_rate_hz: float  # the filter's measurement updates per second (at most max_update_hz)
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
    mag_delay_ms: float = 0.0  # removed from the magnetometer's time stamps (calibration.timing)
    mag_delay_note: str = ""  # why none was removed, when the log could not tell
    tuning: dict[str, Any] | None = None
    read_skipped: dict[str, int] = field(default_factory=dict)
    input_rows: int = 0
    outputs: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0
    declination_deg: float | None = None  # the filter's, ° (world.resolve_declination)
    declination_source: str = ""  # "given", "log" (the log's metadata) or "default" (0)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def read_warning(self) -> str | None:
        """One warning line about what the reader dropped or flagged, with counts, or None."""
        skipped = {k: v for k, v in self.read_skipped.items() if v}
        if not skipped:
            return None
        truncated = skipped.pop("truncated file", 0)
        nonfinite = skipped.pop("non-finite values", 0)
        parts = []
        if truncated:
            parts.append("the file is truncated (compressed stream ends early; the rest of the log is lost)")
        if skipped:
            reasons = ", ".join(f"{k}: {v}" for k, v in skipped.items())
            parts.append(f"damaged or skipped input ({reasons}; {self.input_rows} records read)")
        if nonfinite:
            parts.append(f"{nonfinite} samples with NaN/inf values kept but not used by the filter")
        return (f"attlog: warning: {self.input}: " + "; ".join(parts)
                + f"; used {self.samples} IMU samples over {self.duration_s:.1f} s")

    def lines(self) -> list[str]:
        """The summary as `attlog run` prints it, line by line."""
        lines = [
            f"{self.input or '<arrays>'}: {self.samples} IMU samples over {self.duration_s:.1f} s "
            f"({self.imu_rate_hz:.1f} Hz), {self.mag_samples} magnetometer samples ({self.mag_rate_hz:.1f} Hz); "
            f"filter updates at {self.update_rate_hz:.1f} Hz",
            f"  still start-up {self.still_start_s:.1f} s; init {self.init}"
            + (f", inclination {self.inclination_deg:.1f}°" if self.inclination_deg is not None else "")
            + (f", {declination_text(self.declination_deg, self.declination_source)}" if self.init == "ned" else ""),
            f"  magnetometer updates used {self.mag_used_pct:.1f} % (tilt {self.tilt_used_pct:.1f} %, heading "
            f"{self.heading_used_pct:.1f} %); accelerometer gated {self.gated_pct:.1f} %, tilt rejected "
            f"{self.tilt_rejected_pct:.1f} %, heading rejected {self.heading_rejected_pct:.1f} %, field disturbed "
            f"{self.mag_disturbed_pct:.1f} %, invalid {self.invalid_accel_mag}",
            f"  skipped samples {self.skipped_samples}, bad time steps {self.bad_time_steps}"
            + ("; RTS-smoothed" if self.smoothed else ""),
            f"  magnetometer delay behind the gyro {self.mag_delay_ms:.1f} ms removed"
            + (f" (none: {self.mag_delay_note})" if self.mag_delay_note else ""),
            f"  final gyro bias (°/s)   x y z: {_pm(self.bias_dps, self.bias_sigma_dps, 3)}",
            f"  final gyro scale factor x y z: {_pm(self.scale, self.scale_sigma, 4)}",
        ]
        if self.tuning:
            vals = ", ".join(f"{k} = {_short(p['tuned'])}" for k, p in self.tuning.get("params", {}).items())
            lines.append(f"  tuned from the log: {vals}")
        if self.outputs:
            lines.append("  wrote " + ", ".join(self.outputs))
        return lines

    def __str__(self) -> str:
        return "\n".join(self.lines())


def _pm(values: Sequence[float], sigmas: Sequence[float], digits: int) -> str:
    """'+1.040±0.015  +0.819±0.017 ...' for the summary's final estimates."""
    return "  ".join(f"{a:+.{digits}f}±{s:.{digits}f}" for a, s in zip(values, sigmas))


def _short(v: Any) -> str:
    """A tuned setting in 3 significant digits (a list as [a, b, c])."""
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]" if isinstance(v, list) else f"{v:.3g}"


def estimate(log: ImuLog, config: EkfConfig | None = None, *, smooth: bool = False, name: str = "") -> Estimate:
    """Run the EKF (and, with smooth, the RTS smoother after it) and the two single-source
    attitudes (gyro-only from the EKF's initial state, accel+mag alone) on a log held in
    memory; name is how the summary and the outputs' metadata call the input."""
    config, declination_source = resolve_declination(config or EkfConfig(), log.meta)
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
    return Estimate(log, config, ekf, gyro, am, smoothed, name, declination_source)


class SummaryCounts:
    """The counts of a RunSummary, added up chunk by chunk (EstimateChunk)."""

    def __init__(self, quaternion_model: bool) -> None:
        self.quaternion_model = quaternion_model
        self.rows = 0  # the update instants (LogStats.mag_update_rows), set by summary()
        self.used = self.tilt_used = self.heading_used = 0
        self.gated = self.tilt_rejected = self.heading_rejected = self.disturbed = 0
        self.invalid = self.skipped = self.bad_dt = 0
        self.last: EkfResult | None = None

    def add(self, piece: EstimateChunk) -> None:
        r = piece.result
        meas = piece.measurements
        if meas is not None:
            self.invalid += int(np.count_nonzero(~meas.valid))
            # the IMU intervals that held a magnetometer sample (flags only at the update instants)
            f = r.flags[np.unique(meas.imu_index)]
            used = f & FLAG_MAG_USED > 0
            bad_tilt = (f & (FLAG_GATED | FLAG_TILT_REJECTED | FLAG_INVALID_MEAS)) > 0
            bad_heading = (f & (FLAG_HEADING_REJECTED | FLAG_MAG_DISTURBED | FLAG_INVALID_MEAS)) > 0
            if self.quaternion_model:  # the paper's measurement: both or nothing
                bad_tilt = bad_heading = ~used
            self.used += int(np.count_nonzero(used))
            self.tilt_used += int(np.count_nonzero(used & ~bad_tilt))
            self.heading_used += int(np.count_nonzero(used & ~bad_heading))
            self.gated += int(np.count_nonzero(f & FLAG_GATED))
            self.tilt_rejected += int(np.count_nonzero(f & FLAG_TILT_REJECTED))
            self.heading_rejected += int(np.count_nonzero(f & FLAG_HEADING_REJECTED))
            self.disturbed += int(np.count_nonzero(f & FLAG_MAG_DISTURBED))
        self.skipped += int(np.count_nonzero(r.flags & FLAG_SKIPPED))
        self.bad_dt += int(np.count_nonzero(r.flags & FLAG_BAD_DT))
        if len(r):
            self.last = _result_rows(r, len(r) - 1, len(r))

    def pct(self, count: int) -> float:
        return 100.0 * count / self.rows if self.rows else 0.0

    def summary(self, input_name: str, stats: LogStats, init: Any, update_rate_hz: float, report: ReadReport,
                smoothed: bool, mag_delay: Any = None) -> RunSummary:
        """The RunSummary of the counts, with the whole log's statistics, initialisation and the
        magnetometer delay removed (calibration.timing.MagDelay)."""
        n, n_mag = stats.n_imu, stats.n_mag
        self.rows = stats.mag_update_rows  # flags are set at update instants only
        duration = float(stats.t_last - stats.t_first)
        warnings = []
        if n_mag == 0:
            warnings.append("no magnetometer samples: attitude from gyro integration only (no correction)"
                            if self.quaternion_model else
                            "no magnetometer samples: heading from gyro integration only (tilt from the accelerometer)")
        if self.rows and self.disturbed > 0.5 * self.rows:
            warnings.append(f"the magnetometer disagreed with the start-up field on {self.pct(self.disturbed):.0f} % "
                            "of its samples (heading from the gyros there): calibrate it or check for magnetic disturbance")
        still = init.still
        if still is None:
            warnings.append("no still start-up period found: initial gyro biases set to 0")
        last = self.last
        assert last is not None
        return RunSummary(
            input=input_name,
            samples=n,
            duration_s=duration,
            imu_rate_hz=(n - 1) / duration if duration > 0 else 0.0,
            mag_samples=n_mag,
            mag_rate_hz=n_mag / duration if duration > 0 else 0.0,
            update_rate_hz=update_rate_hz,
            mag_used_pct=self.pct(self.used),
            tilt_used_pct=self.pct(self.tilt_used),
            heading_used_pct=self.pct(self.heading_used),
            gated_pct=self.pct(self.gated),
            tilt_rejected_pct=self.pct(self.tilt_rejected),
            heading_rejected_pct=self.pct(self.heading_rejected),
            mag_disturbed_pct=self.pct(self.disturbed),
            invalid_accel_mag=self.invalid,
            skipped_samples=self.skipped,
            bad_time_steps=self.bad_dt,
            still_start_s=still.duration if still is not None else 0.0,
            init=init.mode,
            inclination_deg=init.inclination_deg,
            bias_dps=np.degrees(last.bias_b[0]).tolist(),
            bias_sigma_dps=np.degrees(last.sigma_bias[0]).tolist(),
            scale=last.scale_b[0].tolist(),
            scale_sigma=last.sigma_scale[0].tolist(),
            smoothed=smoothed,
            mag_delay_ms=1000.0 * mag_delay.delay_s if mag_delay is not None else 0.0,
            mag_delay_note=mag_delay.reason if mag_delay is not None else "",
            read_skipped=dict(report.skipped),
            input_rows=int(report.rows),
            warnings=warnings,
        )


def summarize(est: Estimate, input_name: str = "") -> RunSummary:
    """Counts and final estimates of a run (samples, rates, % magnetometer updates used, % gated,
    final bias and scale with 1σ)."""
    counts = SummaryCounts(est.config.measurement_model == "quaternion")
    for piece in est.pieces():
        counts.add(piece)
    stats = LogStats.of(est.log.imu, est.log.mag, est.config.max_update_hz)
    summary = counts.summary(input_name, stats, est.ekf.init, est.ekf.update_rate_hz, est.log.report,
                             est.smoothed is not None, est.ekf.mag_delay)
    summary.declination_deg, summary.declination_source = est.config.declination_deg or 0.0, est.declination_source
    summary.warnings[:0] = est.log.meta.extra.get("warnings", [])
    return summary


def run_metadata(input_name: str, init_mode: str, meta: LogMeta, config: EkfConfig, smoothed: bool,
                 world: str = "ned") -> dict[str, str]:
    """Metadata written beside the output table: frames, quaternion convention, provenance."""
    if init_mode == "ned":
        world = world.upper()
    else:
        world = "start frame (attitude relative to the first sample)"
    return {
        "attlog_version": __version__,
        "input": input_name,
        "world_frame": world,
        "body_frame": meta.body_frame,
        "quaternion": QUATERNION_CONVENTION,
        "euler": "ZYX aerospace: C_nb = Rz(yaw) Ry(pitch) Rx(roll), degrees",
        "time": "seconds since the log's first sample",
        "estimate": "RTS-smoothed EKF (uses the whole log)" if smoothed else "forward EKF (causal)",
        "config": repr(config),
    } | {k: str(v) for k, v in (("t0_utc_ns", meta.t0_utc_ns),
                                ("t_first_s", meta.extra.get("t_first_s"))) if v is not None} | (
        {"declination_deg": repr(float(config.declination_deg or 0.0))} if init_mode == "ned" else {})


def output_metadata(est: Estimate, input_name: str, world: str = "ned") -> dict[str, str]:
    """Metadata written beside the output table of an Estimate (run_metadata)."""
    return run_metadata(input_name, est.ekf.init.mode, est.log.meta, est.config, est.smoothed is not None, world)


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


class TableSink:
    """The output table of a run, written chunk by chunk (attlog.io.csv_log.open_table)."""

    def __init__(self, writer: Any, world: str, columns: Sequence[str] | None) -> None:
        self.writer = writer
        self.world = world
        self.columns = columns

    def add(self, piece: EstimateChunk) -> None:
        from .schema import result_columns

        meas = piece.measurements
        cols = result_columns(piece.result, piece.gyro, piece.accel_mag,
                              meas.imu_index if meas is not None else None, self.world)
        if self.columns is not None:
            cols = {name: cols[name] for name in self.columns}
        self.writer.write(cols)


def _check_world(world: str, init_mode: str) -> None:
    if world == "enu" and init_mode != "ned":
        from .errors import ConfigError

        raise ConfigError("--world enu needs an absolute attitude (init ned), not one relative to the start")


#: Rows written per call when an estimate in memory is written out (bounded temporaries).
WRITE_ROWS = 1 << 18


def write_outputs(est: Estimate, output: str | Path, input_name: str, *, include_raw: bool = False,
                  world: str = "ned", columns: Sequence[str] | None = None, label: str | None = None) -> str:
    """Write the output table (.csv, .csv.gz, .parquet, or '-' for CSV on stdout) or a
    Foxglove-viewable .mcap (include_raw: copy an MCAP input's sensor channels), atomically.
    input_name is the input's path (never overwritten); label, when given, names it in the
    metadata instead. columns: write only these table columns, in this order
    (attlog.schema.select_columns; not for .mcap)."""
    from .io.csv_log import open_table

    columns = check_columns(columns, output)
    _check_world(world, est.ekf.init.mode)
    meta = output_metadata(est, input_name if label is None else label, world)
    out = str(output)
    protect = [input_name] if input_name and input_name != "-" else []
    if out.endswith(".mcap"):
        from .io.mcap_writer import write_mcap_result

        raw = input_name if include_raw else None
        write_mcap_result(out, est, include_raw_from=raw, world=world, metadata=meta, protect=protect)
        return out
    with open_table(out, meta, protect=protect) as writer:
        sink = TableSink(writer, world, columns)
        for piece in est.pieces(WRITE_ROWS):
            sink.add(piece)
    return out


class FigureSink:
    """The data of the Fig. 5 and Fig. 6-style figures of a run, decimated chunk by chunk
    (attlog.report.streaming): nothing of the log's length is kept."""

    def __init__(self, n_imu: int, n_accel_mag: int, smoothed: bool, max_points: int | None = None) -> None:
        from .report.axes import DEFAULT_MAX_POINTS
        from .report.streaming import EnvelopeDecimator, LineDecimator, SpanAccumulator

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
        from .report.figures import _euler_deg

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
             truth: Truth | None = None) -> list[str]:
        """Save both figures (plot_paths); reference and truth tracks are drawn whole."""
        from .report import save_figure

        paths = []
        for fig, path in zip(self.figures(stem, reference=reference, truth=truth), plot_paths(plots_dir, stem, fmt)):
            paths.append(str(save_figure(fig, path)))
        return paths

    def figures(self, stem: str, *, reference: AttitudeTrack | None = None,
                truth: Truth | None = None) -> tuple[Figure, Figure]:
        """The Fig. 5-style attitude and Fig. 6-style gyro calibration figures (matplotlib)."""
        from .report import figure_attitude, figure_gyro_calibration
        from .report.streaming import CalibrationBands, DecimatedTrack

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
                               gated_spans=self.gated.finish(), max_points=self.max_points)
        kw = {}
        if truth is not None:
            kw = dict(truth_t=truth.t, truth_bias_b=truth.bias_b, truth_scale_b=truth.scale_b)
        bands = CalibrationBands({k: e.envelope() for k, e in self.bands.items()}, self.t0 or 0.0, self.t1)
        fig6 = figure_gyro_calibration(bands, title=f"{stem}: gyro bias and scale factor (paper Fig. 6)",
                                       max_points=self.max_points, **kw)
        return fig5, fig6


def figure_sink(est: Estimate) -> FigureSink:
    """The figures' data of an estimate in memory (FigureSink), added piece by piece."""
    n_am = len(est.accel_mag) if est.accel_mag is not None else 0
    figs = FigureSink(len(est.ekf.result), n_am, est.smoothed is not None)
    for piece in est.pieces(WRITE_ROWS):
        figs.add(piece)
    return figs


def write_plots(est: Estimate, plots_dir: str | Path, stem: str, fmt: str = "png",
                truth: Truth | None = None) -> list[str]:
    """Fig. 5-style attitude comparison and Fig. 6-style gyro calibration figures (truth drawn when given)."""
    return figure_sink(est).draw(plots_dir, stem, fmt, reference=est.drawn_reference, truth=truth)


def plot_paths(plots_dir: str | Path, stem: str, fmt: str = "png") -> tuple[Path, Path]:
    """The two figures write_plots writes: PLOTS_DIR/STEM_attitude.FMT, STEM_gyro_calibration.FMT."""
    d = Path(plots_dir)
    return d / f"{stem}_attitude.{fmt}", d / f"{stem}_gyro_calibration.{fmt}"


#: Name endings output_stem removes: those of the logs attlog reads and writes, and `.attlog`.
STEM_SUFFIXES = (".gz", ".csv", ".bin", ".txt", ".mcap", ".parquet", ".attlog")


def output_stem(output: str | Path) -> str:
    """The figures' name stem of an output (or input): its name without the known endings, any
    case (`out/f.attlog.csv` → `f`, `f.v2.bin` → `f.v2`, `.a.bin` → `.a`; '-' → `attlog`)."""
    if str(output) == "-":
        return "attlog"
    stem = Path(output).name
    while True:
        end = next((s for s in STEM_SUFFIXES if stem.lower().endswith(s) and len(stem) > len(s)), None)
        if end is None:
            return stem
        stem = stem[: -len(end)]


#: The stages pipeline.run reports to its progress callback, in order ("tuning" only with tune,
#: "smoothing" (the backward pass) only with smooth, "plotting" only with plots_dir).
STAGES = ("reading", "tuning", "filtering", "smoothing", "writing", "plotting")


def run(log_path: str, output: str | None = None, plots_dir: str | None = None, *,
        config: EkfConfig | None = None, plot_format: str = "png", truth_path: str | None = None,
        smooth: bool = False, calibration: Any = None, read_options: dict[str, Any] | None = None,
        include_raw: bool = False, world: str = "ned", tune: bool = False,
        columns: Sequence[str] | None = None, progress: Callable[[str], None] | None = None,
        name: str | None = None, chunk_samples: int | None = None,
        in_memory_bytes: int | None = None) -> RunSummary:
    """Read a log, apply a calibration (attlog.calibration.calfile.Calibration) when given, run
    the EKF (then the RTS smoother with smooth), write the filtered log and (when plots_dir is
    given) the figures; a simulator truth file, when given, is drawn in them. read_options go
    to attlog.io.readers.read_log (fmt, layout, profile, MCAP topics...). tune chooses the noise
    settings from the log itself first (attlog.estimation.tuning, docs/tuning.md). columns
    selects the table's columns (see write_outputs). progress, when given, is called with the
    name of each stage as it starts (one of STAGES). name, when given, is how the input is
    called in the summary and the output's metadata instead of log_path (a batch worker that
    reads an absolute path reports the path as the user gave it).

    The log is processed chunk by chunk (docs/ekf.md §Logs larger than memory): read, filtered,
    written and decimated for the figures chunk_samples IMU samples at a time
    (io.sources.CHUNK_SAMPLES by default), with the same bytes out as in one pass. An attlog
    serial dump larger than in_memory_bytes (io.sources.IN_MEMORY_BYTES) is never held whole;
    other inputs are read whole first. smooth runs three passes over the chunks (smoothed_stream),
    with 712 bytes per sample on disk while it runs. tune and .mcap output need the whole
    estimate and keep it in memory (the smoother's covariances on disk beyond 2 GiB)."""
    from .io.csv_log import open_table
    from .io.sources import IN_MEMORY_BYTES, open_source
    from .simulation.files import read_truth

    def stage(name: str) -> None:
        if progress is not None:
            progress(name)

    columns = check_columns(columns, output)  # a bad selection fails before the work, not after it
    truth = read_truth(truth_path) if truth_path is not None else None

    start = time.perf_counter()
    config = config or EkfConfig()
    out = output if output is not None else str(default_output_path(log_path))
    label = name if name is not None else ("<stdin>" if log_path == "-" else log_path)
    whole = tune or out.endswith(".mcap")
    stage("reading")
    source = open_source(log_path, read_options, calibration=calibration, config=config,
                         chunk_samples=chunk_samples,
                         in_memory_bytes=1 << 62 if whole else (IN_MEMORY_BYTES if in_memory_bytes is None
                                                                else in_memory_bytes))
    try:
        config, declination_source = resolve_declination(config, source.meta)
        if whole:
            assert source.log is not None
            summary = _run_whole(source.log, out, plots_dir, config, stage, log_path=log_path, label=label,
                                 name=name, plot_format=plot_format, truth=truth, smooth=smooth,
                                 include_raw=include_raw, world=world, tune=tune, columns=columns)
        else:
            stage("filtering")
            store = None
            stream = estimate_stream(source, config)
            _check_world(world, stream.init.mode)
            if smooth:
                stream, store = smoothed_stream(stream, stage)
            try:
                meta = run_metadata(label, stream.init.mode, source.meta, config, smooth, world)
                stats = source.stats
                counts = SummaryCounts(config.measurement_model == "quaternion")
                figs = FigureSink(stats.n_imu, stats.n_mag_attached, smooth) if plots_dir is not None else None
                protect = [log_path] if log_path and log_path != "-" else []
                with open_table(out, meta, protect=protect, background=True) as writer:
                    sink = TableSink(writer, world, columns)
                    for piece in stream:
                        sink.add(piece)
                        counts.add(piece)
                        if figs is not None:
                            figs.add(piece)
                    stage("writing")
            finally:
                if store is not None:
                    store.close()
            summary = counts.summary(label, stats, stream.init, stream.update_rate_hz, source.report, smooth,
                                     source.mag_delay)
            summary.warnings[:0] = source.meta.extra.get("warnings", [])
            summary.outputs.append(out)
            if figs is not None and plots_dir is not None:
                stage("plotting")
                ref = source.reference if stream.init.mode == "ned" else None
                summary.outputs.extend(figs.draw(plots_dir, output_stem(out), plot_format, reference=ref, truth=truth))
    finally:
        source.close()
    summary.declination_deg, summary.declination_source = config.declination_deg or 0.0, declination_source
    summary.elapsed_s = time.perf_counter() - start
    return summary


def _run_whole(log: ImuLog, out: str, plots_dir: str | None, config: EkfConfig, stage: Callable[[str], None], *,
               log_path: str, label: str, name: str | None, plot_format: str, truth: Truth | None, smooth: bool,
               include_raw: bool, world: str, tune: bool, columns: Sequence[str] | None) -> RunSummary:
    """run() with the whole estimate in memory (--tune, .mcap output)."""
    tune_skipped = None
    tuning = None
    if tune:
        from .estimation.tuning import tune as tune_noise

        stage("tuning")
        try:
            tuned = tune_noise(log.imu, log.mag, config)
            config, tuning = tuned.config, tuned.to_dict()
        except ValueError as exc:  # nothing to tune against (no magnetometer updates)
            tune_skipped = f"--tune skipped: {exc}"
    stage("filtering")
    est = estimate(log, config, smooth=smooth, name=label)
    summary = summarize(est, label)
    summary.tuning = tuning
    if tune_skipped:
        summary.warnings.append(tune_skipped)
    stage("writing")
    summary.outputs.append(write_outputs(est, out, log_path, include_raw=include_raw, world=world,
                                         columns=columns, label=name))
    if plots_dir is not None:
        stage("plotting")
        summary.outputs.extend(write_plots(est, plots_dir, output_stem(out), plot_format, truth))
    return summary
