"""Readers and writers of log and result files (docs/formats.md).

One module per format in ``formats`` (detection, reading, info and writing of each input
format), with the readers and writers they delegate to: ``tables`` (CSV / Parquet IMU logs in,
attitude tables out), ``mcap`` (MCAP in and out), ``serial_reader`` / ``serial_writer``,
``text_dump``, ``layout`` / ``binary_layout``. This package never imports attlog.estimation,
calibration's fitting code, report or the pipeline (tests/test_layers.py). Names below are
imported lazily so that ``import attlog.io`` stays cheap (pyarrow loads on first use).
"""
from __future__ import annotations

from typing import Any

_LAZY = {
    "atomic_output": "attlog.atomic",
    "atomic_write": "attlog.atomic",
    "ColumnMapping": "attlog.io.tables.mapping",
    "load_mapping": "attlog.io.tables.mapping",
    "read_csv_log": "attlog.io.tables.reader",
    "write_log_csv": "attlog.io.tables.writers",
    "write_attitude_csv": "attlog.io.tables.writers",
    "write_attitude_parquet": "attlog.io.tables.writers",
    "read_attitude_table": "attlog.io.tables.reader",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib  # the lazy table above: pyarrow loads on first use

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'attlog.io' has no attribute {name!r}")
