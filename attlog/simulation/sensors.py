"""Sensor error models of the paper's board (PAPER.md, "Hardware"), vectorised and seeded.

Every function takes whole arrays (one row per sample) and, where it adds noise, a
`numpy.random.Generator`; nothing here keeps state.

Noise convention. A white-noise *density* N (unit/√Hz) becomes a per-sample standard
deviation σ = N·√rate. This is the Allan-deviation convention (σ_A(τ) = N/√τ, so an Allan
plot of the simulated signal reads N back at τ = 1 s); it is not the one-sided-PSD
convention σ = N·√(rate/2).

Datasheet values used by default (`PAPER_SENSORS`):

* gyro x, y: InvenSense IDG300, 0.014 °/s/√Hz; gyro z: Analog Devices ADXRS150, 0.05 °/s/√Hz;
* gyro error model (paper eq. 4), per axis: ω̃ = s·ω + b + η, with b a constant drawn per
  seed (0.5–1.5 °/s, random sign) plus a random walk of 0.002 °/s/√s, and s = 1 ± 2–4 %
  (random sign) plus a random walk of 1e-5 /√s;
* accelerometer: Freescale MMA7260QT, 350 µg/√Hz white noise, no bias (the paper calibrates
  the accelerometers beforehand);
* magnetometer: PNI MicroMag3, 0.08 µT per-axis white noise per sample, no hard/soft iron
  (calibrated beforehand as well).

Optional uncalibrated-sensor errors (used by the `six-position` and `mag-sweep` scenarios to
give `attlog calibrate` known truth; all off by default): accelerometer
raw = T·f_b + b + η (`accel_matrix` T: scale and misalignment, `accel_bias_ms2` b) and
magnetometer raw = S·m_b + h + η (`mag_soft_iron` S: symmetric soft iron, `mag_hard_iron_ut` h).
The calibration that undoes them is si = T⁻¹ (raw − b), resp. S⁻¹ (raw − h)
(`attlog.calibration.models.LinearSensorModel`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from attlog.calibration.models import rows_times
from attlog.conventions import STANDARD_GRAVITY
from attlog.geometry.quaternion import quat_to_dcm


@dataclass(frozen=True)
class SensorSpec:
    """Error parameters of the simulated sensors. Units are in the field names.

    `gyro_bias0_dps` / `gyro_scale0`, when given, fix the constant part of the gyro bias /
    scale factor instead of drawing it from the seed (useful for "wrong-bias" scenarios).
    """

    gyro_noise_density_dps: tuple[float, float, float] = (0.014, 0.014, 0.05)  # °/s/√Hz
    gyro_bias_range_dps: tuple[float, float] = (0.5, 1.5)  # |b0| ~ U(lo, hi), random sign
    gyro_scale_error_range: tuple[float, float] = (0.02, 0.04)  # |s0 − 1| ~ U(lo, hi), random sign
    gyro_bias_rw_dps_rts: float = 0.002  # °/s/√s
    gyro_scale_rw_per_rts: float = 1e-5  # 1/√s
    gyro_bias0_dps: tuple[float, float, float] | None = None
    gyro_scale0: tuple[float, float, float] | None = None
    accel_noise_density_ug: float = 350.0  # µg/√Hz
    accel_bias_ms2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_matrix: tuple[tuple[float, float, float], ...] | None = None  # T of raw = T·f + b; None = I
    mag_noise_ut: float = 0.08  # σ per sample and axis, µT
    mag_hard_iron_ut: tuple[float, float, float] = (0.0, 0.0, 0.0)  # h of raw = S·m + h, µT
    mag_soft_iron: tuple[tuple[float, float, float], ...] | None = None  # S (symmetric); None = I


#: The paper's board (IDG300 + ADXRS150 gyros, MMA7260QT accelerometer, MicroMag3).
PAPER_SENSORS = SensorSpec()


def white_noise_sigma(density: np.ndarray | float, rate: float) -> np.ndarray:
    """Per-sample σ of white noise of density `density` (unit/√Hz) sampled at `rate` Hz: N·√rate."""
    return np.asarray(density, dtype=float) * np.sqrt(rate)


def draw_gyro_parameters(rng: np.random.Generator, spec: SensorSpec) -> tuple[np.ndarray, np.ndarray]:
    """Constant gyro bias b0 (3,) rad/s and scale factor s0 (3,) for one seed.

    Both are always drawn (so the random stream does not depend on `spec`), then replaced by
    `spec.gyro_bias0_dps` / `spec.gyro_scale0` when those are given.
    """
    sign_b = rng.choice([-1.0, 1.0], size=3)
    mag_b = rng.uniform(*spec.gyro_bias_range_dps, size=3)
    sign_s = rng.choice([-1.0, 1.0], size=3)
    mag_s = rng.uniform(*spec.gyro_scale_error_range, size=3)
    bias0 = np.radians(sign_b * mag_b)
    scale0 = 1.0 + sign_s * mag_s
    if spec.gyro_bias0_dps is not None:
        bias0 = np.radians(np.asarray(spec.gyro_bias0_dps, dtype=float))
    if spec.gyro_scale0 is not None:
        scale0 = np.asarray(spec.gyro_scale0, dtype=float).copy()
    return bias0, scale0


def random_walk(
    rng: np.random.Generator, x0: np.ndarray, sigma_per_rts: float, dt: float, n: int
) -> np.ndarray:
    """(n, d) random walk starting at x0 (d,): x[0] = x0, x[k] = x[k−1] + σ·√dt·N(0, 1)."""
    x0 = np.asarray(x0, dtype=float)
    return x0 + walk_rows(rng, sigma_per_rts, dt, n, np.zeros(x0.shape[0]), first=True)


def walk_rows(rng: np.random.Generator, sigma_per_rts: float, dt: float, n: int, running: np.ndarray, *,
              first: bool) -> np.ndarray:
    """The next n rows of a random walk's running sum (row 0 of the walk is 0 when `first`),
    continued from `running` (d,), which is updated in place: the same bits however the walk
    is cut into calls."""
    steps = rng.standard_normal((n, running.shape[0])) * (sigma_per_rts * np.sqrt(dt))
    if first:
        steps[0] = 0.0
    steps[0] += running
    out = np.cumsum(steps, axis=0)
    running[:] = out[-1]
    return out


def gyro_measure(
    omega_true_b: np.ndarray,
    bias_b: np.ndarray,
    scale_b: np.ndarray,
    sigma: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """Paper eq. 4 per axis: ω̃ = s·ω + b + η, η ~ N(0, σ²) (σ (3,) rad/s per sample)."""
    eta = rng.standard_normal(omega_true_b.shape) * np.asarray(sigma, dtype=float)
    return scale_b * omega_true_b + bias_b + eta


def specific_force(
    q_nb: np.ndarray, accel_b: np.ndarray, gravity: float = STANDARD_GRAVITY
) -> np.ndarray:
    """Error-free accelerometer output f_b = C_bn (a_n − g_n) = a_b − C_bn g_n, g_n = [0, 0, +g].

    A level board at rest reads [0, 0, −g]. `accel_b` is the inertial (non-gravitational)
    acceleration expressed in body axes.
    """
    c_nb = quat_to_dcm(q_nb)
    g_b = gravity * c_nb[..., 2, :]  # C_bn g_n = third row of C_nb times g
    return np.asarray(accel_b, dtype=float) - g_b


def mag_model(q_nb: np.ndarray, m_n: np.ndarray) -> np.ndarray:
    """Error-free magnetometer output m_b = C_bn m_n (field m_n in NED, any unit: one (3,) for
    every row, or one per row (n, 3))."""
    c_nb = quat_to_dcm(q_nb)
    m = np.asarray(m_n, dtype=float)
    return (c_nb[..., 0, :] * m[..., 0:1] + c_nb[..., 1, :] * m[..., 1:2]) + c_nb[..., 2, :] * m[..., 2:3]


def add_white_noise(
    x: np.ndarray, sigma: np.ndarray | float, rng: np.random.Generator, bias: np.ndarray | float = 0.0
) -> np.ndarray:
    """x + bias + N(0, σ²) per element (σ broadcast over the last axis)."""
    return x + bias + rng.standard_normal(x.shape) * np.asarray(sigma, dtype=float)


def distort(x: np.ndarray, matrix: np.ndarray | None) -> np.ndarray:
    """Rows of x (n, 3) mapped through a sensor's 3×3 error matrix (raw = matrix · x); None: x itself."""
    if matrix is None:
        return x
    return rows_times(x, np.asarray(matrix, dtype=float))
