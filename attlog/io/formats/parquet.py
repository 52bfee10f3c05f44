"""Parquet output (docs/output.md): the table's columns with the metadata in the schema
(attlog.io.tables.writers). attlog reads Parquet tables back (read_attitude_table) but not as
an IMU log, so this is an output format only."""
from __future__ import annotations

from typing import Any

NAME = "parquet"
OUTPUT_SUFFIXES = (".parquet",)
TABLE = True


def write_log(path: str, log: Any, *, protect: Any = ()) -> None:
    from ..tables.writers import write_log_parquet  # pyarrow: not at `attlog --help` (base.py)

    write_log_parquet(path, log, protect=protect)
