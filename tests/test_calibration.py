"""`attlog calibrate` on simulated logs with known truth: still periods, gyro bias and scale,
accelerometer and magnetometer fits, Allan noise terms, refusals, the top-level function."""
from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from attlog.calibration.accel import calibrate_accel
from attlog.calibration.calibrate import calibrate
from attlog.calibration.calfile import apply_calibration
from attlog.calibration.gyro import calibrate_gyro
from attlog.calibration.mag import FitError, Site, calibrate_mag, field_at_site, fit_ellipsoid, fit_sphere
from attlog.calibration.noise import allan_deviation, analyse_noise
from attlog.calibration.still_periods import detect_still_periods
from attlog.conventions import STANDARD_GRAVITY
from attlog.errors import CalibrationError, ConfigError
from attlog.simulation import simulate
from attlog.simulation.trajectory import MAG_SWEEP_HARD_IRON_UT, SIX_POSITION_ACCEL_BIAS
from uncalibrated_device import DEVICE


@pytest.fixture(scope="module")
def six():
    return simulate("six-position", duration=150.0, seed=11, sensors=DEVICE)


@pytest.fixture(scope="module")
def sweep():
    return simulate("mag-sweep", duration=120.0, seed=11, sensors=DEVICE)


@pytest.fixture(scope="module")
def static():
    return simulate("static", duration=600.0, seed=11, sensors=DEVICE)


def still_of(flight):
    imu = flight.log.imu
    return detect_still_periods(imu.t, imu.omega_b, imu.f_b)


def sympolar(a: np.ndarray) -> np.ndarray:
    """The symmetric factor P of the polar decomposition a = U P."""
    _, s, vt = np.linalg.svd(a)
    return vt.T @ np.diag(s) @ vt


# ----------------------------------------------------------------------------- still periods


def test_still_periods_match_the_schedule(six):
    still = still_of(six)
    segs = six.truth.segments
    rests = [v for k, v in segs.items() if not k.startswith("turn")]
    assert len(still) == len(rests) == 16
    for s, (a, b) in zip(still, rests):
        assert a <= s.t_start and s.t_end <= b  # inside the truth's rest
        assert s.duration > 0.7 * (b - a)  # and most of it
    # nothing during the transitions and turns: true rates stay below 0.1 °/s inside periods
    for s in still:
        sl = slice(s.period.start, s.period.stop)
        true_rate = (six.log.imu.omega_b[sl] - six.truth.bias_b[sl]) / six.truth.scale_b[sl]
        assert np.degrees(np.abs(true_rate.mean(axis=0))).max() < 0.1


def test_no_still_period_in_a_sweep_after_its_start(sweep):
    still = still_of(sweep)
    assert len(still) == 1 and still[0].t_end <= 8.0 + 1e-9  # the 5 s still start (+ level first station)


def test_still_detection_rejects_slow_turn():
    # A steady 5 °/s turn about z: small spread, but the mean rate is far from the bias.
    t = np.arange(0, 60, 0.01)
    rng = np.random.default_rng(0)
    w = np.zeros((t.size, 3)) + rng.normal(0, 0.002, (t.size, 3))
    w[t > 30, 2] += np.radians(5.0)
    f = np.tile([0.0, 0.0, -STANDARD_GRAVITY], (t.size, 1)) + rng.normal(0, 0.02, (t.size, 3))
    still = detect_still_periods(t, w, f)
    assert len(still) == 1 and still[0].t_end < 30.0


# ----------------------------------------------------------------------------- gyro


def test_gyro_bias_within_3_sigma(six, static):
    for flight in (six, static):
        still = still_of(flight)
        g = calibrate_gyro([("sim", flight.log.imu.t, flight.log.imu.omega_b, still)])
        idx = np.concatenate([np.arange(s.period.start, s.period.stop) for s in still])
        truth = flight.truth.bias_b[idx].mean(axis=0)  # the bias random-walks: its mean over the periods
        assert np.all(np.abs(g.bias - truth) < 3 * g.bias_sigma), (np.degrees(g.bias - truth), np.degrees(g.bias_sigma))
        assert np.all(np.degrees(g.bias_sigma) < 0.02)


def test_gyro_scale_from_whole_turns(six):
    g = calibrate_gyro([("sim", six.log.imu.t, six.log.imu.omega_b, still_of(six))])
    assert g.scale_known.all() and len(g.turns) == 3
    assert sorted(tr.axis for tr in g.turns) == [0, 1, 2] and all(tr.turns == 1 for tr in g.turns)
    segs = six.truth.segments
    truth = np.array([six.truth.scale_b[(six.truth.t >= segs[f"turn_{a}"][0]) & (six.truth.t <= segs[f"turn_{a}"][1]),
                                        i].mean() for i, a in enumerate("xyz")])  # the scale random-walks too
    assert np.all(np.abs(g.scale - truth) < 3 * g.scale_sigma), (g.scale - truth, g.scale_sigma)
    assert np.all(np.abs(g.scale - truth) < 1e-3)
    assert g.scale_note == "from whole turns about each axis"


def test_gyro_scale_left_to_the_ekf_without_turns(static):
    g = calibrate_gyro([("sim", static.log.imu.t, static.log.imu.omega_b, still_of(static))])
    assert not g.scale_known.any() and np.all(g.scale == 1.0)
    assert "left to the EKF" in g.scale_note


# ----------------------------------------------------------------------------- accelerometer


def test_accel_ellipsoid_fit(six):
    truth = six.log.meta.extra["accel_truth"]
    a = calibrate_accel([("sim", s) for s in still_of(six)])
    assert a.method == "ellipsoid" and len(a.orientations) == 12
    assert np.all(np.abs(a.offset - np.array(truth["offset"])) < 0.01)
    m_sym = sympolar(np.array(truth["matrix"]))  # norms fix M up to a rotation: compare the symmetric factor
    assert np.all(np.abs(np.diag(a.matrix) / np.diag(m_sym) - 1.0) < 1e-3)
    assert np.abs(a.matrix - m_sym).max() < 1e-3
    assert a.residual_mps2 < 0.005 < 0.1 < a.residual_before_mps2


def test_accel_six_position_fit_gives_full_matrix(six):
    truth = six.log.meta.extra["accel_truth"]
    a = calibrate_accel([("sim", s) for s in still_of(six)[:6]])  # the six axis-aligned positions only
    assert a.method == "six-position"
    assert sorted(o.label for o in a.orientations) == ["+x", "+y", "+z", "-x", "-y", "-z"]
    assert np.all(np.abs(a.offset - np.array(truth["offset"])) < 0.01)
    m = np.array(truth["matrix"])
    assert np.all(np.abs(np.diag(a.matrix) / np.diag(m) - 1.0) < 1e-3)
    assert np.abs(a.matrix - m).max() < 1e-3  # misalignment included (orientations are exact here)


def test_accel_refuses_orientations_that_do_not_span(six):
    still = [("sim", s) for s in still_of(six)]
    with pytest.raises(FitError, match=r"at least 6 orientations.*found 4 .*no orientation with \+x, -x"):
        calibrate_accel(still[:4])
    with pytest.raises(FitError, match="found 6 distinct"):
        calibrate_accel(still[6:12])  # six tilted orientations: some axes never point down
    with pytest.raises(FitError, match="found no still period"):
        calibrate_accel([])


# ----------------------------------------------------------------------------- magnetometer


def mag_streams(flight):
    lg = flight.log
    return [(lg.mag.t, lg.mag.m_b, lg.imu.t, lg.imu.f_b, lg.imu.omega_b)]


def test_mag_hard_and_soft_iron(sweep):
    truth = sweep.log.meta.extra["mag_truth"]
    m = calibrate_mag(mag_streams(sweep))
    assert np.all(np.abs(m.offset - np.array(truth["offset"])) < 0.5)
    # det-1 normalisation: the true correction scaled to the fitted field strength
    expected = np.array(truth["matrix"]) * m.field_ut / sweep.log.meta.extra["field_ut"]
    assert np.linalg.norm(m.matrix - expected) / np.linalg.norm(expected) < 0.01
    assert np.allclose(m.matrix, m.matrix.T) and abs(np.linalg.det(m.matrix) - 1.0) < 1e-9
    assert m.residual_ut < 1.5 * sweep.log.meta.extra["mag_sigma_ut"]
    assert m.residual_ut < 0.2 * m.sphere_residual_ut
    assert m.norm_std_after < 0.02 * m.norm_std_before
    assert m.coverage > 0.9 and not m.warnings
    assert abs(m.dip_deg - sweep.log.meta.extra["inclination_deg"]) < 1.0


def _sphere_points(n, cap_z=-1.0, plane=False, seed=0):
    rng = np.random.default_rng(seed)
    if plane:
        phi = rng.uniform(0, 2 * np.pi, n)
        u = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(n)])
    else:
        z = rng.uniform(cap_z, 1.0, n)
        phi = rng.uniform(0, 2 * np.pi, n)
        r = np.sqrt(1 - z * z)
        u = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    return 40.0 * u + np.array([5.0, -3.0, 8.0]) + rng.normal(0, 0.1, (n, 3))


def test_mag_refuses_a_planar_sweep_a_still_log_and_poor_coverage(static):
    t = np.arange(2000) * 0.05
    with pytest.raises(FitError, match="one plane"):
        calibrate_mag([(t, _sphere_points(2000, plane=True), None, None, None)])
    with pytest.raises(FitError, match="do not trace a sphere"):
        calibrate_mag(mag_streams(static))
    with pytest.raises(FitError, match=r"covers \d+% of the directions"):
        calibrate_mag([(t, _sphere_points(2000, cap_z=0.7), None, None, None)])  # a 15 % cap
    warn = calibrate_mag([(t, _sphere_points(2000, cap_z=0.0), None, None, None)])  # a hemisphere
    assert warn.warnings and "covers only" in warn.warnings[0]
    with pytest.raises(FitError, match="at least 50 samples"):
        calibrate_mag([(t[:10], _sphere_points(10), None, None, None)])


def test_ellipsoid_and_sphere_fits_exact_on_clean_points():
    rng = np.random.default_rng(1)
    u = rng.normal(size=(500, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    s = np.array([[1.2, 0.1, 0.0], [0.1, 0.8, -0.05], [0.0, -0.05, 1.0]])
    h = np.array([3.0, -2.0, 1.0])
    x = 30.0 * u @ s.T + h
    fit = fit_ellipsoid(x)
    assert np.allclose(fit.offset, h, atol=1e-8)
    expected = np.linalg.inv(s) * np.linalg.det(s) ** (1 / 3)
    assert np.allclose(fit.matrix, expected, atol=1e-8)
    assert np.allclose(fit.radius, 30.0 * np.linalg.det(s) ** (1 / 3))
    c, r, res = fit_sphere(30.0 * u + h)
    assert np.allclose(c, h) and np.isclose(r, 30.0) and np.abs(res).max() < 1e-8


# ----------------------------------------------------------------------------- noise (Allan)


def test_allan_white_noise_slope_and_level():
    rng = np.random.default_rng(2)
    rate, sigma = 100.0, 0.3
    y = rng.normal(0, sigma, (200_000, 1))
    c = allan_deviation(y, 1 / rate)
    slope = np.polyfit(np.log(c.tau), np.log(c.adev[:, 0]), 1)[0]
    assert abs(slope + 0.5) < 0.02
    n_density = sigma / np.sqrt(rate)  # σ = N·√rate (Allan convention): σ_A(1 s) = N
    i = int(np.argmin(np.abs(c.tau - 1.0)))
    assert abs(c.adev[i, 0] * np.sqrt(c.tau[i]) / n_density - 1) < 0.05


def test_allan_matches_a_direct_loop():
    rng = np.random.default_rng(3)
    y = rng.normal(size=(600, 2)) + np.linspace(0, 1, 600)[:, None]
    tau0 = 0.01
    c = allan_deviation(y, tau0)
    for m, tau, adev in zip(np.round(c.tau / tau0).astype(int), c.tau, c.adev):
        clusters = [(y[k + m : k + 2 * m].mean(axis=0) - y[k : k + m].mean(axis=0)) for k in range(600 - 2 * m + 1)]
        direct = np.sqrt(0.5 * np.mean(np.square(clusters), axis=0))
        assert np.allclose(adev, direct, rtol=1e-10), (m, tau)


def test_allan_arw_vrw_and_rrw_of_the_simulated_sensors(static):
    lg = static.log
    spec = lg.meta.extra["sensors"]
    g = analyse_noise(lg.imu.t, lg.imu.omega_b, "gyro")
    arw = np.degrees(g.white)
    assert np.all(np.abs(arw / np.array(spec["gyro_noise_density_dps"]) - 1) < 0.10), arw
    assert np.all(np.abs(np.degrees([t.white_at_1s for t in g.terms]) / np.array(spec["gyro_noise_density_dps"]) - 1)
                  < 0.10)
    a = analyse_noise(lg.imu.t, lg.imu.f_b, "accel")
    vrw_true = spec["accel_noise_density_ug"] * 1e-6 * STANDARD_GRAVITY
    assert np.all(np.abs(a.white / vrw_true - 1) < 0.10), a.white
    # rate random walk on the low-noise axes x, y (z's white noise hides it below ~30 min); from 10 min of
    # data the estimate is only good to a factor of about 2-3 (few long clusters)
    rrw = np.degrees(g.random_walk[:2])
    assert np.all((rrw > spec["gyro_bias_rw_dps_rts"] / 3) & (rrw < 3 * spec["gyro_bias_rw_dps_rts"])), rrw


# ----------------------------------------------------------------------------- calibrate()


@pytest.fixture(scope="module")
def result(six, sweep, static):
    return calibrate([static.log, six.log, sweep.log])


def test_calibrate_all_from_three_logs(result, six, sweep, static):
    assert result.calibrated == ["gyro", "accel", "mag", "noise"] and not result.skipped
    cal = result.calibration
    assert set(cal.sensors) == {"gyro", "accel", "mag"}
    assert cal.sensors["mag"].sources == ("simulate:mag-sweep",)
    assert np.allclose(cal.sensors["mag"].model.offset, MAG_SWEEP_HARD_IRON_UT, atol=0.5)
    assert np.allclose(cal.sensors["accel"].model.offset, SIX_POSITION_ACCEL_BIAS, atol=0.01)
    assert cal.filter["gyro_noise_dps_rthz"] == pytest.approx([0.014, 0.014, 0.05], rel=0.1)
    assert 0.001 < cal.filter["bias_rw_dps_rts"] < 0.004
    assert {s["path"] for s in cal.sources} == {"simulate:static", "simulate:six-position", "simulate:mag-sweep"}
    text = json.dumps(result.to_json_dict(), allow_nan=False)
    assert '"calibrated": ["gyro", "accel", "mag", "noise"]' in text
    assert "gyro bias" in result.summary() and "hard iron" in result.summary()


def test_calibrate_skips_or_refuses_with_one_clear_message(static, sweep):
    r = calibrate([static.log])
    assert set(r.calibrated) == {"gyro", "noise"}
    assert "6 orientations" in r.skipped["accel"] and "sphere" in r.skipped["mag"]
    with pytest.raises(CalibrationError, match=r"accel: .*6 orientations.*; mag: "):
        calibrate([static.log], strict=True)
    with pytest.raises(CalibrationError, match="accel: .*found 1 distinct"):
        calibrate([static.log], what=["accel"])
    log = sweep.log  # the turns only, without the still start and tail
    sl = slice(1000, len(log.imu) - 500)
    cut = type(log)(type(log.imu)(log.imu.t[sl], log.imu.omega_b[sl], log.imu.f_b[sl]), None, None, log.meta)
    with pytest.raises(CalibrationError, match="gyro: no still period"):
        calibrate([cut], what=["gyro"])
    with pytest.raises(ValueError, match="what must name"):
        calibrate([static.log], what=["compass"])


def test_calibrate_noise_needs_a_long_still_stretch(six):
    r = calibrate([six.log], what=["gyro", "noise"])
    assert "noise" in r.skipped and "at least 20 s" in r.skipped["noise"]


def test_calibration_lowers_the_ekf_attitude_error(result):
    """A flight run with the matching calibration is more accurate."""
    from attlog.estimation.config import EkfConfig
    from attlog.estimation.ekf import run_ekf
    from attlog.metrics import attitude_errors_deg

    flight = simulate("paper-flight", duration=120.0, seed=11, sensors=DEVICE)
    cfg = EkfConfig(inclination_deg=flight.log.meta.extra["inclination_deg"],
                    declination_deg=flight.log.meta.extra["declination_deg"])
    errs = []
    for log in (flight.log, apply_calibration(flight.log, result.calibration)):
        run = run_ekf(log.imu, log.mag, cfg)
        total, _, _ = attitude_errors_deg(run.result.q_nb, flight.truth.q_nb)
        errs.append(float(np.sqrt(np.mean(total**2))))
    assert errs[1] < 0.25 * errs[0], errs
    assert errs[1] < 1.5


# ----------------------------------------------------------------------------- WMM


def test_wmm_site_field():
    pytest.importorskip("wmm")
    import datetime

    f = field_at_site(Site(52.52, 13.40, 50.0, datetime.date(2025, 6, 1)))  # Berlin
    assert f.model.startswith("WMM-20")
    assert 49.0 < f.field_ut < 51.0 and 67.0 < f.inclination_deg < 69.0 and 3.5 < f.declination_deg < 6.5
    with pytest.raises(CalibrationError, match="WMM: Invalid year"):
        field_at_site(Site(52.52, 13.40, 50.0, datetime.date(2013, 6, 1)))


def test_wmm_check_in_calibrate(sweep):
    pytest.importorskip("wmm")
    import datetime

    r = calibrate([sweep.log], what=["mag"], site=Site(52.52, 13.40, 50.0, datetime.date(2025, 6, 1)))
    # the simulated field (23 µT, dip −35°) is not Berlin's: both checks warn
    assert any("differs from the WMM" in w for w in r.warnings)
    assert any("measured dip" in w for w in r.warnings)
    assert r.calibration.filter["declination_deg"] == pytest.approx(r.mag.site.declination_deg, abs=1e-3)
    info = r.calibration.sensors["mag"].info
    assert info["wmm_model"].startswith("WMM") and info["site_lat_deg"] == 52.52


def test_wmm_missing_package_is_one_clear_message(monkeypatch, sweep):
    import datetime

    monkeypatch.setitem(sys.modules, "wmm", None)
    site = Site(52.52, 13.40, 50.0, datetime.date(2025, 6, 1))
    with pytest.raises(CalibrationError, match=r"pip install 'attlog\[wmm\]'"):
        field_at_site(site)
    with pytest.raises(CalibrationError, match=r"attlog\[wmm\]"):
        calibrate([sweep.log], what=["mag"], site=site)
    with pytest.raises(ConfigError, match="latitude"):
        Site(91.0, 0.0)


# ----------------------------------------------------------------------------- figures


def test_report_figures(result, tmp_path):
    from attlog.report.calibration_figures import calibration_report_figures

    paths = calibration_report_figures(result, tmp_path / "plots", "png")
    assert sorted(p.name for p in paths) == ["accel_residuals.png", "allan.png", "mag_calibration.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    svg = calibration_report_figures(result, tmp_path / "svg", "svg")
    assert all(p.suffix == ".svg" for p in svg)
