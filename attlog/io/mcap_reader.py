"""MCAP input: IMU and magnetometer channels (ROS 2 CDR, JSON, protobuf) → ImuLog (docs/mcap.md).

:func:`read_mcap_log` streams the file once, record by record, with mcap's ``StreamReader``
(the record layer under ``NonSeekingReader``; flat memory, CRCs validated), decompresses and
checks each chunk itself so that a damaged chunk is dropped and counted instead of ending the
read, and decodes the messages of the IMU / magnetometer topics chunk by chunk:

* ``sensor_msgs/msg/Imu`` and ``sensor_msgs/msg/MagneticField`` in ROS 2 CDR: a fixed-layout
  numpy batch decoder (:mod:`attlog.io.ros_cdr`, tested bit-identical to mcap_ros2), with
  mcap_ros2's generic decoder for anything it does not take;
* the same content as JSON (message encoding ``json``; fields in :data:`JSON_SCHEMAS`, shipped as
  ``attlog/data/imu_json_schema.json``);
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

import json
import os
import struct
import zlib
from array import array
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import IO, Any

import numpy as np

from attlog.conventions import C_FRD_FLU, Q_ENU_NED, Q_FRD_FLU
from attlog.errors import LogFormatError
from attlog.io import ros_cdr
from attlog.io.text import printable
from attlog.types import AttitudeTrack, ImuLog, ImuSamples, LogMeta, MagSamples, ReadReport

__all__ = [
    "MCAP_MAGIC",
    "IMU_SCHEMA_NAMES",
    "MAG_SCHEMA_NAMES",
    "JSON_SCHEMAS",
    "ATTLOG_METADATA",
    "looks_like_mcap",
    "read_mcap_log",
    "mcap_info",
    "walk_mcap",
]

#: The 8 bytes every MCAP file starts (and ends) with.
MCAP_MAGIC = b"\x89MCAP0\r\n"

#: Schema names recognised as IMU / magnetometer messages (ROS 2, ROS 1 style and dotted forms).
IMU_SCHEMA_NAMES = frozenset({"sensor_msgs/msg/Imu", "sensor_msgs/Imu", "sensor_msgs.msg.Imu", "sensor_msgs.Imu"})
MAG_SCHEMA_NAMES = frozenset({
    "sensor_msgs/msg/MagneticField", "sensor_msgs/MagneticField",
    "sensor_msgs.msg.MagneticField", "sensor_msgs.MagneticField",
})

#: Name of the metadata record attlog writes into its MCAP files (frames, time base).
ATTLOG_METADATA = "attlog"

_TIME = {"type": "object", "description": "ROS 2 builtin_interfaces/Time (nsec accepted for nanosec)",
         "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0}},
         "required": ["sec"]}
_HEADER = {"type": "object", "properties": {"stamp": _TIME, "frame_id": {"type": "string"}}, "required": ["stamp"]}
_NUM = {"type": ["number", "null"], "description": "null reads as NaN"}
_VEC3 = {"type": "object", "properties": {"x": _NUM, "y": _NUM, "z": _NUM}, "required": ["x", "y", "z"]}
_QUAT = {"type": "object", "properties": {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM}, "required": ["x", "y", "z", "w"]}
_COV = {"type": "array", "items": _NUM, "minItems": 9, "maxItems": 9,
        "description": "row-major 3×3; element 0 = −1 means 'not provided' (REP 145)"}

#: JSON schemas of the JSON-encoded channels attlog reads and writes: the ROS 2 message fields
#: as JSON (what ROS-to-JSON bridges and Foxglove produce). Units as in ROS: rad/s, m/s²
#: (specific force), tesla; frames FLU body / ENU world (REP 103) unless frame="frd".
JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    "sensor_msgs/msg/Imu": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "sensor_msgs/msg/Imu",
        "description": "IMU sample as JSON: ROS 2 sensor_msgs/msg/Imu field names, units and frames",
        "type": "object",
        "properties": {
            "header": _HEADER,
            "orientation": _QUAT,
            "orientation_covariance": _COV,
            "angular_velocity": {**_VEC3, "description": "rad/s, body frame"},
            "angular_velocity_covariance": _COV,
            "linear_acceleration": {**_VEC3, "description": "m/s², specific force (at rest, z up: +9.8 on z)"},
            "linear_acceleration_covariance": _COV,
        },
        "required": ["header", "angular_velocity", "linear_acceleration"],
    },
    "sensor_msgs/msg/MagneticField": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "sensor_msgs/msg/MagneticField",
        "description": "Magnetometer sample as JSON: ROS 2 sensor_msgs/msg/MagneticField fields",
        "type": "object",
        "properties": {
            "header": _HEADER,
            "magnetic_field": {**_VEC3, "description": "tesla, body frame"},
            "magnetic_field_covariance": _COV,
        },
        "required": ["header", "magnetic_field"],
    },
}

_FLU_SIGN = np.diag(C_FRD_FLU).copy()  # C_FRD_FLU is diagonal: v_frd = v_flu * sign
_Q_NED_ENU = Q_ENU_NED * np.array([1.0, -1.0, -1.0, -1.0])
_Q_FLU_FRD = Q_FRD_FLU * np.array([1.0, -1.0, -1.0, -1.0])
_TESLA_TO_UT = 1e6
_NS = 1_000_000_000
_INT64_MAX = 2**63 - 1
_PATH_CHARS = 1000  # longest path (or reason) printed whole in a message

#: Expansion limits, checked before anything is allocated: no chunk may declare more than
#: MAX_CHUNK_BYTES uncompressed, nor (above SMALL_CHUNK_BYTES) more than MAX_CHUNK_RATIO times its
#: compressed size. Sensor data compress 3–50×; zeros 250× (lz4) to 30,000× (zstd); a chunk
#: with one black camera frame and a few IMU messages can exceed 1000× and stays below 16 MiB.
MAX_CHUNK_BYTES = 256 << 20
#: Largest record loaded into memory (a chunk of MAX_CHUNK_BYTES that does not compress, plus its
#: header); a larger one (an attachment, or a damaged length) is stepped over and counted.
MAX_RECORD_BYTES = MAX_CHUNK_BYTES + (1 << 20)
MAX_CHUNK_RATIO = 1000
SMALL_CHUNK_BYTES = 16 << 20

_OPNAMES = {1: "Header", 2: "Footer", 3: "Schema", 4: "Channel", 5: "Message", 6: "Chunk",
            7: "MessageIndex", 8: "ChunkIndex", 9: "Attachment", 10: "AttachmentIndex",
            11: "Statistics", 12: "Metadata", 13: "MetadataIndex", 14: "SummaryOffset", 15: "DataEnd"}

#: Per-message losses counted by the decoders (report.skipped; each is one message).
_MESSAGE_LOSSES = ("undecodable message", "invalid time stamp")

_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_REC_HEAD = struct.Struct("<BQ")


def looks_like_mcap(head: bytes) -> bool:
    """True if `head` (the first bytes of a file) starts with the MCAP magic."""
    return head[:8] == MCAP_MAGIC


# --------------------------------------------------------------------------------------------
# Channel roles
# --------------------------------------------------------------------------------------------


@dataclass
class ChannelInfo:
    """What the walker knows about one channel."""

    id: int
    topic: str
    message_encoding: str
    schema_id: int
    schema_name: str = ""
    schema_encoding: str = ""
    role: str | None = None  # "imu", "mag" or None
    messages: int = 0
    first_log_ns: int | None = None
    last_log_ns: int | None = None
    metadata: dict[str, str] = field(default_factory=dict)

    def describe(self) -> str:
        """'topic (schema, encoding, N msgs)', with the file's text escaped for printing."""
        schema = printable(self.schema_name) if self.schema_name else "no schema"
        enc = printable(self.message_encoding) if self.message_encoding else "no encoding"
        return f"{printable(self.topic)} ({schema}, {enc}, {self.messages} msgs)"


def _proto_role(schema_name: str, data: bytes) -> str | None:
    """'imu' / 'mag' if the protobuf type `schema_name` has the fields attlog reads, else None."""
    try:
        from google.protobuf.descriptor_pb2 import FileDescriptorSet

        fds = FileDescriptorSet.FromString(data)
    except Exception:  # noqa: BLE001 - any parse failure means "not recognised"
        return None
    for fd in fds.file:
        pkg = fd.package
        stack = [(f"{pkg}." if pkg else "", m) for m in fd.message_type]
        while stack:
            prefix, msg = stack.pop()
            full = prefix + msg.name
            if full == schema_name:
                names = {f.name for f in msg.field}
                if {"angular_velocity", "linear_acceleration"} <= names:
                    return "imu"
                if "magnetic_field" in names:
                    return "mag"
                return None
            stack.extend((full + ".", m) for m in msg.nested_type)
    return None


def channel_role(message_encoding: str, schema_name: str, schema_encoding: str, schema_data: bytes) -> str | None:
    """Role of a channel from its encodings and schema: "imu", "mag" or None (not a sensor)."""
    if message_encoding == "protobuf" and schema_encoding == "protobuf":
        return _proto_role(schema_name, schema_data)
    if message_encoding in ("cdr", "json"):
        if schema_name in IMU_SCHEMA_NAMES:
            return "imu"
        if schema_name in MAG_SCHEMA_NAMES:
            return "mag"
    return None


# --------------------------------------------------------------------------------------------
# Decoders: payloads → columns
# --------------------------------------------------------------------------------------------

_NAN4 = (np.nan, np.nan, np.nan, np.nan)


class _Columns:
    """Decoded columns of one stream, appended batch by batch (numpy arrays, never payloads).

    imu: vals (n, 6) omega xyz, accel xyz as in the message; quat (n, 4) w x y z or NaN rows;
    flags per message: gyro / accel absent (covariance[0] == −1). mag: vals (n, 3) tesla."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.t_ns: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.quat: list[np.ndarray | None] = []
        self.n_quat = 0
        self.n = 0
        self.frame_ids: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()

    def add(self, t_ns: np.ndarray | None, log_ns: np.ndarray, vals: np.ndarray, quat: np.ndarray | None) -> None:
        """Append a batch; rows whose time (t_ns, else log_ns) is negative (invalid) are counted and dropped."""
        t = log_ns if t_ns is None else t_ns
        bad = t < 0
        if bad.any():
            self.counts["invalid time stamp"] += int(np.count_nonzero(bad))
            ok = ~bad
            t, vals, quat = t[ok], vals[ok], None if quat is None else quat[ok]
        n = t.shape[0]
        if n == 0:
            return
        self.t_ns.append(t)
        self.vals.append(vals)
        if quat is not None:
            valid = np.isfinite(quat).all(axis=1) & (np.abs(quat).sum(axis=1) > 0)
            k = int(np.count_nonzero(valid))
            if k:
                q = quat.copy()
                q[~valid] = np.nan
                self.quat.append(q)
                self.n_quat += k
            else:
                self.quat.append(None)
        else:
            self.quat.append(None)
        self.n += n


def _stamp_ns(sec: Any, nanosec: Any) -> int:
    """A (sec, nanosec) stamp in integer ns; −1 for no valid time (negative, nanosec ≥ 1e9, ≥ 2**63 ns)."""
    try:
        s, n = int(sec), int(nanosec)
    except (TypeError, ValueError, OverflowError):
        return -1
    if s < 0 or not 0 <= n < _NS:
        return -1
    t = s * _NS + n
    return t if t <= _INT64_MAX else -1


def _stamps_ns(sec: np.ndarray, nanosec: np.ndarray) -> np.ndarray:
    """_stamp_ns on int64 arrays of 32-bit fields (no overflow possible): −1 where invalid."""
    t = sec * _NS + nanosec
    bad = (sec < 0) | (nanosec >= _NS)
    if bad.any():
        t[bad] = -1
    return t


def _log_ns(values: Any) -> np.ndarray:
    """MCAP log times (uint64) as int64; times ≥ 2**63, which no clock gives, become negative (invalid)."""
    if isinstance(values, np.ndarray):
        return values
    return np.array(values, np.uint64).view(np.int64)


def _xyz(v: Any) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _num(v: Any) -> float:
    return np.nan if v is None else float(v)


def _jxyz(d: Any) -> tuple[float, float, float]:
    return (_num(d["x"]), _num(d["y"]), _num(d["z"]))


def _cov0(cov: Any) -> float:
    try:
        return _num(cov[0])
    except (IndexError, TypeError, KeyError):
        return 0.0


class _Decoder:
    """Turns the payloads of one channel into columns. Subclasses decode one message at a time
    (`one`); the CDR fast path overrides `batch`."""

    #: exceptions that mean "this message cannot be decoded" (counted, not raised)
    errors: tuple[type[BaseException], ...] = (ValueError, KeyError, TypeError, AttributeError, IndexError,
                                               struct.error, UnicodeDecodeError, RuntimeError, OverflowError)

    def __init__(self, kind: str, use_header: bool) -> None:
        self.kind = kind
        self.use_header = use_header
        self.generic = 0
        self.fast = 0

    def one(self, data: bytes) -> tuple[int | None, tuple, tuple | None, str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def batch(self, payloads: list[bytes], log_ns: np.ndarray, cols: _Columns) -> None:
        n = len(payloads)
        stamps = np.zeros(n, np.int64)
        have_stamp = np.zeros(n, bool)
        width = 6 if self.kind == "imu" else 3
        vals = np.full((n, width), np.nan)
        quat = np.full((n, 4), np.nan) if self.kind == "imu" else None
        keep = np.ones(n, bool)
        for i, data in enumerate(payloads):
            try:
                stamp, v, q, frame_id = self.one(data)
            except self.errors:
                keep[i] = False
                continue
            if stamp is not None:
                stamps[i] = stamp
                have_stamp[i] = True
            vals[i] = v
            if quat is not None and q is not None:
                quat[i] = q
            cols.frame_ids[frame_id] += 1
        self.generic += int(np.count_nonzero(keep))
        bad = n - int(np.count_nonzero(keep))
        if bad:
            cols.counts["undecodable message"] += bad
        t_ns = None
        if self.use_header:
            missing = keep & ~have_stamp
            if missing.any():
                cols.counts["no header stamp (log_time used)"] += int(np.count_nonzero(missing))
                stamps[missing] = log_ns[missing]
            t_ns = stamps[keep]
        cols.add(t_ns, log_ns[keep], vals[keep], None if quat is None else quat[keep])


def _apply_cov(v: list[float], gcov: float, acov: float) -> list[float]:
    if gcov == -1.0:
        v[0] = v[1] = v[2] = np.nan
    if acov == -1.0:
        v[3] = v[4] = v[5] = np.nan
    return v


class _RosDecoder(_Decoder):
    """mcap_ros2's generic CDR decoder (any ros2msg schema with the sensor_msgs field names)."""

    def __init__(self, kind: str, use_header: bool, fn: Callable[[bytes], Any]) -> None:
        super().__init__(kind, use_header)
        self.fn = fn

    def one(self, data: bytes):
        m = self.fn(data)
        h = m.header
        stamp = _stamp_ns(h.stamp.sec, h.stamp.nanosec)
        if self.kind == "mag":
            return stamp, _xyz(m.magnetic_field), None, h.frame_id
        v = _apply_cov([*_xyz(m.angular_velocity), *_xyz(m.linear_acceleration)],
                       _cov0(m.angular_velocity_covariance), _cov0(m.linear_acceleration_covariance))
        o = m.orientation
        q = None if _cov0(m.orientation_covariance) == -1.0 else (float(o.w), float(o.x), float(o.y), float(o.z))
        return stamp, v, q, h.frame_id


class _FastRosDecoder(_RosDecoder):
    """ros_cdr's numpy batch decoder for the payloads it takes; the generic decoder for the rest."""

    def __init__(self, kind: str, use_header: bool, fn: Callable[[bytes], Any], layout: ros_cdr.FastLayout) -> None:
        super().__init__(kind, use_header, fn)
        self.layout = layout

    def rows(self, rows: np.ndarray, log_ns: np.ndarray, cols: _Columns) -> np.ndarray:
        """Decode a (n, L) batch; returns the mask of rows left for the generic decoder."""
        ok, f, ids = ros_cdr.decode_batch(rows, self.layout)
        k = int(np.count_nonzero(ok))
        if k == 0:
            return ~ok
        self.fast += k
        stamps = _stamps_ns(f["sec"], f["nanosec"]) if self.use_header else None
        codes = np.bincount(f["frame_id_code"], minlength=len(ids))
        for i, c in enumerate(codes):
            if c:
                cols.frame_ids[ids[i]] += int(c)
        lt = log_ns[ok]
        if self.kind == "mag":
            cols.add(stamps, lt, f["magnetic_field"], None)
            return ~ok
        vals = np.concatenate([f["angular_velocity"], f["linear_acceleration"]], axis=1)
        gabs = f["angular_velocity_covariance"][:, 0] == -1.0
        aabs = f["linear_acceleration_covariance"][:, 0] == -1.0
        if gabs.any():
            vals[gabs, :3] = np.nan
        if aabs.any():
            vals[aabs, 3:] = np.nan
        o = f["orientation"]  # x y z w
        quat = None
        oabs = f["orientation_covariance"][:, 0] == -1.0
        if not oabs.all():
            quat = np.ascontiguousarray(o[:, [3, 0, 1, 2]])
            quat[oabs] = np.nan
        cols.add(stamps, lt, vals, quat)
        return ~ok


class _JsonDecoder(_Decoder):
    def one(self, data: bytes):
        d = json.loads(data)
        h = d.get("header") or {}
        st = h.get("stamp")
        stamp = None
        if isinstance(st, dict) and "sec" in st:
            stamp = _stamp_ns(st["sec"], st.get("nanosec", st.get("nsec", 0)))
        frame_id = str(h.get("frame_id", ""))
        if self.kind == "mag":
            return stamp, _jxyz(d["magnetic_field"]), None, frame_id
        v = _apply_cov([*_jxyz(d["angular_velocity"]), *_jxyz(d["linear_acceleration"])],
                       _cov0(d.get("angular_velocity_covariance")), _cov0(d.get("linear_acceleration_covariance")))
        o = d.get("orientation")
        q = None
        if isinstance(o, dict) and _cov0(d.get("orientation_covariance")) != -1.0:
            q = (_num(o.get("w")), _num(o.get("x")), _num(o.get("y")), _num(o.get("z")))
        return stamp, v, q, frame_id


class _ProtoDecoder(_Decoder):
    def __init__(self, kind: str, use_header: bool, fn: Callable[[bytes], Any]) -> None:
        super().__init__(kind, use_header)
        self.fn = fn
        try:
            from google.protobuf.message import DecodeError

            self.errors = (*_Decoder.errors, DecodeError)
        except ImportError:  # pragma: no cover - protobuf is a dependency
            pass

    @staticmethod
    def _has(m: Any, name: str) -> bool:
        try:
            return bool(m.HasField(name))
        except ValueError:  # repeated or scalar field
            return True

    def one(self, data: bytes):
        m = self.fn(data)
        fields = m.DESCRIPTOR.fields_by_name
        stamp = None
        frame_id = ""
        if "timestamp" in fields and self._has(m, "timestamp"):
            ts = m.timestamp
            stamp = _stamp_ns(ts.seconds, ts.nanos)
        elif "header" in fields and self._has(m, "header"):
            h = m.header
            st = h.stamp
            sec = st.sec if hasattr(st, "sec") else st.seconds
            nsec = next((getattr(st, k) for k in ("nanosec", "nanos", "nsec") if hasattr(st, k)), 0)
            stamp = _stamp_ns(sec, nsec)
            frame_id = getattr(h, "frame_id", "")
        if "frame_id" in fields:
            frame_id = m.frame_id
        if self.kind == "mag":
            return stamp, _xyz(m.magnetic_field), None, frame_id
        gcov = _cov0(m.angular_velocity_covariance) if "angular_velocity_covariance" in fields else 0.0
        acov = _cov0(m.linear_acceleration_covariance) if "linear_acceleration_covariance" in fields else 0.0
        v = _apply_cov([*_xyz(m.angular_velocity), *_xyz(m.linear_acceleration)], gcov, acov)
        q = None
        if "orientation" in fields and self._has(m, "orientation"):
            ocov = _cov0(m.orientation_covariance) if "orientation_covariance" in fields else 0.0
            if ocov != -1.0:
                o = m.orientation
                q = (float(o.w), float(o.x), float(o.y), float(o.z))
        return stamp, v, q, frame_id


def _make_decoder(info: ChannelInfo, schema: Any, kind: str, use_header: bool) -> _Decoder:
    """The decoder of a sensor channel; LogFormatError (file text escaped) when it has none."""
    enc = info.message_encoding
    topic = f"topic {printable(info.topic)}"
    name = printable(repr(schema.name)) if schema is not None else ""
    if enc == "json":
        return _JsonDecoder(kind, use_header)
    if enc == "cdr":
        if schema is None or schema.encoding != "ros2msg":
            raise LogFormatError(f"{topic}: CDR channel without a ros2msg schema cannot be decoded")
        from mcap_ros2.decoder import DecoderFactory

        try:
            fn = DecoderFactory().decoder_for("cdr", schema)
        except Exception as exc:  # noqa: BLE001 - mcap_ros2 raises several types for bad text
            raise LogFormatError(f"{topic}: cannot parse its ros2msg schema {name}: {printable(exc)}") from None
        if fn is None:
            raise LogFormatError(f"{topic}: no ROS 2 decoder for schema {name}")
        layout = ros_cdr.fast_layout(schema.name, schema.data.decode("utf-8", "replace"))
        if layout is not None and layout.kind == kind:
            return _FastRosDecoder(kind, use_header, fn, layout)
        return _RosDecoder(kind, use_header, fn)
    if enc == "protobuf":
        if schema is None or schema.encoding != "protobuf":
            raise LogFormatError(f"{topic}: protobuf channel without a protobuf schema")
        from mcap_protobuf.decoder import DecoderFactory as ProtoFactory

        try:
            fn = ProtoFactory().decoder_for("protobuf", schema)
        except Exception as exc:  # noqa: BLE001
            raise LogFormatError(f"{topic}: cannot load protobuf schema {name}: {printable(exc)}") from None
        if fn is None:
            raise LogFormatError(f"{topic}: no protobuf decoder for schema {name}")
        return _ProtoDecoder(kind, use_header, fn)
    raise LogFormatError(f"{topic}: message encoding {printable(repr(enc))} is not read by attlog "
                         "(cdr, json, protobuf)")


class _Sink:
    """Messages of one selected channel: gathered per chunk, decoded per batch."""

    def __init__(self, decoder: _Decoder, kind: str) -> None:
        self.decoder = decoder
        self.cols = _Columns(kind)
        self.pending: list[bytes] = []
        self.pending_log: list[int] = []

    def take_chunk(self, buf: bytes, log_ns: Any, offsets: Any, lengths: Any) -> None:
        """Decode the messages at `offsets` / `lengths` of `buf` (log times uint64, or int64 with −1 invalid)."""
        n = len(offsets)
        if n == 0:
            return
        lt = _log_ns(log_ns)
        dec = self.decoder
        if isinstance(dec, _FastRosDecoder):
            offs = np.asarray(offsets, np.int64)
            lens = np.asarray(lengths, np.int64)
            arr = np.frombuffer(buf, np.uint8)
            rest = np.zeros(n, bool)
            for length in np.unique(lens):
                sel = np.flatnonzero(lens == length)
                o = offs[sel]
                length = int(length)
                if sel.size > 1 and np.all(np.diff(o) == o[1] - o[0]) and o[1] > o[0]:
                    stride = int(o[1] - o[0])
                    rows = np.lib.stride_tricks.as_strided(arr[int(o[0]):], shape=(sel.size, length),
                                                           strides=(stride, 1), writeable=False)
                else:  # interleaved channels: one join of the slices (4× faster than fancy indexing)
                    mv = memoryview(buf)
                    rows = np.frombuffer(b"".join([mv[i:i + length] for i in o.tolist()]), np.uint8)
                    rows = rows.reshape(sel.size, length)
                left = dec.rows(np.ascontiguousarray(rows), lt[sel], self.cols)
                rest[sel[left]] = True
            if rest.any():
                idx = np.flatnonzero(rest)
                dec.batch([bytes(buf[offsets[i]:offsets[i] + lengths[i]]) for i in idx], lt[idx], self.cols)
            return
        offsets, lengths = np.asarray(offsets).tolist(), np.asarray(lengths).tolist()
        dec.batch([bytes(buf[o:o + k]) for o, k in zip(offsets, lengths)], lt, self.cols)

    def take_message(self, data: bytes, log_ns: int, publish_ns: int = 0, sequence: int = 0) -> None:
        self.pending.append(data)
        self.pending_log.append(log_ns)
        if len(self.pending) >= 4096:
            self.flush()

    def flush(self) -> None:
        if not self.pending:
            return
        buf = b"".join(self.pending)
        lengths = [len(p) for p in self.pending]
        offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64).tolist()
        log_ns, self.pending, self.pending_log = self.pending_log, [], []
        self.take_chunk(buf, log_ns, offsets, lengths)


# --------------------------------------------------------------------------------------------
# The walker: one pass over the records
# --------------------------------------------------------------------------------------------


@dataclass
class WalkResult:
    """What one pass over an MCAP file found (see :func:`walk_mcap`)."""

    size: int = 0
    profile: str = ""
    library: str = ""
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    schemas: dict[int, Any] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: int = 0
    chunks: int = 0
    chunk_compression: Counter = field(default_factory=Counter)
    chunk_crc: Counter = field(default_factory=Counter)  # "ok", "not recorded", "mismatch", "bad data"
    corrupt_chunks: list[tuple[int, str]] = field(default_factory=list)
    oversized_chunks: int = 0  # of corrupt_chunks: refused by the expansion limits
    messages_in_corrupt_chunks: int = 0
    messages_outside_chunks: int = 0
    unknown_channel_messages: int = 0
    invalid_log_times: int = 0  # messages whose log_time is ≥ 2**63 ns
    message_indexes: int = 0
    data_end: bool = False
    data_crc: str = "not reached"  # "ok", "not recorded", "mismatch", "not reached", "not checked"
    big_records: list[tuple[int, str, int]] = field(default_factory=list)  # (offset, record type, bytes) not loaded
    summary: bool = False
    chunk_indexes: int = 0
    statistics: Any = None
    footer: bool = False
    stopped_at: int | None = None
    stop_reason: str | None = None
    complete: bool = False

    @property
    def findings(self) -> list[str]:
        out = []
        if self.stop_reason:
            out.append(f"reading stopped at byte {self.stopped_at} of {self.size}: {self.stop_reason}")
        for off, why in self.corrupt_chunks:
            out.append(f"chunk at byte {off} skipped: {why}")
        for off, name, length in self.big_records:
            if name != "Chunk":
                out.append(f"{name} record of {length} bytes at byte {off} skipped (larger than {MAX_RECORD_BYTES})")
        if self.data_crc == "mismatch":
            out.append("data section CRC mismatch")
        if self.invalid_log_times:
            out.append(f"{self.invalid_log_times} messages with a log time beyond 2**63 ns (year 2262)")
        if self.unknown_channel_messages:
            out.append(f"{self.unknown_channel_messages} messages on channels never defined (lost with a damaged chunk?)")
        return out


class _BadChunk(Exception):
    """A chunk that cannot be read; `limit` marks one refused for its size, not for damage."""

    def __init__(self, reason: str, limit: bool = False) -> None:
        super().__init__(printable(reason))
        self.limit = limit


def chunk_limit(compressed: int) -> int:
    """Most bytes a chunk of `compressed` bytes may expand to."""
    return min(MAX_CHUNK_BYTES, max(SMALL_CHUNK_BYTES, MAX_CHUNK_RATIO * compressed))


def _check_size(declared: int, compressed: int) -> None:
    """Refuse (before allocating anything) a chunk whose declared size is beyond the limits."""
    if declared <= chunk_limit(compressed):
        return
    if declared > MAX_CHUNK_BYTES:
        why = f"above the {MAX_CHUNK_BYTES >> 20} MiB limit per chunk"
    else:
        ratio = declared / max(compressed, 1)
        why = f"{ratio:.0f} times its {compressed} compressed bytes (limit {MAX_CHUNK_RATIO})"
    raise _BadChunk(f"declares {declared} bytes uncompressed, {why}", limit=True)


def _zstd(data: bytes, size: int) -> bytes:
    """zstd data expanded to at most size + 1 bytes (one more than declared shows a lie)."""
    import zstandard

    frame = zstandard.frame_content_size(data)
    if frame > size:
        raise _BadChunk(f"zstd frame declares {frame} bytes, the chunk header {size}")
    dctx = zstandard.ZstdDecompressor()
    if frame == size:
        return dctx.decompress(data, max_output_size=size)
    with dctx.stream_reader(data, read_across_frames=True) as reader:
        return reader.read(size + 1)


def _lz4(data: bytes, size: int) -> bytes:
    """lz4 frames expanded to at most size + 1 bytes."""
    try:
        import lz4.frame
    except ImportError:
        raise _BadChunk("lz4-compressed, and the lz4 package is not installed") from None
    out: list[bytes] = [b""]
    got = 0
    rest: bytes | None = data
    while rest and got <= size:
        dec = lz4.frame.LZ4FrameDecompressor()
        part = dec.decompress(rest, max_length=size + 1 - got)
        out.append(part)
        got += len(part)
        if not dec.eof:
            if got <= size:
                raise _BadChunk("lz4 data end inside a frame")
            break
        rest = dec.unused_data
    return out[1] if len(out) == 2 else b"".join(out)


def _decompress(chunk: Any) -> bytes:
    """The chunk's records, bounded: refused when the declared size is beyond the limits, or
    when the data expand to more or fewer bytes than declared, or fail their CRC."""
    comp = chunk.compression
    size = chunk.uncompressed_size
    if comp != "":
        _check_size(size, len(chunk.data))
    try:
        if comp == "zstd":
            data = _zstd(chunk.data, size)
        elif comp == "lz4":
            data = _lz4(chunk.data, size)
        elif comp == "":
            data = chunk.data
        else:
            raise _BadChunk(f"unknown compression {comp!r}")
    except _BadChunk:
        raise
    except Exception as exc:  # noqa: BLE001 - zstd / lz4 raise their own error types
        raise _BadChunk(f"{comp} decompression failed ({exc})") from None
    if len(data) > size:
        raise _BadChunk(f"decompresses to more than the {size} bytes its header declares")
    if len(data) != size:
        raise _BadChunk(f"decompressed to {len(data)} bytes, header says {size}")
    if chunk.uncompressed_crc != 0:
        crc = zlib.crc32(data)
        if crc != chunk.uncompressed_crc:
            raise _BadChunk(f"CRC mismatch (stored {chunk.uncompressed_crc:#010x}, computed {crc:#010x})")
    return data


def _max_records(compressed: int) -> int:
    """Most records a chunk of `compressed` bytes may hold (real data take 5+ bytes a record)."""
    return 100_000 + compressed


_Messages = dict[int, tuple[array, array, array]]  # channel id → (log times, payload offsets, payload lengths)


def _split_chunk(buf: bytes, max_records: int) -> tuple[_Messages, list[tuple[int, int, bytes]]]:
    """The records of a decompressed chunk: per channel, the messages' log times, payload offsets
    and lengths; and the Schema / Channel records in order (opcode, position, body)."""
    pos, end, n = 0, len(buf), 0
    per: _Messages = {}
    defs: list[tuple[int, int, bytes]] = []
    unpack_msg = _MSG_HEAD.unpack_from
    unpack_rec = _REC_HEAD.unpack_from
    while pos < end:
        n += 1
        if n > max_records:
            raise _BadChunk(f"holds more than {max_records} records for its size", limit=True)
        if end - pos < 9:
            raise _BadChunk(f"record header cut at byte {pos} of the chunk")
        op, length = unpack_rec(buf, pos)
        body = pos + 9
        nxt = body + length
        if nxt > end:
            raise _BadChunk(f"record at byte {pos} of the chunk runs past its end")
        if op == 5:
            if length < 22:
                raise _BadChunk(f"message record at byte {pos} of the chunk too short")
            _, _, ch, _, lt, _ = unpack_msg(buf, pos)
            g = per.get(ch)
            if g is None:
                g = per[ch] = (array("Q"), array("q"), array("q"))
            g[0].append(lt)
            g[1].append(body + 22)
            g[2].append(length - 22)
        elif op == 3 or op == 4:
            defs.append((op, pos, buf[body:nxt]))
        elif op < 0x10:
            raise _BadChunk(f"{_OPNAMES.get(op, f'opcode {op:#04x}')} record at byte {pos} of the chunk "
                            "(a chunk holds Schema, Channel and Message records only)")
        pos = nxt
    return per, defs


def _read_small(cls: Any, body: bytes, pos: int) -> Any:
    """A Schema or Channel record inside a chunk; _BadChunk when it does not parse."""
    import io

    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import McapError

    try:
        return cls.read(ReadDataStream(io.BytesIO(body)))
    except (McapError, struct.error, UnicodeDecodeError, ValueError, EOFError) as exc:
        why = type(exc).__name__
        raise _BadChunk(f"damaged {cls.__name__} record at byte {pos} of the chunk ({why})") from None


def walk_mcap(path: str | os.PathLike[str], select: Callable[[ChannelInfo, Any], _Sink | None] | None = None) -> WalkResult:
    """Read an MCAP file once from start to end, validating CRCs, counting every channel's
    messages and handing the messages of the channels `select` returns a sink for to that sink.

    Never raises for damage after the magic: a truncated file or a damaged record ends the walk
    (stopped_at / stop_reason); a damaged chunk is skipped and listed. Raises LogFormatError for a
    missing file or one that does not start with the MCAP magic."""
    from mcap.exceptions import EndOfFile, InvalidMagic, McapError, RecordLengthLimitExceeded
    from mcap.records import (
        Attachment, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message, MessageIndex, Metadata,
        Schema, Statistics,
    )
    from mcap.stream_reader import CRCValidationError, StreamReader

    label = printable(path, _PATH_CHARS)
    p = Path(path)
    try:
        fh: IO[bytes] = open(p, "rb")
    except FileNotFoundError:
        raise LogFormatError(f"{label}: no such file") from None
    except OSError as exc:
        raise LogFormatError(f"{label}: cannot read: {printable(exc.strerror or exc)}") from None
    res = WalkResult()
    sinks: dict[int, _Sink | None] = {}
    with fh:
        res.size = os.fstat(fh.fileno()).st_size
        head = fh.read(8)
        if not head:
            raise LogFormatError(f"{label}: empty file")
        if not looks_like_mcap(head):
            raise LogFormatError(f"{label}: not an MCAP file (no MCAP magic)")
        fh.seek(0)
        records = StreamReader(fh, emit_chunks=True, validate_crcs=True,
                               record_size_limit=max(min(res.size, MAX_RECORD_BYTES), 1)).records
        pending_bad_index = False
        restarted = False  # after a record too large to load was stepped over (no data-section CRC then)

        def register_channel(ch: Any) -> None:
            if ch.id in res.channels:
                return
            schema = res.schemas.get(ch.schema_id)
            info = ChannelInfo(ch.id, ch.topic, ch.message_encoding, ch.schema_id, metadata=dict(ch.metadata))
            if schema is not None:
                info.schema_name, info.schema_encoding = schema.name, schema.encoding
                info.role = channel_role(ch.message_encoding, schema.name, schema.encoding, schema.data)
            res.channels[ch.id] = info
            sinks[ch.id] = select(info, schema) if select is not None else None

        def note(info: ChannelInfo, lt: np.ndarray) -> None:
            """Count a channel's messages, widen its log-time span (times ≥ 2**63, negative here, left out)."""
            info.messages += lt.size
            ok = lt[lt >= 0]
            res.invalid_log_times += lt.size - ok.size
            if ok.size == 0:
                return
            lo, hi = int(ok.min()), int(ok.max())
            info.first_log_ns = lo if info.first_log_ns is None else min(info.first_log_ns, lo)
            info.last_log_ns = hi if info.last_log_ns is None else max(info.last_log_ns, hi)

        def walk_chunk(buf: bytes, compressed: int) -> None:
            """Records inside a decompressed chunk; messages handed over per channel."""
            per, defs = _split_chunk(buf, _max_records(compressed) if compressed else len(buf))
            for op, pos, body in defs:
                if op == 3:
                    s = _read_small(Schema, body, pos)
                    res.schemas.setdefault(s.id, s)
                else:
                    register_channel(_read_small(Channel, body, pos))
            for ch, (lts, offs, lens) in per.items():
                info = res.channels.get(ch)
                if info is None:
                    res.unknown_channel_messages += len(lts)
                    continue
                lt = np.frombuffer(lts, np.uint64).view(np.int64)
                note(info, lt)
                sink = sinks.get(ch)
                if sink is not None:
                    sink.take_chunk(buf, lt, np.frombuffer(offs, np.int64), np.frombuffer(lens, np.int64))

        while True:
            pos = fh.tell()
            try:
                rec = next(records)
            except StopIteration:
                res.complete = True
                break
            except InvalidMagic:
                if res.footer:
                    res.stop_reason = "the closing MCAP magic is missing or damaged"
                else:
                    res.stop_reason = "damaged magic"
                res.stopped_at = pos
                break
            except CRCValidationError as exc:
                # only the DataEnd check raises here (chunks are emitted and checked below)
                res.data_crc = "mismatch"
                res.data_end = True
                res.stopped_at = pos
                res.stop_reason = f"data section CRC mismatch ({printable(exc)}); summary section not read"
                break
            except RecordLengthLimitExceeded as exc:
                big = _step_over(fh, pos, res.size)
                if big is None:
                    res.stopped_at = pos
                    res.stop_reason = printable(_diagnose(fh, pos, res.size, exc, res.footer), _PATH_CHARS)
                    break
                _note_big_record(res, pos, *big)
                pending_bad_index = big[0] == 6
                records = StreamReader(fh, skip_magic=True, emit_chunks=True, validate_crcs=True,
                                       record_size_limit=MAX_RECORD_BYTES).records
                restarted = True
                continue
            except (EndOfFile, struct.error, McapError, UnicodeDecodeError,
                    ValueError, KeyError, OverflowError, MemoryError) as exc:
                res.stopped_at = pos
                res.stop_reason = printable(_diagnose(fh, pos, res.size, exc, res.footer), _PATH_CHARS)
                break
            if isinstance(rec, Chunk):
                res.chunks += 1
                res.chunk_compression[rec.compression or "none"] += 1
                try:
                    buf = _decompress(rec)
                    res.chunk_crc["ok" if rec.uncompressed_crc else "not recorded"] += 1
                    walk_chunk(buf, len(rec.data) if rec.compression else 0)
                    pending_bad_index = False
                except _BadChunk as exc:
                    kind = "too large" if exc.limit else "mismatch" if "CRC" in str(exc) else "bad data"
                    res.chunk_crc[kind] += 1
                    res.corrupt_chunks.append((pos, str(exc)))
                    res.oversized_chunks += exc.limit
                    pending_bad_index = True
                buf = b""
            elif isinstance(rec, MessageIndex):
                res.message_indexes += 1
                if pending_bad_index:
                    res.messages_in_corrupt_chunks += len(rec.records)
            elif isinstance(rec, Message):
                res.messages_outside_chunks += 1
                info = res.channels.get(rec.channel_id)
                if info is None:
                    res.unknown_channel_messages += 1
                    continue
                note(info, _log_ns([rec.log_time]))
                sink = sinks.get(rec.channel_id)
                if sink is not None:
                    sink.take_message(rec.data, rec.log_time, rec.publish_time, rec.sequence)
            elif isinstance(rec, Schema):
                res.schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Channel):
                register_channel(rec)
            elif isinstance(rec, Header):
                res.profile, res.library = rec.profile, rec.library
            elif isinstance(rec, Metadata):
                res.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                res.attachments += 1
            elif isinstance(rec, DataEnd):
                res.data_end = True
                res.data_crc = "not checked" if restarted else "ok" if rec.data_section_crc else "not recorded"
                res.summary = True  # provisional: the footer says whether a summary exists
            elif isinstance(rec, ChunkIndex):
                res.chunk_indexes += 1
            elif isinstance(rec, Statistics):
                res.statistics = rec
            elif isinstance(rec, Footer):
                res.footer = True
                res.summary = rec.summary_start != 0
            if not isinstance(rec, (Chunk, MessageIndex)):
                pending_bad_index = False
        for sink in sinks.values():
            if sink is not None:
                sink.flush()
    if not res.footer:
        res.summary = False
    return res


def _step_over(fh: IO[bytes], pos: int, size: int) -> tuple[int, int] | None:
    """(opcode, length) of the record at `pos`, with the file moved past it; None if it runs past the end."""
    fh.seek(pos)
    head = fh.read(9)
    if len(head) < 9:
        return None
    op, length = _REC_HEAD.unpack(head)
    if pos + 9 + length > size:
        return None
    fh.seek(pos + 9 + length)
    return op, length


def _note_big_record(res: WalkResult, pos: int, op: int, length: int) -> None:
    """Count a record that was stepped over for its size (a chunk is counted as refused)."""
    name = _OPNAMES.get(op, f"opcode {op:#04x}")
    res.big_records.append((pos, name, length))
    if op == 6:
        res.chunks += 1
        res.chunk_crc["too large"] += 1
        res.corrupt_chunks.append((pos, f"record of {length} bytes, larger than {MAX_RECORD_BYTES}"))
        res.oversized_chunks += 1
    elif op == 9:
        res.attachments += 1


def _diagnose(fh: IO[bytes], pos: int, size: int, exc: BaseException, after_footer: bool) -> str:
    """Why reading stopped at byte `pos`, in words."""
    if after_footer:
        return "the file ends before the closing MCAP magic (truncated)"
    fh.seek(pos)
    head = fh.read(9)
    if len(head) == 0:
        return "the file ends without a footer (truncated or still being written)"
    if len(head) < 9:
        return f"the file ends inside a record header (truncated; {size - pos} bytes left)"
    op, length = _REC_HEAD.unpack(head)
    name = _OPNAMES.get(op, f"opcode {op:#04x}")
    if pos + 9 + length > size:
        return (f"{name} record of {length} bytes runs past the end of the file "
                f"({size - pos - 9} bytes left): truncated")
    return f"damaged {name} record ({type(exc).__name__}: {exc})" if str(exc) else f"damaged {name} record"


# --------------------------------------------------------------------------------------------
# read_mcap_log
# --------------------------------------------------------------------------------------------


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
        from attlog.geometry.quaternion import quat_multiply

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


def _choose(res: WalkResult, role: str, topic: str | None, label: str) -> ChannelInfo | None:
    if topic is not None:
        found = [c for c in res.channels.values() if c.topic == topic]
        if not found:
            raise LogFormatError(f"{label}: no topic {printable(repr(topic))}; {_topics_line(res.channels)}")
        return found[0]
    cands = [c for c in res.channels.values() if c.role == role]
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
    if time not in ("header", "log"):
        raise LogFormatError(f"{label}: time must be 'header' or 'log', got {time!r}")
    frame = "flu" if frame is None else str(frame).lower()
    if frame not in ("flu", "frd"):
        raise LogFormatError(f"{label}: frame must be 'flu' (ROS) or 'frd', got {frame!r}")
    use_header = time == "header"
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
        elif info.role == "imu" and imu_topic is None:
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

    counts: Counter[str] = Counter()
    skipped: Counter[str] = Counter()
    for s in (imu_sink, mag_sink):
        if s is None:
            continue
        for k, v in s.cols.counts.items():
            (skipped if k in _MESSAGE_LOSSES else counts)[k] += v
        counts[f"{s.cols.kind} messages (fast CDR path)"] += s.decoder.fast
        counts[f"{s.cols.kind} messages (generic decoder)"] += s.decoder.generic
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

    t_imu, (omega, f), q_imu = _sorted_stream(imu_sink.cols, label, imu_ch.topic, counts, skipped, use_header)
    if t_imu.size < 2:
        lost = ", ".join(f"{k}: {v}" for k, v in skipped.items() if v)
        raise LogFormatError(f"{label}: {t_imu.size} IMU samples on {printable(imu_ch.topic)}"
                             f"{f' ({lost})' if lost else ''}; at least 2 are needed{why}")
    t_mag = m_b = None
    if mag_sink is not None:
        t_mag, (m_b,), _ = _sorted_stream(mag_sink.cols, label, mag_ch.topic, counts, skipped, use_header)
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


# --------------------------------------------------------------------------------------------
# mcap_info
# --------------------------------------------------------------------------------------------


def mcap_info(path: str) -> dict[str, Any]:
    """Everything `attlog info` shows about an MCAP file, from one validating pass: channels
    (topic, encodings, schema, role, message count, rate, time span), schemas, totals, chunk
    compression and CRC results, data-section CRC, whether a summary / index / statistics are
    present (and whether the statistics agree with the messages counted), metadata, and where
    and why reading stopped for a truncated or damaged file. Times are integer ns (log_time)."""
    res = walk_mcap(path)
    chans = []
    total = 0
    lo = hi = None
    for c in sorted(res.channels.values(), key=lambda c: c.id):
        span = None
        rate = None
        if c.first_log_ns is not None and c.last_log_ns is not None:
            span = (c.last_log_ns - c.first_log_ns) / 1e9
            rate = (c.messages - 1) / span if span > 0 and c.messages > 1 else None
            lo = c.first_log_ns if lo is None else min(lo, c.first_log_ns)
            hi = c.last_log_ns if hi is None else max(hi, c.last_log_ns)
        total += c.messages
        chans.append({
            "id": c.id, "topic": c.topic, "message_encoding": c.message_encoding,
            "schema": c.schema_name, "schema_encoding": c.schema_encoding, "role": c.role,
            "messages": c.messages, "first_log_ns": c.first_log_ns, "last_log_ns": c.last_log_ns,
            "duration_s": span, "rate_hz": rate,
        })
    stats = None
    stats_match = None
    if res.statistics is not None:
        s = res.statistics
        stats = {"message_count": s.message_count, "channel_count": s.channel_count, "chunk_count": s.chunk_count,
                 "schema_count": s.schema_count, "metadata_count": s.metadata_count,
                 "attachment_count": s.attachment_count, "message_start_time": s.message_start_time,
                 "message_end_time": s.message_end_time,
                 "channel_message_counts": {int(k): int(v) for k, v in s.channel_message_counts.items()}}
        stats_match = (s.message_count == total and all(
            res.channels[k].messages == v for k, v in s.channel_message_counts.items() if k in res.channels))
    return {
        "path": str(path),
        "format": "mcap",
        "size_bytes": res.size,
        "profile": res.profile,
        "library": res.library,
        "channels": chans,
        "schemas": [{"id": s.id, "name": s.name, "encoding": s.encoding, "bytes": len(s.data)}
                    for s in sorted(res.schemas.values(), key=lambda s: s.id)],
        "messages": total,
        "start_ns": lo,
        "end_ns": hi,
        "duration_s": (hi - lo) / 1e9 if lo is not None and hi is not None else None,
        "chunks": res.chunks,
        "chunk_compression": dict(res.chunk_compression),
        "chunk_crc": dict(res.chunk_crc),
        "corrupt_chunks": [{"offset": o, "reason": r} for o, r in res.corrupt_chunks],
        "messages_in_corrupt_chunks": res.messages_in_corrupt_chunks,
        "messages_outside_chunks": res.messages_outside_chunks,
        "data_section_crc": res.data_crc,
        "summary": res.summary,
        "indexed": res.summary and res.chunk_indexes > 0 and res.message_indexes > 0,
        "chunk_indexes": res.chunk_indexes,
        "message_indexes": res.message_indexes,
        "statistics": stats,
        "statistics_match": stats_match,
        "metadata": res.metadata,
        "attachments": res.attachments,
        "complete": res.complete and res.footer,
        "truncated": bool(res.stop_reason) and "truncated" in (res.stop_reason or ""),
        "stopped_at": res.stopped_at,
        "stop_reason": res.stop_reason,
        "findings": res.findings,
    }
