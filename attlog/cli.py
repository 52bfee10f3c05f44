"""The `attlog` command line: parse, lazy-import, call one documented function, print, exit code.

Exit codes: 0 ok, 1 no useful output (one `attlog: error: …` line on stderr), 2 usage,
130 interrupted.
"""
from __future__ import annotations

import functools
import json
import sys
from pathlib import Path
from typing import Annotated, Any, Callable, Optional

import typer

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Attitude from low-cost IMU logs: quaternion EKF with online gyro calibration.",
    pretty_exceptions_enable=False,
)


def _err(msg: str) -> None:
    typer.echo(msg, err=True)


def error_boundary(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The single error boundary: AttlogError and OS errors become one line and exit 1."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from .errors import AttlogError

        try:
            return fn(*args, **kwargs)
        except (AttlogError, OSError, ValueError) as exc:
            _err(f"attlog: error: {exc}")
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            _err("attlog: interrupted")
            raise typer.Exit(130) from None

    return wrapper


def _load_config(path: Optional[Path]) -> Any:
    from .config_file import load_config

    return load_config(path)


@app.command()
@error_boundary
def run(
    log: Annotated[str, typer.Argument(help="Input log (.csv, .csv.gz); '-' reads CSV from stdin.")],
    output: Annotated[Optional[str], typer.Option("-o", "--output", help="Output .csv, .csv.gz or .parquet; '-' for CSV on stdout. Default: LOG's name + .attlog.csv beside it.")] = None,
    plots: Annotated[Optional[Path], typer.Option("--plots", help="Directory for the Fig. 5/6-style plots (default: beside the output).")] = None,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Write no figures.")] = False,
    plot_format: Annotated[str, typer.Option("--plot-format", help="png, svg or pdf.")] = "png",
    config: Annotated[Optional[Path], typer.Option("--config", "-c", help="TOML file of filter settings (docs/config.md).")] = None,
    declination: Annotated[Optional[float], typer.Option("--declination", help="Magnetic declination (°, + east) for true-north heading; default 0 (magnetic north).")] = None,
    inclination: Annotated[Optional[float], typer.Option("--inclination", help="Magnetic inclination (°, + down); default: measured at start-up.")] = None,
    init: Annotated[Optional[str], typer.Option("--init", help="ned (absolute, default) or relative (q = [1,0,0,0] at start).")] = None,
    truth: Annotated[Optional[str], typer.Option("--truth", help="Simulator truth file to draw in the figures.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the run summary as JSON on stdout.")] = False,
) -> None:
    """Estimate attitude from LOG with the EKF; write the filtered log and the figures."""
    from .pipeline import default_output_path, run as run_pipeline

    if plot_format not in ("png", "svg", "pdf"):
        raise typer.BadParameter("must be png, svg or pdf", param_hint="--plot-format")
    cfg = _load_config(config)
    overrides = {k: v for k, v in (("declination_deg", declination), ("inclination_deg", inclination),
                                    ("init", init)) if v is not None}
    if overrides:
        cfg = cfg.updated(**overrides)
    out = output if output is not None else str(default_output_path(log)) if log != "-" else "-"
    plots_dir: Optional[str] = None
    if not no_plots:
        plots_dir = str(plots) if plots is not None else (str(Path(out).parent) if out != "-" else None)
    summary = run_pipeline(log, out, plots_dir, config=cfg, plot_format=plot_format, truth_path=truth)
    if summary.read_skipped and sum(summary.read_skipped.values()):
        parts = ", ".join(f"{k}: {v}" for k, v in summary.read_skipped.items() if v)
        _err(f"attlog: warning: skipped input rows ({parts})")
    for w in summary.warnings:
        _err(f"attlog: warning: {w}")
    if as_json:
        typer.echo(json.dumps(summary.to_dict(), indent=None if out == "-" else 2))
    else:
        _print_summary(summary, to_stderr=(out == "-"))


def _fmt3(v: list[float], sd: list[float], digits: int) -> str:
    return "  ".join(f"{a:+.{digits}f}±{s:.{digits}f}" for a, s in zip(v, sd))


def _print_summary(s: Any, to_stderr: bool) -> None:
    lines = [
        f"{s.input}: {s.samples} IMU samples over {s.duration_s:.1f} s ({s.imu_rate_hz:.1f} Hz), "
        f"{s.mag_samples} magnetometer samples ({s.mag_rate_hz:.1f} Hz)",
        f"  still start-up {s.still_start_s:.1f} s; init {s.init}"
        + (f", inclination {s.inclination_deg:.1f}°" if s.inclination_deg is not None else ""),
        f"  magnetometer updates used {s.mag_used_pct:.1f} %, gated {s.gated_pct:.1f} %, "
        f"invalid {s.invalid_accel_mag}; skipped samples {s.skipped_samples}, bad time steps {s.bad_time_steps}",
        f"  final gyro bias (°/s)   x y z: {_fmt3(s.bias_dps, s.bias_sigma_dps, 3)}",
        f"  final gyro scale factor x y z: {_fmt3(s.scale, s.scale_sigma, 4)}",
        "  wrote " + ", ".join(s.outputs),
    ]
    for line in lines:
        typer.echo(line, err=to_stderr)


@app.command()
@error_boundary
def simulate(
    output: Annotated[Path, typer.Option("-o", "--output", help="Simulated log (.csv or .csv.gz).")],
    scenario: Annotated[str, typer.Option("--scenario", help="Scenario: paper-flight or static.")] = "paper-flight",
    duration: Annotated[float, typer.Option("--duration", help="Length in seconds.")] = 300.0,
    rate: Annotated[float, typer.Option("--rate", help="IMU rate (Hz).")] = 100.0,
    mag_rate: Annotated[float, typer.Option("--mag-rate", help="Magnetometer rate (Hz).")] = 20.0,
    seed: Annotated[int, typer.Option("--seed", help="Random seed (same seed, same bytes).")] = 0,
    truth: Annotated[Optional[Path], typer.Option("--truth", help="Truth file (.csv): t, q_nb, true biases and scales.")] = None,
) -> None:
    """Simulate the paper's device (gyros, accelerometer, slower magnetometer) with known truth."""
    from .simulation.files import write_simulation

    written = write_simulation(output, truth, scenario=scenario, duration=duration, rate=rate,
                               mag_rate=mag_rate, seed=seed)
    typer.echo("wrote " + ", ".join(str(p) for p in written))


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
    """Console entry point."""
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
