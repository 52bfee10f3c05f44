"""A text serial dump (docs/formats.md, docs/layouts.md): lines of numbers as a board prints
them, no header; the default layout or one from a layout file (attlog.io.text_dump)."""
from __future__ import annotations

from typing import Any

from .base import bytes_or_path, text_head, to_si

NAME = "text-dump"
DESCRIPTION = "text serial dump (lines of numbers, no header; --layout for other layouts)"
SUFFIXES = (".txt",)
MAGIC = None
AUTO = True


def detect(head: bytes) -> bool:
    """Text (gzip looked through) whose lines are mostly data lines of the default layout."""
    if text_head(head) is None:
        return False
    from ..text_dump import looks_like_text_dump  # numpy, pyarrow: not at `attlog --help` (base.py)

    return looks_like_text_dump(head)


def read(source: Any, label: str, *, layout: Any = None, profile: Any = None, **_: Any) -> Any:
    from ..text_dump import read_text_dump  # as in detect

    return to_si(read_text_dump(bytes_or_path(source), layout), profile)


def write(*args: Any, **kwargs: Any) -> Any:
    """attlog.io.text_dump.write_text_dump."""
    from ..text_dump import write_text_dump  # as in detect

    return write_text_dump(*args, **kwargs)
