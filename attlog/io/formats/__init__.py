"""The formats attlog reads and writes: one module per format (base.py says what each
provides), and one registry of each kind, from which detection, the --format choices, the
output suffixes and the help texts are all built.

Adding an input format: a module here (NAME, DESCRIPTION, SUFFIXES, MAGIC, AUTO, detect, read;
info and write where they exist), its line in FORMATS, its tests. Adding an output format: a
module with NAME, OUTPUT_SUFFIXES, TABLE and write_log, its line in OUTPUTS (and, for a table
format, its writer in attlog.io.tables.writers.open_table).
"""
from __future__ import annotations

from pathlib import Path
from types import ModuleType

from . import binary_layout, csv, dataflash, mcap, parquet, rosbag1, rosbag2, serial, text_dump, tlog, ulog

#: Input formats by name, in the order they are listed and (after those with a magic number)
#: tried by detection; "binary-layout" needs a layout and is never detected.
FORMATS: dict[str, ModuleType] = {m.NAME: m for m in (serial, mcap, rosbag2, rosbag1, ulog, dataflash, tlog,
                                                           text_dump, csv, binary_layout)}

#: Output formats by name; the first is the default (stdout, and names no suffix claims).
OUTPUTS: dict[str, ModuleType] = {m.NAME: m for m in (csv, parquet, mcap)}

#: Name endings that choose an output format, in OUTPUTS' order.
OUTPUT_SUFFIXES: tuple[str, ...] = tuple(s for m in OUTPUTS.values() for s in m.OUTPUT_SUFFIXES)
#: Those of the table formats (column selection, chunk-by-chunk writing).
TABLE_SUFFIXES: tuple[str, ...] = tuple(s for m in OUTPUTS.values() if m.TABLE for s in m.OUTPUT_SUFFIXES)
#: Every name ending of the formats attlog reads and writes, once each, in registry order.
NAME_SUFFIXES: tuple[str, ...] = tuple(dict.fromkeys(
    [s for m in FORMATS.values() for s in m.SUFFIXES] + list(OUTPUT_SUFFIXES)))


def or_list(items: tuple[str, ...] | list[str]) -> str:
    """'a, b, c or d', for help texts."""
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


def detect(head: bytes) -> str | None:
    """The format of a log from its first bytes (attlog.io.formats.base.HEAD_BYTES; gzip is
    looked through by the text formats), or None. A magic number at byte 0 is conclusive;
    the other formats are tried in FORMATS' order."""
    for f in FORMATS.values():
        if f.AUTO and f.MAGIC is not None and head.startswith(f.MAGIC):
            return f.NAME
    for f in FORMATS.values():
        if f.AUTO and f.MAGIC is None and f.detect(head):
            return f.NAME
    return None


def detected_formats() -> list[str]:
    """The formats detection tries (for messages)."""
    return [name for name, f in FORMATS.items() if f.AUTO]


def output_format(path: str | Path) -> ModuleType:
    """The output format a destination's name chooses (OUTPUT_SUFFIXES, case as written);
    '-' (stdout) and names no suffix claims are the default, CSV."""
    if str(path) != "-":
        name = Path(path).name
        for f in OUTPUTS.values():
            if name.endswith(f.OUTPUT_SUFFIXES):
                return f
    return next(iter(OUTPUTS.values()))


__all__ = ["FORMATS", "NAME_SUFFIXES", "OUTPUTS", "OUTPUT_SUFFIXES", "TABLE_SUFFIXES", "detect", "detected_formats", "or_list",
           "output_format"]
