"""`attlog simulate` as a function: simulate a scenario and write the log and its truth.

CSV logs and truth files are written chunk by chunk as the flight is generated
(simulate.FlightStream), in bounded memory whatever the duration; the bytes do not depend on
the chunk size. Text dumps are made from the whole flight in memory.
"""
from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, LogFormatError
from ..io.tables.reader import read_attitude_table
from ..io.tables.writers import log_metadata, log_table, open_table, world_metadata, write_attitude_csv
from ..io.text_dump import write_text_dump
from ..types import ImuLog
from .simulate import CHUNK_SAMPLES, FlightStream, SimulatedFlight, Truth, simulate, truth_to_frame

#: Simulated samples a text dump (held whole in memory, ~0.5 kB per sample) may have.
MAX_TEXT_SAMPLES = 2_000_000
#: Bytes per IMU and per magnetometer sample of each output, for the free-space check before a
#: run (attlog serial frames exactly; CSV rows of shortest round-trip floats measured at 1 kHz,
#: rounded down; gzip about 2.5×).
BYTES_PER_SAMPLE = {"bin": (24, 18), "csv": (120, 60), "truth": (180, 0)}
GZIP_RATIO = 2.5


def estimated_bytes(kind: str, path: str | Path, duration: float, rate: float, mag_rate: float) -> int:
    """About how many bytes `attlog simulate` writes to `path` for `kind` "bin", "csv" or "truth"."""
    per_imu, per_mag = BYTES_PER_SAMPLE[kind]
    n = per_imu * duration * rate + per_mag * duration * mag_rate
    return int(n / GZIP_RATIO if str(path).endswith(".gz") else n)


def truth_metadata(scenario: str, seed: int, m_ref_n: np.ndarray, meta: Any,
                   segments: dict[str, tuple[float, float]]) -> dict[str, str]:
    """The leading metadata of a truth file: scenario, seed, frames, the field, the world
    (attlog.world, from the log's LogMeta `meta`) and the segments."""

    out = {
        "scenario": scenario,
        "seed": str(seed),
        "world_frame": "NED",
        "quaternion": "q_nb, Hamilton, scalar first, body->NED",
        "m_ref_n_ut": " ".join(f"{v:.6f}" for v in np.asarray(m_ref_n)),
    } | world_metadata(meta)
    return out | {f"segment_{k}": f"{a:.3f} {b:.3f}" for k, (a, b) in segments.items()}


def write_truth(truth_path: str | Path, flight: SimulatedFlight, scenario: str, seed: int) -> Path:
    """Write a flight's truth (t, q_nb, biases in °/s, scale factors; its world and segments in
    the metadata)."""

    meta = truth_metadata(scenario, seed, flight.m_ref_n, flight.log.meta, flight.truth.segments)
    return Path(write_attitude_csv(truth_path, truth_to_frame(flight.truth), meta))


@contextlib.contextmanager
def truth_writer(truth_path: str | Path | None, stream: FlightStream, scenario: str, seed: int) -> Iterator[Any]:
    """A TableWriter for a stream's truth file (rows: truth_to_frame of each chunk's truth),
    written atomically; None (and nothing written) when truth_path is None."""

    if truth_path is None:
        yield None
        return
    meta = truth_metadata(scenario, seed, stream.m_ref_n, stream.meta, stream.segments)
    with open_table(truth_path, meta, background=True) as w:
        yield w


def write_simulation(output: str | Path, truth_path: str | Path | None = None, *, scenario: str = "paper-flight",
                     duration: float = 300.0, rate: float = 100.0, mag_rate: float = 20.0,
                     seed: int = 0, fmt: str = "csv", chunk_samples: int = CHUNK_SAMPLES) -> list[Path]:
    """Write a simulated log — CSV (default schema, streamed chunk_samples IMU samples at a
    time) or a text serial dump ("txt": a terminal capture with a banner and a few noise lines,
    at most MAX_TEXT_SAMPLES samples) — and optionally its truth file; returns the paths."""
    if fmt not in ("csv", "txt"):
        raise ValueError(f"format must be csv or txt here (bin: attlog.simulation.dump), got {fmt!r}")
    if fmt == "txt":
        return _write_text(output, truth_path, scenario=scenario, duration=duration, rate=rate,
                           mag_rate=mag_rate, seed=seed)

    stream = FlightStream(scenario, duration, rate, mag_rate, seed, chunk_samples=chunk_samples)
    with open_table(output, log_metadata(stream.meta), background=True) as log_w, \
            truth_writer(truth_path, stream, scenario, seed) as truth_w:
        for chunk in stream:
            log_w.write(log_table(ImuLog(imu=chunk.imu, mag=chunk.mag, meta=stream.meta))[0])
            if truth_w is not None:
                truth_w.write(truth_to_frame(chunk.truth))
    return [Path(output)] + ([Path(truth_path)] if truth_path is not None else [])


def _write_text(output: str | Path, truth_path: str | Path | None, *, scenario: str, duration: float,
                rate: float, mag_rate: float, seed: int) -> list[Path]:
    """The text dump of a whole simulated flight (and its truth)."""

    n = duration * max(rate, mag_rate)
    if n > MAX_TEXT_SAMPLES:
        raise ConfigError(f"a text dump is made in memory: {duration:g} s at {max(rate, mag_rate):g} Hz is "
                          f"{n:.3g} samples, at most {MAX_TEXT_SAMPLES:,} (csv and bin have no limit)")
    flight = simulate(scenario, duration=duration, rate=rate, mag_rate=mag_rate, seed=seed)
    write_text_dump(output, flight.log, None, banner=True, noise_lines=5, seed=seed)
    written = [Path(output)]
    if truth_path is not None:
        written.append(write_truth(truth_path, flight, scenario, seed))
    return written


def read_truth(path: str | Path) -> Truth:
    """Read a truth file written by write_simulation (t, q_nb, biases in °/s, scale factors)."""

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
