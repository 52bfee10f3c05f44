"""PX4 ULog flight logs (docs/formats.md, "PX4 ULog"): sensor_combined, the magnetometer and the
onboard attitude as reference, read with pyulog (attlog.io.ulog)."""
from __future__ import annotations

from typing import Any

from .base import bytes_or_path

NAME = "ulog"
DESCRIPTION = "PX4 ULog flight log (.ulg: sensor_combined, magnetometer, vehicle_attitude)"
SUFFIXES = (".ulg",)
MAGIC = b"ULog\x01\x12\x35"  # attlog.io.ulog.ULOG_MAGIC (the file version byte follows)
AUTO = True


def detect(head: bytes) -> bool:
    return head.startswith(MAGIC)


def read(source: Any, label: str, *, imu_instance: int | None = None, mag_instance: int | None = None,
         **_: Any) -> Any:
    from ..ulog import read_ulog_log  # numpy, pyulog: not at `attlog --help` (base.py)

    return read_ulog_log(bytes_or_path(source), label, imu_instance=imu_instance, mag_instance=mag_instance)


def info(path: str) -> dict[str, Any]:
    """attlog.io.ulog.ulog_info: topics and instances, rates, dropouts, the parameters used."""
    from ..ulog import ulog_info  # as in read

    return ulog_info(path)
