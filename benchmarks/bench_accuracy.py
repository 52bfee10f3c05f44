"""Accuracy of attlog on simulated flights (known truth) and on the BROAD dev trials
(motion-capture truth, the benchmark's metric: RMSE over movement rows, mean over trials).

    python benchmarks/bench_accuracy.py [--seeds 5] [--config FILE]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from broad import DATA, score_trial, trial_paths  # noqa: E402

from attlog.config_file import load_config  # noqa: E402
from attlog.geometry.quaternion import quat_slerp  # noqa: E402
from attlog.metrics import attitude_errors_deg, rmse  # noqa: E402
from attlog.pipeline import estimate  # noqa: E402
from attlog.simulation import DEFAULT_DECLINATION_DEG, simulate  # noqa: E402


def simulated(seeds: int, config) -> None:
    if seeds < 1:
        return
    print("simulated paper-flight, 300 s, 100 Hz IMU, 20 Hz magnetometer (RMS over the whole flight)")
    print(f"{'seed':>4} {'source':>10} {'tilt °':>8} {'heading °':>10}   bias err °/s (x y z)     scale err % (x y z)")
    cfg = config.updated(declination_deg=DEFAULT_DECLINATION_DEG)
    agg = {"ekf": [], "gyro": [], "accel+mag": []}
    for seed in range(seeds):
        f = simulate("paper-flight", duration=300.0, seed=seed)
        est = estimate(f.log, cfg)
        r = est.ekf.result
        for name, t, q in (("ekf", r.t, r.q_nb), ("gyro", est.gyro.t, est.gyro.q_nb),
                           ("accel+mag", est.accel_mag.t, est.accel_mag.q_nb)):
            _, head, incl = attitude_errors_deg(q, quat_slerp(t, f.truth.t, f.truth.q_nb))
            agg[name].append((rmse(incl), rmse(head)))
            extra = ""
            if name == "ekf":
                be = np.degrees(r.bias_b[-1] - f.truth.bias_b[-1])
                se = 100 * (r.scale_b[-1] - f.truth.scale_b[-1])
                extra = "   " + " ".join(f"{v:+.4f}" for v in be) + "   " + " ".join(f"{v:+.3f}" for v in se)
            print(f"{seed:>4} {name:>10} {rmse(incl):8.3f} {rmse(head):10.3f}{extra}")
    for name, v in agg.items():
        a = np.array(v)
        print(f"mean {name:>10} {a[:, 0].mean():8.3f} {a[:, 1].mean():10.3f}")


def broad(config) -> None:
    from attlog.io.tables.reader import read_csv_log

    paths = trial_paths()
    if not paths:
        print(f"BROAD dev trials not found at {DATA}: skipped")
        return
    print("\nBROAD dev trials (RMSE over movement rows, degrees; causal forward EKF and RTS-smoothed)")
    print(f"{'trial':<36} {'total':>7} {'heading':>8} {'incl.':>7}   {'smoothed':>8} {'heading':>8} {'incl.':>7}")
    fwd, smo = [], []
    t0 = time.perf_counter()
    for p in paths:
        log = read_csv_log(p)
        est = estimate(log, config, smooth=True)
        s = score_trial(p, est.ekf.result.q_nb, est.ekf.result.t, log)
        m = score_trial(p, est.smoothed.q_nb, est.smoothed.t, log)
        fwd.append(s.total)
        smo.append(m.total)
        print(f"{s.name:<36} {s.total:7.2f} {s.heading:8.2f} {s.inclination:7.2f}   "
              f"{m.total:8.2f} {m.heading:8.2f} {m.inclination:7.2f}")
    fwd, smo = np.array(fwd), np.array(smo)
    print(f"{'mean total RMSE':<36} {fwd.mean():7.2f} {'':16}   {smo.mean():8.2f}   "
          f"(worst {fwd.max():.2f} / {smo.max():.2f}; {time.perf_counter() - t0:.1f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--config", default=None)
    args = ap.parse_args()
    config = load_config(args.config)
    simulated(args.seeds, config)
    broad(config)


if __name__ == "__main__":
    main()
