"""EKF model: Jacobians against central finite differences; the kernel against the reference step."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.estimation import _ekf_kernel as kern
from attlog.estimation.measurement_models import MODELS
from attlog.estimation.stream import KernelOutputs, KernelSettings, kernel_state, run_kernel
from attlog.estimation.ekf_model import norm_observation, transition_matrix
from attlog.geometry.quaternion import quat_normalize

from ekf_reference import reference_step


def random_state(rng):
    q = quat_normalize(rng.normal(size=4)) * rng.uniform(0.98, 1.02)
    b = rng.normal(scale=0.02, size=3)
    s = 1 + rng.normal(scale=0.03, size=3)
    return np.concatenate([q, b, s])


@pytest.mark.parametrize("rate_scale", [1e-7, 0.3, 5.0])
def test_F_matches_central_differences(rate_scale):
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = random_state(rng)
        omega_m = rng.normal(size=3) * rate_scale
        dt = 0.01
        _, F = transition_matrix(x, omega_m, dt)
        F_num = np.empty((10, 10))
        eps = 1e-6
        for j in range(10):
            d = np.zeros(10)
            d[j] = eps
            F_num[:, j] = (transition_matrix(x + d, omega_m, dt)[0] - transition_matrix(x - d, omega_m, dt)[0]) / (2 * eps)
        np.testing.assert_allclose(F, F_num, atol=1e-9, rtol=0)
        # the scale and bias columns are really exercised
        if rate_scale > 1:
            assert np.abs(F[:4, 7:10]).max() > 1e-3


def test_norm_H_matches_central_differences():
    rng = np.random.default_rng(2)
    h = np.empty(4)
    for _ in range(20):
        x = random_state(rng)
        e = norm_observation(x, h)
        assert e == pytest.approx(1 - np.linalg.norm(x[:4]))
        num = np.empty(4)
        for j in range(4):
            d = np.zeros(10)
            d[j] = 1e-6
            num[j] = -(norm_observation(x + d, np.empty(4)) - norm_observation(x - d, np.empty(4))) / 2e-6
        np.testing.assert_allclose(h, num, atol=1e-9)


def test_zero_rate_keeps_quaternion():
    x = np.array([0.6, 0.8, 0, 0, 0.01, 0.02, 0.03, 1, 1, 1])
    omega_m = x[4:7] * 1.0  # measured rate equals the bias: no rotation
    x_new, F = transition_matrix(x, omega_m, 0.01)
    np.testing.assert_allclose(x_new, x, atol=1e-15)


def _params(**kw):
    p = np.zeros(kern.N_PARAMS)
    p[kern.P_GYRO_PSD:kern.P_GYRO_PSD + 3] = kw["gyro_psd"]
    p[kern.P_BIAS_RW] = kw["bias_rw_var"]
    p[kern.P_SCALE_RW] = kw["scale_rw_var"]
    p[kern.P_NORM_RW] = kw["norm_rw_var"]
    p[kern.P_NORM_OBS] = kw["norm_var"]
    p[kern.P_TILT] = kw["tilt_var"]
    p[kern.P_HEADING] = kw["heading_var"]
    p[kern.P_MEAS_NORM] = kw["meas_norm_var"]
    p[kern.P_MAX_DT] = 1.0
    p[kern.P_GAP_RATE] = 0.1
    p[kern.P_TILT_GATE] = np.inf
    p[kern.P_HEAD_GATE] = np.inf
    p[kern.P_SAT:kern.P_SAT + 3] = np.inf
    p[kern.P_SCALE_BOUND] = np.inf  # the step of reference_step: scale factors unbounded
    p[kern.P_NORM_TOL] = p[kern.P_NEW_FIELD] = np.inf  # no field-norm check, no field learnt
    p[kern.P_GATE] = np.inf  # P_LP_TAU = 0: the raw specific force; P_TILT_DYN = 0
    p[kern.P_GRAVITY] = 9.8
    return p


@pytest.mark.parametrize("with_meas", [False, True])
def test_kernel_step_matches_reference(with_meas):
    rng = np.random.default_rng(3)
    settings = dict(gyro_psd=np.array([1e-6, 2e-6, 3e-6]), bias_rw_var=1e-8, scale_rw_var=1e-7,
                    norm_rw_var=1e-10, norm_var=1e-6, tilt_var=1e-4, heading_var=1e-3, meas_norm_var=1e-4)
    params = _params(**settings)
    for _ in range(10):
        x = random_state(rng)
        A = rng.normal(size=(10, 10)) * 0.01
        P = A @ A.T + np.eye(10) * 1e-5
        omega_m = rng.normal(size=3)
        dt = 0.01
        z = quat_normalize(x[:4] + rng.normal(scale=0.01, size=4)) * (1 if rng.random() < 0.5 else -1)
        x_ref, P_ref = reference_step(x, P, omega_m, dt, z if with_meas else None, **settings)
        t = np.array([0.0, dt])
        om = np.vstack([np.full(3, np.nan), omega_m])  # sample 0 only sets the time origin
        om[0] = omega_m
        mq = np.full((2, 4), np.nan)
        code = np.zeros(2, dtype=np.int8)
        if with_meas:
            mq[1] = z
            code[1] = kern.MC_TILT | kern.MC_HEADING
        # run sample 0 (time origin, norm update only) separately so that sample 1 is one clean step
        state = kernel_state(x, P)
        state.clock[0] = 0.0
        settings_k = KernelSettings(params, np.eye(3), np.array([1.0, 0, 0]), 1.0, model=MODELS["quaternion"], calibrate=True,
                                    use_mag=True)
        nan4 = np.full((1, 4), np.nan)
        f = np.array([[0.0, 0.0, -9.8]])
        run_kernel(state, settings_k, t[1:], om[1:], f, mq[1:], nan4, code[1:], KernelOutputs.allocate(1))
        xk, Pk = state.x, state.P
        assert state.clock[0] == dt
        np.testing.assert_allclose(xk, x_ref, atol=1e-10, rtol=0)
        np.testing.assert_allclose(Pk, P_ref, atol=1e-10, rtol=0)
        assert np.all(np.linalg.eigvalsh(Pk) > 0)
        np.testing.assert_array_equal(Pk, Pk.T)


def test_chunked_run_equals_one_pass():
    from attlog.estimation.config import EkfConfig
    from attlog.estimation.ekf import run_ekf
    from attlog.simulation import simulate

    f = simulate("paper-flight", duration=90.0, seed=6)
    one = run_ekf(f.log.imu, f.log.mag, EkfConfig())
    for chunk in (1, 777, 5000):
        ch = run_ekf(f.log.imu, f.log.mag, EkfConfig(), chunk_size=chunk)
        np.testing.assert_array_equal(ch.result.q_nb, one.result.q_nb)
        np.testing.assert_array_equal(ch.result.sigma_att, one.result.sigma_att)
        np.testing.assert_array_equal(ch.result.flags, one.result.flags)
        np.testing.assert_array_equal(ch.result.P_final, one.result.P_final)


def test_saturation_detected_on_a_clipped_rail_not_on_a_quantised_peak():
    from attlog.estimation.logstats import saturation_levels

    t = np.arange(0, 20, 0.01)
    w = np.column_stack([8 * np.sin(t), 0.2 * np.sin(2 * t), np.zeros_like(t)])
    clipped = w.copy()
    clipped[:, 0] = np.clip(clipped[:, 0], -4.0, 4.0)  # a ±4 rad/s gyro turned at 8 rad/s
    quantised = np.round(w / 0.03) * 0.03  # a coarse ADC, never clipped
    assert saturation_levels(clipped)[0] == pytest.approx(4.0, rel=1e-5)
    assert np.all(np.isinf(saturation_levels(clipped)[1:]))
    assert np.all(np.isinf(saturation_levels(quantised)))


def _disturbed_flight():
    """A minute of the paper flight with every path of the filter in it (with the tight gates of
    _GATED): a gyro axis clipped at 70 °/s, a non-finite gyro and accelerometer sample, a 0.6 s
    gap, an accelerometer reading 25 % high for 3 s (gated), the field turned 15° about the body
    z for 6 s (heading rejected, then re-acquired, turned on the rotation itself), tilted 8° towards it for 3 s (dip
    check) and 30 % stronger for 9 s while the body turns (norm check, then learnt)."""
    from attlog.simulation import simulate
    from attlog.types import ImuSamples, MagSamples

    log = simulate("paper-flight", duration=60.0, seed=4).log
    t, w, f = log.imu.t.copy(), log.imu.omega_b.copy(), log.imu.f_b.copy()
    w[:, 0] = np.clip(w[:, 0], -np.radians(70.0), np.radians(70.0))
    w[2500, 1] = np.nan
    f[2600, 2] = np.nan
    f[(t > 30.0) & (t < 33.0)] *= 1.25
    keep = np.ones(t.shape[0], dtype=bool)
    keep[3500:3560] = False
    tm, m = log.mag.t, log.mag.m_b.copy()
    turned = (tm > 40.0) & (tm < 46.0)
    c, s = np.cos(np.radians(15.0)), np.sin(np.radians(15.0))
    m[turned] = m[turned] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    tilted = (tm > 50.0) & (tm < 53.0)
    c, s = np.cos(np.radians(8.0)), np.sin(np.radians(8.0))
    m[tilted] = m[tilted] @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]).T
    m[(tm > 20.0) & (tm < 29.0)] *= 1.3  # a stronger field for 9 s while the body turns: learnt
    return ImuSamples(t[keep], w[keep], f[keep]), MagSamples(tm, m)


#: Gates tight enough to be crossed on a short flight, by corrections small enough (a few
#: degrees) that the norm update after a re-acquisition stays well conditioned: after a 25°
#: correction its S is 1e-9 out of a P of 0.2 rad², and two summation orders differ by 1e-8.
_GATED = dict(tilt_gate_deg=1.0, heading_gate_deg=3.0, reacquire_s=3.0, heading_reacquire_s=4.0, new_field_s=3.0,
              init_tilt_sigma_deg=0.2, gap_rate_dps=3.0, mag_delay_s=0.0, tilt_noise_deg_rthz=1.0,
              heading_noise_deg_rthz=4.0)


@pytest.mark.parametrize("model", ["quaternion", "decoupled"])
def test_kernel_matches_the_dense_reference_over_a_flight(model):
    """The compiled loop and the plain-numpy reference filter (tests/ekf_reference.py: dense
    F P Fᵀ + Q, textbook Joseph updates, the measurement models with their trigonometry, the
    low-pass, the accelerometer and innovation gates, re-acquisition, gaps, saturation) agree
    to a few 1e-12 in state and covariance at every sample, flag for flag, for each measurement model
    with the gates on; the start is 3° off in tilt (rejected, then re-acquired at rest)."""
    from attlog.estimation.config import EkfConfig
    from attlog.estimation.ekf import kernel_inputs
    from attlog.estimation.initialisation import initialise
    from attlog.types import (
        FLAG_BAD_DT,
        FLAG_GATED,
        FLAG_HEADING_REJECTED,
        FLAG_MAG_DISTURBED,
        FLAG_MAG_USED,
        FLAG_NEW_FIELD,
        FLAG_REACQUIRED,
        FLAG_SATURATED,
        FLAG_SKIPPED,
        FLAG_TILT_REJECTED,
    )

    from ekf_reference import quat_mul, reference_run, rotation

    imu, mag = _disturbed_flight()
    extra = dict(measurement_model="quaternion", accel_lowpass_s=0.0) if model == "quaternion" else {}
    cfg = EkfConfig(**_GATED, **extra)
    init = initialise(imu, mag, cfg)
    inputs, settings = kernel_inputs(imu, mag, cfg, init)
    x0 = init.x0.copy()
    x0[:4] = quat_mul(rotation(np.radians([3.0, 0.0, 0.0])), x0[:4])
    n = len(imu)
    state = kernel_state(x0, init.P0)
    out = KernelOutputs.allocate(n, np.empty((n, 10, 10)))
    run_kernel(state, settings, imu.t, imu.omega_b, imu.f_b, inputs.meas_q, inputs.m_dir, inputs.code, out)
    ref_x, ref_P, ref_sigma, ref_flags, ref_nis, ref_rtilt = reference_run(
        imu.t, imu.omega_b, imu.f_b, inputs.meas_q, inputs.m_dir, inputs.code, x0, init.P0, settings.params,
        settings.calibrate, settings.model.code, settings.world_axes, settings.m_ref_h)
    np.testing.assert_array_equal(out.flags, ref_flags)
    for bit in (FLAG_BAD_DT, FLAG_GATED, FLAG_HEADING_REJECTED, FLAG_MAG_USED, FLAG_REACQUIRED, FLAG_SATURATED,
                FLAG_SKIPPED, FLAG_TILT_REJECTED, FLAG_MAG_DISTURBED, FLAG_NEW_FIELD):
        assert np.any(out.flags & bit), bit  # every path was taken
    np.testing.assert_allclose(out.x, ref_x, atol=5e-12, rtol=0)
    np.testing.assert_allclose(out.P, ref_P, atol=1e-12, rtol=0)
    np.testing.assert_allclose(out.sigma, ref_sigma, atol=1e-12, rtol=1e-9)
    np.testing.assert_allclose(out.nis, ref_nis, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out.rtilt, ref_rtilt, rtol=1e-12, atol=0)


@pytest.mark.parametrize("name", list(MODELS))
def test_every_registered_model_has_its_own_code_and_kernel_branch(name):
    """Each name in measurement_models.MODELS has a code of its own, and the kernel's branch for
    it corrects the state on a simulated flight (a code without a branch makes no update)."""
    from attlog.estimation.config import EkfConfig
    from attlog.estimation.ekf import run_ekf
    from attlog.simulation import simulate
    from attlog.types import FLAG_MAG_USED

    assert len({m.code for m in MODELS.values()}) == len(MODELS)
    model = MODELS[name]
    cfg = EkfConfig(measurement_model=name, **({"accel_lowpass_s": 0.0} if model.raw_accel_only else {}))
    log = simulate("paper-flight", duration=60.0, seed=2).log
    run = run_ekf(log.imu, log.mag, cfg)
    used = run.result.flags & FLAG_MAG_USED != 0
    assert used.mean() > 0.1
    assert np.isfinite(run.nis[used]).all()


def test_scale_bound_is_the_constrained_estimate():
    """bound_scales puts a scale factor beyond 1 ± bound on the bound and moves the states
    correlated with it as the estimate nearest to x in P⁻¹'s metric with that scale factor on
    the bound does (Lagrange: x + P e_i (d − s_i)/P_ii): the compiled helper equals the
    reference, no direction along the constraint lowers that distance, and P is untouched;
    factors within the bound are left alone."""
    from ekf_reference import reference_bound_scales

    rng = np.random.default_rng(8)
    for _ in range(20):
        x = random_state(rng)
        x[7:10] = [1.0 + rng.uniform(0.06, 0.2), 1.0 - rng.uniform(0.0, 0.04), 1.0]  # one out, two in
        A = rng.normal(size=(10, 10)) * 0.05
        P = A @ A.T + np.eye(10) * 1e-4
        P[7, 8:10] = P[8:10, 7] = 0.0  # the projection of s_x leaves s_y and s_z as they are
        P0 = P.copy()
        xk = x.copy()
        kern.bound_scales(xk, P, 0.05)
        np.testing.assert_array_equal(P, P0)
        np.testing.assert_allclose(xk, reference_bound_scales(x, P0, 0.05), atol=1e-15, rtol=0)
        assert xk[7] == 1.05 and xk[8] == x[8] and xk[9] == x[9]
        # optimality: the gradient P⁻¹ (x' − x) of the distance is normal to the constraint
        # s_x = 1.05, i.e. along e_x alone, so no direction along it lowers the distance
        grad = np.linalg.solve(P0, xk - x)
        assert np.all(np.abs(np.delete(grad, 7)) <= 1e-8 * abs(grad[7])), grad
        assert np.abs(xk - x).max() > abs(xk[7] - x[7]) * 1e-3  # other states did move
    inside = random_state(rng)
    inside[7:10] = [1.01, 0.97, 1.049]
    kept = inside.copy()
    kern.bound_scales(kept, np.eye(10), 0.05)
    np.testing.assert_array_equal(kept, inside)


def test_scale_factors_stay_within_their_bound_where_the_paper_model_runs_away(simulated):
    """The paper's model (quaternion measurement, raw accelerometer, no gates or field checks)
    with a magnet fixed 4 cm from the sensor lets a scale factor run away (by ~50 %); with
    scale_bound = 0.05 none leaves 1 ± 5 %, at any sample, and the attitude is no worse."""
    from attlog.estimation.ekf import run_ekf
    from attlog.estimation.presets import preset_config
    from attlog.metrics import attitude_errors_deg

    flight = simulated("magnet-attached-4cm", duration=120.0, seed=21)
    dec = flight.log.meta.extra["declination_deg"]
    runs = {b: run_ekf(flight.log.imu, flight.log.mag, preset_config("paper").updated(declination_deg=dec,
                                                                                        scale_bound=b))
            for b in (np.inf, 0.05)}
    free = np.abs(runs[np.inf].result.scale_b - 1.0).max()
    bounded = np.abs(runs[0.05].result.scale_b - 1.0).max()
    assert free > 0.05 and bounded <= 0.05 + 1e-12, (free, bounded)
    err = {b: np.sqrt(np.nanmean(attitude_errors_deg(r.result.q_nb, flight.truth.q_nb)[0] ** 2))
           for b, r in runs.items()}
    assert err[0.05] <= err[np.inf] * 1.05, err
