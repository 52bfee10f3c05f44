"""Magnetometer calibration: hard iron (offset) and symmetric soft iron by ellipsoid fit, the
fit's residual, field strength, sphere coverage, dip, and an optional check against the World
Magnetic Model at a site the user gives (no default site).

Model: m_cal = W (m_raw − h), W symmetric positive definite (`LinearSensorModel(h, W, "uT")`).
The fit makes ‖m_cal‖ constant over a rotation sweep. Its scale is not observable from the
sweep alone, so W is normalised to det W = 1 (volume preserving): the calibrated field
strength is the geometric mean of the fitted ellipsoid's semi-axes, in the raw unit (µT for
µT sources). Compare it with a site's WMM field strength to check the sensor's scale.

Fit (numpy only):
1. reject sweeps that are (nearly) one plane — a yaw-only spin — from the spread of the
   points (smallest / largest eigenvalue of their covariance < 0.02): the ellipsoid is not
   determined; and samples that do not trace a sphere at all (rms scatter about the best
   sphere above 20 % of its radius: the board hardly moved);
2. weight each sample by 1 / (samples in its sphere cell) (72 equal-area cells of the
   direction from a sphere-fit centre), so that directions the sweep lingered on (still
   start, slow parts) do not dominate;
3. algebraic fit of a general quadric x'Ax + 2b'x = 1 (9 linear unknowns, on centred and
   scaled data), centre h = −A⁻¹b, W₀ = sqrtm(A / (1 + h'Ah)); refuse if A is not definite;
4. refine by Levenberg–Marquardt on the geometric-like residuals ‖W(m − h)‖ − 1 (6 + 3
   unknowns, analytic Jacobian);
5. coverage: the fraction of the 72 cells that hold calibrated directions: below
   `MIN_COVERAGE` the fit is refused, below `WARN_COVERAGE` a warning is given.

The same core (`fit_ellipsoid`, `fit_sphere`) serves the accelerometer (`accel.py`).
"""
from __future__ import annotations

import datetime as _dt
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import CalibrationError, ConfigError
from .models import LinearSensorModel

__all__ = [
    "FitError",
    "MIN_COVERAGE",
    "WARN_COVERAGE",
    "MagCalibration",
    "Site",
    "SiteField",
    "calibrate_mag",
    "field_at_site",
    "fit_ellipsoid",
    "fit_sphere",
    "sweep_coverage",
    "sphere_coverage",
]

#: Fraction of the 72 equal-area direction cells a sweep must reach (else CalibrationError).
MIN_COVERAGE = 0.25
#: Below this fraction the result carries a warning.
WARN_COVERAGE = 0.6
#: Smallest / largest eigenvalue of the points' covariance below which the sweep is "one plane".
PLANAR_RATIO = 0.02

#: A sweep's scatter about its best sphere (rms) must stay below this fraction of the radius
#: (a still log's noise ball does not: it is no sweep).
MAX_SPHERE_SCATTER = 0.2

_N_BANDS, _N_SECTORS = 6, 12


class FitError(CalibrationError):
    """The data do not determine the requested fit (message says why)."""


# --------------------------------------------------------------------------- numeric core


def _sym(p: np.ndarray) -> np.ndarray:
    return np.array([[p[0], p[3], p[4]], [p[3], p[1], p[5]], [p[4], p[5], p[2]]])


def _sqrtm_spd(a: np.ndarray) -> np.ndarray:
    vals, vecs = np.linalg.eigh(0.5 * (a + a.T))
    if np.any(vals <= 0):
        raise FitError("the fitted quadric is not an ellipsoid")
    return (vecs * np.sqrt(vals)) @ vecs.T


def _lm(resid_jac, p0: np.ndarray, w: np.ndarray, iters: int = 50) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted Levenberg–Marquardt: minimise Σ w r(p)². resid_jac(p) -> (r (n,), J (n, k)).
    Returns p, r, J at the solution."""
    p = np.asarray(p0, dtype=float).copy()
    r, j = resid_jac(p)
    cost = float(np.sum(w * r * r))
    lam = 1e-3
    for _ in range(iters):
        jw = j * w[:, None]
        a = j.T @ jw
        g = jw.T @ r
        step = np.linalg.solve(a + lam * np.diag(np.diag(a) + 1e-30), -g)
        p_new = p + step
        try:
            r_new, j_new = resid_jac(p_new)
        except FitError:
            lam *= 10.0
            continue
        cost_new = float(np.sum(w * r_new * r_new))
        if cost_new < cost:
            done = cost - cost_new < 1e-14 * max(cost, 1e-300) or np.max(np.abs(step)) < 1e-13
            p, r, j, cost = p_new, r_new, j_new, cost_new
            lam = max(lam / 10.0, 1e-12)
            if done:
                break
        else:
            lam *= 10.0
            if lam > 1e12:
                break
    return p, r, j


def _ellipsoid_residuals(x: np.ndarray):
    def fun(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        wm = _sym(p[:6])
        d = x - p[6:9]
        v = d @ wm  # W symmetric: (W d)ᵀ = dᵀ W
        nv = np.linalg.norm(v, axis=1)
        if np.any(nv <= 0) or not np.all(np.isfinite(nv)):
            raise FitError("degenerate ellipsoid")
        u = v / nv[:, None]
        jac = np.empty((x.shape[0], 9))
        jac[:, 0] = u[:, 0] * d[:, 0]
        jac[:, 1] = u[:, 1] * d[:, 1]
        jac[:, 2] = u[:, 2] * d[:, 2]
        jac[:, 3] = u[:, 0] * d[:, 1] + u[:, 1] * d[:, 0]
        jac[:, 4] = u[:, 0] * d[:, 2] + u[:, 2] * d[:, 0]
        jac[:, 5] = u[:, 1] * d[:, 2] + u[:, 2] * d[:, 1]
        jac[:, 6:9] = -(u @ wm)
        return nv - 1.0, jac
    return fun


def _diagonal_residuals(x: np.ndarray):
    def fun(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = x - p[3:6]
        v = d * p[:3]
        nv = np.linalg.norm(v, axis=1)
        if np.any(nv <= 0):
            raise FitError("degenerate fit")
        u = v / nv[:, None]
        jac = np.concatenate([u * d, -(u * p[:3])], axis=1)
        return nv - 1.0, jac
    return fun


@dataclass(frozen=True)
class EllipsoidFit:
    """x_cal = matrix (x − offset) lies on a sphere of `radius`; `unit_matrix` maps onto the
    unit sphere (matrix = radius · unit_matrix when the radius is free, det matrix = 1).
    residuals: ‖x_cal‖ − radius per point (unit of x); cov: covariance of the 9 (or 6)
    parameters [W11 W22 W33 W12 W13 W23 h1 h2 h3] (unit sphere scale)."""

    offset: np.ndarray
    matrix: np.ndarray
    radius: float
    residuals: np.ndarray
    offset_sigma: np.ndarray
    unit_matrix: np.ndarray


def fit_ellipsoid(
    x: np.ndarray, weights: np.ndarray | None = None, *, radius: float | None = None, diagonal: bool = False,
    point_sigma: np.ndarray | None = None,
) -> EllipsoidFit:
    """Ellipsoid through points x (n, 3): algebraic fit then Levenberg–Marquardt refinement.

    radius None: free scale, matrix normalised to det = 1 and radius = the calibrated sphere's
    radius; radius given: matrix maps onto the sphere of that radius (e.g. g for an
    accelerometer). diagonal: axis-aligned ellipsoid (scale per axis, no cross terms).
    point_sigma (n,): 1σ of each point along its radius (unit of x); when given the points are
    weighted by 1/σ² and the offset σ is the larger of the one propagated from these σ and the
    one from the fit's residuals. Raises FitError when the points do not determine the fit."""
    if point_sigma is not None:
        point_sigma = np.asarray(point_sigma, dtype=float)
        weights = 1.0 / point_sigma**2
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    need = 6 if diagonal else 9
    if n < need:
        raise FitError(f"needs at least {need} points, got {n}")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.mean()
    mu = (w[:, None] * x).sum(axis=0) / w.sum()
    scale = float(np.sqrt((w * np.sum((x - mu) ** 2, axis=1)).sum() / w.sum()))
    if not scale > 0:
        raise FitError("all points are equal")
    y = (x - mu) / scale
    # Algebraic fit on centred, scaled data: A y'y terms + 2 b'y = 1.
    if diagonal:
        dmat = np.column_stack([y**2, 2 * y])
    else:
        dmat = np.column_stack([y**2, 2 * y[:, 0] * y[:, 1], 2 * y[:, 0] * y[:, 2], 2 * y[:, 1] * y[:, 2], 2 * y])
    sw = np.sqrt(w)
    sol, *_ = np.linalg.lstsq(dmat * sw[:, None], sw, rcond=None)
    if diagonal:
        a = np.diag(sol[:3])
        b = sol[3:6]
    else:
        a = _sym(np.r_[sol[:3], sol[3:6]])
        b = sol[6:9]
    try:
        c = -np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        raise FitError("the points do not determine an ellipsoid") from None
    k = 1.0 + c @ a @ c
    if not k > 0:
        raise FitError("the fitted quadric is not an ellipsoid")
    w0 = _sqrtm_spd(a / k)
    if diagonal:
        p0 = np.r_[np.diag(w0), c]
        p, r, jac = _lm(_diagonal_residuals(y), p0, w)
        wu = np.diag(p[:3])
        c = p[3:6]
    else:
        p0 = np.r_[np.diag(w0), w0[0, 1], w0[0, 2], w0[1, 2], c]
        p, r, jac = _lm(_ellipsoid_residuals(y), p0, w)
        wu = _sym(p[:6])
        c = p[6:9]
    if np.any(np.linalg.eigvalsh(0.5 * (wu + wu.T)) <= 0):
        raise FitError("the fitted quadric is not an ellipsoid")
    # Back to the original units: ‖wu (y − c)‖ = 1 with y = (x − mu)/scale.
    offset = mu + scale * c
    unit_matrix = wu / scale
    if radius is None:
        rad = float(np.linalg.det(unit_matrix) ** (-1.0 / 3.0))
    else:
        rad = float(radius)
    matrix = rad * unit_matrix
    resid = np.linalg.norm((x - offset) @ matrix.T, axis=1) - rad
    # Parameter covariance (Gauss–Newton, residual variance from the fit).
    dof = max(n - jac.shape[1], 1)
    s2 = float(np.sum(w * r * r) / dof)
    try:
        info = np.linalg.inv(jac.T @ (jac * w[:, None]))
        off_sig = scale * np.sqrt(np.clip(np.diag(info * s2)[-3:], 0, None))
        if point_sigma is not None:
            # Radial σ of a point on the unit-sphere scale: σ / (radius in units of x).
            r_x = float(np.linalg.det(unit_matrix) ** (-1.0 / 3.0))
            wa = (r_x / point_sigma) ** 2
            cov_n = np.linalg.inv(jac.T @ (jac * wa[:, None]))
            off_sig = np.maximum(off_sig, scale * np.sqrt(np.clip(np.diag(cov_n)[-3:], 0, None)))
    except np.linalg.LinAlgError:
        off_sig = np.full(3, np.inf)
    return EllipsoidFit(offset, matrix, rad, resid, off_sig, unit_matrix)


def fit_sphere(x: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """Sphere through points x (n, 3): centre, radius, residuals ‖x − c‖ − r (algebraic fit
    ‖x‖² = 2c'x + d, then Levenberg–Marquardt)."""
    x = np.asarray(x, dtype=float)
    w = np.ones(x.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.mean()
    mu = x.mean(axis=0)
    y = x - mu
    sw = np.sqrt(w)
    dmat = np.column_stack([2 * y, np.ones(y.shape[0])])
    sol, *_ = np.linalg.lstsq(dmat * sw[:, None], np.sum(y * y, axis=1) * sw, rcond=None)
    c = sol[:3]
    r0 = float(np.sqrt(max(sol[3] + c @ c, 1e-300)))

    def fun(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = y - p[:3]
        nd = np.linalg.norm(d, axis=1)
        nd = np.where(nd > 0, nd, 1e-300)
        return nd - p[3], np.column_stack([-d / nd[:, None], -np.ones(y.shape[0])])

    p, r, _ = _lm(fun, np.r_[c, r0], w)
    return mu + p[:3], float(p[3]), r


def _cells(u: np.ndarray) -> np.ndarray:
    """Equal-area cell index (0 … 71) of unit vectors u (n, 3): 6 bands in z × 12 sectors."""
    band = np.clip(np.floor((u[:, 2] + 1.0) * 0.5 * _N_BANDS), 0, _N_BANDS - 1).astype(int)
    sector = np.clip(np.floor((np.arctan2(u[:, 1], u[:, 0]) + np.pi) / (2 * np.pi) * _N_SECTORS), 0,
                     _N_SECTORS - 1).astype(int)
    return band * _N_SECTORS + sector


def sphere_coverage(u: np.ndarray, min_count: int = 2) -> float:
    """Fraction of 72 equal-area cells of the unit sphere holding ≥ min_count of the directions u."""
    if u.shape[0] == 0:
        return 0.0
    counts = np.bincount(_cells(u), minlength=_N_BANDS * _N_SECTORS)
    return float(np.mean(counts >= min_count))


def cell_weights(u: np.ndarray) -> np.ndarray:
    """1 / (samples in the direction's cell), scaled to mean 1."""
    cells = _cells(u)
    counts = np.bincount(cells, minlength=_N_BANDS * _N_SECTORS)
    w = 1.0 / counts[cells]
    return w / w.mean()


# --------------------------------------------------------------------------- sites (WMM)


@dataclass(frozen=True)
class Site:
    """Where and when a log was recorded, for the WMM check: latitude and longitude in degrees
    (north, east positive), altitude in m above the WGS-84 ellipsoid, and the date. ConfigError
    for a latitude, longitude or altitude out of range."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0
    date: _dt.date | None = None

    def __post_init__(self) -> None:
        if not -90.0 <= float(self.lat_deg) <= 90.0:
            raise ConfigError(f"latitude must be in [-90, 90] degrees, got {self.lat_deg!r}")
        if not -180.0 <= float(self.lon_deg) <= 360.0:
            raise ConfigError(f"longitude must be in [-180, 360] degrees, got {self.lon_deg!r}")
        if not np.isfinite(float(self.alt_m)):
            raise ConfigError(f"altitude must be finite, got {self.alt_m!r}")


@dataclass(frozen=True)
class SiteField:
    """The WMM's field at a site: total intensity µT, inclination (dip, + down) and declination
    (+ east) in degrees, the model's name, and the date used."""

    field_ut: float
    inclination_deg: float
    declination_deg: float
    model: str
    date: str

    def to_json_dict(self) -> dict:
        return {"field_ut": self.field_ut, "inclination_deg": self.inclination_deg,
                "declination_deg": self.declination_deg, "model": self.model, "date": self.date}


def field_at_site(site: Site) -> SiteField:
    """The World Magnetic Model's field at `site` (needs the optional `wmm-calculator` package:
    ``pip install 'attlog[wmm]'``; its coefficients ship with it, no network). CalibrationError
    with a one-line reason when the package is missing or the date is outside the model's span."""
    try:
        from wmm import wmm_calc  # NOAA's World Magnetic Model (package wmm-calculator)
    except ImportError:
        raise CalibrationError("the WMM check needs the optional package wmm-calculator: "
                               "pip install 'attlog[wmm]'") from None
    if site.date is None:
        raise CalibrationError("the WMM check needs the date of the recording (--date YYYY-MM-DD)")
    model = wmm_calc()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            model.setup_env(float(site.lat_deg), float(site.lon_deg), float(site.alt_m), unit="m", msl=False)
            model.setup_time(site.date.year, site.date.month, site.date.day)
            bx, by, bz = (float(np.ravel(v)[0]) for v in model.forward_base())
        except ValueError as exc:
            raise CalibrationError(f"WMM: {str(exc).splitlines()[0]}") from None
    f = float(np.sqrt(bx * bx + by * by + bz * bz))
    inc = float(np.degrees(np.arctan2(bz, np.hypot(bx, by))))
    dec = float(np.degrees(np.arctan2(by, bx)))
    name = f"WMM-{int(model.coef_dict.get('epoch', 0))}" if model.coef_dict else "WMM"
    return SiteField(f / 1000.0, inc, dec, name, site.date.isoformat())


# --------------------------------------------------------------------------- calibration


@dataclass(frozen=True)
class MagCalibration:
    """Magnetometer calibration result (units of the source, µT for µT logs).

    offset (3,) hard iron; matrix (3, 3) symmetric soft-iron correction, det = 1; field_ut the
    calibrated field strength; residual_ut rms of ‖m_cal‖ − field; sphere_* the plain sphere
    fit for comparison; norm_std_before/after the spread of ‖m‖ over the samples (raw, and
    calibrated); coverage the fraction of sphere cells reached; dip_deg / dip_std_deg the
    angle of the field below the horizontal from accelerometer-paired samples (NaN without);
    site the WMM values when a site was given; samples_raw the raw samples used (for plots,
    at most 20 000)."""

    offset: np.ndarray
    matrix: np.ndarray
    offset_sigma: np.ndarray
    field_ut: float
    residual_ut: float
    sphere_center: np.ndarray
    sphere_radius: float
    sphere_residual_ut: float
    norm_std_before: float
    norm_std_after: float
    coverage: float
    samples: int
    dip_deg: float = float("nan")
    dip_std_deg: float = float("nan")
    site: SiteField | None = None
    warnings: list[str] = field(default_factory=list)
    samples_raw: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def model(self) -> LinearSensorModel:
        return LinearSensorModel(self.offset, self.matrix, "uT")

    def to_json_dict(self) -> dict:
        out = {
            "hard_iron": self.offset.tolist(),
            "hard_iron_sigma": self.offset_sigma.tolist(),
            "soft_iron": self.matrix.tolist(),
            "field_ut": self.field_ut,
            "residual_ut": self.residual_ut,
            "sphere_fit": {"center": self.sphere_center.tolist(), "radius": self.sphere_radius,
                           "residual_ut": self.sphere_residual_ut},
            "norm_std_before_ut": self.norm_std_before,
            "norm_std_after_ut": self.norm_std_after,
            "coverage": self.coverage,
            "samples": self.samples,
            "dip_deg": None if not np.isfinite(self.dip_deg) else self.dip_deg,
            "dip_std_deg": None if not np.isfinite(self.dip_std_deg) else self.dip_std_deg,
            "warnings": list(self.warnings),
        }
        if self.site is not None:
            out["site"] = self.site.to_json_dict() | {
                "field_ratio": self.field_ut / self.site.field_ut,
                "dip_error_deg": None if not np.isfinite(self.dip_deg) else self.dip_deg - self.site.inclination_deg,
            }
        return out


def _dip(mag_cal_t: np.ndarray, mag_cal: np.ndarray, imu_t: np.ndarray, f_b: np.ndarray,
         omega_b: np.ndarray | None = None) -> np.ndarray:
    """Dip angles (deg) of magnetometer samples paired with the nearest IMU sample (within 20
    ms) whose specific-force norm is within 2 % of the median (little linear acceleration) and
    whose rate is below 30 °/s."""
    if imu_t.shape[0] < 2 or mag_cal_t.shape[0] == 0:
        return np.zeros(0)
    k = np.clip(np.searchsorted(imu_t, mag_cal_t), 1, imu_t.shape[0] - 1)
    k = np.where(np.abs(imu_t[k - 1] - mag_cal_t) < np.abs(imu_t[k] - mag_cal_t), k - 1, k)
    near = np.abs(imu_t[k] - mag_cal_t) < 0.02
    f = f_b[k]
    nf = np.linalg.norm(f, axis=1)
    with np.errstate(invalid="ignore"):
        ok = near & np.isfinite(nf) & (np.abs(nf / np.nanmedian(nf) - 1.0) < 0.02)
        if omega_b is not None:
            ok &= np.linalg.norm(omega_b[k], axis=1) < np.radians(30.0)
    if not np.any(ok):
        return np.zeros(0)
    down = -f[ok] / nf[ok, None]
    m = mag_cal[ok]
    s = np.sum(m * down, axis=1) / np.linalg.norm(m, axis=1)
    return np.degrees(np.arcsin(np.clip(s, -1.0, 1.0)))


def sweep_coverage(m: np.ndarray) -> float:
    """How well magnetometer samples m (n, 3) are, on their own, a sweep the fit can use: the
    fraction of direction cells reached from a sphere-fit centre, or 0 for fewer than 50
    samples or a (nearly) planar sweep."""
    m = np.asarray(m, dtype=float)
    m = m[np.all(np.isfinite(m), axis=1)]
    if m.shape[0] < 50:
        return 0.0
    ev = np.linalg.eigvalsh(np.cov((m - m.mean(axis=0)).T))
    if not ev[-1] > 0 or ev[0] / ev[-1] < PLANAR_RATIO:
        return 0.0
    c, r, res = fit_sphere(m)
    if not np.sqrt(np.mean(res**2)) < MAX_SPHERE_SCATTER * r:
        return 0.0
    d = m - c
    return sphere_coverage(d / np.linalg.norm(d, axis=1)[:, None])


def calibrate_mag(
    streams: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]],
    *,
    site: Site | None = None,
) -> MagCalibration:
    """Hard and soft iron from one or more magnetometer streams (t, m_raw, imu_t, f_b, omega_b),
    the IMU parts optional (for the dip). Raises FitError (a CalibrationError) with a one-line
    reason when the sweep does not determine the fit (too few samples, one plane, poor
    coverage) and CalibrationError for a failed WMM look-up."""
    ts, xs = [], []
    for t, m, *_ in streams:
        m = np.asarray(m, dtype=float)
        good = np.all(np.isfinite(m), axis=1)
        xs.append(m[good])
        ts.append(np.asarray(t, dtype=float)[good])
    x = np.concatenate(xs) if xs else np.zeros((0, 3))
    if x.shape[0] < 50:
        raise FitError(f"the magnetometer calibration needs a rotation sweep (at least 50 samples), got {x.shape[0]}")
    cov = np.cov((x - x.mean(axis=0)).T)
    ev = np.linalg.eigvalsh(cov)
    if not ev[-1] > 0 or ev[0] / ev[-1] < PLANAR_RATIO:
        raise FitError("the magnetometer sweep covers only one plane (e.g. turns about one axis): "
                       "rotate the board about every axis so that it points in all directions")
    c0, r0, res0 = fit_sphere(x)
    if not np.sqrt(np.mean(res0**2)) < MAX_SPHERE_SCATTER * r0:
        raise FitError("the magnetometer samples do not trace a sphere (the board hardly rotated): record a "
                       "rotation sweep with the board pointing in all directions")
    u0 = (x - c0) / np.linalg.norm(x - c0, axis=1)[:, None]
    w = cell_weights(u0)
    fit = fit_ellipsoid(x, w)
    cal = (x - fit.offset) @ fit.matrix.T
    ncal = np.linalg.norm(cal, axis=1)
    coverage = sphere_coverage(cal / ncal[:, None])
    if coverage < MIN_COVERAGE:
        raise FitError(f"the magnetometer sweep covers {coverage:.0%} of the directions (needs at least "
                       f"{MIN_COVERAGE:.0%}): rotate the board about every axis so that it points in all directions")
    notes: list[str] = []
    if coverage < WARN_COVERAGE:
        notes.append(f"magnetometer sweep covers only {coverage:.0%} of the directions: the soft-iron fit may be "
                     "poorly determined; rotate about every axis")
    sc, sr, sres = fit_sphere(x, w)
    # Plain (unweighted) sphere-fit residual for comparison with the ellipsoid's.
    sc_u, sr_u, sres_u = fit_sphere(x)
    dips = []
    start = 0
    for (t, m, imu_t, f_b, omega), tt, xx in zip(streams, ts, xs):
        n = xx.shape[0]
        if imu_t is not None and f_b is not None and n:
            dips.append(_dip(tt, cal[start : start + n], np.asarray(imu_t, float), np.asarray(f_b, float),
                             None if omega is None else np.asarray(omega, float)))
        start += n
    dip = np.concatenate(dips) if dips else np.zeros(0)
    site_field = None
    if site is not None:
        site_field = field_at_site(site)
        ratio = fit.radius / site_field.field_ut
        if abs(ratio - 1.0) > 0.1:
            notes.append(f"calibrated field strength {fit.radius:.1f} µT differs from the WMM's {site_field.field_ut:.1f} "
                         f"µT at the site by {100 * (ratio - 1):+.0f} % (sensor scale, site, or local disturbance)")
        if dip.size and abs(float(np.mean(dip)) - site_field.inclination_deg) > 5.0:
            notes.append(f"measured dip {np.mean(dip):.1f}° differs from the WMM's {site_field.inclination_deg:.1f}° "
                         "by more than 5° (local disturbance, or accelerometer and magnetometer axes not aligned)")
    stride = max(1, x.shape[0] // 20000)
    return MagCalibration(
        offset=fit.offset,
        matrix=fit.matrix,
        offset_sigma=fit.offset_sigma,
        field_ut=fit.radius,
        residual_ut=float(np.sqrt(np.mean(fit.residuals**2))),
        sphere_center=sc_u,
        sphere_radius=sr_u,
        sphere_residual_ut=float(np.sqrt(np.mean(sres_u**2))),
        norm_std_before=float(np.std(np.linalg.norm(x, axis=1))),
        norm_std_after=float(np.std(ncal)),
        coverage=coverage,
        samples=int(x.shape[0]),
        dip_deg=float(np.mean(dip)) if dip.size else float("nan"),
        dip_std_deg=float(np.std(dip)) if dip.size else float("nan"),
        site=site_field,
        warnings=notes,
        samples_raw=x[::stride].copy(),
    )
