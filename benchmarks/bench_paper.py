"""Time to simulate the paper flight (`attlog.simulation.simulate`, default 1 hour at 100 Hz with a
20 Hz magnetometer) and to make the paper's Fig. 5–8 (`attlog.paper_figures.make_paper_figures`
from the repository's sample logs: four EKF runs, four PNGs). Best of N, the first call of each
made beforehand (imports, numba's cache, matplotlib's font cache).

    python benchmarks/bench_paper.py [--duration 3600] [--repeat 3] [--skip-figures]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated flight length (s)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-figures", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")

    from attlog.simulation import simulate

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    print(f"best of {args.repeat}, warm:")
    s = best_of(args.repeat, lambda: simulate(duration=args.duration, seed=0))
    n = int(round(args.duration * 100.0))
    print(f"  {f'simulate paper-flight, {args.duration:g} s at 100 Hz':<44} {s:6.2f} s  ({n / s:,.0f} samples/s)")
    if not args.skip_figures:
        from attlog.paper_figures import make_paper_figures

        with tempfile.TemporaryDirectory(prefix="attlog-bench-paper-") as tmp:
            f = best_of(args.repeat, lambda: make_paper_figures(Path(tmp) / "figs"))
        print(f"  {'make_paper_figures (Fig. 5-8, PNG)':<44} {f:6.2f} s")


if __name__ == "__main__":
    main()
