"""`attlog simulate` as a function: simulate a scenario and write the log and its truth."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .simulate import SimulatedFlight, Truth, simulate, truth_to_frame


def write_truth(truth_path: str | Path, flight: SimulatedFlight, scenario: str, seed: int) -> Path:
    """Write a flight's truth (t, q_nb, biases in °/s, scale factors; its world and segments in
    the metadata)."""
    from ..io.csv_log import world_metadata, write_attitude_csv

    meta = {
        "scenario": scenario,
        "seed": str(seed),
        "world_frame": "NED",
        "quaternion": "q_nb, Hamilton, scalar first, body->NED",
        "m_ref_n_ut": " ".join(f"{v:.6f}" for v in np.asarray(flight.m_ref_n)),
    } | world_metadata(flight.log.meta)
    meta |= {f"segment_{k}": f"{a:.3f} {b:.3f}" for k, (a, b) in flight.truth.segments.items()}
    return Path(write_attitude_csv(truth_path, truth_to_frame(flight.truth), meta))


def write_simulation(output: str | Path, truth_path: str | Path | None = None, *, scenario: str = "paper-flight",
                     duration: float = 300.0, rate: float = 100.0, mag_rate: float = 20.0,
                     seed: int = 0, fmt: str = "csv") -> list[Path]:
    """Write a simulated log — CSV (default schema) or a text serial dump ("txt": a terminal
    capture with a banner and a few noise lines) — and optionally its truth file; returns the paths."""
    from ..io.csv_log import write_log_csv

    if fmt not in ("csv", "txt"):
        raise ValueError(f"format must be csv or txt here (bin: attlog.simulation.dump), got {fmt!r}")
    flight = simulate(scenario, duration=duration, rate=rate, mag_rate=mag_rate, seed=seed)
    if fmt == "txt":
        from ..io.text_dump import write_text_dump

        write_text_dump(output, flight.log, None, banner=True, noise_lines=5, seed=seed)
        written = [Path(output)]
    else:
        written = [Path(write_log_csv(output, flight.log))]
    if truth_path is not None:
        written.append(write_truth(truth_path, flight, scenario, seed))
    return written


def read_truth(path: str | Path) -> Truth:
    """Read a truth file written by write_simulation (t, q_nb, biases in °/s, scale factors)."""
    from ..errors import LogFormatError
    from ..io.csv_log import read_attitude_table

    cols, meta = read_attitude_table(path)
    need = ["t", "q_w", "q_x", "q_y", "q_z", "bias_x_dps", "bias_y_dps", "bias_z_dps", "scale_x", "scale_y", "scale_z"]
    missing = [c for c in need if c not in cols]
    if missing:
        raise LogFormatError(f"{path}: not a truth file (missing columns {', '.join(missing)})")
    t = np.asarray(cols["t"], dtype=float)
    segments = {}
    for key, value in meta.items():
        if key.startswith("segment_"):
            a, b = (float(v) for v in value.split())
            segments[key[len("segment_"):]] = (a, b)
    return Truth(
        t=t,
        q_nb=np.column_stack([cols[c] for c in ("q_w", "q_x", "q_y", "q_z")]),
        bias_b=np.radians(np.column_stack([cols[f"bias_{a}_dps"] for a in "xyz"])),
        scale_b=np.column_stack([cols[f"scale_{a}"] for a in "xyz"]),
        accel_b=np.zeros((t.shape[0], 3)),
        segments=segments,
    )
