"""Accelerometer calibration from still orientations: offset (bias) and a 3×3 matrix (scale,
misalignment), si = M (raw − offset), with the fit's residual in m/s².

At rest the calibrated specific force has norm g in every orientation. The still periods of
the logs (`still_periods.py`) are grouped into distinct orientations (mean directions more
than `SAME_ORIENTATION_DEG` apart); each gives one mean vector. Three fits:

* ``"ellipsoid"`` (≥ 9 orientations spanning all directions): M symmetric (scale and axis
  non-orthogonality) and offset from ‖M (f − o)‖ = g, with the ellipsoid core of `mag.py`.
  A rotation of M is not observable from norms: the remaining small rotation is part of the
  mounting rotation.
* ``"six-position"`` (the board on the faces of a box or fixture; each of the six axis
  directions ±x, ±y, ±z within `ALIGNED_DEG` of gravity in one orientation): the true force
  of each orientation is taken as ±g along that axis and M (a general 3×3, including the
  fixture's rotation) and the offset are solved by linear least squares (12 unknowns).
* ``"diagonal"`` (6–8 orientations with every axis up and down): scale per axis and offset,
  no misalignment (it would need ≥ 9 orientations).

``method="auto"`` takes the first that the orientations support, in the order ellipsoid,
six-position, diagonal. Fewer than 6 orientations, or orientations that do not point each
axis up and down (they "do not span"), raise `FitError` with a message naming what is missing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conventions import STANDARD_GRAVITY
from .mag import FitError, fit_ellipsoid
from .models import LinearSensorModel
from .still_periods import StillInfo

__all__ = ["ALIGNED_DEG", "AccelCalibration", "Orientation", "SAME_ORIENTATION_DEG", "calibrate_accel",
           "group_orientations"]

#: Still periods whose mean directions are closer than this are one orientation.
SAME_ORIENTATION_DEG = 10.0
#: An orientation counts as "axis ±i along gravity" for the six-position fit within this angle.
ALIGNED_DEG = 15.0
#: An axis is seen "up" (or "down") when some orientation has |component| ≥ this × ‖f‖ of that sign.
AXIS_SEEN = 0.5
_LABELS = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass(frozen=True)
class Orientation:
    """Mean raw specific force of one still orientation (3,), its 1σ (3,), samples, and the
    still periods (source, t_start, t_end) it was averaged from."""

    mean: np.ndarray
    sigma: np.ndarray
    samples: int
    periods: tuple[tuple[str, float, float], ...]

    @property
    def label(self) -> str:
        """The dominant axis that gravity's opposite points along ("+z": the specific force is
        along +z, i.e. the sensor's z axis points up), or "tilted"."""
        u = self.mean / np.linalg.norm(self.mean)
        i = int(np.argmax(np.abs(u)))
        if np.degrees(np.arccos(min(1.0, abs(u[i])))) > ALIGNED_DEG:
            return "tilted"
        return ("+" if u[i] > 0 else "-") + "xyz"[i]


@dataclass(frozen=True)
class AccelCalibration:
    """Accelerometer calibration result (m/s²). offset (3,), matrix (3, 3); offset_sigma (3,);
    method; gravity used; per-orientation raw means and residuals (‖f_cal‖ − g before and
    after, m/s²); residual_mps2 the rms after, residual_before_mps2 the rms of ‖f_raw‖ − g."""

    offset: np.ndarray
    matrix: np.ndarray
    offset_sigma: np.ndarray
    method: str
    gravity: float
    orientations: list[Orientation]
    residual_before: np.ndarray
    residual_after: np.ndarray
    notes: tuple[str, ...] = ()

    @property
    def residual_mps2(self) -> float:
        return float(np.sqrt(np.mean(self.residual_after**2)))

    @property
    def residual_before_mps2(self) -> float:
        return float(np.sqrt(np.mean(self.residual_before**2)))

    @property
    def model(self) -> LinearSensorModel:
        return LinearSensorModel(self.offset, self.matrix, "m/s2")

    def to_json_dict(self) -> dict:
        return {
            "offset_mps2": self.offset.tolist(),
            "offset_sigma_mps2": self.offset_sigma.tolist(),
            "matrix": self.matrix.tolist(),
            "method": self.method,
            "gravity_mps2": self.gravity,
            "residual_mps2": self.residual_mps2,
            "residual_before_mps2": self.residual_before_mps2,
            "notes": list(self.notes),
            "orientations": [
                {"label": o.label, "mean_mps2": o.mean.tolist(), "samples": o.samples,
                 "residual_before_mps2": float(rb), "residual_after_mps2": float(ra),
                 "periods": [{"source": s, "t_start_s": a, "t_end_s": b} for s, a, b in o.periods]}
                for o, rb, ra in zip(self.orientations, self.residual_before, self.residual_after)
            ],
        }


def group_orientations(still: list[tuple[str, StillInfo]], same_deg: float = SAME_ORIENTATION_DEG) -> list[Orientation]:
    """Merge still periods (source, info) whose mean specific-force directions are within
    `same_deg`, averaging by sample count."""
    groups: list[list[tuple[str, StillInfo]]] = []
    dirs: list[np.ndarray] = []
    cos_same = np.cos(np.radians(same_deg))
    for source, s in still:
        n = np.linalg.norm(s.accel_mean)
        if not n > 0:
            continue
        u = s.accel_mean / n
        for g, d in zip(groups, dirs):
            if u @ d >= cos_same:
                g.append((source, s))
                break
        else:
            groups.append([(source, s)])
            dirs.append(u)
    out = []
    for g in groups:
        n = np.array([s.n_good for _, s in g], dtype=float)
        means = np.array([s.accel_mean for _, s in g])
        mean = (n[:, None] * means).sum(axis=0) / n.sum()
        # σ of the mean: white-noise value, or the spread between periods if larger.
        var = np.array([s.accel_std**2 for _, s in g])
        sigma = np.sqrt((n[:, None] * var).sum(axis=0) / n.sum() / n.sum())
        if len(g) > 1:
            sigma = np.maximum(sigma, means.std(axis=0, ddof=1) / np.sqrt(len(g)))
        out.append(Orientation(mean, sigma, int(n.sum()), tuple((src, s.t_start, s.t_end) for src, s in g)))
    return out


def _axes_seen(dirs: np.ndarray) -> list[str]:
    """Labels of the six half-axes (+x … −z) some orientation points along (component ≥ AXIS_SEEN)."""
    seen = []
    for i in range(3):
        if np.any(dirs[:, i] >= AXIS_SEEN):
            seen.append(_LABELS[2 * i])
        if np.any(dirs[:, i] <= -AXIS_SEEN):
            seen.append(_LABELS[2 * i + 1])
    return seen


def _aligned_axes(dirs: np.ndarray) -> list[int] | None:
    """For each orientation the half-axis index (0 … 5) it is aligned with (within ALIGNED_DEG),
    when every orientation is aligned and all six half-axes occur; else None."""
    cos_al = np.cos(np.radians(ALIGNED_DEG))
    idx = []
    for u in dirs:
        i = int(np.argmax(np.abs(u)))
        if abs(u[i]) < cos_al:
            return None
        idx.append(2 * i + (0 if u[i] > 0 else 1))
    return idx if set(idx) == set(range(6)) else None


def _six_position(orients: list[Orientation], idx: list[int], g: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear least squares f_true = M f + c over all orientations; offset = −M⁻¹ c."""
    rows, rhs, wts = [], [], []
    for o, k in zip(orients, idx):
        axis, sign = k // 2, (1.0 if k % 2 == 0 else -1.0)
        target = np.zeros(3)
        target[axis] = sign * g
        rows.append(np.r_[o.mean, 1.0])
        rhs.append(target)
        wts.append(o.samples)
    a = np.array(rows)
    b = np.array(rhs)
    sw = np.sqrt(np.array(wts, dtype=float))[:, None]
    sol, *_ = np.linalg.lstsq(a * sw, b * sw, rcond=None)  # (4, 3): [Mᵀ; cᵀ]
    m = sol[:3].T
    c = sol[3]
    return -np.linalg.solve(m, c), m


def calibrate_accel(
    still: list[tuple[str, StillInfo]],
    *,
    gravity: float = STANDARD_GRAVITY,
    method: str = "auto",
) -> AccelCalibration:
    """Fit the accelerometer from still periods (source, info) of one or more logs (module
    docstring). Raises FitError naming what is missing when the orientations do not suffice."""
    if method not in ("auto", "ellipsoid", "six-position", "diagonal"):
        raise ValueError(f"unknown accelerometer fit {method!r} (auto, ellipsoid, six-position, diagonal)")
    orients = group_orientations(still)
    k = len(orients)
    if k == 0:
        raise FitError("the accelerometer calibration needs still periods with the board in at least 6 "
                       "orientations (each axis pointing up and down); found no still period")
    x = np.array([o.mean for o in orients])
    dirs = x / np.linalg.norm(x, axis=1)[:, None]
    seen = _axes_seen(dirs)
    missing = [lab for lab in _LABELS if lab not in seen]
    spread = np.linalg.eigvalsh(dirs.T @ dirs / k)
    found = f"found {k} distinct still orientation{'s' if k != 1 else ''}"
    if k < 6 or missing:
        what = f"; no orientation with {', '.join(missing)} pointing up" if missing else ""
        raise FitError("the accelerometer calibration needs the board still in at least 6 orientations that "
                       f"span all directions (each axis pointing up and down); {found}{what}")
    aligned = _aligned_axes(dirs)
    can_ellipsoid = k >= 9 and spread[0] > 0.05
    if method == "auto":
        method = "ellipsoid" if can_ellipsoid else ("six-position" if aligned is not None else "diagonal")
    notes: list[str] = []
    # Radial 1σ of each orientation's mean (along its direction), floored at 1e-6 m/s².
    sig = np.maximum(np.array([abs(o.sigma @ np.abs(d)) for o, d in zip(orients, dirs)]), 1e-6)
    if method == "ellipsoid":
        if not can_ellipsoid:
            raise FitError(f"the ellipsoid accelerometer fit needs at least 9 still orientations spread over all "
                           f"directions; {found}")
        fit = fit_ellipsoid(x, radius=gravity, point_sigma=sig)
        offset, matrix, off_sig = fit.offset, fit.matrix, fit.offset_sigma
        notes.append("symmetric matrix: scale and axis non-orthogonality; a small rotation remains part of the "
                     "mounting rotation")
    elif method == "six-position":
        if aligned is None:
            raise FitError("the six-position accelerometer fit needs each of +x, -x, +y, -y, +z, -z pointing up "
                           f"(within {ALIGNED_DEG:g}°) in one orientation and no other orientations; {found}")
        offset, matrix = _six_position(orients, aligned, gravity)
        # Each offset component is fixed mainly by the two orientations along its axis: σ/√2.
        off_sig = np.array([np.hypot(*[orients[j].sigma[i] for j in range(k) if aligned[j] // 2 == i][:2]) / 2
                            for i in range(3)])
        notes.append("general matrix from orientations assumed exactly along the axes (box faces): it includes "
                     "the fixture's rotation")
    else:
        fit = fit_ellipsoid(x, radius=gravity, diagonal=True, point_sigma=sig)
        offset, matrix, off_sig = fit.offset, fit.matrix, fit.offset_sigma
        notes.append(f"scale and offset per axis only: misalignment needs at least 9 orientations ({found})")
    before = np.linalg.norm(x, axis=1) - gravity
    after = np.linalg.norm((x - offset) @ matrix.T, axis=1) - gravity
    return AccelCalibration(offset, matrix, off_sig, method, float(gravity), orients, before, after, tuple(notes))
