"""The output table of `attlog run`: stable column names, units and meanings (docs/output.md)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .conventions import Q_ENU_NED
from .errors import ConfigError
from .geometry.euler import quat_to_euler
from .geometry.quaternion import quat_conj, quat_multiply, quat_normalize, quat_positive, quat_slerp
from .types import FLAG_BAD_DT, FLAG_GATED, FLAG_MAG_USED, FLAG_SKIPPED, AttitudeTrack, EkfResult

#: (name, unit, meaning) of every column, in output order.
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("t", "s", "time since the log's first sample (IMU time base)"),
    ("q_w", "", "EKF attitude quaternion, scalar part (body→world, Hamilton, w ≥ 0)"),
    ("q_x", "", "EKF attitude quaternion, x"),
    ("q_y", "", "EKF attitude quaternion, y"),
    ("q_z", "", "EKF attitude quaternion, z"),
    ("roll_deg", "°", "EKF roll φ (ZYX)"),
    ("pitch_deg", "°", "EKF pitch θ (ZYX)"),
    ("yaw_deg", "°", "EKF yaw ψ (ZYX), in (−180, 180]"),
    ("bias_x_dps", "°/s", "gyro bias estimate, x"),
    ("bias_y_dps", "°/s", "gyro bias estimate, y"),
    ("bias_z_dps", "°/s", "gyro bias estimate, z"),
    ("scale_x", "", "gyro scale-factor estimate, x (1 = nominal)"),
    ("scale_y", "", "gyro scale-factor estimate, y"),
    ("scale_z", "", "gyro scale-factor estimate, z"),
    ("sigma_att_x_deg", "°", "1σ attitude error about body x"),
    ("sigma_att_y_deg", "°", "1σ attitude error about body y"),
    ("sigma_att_z_deg", "°", "1σ attitude error about body z"),
    ("sigma_bias_x_dps", "°/s", "1σ of bias_x_dps"),
    ("sigma_bias_y_dps", "°/s", "1σ of bias_y_dps"),
    ("sigma_bias_z_dps", "°/s", "1σ of bias_z_dps"),
    ("sigma_scale_x", "", "1σ of scale_x"),
    ("sigma_scale_y", "", "1σ of scale_y"),
    ("sigma_scale_z", "", "1σ of scale_z"),
    ("mag_used", "0/1", "an accel+mag quaternion corrected the state at this sample"),
    ("gated", "0/1", "a magnetometer sample arrived but the accelerometer gate rejected it"),
    ("skipped", "0/1", "sample not used (non-finite values, bad time step or gap): state held"),
    ("flags", "bits", "1 mag used, 2 gated, 4 non-finite sample, 8 bad time step/gap, 16 invalid accel+mag, "
                      "32 tilt innovation rejected, 64 heading innovation rejected, 128 field disturbed, "
                      "256 re-acquired, 512 gyro saturated, 1024 new reference field learnt"),
    ("gyro_roll_deg", "°", "gyro-only integration roll"),
    ("gyro_pitch_deg", "°", "gyro-only integration pitch"),
    ("gyro_yaw_deg", "°", "gyro-only integration yaw"),
    ("am_roll_deg", "°", "accel+mag attitude roll (rows with a magnetometer sample, else empty)"),
    ("am_pitch_deg", "°", "accel+mag attitude pitch"),
    ("am_yaw_deg", "°", "accel+mag attitude yaw"),
    ("gyro_q_w", "", "gyro-only quaternion, w"),
    ("gyro_q_x", "", "gyro-only quaternion, x"),
    ("gyro_q_y", "", "gyro-only quaternion, y"),
    ("gyro_q_z", "", "gyro-only quaternion, z"),
    ("am_q_w", "", "accel+mag quaternion, w (rows with a magnetometer sample, else empty)"),
    ("am_q_x", "", "accel+mag quaternion, x"),
    ("am_q_y", "", "accel+mag quaternion, y"),
    ("am_q_z", "", "accel+mag quaternion, z"),
)

COLUMN_NAMES: tuple[str, ...] = tuple(c[0] for c in COLUMNS)

#: The columns written after COLUMNS when the log carries a reference attitude (a PX4 log's
#: vehicle_attitude, a CSV log's qw..qz) and the attitude is absolute (init ned).
REFERENCE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("ref_q_w", "", "the log's reference attitude at this sample (slerp between its samples; empty outside them "
                    "or across a gap), body→world like q, w"),
    ("ref_q_x", "", "reference quaternion, x"),
    ("ref_q_y", "", "reference quaternion, y"),
    ("ref_q_z", "", "reference quaternion, z"),
    ("ref_roll_deg", "°", "reference roll φ (ZYX)"),
    ("ref_pitch_deg", "°", "reference pitch θ (ZYX)"),
    ("ref_yaw_deg", "°", "reference yaw ψ (ZYX), in (−180, 180]"),
)
REFERENCE_COLUMN_NAMES: tuple[str, ...] = tuple(c[0] for c in REFERENCE_COLUMNS)
#: A reference is not interpolated across a gap between its samples longer than this (s), nor
#: longer than this many of its median steps, whichever is longer.
REFERENCE_MAX_GAP_S = 0.25
REFERENCE_MAX_GAP_STEPS = 5.0


#: Decimal places of each column's CSV text, by unit (Parquet keeps every bit): time to the µs,
#: angles and rates to 1e-6 (° or °/s), quaternions, scale factors and their σ to 1e-9 (a
#: quaternion step of 1e-9 is 1e-7°).
DECIMALS_BY_UNIT = {"s": 6, "°": 6, "°/s": 6, "": 9}
CSV_DECIMALS: dict[str, int] = {name: DECIMALS_BY_UNIT[unit] for name, unit, _ in COLUMNS + REFERENCE_COLUMNS
                                if unit in DECIMALS_BY_UNIT}


def _xyz(prefix: str, suffix: str, a: np.ndarray) -> dict[str, np.ndarray]:
    return {f"{prefix}_{ax}{suffix}": a[:, i] for i, ax in enumerate("xyz")}


def _euler(prefix: str, q: np.ndarray, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Euler angle columns of q; with rows, only those rows hold values (the others NaN, as the
    conversion of their NaN quaternions would give), computed on them alone."""
    if rows is None:
        e = np.degrees(quat_to_euler(q))
    else:
        e = np.full((q.shape[0], 3), np.nan)
        e[rows] = np.degrees(quat_to_euler(q[rows]))
    return {f"{prefix}roll_deg": e[:, 0], f"{prefix}pitch_deg": e[:, 1], f"{prefix}yaw_deg": e[:, 2]}


def _quat(prefix: str, q: np.ndarray) -> dict[str, np.ndarray]:
    return {f"{prefix}q_{c}": q[:, i] for i, c in enumerate("wxyz")}


def result_columns(result: EkfResult, gyro: AttitudeTrack, accel_mag: AttitudeTrack | None,
                   accel_mag_rows: np.ndarray | None, world: str = "ned") -> dict[str, np.ndarray]:
    """The output table as ordered columns (COLUMNS): the EKF result plus Fig. 5's other two
    sources; the accel+mag attitude sits on the IMU rows its magnetometer samples attach to.
    world "enu" rotates every quaternion (and so the Euler angles) to body→ENU: q_enu = q_enu,ned ⊗ q."""
    n = len(result)
    am = np.full((n, 4), np.nan)
    am_rows = np.zeros(0, dtype=np.int64)
    if accel_mag is not None and accel_mag_rows is not None:
        am[accel_mag_rows] = accel_mag.q_nb
        am_rows = np.unique(accel_mag_rows)
    q_ekf, q_gyro = result.q_nb, gyro.q_nb
    if world == "enu":
        q_ekf, q_gyro, am = (quat_positive(quat_multiply(Q_ENU_NED, q)) for q in (q_ekf, q_gyro, am))
    elif world != "ned":
        raise ValueError(f"world must be ned or enu, got {world!r}")
    flags = result.flags
    cols: dict[str, np.ndarray] = {"t": result.t}
    cols |= _quat("", q_ekf)
    cols |= _euler("", q_ekf)
    cols |= _xyz("bias", "_dps", np.degrees(result.bias_b))
    cols |= _xyz("scale", "", result.scale_b)
    cols |= _xyz("sigma_att", "_deg", np.degrees(result.sigma_att))
    cols |= _xyz("sigma_bias", "_dps", np.degrees(result.sigma_bias))
    cols |= _xyz("sigma_scale", "", result.sigma_scale)
    cols["mag_used"] = ((flags & FLAG_MAG_USED) > 0).astype(np.int8)
    cols["gated"] = ((flags & FLAG_GATED) > 0).astype(np.int8)
    cols["skipped"] = ((flags & (FLAG_SKIPPED | FLAG_BAD_DT)) > 0).astype(np.int8)
    cols["flags"] = flags.astype(np.int16)
    cols |= _euler("gyro_", q_gyro)
    cols |= _euler("am_", am, am_rows)
    cols |= _quat("gyro_", q_gyro)
    cols |= _quat("am_", am)
    return cols


def reference_columns(t: np.ndarray, reference: AttitudeTrack, world: str = "ned") -> dict[str, np.ndarray]:
    """REFERENCE_COLUMNS on the times t: the reference slerped between its samples (NaN outside
    them and across a gap: REFERENCE_MAX_GAP_S), turned into `world` (the output's) from its
    own, w ≥ 0."""
    t = np.asarray(t, dtype=np.float64)
    q = np.full((t.shape[0], 4), np.nan)
    rt, rq = reference.t, reference.q_nb
    if rt.shape[0] >= 2 and t.shape[0]:
        q = quat_slerp(t, rt, rq)
        i = np.clip(np.searchsorted(rt, t, side="right") - 1, 0, rt.shape[0] - 2)
        step = float(np.median(np.diff(rt)))
        gap = (rt[i + 1] - rt[i]) > max(REFERENCE_MAX_GAP_S, REFERENCE_MAX_GAP_STEPS * step)
        q[gap] = np.nan
    elif rt.shape[0] == 1:
        q[t == rt[0]] = rq[0]
    if reference.world != world:
        if world not in ("ned", "enu"):
            raise ValueError(f"world must be ned or enu, got {world!r}")
        turn = Q_ENU_NED if world == "enu" else quat_conj(Q_ENU_NED)
        q = quat_multiply(turn, q)
    ok = np.all(np.isfinite(q), axis=1)
    q[ok] = quat_positive(quat_normalize(q[ok]))
    return _quat("ref_", q) | _euler("ref_", q, np.flatnonzero(ok))


def select_columns(names: str | Sequence[str]) -> tuple[str, ...]:
    """A column selection for `attlog run --columns`: a comma list ("t,q_w,q_x") or a sequence of
    names from COLUMN_NAMES (or REFERENCE_COLUMN_NAMES, for a log with a reference attitude), in
    the order given. Raises ValueError (naming the valid columns) for an unknown, repeated or
    empty selection."""
    items = names.split(",") if isinstance(names, str) else list(names)
    chosen = tuple(str(n).strip() for n in items if str(n).strip())
    if not chosen:
        raise ConfigError("no column named; valid: " + ",".join(COLUMN_NAMES))
    unknown = [n for n in chosen if n not in COLUMN_NAMES and n not in REFERENCE_COLUMN_NAMES]
    if unknown:
        raise ConfigError(f"unknown column{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; "
                          "valid: " + ",".join(COLUMN_NAMES) + "; for a log with a reference attitude also "
                          + ",".join(REFERENCE_COLUMN_NAMES))
    repeated = sorted({n for n in chosen if chosen.count(n) > 1})
    if repeated:
        raise ConfigError(f"column{'s' if len(repeated) > 1 else ''} {', '.join(repeated)} named twice")
    return chosen
