"""Truth motion profiles, one small builder function per scenario, registered in `SCENARIO_BUILDERS`.

A `Profile` describes the motion in continuous time:

* the attitude as smooth ZYX Euler angles φ(t), θ(t), ψ(t) (C_nb = Rz(ψ)·Ry(θ)·Rx(φ)): a
  constant base attitude plus a sum of smooth *events* on one angle each; Euler angles are
  only the design language, keeping pitch far from ±90° by construction;
* the body rate ω_b(t) derived from them analytically (`Profile.omega_b`); this, not the
  Euler angles, is what the simulator integrates to get the truth attitude;
* the inertial (non-gravitational) acceleration a_b(t) in body axes (`Profile.accel_b`),
  zero outside explicit acceleration events;
* named time spans (`segments`) and optional sensor overrides for the scenario.

Event shapes (u = (t − t0)/T in [0, 1], both C², rates and angular accelerations zero at the
ends): a *step* moves its angle by A with A·(u − sin(2πu)/2π), peak rate 2A/T; a *pulse*
goes out and back with A·sin⁴(πu), peak rate ≈ 4.08·A/T.

To add a scenario: write `def my_scenario(duration: float) -> Profile` and add it to
`SCENARIO_BUILDERS`; `simulate()` and the CLI pick it up from there.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from attlog.conventions import STANDARD_GRAVITY
from attlog.errors import ConfigError
from attlog.geometry.euler import euler_to_quat

from .disturbances import Disturbances, FieldWander, Magnet

ROLL, PITCH, YAW = 0, 1, 2
_TWO_PI = 2.0 * np.pi


def _shape(kind: str, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised event shape s(u) and its derivative ds/du."""
    if kind == "step":
        return u - np.sin(_TWO_PI * u) / _TWO_PI, 1.0 - np.cos(_TWO_PI * u)
    if kind == "pulse":
        s = np.sin(np.pi * u)
        return s**4, 4.0 * np.pi * s**3 * np.cos(np.pi * u)
    raise ValueError(f"unknown event kind {kind!r} (expected 'step' or 'pulse')")


def _sorted(t: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """(times in non-decreasing order, the order used, or None when they already were)."""
    t = np.asarray(t, dtype=float)
    if t.size > 1 and np.any(np.diff(t) < 0):
        order = np.argsort(t, kind="stable")
        return t[order], order
    return t, None


def _unsort(x: np.ndarray, order: np.ndarray | None) -> np.ndarray:
    """Rows of x (computed at sorted times) back in the callers' order."""
    if order is None:
        return x
    out = np.empty_like(x)
    out[order] = x
    return out


@dataclass(frozen=True)
class AngleEvent:
    """A smooth change of one Euler angle (`axis` ROLL/PITCH/YAW) over [t0, t0 + duration] s.

    kind "step": the angle ends `amplitude` rad higher; "pulse": it goes out by `amplitude`
    rad and comes back.
    """

    axis: int
    kind: str
    t0: float
    duration: float
    amplitude: float

    @property
    def t1(self) -> float:
        return self.t0 + self.duration


@dataclass(frozen=True)
class AccelEvent:
    """Inertial acceleration `vector_b` (m/s², body axes) over [t0, t1] s, reached and left
    through C² ramps of `ramp` s at each end (so a_b ≠ 0 exactly on (t0, t1))."""

    t0: float
    t1: float
    ramp: float
    vector_b: tuple[float, float, float]

    def weight(self, t: np.ndarray) -> np.ndarray:
        w = np.ones_like(t)
        up = (t - self.t0) / self.ramp
        down = (self.t1 - t) / self.ramp
        w = np.where(up < 1.0, _shape("step", np.clip(up, 0.0, 1.0))[0], w)
        w = np.where(down < 1.0, _shape("step", np.clip(down, 0.0, 1.0))[0], w)
        return w


@dataclass(frozen=True)
class Profile:
    """Continuous-time truth motion of one scenario (see module docstring).

    Evaluation methods take times in s (any order, any shape (m,)) and return (m, 3) arrays.
    """

    name: str
    euler0: tuple[float, float, float]  # rad, base attitude [roll, pitch, yaw]
    angle_events: tuple[AngleEvent, ...] = ()
    accel_events: tuple[AccelEvent, ...] = ()
    segments: dict[str, tuple[float, float]] = field(default_factory=dict)
    sensor_overrides: dict[str, Any] = field(default_factory=dict)
    disturbances: Disturbances | None = None  # effects outside the filter's model (disturbances.py)

    def __post_init__(self) -> None:
        # Completed steps contribute a constant offset after they end: tabulate per axis.
        tables = []
        for axis in (ROLL, PITCH, YAW):
            steps = sorted((e.t1, e.amplitude) for e in self.angle_events if e.kind == "step" and e.axis == axis)
            ends = np.array([s[0] for s in steps], dtype=float)
            cum = np.concatenate([[0.0], np.cumsum([s[1] for s in steps])])
            tables.append((ends, cum))
        object.__setattr__(self, "_step_tables", tuple(tables))
        object.__setattr__(self, "_event_spans", (np.array([e.t0 for e in self.angle_events], dtype=float),
                                                  np.array([e.t1 for e in self.angle_events], dtype=float)))

    def _events_within(self, lo: float, hi: float) -> list[AngleEvent]:
        """The angle events that can act at some time in (lo, hi), in their order (a long
        flight has thousands: a chunk of it only evaluates its own)."""
        t0, t1 = self._event_spans
        return [self.angle_events[i] for i in np.flatnonzero((t0 < hi) & (t1 > lo))]

    @property
    def q0(self) -> np.ndarray:
        """Truth attitude q_nb at t = 0."""
        return euler_to_quat(self.euler(np.array([0.0]))[0])

    def _rows(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(3, m) Euler angles and their rates at non-decreasing times t, one row per angle."""
        m = t.shape[0]
        ang = np.empty((3, m))
        rate = np.zeros((3, m))
        for axis, (ends, cum) in enumerate(self._step_tables):
            ang[axis] = self.euler0[axis]
            if ends.size:  # completed steps: the number of step ends at or before each time
                done = np.cumsum(np.bincount(np.searchsorted(t, ends, side="left"), minlength=m + 1)[:m])
                ang[axis] += cum[done]
        for ev in self._events_within(float(t[0]), float(t[-1])) if m else ():
            i0 = np.searchsorted(t, ev.t0, side="right")
            i1 = np.searchsorted(t, ev.t1, side="left")
            if i1 <= i0:
                continue
            u = (t[i0:i1] - ev.t0) / ev.duration
            s, ds = _shape(ev.kind, u)
            ang[ev.axis, i0:i1] += ev.amplitude * s
            rate[ev.axis, i0:i1] += ev.amplitude * ds / ev.duration
        return ang, rate

    def euler_and_rates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Euler angles [φ, θ, ψ] (rad, ψ unwrapped) and their time derivatives (rad/s), (m, 3)."""
        t, order = _sorted(t)
        ang, rate = self._rows(t)
        return _unsort(ang.T, order), _unsort(rate.T, order)

    def euler(self, t: np.ndarray) -> np.ndarray:
        """(m, 3) designed Euler angles [roll, pitch, yaw] in rad (yaw unwrapped)."""
        return self.euler_and_rates(t)[0]

    def omega_b(self, t: np.ndarray) -> np.ndarray:
        """(m, 3) true body rate (rad/s) from the ZYX Euler kinematics:
        p = φ̇ − ψ̇ sin θ, q = θ̇ cos φ + ψ̇ sin φ cos θ, r = −θ̇ sin φ + ψ̇ cos φ cos θ."""
        t, order = _sorted(t)
        ang, (dphi, dtheta, dpsi) = self._rows(t)
        sf, cf = np.sin(ang[0]), np.cos(ang[0])
        st, ct = np.sin(ang[1]), np.cos(ang[1])
        out = np.empty((t.shape[0], 3))
        out[:, 0] = dphi - dpsi * st
        out[:, 1] = dtheta * cf + dpsi * sf * ct
        out[:, 2] = -dtheta * sf + dpsi * cf * ct
        return _unsort(out, order)

    def accel_b(self, t: np.ndarray) -> np.ndarray:
        """(m, 3) true inertial acceleration in body axes (m/s²); zero outside accel events."""
        t = np.asarray(t, dtype=float)
        out = np.zeros((t.shape[0], 3))
        for ev in self.accel_events:
            inside = (t > ev.t0) & (t < ev.t1)
            if np.any(inside):
                out[inside] += ev.weight(t[inside])[:, None] * np.asarray(ev.vector_b, dtype=float)
        return out


# --------------------------------------------------------------------------- scenarios


def static(duration: float) -> Profile:
    """Still and exactly level, heading north, for the whole duration (Allan variance, biases)."""
    return Profile(name="static", euler0=(0.0, 0.0, 0.0), segments={"still": (0.0, float(duration))})


# One cycle of the paper-flight manoeuvres: (name, length s, parts), each part
# (axis, kind, offset s, duration s, amplitude °). Roll is excited most, then yaw, pitch
# least (paper Fig. 6). Peak rates: roll pulses ≈ 80–95 °/s, yaw steps 45–96 °/s, pitch ≤ ~30 °/s.
# Heading changes sum to zero over a cycle; every manoeuvre ends level.
_PAPER_CYCLE: tuple[tuple[str, float, tuple[tuple[int, str, float, float, float], ...]], ...] = (
    ("roll doublet", 4.5, ((ROLL, "pulse", 0.0, 2.0, 45.0), (ROLL, "pulse", 2.5, 2.0, -45.0))),
    (
        "right turn",
        6.0,
        (
            (ROLL, "step", 0.0, 1.5, 30.0),
            (YAW, "step", 1.0, 4.0, 90.0),
            (PITCH, "pulse", 1.0, 4.0, 5.0),
            (ROLL, "step", 4.5, 1.5, -30.0),
        ),
    ),
    ("pitch doublet", 6.5, ((PITCH, "pulse", 0.0, 3.0, 20.0), (PITCH, "pulse", 3.5, 3.0, -15.0))),
    ("fast yaw left", 2.0, ((YAW, "step", 0.0, 2.0, -90.0), (ROLL, "pulse", 0.0, 2.0, -10.0))),
    (
        "roll-pitch-yaw combo",
        3.0,
        ((ROLL, "pulse", 0.0, 3.0, 60.0), (PITCH, "pulse", 0.0, 3.0, 10.0), (YAW, "pulse", 0.0, 3.0, 20.0)),
    ),
    (
        "left turn",
        6.0,
        (
            (ROLL, "step", 0.0, 1.5, -40.0),
            (YAW, "step", 1.0, 4.0, -120.0),
            (PITCH, "pulse", 1.0, 4.0, 5.0),
            (ROLL, "step", 4.5, 1.5, 40.0),
        ),
    ),
    ("fast yaw right", 2.5, ((YAW, "step", 0.0, 2.5, 120.0), (ROLL, "pulse", 0.0, 2.5, 10.0))),
    ("roll doublet reversed", 5.0, ((ROLL, "pulse", 0.0, 2.2, -50.0), (ROLL, "pulse", 2.6, 2.2, 50.0))),
)
_GAP = 1.0  # s level flight between manoeuvres
_TAIL = 2.0  # s level flight at the end
_ACCEL_B = (3.0, 0.0, -2.0)  # m/s²: 3 forward + 2 up (load factor 1.2), ‖f_b‖ ≈ 12.2 m/s²
_ACCEL_RAMP = 0.5  # s
_ACCEL_MARGIN = 2.0  # s level flight before and after the acceleration


def _fill(t_start: float, t_end: float, first: int) -> tuple[list[AngleEvent], int, float, float]:
    """Place whole manoeuvres of the cycle, in order from index `first`, into [t_start, t_end].

    Returns the events, the index of the next manoeuvre, and the span actually used."""
    events: list[AngleEvent] = []
    cursor, i = t_start, first
    while True:
        _, length, parts = _PAPER_CYCLE[i % len(_PAPER_CYCLE)]
        if cursor + length > t_end:
            break
        for axis, kind, offset, dur, amp_deg in parts:
            events.append(AngleEvent(axis, kind, cursor + offset, dur, float(np.radians(amp_deg))))
        cursor += length + _GAP
        i += 1
    used_end = cursor - _GAP if i > first else t_start
    return events, i, t_start, used_end


def paper_flight(duration: float) -> Profile:
    """The paper's experiment (Figs. 5, 6, 8), for any duration ≥ 60 s.

    Schedule (d = duration): still and level-ish (roll 1.5°, pitch −2°, heading 35°) for
    t_s = clip(0.1·d, 20, 60) s; manoeuvres (`_PAPER_CYCLE`, repeated); in the middle of the
    flight, level cruise with one inertial acceleration of 3 m/s² forward + 2 m/s² up in body
    axes for min(12, 0.2·(d − t_s)) s (0.5 s ramps included), 2 s of level flight either side;
    manoeuvres again; 2 s level at the end. Pitch stays within about ±25°.
    """
    d = float(duration)
    if not d >= 60.0:
        raise ConfigError(f"scenario 'paper-flight' needs duration >= 60 s, got {duration}")
    t_still = float(np.clip(0.1 * d, 20.0, 60.0))
    accel_len = min(12.0, 0.2 * (d - t_still))
    mid = 0.5 * (t_still + d)
    a0, a1 = mid - 0.5 * accel_len, mid + 0.5 * accel_len
    cruise0, cruise1 = a0 - _ACCEL_MARGIN, a1 + _ACCEL_MARGIN
    ev1, nxt, m1a, m1b = _fill(t_still, cruise0, 0)
    ev2, _, m2a, m2b = _fill(cruise1, d - _TAIL, nxt)
    segments = {
        "still": (0.0, t_still),
        "manoeuvres_1": (m1a, m1b),
        "cruise": (cruise0, cruise1),
        "inertial_accel": (a0, a1),
        "manoeuvres_2": (m2a, m2b),
    }
    return Profile(
        name="paper-flight",
        euler0=(float(np.radians(1.5)), float(np.radians(-2.0)), float(np.radians(35.0))),
        angle_events=tuple(ev1 + ev2),
        accel_events=(AccelEvent(a0, a1, _ACCEL_RAMP, _ACCEL_B),),
        segments=segments,
    )


# ----------------------------------------------------------------- calibration scenarios

#: Still orientations of `six-position`, (roll, pitch) in degrees, heading 0: the six
#: axis-aligned positions (±z, ±y, ±x along gravity) then six tilted ones, so that both the
#: aligned six-position fit and the ellipsoid fit of `attlog.calibration.accel` are determined.
SIX_POSITIONS_DEG: tuple[tuple[float, float], ...] = (
    (0.0, 0.0), (180.0, 0.0), (90.0, 0.0), (-90.0, 0.0), (0.0, 90.0), (0.0, -90.0),
    (45.0, 45.0), (-45.0, 45.0), (135.0, -45.0), (-135.0, -45.0), (30.0, -60.0), (-120.0, 60.0),
)
_SIX_TRANSITION = 3.0  # s per change of orientation
_SIX_TURN = 6.0  # s per whole turn (peak rate 120 °/s)
#: Uncalibrated accelerometer of `six-position`: raw = T·f + b (scale 0.9–2.5 %, misalignment
#: up to 0.6 %, offsets 0.08–0.2 m/s²); the truth is recorded in meta.extra["accel_truth"].
SIX_POSITION_ACCEL_MATRIX = ((1.012, 0.004, -0.003), (0.002, 0.991, 0.006), (-0.005, 0.003, 1.025))
SIX_POSITION_ACCEL_BIAS = (0.12, -0.08, 0.20)


def six_position(duration: float) -> Profile:
    """Accelerometer and gyro-scale calibration on a table, for any duration ≥ 120 s.

    The board rests in each orientation of `SIX_POSITIONS_DEG` (segments "position_01" …
    "position_12"), changing orientation by smooth steps of `_SIX_TRANSITION` s; then it goes
    back to level ("level") and makes one whole turn about body x, y and z in turn (segments
    "turn_x", "turn_y", "turn_z", `_SIX_TURN` s each), resting ("rest_x", "rest_y", "rest_z")
    after each. Every rest lasts (duration − 54)/16 s. The accelerometer has the scale,
    misalignment and offset errors `SIX_POSITION_ACCEL_*` (sensor overrides).
    """
    d = float(duration)
    n_hold = len(SIX_POSITIONS_DEG) + 4
    fixed = len(SIX_POSITIONS_DEG) * _SIX_TRANSITION + 3 * _SIX_TURN
    if not d >= 120.0:
        raise ConfigError(f"scenario 'six-position' needs duration >= 120 s, got {duration}")
    hold = (d - fixed) / n_hold
    events: list[AngleEvent] = []
    segments: dict[str, tuple[float, float]] = {}
    t = 0.0
    prev = SIX_POSITIONS_DEG[0]
    targets = list(SIX_POSITIONS_DEG) + [(0.0, 0.0)]
    for i, (roll, pitch) in enumerate(targets):
        if i:
            for axis, delta in ((ROLL, roll - prev[0]), (PITCH, pitch - prev[1])):
                if delta:
                    events.append(AngleEvent(axis, "step", t, _SIX_TRANSITION, float(np.radians(delta))))
            t += _SIX_TRANSITION
            prev = (roll, pitch)
        name = f"position_{i + 1:02d}" if i < len(SIX_POSITIONS_DEG) else "level"
        segments[name] = (t, t + hold)
        t += hold
    for axis, label in ((ROLL, "x"), (PITCH, "y"), (YAW, "z")):
        events.append(AngleEvent(axis, "step", t, _SIX_TURN, _TWO_PI))
        segments[f"turn_{label}"] = (t, t + _SIX_TURN)
        t += _SIX_TURN
        segments[f"rest_{label}"] = (t, t + hold)
        t += hold
    return Profile(
        name="six-position",
        euler0=(0.0, 0.0, 0.0),
        angle_events=tuple(events),
        segments=segments,
        sensor_overrides={"accel_matrix": SIX_POSITION_ACCEL_MATRIX, "accel_bias_ms2": SIX_POSITION_ACCEL_BIAS},
    )


#: Attitudes (roll, pitch) in degrees at which `mag-sweep` makes one whole turn in heading.
MAG_SWEEP_STATIONS_DEG: tuple[tuple[float, float], ...] = (
    (0.0, 0.0), (90.0, 30.0), (180.0, 0.0), (270.0, -30.0), (0.0, 60.0), (0.0, -60.0), (90.0, -40.0),
    (270.0, 40.0),
)
_SWEEP_STILL = 5.0  # s still at the start (gyro bias)
_SWEEP_TRANSITION = 3.0  # s between stations
_SWEEP_TAIL = 3.0  # s still at the end
#: Uncalibrated magnetometer of `mag-sweep`: raw = S·m + h (µT), S symmetric; the truth is
#: recorded in meta.extra["mag_truth"].
MAG_SWEEP_HARD_IRON_UT = (12.0, -8.0, 25.0)
MAG_SWEEP_SOFT_IRON = ((1.08, 0.03, -0.02), (0.03, 0.95, 0.04), (-0.02, 0.04, 1.02))


def mag_sweep(duration: float) -> Profile:
    """Magnetometer calibration sweep (hard and soft iron), for any duration ≥ 60 s.

    Still and level for `_SWEEP_STILL` s (segment "still", which lasts until the first motion);
    then, at each attitude of
    `MAG_SWEEP_STATIONS_DEG` (reached by a smooth step of `_SWEEP_TRANSITION` s), one whole
    turn in heading (alternating direction; segments "turn_1" …), each lasting
    (duration − 35)/8 s; back to level and still for `_SWEEP_TAIL` s ("tail"). The field seen
    in body axes covers the sphere. The magnetometer has the hard- and soft-iron errors
    `MAG_SWEEP_*` (sensor overrides).
    """
    d = float(duration)
    n = len(MAG_SWEEP_STATIONS_DEG)
    if not d >= 60.0:
        raise ConfigError(f"scenario 'mag-sweep' needs duration >= 60 s, got {duration}")
    turn = (d - _SWEEP_STILL - _SWEEP_TAIL - (n + 1) * _SWEEP_TRANSITION) / n
    events: list[AngleEvent] = []
    segments: dict[str, tuple[float, float]] = {"still": (0.0, _SWEEP_STILL)}
    t = _SWEEP_STILL
    prev = (0.0, 0.0)
    for i, (roll, pitch) in enumerate(list(MAG_SWEEP_STATIONS_DEG) + [(0.0, 0.0)]):
        for axis, delta in ((ROLL, roll - prev[0]), (PITCH, pitch - prev[1])):
            if delta:
                events.append(AngleEvent(axis, "step", t, _SWEEP_TRANSITION, float(np.radians(delta))))
        if i == n:
            break
        t += _SWEEP_TRANSITION
        prev = (roll, pitch)
        events.append(AngleEvent(YAW, "step", t, turn, _TWO_PI if i % 2 == 0 else -_TWO_PI))
        segments[f"turn_{i + 1}"] = (t, t + turn)
        t += turn
    # Still until the first motion (the first station may be level already); the last
    # transition (back to level) ends at t + _SWEEP_TRANSITION.
    segments["still"] = (0.0, min(e.t0 for e in events))
    segments["tail"] = (t + _SWEEP_TRANSITION, d)
    return Profile(
        name="mag-sweep",
        euler0=(0.0, 0.0, 0.0),
        angle_events=tuple(events),
        segments=segments,
        sensor_overrides={"mag_hard_iron_ut": MAG_SWEEP_HARD_IRON_UT, "mag_soft_iron": MAG_SWEEP_SOFT_IRON},
    )


# ------------------------------------------------------------- paper Fig. 7 and Fig. 8

#: Turn-on gyro bias (°/s, body x, y, z) of `wrong-bias`: what its too-short start-up fails
#: to measure (sensor override `gyro_bias0_dps`; the scale factors still come from the seed).
WRONG_BIAS_GYRO_BIAS_DPS = (1.5, -1.0, 2.0)
_WRONG_BIAS_STARTUP = 0.5  # s at rest after power-on: shorter than EkfConfig.still_min_s (1 s)


def wrong_bias(duration: float) -> Profile:
    """Paper Fig. 7, a badly estimated initial gyro bias, for any duration ≥ 30 s.

    The start-up is too short: the board rests for only `_WRONG_BIAS_STARTUP` s after
    power-on (segment "startup"), less than the 1 s still start-up the EKF's detector needs
    (`EkfConfig.still_min_s`), so no start-up bias is measured and both the EKF and the gyro
    integration start with zero biases — wrong by the gyros' whole turn-on bias,
    `WRONG_BIAS_GYRO_BIAS_DPS` = (1.5, −1.0, 2.0) °/s (sensor override; plus the usual small
    random walk). Then the paper-flight manoeuvres (`_PAPER_CYCLE`, repeated, 1 s of level
    flight between them; segment "manoeuvres") and level flight to the end (2 s at least).
    Base attitude as in `paper-flight` (roll 1.5°, pitch −2°, heading 35°); no inertial
    acceleration. Gyro integration drifts by about 2 °/s; the EKF, told by its prior that
    the biases are unknown (`EkfConfig.no_still_bias_sigma_dps`), estimates them from the
    accel+mag measurements within seconds and holds the attitude.
    """
    d = float(duration)
    if not d >= 30.0:
        raise ConfigError(f"scenario 'wrong-bias' needs duration >= 30 s, got {duration}")
    t_s = _WRONG_BIAS_STARTUP
    events, _, m_a, m_b = _fill(t_s, d - _TAIL, 0)
    return Profile(
        name="wrong-bias",
        euler0=(float(np.radians(1.5)), float(np.radians(-2.0)), float(np.radians(35.0))),
        angle_events=tuple(events),
        segments={"startup": (0.0, t_s), "manoeuvres": (m_a, m_b)},
        sensor_overrides={"gyro_bias0_dps": WRONG_BIAS_GYRO_BIAS_DPS},
    )


#: Coordinated turn of `inertial-accel`: bank angle (°), airspeed (m/s), roll-in/out time (s).
TURN_BANK_DEG = 30.0
TURN_AIRSPEED_MS = 25.0
_TURN_RAMP = 1.0
_IA_GAP = 3.0  # s level flight between the acceleration and the turn


def _constant_rate(axis: int, t0: float, ramp: float, n_steps: int, rate: float) -> list[AngleEvent]:
    """Steps of 2·ramp s every ramp s from t0: two overlapping steps' rates add to a constant,
    so the angle turns at `rate` rad/s on [t0 + ramp, t0 + n_steps·ramp], reached and left
    smoothly over `ramp` s, and stops at t0 + (n_steps + 1)·ramp."""
    return [AngleEvent(axis, "step", t0 + k * ramp, 2.0 * ramp, rate * ramp) for k in range(n_steps)]


def inertial_accel(duration: float) -> Profile:
    """Paper Fig. 8, sustained inertial acceleration (a_b ≠ 0) while the accelerometer's
    specific force f_b is taken for gravity, for any duration ≥ 60 s.

    Schedule (d = duration, t_s = clip(0.1·d, 10, 30) s): still and level, heading 35°
    ("still", [0, t_s]); manoeuvres ("manoeuvres_1"); in the middle of the flight, level, two
    sustained accelerations separated by `_IA_GAP` s of level flight and with 2 s of level
    flight before and after:

    * "inertial_accel": a_b = 3 m/s² forward + 2 m/s² up (`_ACCEL_B`) for
      round(clip(0.15·(d − t_s), 8, 30)) s (0.5 s ramps included), attitude level:
      ‖f_b‖ ≈ 12.2 m/s², and f_b taken for gravity is tilted by atan(3/11.8) ≈ 14° in pitch;
    * "turn": a coordinated level turn at `TURN_BANK_DEG` = 30° bank and `TURN_AIRSPEED_MS`
      = 25 m/s for round(clip(0.2·(d − t_s), 10, 40)) s (roll-in and roll-out of
      `_TURN_RAMP` s included): heading rate g·tan 30°/25 m/s ≈ 13 °/s, centripetal
      acceleration a_b = g·tan φ·(0, cos φ, −sin φ) (ramped with the bank), so the specific
      force stays along body z, ‖f_b‖ = g/cos 30° ≈ 11.3 m/s², and f_b taken for gravity
      says wings level: 30° of roll error;

    then manoeuvres again ("manoeuvres_2") and level flight to the end (2 s at least). ‖f_b‖
    exceeds g by more than the paper's 0.5 m/s² gate during both (except in the ramps); pure
    rotation (‖f_b‖ = g) everywhere else. The turn is coordinated for standard gravity.
    """
    gravity = STANDARD_GRAVITY
    d = float(duration)
    if not d >= 60.0:
        raise ConfigError(f"scenario 'inertial-accel' needs duration >= 60 s, got {duration}")
    t_s = float(np.clip(0.1 * d, 10.0, 30.0))
    accel_len = float(round(np.clip(0.15 * (d - t_s), 8.0, 30.0)))
    turn_len = _TURN_RAMP * round(np.clip(0.2 * (d - t_s), 10.0, 40.0) / _TURN_RAMP)
    block = 2.0 * _ACCEL_MARGIN + accel_len + _IA_GAP + turn_len
    c0 = 0.5 * (t_s + d) - 0.5 * block
    a0 = c0 + _ACCEL_MARGIN
    a1 = a0 + accel_len
    u0 = a1 + _IA_GAP
    u1 = u0 + turn_len
    ev1, nxt, m1a, m1b = _fill(t_s, c0, 0)
    ev2, _, m2a, m2b = _fill(u1 + _ACCEL_MARGIN, d - _TAIL, nxt)
    phi = float(np.radians(TURN_BANK_DEG))
    rate = gravity * np.tan(phi) / TURN_AIRSPEED_MS
    turn = [AngleEvent(ROLL, "step", u0, _TURN_RAMP, phi), AngleEvent(ROLL, "step", u1 - _TURN_RAMP, _TURN_RAMP, -phi)]
    turn += _constant_rate(YAW, u0, _TURN_RAMP, int(round(turn_len / _TURN_RAMP)) - 1, float(rate))
    a_turn = (0.0, gravity * np.sin(phi), -gravity * np.sin(phi) ** 2 / np.cos(phi))
    return Profile(
        name="inertial-accel",
        euler0=(0.0, 0.0, float(np.radians(35.0))),
        angle_events=tuple(ev1 + turn + ev2),
        accel_events=(AccelEvent(a0, a1, _ACCEL_RAMP, _ACCEL_B),
                      AccelEvent(u0, u1, _TURN_RAMP, tuple(float(v) for v in a_turn))),
        segments={
            "still": (0.0, t_s),
            "manoeuvres_1": (m1a, m1b),
            "inertial_accel": (a0, a1),
            "turn": (u0, u1),
            "manoeuvres_2": (m2a, m2b),
        },
    )


# ------------------------------------------------- harder scenarios (attlog.simulation.disturbances)

#: Ranges of the paper's board: IDG300 ±500 °/s (x, y), ADXRS150 ±150 °/s (z); MMA7260QT at its
#: 1.5 g setting.
PAPER_GYRO_RANGE_DPS = (500.0, 500.0, 150.0)
PAPER_ACCEL_RANGE_MS2 = 1.5 * STANDARD_GRAVITY


def hard_flight(duration: float) -> Profile:
    """paper-flight's motion with every effect outside the filter's model at once, at the levels
    of a small UAV's board: coning 3 °/s at 7 Hz sampled at instants, 1 % axis misalignment,
    bias instability 0.05 °/s (τ 30 s) and a 0.3 °/s warm-up drift (τ 150 s), mount vibration
    at 31 Hz (0.8 m/s², 1 °/s), the magnetometer 15 ms late with 1 ms stamp jitter, and a field
    whose heading, dip and strength wander by 4°, 2° and 3 %."""
    return replace(paper_flight(duration), name="hard-flight", disturbances=Disturbances(
        coning_dps=3.0, coning_hz=7.0, instant_gyro=True, gyro_misalignment=0.01, bias_gm_dps=0.05,
        bias_gm_tau_s=30.0, warmup_drift_dps=0.3, warmup_tau_s=150.0, vibration_hz=31.0, accel_vibration_ms2=0.8,
        gyro_vibration_dps=1.0, mag_delay_s=0.015, mag_jitter_s=0.001, wander=FieldWander(4.0, 2.0, 0.03)))


def magnet_pass(duration: float) -> Profile:
    """paper-flight with a magnet (0.05 A·m²) carried past the board twice, at 35 % and 70 % of
    the flight, 6 cm away at the closest, at 0.2 m/s: a field as strong as the Earth's for about
    a second each time, which the filter must reject and forget."""
    d = float(duration)
    passes = tuple(Magnet("pass", t_on=f * d, distance_m=0.06) for f in (0.35, 0.7))
    return replace(paper_flight(d), name="magnet-pass", disturbances=Disturbances(magnets=passes))


def magnet_attached(distance_m: float) -> Callable[[float], Profile]:
    """Builder of paper-flight with a magnet (0.05 A·m²) fixed to the board `distance_m` from the
    magnetometer from 40 % of the flight on (brought in over 1 s): a new hard iron that stays."""
    name = f"magnet-attached-{round(distance_m * 100)}cm"

    def build(duration: float) -> Profile:
        d = float(duration)
        magnet = Magnet("attached", t_on=0.4 * d, distance_m=distance_m)
        return replace(paper_flight(d), name=name, disturbances=Disturbances(magnets=(magnet,)))

    build.__doc__ = magnet_attached.__doc__
    return build


def room_change(duration: float) -> Profile:
    """paper-flight that moves, at 40 % of the flight, next to a magnet fixed in the room (0.1
    A·m², 12 cm) and turns in place there: the reference field changes by 6–12 µT in world axes
    and stays changed."""
    d = float(duration)
    magnet = Magnet("room", t_on=0.4 * d, distance_m=0.12, moment_am2=0.1)
    return replace(paper_flight(d), name="room-change", disturbances=Disturbances(magnets=(magnet,)))


def saturation(duration: float) -> Profile:
    """paper-flight with three fast yaw turns (360° in 1.2 s: 600 °/s at the peak) and two roll
    flips (360° in 1 s: 720 °/s), beyond the paper board's gyro range (±500, ±500, ±150 °/s), and
    a 0.4 s climb at 12 m/s² beyond its accelerometer's ±1.5 g: the readings are clipped there,
    as the real sensors clip them (the ranges are in the log's metadata)."""
    d = float(duration)
    base = paper_flight(d)
    spins = [AngleEvent(YAW, "step", f * d, 1.2, _TWO_PI) for f in (0.3, 0.55, 0.8)]
    flips = [AngleEvent(ROLL, "step", f * d, 1.0, _TWO_PI) for f in (0.42, 0.68)]
    climb = AccelEvent(0.6 * d, 0.6 * d + 0.4, 0.1, (0.0, 0.0, -12.0))
    return replace(base, name="saturation", angle_events=base.angle_events + tuple(spins + flips),
                   accel_events=base.accel_events + (climb,),
                   disturbances=Disturbances(gyro_range_dps=PAPER_GYRO_RANGE_DPS,
                                             accel_range_ms2=PAPER_ACCEL_RANGE_MS2))


#: Scenario name → builder(duration) -> Profile. The one place to register a new scenario.
SCENARIO_BUILDERS: dict[str, Callable[[float], Profile]] = {
    "static": static,
    "paper-flight": paper_flight,
    "six-position": six_position,
    "mag-sweep": mag_sweep,
    "wrong-bias": wrong_bias,
    "inertial-accel": inertial_accel,
    "hard-flight": hard_flight,
    "magnet-pass": magnet_pass,
    "magnet-attached-4cm": magnet_attached(0.04),
    "magnet-attached-8cm": magnet_attached(0.08),
    "magnet-attached-15cm": magnet_attached(0.15),
    "room-change": room_change,
    "saturation": saturation,
}


def check_scenario(scenario: str) -> None:
    """ConfigError naming the valid scenarios unless `scenario` is registered."""
    if not isinstance(scenario, str) or scenario not in SCENARIO_BUILDERS:
        valid = ", ".join(SCENARIO_BUILDERS)
        raise ConfigError(f"unknown scenario {scenario!r}; valid scenarios: {valid}")


def build_profile(scenario: str, duration: float) -> Profile:
    """The Profile of a registered scenario; ConfigError naming the valid ones otherwise."""
    check_scenario(scenario)
    return SCENARIO_BUILDERS[scenario](duration)
