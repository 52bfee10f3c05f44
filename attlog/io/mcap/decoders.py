"""MCAP message decoders (docs/mcap.md): payloads of the IMU and magnetometer channels → columns.

* ``sensor_msgs/msg/Imu`` and ``sensor_msgs/msg/MagneticField`` in ROS 2 CDR: a fixed-layout
  numpy batch decoder (:mod:`attlog.io.mcap.ros_cdr`, tested bit-identical to mcap_ros2), with
  mcap_ros2's generic decoder for anything it does not take;
* the same content as JSON (message encoding ``json``; fields in :data:`JSON_SCHEMAS`, shipped as
  ``attlog/data/imu_json_schema.json``);
* protobuf messages (via mcap_protobuf) whose type has ``angular_velocity`` and
  ``linear_acceleration`` (x, y, z) fields, or ``magnetic_field``; time from a foxglove-style
  ``timestamp`` (google.protobuf.Timestamp) or a ROS-style ``header.stamp``.

A :class:`_Sink` gathers one selected channel's messages (from attlog.io.mcap.records.walk_mcap)
and decodes them per chunk into :class:`_Columns`; messages that cannot be decoded, or whose
time is no valid time, are counted (_MESSAGE_LOSSES).
"""
from __future__ import annotations

import json
import struct
from collections import Counter
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from ...errors import LogFormatError
from ..text import printable
from . import ros_cdr
from .records import ChannelInfo, _log_ns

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

_NS = 1_000_000_000
_INT64_MAX = 2**63 - 1

#: Per-message losses counted by the decoders (report.skipped; each is one message).
_MESSAGE_LOSSES = ("undecodable message", "invalid time stamp")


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

    def decode_batch(self, rows: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray], list[str]]:
        """ros_cdr.decode_batch of equal-length payloads (another serialization overrides it:
        the ROS 1 bag reader, attlog.io.rosbag)."""
        return ros_cdr.decode_batch(rows, self.layout)

    def rows(self, rows: np.ndarray, log_ns: np.ndarray, cols: _Columns) -> np.ndarray:
        """Decode a (n, L) batch; returns the mask of rows left for the generic decoder."""
        ok, f, ids = self.decode_batch(rows)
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
            from google.protobuf.message import DecodeError  # protobuf: only for protobuf channels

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
        from mcap_ros2.decoder import DecoderFactory  # mcap_ros2: only for CDR channels (start-up)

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
        from mcap_protobuf.decoder import DecoderFactory as ProtoFactory  # only for protobuf channels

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


def sink_counts(sinks: Iterable["_Sink | None"]) -> tuple[Counter[str], Counter[str]]:
    """The read report of the IMU and magnetometer sinks: (counts, skipped), each sink's message
    losses (_MESSAGE_LOSSES) skipped, the rest counted, with how many messages each decoder path
    took."""
    counts: Counter[str] = Counter()
    skipped: Counter[str] = Counter()
    for s in sinks:
        if s is None:
            continue
        for k, v in s.cols.counts.items():
            (skipped if k in _MESSAGE_LOSSES else counts)[k] += v
        counts[f"{s.cols.kind} messages (fast CDR path)"] += s.decoder.fast
        counts[f"{s.cols.kind} messages (generic decoder)"] += s.decoder.generic
    return counts, skipped
