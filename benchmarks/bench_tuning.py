"""Does noise auto-tuning (`attlog.estimation.tuning.tune`, `attlog run --tune`) improve accuracy?

Per BROAD dev trial (motion-capture truth, the benchmark's metric: total RMSE over movement
rows) and per simulated paper flight (known truth, RMS of the total attitude error over the
whole flight): default settings against the settings `tune` chose from that log alone, for the
causal EKF and the RTS smoother, with the innovation consistency (NIS per dof) before/after.

    python benchmarks/bench_tuning.py [--objective likelihood|nis] [--max-evals 30]
        [--params tilt_noise_deg_rthz,heading_noise_deg_rthz,gyro_noise_dps_rthz] [--max-update-hz HZ (0: all)] [--seeds 3]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from broad import DATA, score_trial, trial_paths  # noqa: E402

from attlog.estimation.config import EkfConfig  # noqa: E402
from attlog.estimation.ekf import run_ekf  # noqa: E402
from attlog.geometry.quaternion import quat_angle  # noqa: E402
from attlog.estimation.smoother import smooth  # noqa: E402
from attlog.estimation.tuning import DEFAULT_BOUNDS, DEFAULT_PARAMS, TUNABLE, tune  # noqa: E402
from attlog.simulation import DEFAULT_DECLINATION_DEG, simulate  # noqa: E402

SHORT = {"tilt_noise_deg_rthz": "tilt", "heading_noise_deg_rthz": "head", "gyro_noise_dps_rthz": "gyro",
         "bias_rw_dps_rts": "bias", "scale_rw_rts": "scale"}


def _both(imu, mag, cfg):
    run = run_ekf(imu, mag, cfg, store_covariance=True)
    return run.result, smooth(imu, run, cfg)


def _factors(res) -> str:
    return " ".join(f"{SHORT[k]}×{v:.2g}{'|' if k in res.at_bound else ''}" for k, v in res.factors.items())


def header() -> None:
    print(f"{'':<34} {'default':>15}  {'tuned':>15}   {'NIS/dof':>15}  {'≤χ²95 %':>11}")
    print(f"{'trial':<34} {'fwd':>7} {'smooth':>7}  {'fwd':>7} {'smooth':>7}   {'before':>7} {'after':>7}  "
          f"{'bef':>5} {'aft':>5}  factors (| = at bound), s")


def broad(cfg: EkfConfig, kw: dict) -> None:
    from attlog.io.tables.reader import read_csv_log

    paths = trial_paths()
    if not paths:
        print(f"BROAD dev trials not found at {DATA}: skipped")
        return
    print("BROAD dev trials: total RMSE over movement rows (°), default vs tuned on each trial's own log")
    header()
    rows = []
    for p in paths:
        log = read_csv_log(p)
        t0 = time.perf_counter()
        res = tune(log.imu, log.mag, cfg, **kw)
        el = time.perf_counter() - t0
        sc = []
        for c in (cfg, res.config):
            f, s = _both(log.imu, log.mag, c)
            sc += [score_trial(p, f.q_nb, f.t, log).total, score_trial(p, s.q_nb, s.t, log).total]
        rows.append(sc)
        b, a = res.before, res.after
        name = p.name.replace(".csv.gz", "")
        print(f"{name[:34]:<34} {sc[0]:7.2f} {sc[1]:7.2f}  {sc[2]:7.2f} {sc[3]:7.2f}   {b.nis_per_dof:7.3g} "
              f"{a.nis_per_dof:7.3g}  {100 * b.within_95:5.1f} {100 * a.within_95:5.1f}  {_factors(res)}, {el:.1f}")
    r = np.array(rows)
    print(f"{'mean':<34} {r[:, 0].mean():7.2f} {r[:, 1].mean():7.2f}  {r[:, 2].mean():7.2f} {r[:, 3].mean():7.2f}"
          f"   (worst {r[:, 0].max():.2f} {r[:, 1].max():.2f} → {r[:, 2].max():.2f} {r[:, 3].max():.2f})")


def simulated(seeds: int, cfg: EkfConfig, kw: dict) -> None:
    if seeds < 1:
        return
    print("\nsimulated paper-flight, 300 s (RMS of the total attitude error over the whole flight, °)")
    header()
    cfg = cfg.updated(declination_deg=DEFAULT_DECLINATION_DEG)
    rows = []
    for seed in range(seeds):
        fl = simulate("paper-flight", duration=300.0, seed=seed)
        imu, mag = fl.log.imu, fl.log.mag
        t0 = time.perf_counter()
        res = tune(imu, mag, cfg, **kw)
        el = time.perf_counter() - t0
        sc = []
        for c in (cfg, res.config):
            for r in _both(imu, mag, c):
                sc.append(float(np.sqrt(np.mean(np.degrees(quat_angle(r.q_nb, fl.truth.q_nb)) ** 2))))
        rows.append(sc)
        b, a = res.before, res.after
        print(f"{'seed ' + str(seed):<34} {sc[0]:7.3f} {sc[1]:7.3f}  {sc[2]:7.3f} {sc[3]:7.3f}   {b.nis_per_dof:7.3g} "
              f"{a.nis_per_dof:7.3g}  {100 * b.within_95:5.1f} {100 * a.within_95:5.1f}  {_factors(res)}, {el:.1f}")
    r = np.array(rows)
    print(f"{'mean':<34} {r[:, 0].mean():7.3f} {r[:, 1].mean():7.3f}  {r[:, 2].mean():7.3f} {r[:, 3].mean():7.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objective", default="likelihood", choices=("likelihood", "nis"))
    ap.add_argument("--max-evals", type=int, default=30)
    ap.add_argument("--params", default=",".join(DEFAULT_PARAMS), help=f"comma-separated, of: {', '.join(TUNABLE)}")
    ap.add_argument("--bounds", default=",".join(f"{b:g}" for b in DEFAULT_BOUNDS), help="factor bounds low,high")
    ap.add_argument("--max-update-hz", type=float, default=None,
                    help="tune with the updates capped at this rate (default: tune()'s default)")
    ap.add_argument("--seeds", type=int, default=3, help="simulated flights (0: none)")
    ap.add_argument("--no-broad", action="store_true")
    args = ap.parse_args()
    lo, hi = (float(v) for v in args.bounds.split(","))
    kw = dict(params=tuple(args.params.split(",")), max_evals=args.max_evals, objective=args.objective,
              bounds=(lo, hi))
    if args.max_update_hz is not None:
        kw["max_update_hz"] = args.max_update_hz if args.max_update_hz > 0 else None
    cfg = EkfConfig()
    print(f"tune: objective={args.objective}, max_evals={args.max_evals}, params={args.params}, bounds={lo:g}–{hi:g}×, "
          f"max_update_hz={kw.get('max_update_hz', 'default')}\n")
    if not args.no_broad:
        broad(cfg, kw)
    simulated(args.seeds, cfg, kw)


if __name__ == "__main__":
    main()
