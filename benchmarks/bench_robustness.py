"""Robustness on logs the defaults were not chosen on: the harder simulated scenarios (effects
outside the filter's model, magnets, saturation; attlog.simulation.disturbances) with held-out
seeds, and the BROAD dev trials — accuracy and whether the reported σ tells the truth.

For every run: total / heading / inclination RMSE (°) of the causal EKF and of the smoother,
the worst total error, and the σ coverage: the share of samples at which the attitude error
about each body axis lies within the filter's own 1σ (sigma_att), averaged over the three
axes — 68 % for a filter whose σ is right, far less for one that is confidently wrong (the
aim is at least 50 % on every run). Simulated errors are scored after the still start-up,
BROAD's over the movement rows.

    python benchmarks/bench_robustness.py [--seeds 101 102 103] [--duration 300] [--skip-broad]
        [--preset paper] [--set reacquire_s=2 online_calibration=false ...]
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from broad import DATA, movement_mask, reference_on_rows, trial_paths  # noqa: E402

import attlog  # noqa: E402
from attlog.conventions import Q_ENU_NED  # noqa: E402
from attlog.geometry.quaternion import quat_conj, quat_multiply, quat_to_rotvec  # noqa: E402
from attlog.metrics import attitude_errors_deg, rmse  # noqa: E402
from attlog.simulation import simulate  # noqa: E402

#: The harder scenarios, and the seeds they are scored on (never used to choose a default).
SCENARIOS = ("hard-flight", "magnet-pass", "magnet-attached-4cm", "magnet-attached-8cm", "magnet-attached-15cm",
             "room-change", "saturation")
HELD_OUT_SEEDS = (101, 102, 103)


def coverage(q_est: np.ndarray, q_true: np.ndarray, sigma_att: np.ndarray, rows: np.ndarray) -> float:
    """Share (%) of `rows` at which |error about body axis i| ≤ σ_i, mean over the three axes;
    the error rotation is q_est* ⊗ q_true (body axes), as sigma_att's."""
    err = quat_to_rotvec(quat_multiply(quat_conj(q_est[rows]), q_true[rows]))
    ok = np.isfinite(err).all(axis=1)
    return 100.0 * float(np.mean(np.abs(err[ok]) <= sigma_att[rows][ok]))


def scores(q_est: np.ndarray, q_true: np.ndarray, sigma: np.ndarray, rows: np.ndarray) -> tuple[float, ...]:
    total, head, incl = attitude_errors_deg(q_est, q_true)
    return (rmse(total, rows), rmse(head, rows), rmse(incl, rows), float(np.nanmax(total[rows])),
            coverage(q_est, q_true, sigma, rows))


def line(name: str, causal: tuple[float, ...], smooth: tuple[float, ...]) -> str:
    c, s = causal, smooth
    return (f"{name:<34} {c[0]:6.2f} {c[1]:6.2f} {c[2]:6.2f} {c[3]:6.1f} {c[4]:5.0f}%   "
            f"{s[0]:6.2f} {s[1]:6.2f} {s[2]:6.2f} {s[3]:6.1f} {s[4]:5.0f}%")


HEADER = (f"{'log':<34} {'total':>6} {'head.':>6} {'incl.':>6} {'worst':>6} {'1σ':>6}   "
          f"{'total':>6} {'head.':>6} {'incl.':>6} {'worst':>6} {'1σ':>6}\n{'':<34} {'causal EKF':^36}   "
          f"{'RTS smoother':^36}")


def simulated(seeds: list[int], duration: float, settings: dict[str, object]) -> None:
    print(f"harder simulated scenarios, {duration:g} s, held-out seeds {' '.join(map(str, seeds))} "
          "(RMSE in °, after the still start-up)")
    print(HEADER)
    for scenario in SCENARIOS:
        for seed in seeds:
            flight = simulate(scenario, duration=duration, seed=seed)
            est = attlog.run(flight.log, smooth=True, **settings)
            still_end = flight.truth.segments.get("still", (0.0, 0.0))[1]
            rows = flight.truth.t > still_end
            c = scores(est.ekf.result.q_nb, flight.truth.q_nb, est.ekf.result.sigma_att, rows)
            s = scores(est.smoothed.q_nb, flight.truth.q_nb, est.smoothed.sigma_att, rows)
            print(line(f"{scenario} seed {seed}", c, s))
            sys.stdout.flush()


def broad(settings: dict[str, object]) -> None:
    paths = trial_paths()
    if not paths:
        print(f"\nBROAD dev trials not found at {DATA}: skipped")
        return
    print("\nBROAD dev trials (in-sample: the defaults were chosen on them; RMSE over movement rows)")
    print(HEADER)
    for p in paths:
        est = attlog.run(p, smooth=True, **settings)
        t = est.ekf.result.t
        q_ref = quat_multiply(quat_conj(Q_ENU_NED), reference_on_rows(t, est.log))  # body→ENU to body→NED
        rows = movement_mask(p, t.shape[0]) & np.isfinite(q_ref).all(axis=1)
        c = scores(est.ekf.result.q_nb, q_ref, est.ekf.result.sigma_att, rows)
        s = scores(est.smoothed.q_nb, q_ref, est.smoothed.sigma_att, rows)
        print(line(p.name.replace(".csv.gz", ""), c, s))
        sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(HELD_OUT_SEEDS))
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--skip-broad", action="store_true")
    ap.add_argument("--skip-simulated", action="store_true")
    ap.add_argument("--preset", default=None, help="a named set of settings (default, paper)")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="filter settings (EkfConfig fields; true/false for a switch)")
    args = ap.parse_args()
    settings: dict[str, object] = {k: (v == "true") if v in ("true", "false") else float(v)
                                   for k, _, v in (a.partition("=") for a in args.set)}
    if args.preset:
        settings["preset"] = args.preset
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"attlog {attlog.__version__}")
    if not args.skip_simulated:
        simulated(args.seeds, args.duration, settings)
    if not args.skip_broad:
        broad(settings)


if __name__ == "__main__":
    main()
