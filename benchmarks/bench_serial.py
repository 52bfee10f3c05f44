"""Serial-dump parse rate (MB/s) and peak memory of attlog's chunked reader.

Simulates the paper flight for an hour at 100 Hz (IMU) / 20 Hz (magnetometer), writes it as
an attlog serial dump, clean and with injected faults, builds 200 MB dumps by repeating each,
and parses every file in a fresh process: best-of-N wall time of `read_serial_raw` (frames →
counts) and of `read_serial_log` (→ SI through the paper profile), and the peak RSS
(resource.getrusage ru_maxrss) of that process, with the RSS after imports and warm-up for
reference. One core; the numba kernel is compiled (or loaded from its cache) before timing.

    python benchmarks/bench_serial.py [--duration 3600] [--repeat 3] [--big-mb 200]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

_GEN = r"""
import json, sys
from pathlib import Path
from attlog.simulation.dump import write_simulation_dump
d, duration, faults, big_mb = Path(sys.argv[1]), float(sys.argv[2]), sys.argv[3], float(sys.argv[4])
clean = write_simulation_dump(d / "clean.bin", duration=duration, seed=0)
faulty = write_simulation_dump(d / "faults.bin", duration=duration, seed=0, faults=faults)
files = [["1 h, clean", str(d / "clean.bin")], ["1 h, faults", str(d / "faults.bin")]]
for label in ("clean", "faults"):
    blob = (d / f"{label}.bin").read_bytes()
    reps = max(1, -(-int(big_mb * 1e6) // len(blob)))
    with open(d / f"big_{label}.bin", "wb") as fh:
        for _ in range(reps):
            fh.write(blob)
    files.append([f"{reps * len(blob) / 1e6:.0f} MB ({reps} x 1 h), {label}", str(d / f"big_{label}.bin")])
print(json.dumps({"bytes": clean.bytes, "faults": faulty.faults.summary(), "quant": clean.quantisation,
                  "files": files}))
"""

_CHILD = r"""
import io, json, resource, sys, time
import numpy as np
from attlog.io.serial_protocol import encode_imu_frames
from attlog.io.serial_reader import read_serial_log, read_serial_raw
path, repeat, stdin = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
warm = encode_imu_frames(np.arange(4), np.arange(4) * 10000, np.zeros((4, 3)), np.zeros((4, 3))).tobytes()
read_serial_raw(io.BytesIO(warm))  # compile or load the kernel
kb = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
base = kb()
t = time.perf_counter(); raw = read_serial_raw("-" if stdin else path); first = time.perf_counter() - t
peak_raw = kb()
out = {"first_s": first, "base_kb": base, "peak_raw_kb": peak_raw, "imu": len(raw.imu_t),
       "report": raw.report.skipped, "counts": raw.report.counts}
del raw
if not stdin:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter(); raw = read_serial_raw(path); best = min(best, time.perf_counter() - t); del raw
    best_log = float("inf")
    for _ in range(repeat):
        t = time.perf_counter(); log = read_serial_log(path); best_log = min(best_log, time.perf_counter() - t)
        del log
    out |= {"raw_s": best, "log_s": best_log}
out["peak_kb"] = kb()
print(json.dumps(out))
"""


def _run(code: str, *args: str, stdin_path: Path | None = None) -> dict:
    cmd = [sys.executable, "-c", code, *args]
    if stdin_path is not None:
        with open(stdin_path, "rb") as fh:
            out = subprocess.run(cmd, stdin=fh, capture_output=True, text=True, check=True)
    else:
        out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds (≥ 3600 for the 1-hour case)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--big-mb", type=float, default=200.0)
    ap.add_argument("--faults", default="loss=1e-4,flips=1e-5,dups=1e-3,truncate")
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    # This process stays small (no numpy, no attlog): on Linux a child's ru_maxrss starts from
    # its parent's resident size at fork, so the work is done in fresh child processes.
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp:
        gen = _run(_GEN, tmp, str(args.duration), args.faults, str(args.big_mb))
        q = gen["quant"]
        print(f"simulated paper flight: {args.duration:.0f} s at 100 Hz IMU / 20 Hz MAG -> "
              f"{gen['bytes'] / 1e6:.1f} MB dump; one count = gyro "
              f"{', '.join(f'{v:.2f}' for v in q['gyro_dps'])} °/s, accel {q['accel_mg'][0]:.2f} mg, "
              f"mag {q['mag_ut'][0]:.3f} µT")
        print(f"faults {args.faults!r}: {gen['faults']}")
        print(f"{'file':32s} {'MB':>6s} {'MB/s raw':>9s} {'(1st run)':>9s} {'MB/s SI':>8s} "
              f"{'peak RSS':>9s} {'(raw read)':>10s} {'after import':>12s} {'IMU samples':>11s}")
        for label, path in gen["files"]:
            size = Path(path).stat().st_size / 1e6
            r = _run(_CHILD, path, str(args.repeat), "0")
            print(f"{label:32s} {size:6.1f} {size / r['raw_s']:9.0f} {size / r['first_s']:9.0f} "
                  f"{size / r['log_s']:8.0f} {r['peak_kb'] / 1024:6.0f} MB {r['peak_raw_kb'] / 1024:7.0f} MB "
                  f"{r['base_kb'] / 1024:9.0f} MB {r['imu']:11d}")
            if label == "1 h, faults":
                print(f"{'':32s} report: {r['report']}")
        label, path = gen["files"][2]
        r = _run(_CHILD, path, "1", "1", stdin_path=Path(path))
        size = Path(path).stat().st_size / 1e6
        print(f"{'stdin (-), ' + label:32s} {size:6.1f} {'':>9s} {size / r['first_s']:9.0f} {'':>8s} "
              f"{r['peak_kb'] / 1024:6.0f} MB {r['peak_raw_kb'] / 1024:7.0f} MB {r['base_kb'] / 1024:9.0f} MB "
              f"{r['imu']:11d}")
    print("MB/s raw: best of --repeat read_serial_raw (frames -> counts); (1st run): the first read in the "
          "process, which also pays for touching fresh memory; MB/s SI: read_serial_log (counts -> SI "
          "through the paper profile, DeviceModel.to_imu_log). Peak RSS: ru_maxrss of the measuring "
          "process (Python + numpy + numba + decoded arrays: 56 bytes per IMU sample as float64, plus "
          "the SI copies for read_serial_log); (raw read): after the first read_serial_raw only. The "
          "reader's own buffers are one 8 MiB chunk plus a partial frame.")


if __name__ == "__main__":
    main()
