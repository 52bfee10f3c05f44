"""Bytes in for the readers of whole files and of tables: a path or "-" (stdin), gzip
decompressed with a limit on its expansion (a decompression bomb stops in one line), and the
leading blank and ``# key: value`` lines before a CSV header."""
from __future__ import annotations

import io
import os
import zlib


from ...errors import LogFormatError
from ..line_stream import BLOCK_SIZE, LineStream, open_stream

PathLike = str | os.PathLike[str]

_GZIP_MAGIC = b"\x1f\x8b"
_BOM = b"\xef\xbb\xbf"
_PARQUET_MAGIC = b"PAR1"


def _gunzip(data: bytes, label: str) -> tuple[bytes, bool]:
    """Decompress (possibly multi-member) gzip; a truncated stream keeps what was decoded."""
    out: list[bytes] = []
    rest = data
    truncated = False
    while rest:
        d = zlib.decompressobj(16 + zlib.MAX_WBITS)
        try:
            out.append(d.decompress(rest))
        except zlib.error as exc:
            if not out or not any(out):
                raise LogFormatError(f"{label}: not a valid gzip file ({exc})") from None
            truncated = True
            break
        if not d.eof:
            truncated = True
            break
        rest = d.unused_data
        if rest and not rest.startswith(_GZIP_MAGIC):
            break  # trailing garbage after the last member
    return b"".join(out), truncated


#: A gzip file read whole (text and binary dumps, attitude tables) may expand at most this many
#: times its compressed size once it is past EXPANSION_FLOOR bytes: logs compress 2-12 times,
#: a decompression bomb about 1000 times.
MAX_EXPANSION = 50
EXPANSION_FLOOR = 64 << 20


def _read_source(path: PathLike) -> tuple[bytes, str, bool, bool]:
    """(bytes, label, was_gzip, truncated) of a file path or "-" (stdin), gzip decompressed;
    LogFormatError for a decompression bomb (MAX_EXPANSION) before it fills memory."""
    with open_stream(path) as src:
        if not src.was_gzip:
            return src.read_plain(), src.label, False, False
        pieces: list[bytes] = []
        size = 0
        while chunk := src.read(BLOCK_SIZE):
            pieces.append(chunk)
            size += len(chunk)
            if size > EXPANSION_FLOOR and size > MAX_EXPANSION * src.raw_bytes:
                raise LogFormatError(f"{src.label}: the gzip stream expands more than {MAX_EXPANSION} times "
                                     f"(past {size >> 20} MiB from {src.raw_bytes >> 10} KiB): a decompression bomb, "
                                     "not a log")
        return b"".join(pieces), src.label, True, src.truncated


def _read_preamble(lines: LineStream) -> tuple[dict[str, str], str | None]:
    """Leading blank and '# key: value' lines, and the header line (None when there is none)."""
    comments: dict[str, str] = {}
    first = True
    while (raw := lines.readline()) is not None:
        if first and raw.startswith(_BOM):
            raw = raw[len(_BOM):]
        first = False
        line = raw.decode("utf-8", errors="replace").strip()
        if not line:
            continue
        if line.startswith("#"):
            key, sep, value = line[1:].partition(":")
            if sep and key.strip():
                comments[key.strip()] = value.strip()
            continue
        return comments, line
    return comments, None


def _split_preamble(data: bytes, label: str = "<bytes>") -> tuple[dict[str, str], str | None, int]:
    """Leading blank and '# key: value' lines, the header line, and the offset after it."""
    lines = LineStream(io.BytesIO(data).read, label)
    comments, header = _read_preamble(lines)
    return comments, header, lines.offset
