"""ArduPilot DataFlash flight logs (docs/formats.md, "ArduPilot DataFlash"): IMU, MAG and ATT
(the onboard attitude as reference) messages described by the log's own FMT records
(attlog.io.dataflash)."""
from __future__ import annotations

from typing import Any

from .base import bytes_or_path

NAME = "dataflash"
DESCRIPTION = "ArduPilot DataFlash flight log (.bin: IMU, MAG, ATT messages)"
SUFFIXES = (".bin",)
MAGIC = b"\xa3\x95\x80"  # the first message: the FMT record describing FMT (attlog.io.dataflash.MAGIC)
AUTO = True


def detect(head: bytes) -> bool:
    return head.startswith(MAGIC)


def read(source: Any, label: str, *, imu_instance: int | None = None, mag_instance: int | None = None,
         **_: Any) -> Any:
    from ..dataflash import read_dataflash_log  # numpy: not at `attlog --help` (base.py)

    return read_dataflash_log(bytes_or_path(source), label, imu_instance=imu_instance, mag_instance=mag_instance)


def info(path: str) -> dict[str, Any]:
    """attlog.io.dataflash.dataflash_info: message types, rates, instances, parameters, damage."""
    from ..dataflash import dataflash_info  # as in read

    return dataflash_info(path)
