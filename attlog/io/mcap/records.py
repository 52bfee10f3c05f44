"""The MCAP record layer (docs/mcap.md): one validating pass over a file's records.

:func:`walk_mcap` streams the file once, record by record, with mcap's ``StreamReader`` (the
record layer under ``NonSeekingReader``; flat memory, CRCs validated), decompresses and checks
each chunk itself so that a damaged chunk is dropped and counted instead of ending the read,
and hands the messages of the channels a caller selects to its sinks (attlog.io.mcap.decoders),
chunk by chunk. :class:`WalkResult` is what the pass found: channels (with their role, from
:func:`channel_role`), schemas, metadata, chunk compression and CRC results, the summary
section, and where and why reading stopped.

Damage (docs/mcap.md, "What each kind of damage does"): a truncated or unindexed file is read up
to its last intact record; a chunk whose CRC or decompression fails is skipped; a chunk that
would expand beyond the limits (MAX_CHUNK_BYTES, MAX_CHUNK_RATIO) is refused before anything is
allocated. Text from the file in messages is escaped (attlog.io.text).
"""
from __future__ import annotations

import io
import os
import struct
import zlib
from array import array
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from ...errors import LogFormatError
from ..text import printable

if TYPE_CHECKING:
    from .decoders import _Sink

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


_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_REC_HEAD = struct.Struct("<BQ")


def _log_ns(values: Any) -> np.ndarray:
    """MCAP log times (uint64) as int64; times ≥ 2**63, which no clock gives, become negative (invalid)."""
    if isinstance(values, np.ndarray):
        return values
    return np.array(values, np.uint64).view(np.int64)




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
        from google.protobuf.descriptor_pb2 import FileDescriptorSet  # protobuf: only for protobuf channels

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
    import zstandard  # compression modules load with the first chunk that needs them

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
        import lz4.frame  # as zstandard above; optional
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
    from mcap.data_stream import ReadDataStream  # mcap: only when an MCAP file is read (start-up)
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
    # mcap loads only when an MCAP file is read: `attlog --help` and other formats never import it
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
