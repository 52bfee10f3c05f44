"""`attlog simulate` as a function: simulate a scenario and write the log and its truth."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .simulate import simulate, truth_to_frame


def write_simulation(output: str | Path, truth_path: str | Path | None = None, *, scenario: str = "paper-flight",
                     duration: float = 300.0, rate: float = 100.0, mag_rate: float = 20.0,
                     seed: int = 0) -> list[Path]:
    """Write a simulated log (CSV, default schema) and optionally its truth file; returns the paths."""
    from ..io.csv_log import write_attitude_csv, write_log_csv

    flight = simulate(scenario, duration=duration, rate=rate, mag_rate=mag_rate, seed=seed)
    written = [Path(write_log_csv(output, flight.log))]
    if truth_path is not None:
        meta = {
            "scenario": scenario,
            "seed": str(seed),
            "world_frame": "NED",
            "quaternion": "q_nb, Hamilton, scalar first, body->NED",
            "m_ref_n_ut": " ".join(f"{v:.6f}" for v in np.asarray(flight.m_ref_n)),
        }
        meta |= {f"segment_{k}": f"{a:.3f} {b:.3f}" for k, (a, b) in flight.truth.segments.items()}
        written.append(Path(write_attitude_csv(truth_path, truth_to_frame(flight.truth), meta)))
    return written
