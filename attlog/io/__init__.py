"""Readers and writers of log and result files (docs/formats.md).

One module per format: ``csv_log`` (CSV IMU logs in, attitude tables out), ``atomic``
(atomic file output). This package never imports attlog.estimation (beyond the quaternion
helpers), report or matplotlib. Names below are imported lazily so that ``import attlog.io``
stays cheap (pyarrow loads on first use).
"""
from __future__ import annotations

from typing import Any

_LAZY = {
    "atomic_output": "attlog.io.atomic",
    "atomic_write": "attlog.io.atomic",
    "ColumnMapping": "attlog.io.csv_log",
    "load_mapping": "attlog.io.csv_log",
    "read_csv_log": "attlog.io.csv_log",
    "write_log_csv": "attlog.io.csv_log",
    "write_attitude_csv": "attlog.io.csv_log",
    "write_attitude_parquet": "attlog.io.csv_log",
    "read_attitude_table": "attlog.io.csv_log",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'attlog.io' has no attribute {name!r}")
