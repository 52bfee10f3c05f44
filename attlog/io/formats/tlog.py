"""MAVLink telemetry logs (docs/formats.md, "MAVLink tlog"): the IMU, magnetometer and attitude
messages a ground station recorded, decoded and CRC-checked here (attlog.io.tlog)."""
from __future__ import annotations

from typing import Any

from .base import bytes_or_path

NAME = "tlog"
DESCRIPTION = "MAVLink telemetry log (.tlog: HIGHRES_IMU, SCALED_IMU, RAW_IMU, ATTITUDE)"
SUFFIXES = (".tlog",)
MAGIC = None  # records start with a time stamp: detected by whole records (attlog.io.tlog.looks_like_tlog)
AUTO = True


def detect(head: bytes) -> bool:
    from ..tlog import looks_like_tlog  # numpy: not at `attlog --help` (base.py)

    return looks_like_tlog(head)


def read(source: Any, label: str, *, imu_instance: int | None = None, mag_instance: int | None = None,
         raw_scale: Any = None, **_: Any) -> Any:
    from ..tlog import read_tlog_log  # as in detect

    return read_tlog_log(bytes_or_path(source), label, imu_instance=imu_instance, mag_instance=mag_instance,
                         raw_scale=raw_scale)


def info(path: str) -> dict[str, Any]:
    """attlog.io.tlog.tlog_info: frames, messages, systems, IMU instances, damage."""
    from ..tlog import tlog_info  # as in detect

    return tlog_info(path)
