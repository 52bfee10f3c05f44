"""What the flight-controller log readers (PX4 ULog: attlog.io.ulog; ArduPilot DataFlash:
attlog.io.dataflash) share: keeping a stream's samples in time order, the time base (seconds
since the log's first sample, the log's own clock kept in meta.extra["t_first_s"]) and the
assembly of the ImuLog with its reference attitude and world.

Both autopilots log in attlog's frames: body FRD, world NED (their attitude quaternion rotates
body vectors into NED, Hamilton, scalar first), time stamps in µs since boot.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import LogFormatError
from ..types import AttitudeTrack, ImuLog, ImuSamples, LogMeta, MagSamples, ReadReport

#: Gauss (PX4) and milligauss (ArduPilot) to µT.
GAUSS_TO_UT = 100.0
MILLIGAUSS_TO_UT = 0.1
US = 1e-6


@dataclass
class Stream:
    """One stream as read: times in µs since boot (int64) and its (n, k) values, or a tuple of
    (n, 3) arrays (an IMU's gyro and accelerometer kept apart: no copy of a large log's
    samples when they become ImuSamples)."""

    t_us: np.ndarray
    values: Any  # np.ndarray (n, k), or a tuple of (n, 3) arrays
    source: str  # e.g. "sensor_combined[0]", "IMU[0]"

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


def _rows(values: Any, keep: np.ndarray) -> Any:
    return tuple(v[keep] for v in values) if isinstance(values, tuple) else values[keep]


def in_time_order(stream: Stream, skipped: Counter, kind: str) -> Stream:
    """The stream's samples that can be used: time stamp not zero (unset), and later than every
    earlier sample (a clock that goes back drops what follows until it passes its old maximum);
    the samples left out counted in `skipped` by reason."""
    t, v = stream.t_us, stream.values
    keep = t > 0
    if not keep.all():
        skipped[f"zero time stamp ({kind})"] += int(np.count_nonzero(~keep))
        t, v = t[keep], _rows(v, keep)
    if t.size > 1:
        before = np.maximum.accumulate(t)[:-1]
        ok = np.concatenate([[True], t[1:] > before])
        if not ok.all():
            dup = np.concatenate([[False], t[1:] == before])
            skipped[f"duplicate time ({kind})"] += int(np.count_nonzero(dup))
            skipped[f"time not increasing ({kind})"] += int(np.count_nonzero(~ok & ~dup))
            t, v = t[ok], _rows(v, ok)
    return Stream(t, v, stream.source)


def ordered_streams(imu: Stream, mag: Stream | None, ref: Stream | None, skipped: Counter,
                    label: str) -> tuple[Stream, Stream | None, Stream | None, int]:
    """The IMU, magnetometer and reference streams of a flight log in time order (in_time_order,
    what is left out counted in `skipped`), and the number of records they held before;
    LogFormatError naming `label` when fewer than 2 IMU samples are left."""
    rows = len(imu) + (len(mag) if mag is not None else 0) + (len(ref) if ref is not None else 0)
    imu = in_time_order(imu, skipped, "IMU")
    mag = in_time_order(mag, skipped, "magnetometer") if mag is not None else None
    ref = in_time_order(ref, skipped, "reference") if ref is not None else None
    if len(imu) < 2:
        lost = ", ".join(f"{k}: {v}" for k, v in skipped.items() if v)
        raise LogFormatError(f"{label}: {len(imu)} IMU samples in {imu.source}{f' ({lost})' if lost else ''}; "
                             "at least 2 are needed")
    return imu, mag, ref, rows


@dataclass
class FlightLog:
    """What a flight-controller reader found, before it becomes an ImuLog (:func:`assemble`)."""

    fmt: str
    source: str
    imu: Stream  # values (n, 6): gyro rad/s, then specific force m/s², body FRD
    mag: Stream | None = None  # values (n, 3) µT, body FRD
    reference: Stream | None = None  # values (n, 4) q_nb body FRD → NED, w x y z
    declination_deg: float | None = None
    t0_utc_ns: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def assemble(fl: FlightLog, *, rows: int, skipped: Counter, counts: Counter) -> ImuLog:
    """The ImuLog of a flight log: t = (t_us − t0) · 1e-6 s, t0 the first sample of any stream
    (its source-clock time, s since boot, in meta.extra["t_first_s"]); a declination in
    meta.extra["world"]; the reference as an AttitudeTrack in NED."""
    from ..world import World

    streams = [s for s in (fl.imu, fl.mag, fl.reference) if s is not None and len(s)]
    t0 = int(min(int(s.t_us[0]) for s in streams))

    def secs(t: np.ndarray) -> np.ndarray:
        return (t - t0).astype(np.float64) * US

    v = fl.imu.values
    gyro, accel = v if isinstance(v, tuple) else (v[:, :3], v[:, 3:6])
    imu = ImuSamples(secs(fl.imu.t_us), gyro, accel)
    mag = MagSamples(secs(fl.mag.t_us), fl.mag.values) if fl.mag is not None and len(fl.mag) else None
    reference = None
    if fl.reference is not None and len(fl.reference):
        reference = AttitudeTrack(secs(fl.reference.t_us), fl.reference.values, source="reference", world="ned")
    extra = dict(fl.extra)
    extra["t_first_s"] = t0 * US
    extra["time"] = "µs since boot (the log's clock); t = 0 at its first sample of the streams read"
    extra["imu_source"] = fl.imu.source
    extra["mag_source"] = fl.mag.source if mag is not None else None
    extra["reference_source"] = fl.reference.source if reference is not None else None
    if reference is not None:
        extra["reference_frame"] = "body FRD → NED, Hamilton, scalar first (the autopilot's own estimate)"
    if fl.declination_deg is not None:
        extra["world"] = World(declination_deg=float(fl.declination_deg))
    t0_utc = None if fl.t0_utc_ns is None else int(fl.t0_utc_ns)
    meta = LogMeta(source=fl.source, format=fl.fmt, t0_utc_ns=t0_utc, body_frame="FRD", world_frame="NED",
                   extra=extra)
    report = ReadReport(rows=int(rows), skipped={k: int(v) for k, v in skipped.items() if v},
                        counts={k: int(v) for k, v in counts.items() if v})
    return ImuLog(imu=imu, mag=mag, reference=reference, meta=meta, report=report)


#: The board rotations of ArduPilot's AHRS_ORIENTATION (AP_Math rotations.h) and PX4's
#: SENS_BOARD_ROT, one numbering (MAVLink's MAV_SENSOR_ORIENTATION): value → name.
ROTATIONS: dict[int, str] = dict(enumerate((
    "NONE", "YAW_45", "YAW_90", "YAW_135", "YAW_180", "YAW_225", "YAW_270", "YAW_315", "ROLL_180", "ROLL_180_YAW_45",
    "ROLL_180_YAW_90", "ROLL_180_YAW_135", "PITCH_180", "ROLL_180_YAW_225", "ROLL_180_YAW_270", "ROLL_180_YAW_315",
    "ROLL_90", "ROLL_90_YAW_45", "ROLL_90_YAW_90", "ROLL_90_YAW_135", "ROLL_270", "ROLL_270_YAW_45",
    "ROLL_270_YAW_90", "ROLL_270_YAW_135", "PITCH_90", "PITCH_270", "PITCH_180_YAW_90", "PITCH_180_YAW_270",
    "ROLL_90_PITCH_90", "ROLL_180_PITCH_90", "ROLL_270_PITCH_90", "ROLL_90_PITCH_180", "ROLL_270_PITCH_180",
    "ROLL_90_PITCH_270", "ROLL_180_PITCH_270", "ROLL_270_PITCH_270", "ROLL_90_PITCH_180_YAW_90", "ROLL_90_YAW_270",
    "ROLL_90_PITCH_68_YAW_293", "PITCH_315", "ROLL_90_PITCH_315")))
ROTATIONS[100] = "CUSTOM"


def board_rotation(parameter: str, params: dict[str, Any]) -> dict[str, Any] | None:
    """The board rotation a flight log's parameter records (AHRS_ORIENTATION, SENS_BOARD_ROT):
    its value and name; the autopilot applies it before logging the IMU and magnetometer, so
    attlog rotates nothing again. None when the log does not have the parameter."""
    if parameter not in params:
        return None
    value = params[parameter]
    try:
        code = int(value)
    except (TypeError, ValueError, OverflowError):
        code = -1
    name = ROTATIONS.get(code, "unknown") if code == value else "unknown"
    return {"parameter": parameter, "value": value, "name": name, "applied_by_autopilot": True}


def rate_hz(t_us: np.ndarray) -> float | None:
    """Median sample rate of µs time stamps, None for fewer than two."""
    if t_us.shape[0] < 2:
        return None
    d = np.diff(np.sort(t_us.astype(np.int64)))
    d = d[d > 0]
    return float(1e6 / np.median(d)) if d.size else None
