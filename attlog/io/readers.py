"""One entry point for every input format: `read_log(path)` picks the reader by content.

Detection looks at the first bytes (through gzip), never at the extension alone: MCAP (its
magic), an attlog serial dump (its sync word and a valid frame), a text serial dump (mostly
numeric lines, no header), CSV (a header line of column names); the formats and their
detection are attlog.io.formats.FORMATS. `fmt` overrides it; a custom binary frame needs its
layout file (`layout`), since nothing in the bytes names it. Whatever the format, the log is
then checked the same way here: units, steady time stamps, reference world, usable samples.
"""
from __future__ import annotations

import io
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..errors import LogFormatError
from ..timebase import is_bursty, regular_time_base
from ..types import ImuLog, ImuSamples, MagSamples
from .formats import FORMATS, detect, detected_formats
from .formats.base import GZIP_MAGIC, HEAD_BYTES, gunzip_head
from .layout import load_layout
from .reference_frame import check_reference_world
from .tables.source import _PARQUET_MAGIC
from .units import check_units
from .validity import invalid_readings


#: Formats whose logs hold numbered sensor instances (read_log's imu_instance, mag_instance).
INSTANCE_FORMATS = ("ulog", "dataflash", "tlog")
#: Formats of ROS recordings (read_log's imu_topic, mag_topic, time, frame).
ROS_FORMATS = ("mcap", "rosbag2", "rosbag1")


def sniff_format(head: bytes) -> str | None:
    """Format of a log from its first bytes (gzip is looked through), or None (attlog.io.formats.detect)."""
    return detect(head)


def _what_is(head: bytes) -> str:
    """A short description of an unrecognised file, for the error message."""
    if head.startswith(_PARQUET_MAGIC):
        return "a Parquet file (attlog output?), not an IMU log"
    if head.startswith(b"\x89PNG"):
        return "a PNG image, not an IMU log"
    if head[:2] == GZIP_MAGIC:
        inner = gunzip_head(head)
        if inner is None:
            return "not a valid gzip file"
        if len(head) < HEAD_BYTES and b"\n" not in inner:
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
             label: str | None = None, imu_instance: int | None = None, raw_scale: Any = None,
             mag_instance: int | None = None, board_rotation: Any = None) -> ImuLog:
    """Read a log in any supported format (attlog.io.formats.FORMATS), in SI units.

    fmt overrides detection; mapping (tables.mapping.ColumnMapping, or the path of a mapping TOML
    file, docs/formats.md) renames CSV columns and says their units and axes; layout (a
    layout TOML path or object, docs/layouts.md) describes a text dump or a custom binary frame;
    profile (a device profile path or DeviceModel) turns raw counts into SI (default: the
    paper's device); imu_topic, mag_topic, time ("header"|"log") and frame ("flu"|"frd") are
    for MCAP; imu_instance and mag_instance choose the sensor instance of a flight-controller log
    (INSTANCE_FORMATS; default 0, the primary); retime gives bursty host-side time stamps back their steady sample rate
    (attlog.timebase); board_rotation ("roll=180,yaw=90", "ROLL_180_YAW_90", (roll, pitch, yaw) in
    degrees: attlog.io.board_rotation) turns the sensor axes of a board mounted turned into the
    body's, v_b = C_bs · v_s, for gyro, accelerometer, magnetometer and reference. Raises LogFormatError (one line naming the path) for a missing, unreadable, empty
    or unrecognised file, for anything the format's reader refuses, and for a log with fewer
    than two IMU samples whose gyro and accelerometer values are all finite. label names the
    input in messages and metadata (default: the path, "<stdin>" for "-"). raw_scale ("G,A,M" or
    three numbers: rad/s, m/s² and µT per count) reads a MAVLink tlog's RAW_IMU counts."""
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
        head = stdin.read(HEAD_BYTES)
        if not head:
            raise LogFormatError("<stdin>: empty input")
        source = io.BufferedReader(_Prefixed(head, stdin))
    else:
        p = Path(path)
        if p.is_dir():
            raise LogFormatError(f"{path}: is a directory, not a log file")
        try:
            with open(p, "rb") as fh:
                head = fh.read(HEAD_BYTES)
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
                                 f"{', '.join(detected_formats())}; "
                                 "a custom binary frame needs --layout)")
    mcap_only = [name for name, v in (("imu_topic", imu_topic), ("mag_topic", mag_topic), ("frame", frame),
                                      ("time", None if time == "header" else time)) if v is not None]
    if mcap_only and fmt not in ROS_FORMATS:
        raise LogFormatError(f"{label}: options {', '.join(mcap_only)} apply to MCAP input only, and to ROS bags "
                             f"(rosbag2, rosbag1; this is {fmt})")
    instance = [name for name, v in (("imu_instance (--imu)", imu_instance), ("mag_instance (--mag)", mag_instance))
                if v is not None]
    if instance and fmt not in INSTANCE_FORMATS:
        raise LogFormatError(f"{label}: options {', '.join(instance)} apply to flight-controller logs only "
                             f"({', '.join(INSTANCE_FORMATS)}; this is {fmt})")
    if raw_scale is not None and fmt != "tlog":
        raise LogFormatError(f"{label}: option raw_scale (--raw-scale) applies to MAVLink tlogs only (this is {fmt})")
    for name, v in (("imu_instance", imu_instance), ("mag_instance", mag_instance)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0):
            raise LogFormatError(f"{label}: {name} must be an instance number >= 0, got {v!r}")
    if mapping is not None and fmt != "csv":
        raise LogFormatError(f"{label}: a column mapping applies to CSV input only (this is {fmt})")
    if isinstance(mapping, (str, os.PathLike)):
        from .tables.mapping import load_mapping

        mapping = load_mapping(mapping)
    log = FORMATS[fmt].read(source, label, mapping=mapping, layout=layout, profile=profile,
                            imu_topic=imu_topic, mag_topic=mag_topic, time=time, frame=frame,
                            imu_instance=imu_instance, mag_instance=mag_instance, raw_scale=raw_scale)
    if board_rotation is not None:
        from .board_rotation import rotate_log

        log = rotate_log(log, board_rotation)
    log = check_units(_steady_time(log) if retime else log)
    return _check_usable(check_reference_world(invalid_readings(log)), label)


def _steady_time(log: ImuLog) -> ImuLog:
    """The log with bursty (host-side) time stamps replaced by steady ones, per stream
    (attlog.timebase); meta.extra["retimed"] names the streams changed."""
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
    lay = load_layout(layout) if isinstance(layout, (str, os.PathLike)) else layout
    return "binary-layout" if getattr(lay, "binary", None) is not None else "text-dump"
