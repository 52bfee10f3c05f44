"""Text logs read as a stream of lines in bounded memory (the CSV reader's input side).

:func:`open_stream` gives the bytes of a file or stdin piece by piece, gzip decompressed as they
are read (:class:`Gunzip`: a 1 MB bomb never becomes 1 GB in memory). :class:`LineStream`
cuts them into lines the way pyarrow's CSV parser does (ends LF, CR LF or a lone CR; empty
lines are no lines): :meth:`LineStream.readline` for the lines before a table's header, and
:meth:`LineStream.blocks` for the rest, as blocks of whole lines of about ``BLOCK_SIZE`` bytes
from which every line longer than ``LINE_LIMIT`` has been removed (and counted) unread.
:func:`drop_bad_lines` removes the lines of a block that have the wrong number of cells (and
counts them, comment lines apart), vectorised, for blocks that pyarrow would otherwise hand
line by line to a Python callback.
"""
from __future__ import annotations

import io
import sys
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

from attlog.errors import LogFormatError

#: The longest line read, in bytes. No IMU row is longer than a few hundred bytes; a longer
#: line is skipped unread and counted (or, before a table's header, refused).
LINE_LIMIT = 1 << 20

#: Bytes of whole lines handed out at a time: what a reader holds besides what it keeps.
BLOCK_SIZE = 1 << 24

GZIP_MAGIC = b"\x1f\x8b"
_LF, _CR, _COMMA, _HASH = 10, 13, 44, 35
_READ = 1 << 18  # compressed bytes read at a time


class Gunzip:
    """The decompressed bytes of a (multi-member) gzip stream, read(n) at a time in bounded
    memory. A stream that ends early or turns corrupt after some bytes were decoded keeps those
    (``truncated`` = True); one that decodes to nothing is a LogFormatError; bytes after the
    last member that are not another member are ignored."""

    def __init__(self, raw: Callable[[int], bytes], head: bytes, label: str) -> None:
        self.raw = raw
        self.label = label
        self.src = head
        self.zd = zlib.decompressobj(16 + zlib.MAX_WBITS)
        self.done = False
        self.truncated = False
        self.produced = 0

    def read(self, n: int) -> bytes:
        """Up to n decompressed bytes; b"" at the end."""
        out: list[bytes] = []
        size = 0
        while size < n and not self.done:
            if self.zd.eof:
                self._next_member()
                continue
            if not self.src:
                self.src = self.raw(_READ)
                if not self.src:  # the input ended inside a member
                    self.truncated = self.done = True
                    break
            try:
                piece = self.zd.decompress(self.src, n - size)
            except zlib.error as exc:
                if self.produced + size == 0:
                    raise LogFormatError(f"{self.label}: not a valid gzip file ({exc})") from None
                self.truncated = self.done = True
                break
            self.src = self.zd.unconsumed_tail
            out.append(piece)
            size += len(piece)
        self.produced += size
        return b"".join(out)

    def _next_member(self) -> None:
        """Start the member that follows, or end at the input's end or at trailing garbage."""
        rest = self.zd.unused_data  # (at a member's end the unconsumed tail is the same bytes)
        while len(rest) < len(GZIP_MAGIC):
            more = self.raw(_READ)
            if not more:
                break
            rest += more
        if not rest.startswith(GZIP_MAGIC):
            self.done = True
            return
        self.src = rest
        self.zd = zlib.decompressobj(16 + zlib.MAX_WBITS)


class Plain:
    """The bytes of an uncompressed stream, read(n) at a time (the first ones already read)."""

    truncated = False

    def __init__(self, raw: Callable[[int], bytes], head: bytes) -> None:
        self.raw = raw
        self.head = head

    def read(self, n: int) -> bytes:
        """Up to n bytes; b"" at the end."""
        if self.head:
            out, self.head = self.head, b""
            return out
        return self.raw(n)


def _open_binary(path: str | Path, label: str) -> BinaryIO:
    """The file (or stdin for "-") open for reading bytes; LogFormatError when it cannot be."""
    if str(path) == "-":
        buf = getattr(sys.stdin, "buffer", None)
        return buf if buf is not None else io.BytesIO(sys.stdin.read().encode("utf-8"))
    try:
        return open(path, "rb")  # noqa: SIM115 - closed by the caller
    except FileNotFoundError:
        raise LogFormatError(f"{label}: no such file") from None
    except IsADirectoryError:
        raise LogFormatError(f"{label}: is a directory, not a log file") from None
    except OSError as exc:
        raise LogFormatError(f"{label}: cannot read: {exc.strerror or exc}") from None


class Source:
    """A log's bytes as a stream: ``read(n)``, ``was_gzip``, ``truncated``; a context manager
    that closes the file. Read errors become a LogFormatError naming the file."""

    def __init__(self, path: str | Path) -> None:
        self.label = "<stdin>" if str(path) == "-" else str(path)
        self.fh = _open_binary(path, self.label)
        self.owned = str(path) != "-"
        self.raw_bytes = 0  # bytes read from the file as stored
        head = self._raw(len(GZIP_MAGIC))
        self.was_gzip = head.startswith(GZIP_MAGIC)
        if not self.was_gzip and self.owned and self.fh.seekable():
            self.fh.seek(0)  # so that a whole read is one read
            head = b""
        self.inner: Gunzip | Plain = Gunzip(self._raw, head, self.label) if self.was_gzip else Plain(self._raw, head)

    def _raw(self, n: int) -> bytes:
        """Up to n bytes of the file as stored; a read error is a LogFormatError."""
        try:
            data = self.fh.read(n) or b""
        except OSError as exc:
            raise LogFormatError(f"{self.label}: cannot read: {exc.strerror or exc}") from None
        self.raw_bytes += len(data)
        return data

    def read(self, n: int) -> bytes:
        """Up to n bytes (decompressed); b"" at the end."""
        return self.inner.read(n) if n > 0 else b""

    def read_plain(self) -> bytes:
        """All the bytes left of a stream stored uncompressed, in one read (of a file: no copy)."""
        head = self.inner.head if isinstance(self.inner, Plain) else b""
        self.inner.head = b""
        return head + self._raw(-1)

    @property
    def truncated(self) -> bool:
        """The gzip stream ended early (what was decoded was read)."""
        return self.inner.truncated

    def close(self) -> None:
        """Close the file (not stdin)."""
        if self.owned:
            self.fh.close()

    def __enter__(self) -> Source:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_stream(path: str | Path) -> Source:
    """The bytes of a file, or of stdin for "-", gzip decompressed as they are read."""
    return Source(path)


def _first_end(data: bytes, start: int = 0, stop: int | None = None) -> int:
    """Index of the first line end (LF or CR) in data[start:stop], or -1."""
    stop = len(data) if stop is None else stop
    lf = data.find(b"\n", start, stop)
    cr = data.find(b"\r", start, lf if lf >= 0 else stop)
    return cr if cr >= 0 else lf


def _after_end(data: bytes, end: int) -> int:
    """Index just after the line end at `end` (a CR LF pair is one end)."""
    return end + 2 if data[end] == _CR and data[end + 1:end + 2] == b"\n" else end + 1


def _cut(data: bytes) -> int:
    """Index after the last line end of data (0 when there is none)."""
    return max(data.rfind(b"\n"), data.rfind(b"\r")) + 1


class LineStream:
    """Lines of a byte stream (``read(n)`` → bytes), cut as pyarrow's CSV parser cuts them."""

    def __init__(self, read: Callable[[int], bytes], label: str, block_size: int = BLOCK_SIZE) -> None:
        self.read = read
        self.label = label
        self.block_size = block_size
        self.taken = 0  # bytes read from the stream
        self.buf = b""
        self.pos = 0
        self.eof = False
        self.lines = 0  # lines returned by readline
        self.overlong = 0  # lines longer than LINE_LIMIT that blocks() dropped

    def _fill(self) -> bool:
        """Append the next piece of the stream to the buffer; False at the end."""
        if self.eof:
            return False
        chunk = self.read(self.block_size)
        self.taken += len(chunk)
        if not chunk:
            self.eof = True
            return False
        self.buf = self.buf[self.pos:] + chunk
        self.pos = 0
        return True

    @property
    def offset(self) -> int:
        """Bytes of the stream taken by the lines returned so far."""
        return self.taken - (len(self.buf) - self.pos)

    def readline(self) -> bytes | None:
        """The next line without its end (b"" for an empty one), None at the end of the stream;
        LogFormatError for a line longer than LINE_LIMIT."""
        while True:
            stop = min(len(self.buf), self.pos + LINE_LIMIT + 1)
            end = _first_end(self.buf, self.pos, stop)
            if end >= 0 and (self.buf[end] == _LF or end + 1 < len(self.buf) or self.eof):
                line = self.buf[self.pos:end]
                self.pos = _after_end(self.buf, end)
                self.lines += 1
                return line
            if end < 0 and len(self.buf) - self.pos > LINE_LIMIT:
                raise LogFormatError(f"{self.label}: line {self.lines + 1} is longer than {LINE_LIMIT >> 20} MiB "
                                     "(not a text log)")
            if self._fill() or end >= 0:
                continue  # more bytes, or the end of the stream after a CR: look again
            if self.pos >= len(self.buf):
                return None
            line = self.buf[self.pos:]
            self.pos = len(self.buf)
            self.lines += 1
            return line

    def blocks(self) -> Iterator[memoryview | bytes]:
        """The rest of the stream as blocks of whole lines (about BLOCK_SIZE bytes each, the
        last line possibly without its end), lines longer than LINE_LIMIT dropped and counted
        in ``overlong``."""
        data: bytes | None = self.buf  # what readline read ahead comes first
        start = self.pos
        self.buf, self.pos = b"", 0
        rest = b""  # the start of a line whose end is in the next piece
        skipping = False  # inside a line already known to be too long
        while True:
            if data is None:
                data, start = self._next(), 0
                if rest:  # the line cut by the piece's start is a block of its own (no copy of the piece)
                    end = _first_end(data)
                    if end < 0:
                        data = rest + data
                    else:
                        yield from self._whole(rest + data[:end + 1], 0, len(rest) + end + 1)
                        start = end + 1
                    rest = b""
            if skipping:
                end = _first_end(data, start)
                if end < 0:
                    data = None
                    if self.eof:
                        self.overlong += 1
                        return
                    continue
                self.overlong += 1
                skipping = False
                start = end + 1
            cut = len(data) if self.eof else max(_cut(data), start)
            rest = data[cut:]
            if len(rest) > LINE_LIMIT:
                skipping, rest = True, b""
            yield from self._whole(data, start, cut)
            if self.eof:
                return
            data = None

    def _next(self) -> bytes:
        """The next piece of the stream (b"" at its end, which sets eof)."""
        chunk = b"" if self.eof else self.read(self.block_size)
        self.taken += len(chunk)
        if not chunk:
            self.eof = True
        return chunk

    def _whole(self, data: bytes, start: int, stop: int) -> Iterator[memoryview | bytes]:
        """data[start:stop] (whole lines) without its overlong lines, when anything is left."""
        if stop > start:
            block, dropped = drop_overlong(data, start, stop)
            self.overlong += dropped
            if len(block):
                yield block


def drop_overlong(data: bytes, start: int, stop: int) -> tuple[memoryview | bytes, int]:
    """data[start:stop] without its lines longer than LINE_LIMIT, and how many there were."""
    half = LINE_LIMIT // 2
    # Every line is shorter than LINE_LIMIT when each window of half of it holds a line end.
    if all(_first_end(data, s, s + half) >= 0 for s in range(start, stop - half + 1, half)):
        return memoryview(data)[start:stop], 0
    b = np.frombuffer(data, np.uint8, stop - start, start)
    starts, stops, nexts = _line_spans(b)
    long = (stops - starts) > LINE_LIMIT
    if not long.any():
        return memoryview(data)[start:stop], 0
    return _keep_lines(b, starts, nexts, ~long), int(long.sum())


def _line_spans(b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, stop, next) of every line of b: its text is b[start:stop], the next line starts
    at next. Line ends are LF, CR LF or CR; a last line without an end counts too."""
    lf = b == _LF
    cr = b == _CR
    ends = lf.copy()
    ends[:-1] |= cr[:-1] & ~lf[1:]
    ends[-1] |= cr[-1]
    idx = np.flatnonzero(ends)
    nexts = idx + 1
    stops = idx - (lf[idx] & (idx > 0) & cr[np.maximum(idx - 1, 0)])
    if idx.size == 0 or idx[-1] != b.size - 1:
        nexts = np.append(nexts, b.size)
        stops = np.append(stops, b.size)
    starts = np.concatenate(([0], nexts[:-1]))
    return starts, stops, nexts


def _keep_lines(b: np.ndarray, starts: np.ndarray, nexts: np.ndarray, keep: np.ndarray) -> bytes:
    """The bytes of the kept lines (with their ends), in order."""
    if keep.all():
        return b.tobytes()
    mask = np.repeat(keep, nexts - starts)
    return b[mask].tobytes()


def drop_bad_lines(block: memoryview | bytes, n_fields: int) -> tuple[memoryview | bytes, int, int]:
    """block without the lines that do not have n_fields comma-separated cells (empty lines,
    which are no rows, stay): (kept bytes, wrong field count, comment lines). A comment line is
    one whose first character other than blanks (space, tab) is '#'."""
    b = np.frombuffer(block, np.uint8)
    if b.size == 0:
        return block, 0, 0
    starts, stops, nexts = _line_spans(b)
    commas = np.flatnonzero(b == _COMMA)
    fields = np.searchsorted(commas, stops) - np.searchsorted(commas, starts) + 1
    bad = (stops > starts) & (fields != n_fields)
    if not bad.any():
        return block, 0, 0
    first = _first_filled(b, starts[bad])
    comment = (first < stops[bad]) & (b[np.minimum(first, b.size - 1)] == _HASH)
    n_comment = int(comment.sum())
    return _keep_lines(b, starts, nexts, ~bad), int(bad.sum()) - n_comment, n_comment


def _first_filled(b: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """For each start, the index of the first byte at or after it that is not a blank."""
    blank = (b == 32) | (b == 9)
    first = starts.copy()
    lead = blank[np.minimum(starts, b.size - 1)] & (starts < b.size)
    if not lead.any():
        return first
    where = np.flatnonzero(blank)
    run_end = np.flatnonzero(np.diff(where) != 1)  # index in `where` of each run's last blank
    last = np.append(where[run_end], where[-1])
    run = np.searchsorted(run_end, np.searchsorted(where, starts[lead]))
    first[lead] = last[run] + 1
    return first
