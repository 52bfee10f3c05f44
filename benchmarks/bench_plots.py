"""Render time of `attlog run`'s figures for a long log (default: 24 h at 1 kHz, 86.4 M samples).

The arrays are built synthetically (smooth attitude with a fast wobble and a few spikes, a
magnetometer track at a tenth of the IMU rate, gated spans) instead of running the filter, then
the two figures `attlog.pipeline.write_plots` draws are made with the same functions and saved
as PNG: Fig. 5 (attitude by source: gyro, accel+mag, EKF) and Fig. 6 (gyro bias and scale with
their ±σ bands). Every line is decimated to at most `DEFAULT_MAX_POINTS` points (per-bucket
min/max, attlog.report.axes.decimate_minmax) before matplotlib sees it. Prints the time to build
each figure and to save it, and the peak RSS. To save memory the synthetic EKF and gyro tracks
share one quaternion array and the σ fields are broadcast views of constants (the work per
track is the same as for distinct arrays); about 8 GB of arrays at the default size.

    python benchmarks/bench_plots.py [--samples 86400000] [--rate 1000] [--out DIR]
"""
from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def synthetic(n: int, rate: float) -> dict:
    """t, a unit quaternion track (n, 4), an accel+mag track at rate/10 and an (n, 3) series."""
    t = np.arange(n, dtype=np.float64) / rate
    q = np.empty((n, 4))
    step = 10_000_000
    for a in range(0, n, step):  # in chunks: few temporaries
        s = slice(a, min(n, a + step))
        tt = t[s]
        half_yaw = 0.5 * (2 * np.pi * tt / 600.0)  # one turn every 10 min: wraps in yaw
        half_roll = 0.5 * (0.3 * np.sin(2 * np.pi * tt / 37.0) + 0.02 * np.sin(2 * np.pi * 7.0 * tt))
        cy, sy, cr, sr = np.cos(half_yaw), np.sin(half_yaw), np.cos(half_roll), np.sin(half_roll)
        q[s, 0], q[s, 1], q[s, 2], q[s, 3] = cy * cr, cy * sr, sy * sr, sy * cr
    q[n // 3, 1] += 0.2  # a spike that decimation must keep (normalised in the figure)
    series = np.empty((n, 3))
    for a in range(0, n, step):
        s = slice(a, min(n, a + step))
        series[s] = 0.01 * np.sin(t[s, None] / 3000.0 + np.arange(3)) + 1.0
    k = 10  # magnetometer at a tenth of the IMU rate
    return {"t": t, "q": q, "t_mag": t[::k].copy(), "q_mag": q[::k].copy(), "series": series}


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=86_400_000, help="IMU samples (default 24 h at 1 kHz)")
    ap.add_argument("--rate", type=float, default=1000.0, help="IMU rate (Hz)")
    ap.add_argument("--out", type=Path, default=None, help="keep the PNGs here (default: a temporary directory)")
    args = ap.parse_args()

    from attlog.report import DEFAULT_MAX_POINTS, figure_attitude, figure_gyro_calibration, save_figure
    from attlog.types import AttitudeTrack, EkfResult

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    n = args.samples
    t0 = time.perf_counter()
    d = synthetic(n, args.rate)
    print(f"{n:,} samples ({n / args.rate / 3600:.2f} h at {args.rate:g} Hz), accel+mag {len(d['t_mag']):,}; "
          f"arrays built in {time.perf_counter() - t0:.1f} s; at most {DEFAULT_MAX_POINTS} points per line")
    tracks = [AttitudeTrack(d["t"], d["q"], "gyro"), AttitudeTrack(d["t_mag"], d["q_mag"], "accel+mag"),
              AttitudeTrack(d["t"], d["q"], "ekf")]
    dur = n / args.rate
    gated = [(a, a + 3.0) for a in np.linspace(0.1 * dur, 0.9 * dur, 2000)]
    scale = d["series"]
    bias = (scale - 1.0) * 2.0  # rad/s, about ±1 °/s
    sigma = np.broadcast_to(np.array([0.002, 0.003, 0.004]), (n, 3))  # views: no memory
    sigma_bias = np.broadcast_to(np.array([2e-4, 3e-4, 4e-4]), (n, 3))
    result = EkfResult(t=d["t"], q_nb=d["q"], bias_b=bias, scale_b=scale, sigma_att=sigma, sigma_bias=sigma_bias,
                       sigma_scale=sigma, flags=np.zeros(0, dtype=np.uint16), x_final=np.zeros(10), P_final=np.eye(10))
    out = args.out or Path(tempfile.mkdtemp(prefix="attlog-bench-plots-"))
    total = 0.0
    for name, make in (("attitude (Fig. 5, 3 tracks)", lambda: figure_attitude(tracks, title="bench", gated_spans=gated)),
                       ("gyro calibration (Fig. 6, 6 bands)", lambda: figure_gyro_calibration(result, title="bench"))):
        t1 = time.perf_counter()
        fig = make()
        t2 = time.perf_counter()
        path = save_figure(fig, out / f"bench_{name.split()[0]}.png")
        t3 = time.perf_counter()
        total += t3 - t1
        print(f"  {name:<36} build {t2 - t1:6.2f} s, save PNG {t3 - t2:5.2f} s  -> {path}")
    print(f"render time for {n:,} samples: {total:.1f} s (both figures); peak RSS {peak_rss_mb():,.0f} MB")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
