"""attlog's serial protocol dump (docs/serial.md): CRC-checked binary frames of raw counts,
turned into SI by a device profile (attlog.io.serial_reader, attlog.io.serial_writer)."""
from __future__ import annotations

from typing import Any

NAME = "attlog-serial"
DESCRIPTION = "attlog serial protocol dump (CRC-checked frames of raw counts)"
SUFFIXES = (".bin",)
MAGIC = None  # frames are found anywhere in the head, by their sync word and CRC
AUTO = True


def detect(head: bytes) -> bool:
    """At least one CRC-valid attlog frame of a known type in the head."""
    from ..serial_reader import looks_like_serial  # numpy: not at `attlog --help` (base.py)

    return looks_like_serial(head)


def read(source: Any, label: str, *, profile: Any = None, **_: Any) -> Any:
    from ..serial_reader import read_serial_log  # numpy, numba: as in detect

    return read_serial_log(source, profile, label=label)


def write(*args: Any, **kwargs: Any) -> Any:
    """attlog.io.serial_writer.write_serial_dump."""
    from ..serial_writer import write_serial_dump  # as in detect

    return write_serial_dump(*args, **kwargs)
