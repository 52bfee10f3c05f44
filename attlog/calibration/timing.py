"""The magnetometer's delay behind the gyro, from the log itself (no reference needed).

A field fixed in the world turns in the body as ṁ_b = −ω × m_b. A magnetometer whose reading
at time t is the field at t − d (its own filter, or a bus read later than the gyro's) turns,
between two readings j − k and j + k, by the rotation the gyro saw over the same interval
moved back by d. To first order in that rotation:

    (m_{j+k} − m_{j−k}) / Δt_j = −ω̄_j(d) × (m_{j+k} + m_{j−k}) / 2,

ω̄_j(d) the gyro's mean rate over (t_{j−k} − d, t_{j+k} − d]: the difference of its integral
Θ(t) = ∫ω, which is exact to interpolate linearly between gyro samples (each is the rate over
its interval, docs/conventions.md). Both sides are means over the same interval, so the
truncation error of a finite difference against a rate at one instant does not bias d. So

    d̂ = argmin_d Σ_j ‖(m_{j+k} − m_{j−k})/Δt_j + ω̄_j(d) × (m_{j+k} + m_{j−k})/2‖²,

k chosen so that the pair spans ≥ 10 ms (a wider pair averages the noise, the rotation within
it stays small), d on a 5 ms grid within ±max_delay_s refined to 1 ms. Only pairs turning at
≥ 0.3 rad/s are used (the others carry no timing information), none across a non-finite gyro
sample or a gap of the gyro. A hard-iron offset h adds ω̄ × h to the residual, which shifts its
level, not the minimum. The estimate is trusted only where the log says so: at least 500
turning pairs, the minimum inside the range, the estimates of the four quarters of the
turning pairs spread by at most 4 ms (standard deviation; the whole log's estimate has about
half that), and the estimate at least twice its σ away from zero; otherwise the delay is 0
and the reason is reported. Measured on the BROAD recordings (285.7 Hz): 12–13 ms on the dev
trials; simulated logs: 0 (an hour of the paper flight: 0, quarters 0, 0, 0, 0 ms), and a
simulated magnetometer 20 / −30 / 40 ms late: 20 / −30 / 40 ms.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import ImuSamples, MagSamples
from ._timing_kernel import residual_sums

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


#: A gyro step longer than this many median steps is a gap: no pair across it is used.
GAP_FACTOR = 10.0


class _GyroAngle:
    """Θ(t) = ∫ω dt of the gyro (ω_k constant over (t_{k−1}, t_k]), linear between samples."""

    def __init__(self, imu: ImuSamples) -> None:
        t = imu.t
        dt = np.diff(t, prepend=t[0])
        ok = np.all(np.isfinite(imu.omega_b), axis=1)
        bad = ~ok | (dt > GAP_FACTOR * float(np.median(dt[1:])))
        bad[0] = False
        self.t = t
        self.theta = np.cumsum(np.where(ok[:, None], imu.omega_b, 0.0) * dt[:, None], axis=0)
        self.bad = np.cumsum(bad)  # bad steps up to and including sample k

    def at(self, t: np.ndarray) -> np.ndarray:
        """Θ at times t (n,), shape (n, 3); held beyond the ends."""
        i = np.clip(np.searchsorted(self.t, t), 1, self.t.shape[0] - 1)
        t0, t1 = self.t[i - 1], self.t[i]
        w = np.clip((t - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0, 1.0)[:, None]
        return self.theta[i - 1] * (1.0 - w) + self.theta[i] * w

    def clean(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """True where (a, b] holds no bad gyro step and lies inside the gyro's time span."""
        ia, ib = np.searchsorted(self.t, a), np.searchsorted(self.t, b)
        inside = (a >= self.t[0]) & (b <= self.t[-1])
        return inside & (self.bad[np.minimum(ib, self.t.shape[0] - 1)] == self.bad[np.maximum(ia - 1, 0)])


def _costs(gyro: _GyroAngle, a: np.ndarray, b: np.ndarray, dm: np.ndarray, m: np.ndarray,
           grid: np.ndarray) -> np.ndarray:
    """Σ over the pairs of ‖dm + ω̄(d) × m‖² for each d in grid, ω̄(d) the mean rate over (a − d, b − d]."""
    out = np.empty(grid.shape[0])
    residual_sums(gyro.t, gyro.theta, np.ascontiguousarray(a), np.ascontiguousarray(b), np.ascontiguousarray(dm),
                  np.ascontiguousarray(m), grid, out)
    return out


def _search(gyro: _GyroAngle, a: np.ndarray, b: np.ndarray, dm: np.ndarray, m: np.ndarray,
            max_delay_s: float) -> tuple[float, bool]:
    """(d̂, inside): a 5 ms grid over ±max_delay_s on every 4th pair, then 1 ms around its
    minimum on all; inside is False when the coarse minimum is at an end of the range."""
    coarse = np.arange(-max_delay_s, max_delay_s + 1e-9, 5 * STEP_S)
    i = int(np.argmin(_costs(gyro, a[::4], b[::4], dm[::4], m[::4], coarse)))
    fine = coarse[i] + np.arange(-5, 6) * STEP_S
    return float(fine[int(np.argmin(_costs(gyro, a, b, dm, m, fine)))]), 0 < i < coarse.shape[0] - 1


def mag_delay(imu: ImuSamples, mag: MagSamples, *, max_delay_s: float = MAX_DELAY_S) -> MagDelay:
    """The magnetometer's delay behind the gyro (module docstring): positive when its readings
    are late; subtract it from the magnetometer's time stamps."""
    n = len(mag)
    if len(imu) < 2 or n < 3:
        return MagDelay(0.0, float("nan"), (), "too few samples")
    dt = float(np.median(np.diff(mag.t)))
    k = max(1, int(np.ceil(0.005 / dt))) if dt > 0 else 1
    if n <= 2 * k:
        return MagDelay(0.0, float("nan"), (), "too few samples")
    gyro = _GyroAngle(imu)
    m = mag.m_b
    a, b = mag.t[:-2 * k], mag.t[2 * k:]
    dm = (m[2 * k:] - m[:-2 * k]) / (b - a)[:, None]
    mm = 0.5 * (m[2 * k:] + m[:-2 * k])
    rate = np.linalg.norm(gyro.at(b) - gyro.at(a), axis=1) / (b - a)
    use = (np.all(np.isfinite(dm), axis=1) & np.all(np.isfinite(mm), axis=1) & gyro.clean(a, b)
           & (rate >= MIN_RATE))
    idx = np.flatnonzero(use)
    if idx.size < MIN_MOVING_SAMPLES:
        return MagDelay(0.0, float("nan"), (), f"too little rotation ({idx.size} samples turning ≥ "
                                                f"{np.degrees(MIN_RATE):.0f} °/s)")
    idx = idx[np.linspace(0, idx.size - 1, min(idx.size, MAX_SAMPLES)).astype(int)]
    a, b, dm, mm = a[idx], b[idx], dm[idx], mm[idx]
    est, inside = _search(gyro, a, b, dm, mm, max_delay_s)
    # each quarter on a 1 ms grid within ±8 ms of the whole log's estimate (beyond: disagreement)
    near = est + np.arange(-8, 9) * STEP_S
    parts = np.array_split(np.arange(a.shape[0]), 4)
    q = tuple(float(near[int(np.argmin(_costs(gyro, a[p], b[p], dm[p], mm[p], near)))]) for p in parts)
    if not inside:
        return MagDelay(0.0, est, q, f"minimum at the edge of ±{max_delay_s * 1000:.0f} ms")
    spread = float(np.std(q))
    if spread > MAX_QUARTER_STD_S:
        return MagDelay(0.0, est, q, "the quarters of the log disagree")
    if abs(est) < max(STEP_S, spread):  # within about 2σ of zero (σ ≈ spread/2)
        return MagDelay(0.0, est, q, f"{est * 1000:.0f} ms is not significant")
    return MagDelay(est, est, q, "")
