"""MCAP output (docs/mcap.md): the filtered attitude for Foxglove, and ImuLogs as ROS 2 bags.

:func:`write_mcap_result` writes an indexed MCAP (zstd chunks, message indexes, chunk indexes,
statistics, summary offsets, chunk and data-section CRCs) with

* ``/attlog/tf`` — foxglove.FrameTransform (JSON), one per IMU sample: ``ned`` → ``base_link_frd``
  with rotation q_nb (world="ned", default) or ``map`` → ``base_link`` with the ENU/FLU
  rotation (world="enu"); the timestamp inside equals the record's log_time and publish_time;
* ``/attlog/tf_static`` — foxglove.FrameTransform, written once at the first sample: ``map`` →
  ``ned`` (q_ENU_NED: how NED sits in Foxglove's z-up ENU world) and the body pair
  ``base_link_frd`` ↔ ``base_link`` (q_FRD_FLU), so that Foxglove's 3-D panel, whose display
  frame should be ``map``, draws the NED attitude upright, and ROS-convention (FLU) models can
  hang off ``base_link``;
* ``/attlog/pose`` — foxglove.PoseInFrame of the body in the world frame;
* ``/attlog/state`` — JSON (schema "attlog.State") with every column of the output table
  (attlog.schema.COLUMNS: Euler angles in degrees, biases in °/s, scale factors, 1σ values,
  flags...) for Plot panels; NaN is written as null;
* a metadata record "attlog" with the quaternion convention, frames, frame ids and time base;
* with ``include_raw_from``: the input's sensor channels copied through byte for byte
  (schema records, channel records and every message's log_time, publish_time, sequence and
  payload).

Times are integer ns on the source clock: t0_utc_ns + round(t·1e9) when the log's UTC start is
known, else round(t_first_s·1e9) + round(t·1e9) (t_first_s = the source-clock time of t = 0,
0 when unknown).

:func:`write_mcap_log` writes an ImuLog as a ROS 2 bag (profile "ros2"): sensor_msgs/msg/Imu on
``/imu/data`` and sensor_msgs/msg/MagneticField on ``/imu/mag``, CDR, FLU body / ENU world,
tesla, header.stamp = log_time = publish_time; the reference attitude (if any) in the Imu
orientation. The payloads come from ros_cdr.encode_batch, tested byte-identical to mcap_ros2's
encoder.
"""
from __future__ import annotations

import json
import math
import os
import struct
from collections.abc import Mapping, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ... import __version__
from ...conventions import C_FRD_FLU, Q_ENU_NED, Q_FRD_FLU, QUATERNION_CONVENTION
from ...errors import AttlogError
from ...geometry.quaternion import quat_multiply
from ...schema import COLUMNS, result_columns
from ...types import ImuLog
from ...atomic import atomic_output
from . import ros_cdr
from .records import ATTLOG_METADATA, walk_mcap

__all__ = [
    "FRAME_MAP", "FRAME_NED", "FRAME_BODY_FRD", "FRAME_BODY_FLU",
    "TOPIC_TF", "TOPIC_TF_STATIC", "TOPIC_POSE", "TOPIC_STATE", "TOPIC_IMU", "TOPIC_MAG",
    "FOXGLOVE_SCHEMAS", "source_time_ns", "write_mcap_result", "write_mcap_log",
]

#: Frame ids written by write_mcap_result.
FRAME_MAP = "map"  # ENU, z up: the display frame to choose in Foxglove's 3-D panel
FRAME_NED = "ned"  # attlog's world frame, child of map by the static rotation q_ENU_NED
FRAME_BODY_FRD = "base_link_frd"  # attlog's body frame (forward, right, down)
FRAME_BODY_FLU = "base_link"  # the ROS body frame (forward, left, up), child of base_link_frd

TOPIC_TF = "/attlog/tf"
TOPIC_TF_STATIC = "/attlog/tf_static"
TOPIC_POSE = "/attlog/pose"
TOPIC_STATE = "/attlog/state"
TOPIC_IMU = "/imu/data"
TOPIC_MAG = "/imu/mag"

_NS = 1_000_000_000
_FLU_SIGN = np.diag(C_FRD_FLU).copy()

_TIME_SCHEMA = {"type": "object", "title": "time",
                "properties": {"sec": {"type": "integer", "minimum": 0},
                               "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3_SCHEMA = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT_SCHEMA = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}

#: JSON schemas of the Foxglove message types written (the fields of foxglove's own schemas).
FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransform": {
        "title": "foxglove.FrameTransform",
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
            "timestamp": {**_TIME_SCHEMA, "description": "Timestamp of transform"},
            "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
            "child_frame_id": {"type": "string", "description": "Name of the child frame"},
            "translation": {**_VEC3_SCHEMA, "description": "Translation component of the transform"},
            "rotation": {**_QUAT_SCHEMA, "description": "Rotation component of the transform"},
        },
    },
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {
            "timestamp": {**_TIME_SCHEMA, "description": "Timestamp of pose"},
            "frame_id": {"type": "string", "description": "Frame of reference for pose position and orientation"},
            "pose": {"type": "object", "properties": {"position": _VEC3_SCHEMA, "orientation": _QUAT_SCHEMA}},
        },
    },
}


def source_time_ns(t: np.ndarray, t0_utc_ns: int | None, t_first_s: float | None) -> np.ndarray:
    """Integer-ns record times of the source clock for times t (s since the log's start):
    t0_utc_ns + round(t·1e9), or round(t_first_s·1e9) + round(t·1e9) when the UTC start is
    unknown (t_first_s exact through Fraction; 0 when absent)."""
    if t0_utc_ns is not None:
        base = int(t0_utc_ns)
    else:
        tfs = float(t_first_s or 0.0)
        base = int(round(Fraction(tfs) * _NS)) if math.isfinite(tfs) else 0
    rel = np.rint(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)
    out = rel + np.int64(base)
    if out.size and (out.min() < 0 or int(base) + int(rel.max()) >= 2**63):
        raise AttlogError(f"times {out.min()} .. {out.max()} ns do not fit MCAP's unsigned 64-bit log_time")
    return out


def _time_fields(ns: np.ndarray) -> tuple[list[int], list[int]]:
    sec, nsec = np.divmod(ns, _NS)
    return sec.tolist(), nsec.tolist()


def _num(x: float) -> str:
    """A float as JSON (shortest round-trip form; NaN/inf as null)."""
    x = float(x)
    return repr(x) if math.isfinite(x) else "null"


def _new_writer(fh: Any, profile: str = "", library: str = "") -> Any:
    from mcap.writer import CompressionType, IndexType, Writer  # mcap: only when an MCAP file is written

    w = Writer(fh, chunk_size=1024 * 1024, compression=CompressionType.ZSTD, index_types=IndexType.ALL,
               repeat_channels=True, repeat_schemas=True, use_chunking=True, use_statistics=True,
               use_summary_offsets=True, enable_crcs=True, enable_data_crcs=True)
    w.start(profile=profile, library=library or f"attlog {__version__}")
    return w


def _json_channel(w: Any, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
    sid = w.register_schema(schema_name, "jsonschema", json.dumps(schema, ensure_ascii=False).encode("utf-8"))
    return w.register_channel(topic, "json", sid)


def _state_schema() -> dict[str, Any]:
    props: dict[str, Any] = {"timestamp": _TIME_SCHEMA}
    for name, unit, meaning in COLUMNS:
        kind = ["integer"] if name in ("mag_used", "gated", "skipped", "flags") else ["number", "null"]
        props[name] = {"type": kind, "description": f"{meaning}" + (f" [{unit}]" if unit else "")}
    return {"title": "attlog.State", "description": "attlog output table, one row per IMU sample (docs/output.md)",
            "type": "object", "properties": props}


class _RawCopy:
    """Walker sink that copies one input channel's messages to the output writer as they stream."""

    def __init__(self, emit: Any, channel_id: int) -> None:
        self.emit = emit
        self.channel_id = channel_id
        self.count = 0

    def take_chunk(self, buf: bytes, log_ns: list[int], offsets: list[int], lengths: list[int]) -> None:
        head = struct.Struct("<HIQQ").unpack_from
        for o, k in zip(offsets, lengths):
            _, seq, lt, pt = head(buf, o - 22)
            self.emit(lt, self.channel_id, bytes(buf[o:o + k]), pt, seq)
        self.count += len(offsets)

    def take_message(self, data: bytes, log_ns: int, publish_ns: int = 0, sequence: int = 0) -> None:
        self.emit(log_ns, self.channel_id, data, publish_ns, sequence)
        self.count += 1

    def flush(self) -> None:
        pass


def write_mcap_result(path: str | os.PathLike[str], est: Any, *, include_raw_from: str | None = None,
                      world: str = "ned", metadata: Mapping[str, str] | None = None,
                      raw_topics: Sequence[str] | None = None, protect: Sequence[str | os.PathLike[str]] = ()) -> Path:
    """Write an attlog result (a pipeline.Estimate: est.ekf.result, est.gyro, est.accel_mag,
    est.ekf.measurements, est.log) as an indexed MCAP for Foxglove; see the module docstring for
    the channels and frames. world: "ned" (transforms ned → base_link_frd) or "enu" (map →
    base_link). metadata: extra key/values for the "attlog" metadata record (e.g.
    pipeline.output_metadata). include_raw_from: an MCAP file (normally the input) whose sensor
    channels are copied byte for byte — raw_topics, default the IMU and magnetometer topics the
    log was read from (else every IMU/magnetometer channel). Atomic. Returns the path."""
    if world not in ("ned", "enu"):
        raise AttlogError(f"world must be 'ned' or 'enu', got {world!r}")
    r = getattr(est, "result", est.ekf.result)  # the smoothed estimate when there is one
    log = est.log
    meas = getattr(est.ekf, "measurements", None)
    cols = result_columns(r, est.gyro, est.accel_mag, meas.imu_index if meas is not None else None)
    n = len(r.t)
    ns = source_time_ns(r.t, log.meta.t0_utc_ns, log.meta.extra.get("t_first_s"))
    secs, nsecs = _time_fields(ns)
    ns_list = ns.tolist()
    q = np.asarray(r.q_nb, dtype=np.float64)
    if world == "ned":
        parent, child = FRAME_NED, FRAME_BODY_FRD
    else:
        parent, child = FRAME_MAP, FRAME_BODY_FLU
        q = quat_multiply(quat_multiply(Q_ENU_NED, q), Q_FRD_FLU)
    qx, qy, qz, qw = (q[:, i].tolist() for i in (1, 2, 3, 0))
    init_mode = getattr(getattr(est.ekf, "init", None), "mode", "ned")
    world_text = "NED" if init_mode == "ned" else "start frame (attitude relative to the first sample)"

    names = list(cols)
    col_lists = [np.asarray(cols[k]).tolist() for k in names]
    ints = {"mag_used", "gated", "skipped", "flags"}
    fmt = [(f'"{k}":', k in ints) for k in names]

    meta: dict[str, str] = {
        "format": "attlog-result-mcap 1",
        "quaternion": QUATERNION_CONVENTION,
        "world_frame": world_text,
        "body_frame": str(log.meta.body_frame),
        "world": world,
        "frame_ids": (f"{FRAME_MAP}: ENU z-up display frame; {FRAME_NED}: NED (child of {FRAME_MAP}, rotation "
                      f"q_ENU_NED); {FRAME_BODY_FRD}: body FRD; {FRAME_BODY_FLU}: body FLU (child of {FRAME_BODY_FRD})"),
        "transform": f"{TOPIC_TF}: {parent} -> {child}, rotation = attitude of {child} in {parent}",
        "euler": "ZYX aerospace: C_nb = Rz(yaw) Ry(pitch) Rx(roll), degrees",
        "time": "integer ns of the source clock: t0_utc_ns + t*1e9 (else t_first_s*1e9 + t*1e9)",
        "t0_utc_ns": "" if log.meta.t0_utc_ns is None else str(int(log.meta.t0_utc_ns)),
        "t_first_s": repr(float(log.meta.extra.get("t_first_s", 0.0) or 0.0)),
        "source": str(log.meta.source),
    }
    for k, v in (metadata or {}).items():
        meta.setdefault(str(k), " ".join(str(v).splitlines()))

    target = Path(path)
    with atomic_output(target, protect=protect) as tmp:
        with open(tmp, "wb") as fh:
            w = _new_writer(fh)
            w.add_metadata(ATTLOG_METADATA, meta)
            ch_tf = _json_channel(w, TOPIC_TF, "foxglove.FrameTransform", FOXGLOVE_SCHEMAS["foxglove.FrameTransform"])
            ch_static = _json_channel(w, TOPIC_TF_STATIC, "foxglove.FrameTransform",
                                      FOXGLOVE_SCHEMAS["foxglove.FrameTransform"])
            ch_pose = _json_channel(w, TOPIC_POSE, "foxglove.PoseInFrame", FOXGLOVE_SCHEMAS["foxglove.PoseInFrame"])
            ch_state = _json_channel(w, TOPIC_STATE, "attlog.State", _state_schema())

            def tf_json(i: int, par: str, chi: str, x: float, y: float, z: float, ww: float) -> bytes:
                return (f'{{"timestamp":{{"sec":{secs[i]},"nsec":{nsecs[i]}}},"parent_frame_id":"{par}",'
                        f'"child_frame_id":"{chi}","translation":{{"x":0,"y":0,"z":0}},'
                        f'"rotation":{{"x":{_num(x)},"y":{_num(y)},"z":{_num(z)},"w":{_num(ww)}}}}}').encode()

            def ours(i: int) -> None:
                t = ns_list[i]
                w.add_message(ch_tf, t, tf_json(i, parent, child, qx[i], qy[i], qz[i], qw[i]), t, i)
                pose = (f'{{"timestamp":{{"sec":{secs[i]},"nsec":{nsecs[i]}}},"frame_id":"{parent}",'
                        f'"pose":{{"position":{{"x":0,"y":0,"z":0}},"orientation":{{"x":{_num(qx[i])},'
                        f'"y":{_num(qy[i])},"z":{_num(qz[i])},"w":{_num(qw[i])}}}}}}}')
                w.add_message(ch_pose, t, pose.encode(), t, i)
                parts = [f'"timestamp":{{"sec":{secs[i]},"nsec":{nsecs[i]}}}']
                for (key, is_int), values in zip(fmt, col_lists):
                    v = values[i]
                    parts.append(key + (str(int(v)) if is_int else _num(float(v))))
                w.add_message(ch_state, t, ("{" + ",".join(parts) + "}").encode(), t, i)

            # static transforms at the first sample
            t_first = ns_list[0]
            a = Q_ENU_NED
            b = Q_FRD_FLU
            w.add_message(ch_static, t_first, tf_json(0, FRAME_MAP, FRAME_NED, a[1], a[2], a[3], a[0]), t_first, 0)
            w.add_message(ch_static, t_first, tf_json(0, FRAME_BODY_FRD, FRAME_BODY_FLU, b[1], b[2], b[3], b[0]),
                          t_first, 1)

            nxt = 0

            def emit_raw(lt: int, channel_id: int, data: bytes, pt: int, seq: int) -> None:
                nonlocal nxt
                while nxt < n and ns_list[nxt] <= lt:  # keep the file roughly in log-time order
                    ours(nxt)
                    nxt += 1
                w.add_message(channel_id, lt, data, pt, seq)

            if include_raw_from is not None:
                _copy_raw(w, include_raw_from, log, raw_topics, emit_raw)
            while nxt < n:
                ours(nxt)
                nxt += 1
            w.finish()
    return target


def _copy_raw(w: Any, src: str, log: ImuLog, raw_topics: Sequence[str] | None, emit: Any,
              encodings: Sequence[str] | None = None) -> None:
    if raw_topics is None:
        wanted = {t for t in (log.meta.extra.get("imu_topic"), log.meta.extra.get("mag_topic")) if t}
    else:
        wanted = set(raw_topics)
    schema_ids: dict[int, int] = {}

    def select(info: Any, schema: Any) -> Any:
        take = info.topic in wanted if wanted else info.role in ("imu", "mag")
        if not take:
            return None
        if encodings is not None and info.message_encoding not in encodings:
            raise AttlogError(f"{src}: channel {info.topic} is {info.message_encoding}, not {' or '.join(encodings)}: "
                              "a ROS 2 bag cannot carry it (--mcap-profile foxglove copies any channel)")
        sid = 0
        if schema is not None:
            if schema.id not in schema_ids:
                schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            sid = schema_ids[schema.id]
        cid = w.register_channel(info.topic, info.message_encoding, sid, dict(info.metadata))
        return _RawCopy(emit, cid)

    walk_mcap(src, select)


def write_mcap_log(path: str | os.PathLike[str], log: ImuLog, *, protect: Sequence[str | os.PathLike[str]] = (),
                   imu_topic: str = TOPIC_IMU, mag_topic: str = TOPIC_MAG) -> tuple[Path, dict[str, int]]:
    """Write an ImuLog as a ROS 2 MCAP bag (see the module docstring), atomically.

    Every IMU and magnetometer sample is written; times as in source_time_ns (nanosecond
    resolution), gyro and accelerometer values exactly (FRD → FLU is a sign change), the field as
    tesla (µT / 1e6: within 1 ulp after the round trip). The reference attitude goes into the Imu
    orientation of the IMU samples at the same times (others have orientation_covariance[0] = −1);
    reference samples at other times cannot be written and are counted. Returns (path, counts)."""
    imu = log.imu
    meta = log.meta
    tfs = meta.extra.get("t_first_s")
    t_imu = source_time_ns(imu.t, meta.t0_utc_ns, tfs)
    sec, nsec = np.divmod(t_imu, _NS)
    if sec.size and (sec.max() >= 2**31):
        raise AttlogError("times beyond 2038 do not fit ROS 2's int32 header.stamp.sec")
    n = len(imu)
    frame_id = str(meta.extra.get("frame_id") or "imu_link")
    orient = np.zeros((n, 4))
    ocov = np.zeros((n, 9))
    ocov[:, 0] = -1.0
    counts: dict[str, int] = {"imu": n}
    ref = log.reference
    if ref is not None and len(ref):
        idx = np.searchsorted(imu.t, ref.t)
        idx_c = np.clip(idx, 0, n - 1)
        hit = imu.t[idx_c] == ref.t
        q = ref.q_nb[hit]
        if ref.world == "ned":
            q = quat_multiply(Q_ENU_NED, q)
        q = quat_multiply(q, Q_FRD_FLU)  # q_ENU_FLU = q_ENU_NED ⊗ q_NED_FRD ⊗ q_FRD_FLU
        rows = idx_c[hit]
        orient[rows] = q[:, [1, 2, 3, 0]]
        ocov[rows, 0] = 0.0
        counts["reference"] = int(np.count_nonzero(hit))
        if not hit.all():
            counts["reference samples not at IMU times (not written)"] = int(np.count_nonzero(~hit))
    imu_rows = ros_cdr.encode_batch("imu", sec, nsec, frame_id, {
        "orientation": orient, "orientation_covariance": ocov,
        "angular_velocity": imu.omega_b * _FLU_SIGN, "linear_acceleration": imu.f_b * _FLU_SIGN})
    streams = [(imu_topic, ros_cdr.IMU_SCHEMA, ros_cdr.IMU_MSGDEF, t_imu, imu_rows)]
    if log.mag is not None and len(log.mag):
        t_mag = source_time_ns(log.mag.t, meta.t0_utc_ns, tfs)
        msec, mnsec = np.divmod(t_mag, _NS)
        mag_rows = ros_cdr.encode_batch("mag", msec, mnsec, str(meta.extra.get("mag_frame_id") or frame_id),
                                        {"magnetic_field": (log.mag.m_b / 1e6) * _FLU_SIGN})
        streams.append((mag_topic, ros_cdr.MAG_SCHEMA, ros_cdr.MAG_MSGDEF, t_mag, mag_rows))
        counts["mag"] = len(log.mag)
    att = {
        "format": "attlog-imu-mcap 1",
        "quaternion": QUATERNION_CONVENTION,
        "frames": "ROS REP 103: body FLU, world ENU (attlog reads them back as FRD / NED)",
        "t0_utc_ns": "" if meta.t0_utc_ns is None else str(int(meta.t0_utc_ns)),
        "t_first_s": repr(float(tfs or 0.0)),
        "source": str(meta.source),
        "body_frame": str(meta.body_frame),
    }
    from mcap_ros2 import __version__ as ros2_version  # mcap_ros2: only for a ROS 2 bag (start-up)

    target = Path(path)
    with atomic_output(target, protect=protect) as tmp:
        with open(tmp, "wb") as fh:
            w = _new_writer(fh, profile="ros2", library=f"attlog {__version__}; mcap-ros2-support/{ros2_version} layout")
            w.add_metadata(ATTLOG_METADATA, att)
            chans = []
            for topic, sname, msgdef, _, _ in streams:
                sid = w.register_schema(sname, "ros2msg", msgdef.encode())
                chans.append(w.register_channel(topic, "cdr", sid))
            # merge the streams in time order (stable: IMU first at equal times)
            all_t = np.concatenate([s[3] for s in streams])
            which = np.concatenate([np.full(s[3].shape[0], k) for k, s in enumerate(streams)])
            row = np.concatenate([np.arange(s[3].shape[0]) for s in streams])
            order = np.argsort(all_t, kind="stable")
            payloads = [s[4] for s in streams]
            seqs = [0] * len(streams)
            for t, k, i in zip(all_t[order].tolist(), which[order].tolist(), row[order].tolist()):
                w.add_message(chans[k], t, payloads[k][i].tobytes(), t, seqs[k])
                seqs[k] += 1
            w.finish()
    return target, counts
