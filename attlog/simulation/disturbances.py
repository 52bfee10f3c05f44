"""What real boards and rooms do that the filter's model does not: the effects of the harder
simulated scenarios (`hard-flight`, the magnet and room scenarios, `saturation`).

The filter models a gyro as ω̃ = s·ω + b + η with b and s random walks, a uniform constant
field and an accelerometer that reads gravity plus white noise. Each effect here breaks one of
those assumptions, by an amount taken from datasheets and from how such boards are mounted:

* **coning** (real motion): a body rate A·(sin 2πft, cos 2πft, 0) added to the profile's — the
  truth turns with it, and a gyro sampled at instants (below) cannot integrate it exactly;
* **instant gyro samples**: ω̃_k is the body rate at t_k, not the mean over (t_k−1, t_k] of an
  ideal delta-angle output (the default simulator's sample);
* **axis misalignment**: ω̃ = s·(M ω) + …, M = I + small off-diagonal terms (not in the filter);
* **coloured bias** (bias instability): a first-order Gauss–Markov process of σ and τ per axis,
  and a **warm-up drift** b_T(t) = A·(1 − e^(−t/τ)) (temperature settling after power-on), both
  counted in the truth's bias;
* **vibration** of the mount: sinusoids of the accelerometer (m/s²) and of the gyro (°/s) at a
  frequency near the rotor's, aliased by the IMU rate as a real sampled sensor aliases them;
* **saturation** at the device's range: the gyro and accelerometer readings are clipped there
  (the range is written into the log's metadata);
* **magnetometer delay and time-stamp jitter**: the field is read `delay` s before the sample's
  time stamp, and the stamps carry white jitter (kept in order);
* **a field that is not uniform** (`FieldWander`): heading, dip and strength of the reference
  wander slowly, as when a board moves through a building;
* **magnets** (`Magnet`): a dipole field B = μ0/4π·(3(m·r̂)r̂ − m)/r³ fixed to the board, fixed
  in the room (the board turns in place near it: the reference field changes and stays
  changed), or carried past the board (a transient disturbance).

Directions and phases are drawn once per seed; the Gauss–Markov drive and the jitter are drawn
sample after sample, so a flight cut into chunks gives the same bits as one pass.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from attlog.geometry.quaternion import quat_multiply, rotvec_to_quat

#: μ0/4π (T·m/A).
MU0_OVER_4PI = 1e-7
MAGNET_KINDS = ("attached", "room", "pass")


@dataclass(frozen=True)
class Magnet:
    """A small magnet (dipole moment `moment_am2`, A·m²) `distance_m` from the sensor.

    kind "attached": fixed to the board from t_on (its field is constant in body axes);
    "room": fixed in the room from t_on while the board turns in place near it (constant in
    world axes: the reference field itself changes); "pass": carried past the board in a
    straight line at `speed_mps`, closest (`distance_m`) at t_on. The field of "attached" and
    "room" is reached over `ramp_s` (as when the magnet is brought in) and lasts to t_off.
    """

    kind: str
    t_on: float
    distance_m: float
    moment_am2: float = 0.05
    t_off: float = math.inf
    speed_mps: float = 0.2
    ramp_s: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in MAGNET_KINDS:
            raise ValueError(f"magnet kind must be one of {', '.join(MAGNET_KINDS)}, got {self.kind!r}")
        if not (self.distance_m > 0 and self.moment_am2 > 0 and self.ramp_s > 0 and self.speed_mps > 0):
            raise ValueError("magnet distance, moment, ramp and speed must be > 0")


@dataclass(frozen=True)
class FieldWander:
    """Slow sinusoidal wander of the reference field: heading and dip (°) and strength (fraction),
    each with its own period (s) and a phase drawn from the seed."""

    heading_deg: float = 0.0
    dip_deg: float = 0.0
    strength: float = 0.0
    periods_s: tuple[float, float, float] = (90.0, 70.0, 110.0)


@dataclass(frozen=True)
class Disturbances:
    """The effects of one harder scenario (module docstring); every default is off."""

    coning_dps: float = 0.0  # amplitude A of the coning body rate, °/s
    coning_hz: float = 0.0
    instant_gyro: bool = False  # ω̃_k = ω(t_k) instead of the interval's mean rate
    gyro_misalignment: float = 0.0  # off-diagonal terms of M, drawn in ±this
    bias_gm_dps: float = 0.0  # Gauss–Markov bias σ per axis, °/s
    bias_gm_tau_s: float = 30.0
    warmup_drift_dps: float = 0.0  # |A| of the warm-up drift per axis (random sign), °/s
    warmup_tau_s: float = 120.0
    vibration_hz: float = 0.0
    accel_vibration_ms2: float = 0.0  # amplitude per axis, m/s²
    gyro_vibration_dps: float = 0.0  # amplitude per axis, °/s
    gyro_range_dps: tuple[float, float, float] | None = None
    accel_range_ms2: float | None = None
    mag_delay_s: float = 0.0
    mag_jitter_s: float = 0.0  # σ of the magnetometer's time-stamp jitter
    wander: FieldWander | None = None
    magnets: tuple[Magnet, ...] = field(default_factory=tuple)

    def metadata(self) -> dict[str, object]:
        """What the log's metadata records of these effects (ranges under their own keys)."""
        out: dict[str, object] = {k: v for k, v in self.__dict__.items() if k not in ("wander", "magnets")}
        out["wander"] = None if self.wander is None else dict(self.wander.__dict__)
        out["magnets"] = [dict(m.__dict__) for m in self.magnets]
        return out


@dataclass
class DisturbanceDraws:
    """What a seed draws once for a Disturbances: misalignment, warm-up signs, vibration phases,
    wander phases, each magnet's direction and moment axis."""

    misalignment: np.ndarray  # (3, 3) M
    warmup_b: np.ndarray  # (3,) rad/s, signed A
    vib_phase: np.ndarray  # (2, 3) rad: accelerometer, gyro
    wander_phase: np.ndarray  # (3,) rad
    magnet_r: np.ndarray  # (n, 3) unit position of each magnet (body axes, or world axes)
    magnet_m: np.ndarray  # (n, 3) unit moment direction
    magnet_v: np.ndarray  # (n, 3) unit direction of travel of a passing magnet (⊥ r)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def draw(d: Disturbances, rng: np.random.Generator) -> DisturbanceDraws:
    """The per-seed constants of `d` (the same for any duration, rate or chunking)."""
    off = rng.uniform(-1.0, 1.0, (3, 3)) * d.gyro_misalignment
    np.fill_diagonal(off, 0.0)
    warm = math.radians(d.warmup_drift_dps) * rng.choice([-1.0, 1.0], 3)
    vib = rng.uniform(0.0, 2 * math.pi, (2, 3))
    wander = rng.uniform(0.0, 2 * math.pi, 3)
    n = len(d.magnets)
    r = _unit(rng.standard_normal((n, 3)))
    m = _unit(rng.standard_normal((n, 3)))
    v = rng.standard_normal((n, 3))
    v = _unit(v - np.sum(v * r, axis=1, keepdims=True) * r) if n else v
    return DisturbanceDraws(np.eye(3) + off, warm, vib, wander, r, m, v)


def dipole_field_ut(moment: np.ndarray, r: np.ndarray) -> np.ndarray:
    """B = μ0/4π·(3(m·r̂)r̂ − m)/|r|³ in µT of dipoles `moment` (A·m²) at offsets `r` (m), rows."""
    dist = np.linalg.norm(r, axis=-1, keepdims=True)
    rh = r / dist
    return 1e6 * MU0_OVER_4PI * (3.0 * np.sum(moment * rh, axis=-1, keepdims=True) * rh - moment) / dist**3


def ramp(t: np.ndarray, t_on: float, t_off: float, width: float) -> np.ndarray:
    """0 before t_on, a raised-cosine rise to 1 over `width` s, 1 until t_off, then 0."""
    u = np.clip((t - t_on) / width, 0.0, 1.0)
    return np.where(t < t_off, 0.5 - 0.5 * np.cos(np.pi * u), 0.0)


def coning_rate(d: Disturbances, t: np.ndarray) -> np.ndarray:
    """(m, 3) coning body rate (rad/s) at times t: A·(sin 2πft, cos 2πft, 0)."""
    out = np.zeros((t.shape[0], 3))
    if d.coning_dps > 0 and d.coning_hz > 0:
        a, w = math.radians(d.coning_dps), 2 * math.pi * d.coning_hz
        out[:, 0] = a * np.sin(w * t)
        out[:, 1] = a * np.cos(w * t)
    return out


def warmup_bias(draws: DisturbanceDraws, d: Disturbances, t: np.ndarray) -> np.ndarray:
    """(m, 3) warm-up drift of the gyro bias (rad/s): A·(1 − e^(−t/τ))."""
    return draws.warmup_b * (1.0 - np.exp(-t / d.warmup_tau_s))[:, None]


def gauss_markov(state: np.ndarray, sigma: float, tau: float, dt: float, drive: np.ndarray) -> np.ndarray:
    """(m, 3) first-order Gauss–Markov samples x_k = a·x_(k−1) + σ√(1 − a²)·w_k, a = e^(−dt/τ),
    from the carried `state` (updated in place) and the standard-normal `drive` (m, 3)."""
    a = math.exp(-dt / tau)
    gain = sigma * math.sqrt(1.0 - a * a)
    out = np.empty_like(drive)
    x = state.copy()
    for k in range(drive.shape[0]):  # short recursions (3 axes): the chunk's length in steps
        x = a * x + gain * drive[k]
        out[k] = x
    state[:] = x
    return out


def vibration(amplitude: float, hz: float, phase: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(m, 3) sinusoidal vibration of `amplitude` per axis at `hz`, phases per axis."""
    if amplitude == 0 or hz == 0:
        return np.zeros((t.shape[0], 3))
    return amplitude * np.sin(2 * math.pi * hz * t[:, None] + phase[None, :])


def wander_field(w: FieldWander, phase: np.ndarray, m_ref_n: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(m, 3) reference field (NED) at times t with its heading, dip and strength wandering."""
    strength = np.linalg.norm(m_ref_n)
    dec = math.atan2(m_ref_n[1], m_ref_n[0])
    inc = math.atan2(m_ref_n[2], math.hypot(m_ref_n[0], m_ref_n[1]))
    p = w.periods_s
    d = dec + math.radians(w.heading_deg) * np.sin(2 * math.pi * t / p[0] + phase[0])
    i = inc + math.radians(w.dip_deg) * np.sin(2 * math.pi * t / p[1] + phase[1])
    f = strength * (1.0 + w.strength * np.sin(2 * math.pi * t / p[2] + phase[2]))
    return f[:, None] * np.stack([np.cos(i) * np.cos(d), np.cos(i) * np.sin(d), np.sin(i)], axis=1)


def magnet_fields(d: Disturbances, draws: DisturbanceDraws, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(world, body) (m, 3) µT: the magnets' fields at times t, those fixed in the room or passing
    (world axes) and those fixed to the board (body axes)."""
    world = np.zeros((t.shape[0], 3))
    body = np.zeros((t.shape[0], 3))
    for i, mag in enumerate(d.magnets):
        moment = mag.moment_am2 * draws.magnet_m[i]
        if mag.kind == "pass":
            r = mag.distance_m * draws.magnet_r[i] + (t - mag.t_on)[:, None] * mag.speed_mps * draws.magnet_v[i]
            world += dipole_field_ut(moment[None, :], r)
            continue
        b = dipole_field_ut(moment[None, :], mag.distance_m * draws.magnet_r[i][None, :])[0]
        (body if mag.kind == "attached" else world)[:] += ramp(t, mag.t_on, mag.t_off, mag.ramp_s)[:, None] * b
    return world, body


def delayed(q_nb: np.ndarray, omega_b: np.ndarray, delay: float) -> np.ndarray:
    """The attitude `delay` s before: q ⊗ exp(−ω·delay/2) (body rate ω held over the delay)."""
    return quat_multiply(q_nb, rotvec_to_quat(-omega_b * delay))


def jittered(t: np.ndarray, sigma: float, drive: np.ndarray, floor: float) -> np.ndarray:
    """Time stamps t + σ·drive, kept increasing (each at least 1 µs after the one before, the
    first not before `floor`)."""
    out = t + sigma * drive
    if out.shape[0]:
        out[0] = max(out[0], floor)
        step = 1e-6 * np.arange(out.shape[0])
        out = np.maximum.accumulate(out - step) + step
    return out


def clip_range(x: np.ndarray, limit: np.ndarray | float | None) -> np.ndarray:
    """Readings clipped at ±limit per axis (a saturated sensor); None: unchanged."""
    if limit is None:
        return x
    lim = np.asarray(limit, dtype=float)
    return np.clip(x, -lim, lim)
