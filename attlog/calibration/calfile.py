"""The calibration file: one versioned, human-readable TOML file with the sensor models, the
noise figures, the filter settings derived from them, the source logs and the date.

Layout (version 1; docs/calibration.md has an example)::
    [calibration]            format = "attlog-calibration", version, created (UTC), attlog_version
    [[source]]               path, sensors = [...], duration_s, imu_samples, mag_samples
    [gyro] [accel] [mag]     unit, input ("si" | "raw"), frame, date, sources,
                             offset = [3 numbers], matrix = [[3], [3], [3]]  (si = matrix·(raw − offset)),
                             then the figures of the fit (information only, not read back)
    [noise.gyro] [noise.accel]   Allan figures (information)
    [filter]                 EkfConfig settings (e.g. gyro_noise_dps_rthz, bias_rw_dps_rts)

Only `offset`, `matrix`, `unit`, `input`, `frame` of the sensor tables and the [filter] table
are used when the file is applied; everything else documents where the numbers came from.
`input = "si"`: the model corrects a log already in SI units (as read); `"raw"`: it maps a
raw log's counts straight to SI in the body frame. Merging (`merge_calibrations`, or
`write_calibration(..., merge=True)`) replaces whole sensor and noise tables with the newer
ones, updates [filter] key by key and keeps the list of sources of both.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_output
from ..config_file import check_setting
from ..errors import CalibrationError, ConfigError
from ..estimation.config import EkfConfig
from ..toml_file import read_toml
from ..types import ImuLog, ImuSamples, MagSamples, RawImuLog
from .models import DeviceModel, LinearSensorModel, rows_times


__all__ = ["FORMAT", "VERSION", "Calibration", "SensorEntry", "apply_calibration", "calibration_to_toml",
           "load_calibration", "merge_calibrations", "write_calibration"]

FORMAT = "attlog-calibration"
VERSION = 1
SENSORS = ("gyro", "accel", "mag")
UNITS = {"gyro": "rad/s", "accel": "m/s2", "mag": "uT"}


@dataclass(frozen=True)
class SensorEntry:
    """One sensor's calibration: the model, whether it applies to SI ("si") or raw ("raw")
    input, the body frame of the logs it was fitted on, the date, the source logs, and the
    fit's figures (information)."""

    model: LinearSensorModel
    input: str = "si"
    frame: str = ""
    date: str = ""
    sources: tuple[str, ...] = ()
    info: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Calibration:
    """Contents of a calibration file. sensors: "gyro"/"accel"/"mag" → SensorEntry; noise:
    "gyro"/"accel" → figures; filter: EkfConfig field → value; sources: one dict per log."""

    sensors: dict[str, SensorEntry] = field(default_factory=dict)
    noise: dict[str, dict[str, Any]] = field(default_factory=dict)
    filter: dict[str, Any] = field(default_factory=dict)
    sources: list[dict[str, Any]] = field(default_factory=list)
    created: str = ""
    version: int = VERSION
    attlog_version: str = ""

    @property
    def filter_settings(self) -> dict[str, Any]:
        """The [filter] table (EkfConfig field → value), e.g. for config_from_mapping."""
        return dict(self.filter)


# --------------------------------------------------------------------------- TOML writing

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else '"' + k.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _value(v: Any) -> str:
    if isinstance(v, bool) or isinstance(v, np.bool_):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, np.ndarray):
        return _value(v.tolist())
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if v is None:
        raise TypeError("TOML has no null")
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _table(lines: list[str], name: str, data: dict[str, Any], comment: str = "") -> None:
    simple = {k: v for k, v in data.items() if not isinstance(v, dict) and v is not None}
    nested = {k: v for k, v in data.items() if isinstance(v, dict)}
    lines.append("")
    if comment:
        lines.extend(f"# {c}" if c else "#" for c in comment.split("\n"))
    lines.append(f"[{name}]")
    for k, v in simple.items():
        lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in nested.items():
        _table(lines, f"{name}.{_key(k)}", v)


def _matrix_rows(m: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.asarray(m)]


def calibration_to_toml(calib: Calibration) -> str:
    """The file's text (see the module docstring)."""
    lines = [
        "# attlog calibration file (docs/calibration.md).",
        "# Each sensor: si = matrix · (raw − offset); applied by `attlog run LOG -c THIS_FILE`.",
        "# Only offset, matrix, unit, input, frame and the [filter] table are used; the rest is information.",
    ]
    _table(lines, "calibration", {"format": FORMAT, "version": int(calib.version), "created": calib.created,
                                  "attlog_version": calib.attlog_version})
    for src in calib.sources:
        lines.append("")
        lines.append("[[source]]")
        for k, v in src.items():
            if v is not None and not isinstance(v, dict):
                lines.append(f"{_key(k)} = {_value(v)}")
    for name in SENSORS:
        e = calib.sensors.get(name)
        if e is None:
            continue
        body = {"unit": e.model.unit, "input": e.input, "frame": e.frame, "date": e.date,
                "sources": list(e.sources), "offset": [float(x) for x in e.model.offset],
                "matrix": _matrix_rows(e.model.matrix)}
        body |= {k: v for k, v in e.info.items() if k not in body}
        _table(lines, name, body, comment=_SENSOR_COMMENTS[name])
    for name, figs in calib.noise.items():
        _table(lines, f"noise.{_key(name)}", figs, comment=_NOISE_COMMENTS.get(name, ""))
    if calib.filter:
        _table(lines, "filter", dict(calib.filter),
               comment="EKF settings from the noise analysis (EkfConfig fields, docs/config.md); "
                       "the continuous → discrete\nconversion per step Δt is in docs/calibration.md.")
    return "\n".join(lines) + "\n"


_SENSOR_COMMENTS = {
    "gyro": "Gyro: offset = bias (rad/s), matrix = diag(1/scale); ω = (ω̃ − b)/s (paper eq. 4).",
    "accel": "Accelerometer: offset (m/s²) and matrix (scale, misalignment) from still orientations.",
    "mag": "Magnetometer: offset = hard iron, matrix = soft iron (symmetric, det 1), from an ellipsoid fit.",
}
_NOISE_COMMENTS = {
    "gyro": "Gyro noise from the Allan deviation of a still stretch (information).",
    "accel": "Accelerometer noise from the Allan deviation of a still stretch (information).",
}


def write_calibration(path: str | Path, result: Any, *, merge: bool = False) -> Path:
    """Write a calibration file atomically (a CalibrationResult or a Calibration). merge:
    when `path` exists, merge into it (newer tables win, sources are kept). Returns the path."""
    calib = result if isinstance(result, Calibration) else result.calibration
    p = Path(path)
    if merge and p.exists():
        calib = merge_calibrations(load_calibration(p), calib)
    text = calibration_to_toml(calib)
    with atomic_output(p) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return p


# --------------------------------------------------------------------------- reading


def _vec3(where: str, v: Any) -> np.ndarray:
    if not (isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                        for x in v)):
        raise ConfigError(f"{where}: expected a list of 3 numbers, got {v!r}")
    a = np.array(v, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: values must be finite, got {v!r}")
    return a


def _mat3(where: str, v: Any) -> np.ndarray:
    if not (isinstance(v, list) and len(v) == 3):
        raise ConfigError(f"{where}: expected a 3×3 matrix (a list of 3 lists of 3 numbers), got {v!r}")
    return np.array([_vec3(f"{where} row {i + 1}", row) for i, row in enumerate(v)])


def calibration_from_dict(data: dict[str, Any], source: str = "calibration") -> Calibration:
    """A Calibration from the parsed TOML (checks format, version and every model)."""
    head = data.get("calibration")
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise ConfigError(f"{source}: not an attlog calibration file (no [calibration] table with "
                          f'format = "{FORMAT}")')
    version = head.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ConfigError(f"{source}: [calibration] version must be a positive integer, got {version!r}")
    if version > VERSION:
        raise ConfigError(f"{source}: calibration file version {version} is newer than this attlog reads "
                          f"({VERSION}); upgrade attlog")
    known = {"calibration", "source", "noise", "filter", *SENSORS}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{source}: unknown table(s) {', '.join(unknown)}")
    sensors = {}
    for name in SENSORS:
        t = data.get(name)
        if t is None:
            continue
        if not isinstance(t, dict):
            raise ConfigError(f"{source}: [{name}] must be a table")
        for req in ("offset", "matrix"):
            if req not in t:
                raise ConfigError(f"{source}: [{name}] has no {req}")
        unit = t.get("unit", UNITS[name])
        if unit != UNITS[name]:
            raise ConfigError(f"{source}: [{name}] unit must be {UNITS[name]!r}, got {unit!r}")
        inp = t.get("input", "si")
        if inp not in ("si", "raw"):
            raise ConfigError(f"{source}: [{name}] input must be \"si\" or \"raw\", got {inp!r}")
        try:
            model = LinearSensorModel(_vec3(f"{source}: [{name}] offset", t["offset"]),
                                      _mat3(f"{source}: [{name}] matrix", t["matrix"]), unit)
        except ValueError as exc:  # the offset and the entries are finite: the matrix is singular
            raise ConfigError(f"{source}: [{name}] matrix: {exc}") from None
        srcs = t.get("sources", [])
        info = {k: v for k, v in t.items() if k not in ("offset", "matrix", "unit", "input", "frame", "date", "sources")}
        sensors[name] = SensorEntry(model, inp, str(t.get("frame", "")), str(t.get("date", "")),
                                    tuple(str(s) for s in srcs) if isinstance(srcs, list) else (), info)
    noise = data.get("noise", {})
    filt = data.get("filter", {})
    if not isinstance(noise, dict) or not isinstance(filt, dict):
        raise ConfigError(f"{source}: [noise] and [filter] must be tables")
    _check_filter(filt, source)
    srcs = data.get("source", [])
    if not isinstance(srcs, list):
        raise ConfigError(f"{source}: [[source]] must be an array of tables")
    return Calibration(sensors, dict(noise), dict(filt), [dict(s) for s in srcs], str(head.get("created", "")),
                       version, str(head.get("attlog_version", "")))


def _check_filter(filt: dict[str, Any], source: str) -> None:
    """ConfigError naming the file and the key for a [filter] setting that EkfConfig does not
    have or whose value has the wrong type or is out of its range (docs/config.md)."""

    known = EkfConfig.field_names()
    for key, value in filt.items():
        if key not in known:
            raise ConfigError(f"{source}: [filter] unknown setting {key!r} (docs/config.md lists them)")
        try:
            check_setting(key, value)
        except ConfigError as exc:
            raise ConfigError(f"{source}: [filter] {exc}") from None


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file; ConfigError (one line, naming the file) when it is unreadable
    or malformed."""
    return calibration_from_dict(read_toml(path, "calibration"), str(path))


def merge_calibrations(*calibs: Calibration) -> Calibration:
    """Merge calibrations, later ones winning: whole sensor and noise tables are replaced,
    [filter] is updated key by key, sources are concatenated (a path already listed gets the
    union of its sensors)."""
    if not calibs:
        return Calibration()
    out = calibs[0]
    for new in calibs[1:]:
        sources = [dict(s) for s in out.sources]
        for s in new.sources:
            for old in sources:
                if old.get("path") == s.get("path"):
                    merged = dict(s)
                    merged["sensors"] = sorted(set(old.get("sensors", [])) | set(s.get("sensors", [])))
                    old.clear()
                    old.update(merged)
                    break
            else:
                sources.append(dict(s))
        out = replace(out, sensors={**out.sensors, **new.sensors}, noise={**out.noise, **new.noise},
                      filter={**out.filter, **new.filter}, sources=sources,
                      created=new.created or out.created, version=max(out.version, new.version),
                      attlog_version=new.attlog_version or out.attlog_version)
    return out


# --------------------------------------------------------------------------- applying


def apply_calibration(log: ImuLog | RawImuLog, calib: Calibration, *, device: DeviceModel | None = None) -> ImuLog:
    """Apply a calibration to a log: the corrected log in SI units (same time bases).

    ImuLog (SI as read): the "si" models are applied to gyro, accelerometer and magnetometer;
    sensors without a model pass unchanged. A model's frame must match the log's body frame.
    RawImuLog (counts): "raw" models map counts straight to SI; other sensors need `device`
    (the device profile's counts → SI models), after which their "si" models are applied.
    Raises CalibrationError when the calibration does not fit the log."""
    if isinstance(log, RawImuLog):
        return _apply_raw(log, calib, device)
    if not isinstance(log, ImuLog):
        raise TypeError(f"apply_calibration needs an ImuLog or RawImuLog, got {type(log).__name__}")
    check_si_calibration(calib, log.meta.body_frame)
    imu, mag = calibrate_samples(log.imu, log.mag, calib)
    return ImuLog(imu, mag, log.reference, log.meta, log.report)


def check_si_calibration(calib: Calibration, body_frame: str) -> None:
    """Raise CalibrationError unless every model of `calib` maps SI readings in `body_frame`."""
    for name, e in calib.sensors.items():
        if e.input != "si":
            raise CalibrationError(f"the {name} calibration maps raw counts to SI (input = \"raw\") but the log is "
                                   "already in SI units")
        if e.frame and body_frame and e.frame != body_frame:
            raise CalibrationError(f"the {name} calibration was made in the {e.frame!r} frame but the log is in "
                                   f"the {body_frame!r} frame (read it with the same column mapping)")


def calibrate_samples(imu: ImuSamples, mag: MagSamples | None, calib: Calibration) -> tuple[ImuSamples, MagSamples | None]:
    """The "si" models of `calib` applied to SI samples (a whole log or a chunk of it, row by
    row: the same bits either way); checked beforehand with check_si_calibration."""
    g = calib.sensors.get("gyro")
    a = calib.sensors.get("accel")
    m = calib.sensors.get("mag")
    new_imu = ImuSamples(imu.t, g.model.apply(imu.omega_b) if g else imu.omega_b,
                         a.model.apply(imu.f_b) if a else imu.f_b)
    if m is not None and mag is not None:
        mag = MagSamples(mag.t, m.model.apply(mag.m_b))
    return new_imu, mag


def _apply_raw(raw: RawImuLog, calib: Calibration, device: DeviceModel | None) -> ImuLog:
    out = {}
    rot = None if device is None else np.asarray(device.body_from_sensor, dtype=float)
    for name, data in (("gyro", raw.gyro), ("accel", raw.accel), ("mag", raw.mag)):
        e = calib.sensors.get(name)
        if e is not None and e.input == "raw":
            out[name] = e.model.apply(data)
            continue
        if device is None:
            raise CalibrationError(f"the log holds raw counts and the calibration has no raw {name} model: "
                                   "the device profile's counts → SI models are needed")
        si = rows_times(getattr(device, name).apply(data), rot)
        out[name] = e.model.apply(si) if e is not None else si
    imu = ImuSamples(raw.imu_t, out["gyro"], out["accel"])
    mag = MagSamples(raw.mag_t, out["mag"]) if raw.mag_t.shape[0] else None
    return ImuLog(imu, mag, None, raw.meta, raw.report)
