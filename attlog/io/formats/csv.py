"""CSV IMU logs (docs/formats.md): a header line of column names, the default schema or a
column mapping; plain or gzip (attlog.io.tables). Also the CSV output (.csv, .csv.gz, or '-'
for stdout), the default one."""
from __future__ import annotations

import io
import os
import sys
from typing import Any

from .base import text_head

NAME = "csv"
DESCRIPTION = "CSV with a header line (default schema t,gx..mz[,qw..qz], or --mapping)"
SUFFIXES = (".csv", ".csv.gz")
MAGIC = None
AUTO = True

OUTPUT_SUFFIXES = (".csv", ".csv.gz")
TABLE = True


def detect(head: bytes) -> bool:
    """Text (gzip looked through) with lines or commas in its first 4 KiB: tried last."""
    text = text_head(head)
    return text is not None and (b"," in text[:4096] or b"\n" in text[:4096])


def read(source: Any, label: str, *, mapping: Any = None, **_: Any) -> Any:
    from ..tables.reader import read_csv_log  # pyarrow: not at `attlog --help` (base.py)

    if isinstance(source, (str, os.PathLike)):
        return read_csv_log(source, mapping)
    saved = sys.stdin  # the CSV reader takes stdin as "-"
    sys.stdin = io.TextIOWrapper(io.BytesIO(source.read()), encoding="utf-8")
    try:
        return read_csv_log("-", mapping)
    finally:
        sys.stdin = saved


def write(*args: Any, **kwargs: Any) -> Any:
    """attlog.io.tables.writers.write_log_csv: a log in the default schema."""
    from ..tables.writers import write_log_csv  # as in read

    return write_log_csv(*args, **kwargs)


def write_log(path: str, log: Any, *, protect: Any = ()) -> None:
    write(path, log, protect=protect)
