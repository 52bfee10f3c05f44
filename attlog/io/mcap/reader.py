"""MCAP input: IMU and magnetometer channels (ROS 2 CDR, JSON, protobuf) → ImuLog (docs/mcap.md).

:func:`read_mcap_log` streams the file once (attlog.io.mcap.records.walk_mcap: record by record,
flat memory, CRCs validated, a damaged chunk dropped and counted instead of ending the read)
and decodes the messages of the IMU / magnetometer topics chunk by chunk
(attlog.io.mcap.decoders):

* ``sensor_msgs/msg/Imu`` and ``sensor_msgs/msg/MagneticField`` in ROS 2 CDR: a fixed-layout
  numpy batch decoder (:mod:`attlog.io.mcap.ros_cdr`, tested bit-identical to mcap_ros2), with
  mcap_ros2's generic decoder for anything it does not take;
* the same content as JSON (message encoding ``json``; fields in
  :data:`attlog.io.mcap.decoders.JSON_SCHEMAS`, shipped as ``attlog/data/imu_json_schema.json``);
* protobuf messages (via mcap_protobuf) whose type has ``angular_velocity`` and
  ``linear_acceleration`` (x, y, z) fields, or ``magnetic_field``; time from a foxglove-style
  ``timestamp`` (google.protobuf.Timestamp) or a ROS-style ``header.stamp``.

Conventions (docs/conventions.md): ROS data (REP 103 / REP 145) have an FLU body and an ENU
world; they are turned into attlog's FRD body and NED world here, once: body vectors (gyro,
specific force, field) by C_FRD_FLU = diag(1, −1, −1), the orientation by
q_nb = q_NED_ENU ⊗ q_ENU_FLU ⊗ q_FLU_FRD. ``frame="frd"`` reads data that already are FRD/NED.
ROS linear_acceleration is specific force (a board at rest, z up, reads +g on z): it becomes
[0, 0, −g] in FRD. MagneticField is in tesla and becomes µT.

Times: ``time="header"`` (default) uses header.stamp, ``time="log"`` the record's log_time; each
stream is sorted (out-of-order messages are counted), duplicate stamps dropped (counted), and
t = (stamp − t0) / 1e9 s with t0 the first stamp of either stream, kept in meta.t0_utc_ns.

Damage (docs/mcap.md, "What each kind of damage does"): a truncated or unindexed file is read up
to its last intact record; a chunk whose CRC or decompression fails is skipped; a chunk that
would expand beyond the limits (MAX_CHUNK_BYTES, MAX_CHUNK_RATIO) is refused before anything is
allocated; a message whose time is no valid time is dropped. All are counted in
``log.report.skipped`` ("truncated", "corrupt chunk", "chunk beyond the expansion limit",
"invalid time stamp") and described in ``log.meta.extra`` ("stopped_at" byte offset,
"stop_reason", "findings"); text from the file in these messages is escaped (attlog.io.text).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np

from ...conventions import C_FRD_FLU, Q_ENU_NED, Q_FRD_FLU
from ...errors import LogFormatError
from ...geometry.quaternion import quat_multiply
from ...types import AttitudeTrack, ImuLog, ImuSamples, LogMeta, MagSamples, ReadReport
from ..text import printable
from .decoders import _MESSAGE_LOSSES, _Columns, _make_decoder, _Sink, sink_counts
from .records import _PATH_CHARS, ATTLOG_METADATA, ChannelInfo, WalkResult, walk_mcap

_FLU_SIGN = np.diag(C_FRD_FLU).copy()  # C_FRD_FLU is diagonal: v_frd = v_flu * sign
_Q_NED_ENU = Q_ENU_NED * np.array([1.0, -1.0, -1.0, -1.0])
_Q_FLU_FRD = Q_FRD_FLU * np.array([1.0, -1.0, -1.0, -1.0])
_TESLA_TO_UT = 1e6
_NS = 1_000_000_000


def _topics_line(channels: dict[int, ChannelInfo]) -> str:
    if not channels:
        return "the file has no channels"
    return "topics found: " + "; ".join(c.describe() for c in sorted(channels.values(), key=lambda c: c.topic))


def _sorted_stream(cols: _Columns, label: str, topic: str, counts: Counter, skipped: Counter,
                   use_header: bool) -> tuple[np.ndarray, list[np.ndarray], np.ndarray | None]:
    """(t_ns sorted and unique; [(n, 3) contiguous value groups]; quat (n, 4) or None) of one
    stream, with counts of what was done. The batches are moved into preallocated arrays one by
    one and released, so the peak is about the output plus one batch."""
    n = sum(v.shape[0] for v in cols.vals)
    ngroups = 2 if cols.kind == "imu" else 1
    t = np.empty(n, np.int64)
    groups = [np.empty((n, 3)) for _ in range(ngroups)]
    quat = np.full((n, 4), np.nan) if cols.n_quat else None
    pos = 0
    cols.t_ns.reverse()
    cols.vals.reverse()
    cols.quat.reverse()
    while cols.vals:
        v, tt, q = cols.vals.pop(), cols.t_ns.pop(), cols.quat.pop()
        k = tt.shape[0]
        t[pos:pos + k] = tt
        for j, g in enumerate(groups):
            g[pos:pos + k] = v[:, 3 * j:3 * j + 3]
        if quat is not None and q is not None:
            quat[pos:pos + k] = q
        pos += k
    keep = None
    if use_header and n:
        zero = t == 0
        if zero.all() and n > 1:
            raise LogFormatError(
                f"{label}: header.stamp is zero in all {n} messages of {printable(topic)}; "
                "read with time='log' (--time log)"
            )
        if zero.any() and t.max() > 10**15:  # wall-clock stamps with a few left unset
            skipped["zero header stamp"] += int(np.count_nonzero(zero))
            keep = ~zero

    def take(idx: np.ndarray) -> None:
        nonlocal t, groups, quat
        t = t[idx]
        groups = [g[idx] for g in groups]
        quat = quat[idx] if quat is not None else None

    if keep is not None:
        take(keep)
    if t.size > 1:
        back = int(np.count_nonzero(np.diff(t) < 0))
        if back:
            counts[f"out-of-order messages sorted ({cols.kind})"] += back
            take(np.argsort(t, kind="stable"))
        dup = np.concatenate([[False], np.diff(t) == 0])
        if dup.any():
            skipped["duplicate time"] += int(np.count_nonzero(dup))
            take(~dup)
    return t, groups, quat


def _frame_convert(frame: str, vals: list[np.ndarray], quat: np.ndarray | None):
    """FLU/ENU → FRD/NED in place on the (n, 3) vector arrays; the quaternions (w x y z) too."""
    if frame == "frd":
        return vals, quat
    for v in vals:
        v *= _FLU_SIGN
    if quat is not None:
        # sign kept as in the file (q and −q are one attitude), so that a round trip is exact
        quat = quat_multiply(quat_multiply(_Q_NED_ENU, quat), _Q_FLU_FRD)
    return vals, quat


def _time_base(t0: int, att: dict[str, str]) -> tuple[int | None, float]:
    """(meta.t0_utc_ns, meta.extra["t_first_s"]) for a log whose first stamp is t0 ns.

    Plain MCAP: the stamps are taken as UTC (t0, t0 / 1e9). A file written by attlog's
    write_mcap_log records the original log's time base in its "attlog" metadata record
    (t0_utc_ns, possibly unknown, and t_first_s, the source-clock time of t = 0, exactly):
    restore it, so that CSV → MCAP → CSV keeps both."""
    try:
        tfs = float(att["t_first_s"])
        known = bool(att.get("t0_utc_ns"))
        base = int(att["t0_utc_ns"]) if known else int(round(Fraction(tfs) * _NS))
        if t0 != base:  # the streams do not start at t = 0 of the original log
            tfs = float(Fraction(tfs) + Fraction(t0 - base, _NS))
    except (KeyError, ValueError, OverflowError, TypeError):  # a damaged record: plain MCAP time base
        return t0, t0 / 1e9
    return (t0 if known else None), tfs


#: Imu topics that carry attlog's own estimate (a run's ROS 2 bag, io.mcap.ros2_result.TOPIC_IMU:
#: an orientation, no rates): never chosen as the IMU by themselves, only when named.
ESTIMATE_TOPICS = ("/attlog/imu",)


def _choose(res: WalkResult, role: str, topic: str | None, label: str) -> ChannelInfo | None:
    if topic is not None:
        found = [c for c in res.channels.values() if c.topic == topic]
        if not found:
            raise LogFormatError(f"{label}: no topic {printable(repr(topic))}; {_topics_line(res.channels)}")
        return found[0]
    cands = [c for c in res.channels.values() if c.role == role and c.topic not in ESTIMATE_TOPICS]
    with_msgs = [c for c in cands if c.messages]
    if len(with_msgs) > 1:
        names = ", ".join(sorted(printable(c.topic) for c in with_msgs))
        opt = "imu_topic (--imu-topic)" if role == "imu" else "mag_topic (--mag-topic)"
        raise LogFormatError(
            f"{label}: several {'IMU' if role == 'imu' else 'magnetometer'} channels ({names}): choose one with {opt}; "
            f"{_topics_line(res.channels)}"
        )
    if with_msgs:
        return with_msgs[0]
    return cands[0] if cands else None


@dataclass
class RosStreams:
    """The IMU, magnetometer and reference of ROS sensor_msgs columns, in attlog's frames and units."""

    imu: ImuSamples
    mag: MagSamples | None
    reference: AttitudeTrack | None
    t0_ns: int  # the stamp of t = 0


def ros_read_options(label: str, time: str, frame: str | None) -> tuple[bool, str]:
    """The ROS readers' options checked: (time stamps from header.stamp rather than the log
    time, the messages' body axes "flu" (ROS, the default) or "frd"); LogFormatError otherwise."""
    if time not in ("header", "log"):
        raise LogFormatError(f"{label}: time must be 'header' or 'log', got {time!r}")
    frame = "flu" if frame is None else str(frame).lower()
    if frame not in ("flu", "frd"):
        raise LogFormatError(f"{label}: frame must be 'flu' (ROS) or 'frd', got {frame!r}")
    return time == "header", frame


def ros_streams(imu_cols: _Columns, mag_cols: _Columns | None, label: str, imu_topic: str, mag_topic: str,
                counts: Counter, skipped: Counter, *, use_header: bool, frame: str, why: str = "") -> RosStreams:
    """Decoded sensor_msgs Imu (and MagneticField) columns → attlog's samples (the MCAP reader's and
    the ROS bag readers' common step): each stream sorted, duplicates dropped (counted), FLU/ENU
    turned into FRD/NED unless frame == "frd", tesla → µT, t = (stamp − t0) / 1e9 s with t0 the
    first stamp of either stream; the orientation, where the IMU messages carry one, as the
    reference. LogFormatError when fewer than two IMU samples are left."""
    t_imu, (omega, f), q_imu = _sorted_stream(imu_cols, label, imu_topic, counts, skipped, use_header)
    if t_imu.size < 2:
        lost = ", ".join(f"{k}: {v}" for k, v in skipped.items() if v)
        raise LogFormatError(f"{label}: {t_imu.size} IMU samples on {printable(imu_topic)}"
                             f"{f' ({lost})' if lost else ''}; at least 2 are needed{why}")
    t_mag = m_b = None
    if mag_cols is not None:
        t_mag, (m_b,), _ = _sorted_stream(mag_cols, label, mag_topic, counts, skipped, use_header)
        if t_mag.size == 0:
            t_mag = m_b = None

    for name, v in (("gyro", omega), ("accelerometer", f)):
        absent = int(np.count_nonzero(np.isnan(v).all(axis=1)))
        if absent:
            counts[f"IMU samples without {name} values (NaN)"] += absent

    t0 = int(t_imu[0]) if t_mag is None else int(min(t_imu[0], t_mag[0]))
    if m_b is not None:
        m_b *= _TESLA_TO_UT
    _, q_ref = _frame_convert(frame, [omega, f] + ([m_b] if m_b is not None else []), q_imu)

    def secs(t: np.ndarray) -> np.ndarray:
        return (t - t0).astype(np.float64) / 1e9

    imu = ImuSamples(secs(t_imu), omega, f)
    mag = MagSamples(secs(t_mag), m_b) if m_b is not None else None
    reference = None
    if q_ref is not None:
        valid = np.isfinite(q_ref).all(axis=1)
        if valid.any():
            reference = AttitudeTrack(secs(t_imu[valid]), q_ref[valid], source="reference", world="ned")
    return RosStreams(imu, mag, reference, t0)


def read_mcap_log(path: str, *, imu_topic: str | None = None, mag_topic: str | None = None,
                  time: str = "header", frame: str | None = None) -> ImuLog:
    """Read the IMU (and magnetometer, if any) channel of an MCAP file into an ImuLog.

    imu_topic / mag_topic: the topics to read; by default the one channel whose schema is an IMU
    (magnetometer) message (``mag_topic=""`` reads no magnetometer). time: "header" (header.stamp,
    default) or "log" (the record log_time). frame: "flu" (ROS REP 103: FLU body, ENU world; the
    default) or "frd" (already FRD body, NED world).

    Raises LogFormatError (one line, naming the path and listing the topics found) when no IMU
    channel or several fit, the topic asked for is missing or not an IMU, or fewer than two IMU
    samples could be read."""
    label = printable(path, _PATH_CHARS)
    use_header, frame = ros_read_options(label, time, frame)
    schema_problems: list[str] = []

    def select(info: ChannelInfo, schema: Any) -> _Sink | None:
        kind: str | None = None
        if imu_topic is not None and info.topic == imu_topic:
            kind = "imu"
            if info.role == "mag":
                raise LogFormatError(f"{label}: topic {printable(imu_topic)} carries {printable(info.schema_name)}, "
                                     "not IMU messages")
        elif mag_topic and info.topic == mag_topic:
            kind = "mag"
            if info.role == "imu":
                raise LogFormatError(f"{label}: topic {printable(mag_topic)} carries {printable(info.schema_name)}, "
                                     "not magnetometer messages")
        elif info.role == "imu" and imu_topic is None and info.topic not in ESTIMATE_TOPICS:
            kind = "imu"
        elif info.role == "mag" and mag_topic is None:
            kind = "mag"
        if kind is None:
            return None
        try:
            return _Sink(_make_decoder(info, schema, kind, use_header), kind)
        except LogFormatError as exc:
            if info.topic in (imu_topic, mag_topic):
                raise LogFormatError(f"{label}: {exc}") from None
            schema_problems.append(str(exc))
            return None

    sinks: dict[int, _Sink] = {}

    def select_keep(info: ChannelInfo, schema: Any) -> _Sink | None:
        s = select(info, schema)
        if s is not None:
            sinks[info.id] = s
        return s

    res = walk_mcap(path, select_keep)
    findings = res.findings
    why = f" ({'; '.join(findings)})" if findings else ""
    imu_ch = _choose(res, "imu", imu_topic, label)
    if imu_ch is None:
        extra = f" ({'; '.join(schema_problems)})" if schema_problems else ""
        raise LogFormatError(
            f"{label}: no IMU channel found (sensor_msgs/msg/Imu in CDR or JSON, or protobuf with angular_velocity "
            f"and linear_acceleration){extra}; {_topics_line(res.channels)}{why}"
        )
    mag_ch = None if mag_topic == "" else _choose(res, "mag", mag_topic, label)
    imu_sink = sinks.get(imu_ch.id)
    if imu_sink is None:
        schema = printable(imu_ch.schema_name or "no schema")
        raise LogFormatError(f"{label}: topic {printable(imu_ch.topic)} ({schema}) cannot be read as IMU messages")
    mag_sink = sinks.get(mag_ch.id) if mag_ch is not None else None

    counts, skipped = sink_counts((imu_sink, mag_sink))
    if res.stop_reason:
        skipped["truncated" if "truncated" in res.stop_reason or "ends" in res.stop_reason else "damaged record"] += 1
    if res.corrupt_chunks:
        skipped["corrupt chunk"] += len(res.corrupt_chunks) - res.oversized_chunks
        skipped["chunk beyond the expansion limit"] += res.oversized_chunks
        if res.messages_in_corrupt_chunks:
            counts["messages in corrupt chunks (all topics)"] += res.messages_in_corrupt_chunks
    if res.unknown_channel_messages:
        skipped["unknown channel"] += res.unknown_channel_messages
    if res.data_crc == "mismatch" and res.messages_outside_chunks:
        raise LogFormatError(f"{label}: data section CRC mismatch and {res.messages_outside_chunks} messages outside "
                             "chunks: their values cannot be trusted")

    streams = ros_streams(imu_sink.cols, mag_sink.cols if mag_sink is not None else None, label, imu_ch.topic,
                          mag_ch.topic if mag_ch is not None else "", counts, skipped, use_header=use_header,
                          frame=frame, why=why)
    imu, mag, reference, t0 = streams.imu, streams.mag, streams.reference, streams.t0_ns

    t0_utc, t_first_s = _time_base(t0, res.metadata.get(ATTLOG_METADATA, {}))
    frame_id = imu_sink.cols.frame_ids.most_common(1)[0][0] if imu_sink.cols.frame_ids else ""
    extra: dict[str, Any] = {
        "t_first_s": t_first_s,
        "imu_topic": imu_ch.topic,
        "imu_schema": imu_ch.schema_name,
        "imu_encoding": imu_ch.message_encoding,
        "mag_topic": mag_ch.topic if mag_sink is not None else None,
        "time": time,
        "frame": frame,
        "frame_id": frame_id,
        "profile": res.profile,
        "library": res.library,
        "stopped_at": res.stopped_at,
        "stop_reason": res.stop_reason,
        "findings": findings,
        "truncated": bool(res.stop_reason) and "truncated" in (res.stop_reason or ""),
        "topics": [c.describe() for c in res.channels.values()],
    }
    if mag_sink is not None and mag_sink.cols.frame_ids:
        extra["mag_frame_id"] = mag_sink.cols.frame_ids.most_common(1)[0][0]
    if res.metadata:
        extra["metadata"] = res.metadata
    meta = LogMeta(source=str(path), format="mcap", t0_utc_ns=t0_utc, body_frame="FRD", world_frame="NED",
                   extra=extra)
    rows = (imu_sink.cols.n + (mag_sink.cols.n if mag_sink is not None else 0)
            + sum(skipped[k] for k in _MESSAGE_LOSSES))
    report = ReadReport(rows=rows, skipped={k: int(v) for k, v in skipped.items() if v},
                        counts={k: int(v) for k, v in counts.items() if v})
    return ImuLog(imu=imu, mag=mag, reference=reference, meta=meta, report=report)
