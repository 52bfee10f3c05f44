"""`attlog simulate --format bin` as a function: a simulated flight as the paper's board would
send it over its serial link (docs/serial-protocol.md), optionally damaged.

The simulated SI readings go through the inverse of the device profile (default: the shipped
paper profile), so the dump carries what a 10-bit ADC really delivers: rounding to whole
counts (the IDG300 x/y gyros at 2 mV/(°/s) against 3.3 V / 1024 = 3.22 mV per count give
1.61 °/s per count; the ADXRS150 z gyro behind its 1:2 divider 0.52 °/s; the MMA7260QT
4.0 mg; the MicroMag3 at /1024 0.06 µT) and saturation at the ADC range (counted).
"""
from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from ..calibration.device_profile import device_model_to_counts, load_device_profile_info, quantisation_steps
from ..atomic import atomic_output
from ..io.serial_protocol import HeaderInfo
from ..io.serial_writer import SerialEncoder
from ..types import RawImuLog
from .faults import FaultInjector, parse_fault_spec
from .files import truth_writer
from .simulate import CHUNK_SAMPLES, FlightChunk, FlightStream, truth_to_frame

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
    chunk_samples: int = CHUNK_SAMPLES,
) -> SimulationDump:
    """Simulate `scenario`, convert to counts through `profile` (None: the paper profile),
    encode as attlog frames, inject `faults` (a spec for parse_fault_spec, e.g.
    "loss=1e-5,flips=1e-6,truncate"), write `path` atomically ("-": stdout) and, if
    `truth_path` is given, the truth as write_simulation writes it.

    The flight is generated, converted, encoded, damaged and written chunk_samples IMU samples
    at a time (FlightStream, SerialEncoder, FaultInjector): memory stays bounded for any
    duration, and the bytes do not depend on the chunk size. Only fmt="bin" is implemented
    here; other formats raise ValueError."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown dump format {fmt!r} (write_simulation_dump writes: {', '.join(FORMATS)})")

    fault_kw = parse_fault_spec(faults) if faults is not None else None  # bad spec: fail before work
    info = load_device_profile_info(profile)
    stream = FlightStream(scenario, duration, rate, mag_rate, seed, chunk_samples=chunk_samples)
    header = HeaderInfo(
        device_id=info.device_id, adc_ref_mv=int(round(info.adc_reference_mv)), adc_bits=info.adc_bits,
        imu_rate_hz=rate, mag_rate_hz=mag_rate,
        gyro_range_dps=tuple(int(round(v)) for v in info.gyro_range_dps),
        accel_range_mg=int(round(info.accel_range_g * 1000)), mag_range_ut=int(round(info.mag_range_ut)),
    )
    encoder = SerialEncoder(header, seed=seed, header_every_s=header_every_s)
    injector = FaultInjector(**({"seed": seed} | fault_kw)) if fault_kw is not None else None
    saturated = {"gyro": 0, "accel": 0, "mag": 0}
    size = 0
    with _dump_file(path) as out, truth_writer(truth_path, stream, scenario, seed) as truth_w:
        for chunk in stream:
            data = encoder.encode(_counts(info, chunk, saturated))
            if injector is not None:
                data = injector.feed(data)
            out.write(data)
            size += len(data)
            if truth_w is not None:
                truth_w.write(truth_to_frame(chunk.truth))
        if injector is not None:
            tail = injector.finish()
            out.write(tail)
            size += len(tail)
    written = ([Path(path)] if str(path) != "-" else []) + ([Path(truth_path)] if truth_path is not None else [])
    notes = [f"{k}: {v} values clipped at the ADC range" for k, v in saturated.items() if v]
    return SimulationDump(written, size, saturated, quantisation_steps(info),
                          injector.log if injector is not None else None, notes)


def _counts(info: Any, chunk: FlightChunk, saturated: dict[str, int]) -> Any:
    """A chunk's readings as the device's counts (RawImuLog); adds its clipped values to saturated."""

    counts = device_model_to_counts(info, chunk.imu.omega_b, chunk.imu.f_b, chunk.mag.m_b)
    for k, v in counts.saturated.items():
        saturated[k] += v
    return RawImuLog(chunk.imu.t, counts.gyro, counts.accel, chunk.mag.t, counts.mag)


@contextlib.contextmanager
def _dump_file(path: str | Path) -> Iterator[BinaryIO]:
    """A binary file written atomically (attlog.atomic), or stdout for "-"."""

    if str(path) == "-":
        out = getattr(sys.stdout, "buffer", None)
        if out is None:
            raise ValueError("stdout is not a binary stream")
        yield out
        out.flush()
        return
    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        yield fh
