"""Re-acquisition after rejected innovations (docs/ekf.md §Innovation gates and re-acquisition):
a prediction knocked off by a rotation the gyro missed is brought back by a steady stretch of
rejected measurements, while a field that scatters is never trusted; the σ covers the error."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.estimation.ekf import run_ekf
from attlog.metrics import attitude_errors_deg
from attlog.types import FLAG_HEADING_REJECTED, FLAG_REACQUIRED, FLAG_TILT_REJECTED

#: The missed rotation: at KICK_T (the flight level and flying straight, 2.5 s before its
#: inertial acceleration) the gyro reads 300 °/s less than the truth about one body axis for
#: 0.1 s, a 30° turn it never saw (a glitch, a dropped burst of samples).
KICK_T, KICK_DEG = 46.5, 30.0


def _kicked(flight, axis: int, at: float = KICK_T):
    """The flight's IMU samples with the gyro's missed 30° rotation about body `axis` at t = at."""
    imu = flight.log.imu
    w = imu.omega_b.copy()
    rows = (imu.t >= at) & (imu.t < at + 0.1)
    w[rows, axis] -= np.radians(KICK_DEG / 0.1)
    return replace(imu, omega_b=w)


def _errors(run, flight):
    total, head, incl = attitude_errors_deg(run.result.q_nb, flight.truth.q_nb)
    return total, head, incl


def _config(flight, **settings) -> EkfConfig:
    """The default settings on the simulated world's declination."""
    return EkfConfig(declination_deg=flight.log.meta.extra["declination_deg"], **settings)


@pytest.mark.parametrize("reacquire", [4.0, np.inf])
def test_a_steady_wrong_heading_is_reacquired_not_locked_out(simulated, reacquire):
    """After the missed 30° turn about the vertical every heading innovation is ~30°, beyond the
    gate, and agrees with the others: after heading_reacquire_s of them the heading is trusted
    again and the error falls under 2°; with re-acquisition off the filter stays locked out (the
    case the mechanism exists for), its heading still ~30° off at the end."""
    flight = simulated("paper-flight", duration=90.0, seed=11)
    imu = _kicked(flight, 2)
    run = run_ekf(imu, flight.log.mag, _config(flight, heading_reacquire_s=reacquire))
    t = imu.t
    _, head, _ = _errors(run, flight)
    after = (t > KICK_T + 0.2) & (t < KICK_T + 2.0)
    assert np.all(head[after] > 20.0)  # the kick really knocked the heading off
    rejected = run.result.flags & FLAG_HEADING_REJECTED != 0
    back = run.result.flags & FLAG_REACQUIRED != 0
    end = t > t[-1] - 10.0
    if np.isfinite(reacquire):
        first = t[back & (t > KICK_T)][0]
        assert KICK_T + reacquire < first < KICK_T + reacquire + 2.0
        assert np.all(head[end] < 2.0)
        # the σ widened by the re-acquisition covers the error it leaves
        sig = run.result.sigma_att[:, 2]
        after_back = (t > first) & (t < first + 5.0)
        assert np.all(np.radians(head[after_back]) < 3.0 * sig[after_back] + np.radians(1.0))
    else:
        assert not np.any(back & (t > KICK_T))
        assert rejected[end].any() and np.all(head[end] > 20.0)


@pytest.mark.parametrize("reacquire", [2.0, np.inf])
def test_a_steady_wrong_tilt_is_reacquired_while_moving(simulated, reacquire):
    """The same missed turn about body x (a 30° tilt error) at 62.5 s, as the flight's second
    manoeuvres begin (rolls and turns, the next rest near 70 s): a steady stretch of rejected
    tilt innovations longer than reacquire_s brings the tilt back within 2° while the body
    manoeuvres; with it off the tilt stays 30° off until the rest."""
    flight = simulated("paper-flight", duration=90.0, seed=11)
    kick = 62.5
    imu = _kicked(flight, 0, at=kick)
    run = run_ekf(imu, flight.log.mag, _config(flight, reacquire_s=reacquire))
    t = imu.t
    _, _, incl = _errors(run, flight)
    assert np.all(incl[(t > kick + 0.2) & (t < kick + 1.0)] > 20.0)
    assert (run.result.flags[(t > kick) & (t < kick + 2.0)] & FLAG_TILT_REJECTED).any()
    moving = (t > 65.5) & (t < 69.0)
    if np.isfinite(reacquire):
        assert np.all(incl[moving] < 2.0)
    else:
        assert np.all(incl[moving] > 20.0)


def test_a_scattered_field_is_never_reacquired(simulated):
    """A field that passes the norm and dip checks but points anywhere (each reading turned about
    the body's vertical by a random ±40°, the disturbance that re-acquiring on time alone would
    adopt) is rejected for as long as it lasts and never trusted: the heading rides on the gyro
    and stays within a few degrees."""
    flight = simulated("paper-flight", duration=90.0, seed=12)
    mag = flight.log.mag
    rng = np.random.default_rng(5)
    m = mag.m_b.copy()
    bad = (mag.t > 30.0) & (mag.t < 70.0)
    ang = np.radians(rng.uniform(-40.0, 40.0, size=bad.sum()))
    c, s = np.cos(ang), np.sin(ang)
    x, y = m[bad, 0].copy(), m[bad, 1].copy()
    m[bad, 0], m[bad, 1] = c * x - s * y, s * x + c * y
    run = run_ekf(flight.log.imu, replace(mag, m_b=m), _config(flight, heading_reacquire_s=4.0))
    t = flight.log.imu.t
    inside = (t > 30.0) & (t < 70.0)
    assert (run.result.flags[inside] & FLAG_HEADING_REJECTED).any()
    assert not (run.result.flags[inside] & FLAG_REACQUIRED).any()
    _, head, _ = _errors(run, flight)
    assert np.nanmax(head[inside]) < 5.0
