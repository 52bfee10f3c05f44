"""Read rate of the text readers: a CSV log (default 200 000 rows, t + gyro + accel, written by
pyarrow) through `read_csv_log`, and a text serial dump (default an hour at 100 Hz: 360 000 IMU
lines, a 20 Hz magnetometer, 100 junk lines) through `read_text_dump`. Each file is read once to
warm up (imports, pyarrow's thread pool), then best of N: seconds, rows/s and MB/s.

    python benchmarks/bench_readers.py [--csv-rows 200000] [--dump-seconds 3600] [--repeat 5]
"""
from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np


def best_of(repeat: int, fn) -> float:
    fn()  # warm-up
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def csv_file(path: Path, n: int) -> Path:
    import pyarrow as pa
    import pyarrow.csv as pacsv

    rng = np.random.default_rng(0)
    cols = {"t": np.arange(n) * 0.005}
    for name in ("gx", "gy", "gz", "ax", "ay", "az"):
        cols[name] = np.round(rng.normal(size=n), 6)
    pacsv.write_csv(pa.table(cols), path, pacsv.WriteOptions(quoting_header="none"))
    return path


def dump_file(path: Path, seconds: float) -> tuple[Path, int]:
    from attlog.io.text_dump import write_text_dump
    from attlog.types import ImuLog, ImuSamples, MagSamples

    n = int(round(seconds * 100.0))
    rng = np.random.default_rng(1)
    t = np.arange(n) * 0.01
    mt = t[::5]
    log = ImuLog(
        ImuSamples(t, np.round(rng.normal(0, 0.3, (n, 3)), 5), np.round(rng.normal(0, 3, (n, 3)), 4)),
        MagSamples(mt, np.round(rng.normal(0, 30, (mt.size, 3)), 2)),
    )
    write_text_dump(path, log, noise_lines=100)
    return path, n


def report(label: str, rows: int, path: Path, seconds: float) -> None:
    mb = path.stat().st_size / 1e6
    print(f"  {label:<44} {seconds:6.3f} s  {rows / seconds:12,.0f} rows/s  {mb / seconds:7.1f} MB/s  ({mb:.1f} MB)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--csv-rows", type=int, default=200_000)
    ap.add_argument("--dump-seconds", type=float, default=3600.0, help="length of the 100 Hz text dump")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    from attlog.io.tables.reader import read_csv_log
    from attlog.io.text_dump import read_text_dump

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    print(f"best of {args.repeat}, warm:")
    with tempfile.TemporaryDirectory(prefix="attlog-bench-readers-") as tmp:
        d = Path(tmp)
        path = csv_file(d / "big.csv", args.csv_rows)
        report(f"read_csv_log, {args.csv_rows:,} rows", args.csv_rows, path,
               best_of(args.repeat, lambda: read_csv_log(path)))
        dump, n = dump_file(d / "dump.txt", args.dump_seconds)
        report(f"read_text_dump, {args.dump_seconds:g} s at 100 Hz", n, dump,
               best_of(args.repeat, lambda: read_text_dump(dump)))


if __name__ == "__main__":
    main()
