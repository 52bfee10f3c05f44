"""The paper's Fig. 7 and Fig. 8 scenarios and the physics the figures show; make_paper_figures.

Numbers measured on the figures' runs (120 s, seed 0), with both the `paper` preset and the
defaults: wrong-bias — gyro-only error 134° by t = 60 s, median 146° after; EKF ≤ 2.9° over
the whole run (convergence in the first seconds), ≤ 0.8° after 30 s; bias error 2.69 °/s at
the start, ≤ 0.17 °/s after 20 s, ≤ 0.03 °/s after 60 s. inertial-accel — accel+mag tilt
error ≥ 11.8° (median 14.2°) during the acceleration and ≥ 28.9° (median 29.6°) in the turn;
EKF tilt error ≤ 0.30° there; gate flags on 100 % of the magnetometer samples away from the
ramps, none outside the two segments.
"""
from __future__ import annotations

import struct

import numpy as np
import pytest

from attlog.conventions import STANDARD_GRAVITY
from attlog.estimation.config import EkfConfig
from attlog.errors import ConfigError
from attlog.geometry.euler import quat_to_euler
from attlog.paper_figures import (
    FIGURE_NAMES,
    default_sample_dir,
    inertial_accel_run,
    load_paper_flight,
    make_paper_figures,
    paper_flight_runs,
    wrong_bias_run,
)
from attlog.pipeline import estimate
from attlog.simulation import SCENARIOS, simulate
from attlog.simulation.trajectory import TURN_BANK_DEG, WRONG_BIAS_GYRO_BIAS_DPS
from attlog.types import FLAG_GATED

G = STANDARD_GRAVITY
PRESETS = ("paper", "default")


# ----------------------------------------------------------------------------- scenarios


def test_scenarios_registered_and_deterministic():
    assert "wrong-bias" in SCENARIOS and "inertial-accel" in SCENARIOS
    for name in ("wrong-bias", "inertial-accel"):
        a, b = simulate(name, duration=60.0, seed=4), simulate(name, duration=60.0, seed=4)
        np.testing.assert_array_equal(a.log.imu.omega_b, b.log.imu.omega_b)
        np.testing.assert_array_equal(a.log.imu.f_b, b.log.imu.f_b)
        np.testing.assert_array_equal(a.log.mag.m_b, b.log.mag.m_b)
        np.testing.assert_array_equal(a.truth.q_nb, b.truth.q_nb)
    with pytest.raises(ConfigError, match="30"):
        simulate("wrong-bias", duration=20.0)
    with pytest.raises(ConfigError, match="60"):
        simulate("inertial-accel", duration=50.0)


def test_wrong_bias_scenario():
    f = simulate("wrong-bias", duration=120.0, seed=0)
    tr = f.truth
    np.testing.assert_allclose(np.degrees(tr.bias_b[0]), WRONG_BIAS_GYRO_BIAS_DPS)
    assert np.abs(np.degrees(tr.bias_b - tr.bias_b[0])).max() < 0.1  # only the small random walk
    assert tr.segments["startup"] == (0.0, 0.5)
    assert 0.5 <= tr.segments["manoeuvres"][0] and tr.segments["manoeuvres"][1] <= 118.0
    assert np.all(tr.accel_b == 0.0)
    # the start-up is too short for the EKF's still detector: the filter starts with zero biases
    est = estimate(f.log, EkfConfig())
    assert est.ekf.init.still is None
    np.testing.assert_array_equal(est.ekf.init.x0[4:7], 0.0)


@pytest.mark.parametrize("duration", [60.0, 120.0, 300.0])
def test_inertial_accel_scenario(duration):
    f = simulate("inertial-accel", duration=duration, seed=0, noise=0.0)
    tr = f.truth
    seg = tr.segments
    assert list(seg) == ["still", "manoeuvres_1", "inertial_accel", "turn", "manoeuvres_2"]
    assert seg["still"][1] >= 10.0
    assert seg["still"][1] <= seg["manoeuvres_1"][0] < seg["manoeuvres_1"][1] < seg["inertial_accel"][0]
    assert seg["inertial_accel"][1] < seg["turn"][0] < seg["turn"][1] < seg["manoeuvres_2"][0]
    assert seg["manoeuvres_2"][1] <= duration
    assert seg["inertial_accel"][1] - seg["inertial_accel"][0] >= 8.0
    assert seg["turn"][1] - seg["turn"][0] >= 10.0
    fb = f.log.imu.f_b
    fn = np.linalg.norm(fb, axis=1)
    eul = np.degrees(quat_to_euler(tr.q_nb))
    inside_any = np.zeros(tr.t.shape, bool)
    for name, ramp in (("inertial_accel", 0.5), ("turn", 1.0)):
        a, b = seg[name]
        inside = (tr.t > a) & (tr.t < b)
        core = (tr.t > a + ramp) & (tr.t < b - ramp)
        inside_any |= inside
        assert np.all(np.linalg.norm(tr.accel_b[inside], axis=1) > 0)
        assert np.all(np.abs(fn[core] - G) > 1.0)  # far outside the paper's 0.5 m/s² gate
        if name == "inertial_accel":  # level, 3 forward + 2 up: ‖f‖ ≈ 12.2
            np.testing.assert_allclose(fn[core], np.hypot(3.0, G + 2.0), rtol=1e-6)
            assert np.abs(eul[inside, :2]).max() < 1e-3
        else:  # coordinated: f along body z, ‖f‖ = g / cos φ, at 30° bank, turning ~13 °/s
            np.testing.assert_allclose(fn[core], G / np.cos(np.radians(TURN_BANK_DEG)), rtol=1e-6)
            assert np.abs(fb[core, :2]).max() < 1e-5
            np.testing.assert_allclose(eul[core, 0], TURN_BANK_DEG, atol=1e-4)
            yaw = np.unwrap(np.radians(eul[core, 2]))
            rate = np.degrees(np.diff(yaw) / np.diff(tr.t[core]))
            np.testing.assert_allclose(rate, np.degrees(G * np.tan(np.radians(30.0)) / 25.0), rtol=1e-3)
    assert np.all(tr.accel_b[~inside_any] == 0.0)
    np.testing.assert_allclose(fn[~inside_any], G, rtol=1e-12)  # pure rotation elsewhere


# ----------------------------------------------------------------------------- Fig. 7 physics


def _is_paper(run) -> bool:
    return run.estimate.config.measurement_model == "quaternion"


@pytest.fixture(scope="module", params=PRESETS)
def wrong_bias(request):
    return wrong_bias_run(preset=request.param)


def test_fig7_gyro_only_drifts_ekf_holds(wrong_bias):
    run = wrong_bias
    t = run.estimate.ekf.result.t
    gyro = run.errors(run.estimate.gyro)[0]
    ekf = run.errors(run.ekf)[0]
    # gyro integration with the ~2 °/s bias error: 134° off by t = 60 s, ~146° median after
    assert gyro[t <= 60.0].max() > 100.0
    assert np.median(gyro[t > 60.0]) > 90.0
    assert gyro[t <= 5.0].max() < 20.0  # it starts right and drifts away
    # the EKF holds: ≤ 2.9° while the bias converges in the first seconds, ≤ 0.8° after 30 s
    # (paper). The default weighs the magnetometer 2× less (heading noise 4 °/√Hz, for real
    # fields that are not uniform), so its heading takes longer to pull back: 7.9°, 4.3° after
    # 30 s, 3.0° RMS measured
    limits = (4.0, 1.5, 1.2) if _is_paper(run) else (10.0, 5.5, 3.5)
    assert ekf.max() < limits[0]
    assert ekf[t > 30.0].max() < limits[1]
    assert np.sqrt(np.mean(ekf**2)) < limits[2]


def test_fig7_ekf_bias_converges_from_wrong_start(wrong_bias):
    run = wrong_bias
    r = run.estimate.ekf.result
    err = np.degrees(np.linalg.norm(r.bias_b - run.truth.bias_b, axis=1))
    np.testing.assert_allclose(err[0], np.linalg.norm(WRONG_BIAS_GYRO_BIAS_DPS), rtol=0.01)  # 2.69 °/s
    assert err[r.t > 20.0].max() < 0.4  # measured 0.17
    assert err[r.t > 60.0].max() < (0.1 if _is_paper(run) else 0.15)  # measured 0.03 / 0.12
    assert err[-1] < 0.05 * err[0]
    # shrinking over the run: each quarter's mean error below the previous one's
    q = [err[(r.t >= a) & (r.t < a + 30.0)].mean() for a in (0.0, 30.0, 60.0, 90.0)]
    assert q[0] > q[1] > q[2] and q[3] < q[1]


# ----------------------------------------------------------------------------- Fig. 8 physics


@pytest.fixture(scope="module", params=PRESETS)
def inertial(request):
    return inertial_accel_run(preset=request.param)


@pytest.mark.parametrize("segment, ramp, am_min, am_median", [("inertial_accel", 0.5, 10.0, 12.0),
                                                              ("turn", 1.0, 25.0, 27.0)])
def test_fig8_accel_mag_corrupted_ekf_not(inertial, segment, ramp, am_min, am_median):
    run = inertial
    est = run.estimate
    a, b = run.truth.segments[segment]
    am = est.accel_mag
    am_tilt = run.errors(am)[2]
    core = (am.t > a + ramp) & (am.t < b - ramp)
    # accel+mag takes f_b for g_b: 14° (acceleration) / 30° (turn) of tilt error
    assert am_tilt[core].min() > am_min
    assert np.median(am_tilt[core]) > am_median
    ekf = run.ekf
    ekf_tilt = run.errors(ekf)[2]
    during = (ekf.t > a) & (ekf.t < b + 10.0)
    assert ekf_tilt[during].max() < 1.0  # measured 0.30°
    # the gate flags cover the segment (default: once the second-order 2 × 1.5 s low-pass has
    # seen the sustained acceleration, 3 s in; before that its tilt noise grows with |‖f̄‖ − g|)
    meas = est.ekf.measurements
    gated = (est.ekf.result.flags[meas.imu_index] & FLAG_GATED) > 0
    onset = ramp if _is_paper(run) else max(ramp, 3.0)
    assert np.all(gated[(meas.t > a + onset) & (meas.t < b - ramp)])
    assert gated[(meas.t > a) & (meas.t < b)].mean() > (0.95 if _is_paper(run) else 0.85)  # 0.90 measured


def test_fig8_gate_only_where_accelerating(inertial):
    run = inertial
    meas = run.estimate.ekf.measurements
    gated = (run.estimate.ekf.result.flags[meas.imu_index] & FLAG_GATED) > 0
    inside = np.zeros(meas.t.shape, bool)
    for name in ("inertial_accel", "turn"):
        a, b = run.truth.segments[name]
        inside |= (meas.t > a) & (meas.t < b)
    assert not gated[~inside].any()
    assert run.errors(run.ekf)[2].max() < 1.5  # measured 0.72° over the whole run


# ----------------------------------------------------------------------------- Fig. 5/6 and the call


def test_paper_flight_sample_and_its_simulation_agree(tmp_path):
    samples = default_sample_dir()
    if samples is None or not (samples / "flight.bin").is_file():
        pytest.skip("no shipped sample logs")
    log, truth, source = load_paper_flight(samples)
    assert source.endswith("flight.bin")
    log2, truth2, source2 = load_paper_flight(tmp_path)  # nothing there: make_samples.sh's call
    assert source2.startswith("simulate:paper-flight")
    np.testing.assert_array_equal(log.imu.t, log2.imu.t)
    np.testing.assert_array_equal(log.imu.omega_b, log2.imu.omega_b)
    np.testing.assert_array_equal(log.mag.m_b, log2.mag.m_b)
    np.testing.assert_allclose(truth.q_nb, truth2.q_nb, atol=1e-9)


def test_fig5_without_online_calibration_fig6_with():
    fig5, fig6 = paper_flight_runs()
    assert fig5.estimate.config.online_calibration is False
    assert fig6.estimate.config.online_calibration is True
    assert fig5.estimate.config.measurement_model == "quaternion"  # the paper preset
    e5 = fig5.errors(fig5.ekf)[0]
    e6 = fig6.errors(fig6.ekf)[0]
    g = fig5.errors(fig5.estimate.gyro)[0]
    assert np.sqrt(np.mean(e6**2)) < np.sqrt(np.mean(e5**2)) < 3.0  # 0.96° and 1.98° measured
    assert e5.max() < g.max()


def _png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    assert data.endswith(b"IEND\xaeB`\x82")
    return struct.unpack(">II", data[16:24])


def test_make_paper_figures_writes_four_pngs(tmp_path):
    paths = make_paper_figures(tmp_path / "figs")  # its render time: benchmarks/bench_paper.py
    assert [p.name for p in paths] == [f"{n}.png" for n in FIGURE_NAMES]
    for p in paths:
        assert p.parent == tmp_path / "figs"
        w, h = _png_size(p)
        assert w >= 800 and h >= 600
        assert p.stat().st_size > 20_000
    assert sorted(x.name for x in (tmp_path / "figs").iterdir()) == sorted(p.name for p in paths)  # no temp files


def test_make_paper_figures_bad_format(tmp_path):
    with pytest.raises(ValueError, match="png"):
        make_paper_figures(tmp_path, fmt="jpg")
    assert not any(tmp_path.iterdir())


def test_cli_figures_writes_the_four_figures(tmp_path):
    from typer.testing import CliRunner

    from attlog.cli import app

    res = CliRunner().invoke(app, ["figures", "--out", str(tmp_path / "f"), "--plot-format", "svg"])
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in (tmp_path / "f").iterdir())
    assert names == ["fig5_attitude.svg", "fig6_gyro_calibration.svg", "fig7_wrong_bias.svg", "fig8_inertial_accel.svg"]
    assert CliRunner().invoke(app, ["figures", "--out", str(tmp_path), "--preset", "best"]).exit_code == 2
