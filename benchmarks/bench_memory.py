"""Peak memory and wall time of `attlog run` on long serial dumps, and the
end-to-end aim: `attlog run` on a 1-hour 100 Hz dump to Parquet against reading
the dump alone.

Dumps: the paper flight simulated for one hour (1 kHz IMU / 20 Hz magnetometer, or 100 Hz /
20 Hz for the floor) through the paper's device profile, written as an attlog serial dump; the
24-hour dump is that hour written 24 times one after the other with the device clock and the
sequence counter running on (so the reader sees one continuous 24-hour recording: 86.4 M IMU
frames, 2.6 GB; the attitude jumps where one hour meets the next, which the filter takes as a
re-acquisition). Made in the temporary directory, or in --keep DIR and reused from there.

Each `attlog run` is a fresh process (`python -m attlog run DUMP -o OUT --no-plots -q`, and
once with the figures), timed by wall clock, its peak RSS from wait4's ru_maxrss. The 24-hour
CSV (≈ 55 GB) goes to standard output piped into a byte counter (`-o -`, the same writer as a
file, no disk needed); --csv-file writes it to a file instead.

The floor, two ways: in one process, warm (read_log against pipeline.run, best of --repeat),
and as commands in fresh processes (`python -c "read_log(DUMP)"` against `attlog run DUMP -o
X.parquet --no-plots`, best of --repeat): what a user waits for, start-up included.

    python benchmarks/bench_memory.py [--hours 24] [--repeat 3] [--keep DIR] [--skip-24h] [--csv-file]
        [--skip-long-smooth]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_GEN = r"""
import sys
import numpy as np
from pathlib import Path
from attlog.calibration.device_profile import device_model_to_counts, load_device_profile_info
from attlog.atomic import atomic_output
from attlog.io.serial_protocol import HeaderInfo
from attlog.io.serial_writer import encode_serial_dump
from attlog.simulation.simulate import simulate
from attlog.types import RawImuLog

path, hours, rate, mag_rate = Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
info = load_device_profile_info(None)
flight = simulate("paper-flight", duration=3600.0, rate=rate, mag_rate=mag_rate, seed=0)
log = flight.log
c = device_model_to_counts(info, log.imu.omega_b, log.imu.f_b, log.mag.m_b)
header = HeaderInfo(device_id=info.device_id, adc_ref_mv=int(round(info.adc_reference_mv)), adc_bits=info.adc_bits,
                    imu_rate_hz=rate, mag_rate_hz=mag_rate,
                    gyro_range_dps=tuple(int(round(v)) for v in info.gyro_range_dps),
                    accel_range_mg=int(round(info.accel_range_g * 1000)), mag_range_ut=int(round(info.mag_range_ut)))
period = float(log.imu.t[-1]) + 1.0 / rate  # each hour starts one IMU period after the previous one's last sample
clock, seq = 123_456_789, 4321
with atomic_output(path) as tmp, open(tmp, "wb") as fh:
    for h in range(hours):
        raw = RawImuLog(log.imu.t, c.gyro, c.accel, log.mag.t, c.mag)
        data = encode_serial_dump(raw, header, clock_start_us=clock, seq_start=seq)
        fh.write(data)
        # frames written this hour: the next hour's clock and counter continue from them
        n_frames = len(log.imu.t) + len(log.mag.t) + int(3600 // 10) + 1
        clock = (clock + int(round(period * 1e6))) & 0xFFFFFFFF
        seq = (seq + n_frames) & 0xFFFF
"""

_WARM = r"""
import json, sys, time
from attlog.io.readers import read_log
from attlog import pipeline
path, out, repeat = sys.argv[1], sys.argv[2], int(sys.argv[3])
pipeline.run(path, out, None)  # numba caches, imports
best_read = best_run = float("inf")
for _ in range(repeat):
    t = time.perf_counter(); read_log(path); best_read = min(best_read, time.perf_counter() - t)
    t = time.perf_counter(); pipeline.run(path, out, None); best_run = min(best_run, time.perf_counter() - t)
print(json.dumps({"read": best_read, "run": best_run}))
"""


def _timed(cmd: list[str], stdout=None) -> tuple[float, float, int]:
    """(wall s, peak RSS MB, exit code) of a command in a fresh process."""
    t = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=stdout if stdout is not None else subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t
    p.returncode = os.waitstatus_to_exitcode(status)
    err = p.stderr.read().decode() if p.stderr else ""
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({p.returncode}): {err.strip()[-500:]}")
    return wall, usage.ru_maxrss / 1024.0, p.returncode


def _dump(d: Path, name: str, hours: int, rate: float) -> Path:
    p = d / name
    if not p.exists():
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", _GEN, str(p), str(hours), str(rate), "20"], check=True)
        print(f"  made {p.name}: {p.stat().st_size / 1e9:.2f} GB in {time.perf_counter() - t:.0f} s", flush=True)
    return p


def _run(dump: Path, out: str, *extra: str, pipe_to_counter: bool = False) -> tuple[float, float, int]:
    cmd = [sys.executable, "-m", "attlog", "run", str(dump), "-o", out, "-q", *extra]
    if not pipe_to_counter:
        return _timed(cmd)[0:2] + (0,)
    counter = subprocess.Popen(["wc", "-c"], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    wall, rss, _ = _timed(cmd, stdout=counter.stdin)
    counter.stdin.close()
    nbytes = int(counter.stdout.read().split()[0])
    counter.wait()
    return wall, rss, nbytes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hours", type=int, default=24)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", type=Path, default=None, help="make (or reuse) the dumps in this directory")
    ap.add_argument("--skip-24h", action="store_true", help="only the 1-hour dumps")
    ap.add_argument("--csv-file", action="store_true", help="write the long CSV to a file, not to stdout")
    ap.add_argument("--skip-long-smooth", action="store_true",
                    help="no --smooth run on the long dump (it needs 712 bytes per sample of disk: 62 GB for 24 h)")
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    tmp = None
    d = args.keep
    if d is None:
        tmp = tempfile.TemporaryDirectory(prefix="attlog-bench-memory-")
        d = Path(tmp.name)
    d.mkdir(parents=True, exist_ok=True)
    try:
        print("dumps:", flush=True)
        h1_100 = _dump(d, "h1_100hz.bin", 1, 100.0)
        h1 = _dump(d, "h1_1khz.bin", 1, 1000.0)
        long = None if args.skip_24h else _dump(d, f"h{args.hours}_1khz.bin", args.hours, 1000.0)

        print("\nend to end: attlog run on a 1-hour 100 Hz dump to Parquet, against "
              "reading the dump alone", flush=True)
        out = str(d / "floor.parquet")
        warm = json.loads(subprocess.run([sys.executable, "-c", _WARM, str(h1_100), out, str(args.repeat)],
                                         capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1])
        print(f"  in one process, warm: read_log {warm['read']:.3f} s, pipeline.run {warm['run']:.3f} s -> "
              f"ratio {warm['run'] / warm['read']:.2f}")
        read_cmd = [sys.executable, "-c", f"from attlog.io.readers import read_log; read_log({str(h1_100)!r})"]
        run_cmd = [sys.executable, "-m", "attlog", "run", str(h1_100), "-o", out, "-q", "--no-plots"]
        plots_cmd = [sys.executable, "-m", "attlog", "run", str(h1_100), "-o", out, "-q", "--plots", str(d / "plots")]
        _timed(read_cmd), _timed(run_cmd)  # caches warm
        t_read = min(_timed(read_cmd)[0] for _ in range(args.repeat))
        t_run = min(_timed(run_cmd)[0] for _ in range(args.repeat))
        t_plots = min(_timed(plots_cmd)[0] for _ in range(args.repeat))
        ratio = t_run / t_read
        print(f"  fresh processes: read {t_read:.2f} s, attlog run --no-plots {t_run:.2f} s -> ratio {ratio:.2f} "
              f"(floor <= 2: {'met' if ratio <= 2.0 else 'NOT met'}); with the two figures {t_plots:.2f} s "
              f"(ratio {t_plots / t_read:.2f})", flush=True)

        print("\npeak RSS and wall time of attlog run (fresh process, --no-plots unless said):")
        print(f"  {'dump':<28} {'output':<26} {'wall':>8} {'peak RSS':>10}")
        rows = [(h1, "parquet", ()), (h1, "csv", ()), (h1, "parquet", ("--plots", str(d / "plots"))),
                (h1, "parquet", ("--smooth",))]
        if long is not None:
            rows += [(long, "parquet", ()), (long, "csv", ()), (long, "parquet", ("--plots", str(d / "plots")))]
            if not args.skip_long_smooth:
                rows.append((long, "parquet", ("--smooth",)))
        for dump, kind, extra in rows:
            size = f"{dump.name} ({dump.stat().st_size / 1e9:.2f} GB)"
            no_plots = () if "--plots" in extra else ("--no-plots",)
            if kind == "csv" and dump is long and not args.csv_file:
                wall, rss, nbytes = _run(dump, "-", *no_plots, pipe_to_counter=True)
                what = f"CSV to stdout ({nbytes / 1e9:.1f} GB)"
            else:
                target = d / f"{dump.stem}.{kind}"
                wall, rss, _ = _run(dump, str(target), *no_plots, *extra)
                what = f"{kind} ({target.stat().st_size / 1e9:.2f} GB)" + (" + figures" if "--plots" in extra else "") \
                    + (" --smooth" if "--smooth" in extra else "")
                target.unlink()
            print(f"  {size:<28} {what:<26} {wall:7.1f}s {rss:7.0f} MB", flush=True)
    finally:
        if tmp is not None:
            tmp.cleanup()
    print("peak RSS: ru_maxrss of the attlog process (interpreter, numpy, numba, pyarrow and one chunk of "
          "65 536 samples in flight; matplotlib as well with the figures). A dump above 64 MiB is read three "
          "times: its first 2^21 IMU samples for the magnetometer delay, all of it for the statistics, then "
          "chunk by chunk. --smooth reads it once more (the forward pass with its covariances to a temporary "
          "file, the backward pass over that file, the forward pass again to write), with 712 bytes per sample on disk.")


if __name__ == "__main__":
    main()
