"""One entry point for every input format: `read_log(path)` picks the reader by content."""
from __future__ import annotations

import io
import sys
import zlib
from pathlib import Path

import numpy as np

from ..errors import LogFormatError
from ..types import ImuLog
from .csv_log import ColumnMapping, read_csv_log

#: Formats attlog reads, in the order auto-detection tries them.
FORMATS: tuple[str, ...] = ("csv",)

_GZIP_MAGIC = b"\x1f\x8b"
_PARQUET_MAGIC = b"PAR1"


def _gunzip_head(head: bytes, limit: int = 4096) -> bytes | None:
    """Up to `limit` decompressed bytes of the start of a gzip stream (a truncated stream gives
    what it holds), or None if it is not valid gzip."""
    d = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        return d.decompress(head, limit)
    except zlib.error:
        return None


def sniff_format(head: bytes) -> str | None:
    """Format of a log from its first bytes (gzip is looked through), or None."""
    if head[:2] == _GZIP_MAGIC:
        inner = _gunzip_head(head)
        if inner is None:
            return None
        head = inner
    text = head[:4096]
    if b"\x00" in text:
        return None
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


def _what_is(head: bytes) -> str:
    """A short description of an unrecognised file, for the error message."""
    if head.startswith(_PARQUET_MAGIC):
        return "a Parquet file (attlog output?), not an IMU log"
    if head[:2] == _GZIP_MAGIC:
        inner = _gunzip_head(head)
        if inner is None:
            return "not a valid gzip file"
        if len(head) < 65536 and b"\n" not in inner:
            return (f"truncated gzip file: its {len(head)} bytes decompress to {len(inner)} bytes, "
                    "not even a header line")
        return "gzip-compressed, but not a CSV log inside"
    return "not a recognised log"


def _check_usable(log: ImuLog, label: str) -> ImuLog:
    """Refuse a log none of whose IMU samples the filter could use (all NaN/inf)."""
    imu = log.imu
    finite = np.isfinite(imu.omega_b).all(axis=1) & np.isfinite(imu.f_b).all(axis=1)
    n_ok = int(np.count_nonzero(finite))
    if n_ok < 2:
        raise LogFormatError(
            f"{label}: {len(imu) - n_ok} of {len(imu)} IMU samples have NaN/inf gyro or accelerometer "
            f"values; at least 2 usable samples are needed"
        )
    return log


def read_log(path: str, fmt: str | None = None, mapping: ColumnMapping | None = None) -> ImuLog:
    """Read a log in any supported format; `fmt` overrides detection ("csv").

    Raises LogFormatError (one line naming the path) for a missing, unreadable, empty or
    unrecognised file, for anything the format's reader refuses, and for a log with fewer
    than two IMU samples whose gyro and accelerometer values are all finite."""
    label = "<stdin>" if path == "-" else str(path)
    if path == "-":
        return _check_usable(_read_stdin(fmt, mapping), label)
    if fmt is None:
        p = Path(path)
        if p.is_dir():
            raise LogFormatError(f"{path}: is a directory, not a log file")
        try:
            with open(p, "rb") as fh:
                head = fh.read(65536)
        except FileNotFoundError:
            raise LogFormatError(f"{path}: no such file") from None
        except OSError as exc:
            raise LogFormatError(f"{path}: cannot read: {exc.strerror or exc}") from None
        if not head:
            raise LogFormatError(f"{path}: empty file")
        fmt = sniff_format(head)
        if fmt is None:
            raise LogFormatError(f"{path}: {_what_is(head)} (formats read: {', '.join(FORMATS)})")
    return _check_usable(_read_as(path, fmt, mapping), label)


def _read_as(path: str, fmt: str, mapping: ColumnMapping | None) -> ImuLog:
    if fmt not in FORMATS:
        raise LogFormatError(f"unknown format {fmt!r} (known: {', '.join(FORMATS)})")
    try:
        return read_csv_log(path, mapping)
    except LogFormatError as exc:
        # csv_log appends "skipped 0 of 0 rows ()" when the file has a header and no data
        msg = str(exc).replace("; skipped 0 of 0 rows ()", "; the file has no data rows")
        raise LogFormatError(msg) from None


def _read_stdin(fmt: str | None, mapping: ColumnMapping | None) -> ImuLog:
    """Read all of stdin, sniff it like a file, and hand the bytes to the reader as stdin."""
    buf = getattr(sys.stdin, "buffer", None)
    data = buf.read() if buf is not None else sys.stdin.read().encode("utf-8")
    if fmt is None:
        if not data:
            raise LogFormatError("<stdin>: empty input")
        fmt = sniff_format(data[:65536])
        if fmt is None:
            raise LogFormatError(f"<stdin>: {_what_is(data[:65536])} (formats read: {', '.join(FORMATS)})")
    saved = sys.stdin
    sys.stdin = io.TextIOWrapper(io.BytesIO(data), encoding="utf-8")
    try:
        return _read_as("-", fmt, mapping)
    finally:
        sys.stdin = saved
