"""The harder simulated scenarios: each effect outside the filter's model is what it claims to be
(hand-derived values), the flights are the same bits for any chunking, and the scenarios that
existed before draw what they always drew."""
from __future__ import annotations

import math

import numpy as np
import pytest

from attlog.simulation import simulate
from attlog.simulation import disturbances as dis
from attlog.simulation.sensors import mag_model
from attlog.simulation.simulate import FlightStream
from attlog.simulation.trajectory import PAPER_ACCEL_RANGE_MS2, PAPER_GYRO_RANGE_DPS

HARD = ["hard-flight", "magnet-pass", "magnet-attached-4cm", "magnet-attached-8cm", "magnet-attached-15cm",
        "room-change", "saturation"]


def test_dipole_on_and_across_its_axis():
    m = np.array([[0.0, 0.0, 0.05]])  # A·m²
    r = 0.1
    on_axis = dis.dipole_field_ut(m, np.array([[0.0, 0.0, r]]))[0]
    across = dis.dipole_field_ut(m, np.array([[r, 0.0, 0.0]]))[0]
    np.testing.assert_allclose(on_axis, [0, 0, 2e-7 * 0.05 / r**3 * 1e6], rtol=1e-12)  # 10 µT
    np.testing.assert_allclose(across, [0, 0, -1e-7 * 0.05 / r**3 * 1e6], rtol=1e-12, atol=1e-15)


def test_gauss_markov_is_stationary_with_its_sigma_and_correlation_time():
    rng = np.random.default_rng(1)
    sigma, tau, dt = 0.3, 2.0, 0.01
    state = rng.standard_normal(3) * sigma  # start in the stationary distribution
    x = dis.gauss_markov(state, sigma, tau, dt, rng.standard_normal((200_000, 3)))
    assert np.allclose(x.std(axis=0), sigma, rtol=0.05)
    lag = int(tau / dt)
    rho = np.mean([np.corrcoef(x[:-lag, i], x[lag:, i])[0, 1] for i in range(3)])
    assert abs(rho - math.exp(-1.0)) < 0.05
    np.testing.assert_array_equal(state, x[-1])  # carried to the next chunk


def test_jittered_stamps_stay_in_order_and_after_the_floor():
    t = np.arange(10) * 0.05
    drive = np.array([-5.0, 3, -3, 0, 40, -40, 0, 0, 1, -1])  # large enough to cross neighbours
    out = dis.jittered(t, 0.01, drive, floor=0.0)
    assert out[0] >= 0.0 and np.all(np.diff(out) >= 1e-6 - 1e-12)
    quiet = dis.jittered(t, 0.001, np.zeros(10), floor=0.0)
    np.testing.assert_array_equal(quiet, t)


def test_ramp_rises_once_and_ends_at_t_off():
    t = np.array([0.0, 1.0, 1.5, 2.0, 5.0, 9.0])
    np.testing.assert_allclose(dis.ramp(t, 1.0, 8.0, 1.0), [0, 0, 0.5, 1, 1, 0], atol=1e-15)


@pytest.mark.parametrize("scenario", HARD)
def test_any_chunking_gives_the_same_bits(scenario):
    whole = FlightStream(scenario, duration=62.0, seed=4, chunk_samples=10**6).collect()
    cut = FlightStream(scenario, duration=62.0, seed=4, chunk_samples=997).collect()
    for a, b in ((whole.log.imu.omega_b, cut.log.imu.omega_b), (whole.log.imu.f_b, cut.log.imu.f_b),
                 (whole.log.mag.m_b, cut.log.mag.m_b), (whole.log.mag.t, cut.log.mag.t),
                 (whole.truth.q_nb, cut.truth.q_nb), (whole.truth.bias_b, cut.truth.bias_b)):
        np.testing.assert_array_equal(a, b)


def test_attached_magnet_adds_its_dipole_in_body_axes_after_the_ramp():
    seed, d = 9, 100.0
    base = simulate("paper-flight", duration=d, seed=seed)
    stream = FlightStream("magnet-attached-8cm", duration=d, seed=seed)
    flight = stream.collect()
    np.testing.assert_array_equal(base.log.imu.omega_b, flight.log.imu.omega_b)  # same draws otherwise
    magnet = stream.disturbances.magnets[0]
    b = dis.dipole_field_ut(magnet.moment_am2 * stream.draws.magnet_m[:1], 0.08 * stream.draws.magnet_r[:1])[0]
    diff = flight.log.mag.m_b - base.log.mag.m_b
    t = flight.log.mag.t
    np.testing.assert_allclose(diff[t < magnet.t_on], 0.0, atol=1e-12)
    np.testing.assert_allclose(diff[t > magnet.t_on + magnet.ramp_s], np.broadcast_to(b, diff[t > magnet.t_on + 1].shape),
                               rtol=1e-9, atol=1e-9)
    assert 5.0 < np.linalg.norm(b) < 40.0  # 0.05 A·m² at 8 cm: 10–20 µT


def test_room_magnet_changes_the_reference_in_world_axes():
    d = 100.0
    base = simulate("paper-flight", duration=d, seed=2)
    stream = FlightStream("room-change", duration=d, seed=2)
    flight = stream.collect()
    magnet = stream.disturbances.magnets[0]
    b_n = dis.dipole_field_ut(magnet.moment_am2 * stream.draws.magnet_m[:1], 0.12 * stream.draws.magnet_r[:1])[0]
    late = flight.log.mag.t > magnet.t_on + magnet.ramp_s
    # the truth attitude at the magnetometer times, read from the two logs' own difference
    q = base.truth.q_nb[np.searchsorted(base.truth.t, flight.log.mag.t[late]) - 1]
    got = flight.log.mag.m_b[late] - base.log.mag.m_b[late]
    want = mag_model(q, b_n)
    assert np.median(np.linalg.norm(got - want, axis=1)) < 0.05 * np.linalg.norm(b_n)


def test_saturation_clips_at_the_paper_board_range_and_records_it():
    flight = simulate("saturation", duration=120.0, seed=1)
    w = np.degrees(np.abs(flight.log.imu.omega_b)).max(axis=0)
    # the roll flips and yaw turns reach the x and z rails (nothing turns that fast in pitch)
    np.testing.assert_allclose(w[[0, 2]], np.array(PAPER_GYRO_RANGE_DPS)[[0, 2]], rtol=1e-12)
    assert w[1] < PAPER_GYRO_RANGE_DPS[1]
    assert np.abs(flight.log.imu.f_b).max() == pytest.approx(PAPER_ACCEL_RANGE_MS2, rel=1e-12)
    assert flight.log.meta.extra["gyro_range_dps"] == list(PAPER_GYRO_RANGE_DPS)
    assert flight.log.meta.extra["accel_range_ms2"] == PAPER_ACCEL_RANGE_MS2


def test_hard_flight_breaks_the_filter_model_where_it_says():
    seed, d = 6, 120.0
    base = simulate("paper-flight", duration=d, seed=seed)
    hard = simulate("hard-flight", duration=d, seed=seed)
    # the truth turns with the coning motion: attitudes part by more than rounding
    assert np.max(np.abs(hard.truth.q_nb - base.truth.q_nb)) > 1e-3
    # warm-up drift and bias instability are in the truth bias, on top of the same random walk
    extra = np.degrees(hard.truth.bias_b - base.truth.bias_b)
    assert 0.1 < np.abs(extra[-1]).max() < 1.0
    # magnetometer stamps jittered around the regular ones, in order
    dt = hard.log.mag.t - base.log.mag.t
    assert 0.5e-3 < dt.std() < 1.5e-3 and np.all(np.diff(hard.log.mag.t) > 0)


def test_simulate_help_names_every_scenario():
    from typer.testing import CliRunner

    from attlog.cli import app
    from attlog.simulation import SCENARIOS

    text = " ".join(CliRunner().invoke(app, ["simulate", "--help"], terminal_width=400).output.split())
    for name in SCENARIOS:
        stem, _, size = name.rpartition("-")
        assert name in text or (size.endswith("cm") and stem in text and f"-{size}" in text), name
