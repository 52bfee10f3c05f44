"""Sensor noise from a long still log: overlapping Allan deviation of every gyro and
accelerometer axis, the noise terms read from it, and their conversion to the EKF's Q.

Allan deviation (IEEE Std 952-1997, annex C; overlapping estimator). With y_k the rate (or
specific force) samples at the interval τ₀ and θ_k = τ₀·Σ_{j<k} y_j their running integral,

    σ²(τ) = Σ_k (θ_{k+2m} − 2 θ_{k+m} + θ_k)² / (2 τ² (N − 2m)),   τ = m τ₀,

evaluated for about 10 cluster sizes m per decade (vectorised: one pass over the array per
m). The samples are taken as evenly spaced at the log's mean interval (host-side jitter of
timestamps is ignored; a gap longer than `MAX_GAP_FACTOR` mean intervals splits the log and
the longest gap-free part is used).

Noise terms, from a weighted fit of the standard model to σ²(τ) (non-negative least
squares over the subsets of terms, weights from the number of independent clusters):

    σ²(τ) = N²/τ + (2 ln 2/π) B² + K² τ/3

* N: white noise density — angle random walk (gyro, °/s/√Hz = °/√s; ×60 gives °/√h) or
  velocity random walk (accelerometer, m/s²/√Hz = m/s/√s). Also read directly from the
  −½-slope line at τ = 1 s (`white_at_1s`).
* B: bias instability, also read the conventional way: min σ(τ) / 0.664 (`bias_instability`).
* K: rate random walk (gyro, (°/s)/√s) / acceleration random walk (m/s²/√s).

Continuous → discrete (the EKF's step Δt, docs/calibration.md): gyro white noise of density
N gives a per-sample rate σ = N/√Δt and angle variance N²Δt per step — what EkfConfig's
`gyro_noise_dps_rthz` means — and a bias random walk K gives variance K²Δt per step —
`bias_rw_dps_rts`. Both are written unchanged into the calibration file's [filter] table.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..errors import CalibrationError

__all__ = ["AllanCurve", "MAX_GAP_FACTOR", "NoiseTerms", "SensorNoise", "allan_deviation", "analyse_noise",
           "fit_noise_terms", "longest_regular_run"]

#: A step longer than this many mean intervals is a gap.
MAX_GAP_FACTOR = 20.0
_BI_FACTOR = np.sqrt(2.0 * np.log(2.0) / np.pi)  # 0.664: σ floor of flicker noise of density B


@dataclass(frozen=True)
class AllanCurve:
    """tau (k,) s, adev (k, d) Allan deviation per axis (unit of the data), clusters (k,)
    number of terms in each estimate."""

    tau: np.ndarray
    adev: np.ndarray
    clusters: np.ndarray


def allan_deviation(y: np.ndarray, tau0: float, *, per_decade: int = 10, min_clusters: int = 9) -> AllanCurve:
    """Overlapping Allan deviation of the columns of y (n, d) (or (n,)) sampled at tau0 s.

    Cluster sizes m are log-spaced (`per_decade` per decade, distinct integers) from 1 up to
    the largest m with at least `min_clusters` independent clusters (N ≥ m·(min_clusters+1)).
    Non-finite samples are not allowed (pass a clean stretch)."""
    y = np.asarray(y, dtype=float)
    one = y.ndim == 1
    if one:
        y = y[:, None]
    n = y.shape[0]
    if not tau0 > 0:
        raise ValueError(f"tau0 must be > 0, got {tau0!r}")
    if n < 3 * (min_clusters + 1) or not np.all(np.isfinite(y)):
        raise ValueError("allan_deviation needs finite samples, at least 3·(min_clusters + 1) of them")
    theta = np.concatenate([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0) * tau0])
    m_max = n // (min_clusters + 1)
    ms = np.unique(np.round(np.logspace(0, np.log10(m_max), int(per_decade * np.log10(m_max)) + 1)).astype(int))
    ms = ms[(ms >= 1) & (ms <= m_max)]
    adev = np.empty((ms.shape[0], y.shape[1]))
    for i, m in enumerate(ms):
        d = theta[2 * m :] - 2.0 * theta[m:-m] + theta[: -2 * m]
        adev[i] = np.sqrt(np.mean(d * d, axis=0) / (2.0 * (m * tau0) ** 2))
    return AllanCurve(ms * tau0, adev[:, 0:1] if one else adev, (n + 1 - 2 * ms).astype(float))


@dataclass(frozen=True)
class NoiseTerms:
    """Noise terms of one axis, in the data's unit u (rad/s or m/s²): white density
    (u/√Hz), bias instability (u), random walk (u/√s), and readings of the curve."""

    white: float
    bias_instability: float
    random_walk: float
    white_at_1s: float
    bias_instability_fit: float
    tau_min: float


def fit_noise_terms(curve: AllanCurve, axis: int = 0) -> NoiseTerms:
    """N, B, K of one axis (module docstring) from an Allan curve."""
    tau = curve.tau
    s2 = curve.adev[:, axis] ** 2
    # Relative σ of an Allan variance estimate ≈ 1/√(independent clusters) — weight each point by
    # (clusters_independent) / σ²(τ)² so the fit is in relative terms.
    m = np.maximum(np.round(tau / tau[0]), 1.0)
    indep = np.maximum(curve.clusters / m, 1.0)
    w = indep / np.maximum(s2, 1e-300) ** 2
    basis = np.column_stack([1.0 / tau, np.full_like(tau, 2.0 * np.log(2.0) / np.pi), tau / 3.0])
    best, best_cost = np.zeros(3), np.inf
    for k in range(1, 4):
        for sub in itertools.combinations(range(3), k):
            a = basis[:, sub] * np.sqrt(w)[:, None]
            coef, *_ = np.linalg.lstsq(a, s2 * np.sqrt(w), rcond=None)
            if np.any(coef < 0):
                continue
            full = np.zeros(3)
            full[list(sub)] = coef
            cost = float(np.sum(w * (basis @ full - s2) ** 2))
            if cost < best_cost:
                best, best_cost = full, cost
    n_fit, b_fit, k_fit = np.sqrt(best)
    adev = curve.adev[:, axis]
    i_min = int(np.argmin(adev))
    # −½ slope line at τ = 1 s: σ(τ)·√τ where the local slope is closest to −½ (small τ first).
    slope = np.gradient(np.log(adev), np.log(tau))
    white_region = np.abs(slope + 0.5) < 0.1
    if np.any(white_region):
        j = np.flatnonzero(white_region)
        white_line = float(np.median(adev[j] * np.sqrt(tau[j])))
    else:
        white_line = float(adev[0] * np.sqrt(tau[0]))
    return NoiseTerms(float(n_fit), float(adev[i_min] / _BI_FACTOR), float(k_fit), white_line, float(b_fit),
                      float(tau[i_min]))


@dataclass(frozen=True)
class SensorNoise:
    """Allan analysis of one sensor (gyro: rad/s, accel: m/s²): curve and terms per axis,
    the stretch analysed (source, t_start, t_end, rate Hz)."""

    sensor: str
    curve: AllanCurve
    terms: tuple[NoiseTerms, NoiseTerms, NoiseTerms]
    source: str
    t_start: float
    t_end: float
    rate_hz: float

    @property
    def white(self) -> np.ndarray:
        return np.array([t.white for t in self.terms])

    @property
    def bias_instability(self) -> np.ndarray:
        return np.array([t.bias_instability for t in self.terms])

    @property
    def random_walk(self) -> np.ndarray:
        return np.array([t.random_walk for t in self.terms])

    def to_json_dict(self) -> dict:
        if self.sensor == "gyro":
            f = np.degrees
            out = {"arw_dps_rthz": f(self.white).tolist(), "arw_deg_rth": (60.0 * f(self.white)).tolist(),
                   "arw_line_dps_rthz": [float(f(t.white_at_1s)) for t in self.terms],
                   "bias_instability_dps": f(self.bias_instability).tolist(),
                   "bias_instability_deg_h": (3600.0 * f(self.bias_instability)).tolist(),
                   "rrw_dps_rts": f(self.random_walk).tolist()}
        else:
            out = {"vrw_mps2_rthz": self.white.tolist(), "vrw_mps_rth": (60.0 * self.white).tolist(),
                   "vrw_line_mps2_rthz": [t.white_at_1s for t in self.terms],
                   "bias_instability_mps2": self.bias_instability.tolist(),
                   "random_walk_mps2_rts": self.random_walk.tolist()}
        return out | {"tau_min_s": [t.tau_min for t in self.terms], "source": self.source,
                      "t_start_s": self.t_start, "t_end_s": self.t_end, "rate_hz": self.rate_hz}


def longest_regular_run(t: np.ndarray, lo: int = 0, hi: int | None = None) -> tuple[int, int]:
    """[start, stop) of the longest part of t[lo:hi] without a gap (step > MAX_GAP_FACTOR × mean)."""
    hi = t.shape[0] if hi is None else hi
    dt = np.diff(t[lo:hi])
    if dt.size == 0:
        return lo, hi
    gap = np.flatnonzero(dt > MAX_GAP_FACTOR * dt.mean())
    bounds = np.r_[0, gap + 1, hi - lo]
    k = int(np.argmax(np.diff(bounds)))
    return lo + int(bounds[k]), lo + int(bounds[k + 1])


def analyse_noise(t: np.ndarray, y: np.ndarray, sensor: str, *, source: str = "") -> SensorNoise:
    """Allan curve and terms of a still stretch (t (n,), y (n, 3)); sensor "gyro" or "accel".
    Rows with non-finite values are dropped; the longest gap-free run is used."""
    good = np.all(np.isfinite(y), axis=1)
    t, y = t[good], y[good]
    a, b = longest_regular_run(t)
    t, y = t[a:b], y[a:b]
    if t.shape[0] < 100:
        raise CalibrationError("the noise analysis needs a still stretch of at least 100 samples")
    tau0 = float((t[-1] - t[0]) / (t.shape[0] - 1))
    curve = allan_deviation(y - y.mean(axis=0), tau0)
    terms = tuple(fit_noise_terms(curve, i) for i in range(3))
    return SensorNoise(sensor, curve, terms, source, float(t[0]), float(t[-1]), 1.0 / tau0)  # type: ignore[arg-type]
