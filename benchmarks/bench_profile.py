"""Where one warm `attlog run` spends its time: a cProfile of attlog.pipeline.run on a 1-hour
100 Hz serial dump (the paper flight through the paper's board, 20 Hz magnetometer), after one
run that loads the compiled kernels, summarised per stage.

Stages are the pipeline's own functions, by their cumulative time inside the profiled run:
reading (the serial decoder and the table of samples), the estimate (the compiled filter loop
alone, and everything around it: initialisation, accel+mag measurements, the
magnetometer-delay estimate, packing the results), writing the table, the figures (their data
decimated chunk by chunk, then drawn and saved). Then the 20 functions with the most time of
their own. cProfile slows Python code more than compiled kernels: shares, not absolute times.

    python benchmarks/bench_profile.py [--duration 3600] [--rate 100] [--output parquet]
        [--plots] [--smooth] [--keep DIR]
"""
from __future__ import annotations

import argparse
import cProfile
import os
import platform
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: (stage, function name as pstats keys it: file suffix, function) — cumulative time of each.
STAGES = (
    ("whole run (pipeline.run)", "pipeline/compose.py", "run"),
    ("read: serial decode", "io/serial_reader.py", "read_serial_raw"),
    ("read: open the source", "pipeline/sources.py", "open_source"),
    ("estimate: filter loop (compiled)", "estimation/stream.py", "run_kernel"),
    ("estimate: accel+mag measurements", "estimation/measurements.py", "accel_mag_measurements"),
    ("estimate: kernel inputs per chunk", "estimation/stream.py", "chunk_inputs"),
    ("estimate: initialisation", "estimation/initialisation.py", "initialise"),
    ("estimate: magnetometer delay", "calibration/timing.py", "mag_delay"),
    ("write: table", "pipeline/outputs.py", "add"),
    ("figures: decimate", "pipeline/figures.py", "add"),
    ("figures: draw and save", "pipeline/figures.py", "draw"),
)


def make_dump(directory: Path, duration: float, rate: float) -> Path:
    """The simulated dump, made once with `attlog simulate --format bin`."""
    path = directory / f"paper-flight-{int(duration)}s-{int(rate)}hz.bin"
    if not path.exists():
        subprocess.run([sys.executable, "-m", "attlog", "simulate", "-o", str(path), "--format", "bin",
                        "--duration", str(duration), "--rate", str(rate), "--seed", "1"], check=True,
                       stdout=subprocess.DEVNULL)
    return path


def cumulative(stats: pstats.Stats, suffix: str, name: str) -> float:
    """Cumulative seconds of every function `name` defined in a file ending in `suffix`."""
    total = 0.0
    for (file, _, func), (_, _, _, ct, _) in stats.stats.items():  # type: ignore[attr-defined]
        if func == name and file.replace(os.sep, "/").endswith(suffix):
            total += ct
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--output", default="parquet", help="output format: parquet, csv, ...")
    ap.add_argument("--plots", action="store_true", help="draw the two figures too")
    ap.add_argument("--smooth", action="store_true")
    ap.add_argument("--keep", type=Path, default=None, help="make the dump in (and reuse it from) DIR")
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    from attlog.pipeline import run

    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        dump = make_dump(work, args.duration, args.rate)
        out = Path(tmp) / f"out.{args.output}"
        plots = str(Path(tmp) / "plots") if args.plots else None
        t0 = time.perf_counter()
        run(str(dump), str(out), plots, smooth=args.smooth)  # loads (or compiles) the kernels
        warm = time.perf_counter() - t0
        t0 = time.perf_counter()
        run(str(dump), str(out), plots, smooth=args.smooth)
        unprofiled = time.perf_counter() - t0
        prof = cProfile.Profile()
        prof.enable()
        run(str(dump), str(out), plots, smooth=args.smooth)
        prof.disable()
    stats = pstats.Stats(prof)
    total = cumulative(stats, *STAGES[0][1:])
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"log: {dump.name} ({args.duration:g} s at {args.rate:g} Hz), output .{args.output}"
          f"{', figures' if args.plots else ''}{', smoothed' if args.smooth else ''}")
    print(f"first run {warm:.2f} s, second run {unprofiled:.2f} s unprofiled, {total:.2f} s under cProfile")
    print(f"{'stage':<40} {'s (profiled)':>12} {'share':>7}")
    for label, suffix, name in STAGES:
        c = cumulative(stats, suffix, name)
        print(f"{label:<40} {c:12.3f} {100.0 * c / total:6.1f}%")
    print("\nthe 20 functions with the most time of their own:")
    stats.sort_stats("tottime").print_stats(20)


if __name__ == "__main__":
    main()
