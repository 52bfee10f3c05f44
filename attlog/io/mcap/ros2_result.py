"""A run's estimate as a ROS 2 bag (MCAP profile "ros2", ros2msg schemas, CDR messages), written
chunk by chunk as the pipeline streams (docs/mcap.md, "Writing results as a ROS 2 bag").

Topics, one message each per IMU sample unless said otherwise:

* ``/tf`` — tf2_msgs/msg/TFMessage with one transform ``map`` → ``base_link``: the body's
  attitude in ROS frames (REP 103: ``map`` ENU world, ``base_link`` FLU body), rotation
  q_ENU_FLU = q_ENU_NED ⊗ q_nb ⊗ q_FRD_FLU, translation 0;
* ``/tf_static`` — TFMessage, two messages at the first sample: ``map`` → ``ned`` (q_ENU_NED)
  and ``base_link`` → ``base_link_frd`` (q_FLU_FRD), so that a tf lookup ``ned`` →
  ``base_link_frd`` gives attlog's own q_nb; channel metadata asks for transient-local
  durability as rosbag2 records /tf_static;
* ``/attlog/imu`` — sensor_msgs/msg/Imu, ``header.frame_id = base_link``: orientation
  q_ENU_FLU as on /tf; orientation_covariance diag(σx², σy², σz²) rad², row-major, about the
  body axes x, y, z of base_link (attlog's σ are about the FRD axes; FRD → FLU turns y and z
  round, which leaves variances unchanged); angular_velocity and linear_acceleration are not
  provided (zeros, covariance[0] = −1, as REP 145 asks);
* ``/attlog/gyro_bias`` — geometry_msgs/msg/Vector3Stamped, frame ``base_link``: the gyro bias
  estimate in rad/s on the FLU axes (x, −y, −z of the FRD estimate);
* ``/attlog/gyro_scale`` — Vector3Stamped, frame ``base_link``: the gyro scale factors
  (dimensionless, 1 = nominal) of the axes x, y, z (a scale factor does not change sign with
  its axis).

With an attitude relative to the start (init "relative") there is no north: ``map`` is then
the start body frame in FLU axes (q = q_FLU_FRD ⊗ q ⊗ q_FRD_FLU) and ``map`` → ``ned`` is not
written. Stamps: header.stamp = log_time = publish_time = the source clock's integer ns
(writer.source_time_ns). A metadata record "attlog" carries the run metadata and these
conventions.

The payloads are laid out in numpy (:class:`CdrLayout`, tested byte-identical to mcap_ros2's
encoder), so memory is one chunk of the log's messages, whatever the log's length.
"""
from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ... import __version__
from ...atomic import atomic_output
from ...conventions import C_FRD_FLU, Q_ENU_NED, Q_FRD_FLU, QUATERNION_CONVENTION
from ...errors import AttlogError
from ...geometry.quaternion import quat_conj, quat_multiply, quat_positive
from ...types import LogMeta
from . import ros_cdr
from .records import ATTLOG_METADATA

__all__ = [
    "FRAME_WORLD", "FRAME_NED", "FRAME_BODY", "FRAME_BODY_FRD",
    "TOPIC_TF", "TOPIC_TF_STATIC", "TOPIC_IMU", "TOPIC_BIAS", "TOPIC_SCALE",
    "TF_SCHEMA", "VECTOR3_STAMPED_SCHEMA", "TF_MSGDEF", "VECTOR3_STAMPED_MSGDEF",
    "CdrLayout", "Ros2ResultWriter", "open_ros2_result", "write_mcap_ros2", "ros_quaternion",
]

FRAME_WORLD = "map"  # ENU (REP 103), z up
FRAME_NED = "ned"  # attlog's world frame, child of map (static q_ENU_NED)
FRAME_BODY = "base_link"  # FLU body (REP 103)
FRAME_BODY_FRD = "base_link_frd"  # attlog's body frame, child of base_link (static q_FLU_FRD)

TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_IMU = "/attlog/imu"
TOPIC_BIAS = "/attlog/gyro_bias"
TOPIC_SCALE = "/attlog/gyro_scale"

TF_SCHEMA = "tf2_msgs/msg/TFMessage"
VECTOR3_STAMPED_SCHEMA = "geometry_msgs/msg/Vector3Stamped"

# the message definitions' shared pieces, as the reader's (ros_cdr)
_SEP, _HEADER_DEFS = ros_cdr.MSGDEF_SEP, ros_cdr.HEADER_MSGDEFS
_VECTOR3_DEF, _QUATERNION_DEF = ros_cdr.VECTOR3_MSGDEF, ros_cdr.QUATERNION_MSGDEF

#: Concatenated ROS 2 definitions (as rosbag2 writes them into the schema records).
TF_MSGDEF = (f"""geometry_msgs/TransformStamped[] transforms
{_SEP}
MSG: geometry_msgs/TransformStamped
std_msgs/Header header
string child_frame_id
geometry_msgs/Transform transform
{_SEP}
MSG: geometry_msgs/Transform
geometry_msgs/Vector3 translation
geometry_msgs/Quaternion rotation
""" + _HEADER_DEFS + _QUATERNION_DEF + _VECTOR3_DEF)

VECTOR3_STAMPED_MSGDEF = """std_msgs/Header header
geometry_msgs/Vector3 vector
""" + _HEADER_DEFS + _VECTOR3_DEF

#: rosbag2's offered QoS of a /tf_static publisher (reliable, transient local, keep last 1).
TF_STATIC_QOS = """- history: 1
  depth: 1
  reliability: 1
  durability: 1
  deadline:
    sec: 2147483647
    nsec: 4294967295
  lifespan:
    sec: 2147483647
    nsec: 4294967295
  liveliness: 1
  liveliness_lease_duration:
    sec: 2147483647
    nsec: 4294967295
  avoid_ros_namespace_conventions: false"""

_NS = 1_000_000_000
_FLU_SIGN = np.diag(C_FRD_FLU).copy()
Q_FLU_FRD = quat_conj(Q_FRD_FLU)


class CdrLayout:
    """The XCDR1 little-endian layout of a message whose strings are all fixed: fields in
    serialization order as (name, kind) with kind "i4", "u4", "f8", ("f8", k) or ("str", text);
    every field aligned to its size counted from the end of the 4-byte encapsulation header.
    encode(n, values) gives the (n, L) uint8 payloads; missing numeric fields are zeros."""

    def __init__(self, fields: Sequence[tuple[str, Any]]) -> None:
        self.strings: list[tuple[int, bytes]] = []
        names, formats, offsets = [], [], []
        pos = 0  # offset after the encapsulation header
        for name, kind in fields:
            if isinstance(kind, tuple) and kind[0] == "str":
                data = str(kind[1]).encode("utf-8") + b"\0"
                pos = -(-pos // 4) * 4
                self.strings.append((4 + pos, len(data).to_bytes(4, "little") + data))
                pos += 4 + len(data)
                continue
            base, count = (kind, 1) if isinstance(kind, str) else kind
            size = np.dtype("<" + base).itemsize
            pos = -(-pos // size) * size
            names.append(name)
            formats.append(("<" + base, (count,)) if count > 1 else "<" + base)
            offsets.append(4 + pos)
            pos += size * count
        self.length = 4 + pos
        self.dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": self.length})

    def encode(self, n: int, values: Mapping[str, Any]) -> np.ndarray:
        rows = np.zeros((n, self.length), np.uint8)
        rows[:, 1] = 1  # CDR little endian
        for at, data in self.strings:
            rows[:, at:at + len(data)] = np.frombuffer(data, np.uint8)
        view = rows.view(self.dtype).reshape(n)
        for name, v in values.items():
            view[name] = v
        return rows


def _stamp(frame_id: str) -> list[tuple[str, Any]]:
    return [("sec", "i4"), ("nanosec", "u4"), ("frame_id", ("str", frame_id))]


def tf_layout(parent: str, child: str) -> CdrLayout:
    """TFMessage holding one transform parent → child."""
    return CdrLayout([("count", "u4"), *_stamp(parent), ("child", ("str", child)),
                      ("translation", ("f8", 3)), ("rotation", ("f8", 4))])


def vector3_stamped_layout(frame_id: str) -> CdrLayout:
    return CdrLayout([*_stamp(frame_id), ("vector", ("f8", 3))])


def ros_quaternion(q_nb: np.ndarray, init_mode: str = "ned") -> np.ndarray:
    """The ROS orientation [w, x, y, z] of attlog attitudes q_nb: q_ENU_FLU = q_ENU_NED ⊗ q_nb ⊗
    q_FRD_FLU (init "ned"), or q_FLU_FRD ⊗ q ⊗ q_FRD_FLU for an attitude relative to the start;
    sign chosen for w ≥ 0 (conventions: q and −q are the same attitude)."""
    left = Q_ENU_NED if init_mode == "ned" else Q_FLU_FRD
    return quat_positive(quat_multiply(quat_multiply(left, np.asarray(q_nb, dtype=np.float64)), Q_FRD_FLU))


def _conventions(init_mode: str) -> dict[str, str]:
    world = ("map: ENU (REP 103)" if init_mode == "ned"
             else "map: the start body frame in FLU axes (attitude relative to the first sample)")
    return {
        "format": "attlog-result-mcap-ros2 1",
        "quaternion": QUATERNION_CONVENTION,
        "ros_frames": (f"{world}; {FRAME_BODY}: body FLU (REP 103); " + (
            f"{FRAME_NED}: NED, child of {FRAME_WORLD} (q_ENU_NED); " if init_mode == "ned" else "")
            + f"{FRAME_BODY_FRD}: attlog's FRD body, child of {FRAME_BODY} (q_FLU_FRD)"),
        "ros_topics": (f"{TOPIC_TF}: {FRAME_WORLD} -> {FRAME_BODY}; {TOPIC_TF_STATIC}: static frames; "
                       f"{TOPIC_IMU}: orientation and its covariance (rad^2, about {FRAME_BODY} x y z); "
                       f"{TOPIC_BIAS}: gyro bias rad/s on {FRAME_BODY} axes; {TOPIC_SCALE}: gyro scale factors"),
        "ros_time": "header.stamp = log_time = publish_time: integer ns of the source clock "
                    "(t0_utc_ns + t*1e9, else t_first_s*1e9 + t*1e9)",
    }


class Ros2ResultWriter:
    """Writes EstimateChunks (pipeline.chunks) to an open binary file as a ROS 2 bag; add()
    per chunk in order, finish() at the end. meta: the run metadata (pipeline.run_metadata),
    written as the "attlog" metadata record with the ROS conventions."""

    def __init__(self, fh: Any, log_meta: LogMeta, init_mode: str = "ned",
                 meta: Mapping[str, str] | None = None) -> None:
        from mcap_ros2 import __version__ as ros2_version  # as in writer.write_mcap_log

        from .writer import _new_writer

        self.t0_utc_ns = log_meta.t0_utc_ns
        self.t_first_s = log_meta.extra.get("t_first_s")
        self.init_mode = init_mode
        self.w = _new_writer(fh, profile="ros2", library=f"attlog {__version__}; mcap-ros2-support/{ros2_version} layout")
        record = {k: " ".join(str(v).splitlines()) for k, v in (meta or {}).items()}
        record |= _conventions(init_mode)
        record |= {"t0_utc_ns": "" if self.t0_utc_ns is None else str(int(self.t0_utc_ns)),
                   "t_first_s": repr(float(self.t_first_s or 0.0)), "source": str(log_meta.source)}
        self.w.add_metadata(ATTLOG_METADATA, record)

        def channel(topic: str, schema: str, msgdef: str, metadata: Mapping[str, str] | None = None) -> int:
            sid = self.schemas.get(schema)
            if sid is None:
                sid = self.schemas[schema] = self.w.register_schema(schema, "ros2msg", msgdef.encode())
            return self.w.register_channel(topic, "cdr", sid, dict(metadata or {}))

        self.schemas: dict[str, int] = {}
        self.ch_tf = channel(TOPIC_TF, TF_SCHEMA, TF_MSGDEF)
        self.ch_static = channel(TOPIC_TF_STATIC, TF_SCHEMA, TF_MSGDEF, {"offered_qos_profiles": TF_STATIC_QOS})
        self.ch_imu = channel(TOPIC_IMU, ros_cdr.IMU_SCHEMA, ros_cdr.IMU_MSGDEF)
        self.ch_bias = channel(TOPIC_BIAS, VECTOR3_STAMPED_SCHEMA, VECTOR3_STAMPED_MSGDEF)
        self.ch_scale = channel(TOPIC_SCALE, VECTOR3_STAMPED_SCHEMA, VECTOR3_STAMPED_MSGDEF)
        self.tf = tf_layout(FRAME_WORLD, FRAME_BODY)
        self.vec = vector3_stamped_layout(FRAME_BODY)
        self.seq = 0
        self.static_written = False

    def messages(self, piece: Any) -> Iterator[tuple[int, int, bytes, int]]:
        """The messages of one chunk as (log_time, channel id, payload, sequence), in time order."""
        from .writer import source_time_ns

        r = piece.result
        n = len(r.t)
        if n == 0:
            return
        ns = source_time_ns(r.t, self.t0_utc_ns, self.t_first_s)
        sec, nsec = np.divmod(ns, _NS)
        if sec.max() >= 2**31:
            raise AttlogError("times beyond 2038 do not fit ROS 2's int32 header.stamp.sec")
        q = ros_quaternion(r.q_nb, self.init_mode)[:, [1, 2, 3, 0]]  # x, y, z, w as ROS orders them
        stamp = {"sec": sec, "nanosec": nsec}
        tf = self.tf.encode(n, stamp | {"count": 1, "rotation": q})
        cov = np.zeros((n, 9))
        cov[:, [0, 4, 8]] = np.square(r.sigma_att)
        none = np.zeros((n, 9))
        none[:, 0] = -1.0
        imu = ros_cdr.encode_batch("imu", sec, nsec, FRAME_BODY, {
            "orientation": q, "orientation_covariance": cov,
            "angular_velocity_covariance": none, "linear_acceleration_covariance": none})
        bias = self.vec.encode(n, stamp | {"vector": r.bias_b * _FLU_SIGN})
        scale = self.vec.encode(n, stamp | {"vector": r.scale_b})
        if not self.static_written:
            self.static_written = True
            t = int(ns[0])
            one = {"sec": sec[:1], "nanosec": nsec[:1], "count": 1}
            k = 0
            if self.init_mode == "ned":
                yield t, self.ch_static, tf_layout(FRAME_WORLD, FRAME_NED).encode(
                    1, one | {"rotation": Q_ENU_NED[[1, 2, 3, 0]]}).tobytes(), k
                k += 1
            yield t, self.ch_static, tf_layout(FRAME_BODY, FRAME_BODY_FRD).encode(
                1, one | {"rotation": Q_FLU_FRD[[1, 2, 3, 0]]}).tobytes(), k
        chans = (self.ch_tf, self.ch_imu, self.ch_bias, self.ch_scale)
        for i, t in enumerate(ns.tolist()):
            s = self.seq + i
            for ch, rows in zip(chans, (tf, imu, bias, scale)):
                yield t, ch, rows[i].tobytes(), s
        self.seq += n

    def add(self, piece: Any) -> None:
        add = self.w.add_message
        for t, ch, data, seq in self.messages(piece):
            add(ch, t, data, t, seq)

    def finish(self) -> None:
        self.w.finish()


@contextlib.contextmanager
def open_ros2_result(path: str | os.PathLike[str], log_meta: LogMeta, init_mode: str = "ned",
                     meta: Mapping[str, str] | None = None,
                     protect: Sequence[str | os.PathLike[str]] = ()) -> Iterator[Ros2ResultWriter]:
    """A Ros2ResultWriter on `path`, written atomically: the file appears when the block ends
    normally, and not at all (an older file left as it was) when it raises."""
    if str(path) == "-":
        raise AttlogError("MCAP output needs a file path, not '-'")
    with atomic_output(Path(path), protect=protect) as tmp:
        with open(tmp, "wb") as fh:
            writer = Ros2ResultWriter(fh, log_meta, init_mode, meta)
            yield writer
            writer.finish()


def write_mcap_ros2(path: str | os.PathLike[str], est: Any, *, metadata: Mapping[str, str] | None = None,
                    include_raw_from: str | None = None, raw_topics: Sequence[str] | None = None,
                    protect: Sequence[str | os.PathLike[str]] = (), rows: int = 1 << 16) -> Path:
    """Write an estimate held in memory (pipeline.Estimate) as a ROS 2 bag (the module
    docstring), `rows` samples at a time. include_raw_from: an MCAP file (normally the input)
    whose ROS 2 (cdr) sensor channels are copied byte for byte, merged with attlog's messages
    chunk by chunk of the input (readers order by log time; rosbags does) — the
    log's IMU and magnetometer topics, or raw_topics; a channel in another encoding is an error
    (a ROS 2 bag holds CDR only). Atomic. Returns the path."""
    init_mode = getattr(getattr(est.ekf, "init", None), "mode", "ned")
    target = Path(path)
    with open_ros2_result(target, est.log.meta, init_mode, metadata, protect) as writer:
        if include_raw_from is None:
            for piece in est.pieces(rows):
                writer.add(piece)
            return target
        from .writer import _copy_raw

        ours = (m for piece in est.pieces(rows) for m in writer.messages(piece))
        nxt = next(ours, None)
        add = writer.w.add_message

        def emit_raw(lt: int, channel_id: int, data: bytes, pt: int, seq: int) -> None:
            nonlocal nxt
            while nxt is not None and nxt[0] <= lt:  # the file in log-time order
                add(nxt[1], nxt[0], nxt[2], nxt[0], nxt[3])
                nxt = next(ours, None)
            add(channel_id, lt, data, pt, seq)

        _copy_raw(writer.w, include_raw_from, est.log, raw_topics, emit_raw, encodings=("cdr",))
        while nxt is not None:
            add(nxt[1], nxt[0], nxt[2], nxt[0], nxt[3])
            nxt = next(ours, None)
    return target
