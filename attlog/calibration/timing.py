"""The magnetometer's delay behind the gyro, from the log itself (no reference needed).

A field fixed in the world turns in the body as ṁ_b = −ω × m_b. A magnetometer whose reading
at time t is the field at t − d (its own filter, or a bus read later than the gyro's)
satisfies ṁ(t) = −ω(t − d) × m(t). So d is the lag that makes the gyro explain the
magnetometer's rotation best:

    d̂ = argmin_d Σ ‖ṁ(t_j) + ω(t_j − d) × m(t_j)‖²   over the magnetometer samples j,

ṁ by central differences over ±k samples (k chosen so that the difference spans ≥ 10 ms; a
wider difference averages the noise, the rotation within it stays small), ω interpolated
linearly (gyro samples at the middle of their intervals) to t_j − d, d on a 5 ms grid within
±max_delay_s refined to 1 ms. Only samples turning at ≥ 0.3 rad/s are used (the others carry
no timing information). A hard-iron offset h adds ω × h to the residual, which shifts its
level, not the minimum. The estimate is trusted only where the log says so: at least 500
turning samples, the minimum inside the range, the estimates of the four quarters of the
turning samples spread by at most 4 ms (standard deviation; the whole log's estimate has
about half that), and the estimate at least twice its σ away from zero; otherwise the delay
is 0 and the reason is reported. Measured on the BROAD recordings (285.7 Hz): 12–13 ms on
seven dev trials, 10 ms on the one with a magnet attached; simulated logs: 0 (a 20 ms late
simulated magnetometer: 19 ms).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import ImuSamples, MagSamples

#: Bounds of the search and the trust tests (module docstring).
MAX_DELAY_S = 0.1
STEP_S = 0.001
MIN_RATE = 0.3  # rad/s: samples turning slower than this carry no timing information
MIN_MOVING_SAMPLES = 500
MAX_QUARTER_STD_S = 0.004  # the estimate's own σ is about half of it
MAX_SAMPLES = 20_000  # moving samples used (evenly spread): the estimate needs no more


@dataclass(frozen=True)
class MagDelay:
    """The magnetometer delay behind the gyro (s; 0 unless trusted), the raw estimate, the
    estimates of the four quarters of the turning samples, and why it was not trusted ("" when
    it was)."""

    delay_s: float
    estimate_s: float
    quarters_s: tuple[float, ...]
    reason: str

    @property
    def trusted(self) -> bool:
        return not self.reason


def _rates(t_imu: np.ndarray, omega: np.ndarray, t: np.ndarray) -> np.ndarray:
    """ω (n, 3) interpolated linearly to times t (held beyond the ends): one search for the three axes."""
    i = np.clip(np.searchsorted(t_imu, t), 1, t_imu.shape[0] - 1)
    t0, t1 = t_imu[i - 1], t_imu[i]
    w = np.clip((t - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0, 1.0)[:, None]
    return omega[i - 1] * (1.0 - w) + omega[i] * w


def _best(t_imu: np.ndarray, omega: np.ndarray, t: np.ndarray, dm: np.ndarray, m: np.ndarray,
          grid: np.ndarray) -> int:
    """Index of the d in grid with the least mean ‖ṁ + ω(t − d) × m‖²."""
    cost = np.empty(grid.shape[0])
    for i, d in enumerate(grid):
        r = dm + np.cross(_rates(t_imu, omega, t - d), m)
        cost[i] = np.einsum("ij,ij->", r, r)
    return int(np.argmin(cost))


def _search(t_imu: np.ndarray, omega: np.ndarray, t: np.ndarray, dm: np.ndarray, m: np.ndarray,
            max_delay_s: float) -> tuple[float, bool]:
    """(d̂, inside): a 5 ms grid over ±max_delay_s on every 4th sample, then 1 ms around its
    minimum on all; inside is False when the coarse minimum is at an end of the range."""
    coarse = np.arange(-max_delay_s, max_delay_s + 1e-9, 5 * STEP_S)
    i = _best(t_imu, omega, t[::4], dm[::4], m[::4], coarse)
    fine = coarse[i] + np.arange(-5, 6) * STEP_S
    return float(fine[_best(t_imu, omega, t, dm, m, fine)]), 0 < i < coarse.shape[0] - 1


def mag_delay(imu: ImuSamples, mag: MagSamples, *, max_delay_s: float = MAX_DELAY_S) -> MagDelay:
    """The magnetometer's delay behind the gyro (module docstring): positive when its readings
    are late; subtract it from the magnetometer's time stamps."""
    ok_w = np.all(np.isfinite(imu.omega_b), axis=1)
    # gyro sample k is the mean rate over (t[k−1], t[k]] (docs/conventions.md): it belongs to
    # the middle of that interval
    t_mid = imu.t - 0.5 * np.diff(imu.t, prepend=2 * imu.t[0] - imu.t[1]) if len(imu) > 1 else imu.t
    t_imu, omega = t_mid[ok_w], imu.omega_b[ok_w]
    n = len(mag)
    if t_imu.shape[0] < 2 or n < 3:
        return MagDelay(0.0, float("nan"), (), "too few samples")
    dt = float(np.median(np.diff(mag.t)))
    k = max(1, int(np.ceil(0.005 / dt))) if dt > 0 else 1
    if n <= 2 * k:
        return MagDelay(0.0, float("nan"), (), "too few samples")
    m = mag.m_b
    dm = (m[2 * k:] - m[:-2 * k]) / (mag.t[2 * k:] - mag.t[:-2 * k])[:, None]
    t, mm = mag.t[k:-k], m[k:-k]
    use = (np.all(np.isfinite(dm), axis=1) & np.all(np.isfinite(mm), axis=1)
           & (np.linalg.norm(_rates(t_imu, omega, t), axis=1) >= MIN_RATE))
    idx = np.flatnonzero(use)
    if idx.size < MIN_MOVING_SAMPLES:
        return MagDelay(0.0, float("nan"), (), f"too little rotation ({idx.size} samples turning ≥ "
                                                f"{np.degrees(MIN_RATE):.0f} °/s)")
    idx = idx[np.linspace(0, idx.size - 1, min(idx.size, MAX_SAMPLES)).astype(int)]
    t, dm, mm = t[idx], dm[idx], mm[idx]
    est, inside = _search(t_imu, omega, t, dm, mm, max_delay_s)
    # each quarter on a 1 ms grid within ±8 ms of the whole log's estimate (beyond: disagreement)
    near = est + np.arange(-8, 9) * STEP_S
    parts = np.array_split(np.arange(t.shape[0]), 4)
    q = tuple(float(near[_best(t_imu, omega, t[p], dm[p], mm[p], near)]) for p in parts)
    if not inside:
        return MagDelay(0.0, est, q, f"minimum at the edge of ±{max_delay_s * 1000:.0f} ms")
    spread = float(np.std(q))
    if spread > MAX_QUARTER_STD_S:
        return MagDelay(0.0, est, q, "the quarters of the log disagree")
    if abs(est) < max(STEP_S, spread):  # within about 2σ of zero (σ ≈ spread/2)
        return MagDelay(0.0, est, q, f"{est * 1000:.0f} ms is not significant")
    return MagDelay(est, est, q, "")
