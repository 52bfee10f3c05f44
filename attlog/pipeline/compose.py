"""`attlog run` as a Python function (run): read → estimate → write → plot, composed from the
stages of this package. No printing here."""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError, NothingToTune
from ..estimation.config import EkfConfig, resolve_sensor_ranges
from ..estimation.tuning import tune as tune_noise
from ..io.formats import output_format
from ..io.tables.writers import open_table
from ..schema import CSV_DECIMALS
from ..simulation.files import read_truth
from ..types import ImuLog
from ..world import resolve_declination
from .estimate import estimate, estimate_stream, smoothed_stream
from .figures import FigureSink, write_plots
from .outputs import (
    TableSink,
    _check_world,
    check_columns,
    default_output_path,
    output_stem,
    run_metadata,
    write_outputs,
)
from .sources import IN_MEMORY_BYTES, open_source
from .summary import RunSummary, SummaryCounts, summarize

if TYPE_CHECKING:
    from ..simulation.simulate import Truth


#: The stages pipeline.run reports to its progress callback, in order ("tuning" only with tune,
#: "smoothing" (the backward pass) only with smooth, "plotting" only with plots_dir).
STAGES = ("reading", "tuning", "filtering", "smoothing", "writing", "plotting")


def run(log_path: str, output: str | None = None, plots_dir: str | None = None, *,
        config: EkfConfig | None = None, plot_format: str = "png", plot_dpi: float | None = None,
        plot_size: tuple[float, float] | None = None, truth_path: str | None = None,
        smooth: bool = False, calibration: Any = None, read_options: dict[str, Any] | None = None,
        include_raw: bool = False, world: str = "ned", tune: bool = False,
        columns: Sequence[str] | None = None, progress: Callable[..., None] | None = None,
        name: str | None = None, chunk_samples: int | None = None,
        in_memory_bytes: int | None = None, mcap_profile: str = "ros2") -> RunSummary:
    """Read a log, apply a calibration (attlog.calibration.calfile.Calibration) when given, run
    the EKF (then the RTS smoother with smooth), write the filtered log and (when plots_dir is
    given) the figures (plot_dpi, plot_size in inches: the report's defaults when None); a
    simulator truth file, when given, is drawn in them. read_options go
    to attlog.io.readers.read_log (fmt, layout, profile, MCAP topics...). tune chooses the noise
    settings from the log itself first (attlog.estimation.tuning, docs/tuning.md). columns
    selects the table's columns (see write_outputs). progress, when given, is called with the
    name of each stage as it starts (one of STAGES), and, while the log streams through the
    filter, with (stage, samples done, samples in all) after each chunk. name, when given, is how the input is
    called in the summary and the output's metadata instead of log_path (a batch worker that
    reads an absolute path reports the path as the user gave it).

    The log is processed chunk by chunk (docs/ekf.md §Logs larger than memory): read, filtered,
    written and decimated for the figures chunk_samples IMU samples at a time
    (pipeline.sources.CHUNK_SAMPLES by default), with the same bytes out as in one pass. An attlog
    serial dump larger than in_memory_bytes (pipeline.sources.IN_MEMORY_BYTES) is never held whole;
    other inputs are read whole first. smooth runs three passes over the chunks (smoothed_stream),
    with 712 bytes per sample on disk while it runs. A .mcap output is a ROS 2 bag written chunk
    by chunk (mcap_profile "ros2", attlog.io.mcap.ros2_result); tune, include_raw and
    mcap_profile "foxglove" need the whole estimate and keep it in memory (the smoother's
    covariances on disk beyond 2 GiB)."""
    current = ""  # the stage the run is in

    def stage(name: str) -> None:
        nonlocal current
        current = name
        if progress is not None:
            progress(name)

    def samples_done(done: int, total: int) -> None:
        if progress is not None:
            progress(current, done, total)

    columns = check_columns(columns, output)  # a bad selection fails before the work, not after it
    truth = read_truth(truth_path) if truth_path is not None else None

    start = time.perf_counter()
    config = config or EkfConfig()
    out = output if output is not None else str(default_output_path(log_path))
    label = name if name is not None else ("<stdin>" if log_path == "-" else log_path)
    out_fmt = output_format(out)
    if not out_fmt.TABLE and mcap_profile not in out_fmt.PROFILES:
        raise ConfigError(f"unknown MCAP profile {mcap_profile!r} (known: {', '.join(out_fmt.PROFILES)})")
    whole = tune or (not out_fmt.TABLE and (include_raw or mcap_profile != "ros2"))
    stage("reading")
    source = open_source(log_path, read_options, calibration=calibration, config=config,
                         chunk_samples=chunk_samples,
                         in_memory_bytes=1 << 62 if whole else (IN_MEMORY_BYTES if in_memory_bytes is None
                                                                else in_memory_bytes))
    try:
        config, declination_source = resolve_declination(config, source.meta)
        config = resolve_sensor_ranges(config, source.meta)
        if whole:
            assert source.log is not None
            summary = _run_whole(source.log, out, plots_dir, config, stage, log_path=log_path, label=label,
                                 name=name, plot_format=plot_format, plot_dpi=plot_dpi, plot_size=plot_size,
                                 truth=truth, smooth=smooth,
                                 include_raw=include_raw, world=world, tune=tune, columns=columns,
                                 mcap_profile=mcap_profile)
        else:
            stage("filtering")
            store = None
            stream = estimate_stream(source, config)
            _check_world(world, stream.init.mode)
            if smooth:
                stream, store = smoothed_stream(stream, stage)
            try:
                meta = run_metadata(label, stream.init.mode, source.meta, config, smooth, world, source.reference)
                stats = source.stats
                counts = SummaryCounts(config.measurement_model == "quaternion")
                figs = FigureSink(stats.n_imu, stats.n_mag_attached, smooth) if plots_dir is not None else None
                protect = [log_path] if log_path and log_path != "-" else []
                if out_fmt.TABLE:
                    output_cm = open_table(out, meta, protect=protect, background=True, decimals=CSV_DECIMALS)
                else:
                    output_cm = out_fmt.open_result(out, source.meta, stream.init.mode, meta, protect=protect)
                with output_cm as writer:
                    sink = (TableSink(writer, world, columns, source.reference if stream.init.mode == "ned" else None)
                            if out_fmt.TABLE else writer)
                    done = 0
                    for piece in stream:
                        sink.add(piece)
                        counts.add(piece)
                        if figs is not None:
                            figs.add(piece)
                        done += len(piece.result)
                        samples_done(done, stats.n_imu)
                    stage("writing")
            finally:
                if store is not None:
                    store.close()
            summary = counts.summary(label, stats, stream.init, stream.update_rate_hz, source.report, smooth,
                                     source.mag_delay)
            summary.warnings[:0] = source.meta.extra.get("warnings", [])
            summary.assumptions = list(source.meta.extra.get("assumptions", []))
            summary.outputs.append(out)
            if figs is not None and plots_dir is not None:
                stage("plotting")
                ref = source.reference if stream.init.mode == "ned" else None
                summary.outputs.extend(figs.draw(plots_dir, output_stem(out), plot_format, reference=ref, truth=truth,
                                                 dpi=plot_dpi, figsize=plot_size))
    finally:
        source.close()
    summary.declination_deg, summary.declination_source = config.declination_deg or 0.0, declination_source
    summary.elapsed_s = time.perf_counter() - start
    return summary


def _run_whole(log: ImuLog, out: str, plots_dir: str | None, config: EkfConfig, stage: Callable[[str], None], *,
               log_path: str, label: str, name: str | None, plot_format: str, plot_dpi: float | None,
               plot_size: tuple[float, float] | None, truth: Truth | None, smooth: bool,
               include_raw: bool, world: str, tune: bool, columns: Sequence[str] | None,
               mcap_profile: str = "ros2") -> RunSummary:
    """run() with the whole estimate in memory (--tune, --include-raw, Foxglove .mcap output)."""
    tune_skipped = None
    tuning = None
    if tune:
        stage("tuning")
        try:
            tuned = tune_noise(log.imu, log.mag, config)
            config, tuning = tuned.config, tuned.to_dict()
        except NothingToTune as exc:  # nothing to tune against (no magnetometer updates); a bug is not caught
            tune_skipped = f"--tune skipped: {exc}"
    stage("filtering")
    est = estimate(log, config, smooth=smooth, name=label)
    summary = summarize(est, label)
    summary.tuning = tuning
    if tune_skipped:
        summary.warnings.append(tune_skipped)
    stage("writing")
    summary.outputs.append(write_outputs(est, out, log_path, include_raw=include_raw, world=world,
                                         columns=columns, label=name, mcap_profile=mcap_profile))
    if plots_dir is not None:
        stage("plotting")
        summary.outputs.extend(write_plots(est, plots_dir, output_stem(out), plot_format, truth, dpi=plot_dpi,
                                           figsize=plot_size))
    return summary
