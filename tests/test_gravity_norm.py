"""The gravity norm the gate and the tilt noise use: the accelerometer's own reading of g at
start-up (hand cases), so that an accelerometer reading a few % high is not taken to be
accelerating all the time."""
from __future__ import annotations

import numpy as np

from attlog.estimation.config import EkfConfig
from attlog.estimation.initialisation import initialise
from attlog.types import ImuSamples


def _log(f_b: np.ndarray, omega: np.ndarray, n: int = 3000, rate: float = 100.0) -> ImuSamples:
    t = np.arange(n) / rate
    return ImuSamples(t, np.tile(omega, (n, 1)), np.tile(f_b, (n, 1)))


def test_still_start_gives_the_mean_norm():
    imu = _log(np.array([0.0, 0.0, -10.2]), np.zeros(3))  # 4 % high, at rest
    init = initialise(imu, None, EkfConfig())
    assert init.still is not None
    assert abs(init.gravity_norm - 10.2) < 1e-9


def test_without_a_still_start_the_median_of_the_first_samples():
    rng = np.random.default_rng(0)
    imu = _log(np.array([0.0, 0.0, -10.1]), np.array([0.0, 0.0, 0.5]))  # turning: no still period
    f = imu.f_b.copy()
    f[:10] *= 3.0  # a few outliers at the very start do not move a median
    f[:, :2] += rng.normal(scale=1e-3, size=(f.shape[0], 2))
    init = initialise(ImuSamples(imu.t, imu.omega_b, f), None, EkfConfig())
    assert init.still is None
    assert abs(init.gravity_norm - 10.1) < 1e-3


def test_a_broken_accelerometer_keeps_the_configured_g():
    imu = _log(np.array([0.0, 0.0, -5.0]), np.zeros(3))  # half of g: not a calibration error
    assert initialise(imu, None, EkfConfig()).gravity_norm == EkfConfig().gravity_mps2
