"""Noise auto-tuning from the log itself, without ground truth (docs/tuning.md).

The EKF's innovations ν (accel+mag measurement minus prediction) are, if the model's Q and R
are right, zero-mean Gaussian with covariance S = H P⁻ Hᵀ + R, independent between updates.
`tune` scales chosen noise settings by factors in [bounds] (log-space coordinate descent with
golden-section line searches, deterministic) to minimise the negative log-likelihood of the
innovation sequence,

    J = ½ Σ_k [ν_kᵀ S_k⁻¹ ν_k + log det S_k]   (+ censored terms for gate-rejected rows),

or, with objective="nis", to bring the mean NIS per degree of freedom to 1. Each evaluation
is one `run_ekf` over the whole log, by default with updates at most 2 Hz (max_update_hz): real
accel+mag errors are correlated over ≳ 0.5 s, and a white-noise likelihood at the full rate
drives R far too low (docs/tuning.md has the numbers). The settings are densities, so values
found at 2 Hz mean the same information per second at the log's own rate.

ν_kᵀS_k⁻¹ν_k is the kernel's NIS (`EkfRun.nis`); log det S_k is recovered from the stored updated covariance: for the applied rows H
(orthonormal, R = diag r) and Y = H P⁺ Hᵀ, S = (I − Y R⁻¹)⁻¹ R, so
log det S = Σ log r − log det(I − R^-½ Y R^-½).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..errors import NothingToTune
from ..types import (
    FLAG_GATED,
    FLAG_HEADING_REJECTED,
    FLAG_MAG_DISTURBED,
    FLAG_TILT_REJECTED,
    ImuSamples,
    MagSamples,
)
from . import _ekf_kernel as kern
from .config import EkfConfig
from .ekf import EkfRun, magnetometer_delay, run_ekf
from .measurement_models import MC_HEADING, MC_TILT, measurement_inputs, measurement_model

#: Settings `tune` can scale (each by one factor; the three gyro axes together).
TUNABLE = {
    "tilt_noise_deg_rthz": "R about the horizontal axes (accelerometer tilt), °/√Hz",
    "heading_noise_deg_rthz": "R about the vertical (magnetometer heading), °/√Hz",
    "gyro_noise_dps_rthz": "Q: gyro white noise (angle random walk), °/s/√Hz, one factor for x, y, z",
    "bias_rw_dps_rts": "Q: gyro bias random walk, (°/s)/√s",
    "scale_rw_rts": "Q: gyro scale-factor random walk, 1/√s",
}
DEFAULT_PARAMS = ("tilt_noise_deg_rthz", "heading_noise_deg_rthz", "gyro_noise_dps_rthz")
OBJECTIVES = ("likelihood", "nis")
#: A candidate whose innovation gates reject more than max(2×, +1 point) of the share of rows
#: the given config's gates reject is refused (it would explain the data away by gating it).
REJECTED_GROWTH = 2.0
REJECTED_SLACK = 0.01
#: Innovations are evaluated at most this often (s⁻¹) by default (docs/tuning.md, "Why 2 Hz").
DEFAULT_MAX_UPDATE_HZ = 2.0
#: Each factor's search range: two decades either way, since the defaults are sized for real
#: fields and a well-behaved sensor can be 50× better (docs/tuning.md, "Measured").
DEFAULT_BOUNDS = (0.01, 100.0)

#: χ²(dof) 95 % quantiles, dof = 1…4 (scipy.stats.chi2.ppf(0.95, dof)).
CHI2_95 = (3.841458820694124, 5.991464547107979, 7.814727903251178, 9.487729036781154)

_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0  # 0.618…


@dataclass(frozen=True)
class InnovationStats:
    """Per accel+mag update k (only samples where rows were applied): IMU index, number of
    rows applied (dof), the NIS ν_kᵀS_k⁻¹ν_k and log det S_k; plus the censored terms of rows
    the innovation gates rejected (their NIS taken at the gate, and log det S)."""

    index: np.ndarray  # (m,) int
    dof: np.ndarray  # (m,) int
    nis: np.ndarray  # (m,)
    logdet: np.ndarray  # (m,)
    rejected_rows: int
    censored_nis: float  # Σ over gate-rejected groups of the NIS at the gate
    censored_logdet: float  # Σ over gate-rejected groups of log det S

    @property
    def rows(self) -> int:
        return int(self.dof.sum())

    def nll(self) -> float:
        """½ Σ [NIS + log det S] over the applied updates and the censored rejected rows."""
        return 0.5 * float(np.sum(self.nis) + np.sum(self.logdet) + self.censored_nis + self.censored_logdet)

    def rejected_fraction(self) -> float:
        """Share of the attempted rows that the innovation gates rejected."""
        n = self.rows + self.rejected_rows
        return self.rejected_rows / n if n else 0.0

    def censored_nis_per_dof(self) -> float:
        """Mean NIS per dof with the rejected rows counted at their gate: what the "nis"
        objective brings to 1 (rejecting innovations cannot make a run look consistent)."""
        n = self.rows + self.rejected_rows
        return float((np.sum(self.nis) + self.censored_nis) / n) if n else float("nan")


@dataclass(frozen=True)
class Consistency:
    """Innovation consistency of one run: mean NIS per dof of the applied accel+mag rows (1 if
    R and Q match the data), the fraction of updates whose NIS lies below the χ²(dof) 95 %
    bound (0.95 if consistent), and the objective per row."""

    updates: int
    rows: int
    rejected_rows: int
    nis_per_dof: float
    within_95: float
    nll_per_row: float

    def to_dict(self) -> dict[str, Any]:
        return {"updates": self.updates, "rows": self.rows, "rejected_rows": self.rejected_rows,
                "nis_per_dof": self.nis_per_dof, "within_95": self.within_95,
                "nll_per_row": self.nll_per_row}

    @classmethod
    def of(cls, stats: InnovationStats) -> "Consistency":
        rows = stats.rows
        if rows == 0:
            return cls(0, 0, stats.rejected_rows, float("nan"), float("nan"), float("nan"))
        bound = np.asarray(CHI2_95)[stats.dof - 1]
        return cls(int(stats.dof.size), rows, stats.rejected_rows, float(stats.nis.sum() / rows),
                   float(np.mean(stats.nis < bound)), stats.nll() / (rows + stats.rejected_rows))


def _basis(q: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Vectorised `ekf_model.measurement_basis`: (m, 4, 4), rows [0, e_i] ⊗ q (i = 1..3) and q."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out = np.empty((q.shape[0], 4, 4))
    for i in range(3):
        a, b, c = E[i]
        out[:, i, 0] = -a * x - b * y - c * z
        out[:, i, 1] = a * w + b * z - c * y
        out[:, i, 2] = -a * z + b * w + c * x
        out[:, i, 3] = a * y - b * x + c * w
    out[:, 3] = q
    return out


def applied_rows(run: EkfRun, config: EkfConfig) -> np.ndarray:
    """(n, 4) bool: the accel+mag rows u₀…u₃ the kernel applied at each sample, from the
    measurement codes and the FLAG_* bits (the model's applied_rows: decoupled u₀, u₁ tilt, u₂
    heading; quaternion all four or none)."""
    fl = run.result.flags.astype(np.int64)
    model = measurement_model(config.measurement_model)
    code = measurement_inputs(run.result.t, run.measurements, model, max_update_hz=config.max_update_hz)[2]
    upd = np.isfinite(run.nis)
    tilt = ((code & MC_TILT) != 0) & ((fl & FLAG_GATED) == 0)
    head = (code & MC_HEADING) != 0
    t_rej = (fl & FLAG_TILT_REJECTED) != 0
    h_rej = (fl & FLAG_HEADING_REJECTED) != 0
    # the dip check in the kernel sets FLAG_MAG_DISTURBED and drops the heading row
    rows = model.applied_rows(tilt, head, t_rej, h_rej, (fl & FLAG_MAG_DISTURBED) != 0)
    rows &= upd[:, None]
    return rows


def innovation_statistics(run: EkfRun, config: EkfConfig) -> InnovationStats:
    """NIS and log det S of every accel+mag update of a run made with store_covariance=True."""
    if run.P_post is None or run.x_post is None:
        raise ValueError("innovation_statistics needs run_ekf(..., store_covariance=True)")
    p = run.params
    rv = np.array([p[kern.P_TILT] / 4.0, p[kern.P_TILT] / 4.0, p[kern.P_HEADING] / 4.0, p[kern.P_MEAS_NORM]])
    E = run.init.world_axes
    rows = applied_rows(run, config)
    idx = np.flatnonzero(rows.any(axis=1))
    dof = rows[idx].sum(axis=1)
    nis = run.nis[idx]
    logdet = np.zeros(idx.size)
    if idx.size:
        xq = run.x_post[idx, :4]
        B = _basis(xq / np.linalg.norm(xq, axis=1, keepdims=True), E)
        Y = B @ np.asarray(run.P_post[idx, :4, :4]) @ np.swapaxes(B, 1, 2)
        # the tilt rows' variance grows while moving: the kernel reports the one it used
        rvs = np.tile(rv, (idx.size, 1))
        rt = run.r_tilt[idx]
        rvs[:, 0:2] = np.where(np.isfinite(rt), rt, rv[0])[:, None]
        inv_sqrt_r = 1.0 / np.sqrt(rvs)
        W = Y * inv_sqrt_r[:, :, None] * inv_sqrt_r[:, None, :]
        use = rows[idx]
        both = use[:, :, None] & use[:, None, :]
        A = np.where(both, -W, 0.0) + np.eye(4)[None]
        sign, ld = np.linalg.slogdet(A)
        # det(I − W) ∈ (0, 1]; it can only leave that range by rounding when P⁻ ≫ R
        ld = np.where((sign > 0) & np.isfinite(ld), np.minimum(ld, 0.0), np.log(1e-12))
        ld = np.maximum(ld, np.log(1e-12))
        logdet = (use * np.log(rvs)).sum(axis=1) - ld
    # rows rejected by the innovation gates: censored at the gate (their ν is unknown, but
    # beyond the gate), with S from the covariance at that sample (no update along them)
    fl = run.result.flags.astype(np.int64)
    c_nis = c_logdet = 0.0
    rejected = 0
    for bit, r_rows, gate in ((FLAG_TILT_REJECTED, (0, 1), config.tilt_gate_deg),
                              (FLAG_HEADING_REJECTED, (2,), config.heading_gate_deg)):
        k = np.flatnonzero((fl & bit) != 0)
        if k.size == 0 or not math.isfinite(gate):
            continue
        xq = run.x_post[k, :4]
        B = _basis(xq / np.linalg.norm(xq, axis=1, keepdims=True), E)[:, list(r_rows)]
        M = np.einsum("kri,kij,krj->kr", B, np.asarray(run.P_post[k, :4, :4]), B)
        M = np.maximum(M, 0.0)
        S = M + rv[list(r_rows)][None, :]
        ang = math.radians(gate) + 3.0 * 2.0 * np.sqrt(M.sum(axis=1))
        c_nis += float(np.sum(ang**2 / 4.0 / S.mean(axis=1)))
        c_logdet += float(np.sum(np.log(S)))
        rejected += k.size * len(r_rows)
    return InnovationStats(idx, dof.astype(np.int64), nis, logdet, rejected, c_nis, c_logdet)


def evaluate(imu: ImuSamples, mag: MagSamples | None, config: EkfConfig) -> tuple[EkfRun, InnovationStats]:
    """One EKF run (with the covariances stored) and its innovation statistics."""
    run = run_ekf(imu, mag, config, store_covariance=True)
    return run, innovation_statistics(run, config)


def consistency(imu: ImuSamples, mag: MagSamples | None, config: EkfConfig) -> Consistency:
    """Innovation consistency (NIS per dof, fraction within the 95 % bound) of one run."""
    return Consistency.of(evaluate(imu, mag, config)[1])


def _scaled(config: EkfConfig, name: str, factor: float) -> Any:
    value = getattr(config, name)
    if isinstance(value, tuple):
        return tuple(float(v) * factor for v in value)
    return float(value) * factor


def apply_factors(config: EkfConfig, factors: dict[str, float]) -> EkfConfig:
    """config with each named setting multiplied by its factor."""
    return config.updated(**{k: _scaled(config, k, f) for k, f in factors.items()})


@dataclass(frozen=True)
class TuneResult:
    """What `tune` chose: the tuned config, the factor and value of each tuned setting, the
    innovation consistency before (the given config) and after, and the search history."""

    config: EkfConfig
    initial: EkfConfig
    params: tuple[str, ...]
    factors: dict[str, float]
    objective: str
    before: Consistency
    after: Consistency
    evaluations: int
    at_bound: tuple[str, ...]
    bounds: tuple[float, float] = DEFAULT_BOUNDS
    update_hz: float = float("nan")  # accel+mag update rate of the stream tuned on (at most max_update_hz)
    history: tuple[tuple[tuple[float, ...], float], ...] = field(repr=False, default=())

    @property
    def values(self) -> dict[str, Any]:
        return {k: getattr(self.config, k) for k in self.params}

    def to_dict(self) -> dict[str, Any]:
        def plain(v: Any) -> Any:
            return list(v) if isinstance(v, tuple) else v

        return {
            "objective": self.objective,
            "params": {k: {"initial": plain(getattr(self.initial, k)), "tuned": plain(getattr(self.config, k)),
                           "factor": self.factors[k], "at_bound": k in self.at_bound} for k in self.params},
            "before": self.before.to_dict(),
            "after": self.after.to_dict(),
            "update_hz": self.update_hz,
            "bounds": list(self.bounds),
            "evaluations": self.evaluations,
        }

    def summary(self) -> str:
        """A few human-readable lines (what `attlog run --tune` prints)."""
        lines = [f"noise tuning ({self.objective} of the innovations at {self.update_hz:.3g} Hz, "
                 f"{self.evaluations} EKF runs):"]
        for k in self.params:
            v0, v1 = getattr(self.initial, k), getattr(self.config, k)
            fmt = _fmt_tuple if isinstance(v0, tuple) else _fmt_float
            bound = "  (at the search bound)" if k in self.at_bound else ""
            lines.append(f"  {k} = {fmt(v1)}   (was {fmt(v0)}, ×{self.factors[k]:.3g}){bound}")
        b, a = self.before, self.after
        lines.append(f"  NIS per dof {b.nis_per_dof:.3g} → {a.nis_per_dof:.3g} (1 = consistent); "
                     f"within the 95 % χ² bound {100 * b.within_95:.1f} % → {100 * a.within_95:.1f} %")
        return "\n".join(lines)


def _fmt_tuple(v: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


def _fmt_float(v: float) -> str:
    return f"{v:.4g}"


def _line_search(f, x: np.ndarray, i: int, lo: float, hi: float, evals: int,
                 bound_lo: bool = False, bound_hi: bool = False) -> np.ndarray:
    """Golden-section search of coordinate i over [lo, hi] with `evals` evaluations (one more
    when the best lies next to an end that is a hard bound: bound_lo / bound_hi); returns the
    best point seen on the line, the current one included."""
    best_x, best_f = x.copy(), f(x)
    a, b = lo, hi

    def at(v: float) -> tuple[np.ndarray, float]:
        y = x.copy()
        y[i] = v
        return y, f(y)

    c = b - _INV_PHI * (b - a)
    d = a + _INV_PHI * (b - a)
    yc, fc = at(c)
    yd, fd = at(d)
    used = 2
    for y, fy in ((yc, fc), (yd, fd)):
        if fy < best_f:
            best_x, best_f = y, fy
    while used < evals:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - _INV_PHI * (b - a)
            yc, fc = at(c)
            y, fy = yc, fc
        else:
            a, c, fc = c, d, fd
            d = a + _INV_PHI * (b - a)
            yd, fd = at(d)
            y, fy = yd, fd
        used += 1
        if fy < best_f:
            best_x, best_f = y, fy
    # golden section never lands on the ends: when the bracket still touches a hard bound and
    # the best point lies in its half next to it, try the bound itself
    if bound_lo and a == lo and best_x[i] - a < b - best_x[i]:
        y, fy = at(a)
        if fy < best_f:
            best_x, best_f = y, fy
    elif bound_hi and b == hi and b - best_x[i] < best_x[i] - a:
        y, fy = at(b)
        if fy < best_f:
            best_x, best_f = y, fy
    return best_x


def tune(imu: ImuSamples, mag: MagSamples | None, config: EkfConfig | None = None, *,
         params: Sequence[str] = DEFAULT_PARAMS, max_evals: int = 30, bounds: tuple[float, float] = DEFAULT_BOUNDS,
         objective: str = "likelihood", max_update_hz: float | None = DEFAULT_MAX_UPDATE_HZ) -> TuneResult:
    """Choose noise settings from the log's own innovations (no ground truth; docs/tuning.md).

    params: settings of `TUNABLE` to scale, each by one factor within `bounds` × its value in
    `config`. objective: "likelihood" minimises the innovations' negative log-likelihood;
    "nis" minimises (ln NIS per dof)² plus 10⁻³ Σ (ln factor)² (the smallest change that makes
    the NIS consistent). max_evals: EKF runs in all (≥ 1 + 2 per setting), the first one with
    `config`. max_update_hz: the runs update at most this often (EkfConfig.max_update_hz, the
    lower of the two; None: the config's own); the returned config keeps the config's own rate.
    A candidate whose gates reject more than max(2×, +1 point) of the share of rows the given
    config rejects is refused. Deterministic: a fixed schedule of coordinate-wise
    golden-section searches in log-space, the first sweep over the whole bounds, later ones
    over narrower brackets. Raises ValueError when the log gives no accel+mag update.
    """
    config = config or EkfConfig()
    params = tuple(params)
    if not params:
        raise ValueError("tune needs at least one setting to tune")
    for name in params:
        if name not in TUNABLE:
            raise ValueError(f"cannot tune {name!r}; tunable: {', '.join(TUNABLE)}")
        v = getattr(config, name)
        if not all(float(u) > 0 for u in (v if isinstance(v, tuple) else (v,))):
            raise NothingToTune(f"{name} is 0 in the config: a factor cannot tune it")
    if len(set(params)) != len(params):
        raise ValueError("each setting may be tuned once")
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if not (0 < bounds[0] <= 1 <= bounds[1]) or bounds[0] == bounds[1]:
        raise ValueError(f"bounds must satisfy 0 < low <= 1 <= high, low < high, got {bounds!r}")
    p = len(params)
    if max_evals < 1 + 2 * p:
        raise ValueError(f"max_evals must be at least {1 + 2 * p} for {p} settings")
    lo, hi = math.log(bounds[0]), math.log(bounds[1])
    if max_update_hz is not None and not max_update_hz > 0:
        raise ValueError(f"max_update_hz must be > 0, got {max_update_hz!r}")
    # the evaluation runs update at most max_update_hz often and take the magnetometer delay
    # estimated once; the tuned config keeps the config's own rate and delay setting
    run_config = config.updated(mag_delay_s=magnetometer_delay(imu, mag, config).delay_s)
    if max_update_hz is not None:
        run_config = run_config.updated(max_update_hz=min(config.max_update_hz, max_update_hz))

    cache: dict[tuple[float, ...], tuple[float, InnovationStats]] = {}
    max_rejected = 1.0  # set from the first run
    order: list[tuple[tuple[float, ...], float]] = []
    rates: list[float] = []

    def stats_at(x: np.ndarray) -> tuple[float, InnovationStats]:
        key = tuple(round(float(v), 9) for v in x)
        if key not in cache:
            cfg = apply_factors(run_config, {k: math.exp(v) for k, v in zip(params, key)})
            run, st = evaluate(imu, mag, cfg)
            rates.append(run.update_rate_hz)
            if cache and st.rejected_fraction() > max_rejected:
                val = math.inf  # explains the data away by gating it: not a candidate
            elif objective == "likelihood":
                val = st.nll() if st.rows else math.inf
            else:
                m = st.censored_nis_per_dof()
                val = (math.log(m) ** 2 if m > 0 else math.inf) \
                    + 1e-3 * float(np.sum(np.asarray(key) ** 2))
            cache[key] = (val, st)
            order.append((key, val))
        return cache[key]

    def f(x: np.ndarray) -> float:
        key = tuple(round(float(v), 9) for v in x)
        if key not in cache and len(cache) >= max_evals:
            return math.inf  # budget spent: the point counts as not better
        return stats_at(x)[0]

    x = np.zeros(p)
    first = stats_at(x)[1]
    before = Consistency.of(first)
    if before.rows == 0:
        raise NothingToTune("noise tuning needs accel+mag updates, and this log gives none "
                            "(no magnetometer, or every sample gated or rejected)")
    # a candidate may not gate away much more of the data than the given config does
    max_rejected = max(REJECTED_GROWTH * first.rejected_fraction(), first.rejected_fraction() + REJECTED_SLACK)
    # sweep 1 over the whole bounds, then brackets of ±0.5, ±0.2, ±0.08 … (in ln factor) around
    # the best point, until max_evals runs are spent or a sweep finds nothing new
    n_first = min(7, max(2, (max_evals - 1) // p - 1))
    width = None
    while len(cache) < max_evals:
        seen = len(cache)
        for i in range(p):
            a, b = (lo, hi) if width is None else (max(lo, x[i] - width), min(hi, x[i] + width))
            x = _line_search(f, x, i, a, b, n_first if width is None else 3, a == lo, b == hi)
        if len(cache) == seen:
            break
        width = 0.5 if width is None else width * 0.4
    best_key = min(cache, key=lambda k: cache[k][0])
    edge = 1e-6
    at_bound = tuple(k for k, v in zip(params, best_key) if v <= lo + edge or v >= hi - edge)
    factors = {k: float(bounds[0]) if v <= lo + edge else float(bounds[1]) if v >= hi - edge else math.exp(v)
               for k, v in zip(params, best_key)}
    tuned = apply_factors(config, factors)
    update_hz = float(rates[0])
    after = Consistency.of(cache[best_key][1])
    return TuneResult(tuned, config, params, factors, objective, before, after, len(cache), at_bound,
                      (float(bounds[0]), float(bounds[1])), update_hz, tuple(order))
