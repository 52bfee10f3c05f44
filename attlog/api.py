"""attlog from Python: `attlog.run(source) -> Estimate`, with a log given as a path, arrays or a DataFrame.

    import attlog
    est = attlog.run("flight.bin", smooth=True)
    df = est.to_dataframe()          # the CSV's columns, names and units
    print(est.summary)               # what `attlog run` prints
    fig5, fig6 = est.figures()       # matplotlib figures
    est.write("out/flight.parquet")  # as `attlog run -o` writes

The estimate is held in memory (about 500 bytes a sample); `attlog run` on the command line
streams a log of any length instead (attlog.pipeline.run).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from os import PathLike
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from .errors import ConfigError, LogFormatError
from .estimation.config import EkfConfig
from .io.tables.mapping import ACCEL_UNITS, GYRO_UNITS, MAG_UNITS
from .io.units import check_units
from .io.validity import invalid_readings
from .pipeline import Estimate, estimate
from .settings import layered_config
from .types import ImuLog, ImuSamples, LogMeta, MagSamples, ReadReport

if TYPE_CHECKING:
    import pandas as pd

    from .calibration.calfile import Calibration

#: Time units from_arrays takes, as factors to seconds.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: The units of the attlog schema (docs/formats.md): what from_arrays assumes unless told.
SI_UNITS = {"time": "s", "gyro": "rad/s", "accel": "m/s2", "mag": "uT"}
_UNIT_TABLES = {"time": TIME_UNITS, "gyro": GYRO_UNITS, "accel": ACCEL_UNITS, "mag": MAG_UNITS}
#: The DataFrame columns from_dataframe reads (the CSV input schema).
FRAME_COLUMNS = {"t": ("t",), "gyro": ("gx", "gy", "gz"), "accel": ("ax", "ay", "az"), "mag": ("mx", "my", "mz")}

Source = Union[str, PathLike, ImuLog, "pd.DataFrame"]


def _factors(units: Mapping[str, str] | None) -> dict[str, float]:
    """Factors to SI for the units given (SI_UNITS for those not given); ConfigError for an unknown one."""
    given = dict(units or {})
    unknown = sorted(set(given) - set(SI_UNITS))
    if unknown:
        raise ConfigError(f"units: unknown quantity {unknown[0]!r} (known: {', '.join(SI_UNITS)})")
    out = {}
    for key, default in SI_UNITS.items():
        unit = given.get(key, default)
        table = _UNIT_TABLES[key]
        if unit not in table:
            raise ConfigError(f"units: unknown {key} unit {unit!r} (one of {', '.join(table)})")
        out[key] = table[unit]
    return out


def from_arrays(t: Any, gyro: Any, accel: Any, mag: Any = None, mag_t: Any = None, *,
                units: Mapping[str, str] | None = None, name: str = "") -> ImuLog:
    """A log from arrays: t (n,) IMU times; gyro (n, 3) body rates; accel (n, 3) specific force
    (a level board at rest reads [0, 0, −g] in FRD); mag (m, 3) on its own times mag_t (m,)
    (default: the IMU's t, then m = n). units maps "time", "gyro", "accel", "mag" to one of
    s|ms|us|ns, rad/s|deg/s, m/s2|g, uT|nT|mG|G|T (default SI_UNITS). Times become seconds
    since the first sample of either stream. Axes are attlog's body frame (FRD)."""
    f = _factors(units)
    t = np.asarray(t, dtype=float) * f["time"]
    gyro = np.asarray(gyro, dtype=float) * f["gyro"]
    accel = np.asarray(accel, dtype=float) * f["accel"]
    mt = None
    if mag is not None:
        mag = np.asarray(mag, dtype=float) * f["mag"]
        mt = t if mag_t is None else np.asarray(mag_t, dtype=float) * f["time"]
    elif mag_t is not None:
        raise ConfigError("mag_t given without mag")
    firsts = [float(a[0]) for a in (t, mt) if a is not None and a.size and math.isfinite(a[0])]
    t0 = min(firsts) if firsts else 0.0
    label = name or "<arrays>"
    try:
        imu = ImuSamples(t - t0, gyro, accel)
        magnetometer = MagSamples(mt - t0, mag) if mt is not None and len(mt) else None
        return invalid_readings(check_units(ImuLog(imu, magnetometer, meta=LogMeta(source=name, format="arrays",
                                                                       extra={"t_first_s": t0}),
                                       report=ReadReport(rows=len(imu)))))
    except ValueError as exc:
        raise LogFormatError(f"{label}: {exc}") from None


def from_dataframe(df: pd.DataFrame, *, units: Mapping[str, str] | None = None, name: str = "") -> ImuLog:
    """A log from a DataFrame with the CSV input's columns (FRAME_COLUMNS: t, gx gy gz, ax ay az,
    and optionally mx my mz; docs/formats.md): the IMU samples are the rows whose gyro and
    accelerometer cells are all filled, the magnetometer samples those whose mx my mz are, each
    on its own times, as in a CSV with empty cells. units as for from_arrays."""
    label = name or "<DataFrame>"
    needed = [*FRAME_COLUMNS["t"], *FRAME_COLUMNS["gyro"], *FRAME_COLUMNS["accel"]]
    missing = [c for c in needed if c not in df.columns]
    if missing:
        raise LogFormatError(f"{label}: no column(s) {', '.join(missing)} (needs {', '.join(needed)}; "
                             "mx, my, mz optional)")

    def block(cols: tuple[str, ...]) -> np.ndarray:
        return df.loc[:, list(cols)].to_numpy(dtype=float, na_value=np.nan)

    t = block(FRAME_COLUMNS["t"])[:, 0]
    imu = np.hstack([block(FRAME_COLUMNS["gyro"]), block(FRAME_COLUMNS["accel"])])
    rows = ~np.isnan(imu).any(axis=1)
    mag = mag_t = None
    if all(c in df.columns for c in FRAME_COLUMNS["mag"]):
        m = block(FRAME_COLUMNS["mag"])
        mrows = ~np.isnan(m).any(axis=1)
        if mrows.any():
            mag, mag_t = m[mrows], t[mrows]
    return from_arrays(t[rows], imu[rows, :3], imu[rows, 3:], mag, mag_t, units=units, name=name or "<DataFrame>")


def run(source: Source, *, smooth: bool = False, config: EkfConfig | str | PathLike | None = None,
        calibration: Calibration | str | PathLike | None = None, preset: str | None = None,
        read_options: Mapping[str, Any] | None = None, units: Mapping[str, str] | None = None,
        name: str | None = None, **settings: Any) -> Estimate:
    """Estimate attitude from a log: the EKF with online gyro calibration (and the RTS smoother
    with smooth), the gyro-only and accel+mag attitudes; what `attlog run` computes, held in
    memory. source: a path of any format attlog reads (read_options as for
    attlog.io.readers.read_log: fmt, layout, profile, mapping, MCAP topics...), an ImuLog
    (from_arrays), or a pandas DataFrame with the CSV input's columns (units as for
    from_arrays). calibration: a Calibration or the path of a calibration file (attlog
    calibrate). config, preset and settings (EkfConfig fields, e.g. declination_deg=-21,
    init="relative") as layered_config. name: how the input is called in the summary and the
    outputs' metadata (default: the path)."""
    import pandas as pd

    from .calibration.calfile import Calibration, apply_calibration, load_calibration
    from .io.readers import read_log

    is_frame = isinstance(source, pd.DataFrame)
    if units is not None and not is_frame:
        raise ConfigError("units are for a DataFrame source (from_arrays takes units too; "
                          "a CSV path takes a mapping: read_options={'mapping': ...})")
    calib = load_calibration(calibration) if isinstance(calibration, (str, PathLike)) else calibration
    if calib is not None and not isinstance(calib, Calibration):
        raise ConfigError(f"calibration must be a Calibration or a file path, got {type(calib).__name__}")
    cfg = layered_config(config, calibration=calib, preset=preset, **settings)
    if isinstance(source, ImuLog):
        log, label = source, name or source.meta.source
    elif isinstance(source, (str, PathLike)):
        label = name or str(source)
        log = read_log(str(source), **dict(read_options or {}), label=label)
    elif is_frame:
        label = name or "<DataFrame>"
        log = from_dataframe(source, units=units, name=label)
    else:
        raise TypeError(f"source must be a path, an ImuLog or a pandas DataFrame, got {type(source).__name__}")
    if calib is not None:
        log = apply_calibration(log, calib)
    return estimate(log, cfg, smooth=smooth, name=label)


__all__ = ["Estimate", "EkfConfig", "FRAME_COLUMNS", "SI_UNITS", "from_arrays", "from_dataframe", "layered_config",
           "run"]
