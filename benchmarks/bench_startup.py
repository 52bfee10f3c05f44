"""Start-up and first-run time of the `attlog` command, each case a fresh process.

Cases: `attlog run LOG` with numba's compile cache empty (a new temporary NUMBA_CACHE_DIR for
every repetition, so each one compiles everything it needs), the same with `--smooth`, both
again with the cache warm (the cache filled once beforehand, then kept), and `attlog --help`,
`attlog --version`. Each run writes its table and its two figures into a temporary directory
(`-o DIR/f.csv --plots DIR/`), so nothing lands beside the log. Prints the median and the
minimum wall time of each case, its median CPU time (user + system, of the process and its
children) and the load average before it: the machine may be shared, and wall time counts
what others run meanwhile.

    python benchmarks/bench_startup.py [--log sample_logs/flight.bin] [--repeat 5] [--cold-repeat 3]
"""
from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def attlog_command() -> list[str]:
    """The console script beside this interpreter (what a user runs), else `python -m attlog`."""
    script = Path(sys.executable).parent / "attlog"
    return [str(script)] if script.exists() else [sys.executable, "-m", "attlog"]


def timed(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one run of cmd in a fresh process; it must succeed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.strip()[-500:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def run_case(name: str, args: list[str], repeat: int, cache_dir: str | None) -> None:
    """Time `attlog ARGS` `repeat` times; cache_dir None gives every repetition an empty cache."""
    load = os.getloadavg()[0]
    walls, cpus = [], []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory(prefix="attlog-bench-startup-") as tmp:
            env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir or str(Path(tmp) / "numba-cache")}
            out = [a.replace("{out}", tmp) for a in args]
            wall, cpu = timed(attlog_command() + out, env)
        walls.append(wall)
        cpus.append(cpu)
    print(f"  {name:<24} median {statistics.median(walls):6.2f} s   min {min(walls):6.2f} s   "
          f"(cpu median {statistics.median(cpus):6.2f} s; load before {load:.1f}; {repeat} runs)")
    sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default="sample_logs/flight.bin", help="log to run (relative to the repository)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per warm case and per --help / --version")
    ap.add_argument("--cold-repeat", type=int, default=3, help="runs per cold case (each compiles everything)")
    args = ap.parse_args()

    import numba
    import numpy as np

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}, numba {numba.__version__}")
    print(f"command: {' '.join(attlog_command())}; log {args.log}")
    run_args = ["run", args.log, "-o", "{out}/f.csv", "--plots", "{out}/"]
    smooth_args = run_args + ["--smooth"]
    warm_cache = tempfile.mkdtemp(prefix="attlog-bench-startup-cache-")
    try:
        run_case("cold run", run_args, args.cold_repeat, None)
        run_case("cold run --smooth", smooth_args, args.cold_repeat, None)
        run_case("fill the cache", smooth_args, 1, warm_cache)
        run_case("warm run", run_args, args.repeat, warm_cache)
        run_case("warm run --smooth", smooth_args, args.repeat, warm_cache)
        run_case("--help", ["--help"], args.repeat, warm_cache)
        run_case("--version", ["--version"], args.repeat, warm_cache)
    finally:
        shutil.rmtree(warm_cache, ignore_errors=True)


if __name__ == "__main__":
    main()
