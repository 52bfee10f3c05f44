"""`simulate()`: a seeded, deterministic, vectorised IMU + magnetometer log with its truth.

How the truth attitude is made
------------------------------
IMU times are t[k] = k·(1/rate), k = 0 … n−1 (n = ⌊duration·rate⌋ + 1). Each IMU period
(t[k−1], t[k]] is split into `substeps` equal sub-intervals of length h; on each the body rate
is held at the profile's value at the sub-interval's midpoint (midpoint rule) and the
quaternion is advanced by the exact step q ⊗ exp(ω h / 2). Composing the substeps gives the
period's increment δq_k; the truth is q[0] = profile.q0, q[k] = normalise(q[k−1] ⊗ δq_k), a
compiled sequential loop (attlog.simulation._truth_kernel). Truth between IMU times (at
magnetometer times) is advanced from the IMU sample before (the last t[k] ≤ t, never the last
sample) with the same substeps, cut at t.

Chunks and memory
-----------------
`FlightStream` generates the flight `chunk_samples` IMU samples at a time (the magnetometer
samples before the next chunk's first IMU time go with a chunk), carrying the truth's last
quaternion, the random walks' sums and the random streams from chunk to chunk; every
computation is per sample or sequential, so the arrays are the same bits for any chunk size,
and `attlog simulate` writes a flight of any length in bounded memory. `simulate()` joins the
chunks.

What gyro sample k is
---------------------
The error-free gyro sample k is ω_k = rotvec(δq_k)/Δt: the constant body rate that carries
q[k−1] exactly to q[k] over (t[k−1], t[k]]. This is the mean body rate over that interval up
to the (coning) commutation term of order Δt²·|ω × ω̇|/12 — an ideal, coning-compensated
delta-angle output — so that integrating the error-free gyro with the filter's step
q(k) = q(k−1) ⊗ exp(ω_k Δt / 2) (conventions: the step ending at t_k uses ω_k) reproduces the
truth to rounding error, for any profile. The measured sample is ω̃_k = s_k·ω_k + b_k + η_k
(paper eq. 4) with the truth bias and scale at t[k].

Accelerometer sample k is the specific force at the instant t[k]: f_b = a_b − C_bn g_n + η.
Magnetometer samples have their own time base t_m = Δt/2 + j/mag_rate (offset by half an IMU
period, so they fall between IMU samples) and read m_b = C_bn(q(t_m)) m_n + η, in µT.
With the optional uncalibrated-sensor errors of `SensorSpec` they read T·f_b + b + η and
S·m_b + h + η; the calibration that undoes them is recorded in `meta.extra["accel_truth"]` /
`["mag_truth"]` as {"offset", "matrix"} of si = matrix · (raw − offset).

Random numbers: `np.random.SeedSequence(seed)` spawns one independent stream per error source
(gyro parameters, bias walk, gyro noise, accel noise, mag noise, scale walk), each drawn
sample after sample, so the drawn bias and scale of a seed do not depend on the duration or
rates, a chunk draws what the one-pass flight draws for its samples, and `noise` only scales
the draws.
"""
from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from attlog.conventions import STANDARD_GRAVITY, magnetic_reference_ned
from attlog.errors import ConfigError
from attlog.geometry.quaternion import quat_normalize, quat_to_rotvec
from attlog.types import ImuLog, ImuSamples, LogMeta, MagSamples
from attlog.world import World

from .sensors import (
    PAPER_SENSORS,
    SensorSpec,
    add_white_noise,
    distort,
    draw_gyro_parameters,
    gyro_measure,
    mag_model,
    specific_force,
    walk_rows,
    white_noise_sigma,
)
from . import disturbances as dis
from ._truth_kernel import advance, chain, compose_substeps
from .trajectory import SCENARIO_BUILDERS, build_profile, check_scenario

#: Names accepted by `simulate(scenario=...)`.
SCENARIOS: tuple[str, ...] = tuple(SCENARIO_BUILDERS)

#: Default site: approximate IGRF field at São José dos Campos (SP, Brazil, ~23.2° S 45.9° W)
#: around 2008, where the paper's group worked: total ≈ 23 µT, inclination ≈ −35° (field points
#: upward: southern magnetic hemisphere), declination ≈ −21° (west). Explicit parameters of
#: `simulate()`; pass your own site's values.
DEFAULT_FIELD_UT = 23.0
DEFAULT_INCLINATION_DEG = -35.0
DEFAULT_DECLINATION_DEG = -21.0


@dataclass(frozen=True)
class Truth:
    """True state on the IMU time base.

    t (n,) s; q_nb (n, 4) body→NED, Hamilton scalar first, w ≥ 0 not enforced (continuous);
    bias_b (n, 3) rad/s and scale_b (n, 3) true gyro bias and scale factor at t[k] (those of
    gyro sample k); accel_b (n, 3) m/s² true inertial (non-gravitational) acceleration in body
    axes, zero outside inertial segments; segments: named time spans (s, s).
    """

    t: np.ndarray
    q_nb: np.ndarray
    bias_b: np.ndarray
    scale_b: np.ndarray
    accel_b: np.ndarray
    segments: dict[str, tuple[float, float]]


@dataclass(frozen=True)
class SimulatedFlight:
    """A simulated log (what a reader would produce), its truth, and the Earth field used (µT, NED)."""

    log: ImuLog
    truth: Truth
    m_ref_n: np.ndarray


#: IMU samples per chunk of a FlightStream (about 15 MB of working arrays at 10 substeps).
CHUNK_SAMPLES = 1 << 15


@dataclass(frozen=True)
class FlightChunk:
    """IMU samples k0 … k0 + len − 1 of a FlightStream: the log's samples there (the
    magnetometer's in [t[k0], t[k1]), the last chunk's up to the end) and the truth."""

    k0: int
    imu: ImuSamples
    mag: MagSamples
    truth: Truth


@dataclass
class _Carry:
    """What a FlightStream carries from one chunk to the next: the random streams, the truth's
    last quaternion, the walks' running sums and the next magnetometer sample."""

    rng_walk: np.random.Generator
    rng_gyro: np.random.Generator
    rng_accel: np.random.Generator
    rng_mag: np.random.Generator
    rng_scale: np.random.Generator
    q: np.ndarray
    bias_sum: np.ndarray
    scale_sum: np.ndarray
    j0: int = 0
    rng_bias_gm: np.random.Generator | None = None  # a harder scenario's Gauss–Markov drive
    rng_jitter: np.random.Generator | None = None  # and its magnetometer time-stamp jitter
    bias_gm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t_mag_last: float = 0.0


def _substep_times(t_start: np.ndarray, h: float, substeps: int) -> np.ndarray:
    """Midpoints t_start[k] + (j + ½)·h of each period's substeps, period after period."""
    return (t_start[:, None] + ((np.arange(substeps) + 0.5) * h)[None, :]).ravel()


def _positive_finite(name: str, value: float) -> float:
    """value as a float; ConfigError naming it unless it is positive and finite."""
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{name} must be a positive finite number, got {value!r}")
    return v


class FlightStream:
    """simulate()'s flight generated chunk by chunk, in bounded memory: iterating yields
    FlightChunk in time order, each iteration afresh from the seed; the arrays are the same
    bits for any chunk_samples (tests/test_simulation.py). Known before the first chunk:
    n_imu, n_mag, meta (the LogMeta of the log, with the simulation's parameters and World in
    extra), m_ref_n (µT, NED) and segments. Arguments as simulate()'s."""

    def __init__(self, scenario: str = "paper-flight", duration: float = 300.0, rate: float = 100.0,
                 mag_rate: float = 20.0, seed: int = 0, noise: float = 1.0, field_ut: float = DEFAULT_FIELD_UT,
                 inclination_deg: float = DEFAULT_INCLINATION_DEG, declination_deg: float = DEFAULT_DECLINATION_DEG,
                 *, sensors: SensorSpec | None = None, substeps: int = 10, gravity: float = STANDARD_GRAVITY,
                 chunk_samples: int = CHUNK_SAMPLES) -> None:
        check_scenario(scenario)
        duration = _positive_finite("duration", duration)
        self.rate = rate = _positive_finite("rate", rate)
        self.mag_rate = mag_rate = _positive_finite("mag_rate", mag_rate)
        field_ut = _positive_finite("field_ut", field_ut)
        self.noise = noise = float(noise)
        if not (math.isfinite(noise) and noise >= 0):
            raise ValueError(f"noise must be a finite number >= 0, got {noise!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        if int(chunk_samples) != chunk_samples or chunk_samples < 2:
            raise ValueError(f"chunk_samples must be an integer >= 2, got {chunk_samples!r}")
        self.substeps = substeps = int(substeps)
        self.chunk_samples = int(chunk_samples)
        self.n_imu = n = int(math.floor(duration * rate + 1e-9)) + 1
        if n < 2:
            raise ConfigError(f"duration × rate must give at least two IMU samples (got {duration} s at {rate} Hz)")
        self.seed, self.gravity = seed, float(gravity)
        self.profile = profile = build_profile(scenario, duration)
        self.spec = spec = replace(sensors if sensors is not None else PAPER_SENSORS, **profile.sensor_overrides)
        self.dt = dt = 1.0 / rate
        t_last = (n - 1) * dt
        self.mag_offset = mag_offset = 0.5 * dt  # magnetometer samples fall between IMU samples
        self.n_mag = max(int(math.floor((t_last - mag_offset) * mag_rate + 1e-9)) + 1, 0)
        self.m_ref_n = field_ut * magnetic_reference_ned(inclination_deg, declination_deg)
        self.bias0, self.scale0 = draw_gyro_parameters(np.random.default_rng(self._seeds()[0]), spec)
        self.gyro_sigma = white_noise_sigma(np.radians(spec.gyro_noise_density_dps), rate)
        self.accel_sigma = float(white_noise_sigma(spec.accel_noise_density_ug * 1e-6 * gravity, rate))
        self.segments = {k: (float(a), float(b)) for k, (a, b) in profile.segments.items()}
        extra = {
            "scenario": scenario,
            "seed": int(seed),
            "duration_s": duration,
            "rate_hz": rate,
            "mag_rate_hz": mag_rate,
            "mag_time_offset_s": mag_offset,
            "substeps": substeps,
            "noise": noise,
            "gravity_ms2": float(gravity),
            "field_ut": field_ut,
            "inclination_deg": float(inclination_deg),
            "declination_deg": float(declination_deg),
            "m_ref_n_ut": self.m_ref_n.tolist(),
            "gyro_bias0_dps": np.degrees(self.bias0).tolist(),
            "gyro_scale0": self.scale0.tolist(),
            "gyro_sigma_dps": (noise * np.degrees(self.gyro_sigma)).tolist(),
            "accel_sigma_ms2": noise * self.accel_sigma,
            "mag_sigma_ut": noise * spec.mag_noise_ut,
            "sensors": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(spec).items()},
            "segments": {k: list(v) for k, v in self.segments.items()},
            "gyro_sample": "constant rate carrying q(t[k-1]) to q(t[k]) (mean rate over (t[k-1], t[k]])",
            "world": World(float(declination_deg), float(inclination_deg), field_ut, float(gravity)),
        }
        extra |= _calibration_truth(spec)
        self.disturbances = d = profile.disturbances
        if d is not None:
            self.draws = dis.draw(d, np.random.default_rng(self._disturbance_seeds()[0]))
            extra["disturbances"] = d.metadata()
            if d.gyro_range_dps is not None:
                extra["gyro_range_dps"] = list(d.gyro_range_dps)
            if d.accel_range_ms2 is not None:
                extra["accel_range_ms2"] = d.accel_range_ms2
        self.meta = LogMeta(source=f"simulate:{scenario}", format="simulation", extra=extra)

    def _seeds(self) -> list[np.random.SeedSequence]:
        """One independent stream per error source: gyro parameters, bias walk, gyro noise,
        accelerometer noise, magnetometer noise, scale walk."""
        return np.random.SeedSequence(self.seed).spawn(6)

    def _disturbance_seeds(self) -> list[np.random.SeedSequence]:
        """Three more streams for the harder scenarios' effects (the first six are _seeds()'s, so
        the other scenarios draw what they always drew): per-seed constants, the Gauss–Markov
        bias drive, the time-stamp jitter."""
        return np.random.SeedSequence(self.seed).spawn(9)[6:]

    def _body_rate(self, t: np.ndarray) -> np.ndarray:
        """(m, 3) true body rate (rad/s): the profile's, plus the coning motion of a harder scenario."""
        w = self.profile.omega_b(t)
        return w if self.disturbances is None else w + dis.coning_rate(self.disturbances, t)

    def bounds(self) -> list[tuple[int, int]]:
        """The chunks' IMU index ranges [k0, k1); the last one has at least two samples."""
        n, c = self.n_imu, self.chunk_samples
        out = [(k0, min(k0 + c, n)) for k0 in range(0, n, c)]
        if len(out) > 1 and out[-1][1] - out[-1][0] < 2:
            out[-2:] = [(out[-2][0], n)]
        return out

    def __iter__(self) -> Iterator[FlightChunk]:
        _, walk, gyro, accel, mag, scale = (np.random.default_rng(s) for s in self._seeds())
        q0 = quat_normalize(self.profile.q0)
        carry = _Carry(walk, gyro, accel, mag, scale, np.array(q0, dtype=float), np.zeros(3), np.zeros(3))
        if self.disturbances is not None:
            carry.rng_bias_gm, carry.rng_jitter = (np.random.default_rng(s) for s in self._disturbance_seeds()[1:])
        chunks = self.bounds()
        for i, (k0, k1) in enumerate(chunks):
            yield self._chunk(k0, k1, i == len(chunks) - 1, carry)

    def _mag_before(self, t_end: float) -> int:
        """How many magnetometer samples fall before t_end (s) (t_mag[j] = offset + j/mag_rate)."""
        j = min(max(int(math.floor((t_end - self.mag_offset) * self.mag_rate)) - 1, 0), self.n_mag)
        while j < self.n_mag and self.mag_offset + j / self.mag_rate < t_end:
            j += 1
        while j > 0 and self.mag_offset + (j - 1) / self.mag_rate >= t_end:
            j -= 1
        return j

    def _chunk(self, k0: int, k1: int, last: bool, c: _Carry) -> FlightChunk:
        """IMU samples [k0, k1) and the magnetometer samples up to t[k1] (all, when last)."""
        dt, sub, spec, noise = self.dt, self.substeps, self.spec, self.noise
        h = dt / sub
        t = np.arange(k0, k1) * dt
        # Truth attitude and error-free gyro: see the module docstring.
        dq = np.empty((t.shape[0], 4))
        compose_substeps(self._body_rate(_substep_times(t - dt, h, sub)), h, sub, dq)
        d = self.disturbances
        omega_true = self._body_rate(t) if d is not None and d.instant_gyro else quat_to_rotvec(dq) / dt
        q = np.empty_like(dq)
        chain(c.q, dq, 1 if k0 == 0 else 0, q)

        # Gyro: ω̃ = s·ω + b + η, bias and scale as random walks from their constant parts.
        n = t.shape[0]
        bias_b = self.bias0 + walk_rows(c.rng_walk, noise * np.radians(spec.gyro_bias_rw_dps_rts), dt, n, c.bias_sum,
                                        first=k0 == 0)
        scale_b = self.scale0 + walk_rows(c.rng_scale, noise * spec.gyro_scale_rw_per_rts, dt, n, c.scale_sum,
                                          first=k0 == 0)
        if d is not None:
            bias_b = bias_b + dis.warmup_bias(self.draws, d, t)
            if d.bias_gm_dps > 0:
                drive = c.rng_bias_gm.standard_normal((n, 3))
                bias_b = bias_b + dis.gauss_markov(c.bias_gm, math.radians(d.bias_gm_dps), d.bias_gm_tau_s, dt, drive)
            omega_true = omega_true @ self.draws.misalignment.T
        omega_meas = gyro_measure(omega_true, bias_b, scale_b, noise * self.gyro_sigma, c.rng_gyro)

        # Accelerometer: specific force at t[k].
        accel_b = self.profile.accel_b(t)
        f_meas = add_white_noise(distort(specific_force(q, accel_b, self.gravity), spec.accel_matrix),
                                 noise * self.accel_sigma, c.rng_accel, np.asarray(spec.accel_bias_ms2))
        if d is not None:
            f_meas = dis.clip_range(f_meas + dis.vibration(d.accel_vibration_ms2, d.vibration_hz, self.draws.vib_phase[0],
                                                           t), d.accel_range_ms2)
            omega_meas = omega_meas + dis.vibration(math.radians(d.gyro_vibration_dps), d.vibration_hz,
                                                    self.draws.vib_phase[1], t)
            if d.gyro_range_dps is not None:
                omega_meas = dis.clip_range(omega_meas, np.radians(d.gyro_range_dps))

        # Magnetometer on its own time base, the truth advanced from the IMU sample before it.
        j1 = self.n_mag if last else self._mag_before(k1 * dt)
        t_mag = self.mag_offset + np.arange(c.j0, j1) / self.mag_rate
        c.j0 = j1
        k = np.clip(np.searchsorted(t, t_mag, side="right") - 1, 0, t.shape[0] - (2 if last else 1))
        q_mag = np.empty((t_mag.shape[0], 4))
        advance(q[k], t_mag - t[k], self._body_rate(_substep_times(t[k], h, sub)), h, sub, q_mag)
        if d is None:
            m_clean = mag_model(q_mag, self.m_ref_n)
        else:
            m_clean, t_mag = self._disturbed_field(q_mag, t_mag, c)
        m_meas = add_white_noise(distort(m_clean, spec.mag_soft_iron), noise * spec.mag_noise_ut,
                                 c.rng_mag, np.asarray(spec.mag_hard_iron_ut))
        truth = Truth(t=t, q_nb=q, bias_b=bias_b, scale_b=scale_b, accel_b=accel_b, segments=self.segments)
        return FlightChunk(k0, ImuSamples(t=t, omega_b=omega_meas, f_b=f_meas), MagSamples(t=t_mag, m_b=m_meas), truth)

    def _disturbed_field(self, q_mag: np.ndarray, t_mag: np.ndarray, c: _Carry) -> tuple[np.ndarray, np.ndarray]:
        """The error-free magnetometer reading of a harder scenario and its time stamps: the field
        (wandering, with the magnets') read mag_delay_s before each stamp, stamps jittered."""
        d = self.disturbances
        if d.mag_delay_s > 0:
            q_mag = dis.delayed(q_mag, self._body_rate(t_mag), d.mag_delay_s)
        t_read = t_mag - d.mag_delay_s
        m_n = (np.broadcast_to(self.m_ref_n, (t_mag.shape[0], 3)) if d.wander is None
               else dis.wander_field(d.wander, self.draws.wander_phase, self.m_ref_n, t_read))
        world, body = dis.magnet_fields(d, self.draws, t_read)
        m_b = mag_model(q_mag, m_n + world) + body
        if d.mag_jitter_s > 0:
            drive = c.rng_jitter.standard_normal(t_mag.shape[0])
            t_mag = dis.jittered(t_mag, d.mag_jitter_s, drive, c.t_mag_last + 1e-6)
            if t_mag.shape[0]:
                c.t_mag_last = float(t_mag[-1])
        return m_b, t_mag

    def collect(self) -> SimulatedFlight:
        """The whole flight in memory (simulate())."""
        parts = list(self)

        def cat(get: Any) -> np.ndarray:
            return np.concatenate([get(p) for p in parts])

        log = ImuLog(
            imu=ImuSamples(t=cat(lambda p: p.imu.t), omega_b=cat(lambda p: p.imu.omega_b), f_b=cat(lambda p: p.imu.f_b)),
            mag=MagSamples(t=cat(lambda p: p.mag.t), m_b=cat(lambda p: p.mag.m_b)),
            meta=self.meta,
        )
        truth = Truth(t=log.imu.t, q_nb=cat(lambda p: p.truth.q_nb), bias_b=cat(lambda p: p.truth.bias_b),
                      scale_b=cat(lambda p: p.truth.scale_b), accel_b=cat(lambda p: p.truth.accel_b),
                      segments=self.segments)
        return SimulatedFlight(log=log, truth=truth, m_ref_n=self.m_ref_n)


def _calibration_truth(spec: SensorSpec) -> dict[str, Any]:
    """extra["accel_truth"] / ["mag_truth"]: the calibration si = M (raw − offset) that undoes the
    uncalibrated-sensor errors of `spec` (none when it has none)."""
    out: dict[str, Any] = {}
    if spec.accel_matrix is not None or any(spec.accel_bias_ms2):
        t_acc = np.eye(3) if spec.accel_matrix is None else np.asarray(spec.accel_matrix, dtype=float)
        # M = T⁻¹, offset = b
        out["accel_truth"] = {"offset": list(map(float, spec.accel_bias_ms2)),
                              "matrix": np.linalg.inv(t_acc).tolist(), "error_matrix": t_acc.tolist()}
    if spec.mag_soft_iron is not None or any(spec.mag_hard_iron_ut):
        s_mag = np.eye(3) if spec.mag_soft_iron is None else np.asarray(spec.mag_soft_iron, dtype=float)
        # M = S⁻¹, offset = h (µT)
        out["mag_truth"] = {"offset": list(map(float, spec.mag_hard_iron_ut)),
                            "matrix": np.linalg.inv(s_mag).tolist(), "error_matrix": s_mag.tolist()}
    return out


def simulate(
    scenario: str = "paper-flight",
    duration: float = 300.0,
    rate: float = 100.0,
    mag_rate: float = 20.0,
    seed: int = 0,
    noise: float = 1.0,
    field_ut: float = DEFAULT_FIELD_UT,
    inclination_deg: float = DEFAULT_INCLINATION_DEG,
    declination_deg: float = DEFAULT_DECLINATION_DEG,
    *,
    sensors: SensorSpec | None = None,
    substeps: int = 10,
    gravity: float = STANDARD_GRAVITY,
) -> SimulatedFlight:
    """Simulate one flight of `scenario` (one of `SCENARIOS`), whole, in memory (FlightStream
    generates the same flight chunk by chunk).

    duration s, rate Hz (IMU), mag_rate Hz (magnetometer, own time base); seed makes every
    random draw; noise scales all noise (white noise and the bias/scale random walks; 0 gives
    error-free signals apart from the constant gyro bias and scale factor, which stay);
    field_ut / inclination_deg (+ down) / declination_deg (+ east) the site's Earth field;
    sensors the error model (default `PAPER_SENSORS`, then the scenario's overrides);
    substeps the truth-integration substeps per IMU period; gravity m/s².
    """
    return FlightStream(scenario, duration, rate, mag_rate, seed, noise, field_ut, inclination_deg, declination_deg,
                        sensors=sensors, substeps=substeps, gravity=gravity).collect()


def truth_to_frame(truth: Truth) -> dict[str, np.ndarray]:
    """Columns of the truth file: t (s), q_w q_x q_y q_z, bias_{x,y,z}_dps (°/s), scale_{x,y,z}."""
    bias_dps = np.degrees(truth.bias_b)
    return {
        "t": truth.t,
        "q_w": truth.q_nb[:, 0],
        "q_x": truth.q_nb[:, 1],
        "q_y": truth.q_nb[:, 2],
        "q_z": truth.q_nb[:, 3],
        "bias_x_dps": bias_dps[:, 0],
        "bias_y_dps": bias_dps[:, 1],
        "bias_z_dps": bias_dps[:, 2],
        "scale_x": truth.scale_b[:, 0],
        "scale_y": truth.scale_b[:, 1],
        "scale_z": truth.scale_b[:, 2],
    }
