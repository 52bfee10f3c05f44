"""The settings of a run, in one place: the filter's layered configuration (layered_config) and
everything else `attlog run` decides before any work (run_settings): outputs, figures, reader
options, batch or single log.

Filter settings come in layers, each over the one before (docs/config.md):

1. the documented defaults (attlog.estimation.config.EkfConfig);
2. the measured noise of a calibration file (``-c``, its ``[filter]`` settings);
3. a named preset (``--preset``, attlog.estimation.presets);
4. a TOML config file (``--config``, its ``[filter]`` table);
5. single settings: the command line's flags (``--declination``, ``--inclination``,
   ``--init``) or the Python API's keywords (``attlog.run(..., declination_deg=-21)``).

A layer sets only what it names; a later layer wins. The CLI and attlog.api.run both call
layered_config, so a setting means the same on either.

Problems are attlog errors: OptionError (a ConfigError naming the option, which the CLI shows
as a usage error, exit 2) for a value no run could take, ConfigError or InputError for a file
that cannot be read, AttlogError for an output that cannot be written.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

from .errors import AttlogError, ConfigError, InputError, OptionError
from .io.formats import OUTPUT_SUFFIXES

if TYPE_CHECKING:
    from .calibration.calfile import Calibration
    from .estimation.config import EkfConfig

#: Output tables `attlog run` writes, by name ending ('-' is CSV on stdout).
RUN_OUTPUT_SUFFIXES = OUTPUT_SUFFIXES
PLOT_FORMATS = ("png", "svg", "pdf")
INIT_MODES = ("ned", "relative")
WORLDS = ("ned", "enu")


def layered_config(config: EkfConfig | str | PathLike | None = None, *, calibration: Calibration | None = None,
                   preset: str | None = None, **overrides: Any) -> EkfConfig:
    """The filter settings of a run, each layer over the one before (module docstring): the
    defaults, the calibration's measured noise, a named preset (attlog.estimation.presets), a
    config (an EkfConfig, taken whole, or a TOML file: docs/config.md), then the overrides
    (EkfConfig field names, e.g. declination_deg=-21; None values are ignored). ConfigError for
    an unknown preset, a bad file or an out-of-range value."""
    from .config_file import config_from_mapping, load_config
    from .estimation.config import EkfConfig

    base = None
    if calibration is not None:
        base = config_from_mapping(calibration.filter_settings, "calibration")
    if preset is not None:
        from .estimation.presets import PRESETS, preset_config

        if preset not in PRESETS:
            raise ConfigError(f"unknown preset {preset!r} (one of {', '.join(PRESETS)})")
        base = preset_config(preset, base)
    if isinstance(config, EkfConfig):
        cfg = config
    else:
        cfg = load_config(config, base)
    changes = {k: v for k, v in overrides.items() if v is not None}
    return cfg.updated(**changes) if changes else cfg


# ------------------------------------------------------------------------------------------
# checks done before any work, so that a bad path fails in a second, not after the EKF
# ------------------------------------------------------------------------------------------


def check_choice(value: str, allowed: Sequence[str], option: str) -> None:
    """OptionError unless value is one of allowed."""
    if value not in allowed:
        raise OptionError(f"{value!r} is not one of {', '.join(allowed)}", option=option)


def check_suffix(value: str, allowed: tuple[str, ...], option: str) -> None:
    """OptionError unless the file name value ends in one of allowed."""
    if not any(value.endswith(s) for s in allowed):
        raise OptionError(f"{value!r} must end in {', '.join(allowed)}", option=option)


def check_can_create(path: Path) -> None:
    """AttlogError unless a file could be created at `path` (parents may be missing)."""
    if path.is_dir():
        raise AttlogError(f"cannot write {path}: it is a directory")
    anc = path.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if anc.exists() and not anc.is_dir():
        raise AttlogError(f"cannot write {path}: {anc} is not a directory")
    if anc.is_dir() and not os.access(anc, os.W_OK | os.X_OK):
        raise AttlogError(f"cannot write {path}: no write permission in {anc}")


def check_plot_dir(d: Path) -> None:
    """AttlogError unless figures could be written into the directory d."""
    try:
        check_can_create(d / "plot")
    except AttlogError as exc:
        raise AttlogError(f"cannot write plots to {d}: {str(exc).split(': ', 1)[-1]}") from None


def check_degrees(name: str, value: Optional[float], option: str) -> None:
    """OptionError (the range, without the setting's name) unless value is None or in the
    range of the EkfConfig angle `name`."""
    from .config_file import check_setting

    if value is None:
        return
    try:
        check_setting(name, value)
    except ConfigError as exc:
        raise OptionError(exc.message, option=option) from None


def read_options(fmt: Optional[str], layout: Optional[Path], profile: Optional[Path], imu_topic: Optional[str],
                 mag_topic: Optional[str], time_source: str, frame: Optional[str], *,
                 raw_scale: Optional[str] = None, imu: Optional[int] = None, mag: Optional[int] = None, mapping: Optional[Path] = None,
                 board_rotation: Optional[str] = None) -> dict[str, Any]:
    """Reader options of `attlog.io.readers.read_log`, checked (OptionError names the option);
    imu and mag (--imu, --mag: a flight-controller log's sensor instances), mapping (--mapping:
    a CSV column mapping TOML, read here) and board_rotation (--board-rotation) only when given."""
    from .io.formats import FORMATS

    if fmt is not None and fmt not in FORMATS:
        raise OptionError(f"{fmt!r} is not one of {', '.join(FORMATS)}", option="'--format'")
    if time_source not in ("header", "log"):
        raise OptionError(f"{time_source!r} is not header or log", option="'--time'")
    if frame is not None and frame not in ("flu", "frd"):
        raise OptionError(f"{frame!r} is not flu or frd", option="'--frame'")
    options = {"fmt": fmt, "layout": str(layout) if layout else None, "profile": str(profile) if profile else None,
               "imu_topic": imu_topic, "mag_topic": mag_topic, "time": time_source, "frame": frame}
    for key, value, option in (("imu_instance", imu, "'--imu'"), ("mag_instance", mag, "'--mag'")):
        if value is not None:
            if value < 0:
                raise OptionError(f"{value} is not an instance number (0, 1, ...)", option=option)
            options[key] = int(value)
    if mapping is not None:
        from .io.tables.mapping import load_mapping

        if fmt is not None and fmt != "csv":
            raise OptionError(f"a column mapping is for CSV input, not --format {fmt}", option="'--mapping'")
        options["mapping"] = load_mapping(mapping)  # a bad file: ConfigError naming it and the key
    if board_rotation is not None:
        from .io.board_rotation import parse_board_rotation

        try:
            angles = parse_board_rotation(board_rotation)
        except ConfigError as exc:
            raise OptionError(exc.message, option="'--board-rotation'") from None
        if angles is not None:
            options["board_rotation"] = angles
    if raw_scale is not None:  # --raw-scale: a MAVLink tlog's RAW_IMU counts per unit
        from .errors import LogFormatError
        from .io.tlog import parse_raw_scale

        try:
            options["raw_scale"] = parse_raw_scale(raw_scale)
        except LogFormatError as exc:
            raise OptionError(str(exc), option="'--raw-scale'") from None
    return options


# ------------------------------------------------------------------------------------------
# attlog run
# ------------------------------------------------------------------------------------------


def read_log_list(source: str) -> list[str]:
    """The log paths listed in the file `source` ('-': standard input), one a line; blank lines
    and lines starting with '#' are skipped. InputError for a file that is not UTF-8 text."""
    import sys

    try:
        text = sys.stdin.read() if source == "-" else Path(source).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text ({exc.reason} at byte {exc.start})",
                         file="<stdin>" if source == "-" else source) from None
    return [line.strip() for line in text.splitlines() if line.strip() and not line.startswith("#")]


@dataclass(frozen=True)
class RunSettings:
    """What `attlog run` does, decided and checked: the logs (several for a batch), the output
    (a file, '-' for stdout, or a batch's directory), the figures' directory (None: no
    figures), the filter config, and the keywords of attlog.pipeline.run (run_kwargs)."""

    logs: tuple[str, ...]
    output: str
    batch: bool
    plots_dir: Optional[str]
    config: EkfConfig
    run_kwargs: dict[str, Any] = field(default_factory=dict)
    protect: tuple[str, ...] = ()  # the other inputs (truth, config, calibration, layout, profile)

    @property
    def log(self) -> str:
        return self.logs[0]


def parse_gyro_range(text: Optional[str]) -> Optional[tuple[float, float, float]]:
    """--gyro-range: one range in °/s for every axis ("2000") or one per axis x, y, z
    ("500,500,150"), each within the setting's range (estimation.config.RANGES); None when not
    given. OptionError naming the option otherwise."""
    from .estimation.config import check_range  # at call time, as check_degrees': --help stays light

    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (1, 3):
        raise OptionError(f"{text!r} is not a gyro range in °/s (one number, or three for x, y, z)",
                          option="'--gyro-range'")
    try:
        for v in values:
            check_range("gyro_range_dps", v)
    except ConfigError as exc:
        raise OptionError(exc.message, option="'--gyro-range'") from None
    return tuple(values * 3 if len(values) == 1 else values)


def parse_plot_options(dpi: Optional[float], figsize: Optional[str]) -> tuple[Optional[float], Optional[tuple[float, float]]]:
    """--dpi (20 to 1200) and --figsize ("W,H" in inches: 6 to 40 wide, 4.5 to 40 high, the
    sizes whose texts fit: tests/test_report.py), checked: OptionError naming the option
    otherwise; None where not given."""
    if dpi is not None and not (20.0 <= dpi <= 1200.0):
        raise OptionError(f"{dpi:g} is not within 20 to 1200 dots per inch", option="'--dpi'")
    size = None
    if figsize is not None:
        try:
            w, h = (float(v) for v in figsize.split(","))
        except ValueError:
            raise OptionError(f"{figsize!r} is not W,H in inches (e.g. 12,8)", option="'--figsize'") from None
        if not (6.0 <= w <= 40.0 and 4.5 <= h <= 40.0):
            raise OptionError(f"{figsize!r}: the width must be 6 to 40 inches and the height 4.5 to 40",
                              option="'--figsize'")
        size = (w, h)
    return dpi, size


def run_settings(logs: Sequence[str], *, output: Optional[str] = None, from_list: bool = False, jobs: int = 1,
                 out_format: str = ".csv", strict: bool = False, scheduler: Optional[str] = None,
                 plots: Optional[Path] = None, no_plots: bool = False, plot_format: str = "png",
                 dpi: Optional[float] = None, figsize: Optional[str] = None,
                 config: Optional[Path] = None, calibration: Optional[Path] = None,
                 declination: Optional[float] = None, inclination: Optional[float] = None,
                 init: Optional[str] = None, truth: Optional[str] = None, fmt: Optional[str] = None,
                 layout: Optional[Path] = None, profile: Optional[Path] = None, imu_topic: Optional[str] = None,
                 mag_topic: Optional[str] = None, time_source: str = "header", frame: Optional[str] = None,
                 include_raw: bool = False, preset: Optional[str] = None, world: str = "ned", tune: bool = False,
                 smooth: bool = False, as_json: bool = False, columns: Optional[str] = None,
                 gyro_range: Optional[str] = None, imu: Optional[int] = None, raw_scale: Optional[str] = None,
                 mag: Optional[int] = None, mcap_profile: str = "ros2", mapping: Optional[Path] = None,
                 board_rotation: Optional[str] = None) -> RunSettings:
    """The options of `attlog run` (named as its parameters; from_list: the logs came from
    --from-list) checked and turned into RunSettings, before any work: a usage problem is an
    OptionError naming the option; the calibration and config files are read (ConfigError);
    for a single log, the output and figure paths are checked (an input is never replaced, a
    directory must be writable: AttlogError). The filter config is layered_config's."""
    from .atomic import check_not_input, check_not_inputs
    from .pipeline import check_columns, default_output_path, output_stem, plot_paths

    paths = list(logs)
    if not paths:
        raise OptionError("give at least one log (or --from-list)", option="'LOGS'")
    batch = len(paths) > 1 or from_list or (output is not None and output.endswith(("/", os.sep)))
    if not batch and (jobs != 1 or strict or scheduler is not None):
        raise OptionError("-j, --strict and --scheduler are for batches of logs (-o OUTDIR/)",
                          option="'-j/--strict/--scheduler'")
    if scheduler is not None and jobs != 1:
        raise OptionError("the cluster decides how many files run at once: give -j or --scheduler",
                          option="'-j/--scheduler'")
    if scheduler is not None and not scheduler.strip():
        raise OptionError("empty address", option="'--scheduler'")
    log = paths[0]
    if batch and "-" in paths:
        raise OptionError("'-' (stdin) cannot be part of a batch", option="'LOGS'")
    if batch and output is None:
        raise OptionError("a batch needs an output directory: -o OUTDIR/", option="'-o'")
    # usage ---------------------------------------------------------------------------------
    plot_format = plot_format.lower()
    check_choice(plot_format, PLOT_FORMATS, "'--plot-format'")
    plot_dpi, plot_size = parse_plot_options(dpi, figsize)
    if init is not None:
        init = init.lower()
        check_choice(init, INIT_MODES, "'--init'")
    check_degrees("declination_deg", declination, "'--declination'")
    check_degrees("inclination_deg", inclination, "'--inclination'")
    gyro_range_dps = parse_gyro_range(gyro_range)
    if not log:
        raise OptionError("empty path", option="'LOG'")
    out = output if output is not None else (str(default_output_path(log)) if log != "-" else "-")
    if batch:
        check_choice(out_format, RUN_OUTPUT_SUFFIXES, "'--out-format'")
    elif out != "-":
        check_suffix(out, RUN_OUTPUT_SUFFIXES, "'-o' / '--output'")
    if out == "-" and as_json:
        raise OptionError("cannot be combined with '-o -' (stdout carries the table); "
                          "write the table to a file", option="'--json'")
    columns_sel = None
    if columns is not None:
        try:
            columns_sel = check_columns(columns, out_format if batch else out)
        except ConfigError as exc:
            raise OptionError(str(exc), option="'--columns'") from None

    # settings and paths ----------------------------------------------------------------------
    calib = None
    if calibration is not None:
        from .calibration.calfile import load_calibration

        calib = load_calibration(calibration)
    if preset is not None:
        from .estimation.presets import PRESETS

        check_choice(preset, tuple(PRESETS), "'--preset'")
    if world not in WORLDS:
        raise OptionError(f"{world!r} is not ned or enu", option="'--world'")
    from .io.formats.mcap import PROFILES as MCAP_PROFILES

    check_choice(mcap_profile, MCAP_PROFILES, "'--mcap-profile'")
    cfg = layered_config(config, calibration=calib, preset=preset, declination_deg=declination,
                         inclination_deg=inclination, init=init, gyro_range_dps=gyro_range_dps)
    options = read_options(fmt, layout, profile, imu_topic, mag_topic, time_source, frame, raw_scale=raw_scale,
                           imu=imu, mag=mag, mapping=mapping, board_rotation=board_rotation)
    inputs = [str(p) for p in (log, truth, config, calibration, layout, profile, mapping) if p is not None]
    run_kwargs = dict(config=cfg, plot_format=plot_format, plot_dpi=plot_dpi, plot_size=plot_size, truth_path=truth,
                      smooth=smooth, calibration=calib,
                      read_options=options, include_raw=include_raw, world=world, tune=tune, columns=columns_sel,
                      mcap_profile=mcap_profile)
    if batch:
        return RunSettings(tuple(paths), out, True, None if no_plots or plots is None else str(plots), cfg,
                           run_kwargs, tuple(inputs[1:]))
    plots_dir: Optional[str] = None
    if not no_plots:
        plots_dir = str(plots) if plots is not None else (str(Path(out).parent) if out != "-" else None)
    if out != "-":
        check_not_input(out, inputs)
        check_can_create(Path(out))
    if plots_dir is not None:
        check_plot_dir(Path(plots_dir))
        check_not_inputs(plot_paths(plots_dir, output_stem(out), plot_format), inputs)
    if include_raw and not out.endswith(".mcap"):
        raise OptionError("needs a .mcap output", option="'--include-raw'")
    return RunSettings((log,), out, False, plots_dir, cfg, run_kwargs, tuple(inputs[1:]))


__all__ = ["INIT_MODES", "PLOT_FORMATS", "RUN_OUTPUT_SUFFIXES", "RunSettings", "check_can_create", "check_choice",
           "check_degrees", "check_plot_dir", "check_suffix", "layered_config", "read_log_list", "read_options",
           "run_settings"]
