"""The simulator: determinism, physics and conventions, sensor error statistics, scenario schedule."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.conventions import STANDARD_GRAVITY, magnetic_reference_ned
from attlog.geometry.euler import euler_to_quat, quat_to_euler
from attlog.geometry.quaternion import (
    quat_conj,
    quat_multiply,
    quat_rotate,
    quat_slerp,
    quat_step,
    quat_to_rotvec,
)
from attlog.simulation import PAPER_SENSORS, SCENARIOS, simulate, truth_to_frame
from attlog.simulation.sensors import mag_model, specific_force
from attlog.simulation.trajectory import SCENARIO_BUILDERS, build_profile
from attlog.errors import ConfigError

G = STANDARD_GRAVITY


def angle_between(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angle between attitudes, accurate near zero (unlike 2·acos|<q1,q2>|)."""
    return np.linalg.norm(quat_to_rotvec(quat_multiply(quat_conj(q1), q2)), axis=-1)


@pytest.fixture(scope="module")
def flight_clean():
    return simulate("paper-flight", duration=300.0, seed=3, noise=0.0)


@pytest.fixture(scope="module")
def flight():
    return simulate("paper-flight", duration=300.0, seed=0)


@pytest.fixture(scope="module")
def still():
    return simulate("static", duration=200.0, seed=1)


def true_rates(flight) -> np.ndarray:
    """Error-free body rates of a noise=0 flight: (ω̃ − b)/s."""
    return (flight.log.imu.omega_b - flight.truth.bias_b) / flight.truth.scale_b


# ----------------------------------------------------------------------------- determinism


def test_same_seed_same_arrays_different_seed_different():
    a = simulate(duration=60.0, seed=5)
    b = simulate(duration=60.0, seed=5)
    c = simulate(duration=60.0, seed=6)
    for x, y in [
        (a.log.imu.t, b.log.imu.t),
        (a.log.imu.omega_b, b.log.imu.omega_b),
        (a.log.imu.f_b, b.log.imu.f_b),
        (a.log.mag.t, b.log.mag.t),
        (a.log.mag.m_b, b.log.mag.m_b),
        (a.truth.q_nb, b.truth.q_nb),
        (a.truth.bias_b, b.truth.bias_b),
        (a.truth.scale_b, b.truth.scale_b),
    ]:
        np.testing.assert_array_equal(x, y)
    assert a.log.meta.extra == b.log.meta.extra
    assert not np.allclose(a.log.imu.omega_b, c.log.imu.omega_b)
    assert not np.allclose(a.log.imu.f_b, c.log.imu.f_b)
    assert not np.allclose(a.log.mag.m_b, c.log.mag.m_b)
    assert not np.allclose(a.truth.bias_b[0], c.truth.bias_b[0])
    # The motion is the scenario's, not the seed's.
    np.testing.assert_array_equal(a.truth.q_nb, c.truth.q_nb)


def test_seed_parameters_do_not_depend_on_duration():
    a = simulate(duration=60.0, seed=9)
    b = simulate(duration=90.0, rate=50.0, seed=9)
    np.testing.assert_array_equal(a.truth.bias_b[0], b.truth.bias_b[0])
    np.testing.assert_array_equal(a.truth.scale_b[0], b.truth.scale_b[0])


# ----------------------------------------------------------------------------- conventions


def test_hand_cases_yaw_roll_pitch():
    q_yaw90 = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(quat_rotate(q_yaw90, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    # Heading east: a field pointing north is on the body's left (−y), one pointing east is ahead.
    np.testing.assert_allclose(mag_model(q_yaw90, [20.0, 0.0, 0.0]), [0.0, -20.0, 0.0], atol=1e-13)
    np.testing.assert_allclose(mag_model(q_yaw90, [0.0, 20.0, 0.0]), [20.0, 0.0, 0.0], atol=1e-13)
    np.testing.assert_allclose(mag_model(q_yaw90, [0.0, 0.0, 30.0]), [0.0, 0.0, 30.0], atol=1e-13)
    np.testing.assert_allclose(specific_force(q_yaw90, np.zeros(3)), [0.0, 0.0, -G], atol=1e-13)
    # Right wing down 90°: gravity along +y_b, so the accelerometer reads −g on y.
    q_roll90 = euler_to_quat([np.pi / 2, 0.0, 0.0])
    np.testing.assert_allclose(specific_force(q_roll90, np.zeros(3)), [0.0, -G, 0.0], atol=1e-13)
    # Nose up 30°: the accelerometer reads +g·sin30 on x.
    q_pitch30 = euler_to_quat([0.0, np.radians(30.0), 0.0])
    np.testing.assert_allclose(
        specific_force(q_pitch30, np.zeros(3)), [G * 0.5, 0.0, -G * np.cos(np.radians(30.0))], atol=1e-13
    )
    # Level, accelerating forward at 2 m/s²: f_b = a_b − g_b.
    np.testing.assert_allclose(specific_force([1.0, 0, 0, 0], [2.0, 0, 0]), [2.0, 0.0, -G], atol=1e-13)


def test_static_level_reads_minus_g(still):
    f = still.log.imu.f_b
    sigma = still.log.meta.extra["accel_sigma_ms2"]
    tol = 4.0 * sigma / np.sqrt(f.shape[0])
    np.testing.assert_allclose(f.mean(axis=0), [0.0, 0.0, -G], atol=tol)
    np.testing.assert_allclose(still.truth.q_nb, np.tile([1.0, 0, 0, 0], (len(still.truth.t), 1)), atol=1e-15)
    assert still.truth.segments == {"still": (0.0, 200.0)}
    # At rest the gyro reads its bias.
    m = still.log.imu.omega_b.mean(axis=0)
    np.testing.assert_allclose(m, still.truth.bias_b.mean(axis=0), atol=np.radians(0.01))


def test_still_start_of_flight_reads_tilted_gravity(flight):
    t0, t1 = flight.truth.segments["still"]
    assert t0 == 0.0 and t1 >= 20.0
    sel = flight.truth.t <= t1
    q = flight.truth.q_nb[sel]
    assert np.max(angle_between(q[:1], q)) < 1e-12
    roll, pitch, yaw = np.degrees(quat_to_euler(q[0]))
    assert abs(roll) < 5 and abs(pitch) < 5  # level-ish, fixed heading
    g_b = quat_rotate(quat_conj(q[0]), [0.0, 0.0, G])
    sigma = flight.log.meta.extra["accel_sigma_ms2"]
    np.testing.assert_allclose(flight.log.imu.f_b[sel].mean(axis=0), -g_b, atol=4 * sigma / np.sqrt(sel.sum()))


# ----------------------------------------------------------------------------- gyro vs truth


def test_noise_free_gyro_integrates_to_truth(flight_clean):
    tr = flight_clean.truth
    w = true_rates(flight_clean)
    dt = np.diff(tr.t)
    q = tr.q_nb[0]
    q_int = [q]
    for k in range(1, len(tr.t)):  # the step ending at t[k] uses gyro sample k
        q = quat_step(q, w[k], dt[k - 1])
        q_int.append(q)
    err = angle_between(np.array(q_int), tr.q_nb)
    assert err.max() < 1e-9
    # The same integration with a one-sample lag drifts far away: the check can fail.
    start = 3000  # end of the still start
    q_lag = tr.q_nb[start]
    lag_err = 0.0
    for k in range(start + 1, start + 2000):
        q_lag = quat_step(q_lag, w[k - 1], dt[k - 1])
        lag_err = max(lag_err, float(angle_between(q_lag, tr.q_nb[k])))
    assert lag_err > 1e-3


def test_gyro_sample_is_mean_rate_over_preceding_interval(flight_clean):
    prof = build_profile("paper-flight", 300.0)
    tr = flight_clean.truth
    dt = tr.t[1] - tr.t[0]
    k = np.arange(3001, 9000)  # inside the first manoeuvres
    w = true_rates(flight_clean)[k]
    u = (np.arange(200) + 0.5) / 200
    before = np.mean([prof.omega_b(tr.t[k] - dt + x * dt) for x in u], axis=0)
    after = np.mean([prof.omega_b(tr.t[k] + x * dt) for x in u], axis=0)
    assert np.abs(w - before).max() < 1e-4  # rad/s (coning term only)
    assert np.abs(w - after).max() > 1e-2


def test_truth_follows_designed_euler_profile(flight_clean):
    """The truth (integrated body rates) equals the designed Euler angles: the Euler-rate →
    body-rate kinematics are right."""
    prof = build_profile("paper-flight", 300.0)
    q_design = euler_to_quat(prof.euler(flight_clean.truth.t))
    assert angle_between(q_design, flight_clean.truth.q_nb).max() < 1e-5


# ----------------------------------------------------------------------------- magnetometer


@pytest.mark.parametrize("rate,mag_rate", [(100.0, 20.0), (200.0, 13.0)])
def test_mag_own_time_base(rate, mag_rate):
    f = simulate(duration=60.0, rate=rate, mag_rate=mag_rate, seed=2)
    t_imu, t_mag = f.log.imu.t, f.log.mag.t
    np.testing.assert_allclose(np.diff(t_mag), 1.0 / mag_rate, rtol=1e-9)
    assert t_mag[0] == pytest.approx(0.5 / rate)
    assert t_mag[-1] <= t_imu[-1] and len(t_mag) == pytest.approx(60.0 * mag_rate, abs=1)
    phase = (t_mag * rate) % 1.0  # position within the IMU period, in periods
    assert np.min(np.minimum(phase, 1.0 - phase)) / rate > 1e-5  # never on an IMU time
    np.testing.assert_allclose(np.diff(t_imu), 1.0 / rate, rtol=1e-9)
    assert f.log.meta.extra["mag_rate_hz"] == mag_rate and f.log.meta.extra["rate_hz"] == rate


def test_noise_free_mag_is_earth_field_in_body(flight_clean):
    mag = flight_clean.log.mag
    m_n = flight_clean.m_ref_n
    assert np.linalg.norm(m_n) == pytest.approx(23.0)
    np.testing.assert_allclose(m_n / 23.0, magnetic_reference_ned(-35.0, -21.0))
    np.testing.assert_allclose(np.linalg.norm(mag.m_b, axis=1), 23.0, rtol=1e-12)
    # Against the truth interpolated to the mag times (slerp error ~ |ω|²Δt²/8 only).
    q = quat_slerp(mag.t, flight_clean.truth.t, flight_clean.truth.q_nb)
    expected = mag_model(q, m_n)
    cosang = np.sum(expected * mag.m_b, axis=1) / 23.0**2
    assert np.degrees(np.arccos(np.clip(cosang, -1, 1))).max() < 0.02
    # m_n = C_nb m_b: rotating the reading back gives the reference.
    np.testing.assert_allclose(quat_rotate(q, mag.m_b), np.tile(m_n, (len(q), 1)), atol=0.01)


# ----------------------------------------------------------------------------- noise


def test_noise_std_matches_datasheet_densities(still):
    rate = 100.0
    imu, tr = still.log.imu, still.truth
    gyro_res = imu.omega_b - tr.bias_b  # at rest: ω̃ − b = η
    expected_gyro = np.radians(np.array([0.014, 0.014, 0.05])) * np.sqrt(rate)
    np.testing.assert_allclose(gyro_res.std(axis=0), expected_gyro, rtol=0.05)
    accel_res = imu.f_b - np.array([0.0, 0.0, -G])
    np.testing.assert_allclose(accel_res.std(axis=0), 350e-6 * G * np.sqrt(rate), rtol=0.05)
    mag_res = still.log.mag.m_b - still.m_ref_n  # level, heading north: m_b = m_n
    np.testing.assert_allclose(mag_res.std(axis=0), PAPER_SENSORS.mag_noise_ut, rtol=0.05)
    np.testing.assert_allclose(np.degrees(expected_gyro), still.log.meta.extra["gyro_sigma_dps"])


def test_noise_scales_with_sqrt_rate_and_noise_factor():
    f = simulate("static", duration=30.0, rate=400.0, seed=4, noise=2.0)
    res = f.log.imu.omega_b - f.truth.bias_b
    expected = 2.0 * np.radians(np.array([0.014, 0.014, 0.05])) * np.sqrt(400.0)
    np.testing.assert_allclose(res.std(axis=0), expected, rtol=0.05)
    z = simulate("static", duration=30.0, rate=400.0, seed=4, noise=0.0)
    np.testing.assert_array_equal(z.log.imu.f_b, np.tile([0.0, 0.0, -G], (len(z.log.imu), 1)))
    np.testing.assert_array_equal(z.truth.bias_b, np.tile(z.truth.bias_b[0], (len(z.log.imu), 1)))


def test_gyro_bias_scale_and_random_walk(still):
    for seed in range(6):
        f = simulate("static", duration=2.0, seed=seed)
        b0 = np.abs(np.degrees(f.truth.bias_b[0]))
        s0 = np.abs(f.truth.scale_b[0] - 1.0)
        assert np.all((b0 >= 0.5) & (b0 <= 1.5)) and np.all((s0 >= 0.02) & (s0 <= 0.04))
    steps = np.diff(np.degrees(still.truth.bias_b), axis=0)
    np.testing.assert_allclose(steps.std(axis=0), 0.002 * np.sqrt(0.01), rtol=0.05)
    assert np.all(np.abs(still.truth.scale_b - still.truth.scale_b[0]) < 1e-3)


# ----------------------------------------------------------------------------- scenario


def test_inertial_accel_segment(flight, flight_clean):
    tr = flight.truth
    a0, a1 = tr.segments["inertial_accel"]
    assert 10.0 <= a1 - a0 <= 15.0
    inside = (tr.t > a0) & (tr.t < a1)
    plateau = (tr.t > a0 + 0.5) & (tr.t < a1 - 0.5)
    assert np.all(np.linalg.norm(tr.accel_b[inside], axis=1) > 0)
    assert np.all(tr.accel_b[~inside] == 0)
    a_norm = np.linalg.norm(tr.accel_b[plateau], axis=1)
    assert np.all((a_norm >= 2.0) & (a_norm <= 4.0)) and np.all(tr.accel_b[plateau, 0] > 2.0)
    fn = np.linalg.norm(flight.log.imu.f_b, axis=1)
    assert np.all(np.abs(fn[plateau] - G) > 1.0)
    # Gentle attitude during the acceleration, and pure rotation (‖f‖ = g) everywhere else.
    eul = np.degrees(quat_to_euler(tr.q_nb[inside]))
    assert np.all(np.abs(eul[:, :2]) < 5.0)
    fn_clean = np.linalg.norm(flight_clean.log.imu.f_b, axis=1)
    np.testing.assert_allclose(fn_clean[~inside], G, rtol=1e-12)


def test_paper_flight_excitation(flight_clean):
    w = np.degrees(true_rates(flight_clean))
    peak = np.abs(w).max(axis=0)
    rms = np.sqrt(np.mean(w**2, axis=0))
    assert 60 <= peak[0] <= 110 and 60 <= peak[2] <= 110  # roll and yaw up to ~100 °/s
    assert 15 <= peak[1] < min(peak[0], peak[2])  # pitch excited, but less
    assert rms[0] > rms[2] > rms[1] > 3.0
    eul = np.degrees(quat_to_euler(flight_clean.truth.q_nb))
    assert np.abs(eul[:, 1]).max() < 30.0 and np.abs(eul[:, 0]).max() > 40.0
    assert np.ptp(np.unwrap(np.radians(eul[:, 2]))) > np.radians(90.0)


@pytest.mark.parametrize("duration", [60.0, 3600.0])
def test_paper_flight_schedule_scales(duration):
    f = simulate(duration=duration, seed=0)  # 1 h's simulation time: benchmarks/bench_paper.py
    seg = f.truth.segments
    assert list(seg) == ["still", "manoeuvres_1", "cruise", "inertial_accel", "manoeuvres_2"]
    assert seg["still"][1] >= 20.0
    bounds = [b for span in seg.values() for b in span]
    assert min(bounds) == 0.0 and max(bounds) <= duration
    for a, b in [("still", "manoeuvres_1"), ("manoeuvres_1", "cruise"), ("cruise", "manoeuvres_2")]:
        assert seg[a][1] <= seg[b][0]
    assert seg["cruise"][0] < seg["inertial_accel"][0] < seg["inertial_accel"][1] < seg["cruise"][1]
    for name in ("manoeuvres_1", "manoeuvres_2"):
        assert seg[name][1] - seg[name][0] > 5.0
    eul = quat_to_euler(f.truth.q_nb)
    assert np.degrees(np.abs(eul[:, 1])).max() < 30.0
    assert np.all(np.isfinite(f.log.imu.omega_b)) and np.all(np.isfinite(f.log.mag.m_b))


def test_schedule_for_300_s():
    seg = simulate(duration=300.0, noise=0.0).truth.segments
    assert seg == {
        "still": (0.0, 30.0),
        "manoeuvres_1": (30.0, 153.5),
        "cruise": (157.0, 173.0),
        "inertial_accel": (159.0, 171.0),
        "manoeuvres_2": (173.0, 292.0),
    }


# ----------------------------------------------------------------------------- API


def test_invalid_arguments():
    with pytest.raises(ConfigError, match="static.*paper-flight|paper-flight.*static"):
        simulate("loop-the-loop")
    for kw in ({"duration": 0.0}, {"duration": -1.0}, {"rate": 0.0}, {"rate": float("nan")}, {"mag_rate": -5.0}):
        with pytest.raises(ConfigError):
            simulate("static", **kw)
    with pytest.raises(ConfigError, match="60"):
        simulate("paper-flight", duration=30.0)
    with pytest.raises(ValueError):
        simulate("static", duration=10.0, noise=-1.0)
    assert SCENARIOS[:6] == ("static", "paper-flight", "six-position", "mag-sweep", "wrong-bias", "inertial-accel")
    assert SCENARIOS == tuple(SCENARIO_BUILDERS)  # the harder ones follow, each registered once


def test_meta_and_truth_frame(flight):
    meta = flight.log.meta
    assert meta.source == "simulate:paper-flight"
    ex = meta.extra
    assert ex["seed"] == 0 and ex["rate_hz"] == 100.0 and ex["mag_rate_hz"] == 20.0
    assert ex["inclination_deg"] == -35.0 and ex["declination_deg"] == -21.0
    np.testing.assert_allclose(ex["gyro_bias0_dps"], np.degrees(flight.truth.bias_b[0]))
    np.testing.assert_allclose(ex["gyro_scale0"], flight.truth.scale_b[0])
    np.testing.assert_allclose(ex["m_ref_n_ut"], flight.m_ref_n)
    frame = truth_to_frame(flight.truth)
    assert list(frame) == [
        "t", "q_w", "q_x", "q_y", "q_z",
        "bias_x_dps", "bias_y_dps", "bias_z_dps", "scale_x", "scale_y", "scale_z",
    ]  # fmt: skip
    n = len(flight.truth.t)
    assert all(v.shape == (n,) for v in frame.values())
    np.testing.assert_allclose(frame["bias_z_dps"], np.degrees(flight.truth.bias_b[:, 2]))
    np.testing.assert_array_equal(frame["q_x"], flight.truth.q_nb[:, 1])
    np.testing.assert_array_equal(frame["scale_y"], flight.truth.scale_b[:, 1])


# ---------------------------------------------------------------- streamed generation


def _flight_arrays(f):
    return {"imu.t": f.log.imu.t, "omega_b": f.log.imu.omega_b, "f_b": f.log.imu.f_b, "mag.t": f.log.mag.t,
            "m_b": f.log.mag.m_b, "q_nb": f.truth.q_nb, "bias_b": f.truth.bias_b, "scale_b": f.truth.scale_b,
            "accel_b": f.truth.accel_b}


@pytest.mark.parametrize("scenario, kw", [("paper-flight", {}), ("mag-sweep", {"rate": 50.0, "mag_rate": 50.0})])
def test_a_flight_in_chunks_is_the_flight_in_one_pass(scenario, kw):
    from attlog.simulation.simulate import FlightStream

    whole = FlightStream(scenario, 61.0, seed=4, chunk_samples=10**7, **kw).collect()
    for size in (2, 7, 1001):
        stream = FlightStream(scenario, 61.0, seed=4, chunk_samples=size, **kw)
        bounds = stream.bounds()
        assert bounds[0][0] == 0 and bounds[-1][1] == stream.n_imu and all(b - a >= 2 for a, b in bounds)
        parts = _flight_arrays(stream.collect())
        for name, ref in _flight_arrays(whole).items():
            assert np.array_equal(parts[name], ref), (size, name)  # bit for bit
    assert len(whole.log.mag) == FlightStream(scenario, 61.0, seed=4, **kw).n_mag


def test_simulated_files_in_chunks_are_the_bytes_of_one_pass(tmp_path):
    from attlog.simulation.dump import write_simulation_dump
    from attlog.simulation.files import write_simulation

    def files(size):
        d = tmp_path / str(size)
        dump = write_simulation_dump(d / "f.bin", duration=65.0, seed=3, truth_path=d / "tb.csv.gz",
                                     faults="loss=1e-3,flips=1e-4,dups=1e-2,truncate", chunk_samples=size)
        write_simulation(d / "f.csv.gz", d / "t.csv", duration=65.0, seed=3, chunk_samples=size)
        return {p.name: p.read_bytes() for p in sorted(d.iterdir())}, dump

    one, dump1 = files(10**7)
    for size in (5, 333):
        parts, dump = files(size)
        assert parts == one, size
        assert dump.faults.summary() == dump1.faults.summary() and dump.bytes == dump1.bytes
    assert one["f.bin"][:1] != b"\xa5" and dump1.faults.truncated  # garbage in front, last frame cut


def test_only_text_dumps_are_limited_in_length(tmp_path):
    from typer.testing import CliRunner

    from attlog.cli import app

    r = CliRunner().invoke(app, ["simulate", "-o", str(tmp_path / "f.txt"), "--format", "txt",
                                 "--duration", "3600", "--rate", "1000"])
    assert r.exit_code == 2 and "text dump" in r.output and not (tmp_path / "f.txt").exists()
