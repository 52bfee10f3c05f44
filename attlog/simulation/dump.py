"""`attlog simulate --format bin` as a function: a simulated flight as the paper's board would
send it over its serial link (docs/serial-protocol.md), optionally damaged.

The simulated SI readings go through the inverse of the device profile (default: the shipped
paper profile), so the dump carries what a 10-bit ADC really delivers: rounding to whole
counts (the IDG300 x/y gyros at 2 mV/(°/s) against 3.3 V / 1024 = 3.22 mV per count give
1.61 °/s per count; the ADXRS150 z gyro behind its 1:2 divider 0.52 °/s; the MMA7260QT
4.0 mg; the MicroMag3 at /1024 0.06 µT) and saturation at the ADC range (counted).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .files import write_truth
from .simulate import simulate

__all__ = ["SimulationDump", "write_simulation_dump"]

FORMATS = ("bin",)


@dataclass(frozen=True)
class SimulationDump:
    """What write_simulation_dump wrote: paths (dump, then truth if asked), the dump's size,
    counts clipped at the ADC range per sensor, one count in SI per sensor axis, and the
    injected faults (None without --faults)."""

    paths: list[Path]
    bytes: int
    saturated: dict[str, int]
    quantisation: dict[str, list[float]]
    faults: Any = None
    notes: list[str] = field(default_factory=list)


def write_simulation_dump(
    path: str | Path,
    *,
    fmt: str = "bin",
    scenario: str = "paper-flight",
    duration: float = 300.0,
    rate: float = 100.0,
    mag_rate: float = 20.0,
    seed: int = 0,
    faults: str | None = None,
    truth_path: str | Path | None = None,
    profile: str | Path | None = None,
    header_every_s: float = 10.0,
) -> SimulationDump:
    """Simulate `scenario`, convert to counts through `profile` (None: the paper profile),
    encode as attlog frames, inject `faults` (a spec for parse_fault_spec, e.g.
    "loss=1e-5,flips=1e-6,truncate"), write `path` atomically ("-": stdout) and, if
    `truth_path` is given, the truth as write_simulation writes it.

    Only fmt="bin" is implemented here; other formats raise ValueError."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown dump format {fmt!r} (write_simulation_dump writes: {', '.join(FORMATS)})")
    from ..calibration.device_profile import device_model_to_counts, load_device_profile_info, quantisation_steps
    from ..io.serial_protocol import HeaderInfo
    from ..io.serial_writer import encode_serial_dump, write_dump_bytes
    from ..types import RawImuLog
    from .faults import inject_faults, parse_fault_spec

    fault_kw = parse_fault_spec(faults) if faults is not None else None  # bad spec: fail before work
    info = load_device_profile_info(profile)
    flight = simulate(scenario, duration=duration, rate=rate, mag_rate=mag_rate, seed=seed)
    log = flight.log
    counts = device_model_to_counts(info, log.imu.omega_b, log.imu.f_b,
                                    log.mag.m_b if log.mag is not None else None)
    mag_t = log.mag.t if log.mag is not None else np.zeros(0)
    raw = RawImuLog(log.imu.t, counts.gyro, counts.accel, mag_t, counts.mag)
    header = HeaderInfo(
        device_id=info.device_id, adc_ref_mv=int(round(info.adc_reference_mv)), adc_bits=info.adc_bits,
        imu_rate_hz=rate, mag_rate_hz=mag_rate if log.mag is not None else 0.0,
        gyro_range_dps=tuple(int(round(v)) for v in info.gyro_range_dps),
        accel_range_mg=int(round(info.accel_range_g * 1000)), mag_range_ut=int(round(info.mag_range_ut)),
    )
    data = encode_serial_dump(raw, header, seed=seed, header_every_s=header_every_s)
    fault_log = None
    if fault_kw is not None:
        kw = {"seed": seed} | fault_kw
        data, fault_log = inject_faults(data, **kw)
    written: list[Path] = []
    out = write_dump_bytes(path, data)
    if out is not None:
        written.append(out)
    if truth_path is not None:
        written.append(write_truth(truth_path, flight, scenario, seed))
    notes = [f"{k}: {v} values clipped at the ADC range" for k, v in counts.saturated.items() if v]
    return SimulationDump(written, len(data), counts.saturated, quantisation_steps(info), fault_log, notes)


