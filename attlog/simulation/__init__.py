"""Simulated IMU + magnetometer logs with known truth (pure numpy, seeded, vectorised).

`simulate(scenario, ...)` returns a `SimulatedFlight`: the `ImuLog` a reader would produce
(gyro rad/s, specific force m/s², magnetometer µT on its own slower time base), the `Truth`
on the IMU time base, and the Earth field used; `FlightStream` gives the same flight chunk by
chunk (the same bits), for flights too long to hold. The log's metadata records the simulated
world (attlog.world). Scenarios are registered in
`trajectory.SCENARIO_BUILDERS`; sensor error models live in `sensors`.
"""
from .sensors import PAPER_SENSORS, SensorSpec
from .simulate import (
    CHUNK_SAMPLES,
    DEFAULT_DECLINATION_DEG,
    DEFAULT_FIELD_UT,
    DEFAULT_INCLINATION_DEG,
    SCENARIOS,
    FlightChunk,
    FlightStream,
    SimulatedFlight,
    Truth,
    simulate,
    truth_to_frame,
)

__all__ = [
    "CHUNK_SAMPLES",
    "DEFAULT_DECLINATION_DEG",
    "DEFAULT_FIELD_UT",
    "DEFAULT_INCLINATION_DEG",
    "PAPER_SENSORS",
    "SCENARIOS",
    "FlightChunk",
    "FlightStream",
    "SensorSpec",
    "SimulatedFlight",
    "Truth",
    "simulate",
    "truth_to_frame",
]
