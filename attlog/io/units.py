"""The units of a log's readings, told by the readings themselves: never guessed silently.

A reader states the units it assumes (SI: rad/s, m/s², µT). The log can contradict it:
at rest an accelerometer reads ‖f‖ ≈ g, 9.8 in m/s² but 1 in g; the Earth's field is
20–65 µT, 0.2–0.65 G, 200–650 mG, 20 000–65 000 nT; and the gyro must turn the gravity
and field directions seen in the body the way they do turn (v̇_b = −ω × v_b for a fixed world
vector v), which fixes its scale: 1 for rad/s, π/180 for deg/s. check_units converts a
reading whose unit the data tell apart, with one warning line naming what was assumed, and
refuses (LogFormatError naming the fix) an accelerometer that is in no unit it knows.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..errors import LogFormatError
from ..types import ImuLog, ImuSamples, MagSamples

STANDARD_GRAVITY = 9.80665
#: Median ‖f‖ bands (m/s² if read as m/s²) and the factor to m/s².
ACCEL_BANDS = (("m/s²", 5.0, 20.0, 1.0), ("g", 0.5, 2.0, STANDARD_GRAVITY))
#: Median ‖m‖ bands (as read) and the factor to µT; uncalibrated boards add up to ~2× hard iron.
FIELD_BANDS = (("µT", 10.0, 120.0, 1.0), ("G", 0.1, 1.2, 100.0), ("mG", 150.0, 1500.0, 0.1),
               ("nT", 1.0e4, 1.5e5, 1.0e-3))
#: Gyro scales the direction fit tells apart (rad/s per unit) and how close it must come (ratio).
GYRO_SCALES = (("rad/s", 1.0), ("deg/s", math.pi / 180.0))
GYRO_SCALE_TOL = 1.5
#: The fit speaks only when it knows k to this relative standard error (the two scales differ 57×).
MAX_FIT_REL_SE = 0.1
#: Steps of the direction fit: about this long, never shorter than one sample.
FIT_STEP_S = 0.02
#: Fewer finite samples than this: too few to tell anything.
MIN_SAMPLES = 50


def _median_norm(v: np.ndarray) -> float | None:
    """Median ‖v‖ over the finite rows (None when there are too few)."""
    ok = np.all(np.isfinite(v), axis=1)
    if np.count_nonzero(ok) < MIN_SAMPLES:
        return None
    return float(np.median(np.linalg.norm(v[ok], axis=1)))


def _band(value: float, bands: tuple) -> tuple[str, float] | None:
    """(unit, factor) of the band holding value, None outside them all."""
    for unit, lo, hi, factor in bands:
        if lo <= value <= hi:
            return unit, factor
    return None


def _directions_at(t: np.ndarray, v: np.ndarray, t_steps: np.ndarray) -> np.ndarray:
    """Unit vectors of v at the step times (nearest sample at or after), NaN where v is not finite."""
    i = np.clip(np.searchsorted(t, t_steps), 0, len(t) - 1)
    u = v[i]
    n = np.linalg.norm(u, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, u / n, np.nan)


def gyro_scale_fit(imu: ImuSamples, mag: MagSamples | None) -> tuple[float, float]:
    """(k, its standard error): the least-squares scale k with Δu ≈ −k (Δθ × ū) for the gravity
    direction u = −f/‖f‖ (rows within 10 % of g) and the field direction, over steps of
    FIT_STEP_S, Δθ the gyro's integrated reading over the step as logged. k is 1 for a gyro in
    rad/s, π/180 for one in deg/s; (nan, inf) when the log cannot tell."""
    t, w, f = imu.t, imu.omega_b, imu.f_b
    n = len(t)
    if n < MIN_SAMPLES:
        return math.nan, math.inf
    dt = np.diff(t, prepend=t[0])
    ok_w = np.all(np.isfinite(w), axis=1)
    theta = np.cumsum(np.where(ok_w[:, None], w, 0.0) * dt[:, None], axis=0)  # integral of ω as logged
    step = max(FIT_STEP_S, float(np.median(np.diff(t))))
    edges = np.arange(t[0], t[-1], step)
    if edges.size < 3:
        return math.nan, math.inf
    ia = np.clip(np.searchsorted(t, edges), 0, n - 1)
    d_theta = np.diff(theta[ia], axis=0)
    bad_w = np.add.reduceat((~ok_w).astype(np.int64), ia)[:-1] > 0 if n else np.zeros(0, bool)
    vectors = []
    fn = np.linalg.norm(f, axis=1)
    g = np.median(fn[np.isfinite(fn)]) if np.any(np.isfinite(fn)) else math.nan
    calm = np.isfinite(fn) & (np.abs(fn - g) < 0.1 * g)
    vectors.append((t, np.where(calm[:, None], -f, np.nan)))
    if mag is not None and len(mag) >= MIN_SAMPLES:
        vectors.append((mag.t, mag.m_b))
    num = den = 0.0
    rows = []
    for tv, v in vectors:
        u = _directions_at(tv, v, edges)
        du = np.diff(u, axis=0)
        um = 0.5 * (u[1:] + u[:-1])
        p = -np.cross(d_theta, um)
        good = np.all(np.isfinite(du), axis=1) & np.all(np.isfinite(p), axis=1) & ~bad_w
        rows.append((du[good], p[good]))
    for du, p in rows:
        num += float(np.sum(du * p))
        den += float(np.sum(p * p))
    dof = sum(du.size for du, _ in rows) - 1
    if den <= 0.0 or dof < MIN_SAMPLES:
        return math.nan, math.inf
    k = num / den
    resid = sum(float(np.sum((du - k * p) ** 2)) for du, p in rows)
    return k, math.sqrt(resid / dof / den)


def check_units(log: ImuLog) -> ImuLog:
    """The log in SI units whatever its reader assumed: an accelerometer, magnetometer or gyro
    whose readings show another unit (module docstring) is converted, with one warning line per
    sensor in meta.extra["warnings"]; LogFormatError when the accelerometer reads in no known
    unit (raw counts, say). The same object when the readings agree with SI."""
    imu, mag = log.imu, log.mag
    notes: list[str] = []
    f_scale, m_scale, w_scale = 1.0, 1.0, 1.0
    label = log.meta.source or "log"
    med = _median_norm(imu.f_b)
    if med is not None:
        band = _band(med, ACCEL_BANDS)
        if band is None:
            raise LogFormatError(
                f"{label}: the accelerometer's median |f| is {med:.4g}, neither m/s² (≈ 9.8) nor g (≈ 1): raw counts? "
                "declare its unit and scale (a mapping file's accel_unit for CSV, docs/formats.md; a device profile "
                "for serial dumps)")
        if band[1] != 1.0:
            f_scale = band[1]
            notes.append(f"accelerometer read as {band[0]} (median |f| {med:.3g}, where m/s² reads 9.8): "
                         f"converted ×{f_scale:g} to m/s²")
    if mag is not None:
        med_m = _median_norm(mag.m_b)
        band_m = _band(med_m, FIELD_BANDS) if med_m is not None else None
        if band_m is not None and band_m[1] != 1.0:
            m_scale = band_m[1]
            notes.append(f"magnetometer read as {band_m[0]} (median |m| {med_m:.3g}, where µT reads 20–65): "
                         f"converted ×{m_scale:g} to µT")
    k, se = gyro_scale_fit(imu, mag)
    if k > 0 and se < MAX_FIT_REL_SE * k:
        unit, factor = min(GYRO_SCALES, key=lambda s: abs(math.log(k / s[1])))
        if abs(math.log(k / factor)) < math.log(GYRO_SCALE_TOL) and factor != 1.0:
            w_scale = factor
            notes.append(f"gyro read as {unit} (the gravity and field directions turn {k:.4g}× as fast as its "
                         f"readings in rad/s say): converted ×{factor:.6g} to rad/s")
    if not notes:
        return log
    new_imu = ImuSamples(imu.t, imu.omega_b * w_scale, imu.f_b * f_scale)
    new_mag = MagSamples(mag.t, mag.m_b * m_scale) if mag is not None else None
    extra = dict(log.meta.extra)
    extra["warnings"] = [*extra.get("warnings", []), *notes]
    extra["assumptions"] = [*extra.get("assumptions", []), *notes]  # printed even under -q
    extra["units_converted"] = notes
    return replace(log, imu=new_imu, mag=new_mag, meta=replace(log.meta, extra=extra))
