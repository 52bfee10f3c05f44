"""A custom binary frame described by a layout file (docs/layouts.md; attlog.io.binary_layout).
Nothing in its bytes names it, so it is never detected: it is read with --layout."""
from __future__ import annotations

from typing import Any

from .base import bytes_or_path, to_si

NAME = "binary-layout"
DESCRIPTION = "custom binary frames described by a layout file (--layout)"
SUFFIXES = (".bin",)
MAGIC = None
AUTO = False


def detect(head: bytes) -> bool:
    """False: a custom frame is only known from its layout (attlog.io.binary_layout.looks_like_binary_layout)."""
    return False


def read(source: Any, label: str, *, layout: Any = None, profile: Any = None, **_: Any) -> Any:
    if layout is None:
        from ...errors import LogFormatError  # not at the top: `attlog --help` reads this module

        raise LogFormatError(f"{label}: a custom binary frame needs its layout file (--layout)")
    from ..binary_layout import read_binary_layout  # numpy: not at `attlog --help` (base.py)

    return to_si(read_binary_layout(bytes_or_path(source), layout), profile)


def write(*args: Any, **kwargs: Any) -> Any:
    """attlog.io.binary_layout.write_binary_layout."""
    from ..binary_layout import write_binary_layout  # as in read

    return write_binary_layout(*args, **kwargs)
