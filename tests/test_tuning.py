"""Noise auto-tuning (attlog.estimation.tuning, docs/tuning.md): the innovation statistics it is
built on are right, and on simulated flights with a deliberately wrong config it moves the NIS
toward consistency without making the true attitude error worse; deterministic and bounded."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from attlog.estimation import _ekf_kernel as kern
from attlog.estimation.config import EkfConfig
from attlog.estimation.ekf import run_ekf
from attlog.estimation.ekf_model import measurement_basis, norm_observation, process_noise, transition_matrix
from attlog.geometry.quaternion import quat_angle
from attlog.estimation.tuning import (
    CHI2_95,
    Consistency,
    applied_rows,
    apply_factors,
    consistency,
    innovation_statistics,
    tune,
)
from attlog.simulation import DEFAULT_DECLINATION_DEG
from attlog.errors import NothingToTune


@pytest.fixture(scope="module")
def flight(simulated):
    return simulated("paper-flight", duration=300.0, seed=4)


@pytest.fixture(scope="module")
def short_flight(simulated):
    return simulated("paper-flight", duration=90.0, seed=5)


def _cfg(**kw) -> EkfConfig:
    """The tuned model with a constant measurement noise (no low-pass, no dynamic tilt noise), so
    that the tuned densities alone set R and have a known best value."""
    base = dict(declination_deg=DEFAULT_DECLINATION_DEG, accel_lowpass_s=0.0, tilt_dynamic_factor=0.0)
    return EkfConfig(**{**base, **kw})


#: an accel+mag error about 3× smaller than the simulated flight's (tuning finds ≈ 0.1 and 0.2)
R_TOO_SMALL = dict(tilt_noise_deg_rthz=0.03, heading_noise_deg_rthz=0.05)


@pytest.fixture(scope="module")
def tuned_low(flight):
    return tune(flight.log.imu, flight.log.mag, _cfg(**R_TOO_SMALL), max_evals=24)


@pytest.fixture(scope="module")
def tuned_default(flight):
    return tune(flight.log.imu, flight.log.mag, _cfg(), max_evals=24)


def _truth_rms(flight, config) -> float:
    r = run_ekf(flight.log.imu, flight.log.mag, config).result
    return float(np.sqrt(np.mean(np.degrees(quat_angle(r.q_nb, flight.truth.q_nb)) ** 2)))


def test_chi2_quantiles():
    stats = pytest.importorskip("scipy.stats")
    np.testing.assert_allclose(CHI2_95, stats.chi2.ppf(0.95, [1, 2, 3, 4]), rtol=1e-12)


@pytest.mark.parametrize("model", ["decoupled", "quaternion"])
def test_log_det_s_matches_the_dense_prior(short_flight, model):
    """log det S recovered from the updated covariance equals log det (H P⁻ Hᵀ + R) with P⁻ made
    densely from the previous sample (F P Fᵀ + Q, then the norm pseudo-observation)."""
    f = short_flight
    cfg = _cfg(measurement_model=model)
    run = run_ekf(f.log.imu, f.log.mag, cfg, store_covariance=True)
    st = innovation_statistics(run, cfg)
    p = run.params
    rv = np.array([p[kern.P_TILT] / 4, p[kern.P_TILT] / 4, p[kern.P_HEADING] / 4, p[kern.P_MEAS_NORM]])
    rows = applied_rows(run, cfg)
    assert st.index.size > 100
    checked = 0
    for j in np.linspace(3, st.index.size - 1, 6).astype(int):
        k = st.index[j]
        assert run.prop[k, 0] > 0  # a propagated step
        x0 = run.x_post[k - 1]
        xn, F = transition_matrix(x0, f.log.imu.omega_b[k], run.prop[k, 0])
        Q = process_noise(x0, f.log.imu.omega_b[k], run.prop[k, 0], p[kern.P_GYRO_PSD:kern.P_GYRO_PSD + 3],
                          p[kern.P_BIAS_RW], p[kern.P_SCALE_RW], p[kern.P_NORM_RW])
        P = F @ run.P_post[k - 1] @ F.T + Q
        h = np.empty(4)
        norm_observation(xn, h)
        hh = np.r_[h, np.zeros(6)]
        K = P @ hh / (hh @ P @ hh + p[kern.P_NORM_OBS])
        P = P - np.outer(K, hh @ P)
        B = np.empty((4, 4))
        measurement_basis(np.ascontiguousarray(xn[:4] / np.linalg.norm(xn[:4])), run.init.world_axes, B)
        use = rows[k]
        H = B[use]
        S = H @ P[:4, :4] @ H.T + np.diag(rv[use])
        assert st.dof[j] == use.sum()
        assert st.logdet[j] == pytest.approx(np.linalg.slogdet(S)[1], abs=1e-5)
        checked += 1
    assert checked == 6


def test_applied_rows_match_the_kernel(flight):
    for model, allowed in (("decoupled", {1, 2, 3}), ("quaternion", {4})):
        cfg = _cfg(measurement_model=model)
        run = run_ekf(flight.log.imu, flight.log.mag, cfg, store_covariance=True)
        st = innovation_statistics(run, cfg)
        assert set(np.unique(st.dof)) <= allowed
        # an update happened exactly where rows were applied
        assert st.index.size == int(np.isfinite(run.nis).sum())
        c = Consistency.of(st)
        assert c.rows == st.dof.sum() and 0 <= c.within_95 <= 1 and c.nis_per_dof > 0


def test_gate_rejections_are_censored(short_flight):
    """Tiny gates reject most innovations: they are counted and enter the objective at the gate."""
    f = short_flight
    cfg = _cfg(tilt_gate_deg=0.02, heading_gate_deg=0.02)
    run = run_ekf(f.log.imu, f.log.mag, cfg, store_covariance=True)
    st = innovation_statistics(run, cfg)
    assert st.rejected_rows > 0 and st.censored_nis > 0 and math.isfinite(st.nll())
    assert math.isfinite(st.censored_nis_per_dof())


def test_r_too_small_is_raised_toward_consistency(flight, tuned_low):
    """The config assumes an accel+mag error about 3× smaller than the flight's (NIS ≫ 1): tuning
    brings NIS per dof toward 1 and the true error does not get worse."""
    wrong = _cfg(**R_TOO_SMALL)
    res = tuned_low
    assert res.before.nis_per_dof > 3.0
    assert abs(math.log(res.after.nis_per_dof)) < 0.5 * abs(math.log(res.before.nis_per_dof))
    assert res.after.within_95 > res.before.within_95
    assert res.factors["tilt_noise_deg_rthz"] > 1.5 and res.factors["heading_noise_deg_rthz"] > 1.5
    assert _truth_rms(flight, res.config) <= 1.05 * _truth_rms(flight, wrong)


def test_default_r_too_large_for_the_simulator_is_lowered(flight, tuned_default):
    """The simulated sensors are far better than the defaults assume (NIS ≪ 1): tuning lowers R,
    NIS per dof moves toward 1 and the true error drops."""
    cfg = _cfg()
    res = tuned_default
    assert res.before.nis_per_dof < 0.2
    assert abs(math.log(res.after.nis_per_dof)) < 0.5 * abs(math.log(res.before.nis_per_dof))
    assert res.factors["tilt_noise_deg_rthz"] < 0.7 and res.factors["heading_noise_deg_rthz"] < 0.7
    assert _truth_rms(flight, res.config) < 0.8 * _truth_rms(flight, cfg)


def test_both_wrong_starts_arrive_at_the_same_tilt_noise(tuned_low, tuned_default):
    """Started 3× too low and 5× too high, the tuned tilt noise agrees (the likelihood has one
    optimum inside the bounds; the heading one sits near the lower bound of the default start)."""
    low = tuned_low.config.tilt_noise_deg_rthz
    high = tuned_default.config.tilt_noise_deg_rthz
    assert abs(math.log(low / high)) < math.log(1.25)


def test_tune_is_deterministic_bounded_and_reports(short_flight):
    f = short_flight
    cfg = _cfg()
    kw = dict(params=("tilt_noise_deg_rthz", "gyro_noise_dps_rthz"), max_evals=12, bounds=(0.5, 2.0))
    a = tune(f.log.imu, f.log.mag, cfg, **kw)
    b = tune(f.log.imu, f.log.mag, cfg, **kw)
    assert a.factors == b.factors and a.history == b.history
    assert a.evaluations == len(a.history) <= 12
    for k, v in a.factors.items():
        assert 0.5 <= v <= 2.0, k
        assert (k in a.at_bound) == (v in (0.5, 2.0))
    assert a.config == apply_factors(cfg, a.factors)
    assert a.config.heading_noise_deg_rthz == cfg.heading_noise_deg_rthz  # untouched
    g = a.config.gyro_noise_dps_rthz
    assert g[0] == g[1] == g[2] == pytest.approx(0.05 * a.factors["gyro_noise_dps_rthz"])
    d = json.loads(json.dumps(a.to_dict()))
    assert set(d["params"]) == {"tilt_noise_deg_rthz", "gyro_noise_dps_rthz"}
    assert d["after"]["nis_per_dof"] == a.after.nis_per_dof and d["update_hz"] == pytest.approx(2.0)
    assert "NIS per dof" in a.summary()
    # the first run is the given config; the chosen factors are the best point seen
    assert a.history[0][0] == (0.0, 0.0)
    best_key, _ = min(a.history, key=lambda kv: kv[1])
    for k, v in zip(kw["params"], best_key):
        assert a.factors[k] == pytest.approx(math.exp(v), rel=1e-9)
    # consistency() is the same statistic on one run
    c = consistency(f.log.imu, f.log.mag, cfg.updated(max_update_hz=2.0))
    assert c == a.before


def test_tune_argument_errors(short_flight):
    f = short_flight
    imu, mag = f.log.imu, f.log.mag
    with pytest.raises(ValueError, match="cannot tune"):
        tune(imu, mag, _cfg(), params=("accel_gate_mps2",))
    with pytest.raises(ValueError, match="max_evals"):
        tune(imu, mag, _cfg(), max_evals=4)
    with pytest.raises(ValueError, match="bounds"):
        tune(imu, mag, _cfg(), bounds=(2.0, 3.0))
    with pytest.raises(ValueError, match="objective"):
        tune(imu, mag, _cfg(), objective="magic")
    with pytest.raises(NothingToTune, match="is 0"):
        tune(imu, mag, _cfg(bias_rw_dps_rts=0.0), params=("bias_rw_dps_rts",))
    # without a magnetometer only the decoupled model has (tilt) updates
    with pytest.raises(NothingToTune, match="accel\\+mag updates"):
        tune(imu, None, _cfg(measurement_model="quaternion"))


def test_nis_objective_reaches_nis_one(flight):
    res = tune(flight.log.imu, flight.log.mag, _cfg(), objective="nis", max_evals=16,
               params=("tilt_noise_deg_rthz", "heading_noise_deg_rthz"))
    assert abs(math.log(res.after.nis_per_dof)) < 0.3


def test_cli_run_tune_reports_the_tuned_values(tmp_path, sim_file):
    import json

    from typer.testing import CliRunner

    from attlog.cli import app
    log = sim_file("f.csv", into=tmp_path, duration=60.0, seed=5)
    res = CliRunner().invoke(app, ["run", str(log), "-o", str(tmp_path / "o.csv"), "--no-plots", "--tune", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    p = d["tuning"]["params"]
    assert set(p) == {"tilt_noise_deg_rthz", "heading_noise_deg_rthz", "gyro_noise_dps_rthz"}
    # the simulator's accel+mag is much better than the defaults assume: tuning lowers R
    assert p["tilt_noise_deg_rthz"]["tuned"] < p["tilt_noise_deg_rthz"]["initial"]
