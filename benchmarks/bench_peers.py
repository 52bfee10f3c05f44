"""attlog against the peer filters users would otherwise pick, in one run on the same data:
VQF (C++ batch, online and offline), imufusion (Fusion, C, per-sample Python loop) and the
`ahrs` package's EKF (pure numpy). Needs the bench extra: pip install -e '.[bench]'.

1. Throughput (samples/s, warm, best of N) on a simulated 1-hour 100 Hz paper-flight with a
   100 Hz magnetometer (9D for everyone; the peers get synchronous gyro/accel/mag arrays, the
   magnetometer sample nearest in time to each IMU sample, nothing interpolated), as ratios.
   Aim: attlog EKF >= 1.0x VQF's samples/s.
2. Accuracy on the BROAD dev trials (../shared/data/broad-dev) with the benchmark's metric
   (total RMSE over movement rows, mean over trials), every peer at its default settings.
3. attlog's numba cold start (fresh process, as bench_ekf.py measures it) and `attlog --help`
   wall time (floor < 0.25 s).

    python benchmarks/bench_peers.py [--duration 3600] [--repeat 5] [--ahrs-seconds 60]
                                     [--trials N] [--skip-throughput] [--skip-broad]
                                     [--skip-startup] [--quick]

Input conventions, checked against each library's documentation and source (a wrong sign or
frame gives errors of 90-180 deg on BROAD, so the accuracy table doubles as the check):
- attlog: specific force f_b in m/s^2 (at rest it points up: [0, 0, -g] level in FRD), gyro
  rad/s, mag any unit; output q_nb body->NED.
- VQF: acc in m/s^2 as an accelerometer reads it (specific force, up at rest) = attlog's f_b
  as is; gyro rad/s; mag any unit. Output quat9D rotates sensor vectors into VQF's earth frame,
  which is ENU with y to magnetic north (its acc correction aligns the filtered acc with +z,
  its heading correction puts the horizontal field on +y).
- imufusion: gyroscope deg/s, accelerometer in g (specific force, up at rest), mag any unit;
  default convention NWU; quaternion = sensor relative to Earth (sensor->NWU).
- ahrs EKF: gyro rad/s, mag any unit (normalised); default frame NED with gravity reference
  a_ref = [0, 0, +1], i.e. it expects the accelerometer to point *down* at rest: fed -f_b.
  Output Q rotates sensor vectors into NED. Its default magnetic reference is the WMM field
  at Munich (BROAD was recorded in Berlin, a similar dip).
Peer quaternions are converted to body->NED for score_trial: q_ned = q_ned_enu (x) q_enu,
q_ned_enu = conj(Q_ENU_NED), and q_enu = q_enu_nwu (x) q_nwu with q_enu_nwu = +90 deg about z.
"""
from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_ekf import kernel_runner  # noqa: E402

from attlog.conventions import Q_ENU_NED  # noqa: E402
from attlog.geometry.quaternion import quat_multiply  # noqa: E402

_S = np.sqrt(0.5)
Q_NED_ENU = Q_ENU_NED * np.array([1.0, -1.0, -1.0, -1.0])  # conj(q_enu_ned)
Q_ENU_NWU = np.array([_S, 0.0, 0.0, _S])  # +90 deg about up: north (x_nwu) -> y_enu
G_FUSION = 9.80665  # m/s^2 per g for imufusion's accelerometer unit


def version(pkg: str) -> str:
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return "not installed"


def best_of(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


# ---------------------------------------------------------------------------------------------
# peers: each takes synchronous (n, 3) arrays and returns (n, 4) body->NED quaternions


def vqf_online(gyr, acc, mag, ts):
    import vqf

    return quat_multiply(Q_NED_ENU, vqf.VQF(ts).updateBatch(gyr, acc, mag)["quat9D"])


def vqf_offline(gyr, acc, mag, ts):
    import vqf

    return quat_multiply(Q_NED_ENU, vqf.offlineVQF(gyr, acc, mag, ts)["quat9D"])


def fusion_loop(gyr, acc, mag, ts):
    """imufusion as its examples use it: one Ahrs.update per sample from Python, default
    settings (gain 0.5, NWU), the sample period set once."""
    import imufusion

    ahrs = imufusion.Ahrs()
    ahrs.set_sample_period(ts)
    g_dps = np.degrees(gyr)
    a_g = acc / G_FUSION
    q = np.empty((gyr.shape[0], 4))
    update, get_q = ahrs.update, ahrs.get_quaternion
    for i in range(gyr.shape[0]):
        update(g_dps[i], a_g[i], mag[i])
        q[i] = get_q()
    return quat_multiply(Q_NED_ENU, quat_multiply(Q_ENU_NWU, q))


def ahrs_ekf(gyr, acc, mag, ts):
    from ahrs.filters import EKF

    return EKF(gyr=gyr, acc=-acc, mag=mag, frequency=1.0 / ts).Q  # frame='NED': Q is body->NED


PEERS = {  # name: (function, label)
    "vqf": (vqf_online, "VQF online 9D (VQF(Ts).updateBatch)"),
    "offline_vqf": (vqf_offline, "VQF offline 9D (offlineVQF, acausal)"),
    "fusion": (fusion_loop, "imufusion Ahrs.update, Python loop"),
    "ahrs_ekf": (ahrs_ekf, "ahrs.filters.EKF (numpy)"),
}


def synchronous_mag(imu_t: np.ndarray, mag_t: np.ndarray, mag_m: np.ndarray) -> np.ndarray:
    """The magnetometer sample nearest in time to each IMU sample (no interpolation)."""
    j = np.clip(np.searchsorted(mag_t, imu_t), 1, mag_t.size - 1)
    j -= (imu_t - mag_t[j - 1]) < (mag_t[j] - imu_t)
    return np.ascontiguousarray(mag_m[j], dtype=float)


# ---------------------------------------------------------------------------------------------
# 1. throughput


def throughput(args) -> None:
    from attlog.estimation.ekf import run_ekf
    from attlog.simulation import simulate

    print(f"\n== 1. Throughput: simulated paper-flight, {args.duration:.0f} s, {args.rate:.0f} Hz IMU, "
          f"{args.rate:.0f} Hz magnetometer, one core, warm, best of {args.repeat} ==")
    flight = simulate("paper-flight", duration=args.duration, rate=args.rate, mag_rate=args.rate)
    imu, mag = flight.log.imu, flight.log.mag
    n = len(imu)
    ts = 1.0 / args.rate
    gyr = np.ascontiguousarray(imu.omega_b, dtype=float)
    acc = np.ascontiguousarray(imu.f_b, dtype=float)
    mag9 = synchronous_mag(imu.t, mag.t, mag.m_b)
    dt_pair = np.abs(mag.t[np.clip(np.searchsorted(mag.t, imu.t), 0, len(mag) - 1)] - imu.t)
    print(f"log: {n:,} IMU samples, {len(mag):,} magnetometer samples (peers: nearest mag sample "
          f"to each IMU sample, |dt| <= {1e3 * dt_pair.max():.1f} ms)")

    kernel = kernel_runner(imu, mag)
    rows = []  # (label, samples/s, note)

    kernel()  # warm (numba JIT or cache load)
    rows.append(("attlog EKF kernel (as bench_ekf.py)", n / best_of(kernel, args.repeat), ""))
    run_ekf(imu, mag)
    rows.append(("attlog run_ekf end-to-end", n / best_of(lambda: run_ekf(imu, mag), args.repeat),
                 "init + accel/mag quaternions + kernel"))
    for key in ("vqf", "offline_vqf"):
        fn, label = PEERS[key]
        fn(gyr[:1000], acc[:1000], mag9[:1000], ts)
        rows.append((label, n / best_of(lambda fn=fn: fn(gyr, acc, mag9, ts), args.repeat), ""))
    fn, label = PEERS["fusion"]
    rep = max(1, min(args.repeat, 3))
    rows.append((label, n / best_of(lambda: fn(gyr, acc, mag9, ts), rep), f"best of {rep}"))
    fn, label = PEERS["ahrs_ekf"]
    m = min(n, int(round(args.ahrs_seconds * args.rate)))
    rep = max(1, min(args.repeat, 3))
    sps = m / best_of(lambda: fn(gyr[:m], acc[:m], mag9[:m], ts), rep)
    note = f"first {m / args.rate:.0f} s, best of {rep}" + (", extrapolated" if m < n else "")
    rows.append((label, sps, note))

    k_sps, e_sps = rows[0][1], rows[1][1]
    print(f"{'filter':<40} {'samples/s':>13} {'per 1 h':>9} {'kernel/it':>10} {'run_ekf/it':>11}  note")
    for label, sps, note in rows:
        print(f"{label:<40} {sps:13,.0f} {3600 * args.rate / sps:8.3f}s {k_sps / sps:9.2f}x "
              f"{e_sps / sps:10.2f}x  {note}")
    print("(per 1 h: seconds for a 1-hour log at this rate; kernel/it, run_ekf/it: attlog's samples/s "
          "over that filter's, > 1 = attlog faster)")
    vqf_sps = rows[2][1]
    kr, er = k_sps / vqf_sps, e_sps / vqf_sps
    print(f"aim: attlog EKF >= 1.0x VQF online samples/s: kernel {kr:.2f}x -> "
          f"{'MET' if kr >= 1.0 else 'NOT MET'}; end-to-end run_ekf {er:.2f}x -> "
          f"{'met' if er >= 1.0 else 'not met'} (VQF's figure is its whole filter from raw arrays)")


# ---------------------------------------------------------------------------------------------
# 2. BROAD accuracy


def broad_accuracy(args) -> None:
    from broad import DATA, score_trial, trial_paths

    from attlog.io.tables.reader import read_csv_log
    from attlog.pipeline import estimate

    paths = trial_paths()[: args.trials] if args.trials else trial_paths()
    print("\n== 2. Accuracy: BROAD dev trials, total RMSE over movement rows (deg), "
          "every filter at its default settings ==")
    if not paths:
        print(f"BROAD dev trials not found at {DATA}: skipped")
        return
    cols = [("vqf", "VQF"), ("offline_vqf", "offl.VQF"), ("fusion", "imufusion"),
            ("ahrs_ekf", "ahrs EKF"), ("attlog", "attlog"), ("attlog_smooth", "attlog RTS")]
    scores = {k: [] for k, _ in cols}
    secs = {k: 0.0 for k, _ in cols}
    n_total = 0
    print(f"{'trial':<36}" + "".join(f"{h:>11}" for _, h in cols))
    for p in paths:
        log = read_csv_log(p)
        t = log.imu.t
        n_total += t.size
        ts = float(np.median(np.diff(t)))
        gyr = np.ascontiguousarray(log.imu.omega_b, dtype=float)
        acc = np.ascontiguousarray(log.imu.f_b, dtype=float)
        mag = synchronous_mag(t, log.mag.t, log.mag.m_b)  # BROAD: the same rows (identity)
        row = {}
        for key, (fn, _) in PEERS.items():
            t0 = time.perf_counter()
            q = fn(gyr, acc, mag, ts)
            secs[key] += time.perf_counter() - t0
            row[key] = score_trial(p, q, t, log)
        t0 = time.perf_counter()
        est = estimate(log, smooth=True)
        secs["attlog"] += time.perf_counter() - t0
        row["attlog"] = score_trial(p, est.ekf.result.q_nb, est.ekf.result.t, log)
        row["attlog_smooth"] = score_trial(p, est.smoothed.q_nb, est.smoothed.t, log)
        for k, _ in cols:
            scores[k].append(row[k])
        print(f"{row['vqf'].name:<36}" + "".join(f"{row[k].total:11.2f}" for k, _ in cols))
    print(f"{'mean total RMSE':<36}" + "".join(f"{np.mean([s.total for s in scores[k]]):11.2f}" for k, _ in cols))
    print(f"{'  mean heading RMSE':<36}" + "".join(f"{np.mean([s.heading for s in scores[k]]):11.2f}" for k, _ in cols))
    print(f"{'  mean inclination RMSE':<36}" + "".join(f"{np.mean([s.inclination for s in scores[k]]):11.2f}" for k, _ in cols))
    worst = []
    for k, _ in cols:
        s = max(scores[k], key=lambda s: s.total)
        worst.append(f"{s.total:.2f} ({s.name[:2]})")
    print(f"{'worst trial':<36}" + "".join(f"{w:>11}" for w in worst))
    secs["attlog_smooth"] = secs["attlog"]
    print(f"{'seconds for all trials':<36}" + "".join(f"{secs[k]:11.2f}" for k, _ in cols)
          + f"   ({n_total:,} samples; attlog: one estimate(smooth=True) gives both)")
    print("settings: VQF/offlineVQF default params; imufusion Ahrs() defaults (gain 0.5, NWU), sample "
          "period set; ahrs EKF defaults (frame NED, noises, Munich WMM field), frequency set; attlog "
          "estimate(log) with EkfConfig() defaults, causal forward EKF and estimate(log, smooth=True) RTS")


# ---------------------------------------------------------------------------------------------
# 3. start-up


def startup(args) -> None:
    import tempfile

    from bench_ekf import cold_start_seconds

    print("\n== 3. Start-up ==")
    with tempfile.TemporaryDirectory() as empty_cache:
        jit = cold_start_seconds({"NUMBA_CACHE_DIR": empty_cache})
    cached = cold_start_seconds()
    print(f"numba cold start, first run_ekf on 60 s in a fresh process: {jit:.2f} s with JIT "
          f"compilation (empty cache), {cached:.2f} s from numba's on-disk cache")
    exe = shutil.which("attlog", path=str(Path(sys.executable).parent)) or shutil.which("attlog")
    cmds = {"attlog --help": [exe, "--help"] if exe else [sys.executable, "-m", "attlog", "--help"],
            "python -c pass (interpreter alone)": [sys.executable, "-c", "pass"]}
    res = {}
    for name, cmd in cmds.items():
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
            best = min(best, time.perf_counter() - t0)
        res[name] = best
    h = res["attlog --help"]
    print(f"attlog --help wall time, best of 5: {h:.3f} s (floor < 0.25 s: {'MET' if h < 0.25 else 'NOT MET'}); "
          f"python -c pass: {res['python -c pass (interpreter alone)']:.3f} s   [{' '.join(cmds['attlog --help'])}]")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated log, s")
    ap.add_argument("--rate", type=float, default=100.0, help="IMU and magnetometer rate, Hz")
    ap.add_argument("--repeat", type=int, default=5, help="best of N")
    ap.add_argument("--ahrs-seconds", type=float, default=60.0,
                    help="slice of the log the slow ahrs EKF is timed on (extrapolated)")
    ap.add_argument("--trials", type=int, default=0, help="first N BROAD trials only (0: all)")
    ap.add_argument("--skip-throughput", action="store_true")
    ap.add_argument("--skip-broad", action="store_true")
    ap.add_argument("--skip-startup", action="store_true")
    ap.add_argument("--quick", action="store_true", help="600 s log, best of 2, 10 s ahrs slice, 2 trials")
    args = ap.parse_args()
    if args.quick:
        args.duration, args.repeat, args.ahrs_seconds = 600.0, 2, 10.0
        args.trials = args.trials or 2

    import numba

    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    print(f"machine: {cpu}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}, "
          f"Python {platform.python_version()}")
    print(f"numpy {np.__version__}, numba {numba.__version__}, attlog {version('attlog')}; peers: "
          f"vqf {version('vqf')}, imufusion {version('imufusion')}, ahrs {version('ahrs')}")
    if not args.skip_throughput:
        throughput(args)
    if not args.skip_broad:
        broad_accuracy(args)
    if not args.skip_startup:
        startup(args)


if __name__ == "__main__":
    main()
