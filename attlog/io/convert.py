"""`attlog convert`: any log attlog reads → CSV, CSV.gz, Parquet or MCAP (docs/mcap.md, "convert").

Reading goes through :func:`attlog.io.readers.read_log` (format detection by content).
Writing is chosen by the destination's name (attlog.io.formats.OUTPUTS, each format's
write_log):

* ``.mcap`` — :func:`attlog.io.mcap.writer.write_mcap_log` (ROS 2 bag, sensor_msgs CDR);
* ``.parquet`` — :func:`attlog.io.tables.writers.write_log_parquet`: the columns of the CSV
  default schema;
* anything else (``.csv``, ``.csv.gz``, ``-`` for stdout) — :func:`attlog.io.tables.writers.write_log_csv`.

Every IMU and magnetometer sample is kept on its own time base, with the absolute start
(meta.t0_utc_ns) and the source-clock offset (meta.extra["t_first_s"]) carried over: CSV →
MCAP → CSV gives back the same samples (times to the nanosecond, MCAP's resolution; gyro and
accelerometer values bit for bit; the field within 1 ulp through tesla; the reference attitude
within a few ulp through ENU/FLU).
"""
from __future__ import annotations

from typing import Any

from ..types import ReadReport
from .formats import output_format
from .readers import read_log

__all__ = ["convert"]


def convert(src: str, dst: str, *, fmt: str | None = None, **reader_options: Any) -> ReadReport:
    """Read `src` (any format attlog reads; `fmt` overrides detection) and write it to `dst` in
    the format its name says (attlog.io.formats.output_format), atomically and never onto `src`.

    reader_options: those of attlog.io.readers.read_log (mapping, layout, profile, MCAP topics...).
    Returns the input's ReadReport, with what was written added to its counts
    ("written imu", "written mag", ...)."""
    log = read_log(src, fmt, **reader_options)
    protect = [src] if src != "-" else []
    written: dict[str, int] = {"imu": len(log.imu)}
    if log.mag is not None:
        written["mag"] = len(log.mag)
    if log.reference is not None:
        written["reference"] = len(log.reference)
    counted = output_format(dst).write_log(dst, log, protect=protect)
    if counted is not None:
        written = counted
    report = log.report
    counts = dict(report.counts)
    counts.update({f"written {k}": int(v) for k, v in written.items()})
    return ReadReport(rows=report.rows, skipped=dict(report.skipped), counts=counts)
