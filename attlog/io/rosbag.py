"""ROS bags (docs/formats.md, "ROS bags"): rosbag2 SQLite files (``.db3``) and ROS 1 bags
(``.bag``), read with the rosbags library → ImuLog, as the MCAP reader reads ROS 2 recordings.

The topics are chosen as for MCAP (``imu_topic`` / ``mag_topic``, else the one topic of type
``sensor_msgs/msg/Imu`` / ``sensor_msgs/msg/MagneticField``; several of a kind: choose one), and
their messages go through the MCAP reader's decoders and conversion (attlog.io.mcap.decoders,
attlog.io.mcap.reader.ros_streams): FLU body / ENU world turned into FRD / NED (``frame="frd"``:
already FRD / NED), tesla → µT, header.stamp as the time (``time="log"``: the bag's receive
time), the IMU orientation as the reference where it is given.

* rosbag2 ``.db3``: CDR payloads, decoded by the numpy fast path of attlog.io.mcap.ros_cdr
  (mcap_ros2's generic decoder for payloads it does not take). The message definitions are
  sensor_msgs' (ros_cdr.IMU_MSGDEF / MAG_MSGDEF): the bag needs none of its own.
* ROS 1 ``.bag``: ROS 1 serialization (packed, no alignment; Header has a seq field and no NUL
  after frame_id), decoded by the numpy batch decoder here (:func:`decode_ros1_batch`), rosbags'
  deserializer for anything it does not take.

rosbags raises on damaged files (a cut ROS 1 bag has no index, a cut SQLite file is
malformed): one LogFormatError line naming the file.
"""
from __future__ import annotations

import os
from collections import Counter
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..errors import LogFormatError
from ..types import ImuLog, LogMeta, ReadReport
from .mcap import ros_cdr
from .mcap.decoders import _MESSAGE_LOSSES, _FastRosDecoder, _make_decoder, _Sink, sink_counts
from .mcap.reader import _choose, _topics_line, ros_read_options, ros_streams
from .mcap.records import IMU_SCHEMA_NAMES, MAG_SCHEMA_NAMES, ChannelInfo
from .text import printable

ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
#: rosbag2's SQLite schema, as it appears in the file's first page.
ROSBAG2_TABLES = (b"CREATE TABLE topics", b"CREATE TABLE messages")


def looks_like_rosbag2(head: bytes) -> bool:
    return head.startswith(SQLITE_MAGIC) and all(t in head for t in ROSBAG2_TABLES)


def _rosbags() -> Any:
    try:
        import rosbags  # noqa: F401
    except ImportError:  # a dependency of attlog: only a broken install lacks it
        raise LogFormatError("reading ROS bags needs the rosbags package (pip install rosbags)") from None
    return rosbags


def decode_ros1_batch(rows: np.ndarray, layout: ros_cdr.FastLayout) -> tuple[np.ndarray, dict[str, np.ndarray], list[str]]:
    """ros_cdr.decode_batch for ROS 1 serialization: equal-length payloads (n, L) of sensor_msgs
    Imu / MagneticField: seq u32, stamp secs u32, nsecs u32, frame_id (u32 length, bytes), then
    the float64 block, packed. Returns (ok, fields, frame_ids) as ros_cdr.decode_batch does."""
    rows = np.ascontiguousarray(rows, dtype=np.uint8)
    n, length = rows.shape
    block = layout.block
    if n == 0 or length < 16 + block.itemsize:
        return np.zeros(n, bool), {}, []
    slen = ros_cdr._field(rows, "<u4", 12).astype(np.int64)
    ok = 16 + slen + block.itemsize == length
    if not ok.any():
        return ok, {}, []
    sub = rows[ok]
    k = int(slen[ok][0])  # rows of one length that fit: one frame id length
    ids_area = sub[:, 16:16 + k]
    if k == 0:
        uniq, codes = ids_area[:1], np.zeros(sub.shape[0], np.int32)
    else:
        uniq, inv = np.unique(ids_area, axis=0, return_inverse=True)
        codes = inv.astype(np.int32).reshape(-1)
    frame_ids: list[str] = []
    good = np.ones(sub.shape[0], bool)
    for i, u in enumerate(uniq):
        try:
            frame_ids.append(u.tobytes().decode("utf-8"))
        except UnicodeDecodeError:
            frame_ids.append("")
            good &= codes != i
    if not good.all():
        idx = np.flatnonzero(ok)
        ok[idx[~good]] = False
        if not good.any():
            return ok, {}, []
        sub, codes = sub[good], codes[good]
    fields: dict[str, np.ndarray] = {
        "sec": ros_cdr._field(sub, "<u4", 4).astype(np.int64),
        "nanosec": ros_cdr._field(sub, "<u4", 8).astype(np.int64),
        "frame_id_code": codes,
    }
    view = ros_cdr._field(sub, block, 16 + k)
    for name in block.names:
        fields[name] = np.array(view[name], dtype=np.float64)
    return ok, fields, frame_ids


class _Ros1Decoder(_FastRosDecoder):
    """The MCAP fast decoder's conversion on ROS 1 payloads (decode_ros1_batch), rosbags'
    deserializer for the rest."""

    def decode_batch(self, rows: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray], list[str]]:
        return decode_ros1_batch(rows, self.layout)


def _role(msgtype: str) -> str | None:
    if msgtype in IMU_SCHEMA_NAMES:
        return "imu"
    if msgtype in MAG_SCHEMA_NAMES:
        return "mag"
    return None


def _open(path: str, kind: str, label: str) -> Any:
    _rosbags()
    from pathlib import Path

    p = Path(path)
    tmp = None
    try:
        if kind == "rosbag1":
            from rosbags.rosbag1 import Reader
        else:
            from rosbags.rosbag2 import Reader
        if kind == "rosbag2" and p.suffix != ".db3":  # rosbags chooses the storage by the name's ending
            import tempfile

            tmp = tempfile.TemporaryDirectory(prefix="attlog-rosbag2-")
            link = Path(tmp.name) / "bag.db3"
            link.symlink_to(p.resolve())
            p = link
        reader = Reader(p)
        reader.open()
        reader._attlog_tmp = tmp  # removed with the reader
    except FileNotFoundError:
        if tmp is not None:
            tmp.cleanup()
        raise LogFormatError(f"{label}: no such file") from None
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types (ReaderError, sqlite3, struct)
        if tmp is not None:
            tmp.cleanup()
        what = "ROS 1 bag" if kind == "rosbag1" else "rosbag2 SQLite file"
        text = str(exc).replace(str(p), label)  # the name given, not a temporary link's
        raise LogFormatError(f"{label}: not a readable {what} ({type(exc).__name__}: {printable(text)})") from None
    return reader


def _close(reader: Any) -> None:
    try:
        reader.close()
    finally:
        tmp = getattr(reader, "_attlog_tmp", None)
        if tmp is not None:
            tmp.cleanup()


def read_rosbag_log(path: str, kind: str, label: str, *, imu_topic: str | None = None, mag_topic: str | None = None,
                    time: str = "header", frame: str | None = None) -> ImuLog:
    """Read the IMU (and magnetometer) topic of a rosbag2 .db3 (kind "rosbag2") or ROS 1 .bag
    ("rosbag1") into an ImuLog (module docstring)."""
    use_header, frame = ros_read_options(label, time, frame)
    reader = _open(path, kind, label)
    try:
        channels: dict[int, ChannelInfo] = {}
        conns: dict[int, Any] = {}
        for i, c in enumerate(reader.connections):
            enc = "ros1" if kind == "rosbag1" else getattr(c.ext, "serialization_format", "cdr")
            channels[i] = ChannelInfo(i, c.topic, enc, 0, schema_name=c.msgtype, schema_encoding="ros2msg",
                                      role=_role(c.msgtype), messages=int(c.msgcount))
            conns[i] = c
        res = SimpleNamespace(channels=channels)
        imu_ch = _choose(res, "imu", imu_topic, label)
        if imu_ch is None:
            raise LogFormatError(f"{label}: no IMU topic found (sensor_msgs/msg/Imu); {_topics_line(channels)}")
        if imu_ch.role != "imu":
            raise LogFormatError(f"{label}: topic {printable(imu_ch.topic)} carries {printable(imu_ch.schema_name)}, "
                                 "not IMU messages")
        mag_ch = None if mag_topic == "" else _choose(res, "mag", mag_topic, label)
        if mag_ch is not None and mag_ch.role != "mag":
            raise LogFormatError(f"{label}: topic {printable(mag_ch.topic)} carries {printable(mag_ch.schema_name)}, "
                                 "not magnetometer messages")
        sinks: dict[int, _Sink] = {}
        for ch in (imu_ch, mag_ch):
            if ch is None:
                continue
            sinks[ch.id] = _Sink(_decoder(ch, kind, label, use_header), ch.role)
        wanted = [conns[i] for i in sinks]
        try:
            by_conn = {id(conns[i]): sinks[i] for i in sinks}
            for conn, t_ns, raw in reader.messages(connections=wanted):
                sink = by_conn.get(id(conn))
                if sink is None:  # rosbags may hand back equal, not identical, connection objects
                    sink = next(s for i, s in sinks.items() if conns[i].topic == conn.topic)
                sink.take_message(bytes(raw), int(t_ns))
        except LogFormatError:
            raise
        except Exception as exc:  # noqa: BLE001 - damage met while reading the messages
            raise LogFormatError(f"{label}: damaged bag, reading its messages failed ({type(exc).__name__}: "
                                 f"{printable(exc)})") from None
        for s in sinks.values():
            s.flush()
    finally:
        _close(reader)
    imu_sink = sinks[imu_ch.id]
    mag_sink = sinks.get(mag_ch.id) if mag_ch is not None else None
    counts, skipped = sink_counts((imu_sink, mag_sink))
    st = ros_streams(imu_sink.cols, mag_sink.cols if mag_sink is not None else None, label, imu_ch.topic,
                     mag_ch.topic if mag_ch is not None else "", counts, skipped, use_header=use_header, frame=frame)
    frame_id = imu_sink.cols.frame_ids.most_common(1)[0][0] if imu_sink.cols.frame_ids else ""
    extra: dict[str, Any] = {
        "t_first_s": st.t0_ns / 1e9,
        "imu_topic": imu_ch.topic,
        "imu_schema": imu_ch.schema_name,
        "mag_topic": mag_ch.topic if mag_sink is not None else None,
        "time": time,
        "frame": frame,
        "frame_id": frame_id,
        "topics": [c.describe() for c in channels.values()],
    }
    if mag_sink is not None and mag_sink.cols.frame_ids:
        extra["mag_frame_id"] = mag_sink.cols.frame_ids.most_common(1)[0][0]
    meta = LogMeta(source=str(path), format=kind, t0_utc_ns=st.t0_ns, body_frame="FRD", world_frame="NED",
                   extra=extra)
    rows = (imu_sink.cols.n + (mag_sink.cols.n if mag_sink is not None else 0)
            + sum(skipped[k] for k in _MESSAGE_LOSSES))
    report = ReadReport(rows=rows, skipped={k: int(v) for k, v in skipped.items() if v},
                        counts={k: int(v) for k, v in counts.items() if v})
    return ImuLog(imu=st.imu, mag=st.mag, reference=st.reference, meta=meta, report=report)


def _decoder(ch: ChannelInfo, kind: str, label: str, use_header: bool) -> Any:
    """The decoder of a topic: sensor_msgs' definitions (the bag's own are not needed)."""
    msgdef = ros_cdr.IMU_MSGDEF if ch.role == "imu" else ros_cdr.MAG_MSGDEF
    name = ros_cdr.IMU_SCHEMA if ch.role == "imu" else ros_cdr.MAG_SCHEMA
    if kind == "rosbag2":
        if ch.message_encoding != "cdr":
            raise LogFormatError(f"{label}: topic {printable(ch.topic)} is serialized as "
                                 f"{printable(ch.message_encoding)}, not CDR")
        schema = SimpleNamespace(id=1 if ch.role == "imu" else 2, name=name, encoding="ros2msg", data=msgdef.encode())
        info = ChannelInfo(ch.id, ch.topic, "cdr", 0, schema_name=name, schema_encoding="ros2msg", role=ch.role)
        try:
            return _make_decoder(info, schema, ch.role, use_header)
        except LogFormatError as exc:
            raise LogFormatError(f"{label}: {exc}") from None
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    layout = ros_cdr.fast_layout(name, msgdef)
    assert layout is not None  # sensor_msgs' own definitions

    def deserialize(data: bytes) -> Any:
        return store.deserialize_ros1(data, name)

    return _Ros1Decoder(ch.role, use_header, deserialize, layout)


def read_bag_source(source: Any, kind: str, label: str, *, imu_topic: str | None = None,
                    mag_topic: str | None = None, time: str = "header", frame: str | None = None) -> ImuLog:
    """read_rosbag_log on a path, or on a stream (stdin) spooled to a temporary file first
    (rosbags reads files): the door of both bag formats (attlog.io.formats.rosbag1/2)."""
    from ..atomic import discard_spool, spool_stdin

    temporary = not isinstance(source, (str, os.PathLike))
    path = str(spool_stdin(source)) if temporary else str(source)
    try:
        return read_rosbag_log(path, kind, label, imu_topic=imu_topic, mag_topic=mag_topic, time=time, frame=frame)
    finally:
        if temporary:
            discard_spool(path)


def rosbag_info(path: str, kind: str) -> dict[str, Any]:
    """What `attlog info` tells of a bag: every topic with its type and message count."""
    reader = _open(path, kind, str(path))
    try:
        topics = [{"topic": printable(c.topic), "type": printable(c.msgtype), "messages": int(c.msgcount)}
                  for c in reader.connections]
        span = (reader.end_time - reader.start_time) / 1e9 if reader.message_count else 0.0
        count = int(reader.message_count)
    finally:
        _close(reader)
    return {"path": str(path), "format": kind, "size_bytes": os.path.getsize(path), "messages": count,
            "duration_s": span, "topics": topics}
