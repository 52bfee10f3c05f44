"""Are the EKF's and the smoother's attitude σ honest? Attitude NEES on simulated truth.

Error vector in the body frame, as the σ outputs are defined (docs/ekf.md, "Outputs"):
q_true = q_est ⊗ [1, δθ_b/2], i.e. δθ_b = rotvec(q_est* ⊗ q_true). Per body axis the 1σ band
|δθ_i| < σ_i should hold 68.3 % of the time for a consistent filter. For the forward filter the
full NEES δθᵀ C⁻¹ δθ (C the 3×3 body-axis covariance from the stored P: C = 4 Lᵀ P_qq L / ‖q‖⁴,
L the columns 1–3 of L(q)) should average 3; the smoother returns σ only, so its NEES uses
the per-axis σ (ignores cross-covariances).

Measured on paper-flight, 300 s, seeds 0–2 (docs/tuning.md has the table), 1σ coverage per body
axis x, y, z:
* with Q and R from the simulated sensors' own noise figures (`sensor_noise_config`): forward
  78–81, 72–75, 66–68 %, smoothed 78–82, 72–80, 62–70 %, NEES/3 0.73–0.89: consistent;
* with the settings `tune` picks from each log (no truth): forward 88–93, 82–88, 66–73 %,
  smoothed 91–95, 82–90, 55–67 %, NEES/3 0.50–0.83;
* with the defaults: 85–100 %, NEES/3 0.12–0.24, about 2.4× under-confident, because the default
  R is sized for real sensors (BROAD) whose accel+mag errors are far larger than the
  simulator's. (On the BROAD dev trials the defaults are the other way round, over-confident.)

Band: a consistent filter gives 68 %, but the errors are strongly correlated in time (tens of
seconds), so three 300-s flights hold only some tens of independent samples per axis and the
sampling spread of the coverage is about ±0.1–0.15; [50 %, 95 %] allows that and still fails a
filter that is over-confident (< 50 %) or whose σ say nothing (≥ 95 %).
"""
from __future__ import annotations

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.estimation.ekf import run_ekf
from attlog.geometry.quaternion import quat_conj, quat_left_matrix, quat_multiply, quat_to_rotvec
from attlog.estimation.smoother import smooth
from attlog.estimation.tuning import tune
from attlog.simulation import DEFAULT_DECLINATION_DEG

SEEDS = (0, 1, 2)
BAND = (0.50, 0.95)


def body_error(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """δθ_b (rad) with q_true = q_est ⊗ exp(δθ_b/2)."""
    e = quat_multiply(quat_conj(q_est), q_true)
    e = np.where(e[:, :1] < 0, -e, e)
    return quat_to_rotvec(e)


def body_covariance(x_post: np.ndarray, P_post: np.ndarray) -> np.ndarray:
    """(n, 3, 3) covariance of δθ_b from the EKF's P_qq (docs/ekf.md, "Outputs")."""
    q = x_post[:, :4]
    n2 = np.sum(q * q, axis=1)
    L = quat_left_matrix(q)[:, :, 1:]
    return 4.0 * np.einsum("nia,nij,njb->nab", L, np.asarray(P_post[:, :4, :4]), L) / (n2**2)[:, None, None]


def _measure(flight, cfg: EkfConfig) -> dict[str, np.ndarray | float]:
    run = run_ekf(flight.log.imu, flight.log.mag, cfg, store_covariance=True)
    sm = smooth(flight.log.imu, run, cfg)
    out: dict[str, np.ndarray | float] = {}
    for name, r in (("forward", run.result), ("smoothed", sm)):
        d = body_error(r.q_nb, flight.truth.q_nb)
        z = d / r.sigma_att
        out[name + "_coverage"] = np.mean(np.abs(z) < 1.0, axis=0)
        out[name + "_nees_diag"] = float(np.mean(np.sum(z * z, axis=1)) / 3.0)
        out[name + "_rms_deg"] = float(np.degrees(np.sqrt(np.mean(np.sum(d * d, axis=1)))))
    d = body_error(run.result.q_nb, flight.truth.q_nb)
    C = body_covariance(run.x_post, run.P_post)
    out["forward_nees"] = float(np.mean(np.einsum("na,nab,nb->n", d, np.linalg.inv(C), d)) / 3.0)
    return out


def sensor_noise_config(flight) -> EkfConfig:
    """Q and R from the simulated sensors' own noise (what a datasheet or an Allan variance gives):
    gyro density as is; tilt density = accelerometer density / g (rad/√Hz); heading density =
    magnetometer σ per sample / horizontal field, over √(magnetometer rate)."""
    x = flight.log.meta.extra
    spec = x["sensors"]
    tilt = np.degrees(spec["accel_noise_density_ug"] * 1e-6)
    m_h = float(np.hypot(*x["m_ref_n_ut"][:2]))
    heading = np.degrees(spec["mag_noise_ut"] / m_h) / np.sqrt(x["mag_rate_hz"])
    return EkfConfig(declination_deg=DEFAULT_DECLINATION_DEG, gyro_noise_dps_rthz=tuple(spec["gyro_noise_density_dps"]),
                     bias_rw_dps_rts=spec["gyro_bias_rw_dps_rts"], scale_rw_rts=spec["gyro_scale_rw_per_rts"],
                     tilt_noise_deg_rthz=float(tilt), heading_noise_deg_rthz=float(heading))


def test_sensor_noise_config_by_hand(simulated):
    f = simulated("paper-flight", duration=60.0, seed=0)
    cfg = sensor_noise_config(f)
    assert cfg.tilt_noise_deg_rthz == pytest.approx(np.degrees(350e-6))  # 350 µg/√Hz: 0.020 °/√Hz
    # 0.08 µT across the 18.8 µT horizontal field (23 µT, inclination −35°) at 20 Hz
    assert cfg.heading_noise_deg_rthz == pytest.approx(np.degrees(0.08 / (23 * np.cos(np.radians(35)))) / np.sqrt(20))


@pytest.fixture(scope="module")
def measured(simulated):
    rows = {"default": [], "sensor": [], "tuned": []}
    for seed in SEEDS:
        f = simulated("paper-flight", duration=300.0, seed=seed)
        cfg = EkfConfig(declination_deg=DEFAULT_DECLINATION_DEG)
        rows["default"].append(_measure(f, cfg))
        rows["sensor"].append(_measure(f, sensor_noise_config(f)))
        rows["tuned"].append(_measure(f, tune(f.log.imu, f.log.mag, cfg).config))
    for kind, ms in rows.items():  # shown with pytest -s
        for seed, m in zip(SEEDS, ms):
            print(f"\n{kind:8} seed {seed}: 1σ coverage (body x y z) forward "
                  f"{np.round(100 * m['forward_coverage'], 1)} %, smoothed {np.round(100 * m['smoothed_coverage'], 1)} %; "
                  f"NEES/3 forward {m['forward_nees']:.3f} (per-axis {m['forward_nees_diag']:.3f}), "
                  f"smoothed per-axis {m['smoothed_nees_diag']:.3f}; RMS {m['forward_rms_deg']:.3f}° / "
                  f"{m['smoothed_rms_deg']:.3f}°")
    return rows


def _coverage(ms, which: str) -> np.ndarray:
    return np.array([m[which + "_coverage"] for m in ms])  # (seeds, 3)


@pytest.mark.parametrize("which", ["forward", "smoothed"])
def test_default_sigma_is_not_over_confident(measured, which):
    """What holds with the defaults: the σ never claim more than they deliver. (An over-confident
    filter, coverage < 50 %, would be the dangerous failure.)"""
    cov = _coverage(measured["default"], which)
    assert np.all(cov > BAND[0]), cov
    nees = [m["forward_nees" if which == "forward" else "smoothed_nees_diag"] for m in measured["default"]]
    assert max(nees) < 1.0, nees


@pytest.mark.xfail(strict=True, reason=(
    "default settings are ~2.4x under-confident in the simulator: 1σ bands cover 85-100 % of the "
    "true error (NEES/3 ≈ 0.12-0.24) instead of 68 %, forward and smoothed; the default R is sized for "
    "real sensors whose accel+mag errors are far larger than the simulator's (the sensors' own noise "
    "figures or tune() give consistent bands)"))
@pytest.mark.parametrize("which", ["forward", "smoothed"])
def test_default_sigma_bands_cover_about_68_percent(measured, which):
    cov = _coverage(measured["default"], which)
    assert np.all((cov > BAND[0]) & (cov < BAND[1])), cov


@pytest.mark.parametrize("which", ["forward", "smoothed"])
def test_sigma_bands_cover_about_68_percent_with_the_sensors_noise(measured, which):
    """Q and R from the sensors' own noise figures: every axis of every flight in the band, the
    mean over axes and flights within 0.6–0.85, the NEES within a factor 2 of consistent."""
    cov = _coverage(measured["sensor"], which)
    assert np.all((cov > BAND[0]) & (cov < BAND[1])), cov
    assert 0.6 < cov.mean() < 0.85, cov
    nees = np.array([m["forward_nees" if which == "forward" else "smoothed_nees_diag"] for m in measured["sensor"]])
    assert np.all((nees > 0.5) & (nees < 2)), nees


@pytest.mark.parametrize("kind, ratio", [("default", 0.7), ("sensor", 0.7), ("tuned", 0.85)])
def test_the_smoother_beats_the_causal_filter(measured, kind, ratio):
    """At least 30 % lower RMS error with the defaults and with the sensors' noise; with the tuned
    settings, whose causal error is already 5× below the defaults', at least 15 %."""
    for m in measured[kind]:
        assert m["smoothed_rms_deg"] < ratio * m["forward_rms_deg"], (kind, m["forward_rms_deg"], m["smoothed_rms_deg"])


@pytest.mark.parametrize("which", ["forward", "smoothed"])
def test_tuned_sigma_bands_are_consistent_within_the_band(measured, which):
    """With the noise `tune` chose from each log (no truth), the mean coverage over the axes lies in
    the band for every flight, and the NEES is within a factor 3 of consistent."""
    cov = _coverage(measured["tuned"], which)
    assert np.all((cov.mean(axis=1) > BAND[0]) & (cov.mean(axis=1) < BAND[1])), cov
    assert np.all(cov > 0.4), cov  # no axis over-confident either
    nees = np.array([m["forward_nees" if which == "forward" else "smoothed_nees_diag"] for m in measured["tuned"]])
    assert np.all((nees > 1 / 3) & (nees < 3)), nees


def test_tuning_brings_coverage_toward_68_percent(measured):
    for which in ("forward", "smoothed"):
        d = np.abs(_coverage(measured["default"], which).mean() - 0.683)
        t = np.abs(_coverage(measured["tuned"], which).mean() - 0.683)
        assert t < d, (which, d, t)


def test_full_and_per_axis_nees_agree(measured):
    """The per-axis NEES (what the smoother allows) is close to the full one on the forward filter:
    the cross-covariances of the body-axis errors are small."""
    for m in measured["default"] + measured["sensor"] + measured["tuned"]:
        assert m["forward_nees_diag"] == pytest.approx(m["forward_nees"], rel=0.2)
