"""`attlog compare`: time-align two attitude logs and report their error (BROAD's metric).

Both tracks are brought into NED; the error quaternion q_err = q_est ⊗ q_ref* (world frame) is
split into total 2·acos|w|, heading 2·atan|z/w| and inclination 2·acos√(w² + z²) (attlog.metrics).

World frames: a north is only north for a declination. Truth files record their world's
(attlog.world), attlog outputs the one the filter used; when both tracks record one and they
differ, the estimate is turned about the vertical by the difference before scoring
(declination_correction; docs/output.md, "attlog compare").
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .conventions import Q_ENU_NED
from .errors import InputError
from .geometry.quaternion import quat_conj, quat_multiply, quat_normalize, quat_slerp
from .io.tables.reader import read_attitude_table
from .io.readers import read_log
from .metrics import attitude_errors_deg
from .toml_file import shown
from .types import AttitudeTrack
from .world import table_declination, world_of

_Q_NED_ENU = quat_conj(Q_ENU_NED)


@dataclass(frozen=True)
class ErrorStats:
    rmse: float
    median: float
    max: float

    @classmethod
    def of(cls, e: np.ndarray) -> "ErrorStats":
        e = e[np.isfinite(e)]
        if e.size == 0:
            return cls(float("nan"), float("nan"), float("nan"))
        return cls(float(np.sqrt(np.mean(e**2))), float(np.median(e)), float(np.max(e)))


@dataclass(frozen=True)
class Comparison:
    """Errors of `est` against `ref` on est's time base (degrees), and how the two were aligned."""

    t: np.ndarray
    total_deg: np.ndarray
    heading_deg: np.ndarray
    inclination_deg: np.ndarray
    scored: np.ndarray  # rows that count (both present, inside the mask)
    time_offset_s: float
    heading_offset_deg: float
    stats: dict[str, ErrorStats] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "rows_scored": int(np.count_nonzero(self.scored)),
            "time_offset_s": self.time_offset_s,
            "heading_offset_deg": self.heading_offset_deg,
            **{k: vars(v) for k, v in self.stats.items()},
        }


def to_ned(track: AttitudeTrack) -> AttitudeTrack:
    """The same attitudes with NED as the world frame (q_ned,b = q_ned,enu ⊗ q_enu,b)."""
    if track.world == "ned":
        return track
    return AttitudeTrack(track.t, quat_multiply(_Q_NED_ENU, track.q_nb), track.source, "ned")


def load_attitude(path: str, world: str | None = None) -> AttitudeTrack:
    """An attitude track from an attlog output table (q_w..q_z, world from its metadata), a
    simulator truth file, or a sensor log with qw..qz reference columns. `world` overrides."""
    return load_attitude_declination(path, world)[0]


def load_attitude_declination(path: str, world: str | None = None) -> tuple[AttitudeTrack, float | None]:
    """load_attitude's track and the declination (°) its north refers to, None when the file
    does not record one (attlog.world.table_declination; a sensor log's world metadata)."""

    cols, meta = read_attitude_table(path)
    if all(c in cols for c in ("t", *_Q_COLUMNS)):
        wf = meta.get("world_frame", "NED").strip().lower()
        if world is None:
            if wf not in ("ned", "enu"):
                raise InputError(f"attitude relative to a start frame ({wf}); "
                                 "compare needs --world-est / --world-ref ned|enu for it", file=path)
            world = wf
        try:
            declination = table_declination(meta)
        except ValueError as exc:
            raise InputError(str(exc), file=path) from None
        return _table_track(path, cols, world), declination
    log = read_log(path, "csv")  # the reference's world told by gravity (io.reference_frame)
    if log.reference is None:
        raise InputError("no attitude columns (q_w..q_z or qw..qz) found", file=path)
    ref = log.reference
    w = world_of(log.meta)
    return AttitudeTrack(ref.t, ref.q_nb, "reference", world or ref.world), (w.declination_deg if w else None)


_Q_COLUMNS = ("q_w", "q_x", "q_y", "q_z")
_REF_COLUMNS = ("ref_q_w", "ref_q_x", "ref_q_y", "ref_q_z")


def load_table_reference(path: str, world: str | None = None) -> tuple[AttitudeTrack, float | None]:
    """The reference an attlog output table carries in its ref_q_w..ref_q_z columns (the log's
    own reference attitude, e.g. a PX4 log's vehicle_attitude: attlog.schema.REFERENCE_COLUMNS),
    in the table's world, and the declination its north refers to (`ref_declination_deg`, None
    when the log recorded none). InputError when the table has no such columns."""
    cols, meta = read_attitude_table(path)
    if not all(c in cols for c in ("t", *_REF_COLUMNS)):
        raise InputError("no reference columns (ref_q_w..ref_q_z): the log had no reference attitude; "
                         "give the reference file as REF", file=path)
    if world is None:
        world = meta.get("world_frame", "NED").strip().lower()
        if world not in ("ned", "enu"):
            raise InputError(f"attitude relative to a start frame ({world}); compare needs --world-ref ned|enu",
                             file=path)
    ref = {"t": cols["t"], **{q: cols[r] for q, r in zip(_Q_COLUMNS, _REF_COLUMNS)}}
    try:
        d = float(meta["ref_declination_deg"]) if "ref_declination_deg" in meta else None
    except ValueError:
        raise InputError(f"metadata ref_declination_deg: not a number ({shown(meta['ref_declination_deg'])})",
                         file=path) from None
    track = _table_track(path, ref, world)
    return AttitudeTrack(track.t, track.q_nb, "reference", world), d


def _table_track(path: str, cols: dict[str, np.ndarray], world: str) -> AttitudeTrack:
    """The attitudes of a table's t, q_w..q_z columns: rows with a NaN (no attitude) or an
    all-zero quaternion are left out; InputError, one line naming the file, for a cell that
    is not a number, times that go back, or fewer than two attitudes."""
    t = _numbers(path, cols, "t")
    q = np.column_stack([_numbers(path, cols, c) for c in _Q_COLUMNS])
    ok = np.all(np.isfinite(q), axis=1) & np.isfinite(t) & np.any(q != 0, axis=1)
    t, q = t[ok], q[ok]
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        raise InputError(f"times must increase: t = {t[back[0] + 1]:g} after {t[back[0]]:g} "
                         f"({back.size} time(s) not later than the one before)", file=path)
    if t.size < 2:
        raise InputError("fewer than two attitudes (rows with numbers in t and q_w..q_z)", file=path)
    return AttitudeTrack(t, quat_normalize(q), "estimate", world)


def _numbers(path: str, cols: dict[str, np.ndarray], name: str) -> np.ndarray:
    """Column `name` as float64 (empty cells NaN); InputError naming the file, the column
    and its first cell that is not a number."""
    a = cols[name]
    if a.dtype.kind in "fiu":
        return a.astype(np.float64)
    import pandas as pd  # only for a column of text: compare does not load pandas otherwise

    text = pd.Series(a, dtype=object).map(lambda v: "" if v is None else str(v).strip())
    values = pd.to_numeric(text.where(text != "", None), errors="coerce")
    bad = (values.isna() & (text != "") & ~text.str.lower().isin(["nan", "+nan", "-nan"])).to_numpy()
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{int(bad.sum())} cell(s) not a number (the first in data row {i + 1}: "
                         f"{shown(text.iloc[i])})", file=path, column=name)
    return values.to_numpy(dtype=np.float64)


def declination_correction(est_deg: float | None, ref_deg: float | None) -> float:
    """The turn (°, about NED down) that brings an estimate made with declination est_deg into
    the world of a reference with declination ref_deg: ref − est wrapped to (−180, 180]; 0 when
    either is unknown."""
    if est_deg is None or ref_deg is None:
        return 0.0
    d = (float(ref_deg) - float(est_deg)) % 360.0
    return d - 360.0 if d > 180.0 else d


def turn_world(track: AttitudeTrack, yaw_deg: float) -> AttitudeTrack:
    """The track in a world frame turned by yaw_deg about its down axis (yaw + yaw_deg)."""
    ned = to_ned(track)
    return AttitudeTrack(ned.t, quat_multiply(yaw_quaternion(np.radians(yaw_deg)), ned.q_nb), ned.source, "ned")


def declination_note(est_deg: float | None, ref_deg: float | None, corrected: bool) -> str | None:
    """One line on how the two declinations were reconciled, or None when they agree or one is unknown."""
    turn = declination_correction(est_deg, ref_deg)
    if abs(turn) < 1e-9:
        return None
    what = (f"EST turned by {turn:+.2f}° about the vertical into REF's world before scoring "
            "(--no-declination-correction scores it as it is)" if corrected else
            f"scored as it is: the heading error includes the {turn:+.2f}° between the two")
    return f"world: EST was made with declination {est_deg:+.2f}°, REF's world has {ref_deg:+.2f}°; {what}"


def yaw_quaternion(angle_rad: float) -> np.ndarray:
    return np.array([np.cos(angle_rad / 2), 0.0, 0.0, np.sin(angle_rad / 2)])


def _heading_offset(q_est: np.ndarray, q_ref: np.ndarray) -> float:
    """Constant world yaw δ minimising the heading error of Rz(δ)·q_ref against q_est
    (circular mean of the per-sample heading differences)."""
    e = quat_multiply(q_est, quat_conj(q_ref))
    ok = np.all(np.isfinite(e), axis=1)
    if not np.any(ok):
        return 0.0
    e = e[ok] * np.sign(e[ok, :1] + (e[ok, :1] == 0))
    ang = 2.0 * np.arctan2(e[:, 3], e[:, 0])
    return float(np.arctan2(np.mean(np.sin(ang)), np.mean(np.cos(ang))))


def compare_tracks(est: AttitudeTrack, ref: AttitudeTrack, *, align_heading: bool = False,
                   max_time_offset_s: float = 0.0, time_offset_s: float = 0.0,
                   mask: np.ndarray | None = None) -> Comparison:
    """Errors of est against ref (ref interpolated onto est's times by slerp, shifted by a time
    offset: given, or searched within ±max_time_offset_s to minimise the total RMSE), optionally
    after removing a constant heading offset. mask (on est's rows) selects the rows scored."""
    est = to_ned(est)
    ref = to_ned(ref)
    if len(ref) < 2:
        raise InputError("the reference has fewer than two attitudes")

    def errors(offset: float, heading: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q_ref = quat_slerp(est.t + offset, ref.t, ref.q_nb)
        if heading:
            q_ref = quat_multiply(yaw_quaternion(heading), q_ref)
        return attitude_errors_deg(est.q_nb, q_ref)

    def score(total: np.ndarray) -> float:
        sel = np.isfinite(total) & (mask if mask is not None else True)
        return float(np.sqrt(np.mean(total[sel] ** 2))) if np.any(sel) else np.inf

    offset = time_offset_s
    if max_time_offset_s > 0:
        dt = float(np.median(np.diff(est.t))) if len(est) > 1 else 0.01
        coarse = np.arange(-max_time_offset_s, max_time_offset_s + dt / 2, max(dt, max_time_offset_s / 200))
        best = min(coarse, key=lambda o: score(errors(o, 0.0)[0]))
        fine = np.linspace(best - (coarse[1] - coarse[0]), best + (coarse[1] - coarse[0]), 41) if coarse.size > 1 else [best]
        offset = float(min(fine, key=lambda o: score(errors(o, 0.0)[0])))
    heading = 0.0
    if align_heading:
        heading = _heading_offset(est.q_nb, quat_slerp(est.t + offset, ref.t, ref.q_nb))
    total, head, incl = errors(offset, heading)
    scored = np.isfinite(total) & (mask if mask is not None else True)
    stats = {name: ErrorStats.of(np.where(scored, e, np.nan))
             for name, e in (("total", total), ("heading", head), ("inclination", incl))}
    return Comparison(est.t, total, head, incl, scored, offset, float(np.degrees(heading)), stats)
