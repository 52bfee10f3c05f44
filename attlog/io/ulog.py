"""PX4 ULog input (docs/formats.md, "PX4 ULog"): the IMU, magnetometer and onboard attitude of a
``.ulg`` flight log → ImuLog, parsed by pyulog.

Streams (instance N chosen by ``imu_instance`` / ``mag_instance``, default 0, the primary):

* IMU: ``sensor_combined`` (gyro_rad rad/s at ``timestamp``; accelerometer_m_s2, specific force,
  sampled at ``timestamp + accelerometer_timestamp_relative``), already calibrated and rotated
  into the body frame by PX4. Without it (or for an instance it does not have), ``vehicle_imu``:
  delta angle and delta velocity over their dt, as mean rate and specific force at
  ``timestamp_sample``, refused when it is logged too sparsely to be integrated.
* Magnetometer, gauss → µT: ``vehicle_magnetometer`` (calibrated, body frame); else the
  ``magnetometer_ga`` of older logs' ``sensor_combined`` (a new sample where
  ``timestamp + magnetometer_timestamp_relative`` changes; the rows that repeat the last
  sample are not new samples and are left out); else ``sensor_mag`` (the driver's output,
  before calibration: a warning says so).
* Reference attitude: ``vehicle_attitude.q``, body FRD → NED, Hamilton [w, x, y, z]: PX4's own
  estimate, kept for comparison (never used by the filter).
* Declination: the ``EKF2_MAG_DECL`` parameter (°, + east), recorded as the log's world.

Conventions: PX4's body frame is FRD and its world NED, attlog's own: nothing is rotated. Time
stamps are µs since boot; t = 0 at the first sample of the streams read, the boot-clock time
of t = 0 in meta.extra["t_first_s"]; the UTC start from the GPS time when the log has a fix.

Damage: pyulog reads a cut file up to its last whole message ("truncated file", found by a
walk over the message headers, scan_messages) and resynchronises after corrupt bytes (counted
as "corrupt data"; ULog has no checksum, so damage inside a message's payload goes unseen);
logger dropouts (the logger's own record of lost data) are
counted as "logger dropout" (their total duration in the counts). pyulog's diagnostics, which it
prints, are captured and kept in meta.extra["findings"], never on stdout.
"""
from __future__ import annotations

import io
import os
import struct
from collections import Counter
from contextlib import redirect_stdout
from typing import Any

import numpy as np

from ..errors import LogFormatError
from .flight_controller import GAUSS_TO_UT, FlightLog, Stream, assemble, board_rotation, ordered_streams, rate_hz
from .text import printable

ULOG_MAGIC = b"ULog\x01\x12\x35"
#: accelerometer_/magnetometer_timestamp_relative of a sample that is not valid (PX4's RELATIVE_TIMESTAMP_INVALID).
RELATIVE_INVALID = 0x7FFFFFFF
#: Topics the reader needs (pyulog parses only these).
READ_TOPICS = ("sensor_combined", "vehicle_imu", "vehicle_magnetometer", "sensor_mag", "vehicle_attitude",
               "vehicle_gps_position")
#: Parameters recorded in the metadata and shown by `attlog info`: the declination used, and
#: those that say how the sensors were mounted and sampled.
PARAMETERS_USED = ("EKF2_MAG_DECL", "EKF2_DECL_TYPE", "SENS_BOARD_ROT", "SENS_BOARD_X_OFF", "SENS_BOARD_Y_OFF",
                   "SENS_BOARD_Z_OFF", "IMU_GYRO_RATEMAX", "IMU_INTEG_RATE", "CAL_MAG0_ROT")
#: A vehicle_imu stream whose samples' dt cover less than this share of its span is not continuous.
MIN_COVERAGE = 0.9


def _pyulog() -> Any:
    try:
        import pyulog  # noqa: F401
        from pyulog import ULog
    except ImportError:  # a dependency of attlog: only a broken install lacks it
        raise LogFormatError("reading PX4 ULog files needs the pyulog package (pip install pyulog)") from None
    return ULog


class _FileLikeBytes(io.BytesIO):
    """Bytes that seek like a file: before the start is an error (OSError), as on disk, where
    io.BytesIO would stay at 0 (and pyulog, stepping back over a damaged header, loop forever)."""

    def seek(self, pos: int, whence: int = 0) -> int:
        base = 0 if whence == 0 else self.tell() if whence == 1 else len(self.getbuffer())
        if base + pos < 0:
            raise OSError(22, "Invalid argument: seek before the start")
        return super().seek(pos, whence)


def load_ulog(source: Any, label: str, topics: tuple[str, ...] | None = READ_TOPICS) -> tuple[Any, list[str]]:
    """(pyulog.ULog, pyulog's printed diagnostics) of a path or bytes; LogFormatError (one line
    naming the file) when pyulog cannot parse it at all."""
    ULog = _pyulog()
    from pyulog.exceptions import ULogException

    if isinstance(source, (str, os.PathLike)):
        src: Any = str(source)
    else:
        src = _FileLikeBytes(source if isinstance(source, (bytes, bytearray)) else source.read())
    printed = io.StringIO()
    try:
        with redirect_stdout(printed):
            ulog = ULog(src, list(topics) if topics is not None else None, True)
    except FileNotFoundError:
        raise LogFormatError(f"{label}: no such file") from None
    except ULogException as exc:
        raise LogFormatError(f"{label}: not a readable ULog file ({printable(exc)})") from None
    except (struct.error, ValueError, IndexError, KeyError, OverflowError, UnicodeDecodeError, TypeError,
            OSError) as exc:
        raise LogFormatError(f"{label}: damaged ULog file, its definitions cannot be parsed "
                             f"({type(exc).__name__}: {printable(exc)})") from None
    findings = [printable(line.strip()) for line in printed.getvalue().splitlines() if line.strip()]
    return ulog, findings


#: ULog message types (the 3-byte header's type byte): definitions and data sections.
_MESSAGE_TYPES = frozenset(b"BFIMPQADLCRSO")


def scan_messages(data: bytes, appended: list[int] | tuple[int, ...] = ()) -> dict[str, int]:
    """A walk over the message headers (u16 size, u8 type) of a ULog file's bytes: how many whole
    messages, whether the last one is cut short ("truncated": the file ends inside it) and
    whether an unknown type byte was met ("unknown type", where the walk stops: pyulog then
    resynchronises on its own). Each appended data section (offsets from the flag bits) is
    walked from its start; a message cut at the start of the next section is not a truncation."""
    out = {"messages": 0, "truncated": 0, "unknown type": 0}
    starts = [16] + sorted(int(o) for o in appended if 16 < int(o) < len(data))
    ends = starts[1:] + [len(data)]
    for pos, end in zip(starts, ends):
        while pos + 3 <= end:
            size = data[pos] | (data[pos + 1] << 8)
            if data[pos + 2] not in _MESSAGE_TYPES:
                out["unknown type"] += 1
                break
            if pos + 3 + size > end:
                if end == len(data):
                    out["truncated"] = 1
                break
            out["messages"] += 1
            pos += 3 + size
        else:
            if end == len(data) and pos != end:
                out["truncated"] = 1
    return out


def _datasets(ulog: Any, name: str) -> dict[int, Any]:
    return {d.multi_id: d for d in ulog.data_list if d.name == name}


def _vector(d: Any, *names: str) -> np.ndarray | None:
    """Columns NAME[0], NAME[1], NAME[2] of a dataset (the first name it has) as (n, 3) float64."""
    for name in names:
        keys = [f"{name}[{i}]" for i in range(3)]
        if all(k in d.data for k in keys):
            return np.column_stack([d.data[k].astype(np.float64) for k in keys])
    return None


def _time(d: Any) -> np.ndarray:
    """The sampling time of a dataset's messages: timestamp_sample where the topic has it."""
    key = "timestamp_sample" if "timestamp_sample" in d.data else "timestamp"
    return d.data[key].astype(np.int64)


def _instances(found: dict[int, Any]) -> str:
    return ", ".join(str(i) for i in sorted(found)) or "none"


def _imu_stream(ulog: Any, label: str, instance: int, counts: Counter, warnings: list[str]) -> Stream:
    combined = _datasets(ulog, "sensor_combined")
    if instance in combined:
        d = combined[instance]
        gyro = _vector(d, "gyro_rad", "gyro_rad_s")
        accel = _vector(d, "accelerometer_m_s2")
        if gyro is None or accel is None:
            raise LogFormatError(f"{label}: sensor_combined[{instance}] has no gyro_rad / accelerometer_m_s2 fields")
        t = d.data["timestamp"].astype(np.int64)
        if "accelerometer_timestamp_relative" in d.data:
            rel = d.data["accelerometer_timestamp_relative"].astype(np.int64)
            invalid = rel == RELATIVE_INVALID
            if invalid.any():
                accel[invalid] = np.nan
                counts["IMU samples without accelerometer values (NaN)"] += int(np.count_nonzero(invalid))
            valid = rel[~invalid]
            if valid.size and np.any(valid != 0):
                warnings.append(f"sensor_combined: the accelerometer is sampled {np.median(valid) / 1000:+.2f} ms "
                                f"(median; at most {np.max(np.abs(valid)) / 1000:.2f} ms) from the gyro; the IMU "
                                "samples are on the gyro's time stamps")
        return Stream(t, np.column_stack([gyro, accel]), f"sensor_combined[{instance}]")
    imus = _datasets(ulog, "vehicle_imu")
    if instance in imus:
        d = imus[instance]
        dang = _vector(d, "delta_angle")
        dvel = _vector(d, "delta_velocity")
        if dang is None or dvel is None or "delta_angle_dt" not in d.data or "delta_velocity_dt" not in d.data:
            raise LogFormatError(f"{label}: vehicle_imu[{instance}] has no delta_angle / delta_velocity fields")
        t = _time(d)
        dt_a = d.data["delta_angle_dt"].astype(np.float64) * 1e-6
        dt_v = d.data["delta_velocity_dt"].astype(np.float64) * 1e-6
        span = float(t[-1] - t[0]) * 1e-6 if t.size > 1 else 0.0
        coverage = float(dt_a[1:].sum()) / span if span > 0 else 0.0
        if coverage < MIN_COVERAGE:
            rate = rate_hz(t) or 0.0
            raise LogFormatError(
                f"{label}: vehicle_imu[{instance}] is logged at {rate:.1f} Hz and each sample integrates "
                f"{np.median(dt_a) * 1000:.1f} ms: its samples cover {100 * coverage:.0f} % of the time, not a "
                "continuous IMU stream (log sensor_combined, or vehicle_imu at full rate)")
        with np.errstate(divide="ignore", invalid="ignore"):
            gyro = dang / dt_a[:, None]
            accel = dvel / dt_v[:, None]
        bad = ~(dt_a > 0) | ~(dt_v > 0)
        if bad.any():
            gyro[bad] = np.nan
            accel[bad] = np.nan
            counts["IMU samples with a zero integration interval (NaN)"] += int(np.count_nonzero(bad))
        return Stream(t, np.column_stack([gyro, accel]), f"vehicle_imu[{instance}]")
    raise LogFormatError(f"{label}: no IMU instance {instance} (sensor_combined instances: {_instances(combined)}; "
                         f"vehicle_imu instances: {_instances(imus)})")


def _mag_stream(ulog: Any, label: str, instance: int | None, counts: Counter,
                warnings: list[str]) -> Stream | None:
    n = 0 if instance is None else instance
    vmag = _datasets(ulog, "vehicle_magnetometer")
    if n in vmag:
        d = vmag[n]
        m = _vector(d, "magnetometer_ga")
        if m is not None:
            return Stream(_time(d), m * GAUSS_TO_UT, f"vehicle_magnetometer[{n}]")
    combined = _datasets(ulog, "sensor_combined")
    if n == 0 and 0 in combined and "magnetometer_timestamp_relative" in combined[0].data:
        d = combined[0]
        m = _vector(d, "magnetometer_ga")
        if m is not None:
            rel = d.data["magnetometer_timestamp_relative"].astype(np.int64)
            t = d.data["timestamp"].astype(np.int64) + rel
            ok = rel != RELATIVE_INVALID
            new = ok & np.concatenate([[True], np.diff(t) != 0])
            repeated = int(np.count_nonzero(ok & ~new))
            if repeated:
                counts["sensor_combined rows repeating the last magnetometer sample (not new samples)"] += repeated
            return Stream(t[new], m[new] * GAUSS_TO_UT, "sensor_combined[0].magnetometer_ga")
    smag = _datasets(ulog, "sensor_mag")
    if n in smag:
        d = smag[n]
        if all(k in d.data for k in ("x", "y", "z")):
            warnings.append(f"magnetometer from sensor_mag[{n}], the driver's output before calibration "
                            "(the log has no vehicle_magnetometer): hard and soft iron are not removed")
            m = np.column_stack([d.data[k].astype(np.float64) for k in ("x", "y", "z")])
            return Stream(_time(d), m * GAUSS_TO_UT, f"sensor_mag[{n}]")
    if instance is not None:
        raise LogFormatError(f"{label}: no magnetometer instance {instance} (vehicle_magnetometer instances: "
                             f"{_instances(vmag)}; sensor_mag instances: {_instances(smag)})")
    return None


def _reference(ulog: Any) -> Stream | None:
    att = _datasets(ulog, "vehicle_attitude")
    if 0 not in att:
        return None
    d = att[0]
    keys = [f"q[{i}]" for i in range(4)]
    if not all(k in d.data for k in keys):
        return None
    q = np.column_stack([d.data[k].astype(np.float64) for k in keys])
    norm = np.linalg.norm(q, axis=1)
    ok = np.isfinite(norm) & (norm > 0.5) & (norm < 1.5)
    return Stream(_time(d)[ok], q[ok], "vehicle_attitude[0].q")


def _utc_offset_us(ulog: Any) -> int | None:
    """UTC − boot time, µs, from the first GPS message with a UTC time, or None."""
    gps = _datasets(ulog, "vehicle_gps_position")
    if 0 not in gps or "time_utc_usec" not in gps[0].data:
        return None
    utc = gps[0].data["time_utc_usec"].astype(np.int64)
    ts = gps[0].data["timestamp"].astype(np.int64)
    ok = np.flatnonzero((utc > 10**15) & (ts > 0))
    return int(utc[ok[0]] - ts[ok[0]]) if ok.size else None


def _system(ulog: Any) -> dict[str, str]:
    """The system the log was written by: sys_name, ver_hw, the PX4 version (v1.11.2, with its
    kind when it is not a release) and the firmware's git hash."""
    info = ulog.msg_info_dict
    out = {k: printable(str(info[k])) for k in ("sys_name", "ver_hw", "ver_sw") if k in info}
    v = info.get("ver_sw_release")
    if isinstance(v, int) and v:
        kind = v & 0xFF
        tag = "" if kind == 255 else (" (RC)" if kind >= 192 else " (beta)" if kind >= 128 else
                                      " (alpha)" if kind >= 64 else " (development)")
        out["version"] = f"v{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}{tag}"
    return out


def parameters_used(ulog: Any) -> dict[str, Any]:
    """The values of PARAMETERS_USED the log has, as at its start."""
    p = ulog.initial_parameters
    return {k: p[k] for k in PARAMETERS_USED if k in p}


def _bytes(source: Any) -> bytes:
    if isinstance(source, (str, os.PathLike)):
        with open(source, "rb") as fh:
            return fh.read()
    return bytes(source)


def read_ulog_log(source: Any, label: str, *, imu_instance: int | None = None,
                  mag_instance: int | None = None) -> Any:
    """Read a PX4 ULog file (a path or its bytes) into an ImuLog (module docstring)."""
    data = _bytes(source)
    ulog, findings = load_ulog(data, label)
    if not ulog.data_list:
        raise LogFormatError(f"{label}: a ULog file without data messages ({len(data)} bytes: cut short after "
                             "its definitions?)")
    scan = scan_messages(data, getattr(ulog, "_appended_offsets", []) or [])
    counts: Counter[str] = Counter()
    skipped: Counter[str] = Counter()
    warnings: list[str] = []
    imu = _imu_stream(ulog, label, 0 if imu_instance is None else int(imu_instance), counts, warnings)
    mag = _mag_stream(ulog, label, None if mag_instance is None else int(mag_instance), counts, warnings)
    ref = _reference(ulog)
    imu, mag, ref, rows = ordered_streams(imu, mag, ref, skipped, label)
    lo, hi = int(imu.t_us[0]), int(imu.t_us[-1])
    for d in ulog.dropouts:  # a dropout is stamped with the last time logged before it
        if lo <= d.timestamp <= hi:
            skipped["logger dropout"] += 1
            counts["logger dropout ms (total)"] += int(d.duration)
        else:
            counts["logger dropouts outside the IMU samples' span"] += 1
    if ulog.file_corruption or scan["unknown type"]:
        skipped["corrupt data"] += 1
    if scan["truncated"]:
        skipped["truncated file"] += 1
    appended = len(getattr(ulog, "_appended_offsets", []) or [])
    if appended:
        counts["appended data sections"] += appended
    params = parameters_used(ulog)
    decl = params.get("EKF2_MAG_DECL")
    declination = float(decl) if decl is not None and np.isfinite(decl) and -180 <= decl <= 180 else None
    offset = _utc_offset_us(ulog)
    streams = [s for s in (imu, mag, ref) if s is not None and len(s)]
    t0_us = min(int(s.t_us[0]) for s in streams)
    extra: dict[str, Any] = {
        "parameters": params,
        "board_rotation": board_rotation("SENS_BOARD_ROT", params),
        "declination_from": "EKF2_MAG_DECL" if declination is not None else None,
        "system": _system(ulog),
        "dropouts": [{"t_boot_s": d.timestamp * 1e-6, "duration_ms": int(d.duration)} for d in ulog.dropouts],
        "findings": findings,
        "warnings": warnings,
    }
    fl = FlightLog("ulog", str(label), imu, mag, ref, declination,
                   None if offset is None else (t0_us + offset) * 1000, extra)
    return assemble(fl, rows=rows, skipped=skipped, counts=counts)


def ulog_info(path: str) -> dict[str, Any]:
    """What `attlog info` tells of a ULog file besides the streams read: every topic and
    instance with its message count, rate and span, the dropouts, the parameters used, the
    system, appended data and corruption."""
    ulog, findings = load_ulog(path, str(path), topics=None)
    # pyulog stamps a dropout with the latest time stamp before it of the topics it parses; over
    # every topic, one stale or future stamp moves them all: stamped by the sensor topics instead
    timed, _ = load_ulog(path, str(path))
    topics = []
    for d in sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id)):
        t = d.data["timestamp"].astype(np.int64)
        span = float(t[-1] - t[0]) * 1e-6 if t.size > 1 else 0.0
        topics.append({"topic": d.name, "instance": int(d.multi_id), "messages": int(t.size),
                       "rate_hz": rate_hz(t), "duration_s": span})
    return {
        "path": str(path),
        "format": "ulog",
        "topics": topics,
        "dropouts": [{"t_boot_s": d.timestamp * 1e-6, "duration_ms": int(d.duration)} for d in timed.dropouts],
        "dropout_ms_total": int(sum(d.duration for d in timed.dropouts)),
        "parameters_used": parameters_used(ulog),
        "board_rotation": board_rotation("SENS_BOARD_ROT", ulog.initial_parameters),
        "parameters": len(ulog.initial_parameters),
        "changed_parameters": len(ulog.changed_parameters),
        "system": _system(ulog),
        "start_boot_s": ulog.start_timestamp * 1e-6,
        "last_boot_s": ulog.last_timestamp * 1e-6,
        "appended_data_sections": len(getattr(ulog, "_appended_offsets", []) or []),
        "corrupt": bool(ulog.file_corruption),
        "logged_messages": len(ulog.logged_messages),
        "findings": findings,
    }
