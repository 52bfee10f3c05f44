"""RTS smoother: on simulated truth it beats the forward filter, its σ never exceeds the forward σ."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.estimation.ekf import run_ekf
from attlog.geometry.quaternion import quat_angle
from attlog.estimation.smoother import smooth
from attlog.simulation import DEFAULT_DECLINATION_DEG


@pytest.fixture(scope="module")
def flight(simulated):
    return simulated("paper-flight", duration=120.0, seed=3)


@pytest.mark.parametrize("calibrate", [True, False])
def test_smoother_beats_forward_on_truth(flight, calibrate):
    # measurements trusted as this simulator's sensors deserve, so that 120 s teach the scale
    cfg = EkfConfig(declination_deg=DEFAULT_DECLINATION_DEG, online_calibration=calibrate, tilt_noise_deg_rthz=1.0,
                    heading_noise_deg_rthz=4.0)
    run = run_ekf(flight.log.imu, flight.log.mag, cfg, store_covariance=True)
    sm = smooth(flight.log.imu, run, cfg)
    err_f = np.degrees(quat_angle(run.result.q_nb, flight.truth.q_nb))
    err_s = np.degrees(quat_angle(sm.q_nb, flight.truth.q_nb))
    # with the scale errors left uncalibrated the model is wrong and smoothing helps less
    gain = 0.8 if calibrate else 1.0
    assert np.sqrt(np.mean(err_s**2)) < gain * np.sqrt(np.mean(err_f**2))
    assert np.all(sm.sigma_att <= run.result.sigma_att * (1 + 1e-9) + 1e-12)
    # the last sample is the forward estimate
    np.testing.assert_allclose(sm.q_nb[-1], run.result.q_nb[-1], atol=1e-12)
    assert np.all(np.isfinite(sm.q_nb))
    if calibrate:
        # the smoothed scale factors know, from the start, what the whole flight taught the filter
        err_f = np.abs(run.result.scale_b - flight.truth.scale_b).mean()
        err_s = np.abs(sm.scale_b - flight.truth.scale_b).mean()
        assert err_s < 0.5 * err_f


def test_smoother_needs_stored_covariances(flight):
    cfg = EkfConfig()
    run = run_ekf(flight.log.imu, flight.log.mag, cfg)
    with pytest.raises(ValueError):
        smooth(flight.log.imu, run, cfg)


def test_smoother_over_skipped_samples_in_relative_mode(flight):
    from dataclasses import replace

    from attlog.types import ImuSamples

    imu = flight.log.imu
    w = imu.omega_b.copy()
    w[0] = np.nan  # the first step is never propagated
    w[500:505] = np.nan
    log = replace(flight.log, imu=ImuSamples(imu.t, w, imu.f_b))
    cfg = EkfConfig(init="relative")
    run = run_ekf(log.imu, log.mag, cfg, store_covariance=True)
    sm = smooth(log.imu, run, cfg)
    assert np.all(np.isfinite(sm.q_nb)) and np.all(np.isfinite(sm.sigma_att))
    # where the forward pass held still, the smoothed state is carried back unchanged
    # (samples 500–504 are skipped, so the steps into 500…504 did not move: rows 499–504 agree)
    np.testing.assert_array_equal(sm.q_nb[499:505], np.broadcast_to(sm.q_nb[504], (6, 4)))
    np.testing.assert_allclose(sm.x_final, run.x_post[-1])


def _reference_rts(omega, x_post, P_post, prop, params, calibrate, E):
    """The RTS recursion written densely (numpy inverse and products), the prediction rebuilt
    with the forward pass's own functions: what the compiled pass must equal."""
    from attlog.estimation._ekf_kernel import inflate_attitude, propagate_covariance
    from attlog.estimation.ekf_model import measurement_basis, predict_blocks

    n, act = x_post.shape[0], (10 if calibrate else 4)
    sym = [np.triu(P) + np.triu(P, 1).T for P in P_post]
    xs, Ps = x_post[-1].copy(), sym[-1].copy()
    out = np.empty_like(x_post)
    out[-1] = xs
    for k in range(n - 2, -1, -1):
        xk, Pk = x_post[k], sym[k]
        dt, gap = prop[k + 1]
        F = np.eye(10)
        P_pred = Pk.copy()
        x_pred = xk.copy()
        if dt > 0:
            A, G, w, dq, jac = np.empty((4, 4)), np.empty((4, 3)), np.empty(3), np.empty(4), np.empty((4, 3))
            predict_blocks(xk, omega[k + 1], dt, x_pred, A, G, w, dq, jac)
            propagate_covariance(P_pred, A, G, x_pred, w, dt, params, calibrate, np.empty((4, 10)), np.empty((4, 6)),
                                 omega[k + 1])
            F[:4, :4] = A
            F[:4, 4:7] = -G / xk[7:10]
            F[:4, 7:10] = -G * w / xk[7:10]
        elif gap > 0:
            basis = np.empty((4, 4))
            measurement_basis(xk[:4], E, basis)
            inflate_attitude(P_pred, basis[0:3], gap)
        else:
            out[k] = xs
            continue
        C = Pk[:act, :act] @ F[:act, :act].T @ np.linalg.inv(P_pred[:act, :act])
        new_x = xk.copy()
        new_x[:act] += C @ (xs[:act] - x_pred[:act])
        new_P = Pk.copy()
        new_P[:act, :act] += C @ (Ps[:act, :act] - P_pred[:act, :act]) @ C.T
        xs, Ps = new_x, new_P
        out[k] = xs
    return out


@pytest.mark.parametrize("calibrate", [True, False])
def test_compiled_backward_pass_equals_the_dense_recursion(flight, calibrate):
    """Over 1500 samples with a skipped sample and a gap: the compiled pass (structured
    products, Cholesky solve, chunk by chunk) against the recursion written densely."""
    from dataclasses import replace

    from attlog.estimation._rts_kernel import rts_loop
    from attlog.types import ImuSamples

    imu = flight.log.imu
    n = 1500
    w = imu.omega_b[2000:2000 + n].copy()
    w[700] = np.nan
    t = imu.t[2000:2000 + n].copy()
    t[1100:] += 2.0  # a gap
    log = replace(flight.log, imu=ImuSamples(t, w, imu.f_b[2000:2000 + n]), mag=None)
    cfg = EkfConfig(online_calibration=calibrate)
    run = run_ekf(log.imu, None, cfg, store_covariance=True)
    assert run.prop[1100, 1] > 0 and run.prop[701, 0] > 0.015  # the gap and the step over the skipped sample
    ref = _reference_rts(log.imu.omega_b, run.x_post, run.P_post, run.prop, run.params, calibrate, run.init.world_axes)
    x_s, P_s = np.empty(10), np.empty((10, 10))
    got = np.empty((n, 10))
    for a, b in ((1000, n), (0, 1000)):  # two chunks, from the end
        rts_loop(log.imu.omega_b[a:b + 1], run.x_post[a:b], run.P_post[a:b], run.prop[a:b + 1], run.params, calibrate,
                 run.init.world_axes, x_s, P_s, got[a:b], np.empty((b - a, 9)))
    # the q block's P⁻ is ill-conditioned (norm direction ~1e-10 against attitude ~1e-4, its
    # correlation with the rest removed before each norm observation): the two solves agree to
    # ~1e-6 there, far below the > 1e-4 the pass moves the states by
    np.testing.assert_allclose(got, ref, rtol=0, atol=2e-6)
    assert np.abs(got - run.x_post).max() > 1e-4  # the pass did move the states


def test_pivoted_solve_against_numpy():
    """lu_solve (the smoother's fallback when P⁻ is not numerically positive definite) on the
    leading block: a symmetric indefinite matrix against numpy.linalg.solve, an SPD one with a
    known answer, and a singular one refused."""
    from attlog.estimation._rts_kernel import cholesky_solve, lu_solve

    S = np.zeros((10, 10))
    S[:4, :4] = [[0.0, 2.0, 1.0, 0.5], [2.0, -1.0, 0.0, 3.0], [1.0, 0.0, 4.0, -2.0], [0.5, 3.0, -2.0, 0.0]]
    assert np.linalg.eigvalsh(S[:4, :4]).min() < 0 < np.linalg.eigvalsh(S[:4, :4]).max()  # indefinite
    B = np.zeros((10, 10))
    B[:4, :4] = np.arange(16.0).reshape(4, 4) - 5.0
    want = np.linalg.solve(S[:4, :4], B[:4, :4])
    assert not cholesky_solve(S, B.copy(), 4, np.empty((10, 10)))  # the zero first pivot needs a row swap
    S_before = S.copy()
    assert lu_solve(S, B, 4, np.empty((10, 10)))
    np.testing.assert_allclose(B[:4, :4], want, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(S, S_before)  # S itself is left alone

    spd = np.array([[4.0, 2.0, 0.0], [2.0, 5.0, 1.0], [0.0, 1.0, 3.0]])
    x = np.array([[2.0, 4.0, 8.0], [-1.0, 11.0, 5.0], [5.0, 5.0, 3.0]])  # spd @ [[1, 0, 2], [-1, 2, 0], [2, 1, 1]]
    assert lu_solve(spd, x, 3, np.empty((3, 3)))
    np.testing.assert_allclose(x, [[1.0, 0.0, 2.0], [-1.0, 2.0, 0.0], [2.0, 1.0, 1.0]], rtol=0, atol=1e-14)

    singular = np.array([[1.0, 2.0], [2.0, 4.0]])
    assert not lu_solve(singular, np.eye(2), 2, np.empty((2, 2)))


def test_backward_pass_over_an_indefinite_prediction_equals_the_dense_recursion(flight):
    """A stored P⁺ made symmetric indefinite (its norm-direction eigenvalue negative) before a gap:
    P⁻ is not positive definite, the Cholesky solve fails and the pivoted one is used, and the
    compiled pass still equals the recursion written densely (numpy's inverse)."""
    from dataclasses import replace

    from attlog.estimation._ekf_kernel import inflate_attitude
    from attlog.estimation._rts_kernel import cholesky_solve
    from attlog.estimation.ekf_model import measurement_basis
    from attlog.estimation.smoother import run_rts
    from attlog.types import ImuSamples

    imu = flight.log.imu
    n, k = 400, 299
    t = imu.t[2000:2000 + n].copy()
    t[k + 1:] += 2.0  # a gap after row k: P⁻(k+1) = P⁺(k) + the gap's attitude variance
    log = replace(flight.log, imu=ImuSamples(t, imu.omega_b[2000:2000 + n].copy(), imu.f_b[2000:2000 + n]), mag=None)
    cfg = EkfConfig(online_calibration=False)
    run = run_ekf(log.imu, None, cfg, store_covariance=True)
    assert run.prop[k + 1, 0] == 0 and run.prop[k + 1, 1] > 0
    P_post = run.P_post.copy()
    P = np.triu(P_post[k]) + np.triu(P_post[k], 1).T
    lam, V = np.linalg.eigh(P[:4, :4])
    lam[0] = -lam[1:].mean()  # the (tiny) norm-direction variance made negative: indefinite, well conditioned
    P[:4, :4] = (V * lam) @ V.T
    P_post[k] = P
    basis = np.empty((4, 4))
    measurement_basis(run.x_post[k, :4], run.init.world_axes, basis)
    P_pred = P.copy()
    inflate_attitude(P_pred, basis[0:3], run.prop[k + 1, 1])
    assert np.linalg.eigvalsh(P_pred[:4, :4]).min() < 0  # (only the q block is smoothed without calibration)
    assert not cholesky_solve(P_pred, np.eye(10), 4, np.empty((10, 10)))
    ref = _reference_rts(log.imu.omega_b, run.x_post, P_post, run.prop, run.params, False, run.init.world_axes)
    got = np.empty((n, 10))
    run_rts(log.imu.omega_b, run.x_post, P_post, run.prop, run.params, False, run.init.world_axes, np.empty(10),
            np.empty((10, 10)), got, np.empty((n, 9)))
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-7)
