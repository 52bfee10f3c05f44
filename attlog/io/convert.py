"""`attlog convert`: any log attlog reads → CSV, CSV.gz, Parquet or MCAP (docs/mcap.md, "convert").

Reading goes through :func:`attlog.io.readers.read_log` (format detection by content), or
straight to :func:`attlog.io.mcap.reader.read_mcap_log` when MCAP reader options are given and
the dispatcher does not take them. Writing is chosen by the destination's name:

* ``.mcap`` — :func:`attlog.io.mcap.writer.write_mcap_log` (ROS 2 bag, sensor_msgs CDR);
* ``.parquet`` — :func:`write_log_parquet`: the columns of the CSV default schema;
* anything else (``.csv``, ``.csv.gz``, ``-`` for stdout) — :func:`attlog.io.tables.writers.write_log_csv`.

Every IMU and magnetometer sample is kept on its own time base, with the absolute start
(meta.t0_utc_ns) and the source-clock offset (meta.extra["t_first_s"]) carried over: CSV →
MCAP → CSV gives back the same samples (times to the nanosecond, MCAP's resolution; gyro and
accelerometer values bit for bit; the field within 1 ulp through tesla; the reference attitude
within a few ulp through ENU/FLU).
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any


from attlog.errors import LogFormatError
from attlog.types import ImuLog, ReadReport

__all__ = ["convert", "output_format", "write_log_parquet"]

PathLike = str | os.PathLike[str]

def output_format(dst: str) -> str:
    """"mcap", "parquet" or "csv" from the destination name."""
    name = str(dst).lower()
    if name.endswith(".mcap"):
        return "mcap"
    if name.endswith(".parquet"):
        return "parquet"
    return "csv"


def write_log_parquet(path: PathLike, log: ImuLog, *, protect: Sequence[PathLike] = ()) -> Path:
    """Write `log` as Parquet with the columns and metadata of the CSV default schema
    (t, gx gy gz, ax ay az, mx my mz, qw qx qy qz; nulls where a stream has no sample), atomically."""
    from attlog.io.tables.writers import write_attitude_parquet

    from attlog.io.tables.writers import log_table

    columns, md = log_table(log)
    return write_attitude_parquet(path, columns, md, protect=protect)


def convert(src: str, dst: str, *, fmt: str | None = None, **reader_options: Any) -> ReadReport:
    """Read `src` (any format attlog reads; `fmt` overrides detection) and write it to `dst` in
    the format its name says (see the module docstring), atomically and never onto `src`.

    reader_options: those of attlog.io.readers.read_log (mapping, layout, profile, MCAP topics...).
    Returns the input's ReadReport, with what was written added to its counts
    ("written imu", "written mag", ...)."""
    from attlog.io.readers import read_log

    log = read_log(src, fmt, **reader_options)
    kind = output_format(dst)
    protect = [src] if src != "-" else []
    written: dict[str, int] = {"imu": len(log.imu)}
    if log.mag is not None:
        written["mag"] = len(log.mag)
    if log.reference is not None:
        written["reference"] = len(log.reference)
    if kind == "mcap":
        if dst == "-":
            raise LogFormatError("MCAP output needs a file path, not '-'")
        from attlog.io.mcap.writer import write_mcap_log

        _, written = write_mcap_log(dst, log, protect=protect)
    elif kind == "parquet":
        write_log_parquet(dst, log, protect=protect)
    else:
        from attlog.io.tables.writers import write_log_csv

        write_log_csv(dst, log, protect=protect)
    report = log.report
    counts = dict(report.counts)
    counts.update({f"written {k}": int(v) for k, v in written.items()})
    return ReadReport(rows=report.rows, skipped=dict(report.skipped), counts=counts)
