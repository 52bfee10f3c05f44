"""Gyro calibration from logs: bias per axis from the still periods, with its uncertainty, and
scale factors from whole turns about one axis when the logs contain them.

Bias. Each still period gives the mean rate (the bias during that period) and its 1σ. The
σ is the larger of the white-noise value std/√n and the spread of ten block means /√10: the
second one does not assume the noise is white, so correlated noise and slow bias drift
(bias instability, rate random walk) widen the σ instead of being hidden. Periods are
combined by inverse-variance weighting; when they disagree by more than their σ (χ² per
degree of freedom > 1) the combined σ is scaled up by √(χ²/dof) and the spread is reported
(a bias that changed between power-ups or with temperature).

Scale. A *whole turn* is a motion between two still periods in which the bias-corrected
rate integrates (∫(ω̃ − b) dt) to a vector dominated by one axis (the other two below 10 %
of it), within 15 % of a non-zero whole number k of turns (360°), and after which the
accelerometer points where it did before (within 3°). The true angle is then k·360° and
the scale factor of that axis (paper eq. 4, ω̃ = s·ω + b) is s = measured / (k·360°), with
1σ from the white noise N√T and the bias σ·T over the turn's duration T. The bias removed
is the local one, the mean rate of the two still periods around the turn (the bias drifts). Axes without a
whole turn keep s = 1 and are left to the EKF's online calibration (`init_scale_sigma`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import CalibrationError
from .models import LinearSensorModel
from .still_periods import StillInfo

__all__ = ["GyroCalibration", "GyroTurn", "bias_with_sigma", "calibrate_gyro", "find_whole_turns"]

_AXES = "xyz"


@dataclass(frozen=True)
class GyroTurn:
    """One whole turn found in a log: axis 0/1/2, turns k (signed), measured angle (rad),
    scale estimate and its 1σ, times of the motion."""

    axis: int
    turns: int
    angle_rad: float
    scale: float
    scale_sigma: float
    t_start: float
    t_end: float
    source: str = ""

    def to_json_dict(self) -> dict:
        return {"axis": _AXES[self.axis], "turns": self.turns, "angle_deg": float(np.degrees(self.angle_rad)),
                "scale": self.scale, "scale_sigma": self.scale_sigma, "t_start_s": self.t_start,
                "t_end_s": self.t_end, "source": self.source}


@dataclass(frozen=True)
class GyroCalibration:
    """Gyro calibration result. bias / bias_sigma (3,) rad/s; scale (3,) (1 where not
    determined) and scale_sigma (3,) (NaN where not determined); scale_known (3,) bool;
    per-period biases; turns used; the model si = diag(1/s) (raw − b)."""

    bias: np.ndarray
    bias_sigma: np.ndarray
    scale: np.ndarray
    scale_sigma: np.ndarray
    scale_known: np.ndarray
    period_bias: np.ndarray  # (p, 3) rad/s
    period_sigma: np.ndarray  # (p, 3) rad/s
    period_times: list[tuple[str, float, float]]  # (source, t_start, t_end)
    turns: list[GyroTurn] = field(default_factory=list)
    chi2_dof: float = float("nan")
    still_s: float = 0.0
    samples: int = 0

    @property
    def model(self) -> LinearSensorModel:
        return LinearSensorModel(self.bias, np.diag(1.0 / self.scale), "rad/s")

    @property
    def scale_note(self) -> str:
        if np.all(self.scale_known):
            return "from whole turns about each axis"
        missing = ", ".join(_AXES[i] for i in range(3) if not self.scale_known[i])
        if not np.any(self.scale_known):
            return ("not determined (no whole turns about an axis in the logs): scale factors stay 1 and are "
                    "left to the EKF's online calibration")
        return f"from whole turns; axes {missing} not determined (no whole turn): left to the EKF's online calibration"

    def to_json_dict(self) -> dict:
        return {
            "bias_dps": np.degrees(self.bias).tolist(),
            "bias_sigma_dps": np.degrees(self.bias_sigma).tolist(),
            "scale": self.scale.tolist(),
            "scale_sigma": [None if not np.isfinite(v) else float(v) for v in self.scale_sigma],
            "scale_known": [bool(v) for v in self.scale_known],
            "scale_note": self.scale_note,
            "still_s": self.still_s,
            "samples": self.samples,
            "chi2_per_dof": None if not np.isfinite(self.chi2_dof) else self.chi2_dof,
            "periods": [
                {"source": s, "t_start_s": a, "t_end_s": b, "bias_dps": np.degrees(pb).tolist(),
                 "bias_sigma_dps": np.degrees(ps).tolist()}
                for (s, a, b), pb, ps in zip(self.period_times, self.period_bias, self.period_sigma)
            ],
            "turns": [tr.to_json_dict() for tr in self.turns],
        }


def bias_with_sigma(omega: np.ndarray, blocks: int = 10) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean of the finite rows of omega (n, 3), its 1σ (max of white std/√n and the block-mean
    spread), and the number of rows used."""
    good = omega[np.all(np.isfinite(omega), axis=1)]
    n = good.shape[0]
    if n < 2:
        return np.full(3, np.nan), np.full(3, np.inf), n
    mean = good.mean(axis=0)
    sigma = good.std(axis=0, ddof=1) / np.sqrt(n)
    if n >= 20 * blocks:
        m = n // blocks
        bm = good[: m * blocks].reshape(blocks, m, 3).mean(axis=1)
        sigma = np.maximum(sigma, bm.std(axis=0, ddof=1) / np.sqrt(blocks))
    return mean, sigma, n


def _rotation_between(a: np.ndarray, b: np.ndarray) -> float:
    ua, ub = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(ua, ub)), ua @ ub)))


def find_whole_turns(
    t: np.ndarray,
    omega_b: np.ndarray,
    still: list[StillInfo],
    bias: np.ndarray,
    bias_sigma: np.ndarray,
    *,
    source: str = "",
    tol_turn: float = 0.15,
    off_axis: float = 0.10,
    accel_return_deg: float = 3.0,
) -> list[GyroTurn]:
    """Whole turns about one axis between consecutive still periods (module docstring)."""
    out: list[GyroTurn] = []
    for before, after in zip(still[:-1], still[1:]):
        i0, i1 = before.period.stop - 1, after.period.start
        if i1 - i0 < 2:
            continue
        if _rotation_between(before.accel_mean, after.accel_mean) > accel_return_deg:
            continue
        # The bias at the time of the turn: the mean of the two still periods around it (the
        # bias drifts; the combined bias of all periods can be off by more than its σ here).
        b_loc, s_loc, _ = bias_with_sigma(np.concatenate([omega_b[before.period.start : before.period.stop],
                                                          omega_b[after.period.start : after.period.stop]]))
        if not np.all(np.isfinite(b_loc)):
            b_loc, s_loc = bias, bias_sigma
        seg_t = t[i0 : i1 + 1]
        w = omega_b[i0 + 1 : i1 + 1] - b_loc
        if not np.all(np.isfinite(w)):
            continue
        dt = np.diff(seg_t)
        angle = (w * dt[:, None]).sum(axis=0)  # the step ending at t_k uses ω_k
        axis = int(np.argmax(np.abs(angle)))
        main = angle[axis]
        others = np.delete(np.abs(angle), axis)
        k = int(np.round(main / (2 * np.pi)))
        if k == 0 or np.any(others > off_axis * abs(main)) or abs(main / (2 * np.pi * k) - 1.0) > tol_turn:
            continue
        duration = float(seg_t[-1] - seg_t[0])
        # Noise of the integral: white noise (per-sample σ of the still period times √(Σdt²))
        # and the bias uncertainty times the duration.
        white = float(np.sqrt(np.sum(dt**2)) * 0.5 * (before.gyro_std[axis] + after.gyro_std[axis]))
        sig_angle = float(np.hypot(white, s_loc[axis] * duration))
        true = 2 * np.pi * k
        out.append(GyroTurn(axis, k, float(main), float(main / true), sig_angle / abs(true),
                            float(seg_t[0]), float(seg_t[-1]), source))
    return out


def calibrate_gyro(
    streams: list[tuple[str, np.ndarray, np.ndarray, list[StillInfo]]],
) -> GyroCalibration:
    """Gyro bias (and scale where whole turns exist) from (source, t, omega_b, still periods)
    of one or more logs. Raises ValueError when there is no still period at all."""
    pb, ps, times, ns = [], [], [], []
    for source, _t, omega, still in streams:
        for s in still:
            m, sg, n = bias_with_sigma(omega[s.period.start : s.period.stop])
            if n < 2:
                continue
            pb.append(m)
            ps.append(sg)
            times.append((source, s.t_start, s.t_end))
            ns.append(n)
    if not pb:
        raise CalibrationError("no still period")
    period_bias = np.array(pb)
    period_sigma = np.array(ps)
    w = 1.0 / period_sigma**2
    bias = (w * period_bias).sum(axis=0) / w.sum(axis=0)
    sigma = 1.0 / np.sqrt(w.sum(axis=0))
    chi2_dof = float("nan")
    if period_bias.shape[0] > 1:
        chi2 = (w * (period_bias - bias) ** 2).sum(axis=0)
        dof = period_bias.shape[0] - 1
        chi2_dof = float(np.max(chi2) / dof)
        sigma = sigma * np.sqrt(np.maximum(1.0, chi2 / dof))
    turns: list[GyroTurn] = []
    for source, t, omega, still in streams:
        turns += find_whole_turns(t, omega, still, bias, sigma, source=source)
    scale = np.ones(3)
    scale_sigma = np.full(3, np.nan)
    known = np.zeros(3, dtype=bool)
    for axis in range(3):
        mine = [tr for tr in turns if tr.axis == axis]
        if mine:
            ws = np.array([1.0 / tr.scale_sigma**2 for tr in mine])
            scale[axis] = float(np.sum(ws * np.array([tr.scale for tr in mine])) / ws.sum())
            scale_sigma[axis] = float(1.0 / np.sqrt(ws.sum()))
            known[axis] = True
    still_s = float(sum(b - a for _, a, b in times))
    return GyroCalibration(bias, sigma, scale, scale_sigma, known, period_bias, period_sigma, times, turns,
                           chi2_dof, still_s, int(sum(ns)))
