"""One entry point for every input format: `read_log(path)` picks the reader by content."""
from __future__ import annotations

import gzip
from pathlib import Path

from ..errors import LogFormatError
from ..types import ImuLog
from .csv_log import ColumnMapping, read_csv_log

#: Formats attlog reads, in the order auto-detection tries them.
FORMATS: tuple[str, ...] = ("csv",)


def sniff_format(head: bytes) -> str | None:
    """Format of a log from its first bytes (gzip is looked through), or None."""
    if head[:2] == b"\x1f\x8b":
        try:
            head = gzip.decompress(head) if len(head) < 64 else gzip.GzipFile(fileobj=__import__("io").BytesIO(head)).read(4096)
        except (OSError, EOFError):
            return None
    text = head[:4096]
    try:
        text.decode("utf-8")
    except UnicodeDecodeError:
        # a cut in the middle of a multi-byte character at the end is fine
        try:
            text[:-3].decode("utf-8")
        except UnicodeDecodeError:
            return None
    if b"," in text or b"\n" in text:
        return "csv"
    return None


def read_log(path: str, fmt: str | None = None, mapping: ColumnMapping | None = None) -> ImuLog:
    """Read a log in any supported format; `fmt` overrides detection ("csv")."""
    if fmt is None:
        if path == "-":
            fmt = "csv"
        else:
            p = Path(path)
            if not p.exists():
                raise LogFormatError(f"{path}: no such file")
            if p.is_dir():
                raise LogFormatError(f"{path}: is a directory")
            with open(p, "rb") as fh:
                head = fh.read(65536)
            if not head:
                raise LogFormatError(f"{path}: empty file")
            fmt = sniff_format(head)
            if fmt is None:
                raise LogFormatError(f"{path}: not a recognised log (tried: {', '.join(FORMATS)})")
    if fmt not in FORMATS:
        raise LogFormatError(f"unknown format {fmt!r} (known: {', '.join(FORMATS)})")
    return read_csv_log(path, mapping)
