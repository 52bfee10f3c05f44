"""One entry point for every input format: `read_log(path)` picks the reader by content.

Detection looks at the first bytes (through gzip), never at the extension alone: an attlog
serial dump (its sync word and a valid frame), MCAP (its magic), a text serial dump (mostly
numeric lines, no header), CSV (a header line of column names). `fmt` overrides it; a custom
binary frame needs its layout file (`layout`), since nothing in the bytes names it.
"""
from __future__ import annotations

import io
import os
import sys
import zlib
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..errors import LogFormatError
from ..types import ImuLog, RawImuLog
from .reference_frame import check_reference_world
from .units import check_units
from .validity import invalid_readings

#: Formats attlog reads, in the order auto-detection tries them ("binary-layout" needs a layout).
FORMATS: tuple[str, ...] = ("attlog-serial", "mcap", "text-dump", "csv", "binary-layout")

_GZIP_MAGIC = b"\x1f\x8b"
_PARQUET_MAGIC = b"PAR1"
_HEAD = 65536


def _gunzip_head(head: bytes, limit: int = 4096) -> bytes | None:
    """Up to `limit` decompressed bytes of the start of a gzip stream (a truncated stream gives
    what it holds), or None if it is not valid gzip."""
    d = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        return d.decompress(head, limit)
    except zlib.error:
        return None


def _is_text(text: bytes) -> bool:
    if b"\x00" in text:
        return False
    try:
        text.decode("utf-8")
    except UnicodeDecodeError:
        try:  # a cut in the middle of a multi-byte character at the end is fine
            text[:-3].decode("utf-8")
        except UnicodeDecodeError:
            return False
    return True


def sniff_format(head: bytes) -> str | None:
    """Format of a log from its first bytes (gzip is looked through), or None."""
    from .mcap.records import looks_like_mcap
    from .serial_reader import looks_like_serial
    from .text_dump import looks_like_text_dump

    if looks_like_mcap(head):
        return "mcap"
    if looks_like_serial(head):
        return "attlog-serial"
    inner = head
    if head[:2] == _GZIP_MAGIC:
        inner = _gunzip_head(head, _HEAD)
        if inner is None:
            return None
    if not _is_text(inner[:4096]):
        return None
    if looks_like_text_dump(head):
        return "text-dump"
    if b"," in inner[:4096] or b"\n" in inner[:4096]:
        return "csv"
    return None


def _what_is(head: bytes) -> str:
    """A short description of an unrecognised file, for the error message."""
    if head.startswith(_PARQUET_MAGIC):
        return "a Parquet file (attlog output?), not an IMU log"
    if head.startswith(b"\x89PNG"):
        return "a PNG image, not an IMU log"
    if head[:2] == _GZIP_MAGIC:
        inner = _gunzip_head(head)
        if inner is None:
            return "not a valid gzip file"
        if len(head) < _HEAD and b"\n" not in inner:
            return (f"truncated gzip file: its {len(head)} bytes decompress to {len(inner)} bytes, "
                    "not even a header line")
        return "gzip-compressed, but no log format inside"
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


class _Prefixed(io.RawIOBase):
    """A stream that yields `head` and then the rest of `rest` (stdin after sniffing)."""

    def __init__(self, head: bytes, rest: IO[bytes]) -> None:
        self._head = memoryview(head)
        self._rest = rest

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        if self._head.nbytes:
            n = min(len(b), self._head.nbytes)
            b[:n] = self._head[:n]
            self._head = self._head[n:]
            return n
        data = self._rest.read(len(b))
        b[: len(data)] = data
        return len(data)


def read_log(path: str, fmt: str | None = None, *, mapping: Any = None, layout: Any = None,
             profile: Any = None, imu_topic: str | None = None, mag_topic: str | None = None,
             time: str = "header", frame: str | None = None, retime: bool = True,
             label: str | None = None) -> ImuLog:
    """Read a log in any supported format (FORMATS), in SI units.

    fmt overrides detection; mapping (tables.mapping.ColumnMapping) renames CSV columns; layout (a
    layout TOML path or object, docs/layouts.md) describes a text dump or a custom binary frame;
    profile (a device profile path or DeviceModel) turns raw counts into SI (default: the
    paper's device); imu_topic, mag_topic, time ("header"|"log") and frame ("flu"|"frd") are
    for MCAP; retime gives bursty host-side time stamps back their steady sample rate
    (attlog.timebase). Raises LogFormatError (one line naming the path) for a missing, unreadable, empty
    or unrecognised file, for anything the format's reader refuses, and for a log with fewer
    than two IMU samples whose gyro and accelerometer values are all finite. label names the
    input in messages and metadata (default: the path, "<stdin>" for "-")."""
    label = label or ("<stdin>" if path == "-" else str(path))
    if fmt is not None and fmt not in FORMATS:
        raise LogFormatError(f"unknown format {fmt!r} (known: {', '.join(FORMATS)})")
    if fmt is None and layout is not None:
        fmt = _layout_kind(layout)
    source: Any = path
    if path == "-":
        stdin = getattr(sys.stdin, "buffer", None)
        if stdin is None:
            raise LogFormatError("<stdin>: not a binary stream")
        head = stdin.read(_HEAD)
        if not head:
            raise LogFormatError("<stdin>: empty input")
        source = io.BufferedReader(_Prefixed(head, stdin))
    else:
        p = Path(path)
        if p.is_dir():
            raise LogFormatError(f"{path}: is a directory, not a log file")
        try:
            with open(p, "rb") as fh:
                head = fh.read(_HEAD)
        except FileNotFoundError:
            raise LogFormatError(f"{path}: no such file") from None
        except OSError as exc:
            raise LogFormatError(f"{path}: cannot read: {exc.strerror or exc}") from None
        if not head:
            raise LogFormatError(f"{path}: empty file")
    if fmt is None:
        fmt = sniff_format(head)
        if fmt is None:
            raise LogFormatError(f"{label}: {_what_is(head)} (formats tried: "
                                 f"{', '.join(f for f in FORMATS if f != 'binary-layout')}; "
                                 "a custom binary frame needs --layout)")
    mcap_only = [name for name, v in (("imu_topic", imu_topic), ("mag_topic", mag_topic), ("frame", frame),
                                      ("time", None if time == "header" else time)) if v is not None]
    if mcap_only and fmt != "mcap":
        raise LogFormatError(f"{label}: options {', '.join(mcap_only)} apply to MCAP input only (this is {fmt})")
    log = _read_as(source, label, fmt, mapping=mapping, layout=layout, profile=profile,
                   imu_topic=imu_topic, mag_topic=mag_topic, time=time, frame=frame)
    log = check_units(_steady_time(log) if retime else log)
    return _check_usable(check_reference_world(invalid_readings(log)), label)


def _steady_time(log: ImuLog) -> ImuLog:
    """The log with bursty (host-side) time stamps replaced by steady ones, per stream
    (attlog.timebase); meta.extra["retimed"] names the streams changed."""
    from dataclasses import replace

    from ..types import ImuSamples, MagSamples
    from ..timebase import is_bursty, regular_time_base

    changed = []
    imu, mag = log.imu, log.mag
    if is_bursty(imu.t):
        imu = ImuSamples(regular_time_base(imu.t), imu.omega_b, imu.f_b)
        changed.append("imu")
    if mag is not None and is_bursty(mag.t):
        mag = MagSamples(regular_time_base(mag.t), mag.m_b)
        changed.append("mag")
    if not changed:
        return log
    meta = replace(log.meta, extra={**log.meta.extra, "retimed": changed})
    return replace(log, imu=imu, mag=mag, meta=meta)


def _layout_kind(layout: Any) -> str:
    from .layout import load_layout

    lay = load_layout(layout) if isinstance(layout, (str, os.PathLike)) else layout
    return "binary-layout" if getattr(lay, "binary", None) is not None else "text-dump"


def _to_si(log: ImuLog | RawImuLog, profile: Any) -> ImuLog:
    if isinstance(log, ImuLog):
        return log
    from ..calibration.device_profile import load_device_profile
    from ..calibration.models import DeviceModel

    model = profile if isinstance(profile, DeviceModel) else load_device_profile(profile)
    return model.to_imu_log(log)


def _spooled(source: Any, label: str) -> tuple[str, bool]:
    """A path for readers that need a file: the path itself, or stdin copied to a temporary file."""
    if isinstance(source, (str, os.PathLike)):
        return str(source), False
    from .atomic import spool_stdin

    return str(spool_stdin(source)), True


def _read_as(source: Any, label: str, fmt: str, **opts: Any) -> ImuLog:
    if fmt == "attlog-serial":
        from .serial_reader import read_serial_log

        return read_serial_log(source, opts["profile"], label=label)
    if fmt == "binary-layout":
        from .binary_layout import read_binary_layout

        if opts["layout"] is None:
            raise LogFormatError(f"{label}: a custom binary frame needs its layout file (--layout)")
        return _to_si(read_binary_layout(_bytes_or_path(source), opts["layout"]), opts["profile"])
    if fmt == "text-dump":
        from .text_dump import read_text_dump

        return _to_si(read_text_dump(_bytes_or_path(source), opts["layout"]), opts["profile"])
    if fmt == "mcap":
        from .mcap.reader import read_mcap_log

        path, temporary = _spooled(source, label)
        try:
            return read_mcap_log(path, imu_topic=opts["imu_topic"], mag_topic=opts["mag_topic"],
                                 time=opts["time"], frame=opts["frame"])
        finally:
            if temporary:
                from .atomic import discard_spool

                discard_spool(path)
    from .tables.reader import read_csv_log

    if isinstance(source, (str, os.PathLike)):
        return read_csv_log(source, opts["mapping"])
    saved = sys.stdin  # the CSV reader takes stdin as "-"
    sys.stdin = io.TextIOWrapper(io.BytesIO(source.read()), encoding="utf-8")
    try:
        return read_csv_log("-", opts["mapping"])
    finally:
        sys.stdin = saved


def _bytes_or_path(source: Any) -> Any:
    """Paths stay paths; a stream (stdin) is read into bytes for the readers that parse in memory."""
    if isinstance(source, (str, os.PathLike)):
        return source
    return source.read()
