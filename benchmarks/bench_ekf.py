"""EKF throughput: steps/s of the compiled loop on a simulated 1-hour 100 Hz log (one core),
warm, plus the cold start (numba JIT or cache load) measured in a fresh process.

    python benchmarks/bench_ekf.py [--duration 3600] [--rate 100] [--repeat 5]
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np


def cold_start_seconds(env: dict[str, str] | None = None) -> float:
    code = (
        "import time, numpy as np; t0=time.perf_counter();"
        "from attlog.simulation import simulate; from attlog.estimation.ekf import run_ekf;"
        "f=simulate('paper-flight', duration=60); t1=time.perf_counter(); run_ekf(f.log.imu, f.log.mag);"
        "print(time.perf_counter()-t1)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, **(env or {})})
    return float(out.stdout.strip().splitlines()[-1])


def kernel_runner(imu, mag):
    """A call of the compiled EKF loop alone over the log (ekf.run_kernel), its inputs prepared
    beforehand exactly as run_ekf prepares them (default settings)."""
    from attlog.estimation.config import EkfConfig
    from attlog.estimation.ekf import KernelOutputs, kernel_inputs, kernel_state, run_kernel
    from attlog.estimation.initialisation import initialise

    cfg = EkfConfig()
    init = initialise(imu, mag, cfg)
    k, settings = kernel_inputs(imu, mag, cfg, init)
    out = KernelOutputs.allocate(len(imu))

    def run() -> None:
        run_kernel(kernel_state(init.x0, init.P0), settings, imu.t, imu.omega_b, imu.f_b, k.meas_q, k.m_dir,
                   k.code, out)

    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")

    from attlog.estimation.ekf import run_ekf
    from attlog.simulation import simulate

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    with tempfile.TemporaryDirectory() as empty_cache:
        jit = cold_start_seconds({"NUMBA_CACHE_DIR": empty_cache})
    print(f"cold start, first run_ekf on 60 s in a fresh process: {jit:.2f} s with JIT compilation "
          f"(empty cache), {cold_start_seconds():.2f} s from numba's on-disk cache")
    flight = simulate("paper-flight", duration=args.duration, rate=args.rate)
    imu, mag = flight.log.imu, flight.log.mag
    run_ekf(imu, mag)  # warm
    n = len(imu)
    best_total = np.inf
    best_kernel = np.inf
    run_kernel = kernel_runner(imu, mag)
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        run_ekf(imu, mag)
        best_total = min(best_total, time.perf_counter() - t0)
        t0 = time.perf_counter()
        run_kernel()
        best_kernel = min(best_kernel, time.perf_counter() - t0)
    print(f"log: {n} IMU samples ({args.duration:.0f} s at {args.rate:.0f} Hz), {len(mag)} magnetometer samples")
    print(f"EKF kernel (warm, best of {args.repeat}): {n / best_kernel:,.0f} steps/s")
    print(f"run_ekf incl. initialisation and accel+mag quaternions: {n / best_total:,.0f} steps/s")


if __name__ == "__main__":
    main()
