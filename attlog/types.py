"""Data passed between the stages of the pipeline: frozen dataclasses of numpy arrays.

Every sensor stream keeps its own time base (float64 seconds since the log's first sample);
units are SI (rad/s, m/s² specific force) except the magnetic field, in µT. Arrays are
validated at construction: shape, dtype (converted to contiguous float64) and strictly
increasing time are checked; non-finite *values* are allowed (the filter counts and skips
them) but non-finite or non-increasing *times* are rejected by the readers before this point.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def _as_f64(name: str, a: Any, ncols: int | None) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    if ncols is None:
        if arr.ndim != 1:
            raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    elif arr.ndim != 2 or arr.shape[1] != ncols:
        raise ValueError(f"{name} must have shape (n, {ncols}), got {arr.shape}")
    return arr


def _check_time(name: str, t: np.ndarray, n: int) -> None:
    if t.shape[0] != n:
        raise ValueError(f"{name}: {t.shape[0]} times for {n} samples")
    if n and not np.all(np.isfinite(t)):
        raise ValueError(f"{name}: times must be finite")
    if n > 1 and not np.all(np.diff(t) > 0):
        raise ValueError(f"{name}: times must be strictly increasing")


@dataclass(frozen=True)
class ImuSamples:
    """Gyro and accelerometer samples on the IMU's time base.

    t (n,) s; omega_b (n, 3) rad/s body rates as measured; f_b (n, 3) m/s² specific force
    (a level board at rest reads [0, 0, -g]). Gyro sample k is the rate over (t[k-1], t[k]].
    """

    t: np.ndarray
    omega_b: np.ndarray
    f_b: np.ndarray

    def __post_init__(self) -> None:
        t = _as_f64("t", self.t, None)
        w = _as_f64("omega_b", self.omega_b, 3)
        f = _as_f64("f_b", self.f_b, 3)
        if w.shape[0] != f.shape[0]:
            raise ValueError("omega_b and f_b must have the same number of samples")
        _check_time("ImuSamples.t", t, w.shape[0])
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "omega_b", w)
        object.__setattr__(self, "f_b", f)

    def __len__(self) -> int:
        return self.t.shape[0]


@dataclass(frozen=True)
class MagSamples:
    """Magnetometer samples on their own time base: t (n,) s, m_b (n, 3) µT (or any unit)."""

    t: np.ndarray
    m_b: np.ndarray

    def __post_init__(self) -> None:
        t = _as_f64("t", self.t, None)
        m = _as_f64("m_b", self.m_b, 3)
        _check_time("MagSamples.t", t, m.shape[0])
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "m_b", m)

    def __len__(self) -> int:
        return self.t.shape[0]


@dataclass(frozen=True)
class AttitudeTrack:
    """An attitude history: t (n,) s and q_nb (n, 4) body→world, Hamilton, scalar first.

    `source` names where it came from ("ekf", "gyro", "accel+mag", "reference", ...);
    `world` is "ned" or "enu". Rows may be NaN where the source had no valid attitude.
    """

    t: np.ndarray
    q_nb: np.ndarray
    source: str
    world: str = "ned"

    def __post_init__(self) -> None:
        t = _as_f64("t", self.t, None)
        q = _as_f64("q_nb", self.q_nb, 4)
        if t.shape[0] != q.shape[0]:
            raise ValueError("AttitudeTrack: t and q_nb lengths differ")
        if self.world not in ("ned", "enu"):
            raise ValueError(f"AttitudeTrack.world must be 'ned' or 'enu', got {self.world!r}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q_nb", q)

    def __len__(self) -> int:
        return self.t.shape[0]


@dataclass(frozen=True)
class ReadReport:
    """What a reader kept and what it skipped, with counts per reason.

    rows: records (lines, frames, messages) seen; skipped: reason → count of records dropped
    (or bytes, for reasons that say so, e.g. "bytes skipped"); counts: other tallies a reader
    reports (frames per type, clock wraps, ...) that are not losses."""

    rows: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def total_skipped(self) -> int:
        return int(sum(self.skipped.values()))

    def summary_line(self) -> str:
        """One human-readable line, e.g. 'skipped 3 rows (non-numeric: 2, time not increasing: 1)'."""
        if not self.rows and not self.total_skipped:
            return "the file has no data rows"
        parts = ", ".join(f"{k}: {v}" for k, v in self.skipped.items() if v)
        of = f" of {self.rows}" if self.rows else ""
        return f"skipped {self.total_skipped}{of} rows ({parts})"


@dataclass(frozen=True)
class LogMeta:
    """Where a log came from: path, format, absolute start time (UTC ns) if known, frames."""

    source: str = ""
    format: str = ""
    t0_utc_ns: int | None = None
    body_frame: str = "FRD"
    world_frame: str = "NED"
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ImuLog:
    """Everything a reader produces: IMU and magnetometer streams (each on its own time base),
    an optional reference attitude (kept for comparison, never used by the filter), metadata
    and the read report."""

    imu: ImuSamples
    mag: MagSamples | None = None
    reference: AttitudeTrack | None = None
    meta: LogMeta = field(default_factory=LogMeta)
    report: ReadReport = field(default_factory=ReadReport)

    def __post_init__(self) -> None:
        if len(self.imu) < 2:
            raise ValueError("an ImuLog needs at least two IMU samples")


#: Bits of EkfResult.flags, per IMU sample.
FLAG_MAG_USED = 1  # an accel+mag quaternion corrected the state at this sample
FLAG_GATED = 2  # a magnetometer sample arrived but the accelerometer gate rejected it
FLAG_SKIPPED = 4  # the IMU sample was not finite: the state was held
FLAG_BAD_DT = 8  # the time step was zero, negative or a gap: no propagation
FLAG_INVALID_MEAS = 16  # a magnetometer sample arrived but no valid accel+mag quaternion
FLAG_TILT_REJECTED = 32  # the tilt innovation exceeded its gate: accelerometer not used
FLAG_HEADING_REJECTED = 64  # the heading innovation exceeded its gate: magnetometer not used
FLAG_MAG_DISTURBED = 128  # the field norm or dip departed from the reference: magnetometer not used
FLAG_REACQUIRED = 256  # a rejected measurement was trusted again (at rest, or after rejection for too long)
FLAG_SATURATED = 512  # a gyro axis read its saturation level: attitude uncertainty widened
FLAG_NEW_FIELD = 1024  # a changed field, steady and fixed in the world, became the reference


@dataclass(frozen=True)
class EkfResult:
    """Output of the 10-state EKF, one row per IMU sample.

    q_nb (n, 4) unit, w ≥ 0; bias_b (n, 3) rad/s; scale_b (n, 3); sigma_att (n, 3) rad (1σ of
    the attitude error about the body axes); sigma_bias (n, 3) rad/s; sigma_scale (n, 3);
    flags (n,) uint16 of FLAG_* bits; P_final (10, 10) covariance at the last sample.
    """

    t: np.ndarray
    q_nb: np.ndarray
    bias_b: np.ndarray
    scale_b: np.ndarray
    sigma_att: np.ndarray
    sigma_bias: np.ndarray
    sigma_scale: np.ndarray
    flags: np.ndarray
    x_final: np.ndarray
    P_final: np.ndarray

    def __len__(self) -> int:
        return self.t.shape[0]


@dataclass(frozen=True)
class RawImuLog:
    """Sensor readings before calibration, in the units the device sent (ADC counts for the
    paper's board): the only way to SI is a sensor model (attlog.calibration.models).

    imu_t (n,) s, gyro (n, 3), accel (n, 3) raw; mag_t (m,) s, mag (m, 3) raw; events: marker
    frames as (t, code, text) tuples; meta and report as for ImuLog."""

    imu_t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    mag_t: np.ndarray
    mag: np.ndarray
    meta: LogMeta = field(default_factory=LogMeta)
    report: ReadReport = field(default_factory=ReadReport)
    events: tuple[tuple[float, int, str], ...] = ()

    def __post_init__(self) -> None:
        t = _as_f64("imu_t", self.imu_t, None)
        g = _as_f64("gyro", self.gyro, 3)
        a = _as_f64("accel", self.accel, 3)
        if g.shape[0] != a.shape[0]:
            raise ValueError("gyro and accel must have the same number of samples")
        _check_time("RawImuLog.imu_t", t, g.shape[0])
        mt = _as_f64("mag_t", self.mag_t, None)
        m = _as_f64("mag", self.mag, 3)
        _check_time("RawImuLog.mag_t", mt, m.shape[0])
        for name, arr in (("imu_t", t), ("gyro", g), ("accel", a), ("mag_t", mt), ("mag", m)):
            object.__setattr__(self, name, arr)


@dataclass(frozen=True)
class LogChunk:
    """Consecutive IMU samples of a log with the magnetometer samples that attach to them: those
    after the previous chunk's last IMU time up to this chunk's last one (the last chunk: all the
    remaining ones). A log filtered chunk by chunk gives the same result as in one pass
    (docs/ekf.md §Logs larger than memory); the look-ahead times let measurement thinning
    (measurements.update_instants) see past the chunk's end."""

    imu: ImuSamples
    mag: MagSamples | None = None
    offset: int = 0  # index of the first IMU sample in the log
    next_t_imu: float | None = None  # time of the log's next IMU sample (None: this is the last chunk)
    next_t_mag: float | None = None  # time of the next magnetometer sample that attaches to an IMU sample

    def mag_or_empty(self) -> MagSamples:
        return self.mag if self.mag is not None else MagSamples(np.zeros(0), np.zeros((0, 3)))


def log_chunks(imu: ImuSamples, mag: MagSamples | None, size: int) -> Iterator[LogChunk]:
    """A log in memory as LogChunks of `size` IMU samples (views, no copies)."""
    n = len(imu)
    size = max(1, int(size))
    t, tm = imu.t, (mag.t if mag is not None else np.zeros(0))
    for a in range(0, n, size):
        b = min(n, a + size)
        ma = 0 if a == 0 else int(np.searchsorted(tm, t[a - 1], side="right"))
        mb = tm.shape[0] if b == n else int(np.searchsorted(tm, t[b - 1], side="right"))
        part = MagSamples(tm[ma:mb], mag.m_b[ma:mb]) if mag is not None and mb > ma else None
        next_mag = float(tm[mb]) if mb < tm.shape[0] and tm[mb] <= t[-1] else None
        yield LogChunk(ImuSamples(t[a:b], imu.omega_b[a:b], imu.f_b[a:b]), part, a,
                       float(t[b]) if b < n else None, next_mag)
