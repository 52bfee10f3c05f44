"""The `attlog` command line: parse, lazy-import, call one documented function, print, exit code.

Exit codes: 0 ok, 1 no useful output (one `attlog: error: …` line on stderr), 2 usage
(one `attlog: error: …` line naming the option), 130 interrupted (Ctrl-C), 143 terminated
(SIGTERM); an interrupted run leaves no partial output (attlog.interrupt). Results go to stdout,
diagnostics (warnings, errors, and the summary when the table itself goes to stdout) to stderr.

Every command body runs inside :func:`error_boundary`; usage errors are turned into one line by
:class:`AttlogGroup`. Neither ever lets a traceback through (set ``ATTLOG_DEBUG=1`` to see the
traceback of an unexpected internal error).
"""
from __future__ import annotations

import functools
import json
import math
import os
import sys
from pathlib import Path
from typing import Annotated, Any, Callable, Optional

import typer
from typer.core import TyperGroup

from .io.formats import FORMATS, OUTPUT_SUFFIXES, TABLE_SUFFIXES, or_list

#: Click's usage and base errors, reached through typer's public ``BadParameter`` (newer typers
#: vendor click, older ones depend on it: neither module path is public in both).
UsageError = typer.BadParameter.__bases__[0]
ClickException = UsageError.__bases__[0]

#: Outputs `attlog convert` writes (`attlog run`'s: attlog.settings.RUN_OUTPUT_SUFFIXES).
CONVERT_OUTPUT_SUFFIXES = OUTPUT_SUFFIXES
#: Logs `attlog simulate` writes.
SIM_OUTPUT_SUFFIXES = (".csv", ".csv.gz")
PLOT_FORMATS = ("png", "svg", "pdf")


def _err(msg: str) -> None:
    typer.echo(msg, err=True)


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line (never empty)."""
    text = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    return text or type(exc).__name__


class AttlogGroup(TyperGroup):
    """Typer's group with usage errors as one `attlog: error: …` line (exit 2) instead of a
    boxed panel, and the exit code of the command passed through."""

    def main(self, args: Any = None, prog_name: Optional[str] = None, complete_var: Optional[str] = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        argv = list(sys.argv[1:] if args is None else args)
        try:
            rv = super().main(argv or ["--help"], prog_name, complete_var, standalone_mode=False, **extra)
        except UsageError as exc:
            hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
            _err(f"attlog: error: {_one_line(Exception(exc.format_message()))}{hint}")
            sys.exit(exc.exit_code)
        except ClickException as exc:
            _err(f"attlog: error: {_one_line(Exception(exc.format_message()))}")
            sys.exit(exc.exit_code)
        except typer.Abort as exc:
            from .interrupt import exit_code, message

            cause = exc.__cause__ or exc.__context__ or KeyboardInterrupt()
            _err(message(cause))
            sys.exit(exit_code(cause))
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    cls=AttlogGroup,
    add_completion=False,
    no_args_is_help=True,
    help="Attitude from low-cost IMU logs: quaternion EKF with online gyro calibration.",
    pretty_exceptions_enable=False,
)


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so that the exit flush cannot fail again."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return  # not a real file (tests)
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
    except OSError:
        pass


def error_boundary(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The single error boundary: AttlogError (bad input, settings or data) and OS errors (a
    missing file, a full disk) become one line and exit 1; KeyboardInterrupt exits 130; anything
    else (a ValueError, KeyError … escaping the library) is a bug and reported as an internal
    error (one line, exit 1; ATTLOG_DEBUG=1 re-raises it). Usage errors (click exceptions) pass
    through."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from .errors import AttlogError, OptionError

        try:
            return fn(*args, **kwargs)
        except (ClickException, typer.Exit, typer.Abort):
            raise
        except KeyboardInterrupt as exc:  # Ctrl-C (130), SIGTERM (143), SIGHUP (129): outputs are atomic, none is left half-written
            from .interrupt import exit_code, message

            try:
                _err(message(exc))
            except OSError:  # the terminal that hung up takes no more lines
                pass
            raise typer.Exit(exit_code(exc)) from None
        except BrokenPipeError:
            _silence_stdout()  # the reader went away (`attlog run x -o - | head`)
            raise typer.Exit(1) from None
        except OptionError as exc:  # an option's value no run could take: a usage error (exit 2)
            raise typer.BadParameter(exc.message, param_hint=exc.option) from None
        except AttlogError as exc:  # bad input, settings or data: the user's to fix
            _err(f"attlog: error: {_one_line(exc)}")
            raise typer.Exit(1) from None
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            _err(f"attlog: error: {where}{exc.strerror or _one_line(exc)}")
            raise typer.Exit(1) from None
        except MemoryError:
            _err("attlog: error: out of memory")
            raise typer.Exit(1) from None
        except Exception as exc:  # noqa: BLE001 - the promise is: never a traceback
            if os.environ.get("ATTLOG_DEBUG"):
                raise
            from .errors import internal_error_message

            _err(f"attlog: error: {internal_error_message(exc)}")
            raise typer.Exit(1) from None

    return wrapper


def _read_options(fmt: Optional[str], layout: Optional[Path], profile: Optional[Path], imu_topic: Optional[str],
                  mag_topic: Optional[str], time_source: str, frame: Optional[str], imu: Optional[int] = None,
                  mag: Optional[int] = None, mapping: Optional[Path] = None,
                  board_rotation: Optional[str] = None, raw_scale: Optional[str] = None) -> dict[str, Any]:
    """Reader options of `attlog.io.readers.read_log`, checked (usage errors exit 2)."""
    from .settings import read_options

    return read_options(fmt, layout, profile, imu_topic, mag_topic, time_source, frame, imu=imu, mag=mag,
                        mapping=mapping, board_rotation=board_rotation, raw_scale=raw_scale)


# ------------------------------------------------------------------------------------------
# Checks done before any work, so that a bad path fails in a second, not after the EKF
# (attlog.settings; an OptionError there is a usage error here)
# ------------------------------------------------------------------------------------------


def _check_choice(value: str, allowed: tuple[str, ...], option: str) -> None:
    from .settings import check_choice

    check_choice(value, allowed, option)


def _check_suffix(value: str, allowed: tuple[str, ...], option: str) -> None:
    from .settings import check_suffix

    check_suffix(value, allowed, option)


def _check_can_create(path: Path) -> None:
    """Raise AttlogError unless a file could be created at `path` (parents may be missing)."""
    from .settings import check_can_create

    check_can_create(path)


def _same_path(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def _check_plot_dir(d: Path) -> None:
    from .settings import check_plot_dir

    check_plot_dir(d)


# ------------------------------------------------------------------------------------------
# attlog run
# ------------------------------------------------------------------------------------------


@app.command()
@error_boundary
def run(
    logs: Annotated[Optional[list[str]], typer.Argument(help="Input log(s), any format attlog reads; '-' reads stdin. Several logs (or --from-list) run as a batch into the directory -o.")] = None,
    output: Annotated[Optional[str], typer.Option("-o", "--output", help=f"Output {or_list(OUTPUT_SUFFIXES)}; '-' for CSV on stdout; a directory (ending in /) for a batch. Default: LOG's name + .attlog.csv beside it. Never the input itself.")] = None,
    jobs: Annotated[int, typer.Option("-j", "--jobs", min=1, help="Batch: files processed at once (one process each).")] = 1,
    from_list: Annotated[Optional[str], typer.Option("--from-list", help="Batch: read the input paths, one per line, from this file ('-' for stdin).")] = None,
    out_format: Annotated[str, typer.Option("--out-format", help=f"Batch: suffix of each output, {or_list(OUTPUT_SUFFIXES)}.")] = ".csv",
    strict: Annotated[bool, typer.Option("--strict", help="Batch: exit 3 when outputs were written but input data was lost (damaged frames, skipped rows).")] = False,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Batch: run the files on the dask.distributed cluster at this address (tcp://host:8786) instead of local processes; needs attlog[dask], and workers with attlog and the same paths (docs/batch.md).")] = None,
    quiet: Annotated[bool, typer.Option("-q", "--quiet", help="Print errors only.")] = False,
    plots: Annotated[Optional[Path], typer.Option("--plots", help="Directory for the Fig. 5/6-style plots (default: beside the output).")] = None,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Write no figures.")] = False,
    plot_format: Annotated[str, typer.Option("--plot-format", help="png, svg or pdf.")] = "png",
    dpi: Annotated[Optional[float], typer.Option("--dpi", help="Figures: dots per inch of a PNG (default 120).")] = None,
    figsize: Annotated[Optional[str], typer.Option("--figsize", metavar="W,H", help="Figures: width,height in inches (default 10,7).")] = None,
    config: Annotated[Optional[Path], typer.Option("--config", help="TOML file of filter settings (docs/config.md).")] = None,
    calibration: Annotated[Optional[Path], typer.Option("-c", "--calibration", help="Calibration file from 'attlog calibrate': corrects the sensors and sets the measured noise (under --config and the options here).")] = None,
    declination: Annotated[Optional[float], typer.Option("--declination", help="Magnetic declination (°, + east, -180..180) for true-north heading; default 0 (magnetic north).")] = None,
    inclination: Annotated[Optional[float], typer.Option("--inclination", help="Magnetic inclination (°, + down, -90..90); default: measured at start-up.")] = None,
    gyro_range: Annotated[Optional[str], typer.Option("--gyro-range", help="Gyro measurement range, °/s: one number, or x,y,z (e.g. 500,500,150); readings at it are saturated. Default: the log's metadata, else the rail the log shows.")] = None,
    init: Annotated[Optional[str], typer.Option("--init", help="ned (absolute, default) or relative (q = [1,0,0,0] at start).")] = None,
    truth: Annotated[Optional[str], typer.Option("--truth", help="Simulator truth file to draw in the figures.")] = None,
    fmt: Annotated[Optional[str], typer.Option("--format", help=f"Input format instead of detection: {', '.join(FORMATS)}.")] = None,
    layout: Annotated[Optional[Path], typer.Option("--layout", help="Layout TOML of a text dump or custom binary frame (docs/layouts.md).")] = None,
    profile: Annotated[Optional[Path], typer.Option("--profile", help="Device profile TOML: raw counts → SI (default: the paper's board).")] = None,
    mapping: Annotated[Optional[Path], typer.Option("--mapping", help="CSV input: column mapping TOML (names, units, axes; docs/formats.md).")] = None,
    board_rotation: Annotated[Optional[str], typer.Option("--board-rotation", help="Sensor board mounted turned: roll=180, yaw=90, roll=180,yaw=90 (degrees) or ArduPilot's ROLL_180, YAW_90, ROLL_180_YAW_90; body = rotation · sensor for gyro, accelerometer and magnetometer.")] = None,
    imu_topic: Annotated[Optional[str], typer.Option("--imu-topic", help="MCAP: the IMU topic (default: found by schema).")] = None,
    mag_topic: Annotated[Optional[str], typer.Option("--mag-topic", help="MCAP: the magnetometer topic ('' for none).")] = None,
    time_source: Annotated[str, typer.Option("--time", help="MCAP: header (header.stamp) or log (log_time).")] = "header",
    frame: Annotated[Optional[str], typer.Option("--frame", help="MCAP: body axes of the messages, flu (ROS, default) or frd.")] = None,
    imu: Annotated[Optional[int], typer.Option("--imu", metavar="N", help="Flight-controller log (PX4 ULog, ArduPilot DataFlash, MAVLink tlog): the IMU instance to read (default 0, the primary).")] = None,
    mag: Annotated[Optional[int], typer.Option("--mag", metavar="N", help="Flight-controller log (PX4 ULog, ArduPilot DataFlash, MAVLink tlog): the magnetometer instance to read (default 0, the primary).")] = None,
    raw_scale: Annotated[Optional[str], typer.Option("--raw-scale", metavar="G,A,M", help="MAVLink tlog with RAW_IMU only: its counts' scale, rad/s, m/s² and µT per count.")] = None,
    include_raw: Annotated[bool, typer.Option("--include-raw", help="With MCAP in and .mcap out: copy the input's sensor channels byte for byte.")] = False,
    mcap_profile: Annotated[str, typer.Option("--mcap-profile", help=".mcap output: ros2 (default: a ROS 2 bag, /tf, sensor_msgs/Imu, gyro bias and scale; docs/mcap.md) or foxglove (Foxglove JSON channels with every output column).")] = "ros2",
    preset: Annotated[Optional[str], typer.Option("--preset", help="Named settings under --config: default, or paper (the method as published: improved-TRIAD quaternion measurement, norm gate only).")] = None,
    world: Annotated[str, typer.Option("--world", help="World frame of the output quaternion and Euler angles: ned (default) or enu.")] = "ned",
    tune: Annotated[bool, typer.Option("--tune", help="Choose the measurement and gyro noise from the log itself (innovation likelihood, docs/tuning.md). Opt-in: on the BROAD dev set it does not improve accuracy.")] = False,
    smooth: Annotated[bool, typer.Option("--smooth", help="After the forward EKF, an RTS smoother pass: every sample uses the whole log (712 bytes per sample on disk while it runs).")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the run summary as JSON on stdout.")] = False,
    columns: Annotated[Optional[str], typer.Option("--columns", help=f"Write only these output columns, in this order: a comma list of names from docs/output.md, e.g. t,q_w,q_x,q_y,q_z,roll_deg,pitch_deg,yaw_deg ({', '.join(TABLE_SUFFIXES)}, stdout).")] = None,
) -> None:
    """Estimate attitude from LOG with the EKF; write the filtered log and the figures."""
    from .pipeline import run as run_pipeline
    from .settings import read_log_list, run_settings

    paths = list(logs or []) + (read_log_list(from_list) if from_list is not None else [])
    rs = run_settings(paths, output=output, from_list=from_list is not None, jobs=jobs, out_format=out_format,
                      strict=strict, scheduler=scheduler, plots=plots, no_plots=no_plots, plot_format=plot_format,
                      dpi=dpi, figsize=figsize, config=config, calibration=calibration, declination=declination, inclination=inclination,
                      init=init, truth=truth, fmt=fmt, layout=layout, profile=profile, imu_topic=imu_topic,
                      mag_topic=mag_topic, time_source=time_source, frame=frame, include_raw=include_raw,
                      preset=preset, world=world, tune=tune, smooth=smooth, as_json=as_json, columns=columns,
                      gyro_range=gyro_range, raw_scale=raw_scale, imu=imu, mag=mag, mcap_profile=mcap_profile,
                      mapping=mapping, board_rotation=board_rotation)
    if rs.batch:
        _run_batch(list(rs.logs), rs.output, jobs=jobs, out_format=out_format, strict=strict, quiet=quiet,
                   as_json=as_json, plots_dir=rs.plots_dir, protect=rs.protect, run_kwargs=rs.run_kwargs,
                   scheduler=scheduler)
        return
    from .compiled import prepare_kernels
    from .progress import is_terminal, progress_bar

    prepare_kernels(smooth, announce=not quiet)  # numba's cache cold: say so, compile the filter meanwhile
    to_stdout = rs.output == "-"
    bar_on = is_terminal() and not quiet and not (to_stdout and is_terminal(sys.stdout))  # not over a table on screen
    stages = 3 + int(tune) + int(rs.plots_dir is not None)
    with progress_bar(bar_on, total=stages, name=Path(rs.log).name if rs.log != "-" else "stdin") as bar:
        summary = run_pipeline(rs.log, rs.output, rs.plots_dir, progress=bar.stage, **rs.run_kwargs)
    # -q: errors only (--strict makes lost input an error), and what the result rests on when it
    # was read from the data (units, a reference's frame): never a silent guess
    warning = None if quiet else summary.read_warning()
    if warning:
        _err(warning)
    for w in summary.assumptions if quiet else summary.warnings:
        _err(f"attlog: warning: {w}")
    if as_json:
        typer.echo(json.dumps(_json_safe(summary.to_dict()), indent=2))
    elif not quiet:
        _print_summary(summary, to_stderr=to_stdout)


def _quiet_dask_logging() -> None:
    """Check that Dask is installed (one line otherwise) and keep its client's INFO and WARNING
    chatter (connections, cancelled tasks) off stderr."""
    import logging

    from .batch import DASK_MISSING
    from .errors import AttlogError

    try:
        import distributed  # noqa: F401
    except ImportError:
        raise AttlogError(DASK_MISSING) from None
    for name in ("distributed", "tornado"):
        logging.getLogger(name).setLevel(logging.ERROR)


def _run_batch(paths: list[str], out_dir: str, *, jobs: int, out_format: str, strict: bool, quiet: bool,
               as_json: bool, plots_dir: Optional[str], run_kwargs: dict[str, Any],
               scheduler: Optional[str] = None, protect: tuple[str, ...] = ()) -> None:
    """Run every log (local processes, or the Dask cluster at scheduler), one line (or JSON
    object) per file, a final summary; exit 0 all ok, 1 some failed, 3 with --strict when
    outputs were written but input data was lost. A progress bar on stderr when it is a terminal."""
    from .batch import repeated_inputs, run_batch

    repeats = repeated_inputs(paths)
    if repeats:
        raise typer.BadParameter("the same log is given twice: " + "; ".join(repeats), param_hint="'LOGS'")
    from .progress import is_terminal, progress_bar

    if scheduler is not None:
        _quiet_dask_logging()
        from .batch import check_scheduler_address

        from .errors import ConfigError

        try:
            scheduler = check_scheduler_address(scheduler)
        except ConfigError as exc:
            raise typer.BadParameter(str(exc), param_hint="'--scheduler'") from None
    outcomes = []
    with progress_bar(is_terminal() and not quiet, total=len(paths), what="files") as bar:
        for o in run_batch(paths, out_dir, jobs=jobs, suffix=out_format, plots_dir=plots_dir, scheduler=scheduler,
                           protect=protect, **run_kwargs):
            outcomes.append(o)
            bar.advance(Path(o.input).name)
            if as_json:
                bar.out(json.dumps(_json_safe({"input": o.input, "ok": o.ok, "outputs": list(o.outputs), "error": o.error,
                                               "data_lost": o.data_lost, "summary": o.summary})))
            elif not o.ok:
                bar.err(f"attlog: error: {o.input}: {o.error}" if not o.error.startswith(o.input)
                        else f"attlog: error: {o.error}")
            elif not quiet:
                s = o.summary or {}
                lost = " (input data lost: see attlog info)" if o.data_lost else ""
                bar.out(f"{o.input}: ok, {s.get('samples', 0)} samples, {s.get('duration_s', 0):.1f} s -> "
                        f"{', '.join(o.outputs)}{lost}" + (f" ({o.note})" if o.note else ""))
    failed = sum(not o.ok for o in outcomes)
    lost = sum(o.data_lost for o in outcomes)
    if not quiet:
        _err(f"attlog: {len(outcomes) - failed} of {len(outcomes)} files ok, {failed} failed"
             + (f", {lost} with lost input data" if lost else ""))
    if failed:
        raise typer.Exit(1)
    if strict and lost:
        raise typer.Exit(3)


def _json_safe(obj: Any) -> Any:
    """NaN/inf → null, so that the JSON is valid JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def _print_summary(s: Any, to_stderr: bool) -> None:
    for line in s.lines():
        typer.echo(line, err=to_stderr)


# ------------------------------------------------------------------------------------------
# attlog info, attlog convert
# ------------------------------------------------------------------------------------------


@app.command()
@error_boundary
def info(
    log: Annotated[str, typer.Argument(help="Any log attlog reads; '-' for stdin.")],
    fmt: Annotated[Optional[str], typer.Option("--format", help="Input format instead of detection.")] = None,
    layout: Annotated[Optional[Path], typer.Option("--layout", help="Layout TOML of a text dump or custom binary frame.")] = None,
    profile: Annotated[Optional[Path], typer.Option("--profile", help="Device profile TOML for raw counts.")] = None,
    mapping: Annotated[Optional[Path], typer.Option("--mapping", help="CSV input: column mapping TOML (names, units, axes; docs/formats.md).")] = None,
    board_rotation: Annotated[Optional[str], typer.Option("--board-rotation", help="Sensor board mounted turned: roll=180, yaw=90, roll=180,yaw=90 (degrees) or ArduPilot's ROLL_180, YAW_90, ROLL_180_YAW_90; body = rotation · sensor for gyro, accelerometer and magnetometer.")] = None,
    imu: Annotated[Optional[int], typer.Option("--imu", metavar="N", help="Flight-controller log: the IMU instance (default 0).")] = None,
    mag: Annotated[Optional[int], typer.Option("--mag", metavar="N", help="Flight-controller log: the magnetometer instance (default 0).")] = None,
    raw_scale: Annotated[Optional[str], typer.Option("--raw-scale", metavar="G,A,M", help="MAVLink tlog with RAW_IMU only: its counts' scale, rad/s, m/s² and µT per count.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print as JSON.")] = False,
) -> None:
    """What a log holds: format, streams and their rates (median, jitter), duration, gaps, damage, still periods, the magnetometer's delay behind the gyro."""
    from .info import log_info

    d = log_info(log, **_read_options(fmt, layout, profile, None, None, "header", None, imu, mag, mapping, board_rotation,
                                      raw_scale=raw_scale))
    if as_json:
        typer.echo(json.dumps(_json_safe(d), indent=2, default=str))
        return
    typer.echo(f"{log}: {d['format'] or 'log'}, body frame {d['body_frame']}")
    for name in ("imu", "mag", "reference"):
        st = d[name]
        if st is None:
            typer.echo(f"  {name:<9} none")
            continue
        typer.echo(f"  {name:<9} {st['samples']} samples over {st['duration_s']:.2f} s, {st['rate_hz']:.2f} Hz "
                   f"(median step; mean {st.get('mean_rate_hz', 0):.2f} Hz), jitter {st['jitter_pct']:.1f} %, "
                   f"{st['gaps']} gaps" + (f" (longest {st['longest_gap_s']:.3f} s)" if st["gaps"] else ""))
    if d.get("sources"):
        typer.echo("  from      " + ", ".join(f"{k} {v}" for k, v in d["sources"].items() if v))
    rep = d["read_report"]
    skipped = ", ".join(f"{k} {v}" for k, v in rep["skipped"].items() if v)
    counts = ", ".join(f"{k} {v}" for k, v in (rep["counts"] or {}).items() if v)
    typer.echo(f"  read      {rep['rows']} records" + (f"; skipped: {skipped}" if skipped else "; nothing skipped")
               + (f"; {counts}" if counts else ""))
    spans = ", ".join(f"{s['t_start']:.1f}–{s['t_end']:.1f} s" for s in d["still_periods"]) or "none"
    typer.echo(f"  still     {spans}")
    if d.get("mag_delay") is not None:
        md = d["mag_delay"]
        quarters = ", ".join(f"{q:.0f}" for q in md["quarters_ms"])
        typer.echo(f"  timing    magnetometer {md['delay_ms']:.1f} ms behind the gyro"
                   + (f" (quarters of the log {quarters} ms)" if not md["reason"] else
                      f" (not corrected: {md['reason']})"))
    if "ulog" in d:
        _print_ulog_info(d["ulog"])
    if "dataflash" in d:
        _print_dataflash_info(d["dataflash"])
    if "tlog" in d:
        _print_tlog_info(d["tlog"])
    for kind in ("rosbag2", "rosbag1"):
        if kind in d:
            _print_rosbag_info(d[kind])
    if "mcap" in d:
        m = d["mcap"]
        typer.echo(f"  mcap      {len(m.get('channels', []))} channels; "
                   + ", ".join(f"{k}: {m[k]}" for k in ("indexed", "complete", "stop_reason") if k in m))
        from .io.text import printable

        for ch in m.get("channels", []):  # names from the file, escaped (no terminal control sequences)
            typer.echo(f"    {printable(str(ch.get('topic')))}  {printable(str(ch.get('schema')))}  {ch.get('messages')} msgs  "
                       f"{ch.get('rate_hz') or 0:.1f} Hz")


def _print_ulog_info(u: dict[str, Any]) -> None:
    """The ULog part of `attlog info`: system, dropouts, parameters used, every topic."""
    system = u.get("system", {})
    drops = u.get("dropouts", [])
    typer.echo(f"  ulog      {system.get('sys_name', 'PX4')} {system.get('version', '')} on {system.get('ver_hw', '?')}; "
               f"{len(u.get('topics', []))} topic instances; {len(drops)} dropouts"
               + (f" ({u.get('dropout_ms_total', 0)} ms in all)" if drops else "")
               + f"; appended data sections {u.get('appended_data_sections', 0)}; corrupt {'yes' if u.get('corrupt') else 'no'}")
    params = u.get("parameters_used", {})
    typer.echo("    parameters " + (", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                                              for k, v in params.items()) or "none of those attlog uses"))
    _print_board_rotation(u.get("board_rotation"))
    for d in drops:
        typer.echo(f"    dropout of {d['duration_ms']} ms after {d['t_boot_s']:.3f} s since boot (the last sensor time before it)")
    for t in u.get("topics", []):
        typer.echo(f"    {t['topic']}[{t['instance']}]  {t['messages']} msgs  {t['rate_hz'] or 0:.1f} Hz  "
                   f"{t['duration_s']:.2f} s")


def _print_board_rotation(rot: dict[str, Any] | None) -> None:
    """The board rotation a flight log's parameter records (attlog.io.flight_controller.board_rotation)."""
    if rot:
        value = rot["value"]
        shown = f"{value:g}" if isinstance(value, (int, float)) else str(value)
        typer.echo(f"    board rotation {rot['parameter']}={shown} ({rot['name']}): applied by the autopilot before "
                   "logging, nothing is rotated again")


def _print_dataflash_info(b: dict[str, Any]) -> None:
    """The DataFlash part of `attlog info`: message types, instances, parameters used, damage."""
    damage = b.get("damage") or {}
    typer.echo(f"  dataflash {b.get('messages', 0)} messages of {len(b.get('message_types', []))} types; "
               f"IMU instances {b.get('imu_instances')}, MAG instances {b.get('mag_instances')}"
               + (f", GYR/ACC batch instances {b['batch_imu_instances']}" if b.get("batch_imu_instances", "none") != "none"
                  else "") + "; "
               + (f"damage {damage}" if damage else "no damage found") + f"; units {b.get('units_from', 'documented')}")
    params = b.get("parameters_used", {})
    typer.echo("    parameters " + (", ".join(f"{k}={v:.6g}" for k, v in params.items()) or "none of those attlog uses"))
    _print_board_rotation(b.get("board_rotation"))
    for t in b.get("message_types", []):
        typer.echo(f"    {t['name']}  {t['messages']} msgs  {t['rate_hz'] or 0:.1f} Hz  ({t['format']})")


def _print_tlog_info(b: dict[str, Any]) -> None:
    """The tlog part of `attlog info`: frames, systems, messages, IMU instances, damage."""
    damage = b.get("damage") or {}
    typer.echo(f"  tlog      {b.get('frames', 0)} frames ({b.get('mavlink_v2_frames', 0)} MAVLink 2) over "
               f"{b.get('duration_s', 0):.1f} s; systems {', '.join(map(str, b.get('systems', []))) or 'none'}; "
               f"IMU instances {b.get('imu_instances')}; " + (f"damage {damage}" if damage else "no damage found"))
    typer.echo("    messages " + ", ".join(f"{k} {v}" for k, v in b.get("messages", {}).items()))


def _print_rosbag_info(b: dict[str, Any]) -> None:
    """The ROS bag part of `attlog info`: topics with their types and message counts."""
    topics = b.get("topics", [])
    typer.echo(f"  {b.get('format', 'rosbag'):<9} {len(topics)} topics, {b.get('messages', 0)} messages over "
               f"{b.get('duration_s', 0):.2f} s")
    for t in topics:  # names from the file, escaped by the reader
        typer.echo(f"    {t['topic']}  {t['type']}  {t['messages']} msgs")


@app.command()
@error_boundary
def convert(
    log: Annotated[str, typer.Argument(help="Any log attlog reads.")],
    output: Annotated[Path, typer.Option("-o", "--output", help=f"Output: {or_list(OUTPUT_SUFFIXES)} (ROS 2 sensor_msgs).")],
    fmt: Annotated[Optional[str], typer.Option("--format", help="Input format instead of detection.")] = None,
    layout: Annotated[Optional[Path], typer.Option("--layout", help="Layout TOML of a text dump or custom binary frame.")] = None,
    profile: Annotated[Optional[Path], typer.Option("--profile", help="Device profile TOML for raw counts.")] = None,
    mapping: Annotated[Optional[Path], typer.Option("--mapping", help="CSV input: column mapping TOML (names, units, axes; docs/formats.md).")] = None,
    board_rotation: Annotated[Optional[str], typer.Option("--board-rotation", help="Sensor board mounted turned: roll=180, yaw=90, roll=180,yaw=90 (degrees) or ArduPilot's ROLL_180, YAW_90, ROLL_180_YAW_90; body = rotation · sensor for gyro, accelerometer and magnetometer.")] = None,
    imu_topic: Annotated[Optional[str], typer.Option("--imu-topic", help="MCAP input: the IMU topic.")] = None,
    mag_topic: Annotated[Optional[str], typer.Option("--mag-topic", help="MCAP input: the magnetometer topic.")] = None,
    time_source: Annotated[str, typer.Option("--time", help="MCAP input: header or log.")] = "header",
    frame: Annotated[Optional[str], typer.Option("--frame", help="MCAP input: flu or frd.")] = None,
    imu: Annotated[Optional[int], typer.Option("--imu", metavar="N", help="Flight-controller log: the IMU instance (default 0).")] = None,
    mag: Annotated[Optional[int], typer.Option("--mag", metavar="N", help="Flight-controller log: the magnetometer instance (default 0).")] = None,
    raw_scale: Annotated[Optional[str], typer.Option("--raw-scale", metavar="G,A,M", help="MAVLink tlog with RAW_IMU only: its counts' scale, rad/s, m/s² and µT per count.")] = None,
) -> None:
    """Convert a sensor log between formats, keeping every sample and the time base."""
    from .atomic import check_not_input
    from .io.convert import convert as run_convert

    _check_suffix(str(output), CONVERT_OUTPUT_SUFFIXES, "'-o' / '--output'")
    if log != "-":
        check_not_input(output, [log])
    _check_can_create(output)
    opts = _read_options(fmt, layout, profile, imu_topic, mag_topic, time_source, frame, imu, mag, mapping, board_rotation,
                         raw_scale=raw_scale)
    report = run_convert(log, str(output), **opts)
    typer.echo(f"wrote {output} ({', '.join(f'{k}: {v}' for k, v in report.counts.items() if k.startswith('written'))})")


# ------------------------------------------------------------------------------------------
# attlog calibrate
# ------------------------------------------------------------------------------------------


@app.command()
@error_boundary
def calibrate(
    logs: Annotated[list[str], typer.Argument(help="Logs to calibrate from: still periods, six-position, magnetometer sweep, long still log.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Calibration file to write (.toml).")],
    only: Annotated[Optional[str], typer.Option("--only", help="Comma list of gyro, accel, mag, noise: calibrate these and fail if one cannot be.")] = None,
    merge: Annotated[bool, typer.Option("--merge", help="Merge into an existing calibration file instead of replacing it.")] = False,
    plots: Annotated[Optional[Path], typer.Option("--plots", help="Directory for the report figures (magnetometer, accelerometer residuals, Allan).")] = None,
    plot_format: Annotated[str, typer.Option("--plot-format", help="png, svg or pdf.")] = "png",
    lat: Annotated[Optional[float], typer.Option("--lat", help="Site latitude (°) to check field strength and dip against WMM.")] = None,
    lon: Annotated[Optional[float], typer.Option("--lon", help="Site longitude (°).")] = None,
    alt: Annotated[float, typer.Option("--alt", help="Site altitude (m).")] = 0.0,
    date: Annotated[Optional[str], typer.Option("--date", help="Date of the recording, YYYY-MM-DD.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the results as JSON on stdout.")] = False,
) -> None:
    """Calibrate gyro, accelerometer and magnetometer, and measure noise, from logs; write a calibration file."""
    from .calibration.calfile import write_calibration
    from .calibration.calibrate import calibrate as run_calibration
    from .calibration.mag import Site
    from .io.readers import read_log

    what = ("gyro", "accel", "mag", "noise")
    if only is not None:
        what = tuple(w.strip() for w in only.split(",") if w.strip())
        bad = [w for w in what if w not in ("gyro", "accel", "mag", "noise")]
        if bad or not what:
            raise typer.BadParameter(f"{only!r}: choose from gyro, accel, mag, noise", param_hint="'--only'")
    plot_format = plot_format.lower()
    _check_choice(plot_format, PLOT_FORMATS, "'--plot-format'")
    site_given = [v is not None for v in (lat, lon, date)]
    if any(site_given) and not all(site_given):
        raise typer.BadParameter("--lat, --lon and --date go together", param_hint="'--lat/--lon/--date'")
    _check_suffix(str(output), (".toml",), "'-o' / '--output'")
    check_inputs = [p for p in logs if p != "-"]
    from .atomic import check_not_input

    check_not_input(output, check_inputs)
    _check_can_create(output)
    if plots is not None:
        from .atomic import check_not_inputs
        from .report.calibration_figures import calibration_figure_paths

        _check_plot_dir(plots)
        check_not_inputs(calibration_figure_paths(plots, plot_format), check_inputs)  # before any work
    site = None
    if all(site_given):
        import datetime as _dt

        from .errors import ConfigError

        try:
            site = Site(lat, lon, alt, _dt.date.fromisoformat(date))
        except (ConfigError, ValueError) as exc:  # a site out of range, a date that is none
            raise typer.BadParameter(str(exc), param_hint="'--lat/--lon/--date'") from None
    read = [read_log(p) for p in logs]
    result = run_calibration(read, what=what, site=site, strict=only is not None, sources=list(logs))
    written = [str(write_calibration(output, result, merge=merge))]
    if plots is not None:
        from .report.calibration_figures import calibration_report_figures

        written += [str(p) for p in calibration_report_figures(result, plots, plot_format)]
    if as_json:
        typer.echo(json.dumps(_json_safe(result.to_json_dict() | {"outputs": written}), indent=2))
        _err(result.summary())
    else:
        typer.echo(result.summary())
        typer.echo("wrote " + ", ".join(written))


# ------------------------------------------------------------------------------------------
# attlog figures
# ------------------------------------------------------------------------------------------


@app.command()
@error_boundary
def figures(
    out: Annotated[Path, typer.Option("--out", help="Directory for the figures.")],
    plot_format: Annotated[str, typer.Option("--plot-format", help="png, svg or pdf.")] = "png",
    preset: Annotated[str, typer.Option("--preset", help="Filter settings: paper (as published) or default.")] = "paper",
    samples: Annotated[Optional[Path], typer.Option("--samples", help="Directory of the sample logs (default: the repository's sample_logs/; simulated when absent).")] = None,
) -> None:
    """Reproduce the paper's Fig. 5–8 (attitude by source, gyro calibration, wrong bias, inertial acceleration)."""
    from .estimation.presets import PRESETS
    from .paper_figures import make_paper_figures

    plot_format = plot_format.lower()
    _check_choice(plot_format, PLOT_FORMATS, "'--plot-format'")
    _check_choice(preset, tuple(PRESETS), "'--preset'")
    _check_plot_dir(out)
    paths = make_paper_figures(out, fmt=plot_format, preset=preset, sample_dir=samples)
    typer.echo("wrote " + ", ".join(str(p) for p in paths))


# ------------------------------------------------------------------------------------------
# attlog compare
# ------------------------------------------------------------------------------------------


def _parse_spans(text: str) -> list[tuple[float, float]]:
    spans = []
    for part in text.split(","):
        a, sep, b = part.partition(":")
        try:
            lo = float(a) if a.strip() else -math.inf
            hi = float(b) if b.strip() else math.inf
        except ValueError:
            raise typer.BadParameter(f"{part!r} is not START:END in seconds", param_hint="'--mask'") from None
        if not sep or hi < lo:
            raise typer.BadParameter(f"{part!r} is not START:END in seconds", param_hint="'--mask'")
        spans.append((lo, hi))
    return spans


@app.command()
@error_boundary
def compare(
    est: Annotated[str, typer.Argument(help="Attitude to score: an attlog output table (or any file with t, q_w..q_z).")],
    ref: Annotated[Optional[str], typer.Argument(help="Reference: an attlog table, a truth file, or a log with qw..qz columns. Default: EST's own ref_* columns (the log's reference attitude, e.g. a PX4 log's vehicle_attitude).")] = None,
    world_est: Annotated[Optional[str], typer.Option("--world-est", help="ned or enu for EST (default: from its metadata).")] = None,
    world_ref: Annotated[Optional[str], typer.Option("--world-ref", help="ned or enu for REF (default: from the file; BROAD logs are enu).")] = None,
    align_heading: Annotated[bool, typer.Option("--align-heading", help="Remove a constant heading offset first (references with an arbitrary yaw).")] = False,
    max_offset: Annotated[float, typer.Option("--max-offset", help="Search a constant time offset within ±this many seconds.")] = 0.0,
    mask: Annotated[Optional[str], typer.Option("--mask", help="Score only these spans of EST time: START:END[,START:END...] (s).")] = None,
    plots: Annotated[Optional[Path], typer.Option("--plots", help="Directory for a plot of the errors over time.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
    no_declination_correction: Annotated[bool, typer.Option("--no-declination-correction", help="Score EST as it is even when it was made with another declination than REF's world records (default: turned into REF's world, and said so).")] = False,
) -> None:
    """Time-align two attitude logs and report total / heading / inclination error (BROAD's metric)."""
    from .compare import (compare_tracks, declination_correction, declination_note, load_attitude_declination,
                          load_table_reference, turn_world)

    for name, w in (("'--world-est'", world_est), ("'--world-ref'", world_ref)):
        if w is not None and w not in ("ned", "enu"):
            raise typer.BadParameter(f"{w!r} is not ned or enu", param_hint=name)
    if not (max_offset >= 0 and math.isfinite(max_offset)):
        raise typer.BadParameter("must be a finite number >= 0", param_hint="'--max-offset'")
    spans = _parse_spans(mask) if mask else None
    plot_path = None
    if plots is not None:
        from .atomic import check_not_inputs

        plot_path = plots / f"{Path(est).name.split('.')[0]}_errors.png"
        _check_plot_dir(plots)
        check_not_inputs([plot_path], [est] + ([ref] if ref is not None else []))  # before any work
    e, d_est = load_attitude_declination(est, world_est)
    if ref is None:
        r, d_ref = load_table_reference(est, world_ref)
    else:
        r, d_ref = load_attitude_declination(ref, world_ref)
    ref_name = ref if ref is not None else f"{est}'s ref_* columns"
    turn = 0.0 if no_declination_correction else declination_correction(d_est, d_ref)
    if turn:
        e = turn_world(e, turn)
    note = declination_note(d_est, d_ref, corrected=not no_declination_correction)
    rows = None
    if spans:
        import numpy as np

        rows = np.zeros(len(e), dtype=bool)
        for lo, hi in spans:
            rows |= (e.t >= lo) & (e.t <= hi)
    c = compare_tracks(e, r, align_heading=align_heading, max_time_offset_s=max_offset, mask=rows)
    out = {"est": est, "ref": ref_name, **c.to_dict(), "declination_est_deg": d_est, "declination_ref_deg": d_ref,
           "declination_correction_deg": turn, "world_est": e.world, "world_ref": r.world}
    if plot_path is not None:
        from .report import figure_errors, save_figure
        import numpy as np

        fig = figure_errors(c.t, {k: np.where(c.scored, v, np.nan) for k, v in
                                  (("total", c.total_deg), ("heading", c.heading_deg), ("inclination", c.inclination_deg))},
                            groups={"total": ["total"], "heading and inclination": ["heading", "inclination"]},
                            title=f"{Path(est).name} against " + (Path(ref).name if ref is not None else "its reference"))
        out["plot"] = str(save_figure(fig, plot_path))
    if as_json:
        typer.echo(json.dumps(_json_safe(out), indent=2))
        return
    typer.echo(f"{est} against {ref_name}: {out['rows_scored']} rows scored, time offset {c.time_offset_s:+.3f} s"
               + (f", heading offset {c.heading_offset_deg:+.2f}°" if align_heading else ""))
    if note:
        typer.echo(f"  {note}")
    typer.echo(f"  frames: EST body→{e.world.upper()}, REF body→{r.world.upper()}")
    for k in ("total", "heading", "inclination"):
        st = c.stats[k]
        typer.echo(f"  {k:<12} RMSE {st.rmse:7.3f}°   median {st.median:7.3f}°   max {st.max:7.3f}°")
    if "plot" in out:
        typer.echo(f"  wrote {out['plot']}")


# ------------------------------------------------------------------------------------------
# attlog simulate
# ------------------------------------------------------------------------------------------


@app.command()
@error_boundary
def simulate(
    output: Annotated[Path, typer.Option("-o", "--output", help="Simulated log (.csv or .csv.gz; any name with --format bin or txt). csv and bin are written as they are generated, in bounded memory, for any duration.")],
    scenario: Annotated[str, typer.Option("--scenario", help="Scenario: paper-flight, static, six-position, mag-sweep, wrong-bias, inertial-accel, or a harder one (docs/simulation.md): hard-flight, magnet-pass, magnet-attached-4cm/-8cm/-15cm, room-change, saturation.")] = "paper-flight",
    duration: Annotated[float, typer.Option("--duration", help="Length in seconds.")] = 300.0,
    rate: Annotated[float, typer.Option("--rate", help="IMU rate (Hz).")] = 100.0,
    mag_rate: Annotated[float, typer.Option("--mag-rate", help="Magnetometer rate (Hz).")] = 20.0,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed (same seed, same bytes).")] = 0,
    truth: Annotated[Optional[Path], typer.Option("--truth", help="Truth file (.csv or .csv.gz): t, q_nb, true biases and scales; its metadata records the simulated world (declination, field, gravity).")] = None,
    fmt: Annotated[str, typer.Option("--format", help="csv (default), bin (attlog serial protocol, raw ADC counts of the paper's board) or txt (text serial dump).")] = "csv",
    faults: Annotated[Optional[str], typer.Option("--faults", help="bin only: damage to inject, e.g. 'loss=1e-4,flips=1e-5,truncate' (docs/serial-protocol.md).")] = None,
) -> None:
    """Simulate the paper's device (gyros, accelerometer, slower magnetometer) with known truth; the log and the truth record the simulated world (declination, field, gravity)."""
    from .simulation.files import MAX_TEXT_SAMPLES, write_simulation

    if str(output) == "-":
        raise typer.BadParameter("simulate writes a file; '-' (stdout) is not supported", param_hint="'-o' / '--output'")
    if fmt not in ("csv", "bin", "txt"):
        raise typer.BadParameter(f"{fmt!r} is not csv, bin or txt", param_hint="'--format'")
    if faults is not None and fmt != "bin":
        raise typer.BadParameter("faults are injected into bin dumps only", param_hint="'--faults'")
    _check_sim_options(scenario, duration, rate, mag_rate, faults)
    if fmt == "csv":
        _check_suffix(str(output), SIM_OUTPUT_SUFFIXES, "'-o' / '--output'")
    if truth is not None:
        _check_suffix(str(truth), SIM_OUTPUT_SUFFIXES, "'--truth'")
    n = duration * max(rate, mag_rate)
    if fmt == "txt" and math.isfinite(n) and n > MAX_TEXT_SAMPLES:
        raise typer.BadParameter(f"{duration:g} s at {max(rate, mag_rate):g} Hz is {n:.3g} samples; a text dump "
                                 f"is made in memory, at most {MAX_TEXT_SAMPLES:,} (csv and bin stream any length)",
                                 param_hint="'--duration'")
    if truth is not None:
        if _same_path(truth, output):
            raise typer.BadParameter("the truth file must not be the log file (-o)", param_hint="'--truth'")
        _check_can_create(truth)
    _check_can_create(output)
    _check_sim_space(output, truth, fmt, duration, rate, mag_rate)

    if fmt == "bin":
        from .simulation.dump import write_simulation_dump

        dump = write_simulation_dump(output, fmt="bin", scenario=scenario, duration=duration, rate=rate,
                                     mag_rate=mag_rate, seed=seed, faults=faults, truth_path=truth)
        written = dump.paths
        for note in dump.notes:
            _err(f"attlog: note: {note}")
    else:
        written = write_simulation(output, truth, scenario=scenario, duration=duration, rate=rate,
                                   mag_rate=mag_rate, seed=seed, fmt=fmt)
    typer.echo("wrote " + ", ".join(str(p) for p in written))


def _check_sim_options(scenario: str, duration: float, rate: float, mag_rate: float, faults: Optional[str]) -> None:
    """Usage error (exit 2) naming the option for a scenario, a number or a fault spec the
    simulator would refuse (or could not hold in memory: a magnetometer faster than the IMU)."""
    from .errors import ConfigError
    from .simulation import SCENARIOS

    if scenario not in SCENARIOS:
        raise typer.BadParameter(f"{scenario!r} is not one of {', '.join(SCENARIOS)}", param_hint="'--scenario'")
    for value, option in ((duration, "'--duration'"), (rate, "'--rate'"), (mag_rate, "'--mag-rate'")):
        if not (math.isfinite(value) and value > 0):
            raise typer.BadParameter(f"{value:g} is not a positive finite number", param_hint=option)
    if mag_rate > rate:
        raise typer.BadParameter(f"{mag_rate:g} Hz is faster than the IMU ({rate:g} Hz); the magnetometer is "
                                 "sampled between IMU samples", param_hint="'--mag-rate'")
    n = duration * rate
    if not math.isfinite(n):
        raise typer.BadParameter(f"{duration:g} s at {rate:g} Hz is more samples than can be counted",
                                 param_hint="'--duration'")
    if n + 1e-9 < 1:
        raise typer.BadParameter(f"{duration:g} s at {rate:g} Hz is less than two IMU samples",
                                 param_hint="'--duration'")
    if faults is not None:
        from .simulation.faults import parse_fault_spec

        try:
            parse_fault_spec(faults)
        except (ConfigError, ValueError) as exc:
            raise typer.BadParameter(_one_line(exc).removeprefix(f"--faults {faults!r}: "),
                                     param_hint="'--faults'") from None


def _check_sim_space(output: Path, truth: Optional[Path], fmt: str, duration: float, rate: float,
                     mag_rate: float) -> None:
    """Usage error (exit 2) when the simulated files would not fit on their file systems."""
    import shutil

    from .simulation.files import estimated_bytes

    if not all(math.isfinite(v) and v > 0 for v in (duration, rate, mag_rate)):
        return  # refused with its own message by the simulator
    need: dict[int, list[Any]] = {}
    for path, kind in ((output, "bin" if fmt == "bin" else "csv"), (truth, "truth")):
        if path is None:
            continue
        anc = path.absolute().parent
        while not anc.exists() and anc != anc.parent:
            anc = anc.parent
        entry = need.setdefault(anc.stat().st_dev, [anc, 0])
        entry[1] += estimated_bytes(kind, path, duration, rate, mag_rate)
    for anc, size in need.values():
        free = shutil.disk_usage(anc).free
        if size > free:
            raise typer.BadParameter(f"{duration:g} s at {rate:g} Hz would write about {size / 1e9:.3g} GB; "
                                     f"{free / 1e9:.3g} GB are free in {anc}", param_hint="'--duration'")


def _version(value: bool) -> None:
    if value:
        from . import __version__

        typer.echo(f"attlog {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Attitude from low-cost IMU logs: quaternion EKF with online gyro calibration."""


def main() -> None:
    """Console entry point (SIGTERM handled like Ctrl-C: no partial outputs, exit 143)."""
    from .interrupt import handle_termination

    handle_termination()
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
