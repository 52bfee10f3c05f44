"""`simulate()`: a seeded, deterministic, vectorised IMU + magnetometer log with its truth.

How the truth attitude is made
------------------------------
IMU times are t[k] = k/rate, k = 0 … n−1 (n = ⌊duration·rate⌋ + 1). Each IMU period
(t[k−1], t[k]] is split into `substeps` equal sub-intervals of length h; on each the body rate
is held at the profile's value at the sub-interval's midpoint (midpoint rule) and the
quaternion is advanced by the exact step q ⊗ exp(ω h / 2). Composing the substeps gives the
period's increment δq_k; the truth is q[0] = profile.q0, q[k] = q[k−1] ⊗ δq_k, evaluated for
all k at once by a log-depth prefix product (no Python loop over samples). Truth between IMU
times (at magnetometer times) is advanced from q[k−1] with the same substeps, cut at t.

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
(gyro parameters, bias/scale walks, gyro noise, accel noise, mag noise), so the drawn bias and
scale of a seed do not depend on the duration or rates, and `noise` only scales the draws.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from attlog.conventions import STANDARD_GRAVITY, magnetic_reference_ned
from attlog.estimation.quaternion import (
    quat_multiply,
    quat_normalize,
    quat_to_rotvec,
    rotvec_to_quat,
)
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
    random_walk,
    specific_force,
    white_noise_sigma,
)
from .trajectory import SCENARIO_BUILDERS, Profile, build_profile, check_scenario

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


def _prefix_quat_product(dq: np.ndarray) -> np.ndarray:
    """P[i] = dq[0] ⊗ dq[1] ⊗ … ⊗ dq[i] for all i (Hillis–Steele scan, ⌈log2 n⌉ passes)."""
    out = np.array(dq, dtype=float, copy=True)
    shift = 1
    n = out.shape[0]
    while shift < n:
        out[shift:] = quat_multiply(out[:-shift], out[shift:])
        shift *= 2
    return out


def _interval_increments(profile: Profile, t: np.ndarray, dt: float, substeps: int) -> np.ndarray:
    """δq_k over (t[k] − dt, t[k]] for every k: `substeps` exact steps at midpoint rates."""
    h = dt / substeps
    dq = np.zeros((t.shape[0], 4))
    dq[:, 0] = 1.0
    for j in range(substeps):
        w = profile.omega_b(t - dt + (j + 0.5) * h)
        dq = quat_multiply(dq, rotvec_to_quat(w * h))
    return dq


def _attitude_at(
    profile: Profile, t_query: np.ndarray, t: np.ndarray, q: np.ndarray, dt: float, substeps: int
) -> np.ndarray:
    """Truth q_nb at arbitrary times in [t[0], t[-1]], consistent with the IMU-time truth."""
    h = dt / substeps
    k = np.clip(np.floor((t_query - t[0]) / dt).astype(int), 0, t.shape[0] - 2)
    tb = t[k]
    tau = t_query - tb
    out = q[k].copy()
    for j in range(substeps):
        step = np.clip(tau - j * h, 0.0, h)
        w = profile.omega_b(tb + (j + 0.5) * h)
        out = quat_multiply(out, rotvec_to_quat(w * step[:, None]))
    return quat_normalize(out)


def _positive_finite(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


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
    """Simulate one flight of `scenario` (one of `SCENARIOS`).

    duration s, rate Hz (IMU), mag_rate Hz (magnetometer, own time base); seed makes every
    random draw; noise scales all noise (white noise and the bias/scale random walks; 0 gives
    error-free signals apart from the constant gyro bias and scale factor, which stay);
    field_ut / inclination_deg (+ down) / declination_deg (+ east) the site's Earth field;
    sensors the error model (default `PAPER_SENSORS`, then the scenario's overrides);
    substeps the truth-integration substeps per IMU period; gravity m/s².
    """
    check_scenario(scenario)
    duration = _positive_finite("duration", duration)
    rate = _positive_finite("rate", rate)
    mag_rate = _positive_finite("mag_rate", mag_rate)
    field_ut = _positive_finite("field_ut", field_ut)
    noise = float(noise)
    if not (math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a finite number >= 0, got {noise!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    substeps = int(substeps)
    n = int(math.floor(duration * rate + 1e-9)) + 1
    if n < 2:
        raise ValueError(f"duration × rate must give at least two IMU samples (got {duration} s at {rate} Hz)")

    profile = build_profile(scenario, duration)
    spec = replace(sensors if sensors is not None else PAPER_SENSORS, **profile.sensor_overrides)
    rng_param, rng_walk, rng_gyro, rng_accel, rng_mag = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5)
    )

    # Truth attitude and error-free gyro.
    dt = 1.0 / rate
    t = np.arange(n) * dt
    dq = _interval_increments(profile, t, dt, substeps)
    omega_true = quat_to_rotvec(dq) / dt
    q = np.empty((n, 4))
    q[0] = profile.q0
    q[1:] = quat_multiply(profile.q0, _prefix_quat_product(dq[1:]))
    q = quat_normalize(q)

    # Gyro: ω̃ = s·ω + b + η.
    bias0, scale0 = draw_gyro_parameters(rng_param, spec)
    bias_b = random_walk(rng_walk, bias0, noise * np.radians(spec.gyro_bias_rw_dps_rts), dt, n)
    scale_b = random_walk(rng_walk, scale0, noise * spec.gyro_scale_rw_per_rts, dt, n)
    gyro_sigma = white_noise_sigma(np.radians(spec.gyro_noise_density_dps), rate)
    omega_meas = gyro_measure(omega_true, bias_b, scale_b, noise * gyro_sigma, rng_gyro)

    # Accelerometer: specific force at t[k].
    accel_b = profile.accel_b(t)
    accel_sigma = float(white_noise_sigma(spec.accel_noise_density_ug * 1e-6 * gravity, rate))
    f_meas = add_white_noise(
        distort(specific_force(q, accel_b, gravity), spec.accel_matrix), noise * accel_sigma, rng_accel,
        np.asarray(spec.accel_bias_ms2)
    )

    # Magnetometer on its own time base, offset by half an IMU period.
    mag_offset = 0.5 * dt
    m = int(math.floor((t[-1] - mag_offset) * mag_rate + 1e-9)) + 1
    t_mag = mag_offset + np.arange(max(m, 0)) / mag_rate
    m_ref_n = field_ut * magnetic_reference_ned(inclination_deg, declination_deg)
    q_mag = _attitude_at(profile, t_mag, t, q, dt, substeps)
    m_meas = add_white_noise(distort(mag_model(q_mag, m_ref_n), spec.mag_soft_iron), noise * spec.mag_noise_ut,
                             rng_mag, np.asarray(spec.mag_hard_iron_ut))

    segments = {k: (float(a), float(b)) for k, (a, b) in profile.segments.items()}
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
        "m_ref_n_ut": m_ref_n.tolist(),
        "gyro_bias0_dps": np.degrees(bias0).tolist(),
        "gyro_scale0": scale0.tolist(),
        "gyro_sigma_dps": (noise * np.degrees(gyro_sigma)).tolist(),
        "accel_sigma_ms2": noise * accel_sigma,
        "mag_sigma_ut": noise * spec.mag_noise_ut,
        "sensors": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(spec).items()},
        "segments": {k: list(v) for k, v in segments.items()},
        "gyro_sample": "constant rate carrying q(t[k-1]) to q(t[k]) (mean rate over (t[k-1], t[k]])",
        "world": World(float(declination_deg), float(inclination_deg), field_ut, float(gravity)),
    }
    if spec.accel_matrix is not None or any(spec.accel_bias_ms2):
        t_acc = np.eye(3) if spec.accel_matrix is None else np.asarray(spec.accel_matrix, dtype=float)
        # Truth of the accelerometer calibration si = M (raw − offset): M = T⁻¹, offset = b.
        extra["accel_truth"] = {"offset": list(map(float, spec.accel_bias_ms2)),
                                "matrix": np.linalg.inv(t_acc).tolist(), "error_matrix": t_acc.tolist()}
    if spec.mag_soft_iron is not None or any(spec.mag_hard_iron_ut):
        s_mag = np.eye(3) if spec.mag_soft_iron is None else np.asarray(spec.mag_soft_iron, dtype=float)
        # Truth of the magnetometer calibration si = M (raw − offset): M = S⁻¹, offset = h (µT).
        extra["mag_truth"] = {"offset": list(map(float, spec.mag_hard_iron_ut)),
                              "matrix": np.linalg.inv(s_mag).tolist(), "error_matrix": s_mag.tolist()}
    log = ImuLog(
        imu=ImuSamples(t=t, omega_b=omega_meas, f_b=f_meas),
        mag=MagSamples(t=t_mag, m_b=m_meas),
        meta=LogMeta(source=f"simulate:{scenario}", format="simulation", extra=extra),
    )
    truth = Truth(t=t, q_nb=q, bias_b=bias_b, scale_b=scale_b, accel_b=accel_b, segments=segments)
    return SimulatedFlight(log=log, truth=truth, m_ref_n=m_ref_n)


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
