"""The magnetometer delay estimated from the log (attlog.calibration.timing): simulated truth."""
from __future__ import annotations

import pytest

from attlog.calibration.timing import mag_delay
from attlog.estimation.config import EkfConfig
from attlog.errors import ConfigError
from attlog.geometry.quaternion import quat_slerp
from attlog.metrics import attitude_errors_deg, rmse
from attlog.pipeline import estimate
from attlog.simulation import DEFAULT_DECLINATION_DEG, simulate
from attlog.types import ImuLog, MagSamples


@pytest.fixture(scope="module")
def flight(paper_flight_300s):
    return paper_flight_300s


def _late(log: ImuLog, delay: float) -> ImuLog:
    """The same log with magnetometer readings stamped `delay` late."""
    from dataclasses import replace

    return replace(log, mag=MagSamples(log.mag.t + delay, log.mag.m_b))


@pytest.mark.parametrize("delay", [0.02, -0.03])
def test_delay_is_found_to_the_millisecond(flight, delay):
    log = _late(flight.log, delay)
    d = mag_delay(log.imu, log.mag)
    assert d.trusted, d.reason
    # a 20 Hz magnetometer (50 ms between samples), found to the 1 ms grid step, every quarter too
    assert abs(d.delay_s - delay) <= 0.0011 and max(abs(q - delay) for q in d.quarters_s) <= 0.0011


def test_no_delay_is_not_corrected(flight):
    """The mean rate over the same interval as the field's difference: no bias from the finite
    difference (a rate at one instant against it gave −1 to −2 ms here)."""
    d = mag_delay(flight.log.imu, flight.log.mag)
    assert d.delay_s == 0.0 and abs(d.estimate_s) <= 0.0005


def test_compiled_cost_equals_the_formula():
    """residual_sums against Σ‖dm + ω̄(d) × m‖² written with numpy (np.interp of the gyro angle)."""
    import numpy as np

    from attlog.calibration._timing_kernel import residual_sums

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.015, 3000))
    theta = np.cumsum(rng.normal(size=(3000, 3)) * 0.01, axis=0)
    a = np.sort(rng.uniform(t[0] - 0.2, t[-1], 400))
    b = a + rng.uniform(0.01, 0.1, 400)
    b.sort()
    a = np.minimum(a, b - 0.005)
    dm, m = rng.normal(size=(400, 3)), rng.normal(size=(400, 3)) * 20
    grid = np.arange(-0.1, 0.1001, 0.005)
    out = np.empty(grid.shape[0])
    residual_sums(t, theta, a, b, dm, m, grid, out)
    for g, d in enumerate(grid):
        th = lambda x: np.column_stack([np.interp(x - d, t, theta[:, i]) for i in range(3)])  # noqa: E731
        w = (th(b) - th(a)) / (b - a)[:, None]
        r = dm + np.cross(w, m)
        assert out[g] == pytest.approx(float(np.sum(r * r)), rel=1e-10)


def test_a_still_log_cannot_tell_and_gets_zero():
    f = simulate("static", duration=30.0, seed=0)
    d = mag_delay(f.log.imu, f.log.mag)
    assert not d.trusted and d.delay_s == 0.0 and "rotation" in d.reason


@pytest.mark.parametrize("noise", [{"tilt_noise_deg_rthz": 1.0, "heading_noise_deg_rthz": 4.0},
                                   {"tilt_noise_deg_rthz": 0.05, "heading_noise_deg_rthz": 0.2}])
def test_correcting_the_delay_brings_the_heading_back(flight, noise):
    """With the delay found and removed, the heading is as good as from the on-time log (the
    sub-sample rest is carried by the gyro); left in, it costs ≥ 20 % (a moderate R, which leans
    on the gyro) and several times (R near the simulator's sensor noise)."""
    log = _late(flight.log, 0.04)
    cfg = EkfConfig(declination_deg=DEFAULT_DECLINATION_DEG, **noise)
    truth = flight.truth

    def heading_rmse(lg: ImuLog, config: EkfConfig) -> float:
        r = estimate(lg, config).ekf.result
        return rmse(attitude_errors_deg(r.q_nb, quat_slerp(r.t, truth.t, truth.q_nb))[1])

    est = estimate(log, cfg).ekf
    assert abs(est.mag_delay.delay_s - 0.04) <= 0.003
    on_time = heading_rmse(flight.log, cfg)
    assert heading_rmse(log, cfg) < 1.05 * on_time
    assert heading_rmse(log, cfg.updated(mag_delay_s=0.0)) > 1.2 * on_time


def test_a_set_delay_is_used_as_given(flight):
    run = estimate(flight.log, EkfConfig(mag_delay_s=0.005)).ekf
    assert run.mag_delay.delay_s == 0.005 and run.mag_delay.trusted
    with pytest.raises(ConfigError, match="mag_delay_s"):
        EkfConfig(mag_delay_s=2.0)
