"""Wall time and peak memory of `attlog simulate`, which writes a flight of any length in
bounded memory (attlog.simulation.FlightStream: generated, encoded and written chunk by chunk).

Each run is a fresh process (`python -m attlog simulate --scenario paper-flight --duration D
--rate R -o OUT [--format bin --faults F] [--truth T]`), timed by wall clock, its peak RSS from
wait4's ru_maxrss; the files go to a temporary directory (or --keep DIR) and are deleted after
each run unless --keep is given. Flat memory means the same peak RSS for every duration. The
largest duration's time per simulated hour gives the extrapolation to 24 hours.

Measured on 2 cores shared with other jobs (load 4–5, so wall times are 1.5–2× an idle
machine's; numpy 2.4, numba cache warm), 1 kHz IMU, 20 Hz magnetometer, paper flight:

    format  duration             wall     CPU     peak RSS  output
    bin     1 min (60 k)         2.9 s             247 MB     1 MB
    bin     1 h   (3.6 M)        20.7 s            263 MB    88 MB   (9.8 s on a quieter machine)
    bin     24 h  (86.4 M)       10 min 44 s  347 s   270 MB  2.1 GB  (faults loss=1e-5,flips=1e-6)
    csv     1 min                4.5 s             295 MB     8 MB
    csv     1 h                  43.9 s            308 MB   486 MB   (+ 733 MB truth with --truth: 45 s, 316 MB)

Before streaming, `attlog simulate` refused more than 2 M samples (the whole flight in
memory): 30 min at 1 kHz took 39 s and 1.06 GB (bin), 31 s and 629 MB (csv).

    python benchmarks/bench_simulate.py [--hours 0.0167 1] [--rate 1000] [--formats bin csv]
        [--truth] [--faults "loss=1e-5,flips=1e-6"] [--keep DIR]
    python benchmarks/bench_simulate.py --hours 24 --formats bin     # the 24-hour dump (2.1 GB)
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run_simulate(args: list[str]) -> tuple[float, int, int]:
    """(wall s, peak RSS bytes, exit code) of `python -m attlog simulate ARGS` in a fresh process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "attlog", "simulate", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        sys.stderr.write(proc.stderr.read().decode(errors="replace") if proc.stderr else "")
    rss = usage.ru_maxrss * (1 if sys.platform == "darwin" else 1024)
    return wall, rss, proc.returncode


def one(fmt: str, hours: float, rate: float, out_dir: Path, truth: bool, faults: str | None,
        keep: bool) -> dict[str, float]:
    """Simulate `hours` of the paper flight at `rate` Hz as `fmt`; its wall, RSS and sizes."""
    out = out_dir / f"sim_{hours:g}h.{'bin' if fmt == 'bin' else 'csv'}"
    tru = out_dir / f"sim_{hours:g}h_truth.csv" if truth else None
    args = ["--scenario", "paper-flight", "--duration", f"{hours * 3600.0:g}", "--rate", f"{rate:g}", "-o", str(out)]
    if fmt == "bin":
        args += ["--format", "bin"] + (["--faults", faults] if faults else [])
    if tru is not None:
        args += ["--truth", str(tru)]
    wall, rss, code = run_simulate(args)
    if code:
        raise SystemExit(f"attlog simulate {' '.join(args)} failed ({code})")
    sizes = {"log_bytes": out.stat().st_size, "truth_bytes": tru.stat().st_size if tru is not None else 0}
    if not keep:
        for p in (out, tru):
            if p is not None:
                p.unlink(missing_ok=True)
    return {"wall_s": wall, "rss_bytes": rss, "samples": hours * 3600.0 * rate, **sizes}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, nargs="+", default=[1 / 60, 1.0], help="durations to simulate (h)")
    ap.add_argument("--rate", type=float, default=1000.0, help="IMU rate (Hz)")
    ap.add_argument("--formats", nargs="+", default=["bin", "csv"], choices=["bin", "csv"])
    ap.add_argument("--truth", action="store_true", help="write the truth file too")
    ap.add_argument("--faults", default="loss=1e-5,flips=1e-6", help="bin: damage to inject ('' for none)")
    ap.add_argument("--keep", type=Path, help="write into this directory and keep the files")
    a = ap.parse_args()
    print(f"# {platform.platform()}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    warm_dir = Path(tempfile.mkdtemp(prefix="attlog_bench_sim_"))
    run_simulate(["--duration", "60", "-o", str(warm_dir / "warm.bin"), "--format", "bin"])  # numba cache
    (warm_dir / "warm.bin").unlink(missing_ok=True)
    out_dir = a.keep or warm_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    print(f"{'format':<7}{'hours':>8}{'samples':>14}{'wall s':>10}{'µs/sample':>11}{'peak RSS MB':>13}"
          f"{'log MB':>10}{'truth MB':>10}")
    for fmt in a.formats:
        last = None
        for h in a.hours:
            r = one(fmt, h, a.rate, out_dir, a.truth, a.faults or None, a.keep is not None)
            last = (h, r)
            print(f"{fmt:<7}{h:>8.3g}{r['samples']:>14,.0f}{r['wall_s']:>10.1f}{1e6 * r['wall_s'] / r['samples']:>11.2f}"
                  f"{r['rss_bytes'] / 1e6:>13.0f}{r['log_bytes'] / 1e6:>10.0f}{r['truth_bytes'] / 1e6:>10.0f}",
                  flush=True)
        if last is not None and last[0] < 24:
            h, r = last
            print(f"{fmt:<7}{'24':>8}{24 * 3600.0 * a.rate:>14,.0f}{r['wall_s'] * 24 / h:>10.0f}   "
                  f"(extrapolated from {h:g} h; peak RSS stays ~{r['rss_bytes'] / 1e6:.0f} MB: flat)")


if __name__ == "__main__":
    main()
