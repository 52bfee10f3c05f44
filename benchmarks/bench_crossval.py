"""Leave-one-trial-out cross-validation of the filter's settings on the BROAD dev trials.

Every combination of the grid is run once on every trial (the benchmark's metric: total RMSE
over the movement rows). For each trial held out, the combination with the lowest mean over the
other seven is chosen and scored on the held-out one: the mean of those scores is what the
settings-choosing procedure would give on a trial it has not seen. Printed beside it: the
current defaults (in-sample: they were chosen on these eight) and the best combination on all
eight (in-sample by construction). A default is worth keeping when the cross-validated mean is
close to the in-sample one and the held-out choices agree.

    python benchmarks/bench_crossval.py [--smooth] [--trials N]
        [--grid "tilt_noise_deg_rthz=0.5,1,2;heading_noise_deg_rthz=2,4,8"]
"""
from __future__ import annotations

import argparse
import itertools
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from broad import DATA, score_trial, trial_paths  # noqa: E402

import attlog  # noqa: E402
from attlog.estimation.config import EkfConfig  # noqa: E402

DEFAULT_GRID = ("tilt_noise_deg_rthz=0.5,1,2;heading_noise_deg_rthz=2,4,8;accel_lowpass_s=0.75,1.5,3;"
                "max_update_hz=12.5,25,50")


def parse_grid(text: str) -> dict[str, list[float]]:
    """'name=v1,v2;name2=v3' -> {name: [v1, v2], name2: [v3]} (EkfConfig field names)."""
    grid: dict[str, list[float]] = {}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        name, _, values = part.partition("=")
        if name not in EkfConfig.__dataclass_fields__:
            raise SystemExit(f"unknown setting {name!r}")
        grid[name] = [float(v) for v in values.split(",")]
    return grid


def score(path: Path, settings: dict[str, float], smooth: bool) -> float:
    """Total RMSE (°) of one run on one trial."""
    est = attlog.run(path, smooth=smooth, **settings)
    res = est.result
    return score_trial(path, res.q_nb, res.t, est.log).total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default=DEFAULT_GRID)
    ap.add_argument("--smooth", action="store_true", help="score the RTS-smoothed estimate")
    ap.add_argument("--trials", type=int, default=0, help="only the first N trials (0: all)")
    args = ap.parse_args()
    paths = trial_paths()[: args.trials or None]
    if len(paths) < 3:
        print(f"BROAD dev trials not found at {DATA} (or fewer than 3): skipped")
        return
    grid = parse_grid(args.grid)
    names = list(grid)
    combos = [dict(zip(names, values)) for values in itertools.product(*grid.values())]
    defaults = {name: getattr(EkfConfig(), name) for name in names}
    if defaults not in combos:
        combos.append(defaults)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"{len(paths)} trials x {len(combos)} settings, {'smoothed' if args.smooth else 'causal'}")
    t0 = time.perf_counter()
    errors = np.array([[score(p, c, args.smooth) for p in paths] for c in combos])  # (combo, trial)
    elapsed = time.perf_counter() - t0

    def label(c: dict[str, float]) -> str:
        return " ".join(f"{k}={v:g}" for k, v in c.items())

    held = []
    print(f"\n{'held-out trial':<36} {'default':>8} {'held-out':>9}   chosen on the others")
    for j, p in enumerate(paths):
        others = np.delete(errors, j, axis=1).mean(axis=1)
        best = int(np.argmin(others))
        held.append(errors[best, j])
        print(f"{p.name.replace('.csv.gz', ''):<36} {errors[combos.index(defaults), j]:8.2f} "
              f"{errors[best, j]:9.2f}   {label(combos[best])}")
    d = errors[combos.index(defaults)]
    best_all = int(np.argmin(errors.mean(axis=1)))
    print(f"\nmean total RMSE (°): defaults {d.mean():.2f} (in-sample, worst {d.max():.2f}); "
          f"leave-one-out {np.mean(held):.2f} (worst {np.max(held):.2f}); "
          f"best on all {errors[best_all].mean():.2f} (in-sample: {label(combos[best_all])})")
    print(f"({elapsed:.0f} s for {errors.size} runs)")


if __name__ == "__main__":
    main()
