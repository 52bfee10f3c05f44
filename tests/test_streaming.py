"""Logs larger than memory: every stage of `attlog run` fed chunk by chunk gives the bits of one
pass (issue 7, item 2)."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.estimation.gyro_integration import GyroIntegrator, integrate_gyro
from attlog.estimation.initialisation import initialise, initialise_chunks
from attlog.estimation.logstats import LogStats, NotStreamable, StatsAccumulator
from attlog.simulation import simulate
from attlog.types import ImuSamples, MagSamples, log_chunks


@pytest.fixture(scope="module")
def flight():
    return simulate("paper-flight", duration=60.0, seed=4).log


@pytest.fixture(scope="module")
def dump_log(tmp_path_factory):
    """A serial dump read back: quantised rates, a µs clock, a few lost frames."""
    from attlog.io.readers import read_log
    from attlog.simulation.dump import write_simulation_dump

    p = tmp_path_factory.mktemp("stream") / "f.bin"
    write_simulation_dump(p, duration=60.0, seed=2, faults="loss=1e-3")
    return read_log(str(p))


def _stats(imu, mag, size, rate=np.inf, cap=1 << 20):
    acc = StatsAccumulator(rate, cap=cap)
    for chunk in log_chunks(imu, mag, size):
        acc.add(chunk)
    return acc.finish()


def _same_stats(a: LogStats, b: LogStats) -> None:
    for name in a.__dataclass_fields__:
        va, vb = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(va, vb, err_msg=name)


@pytest.mark.parametrize("rate", [np.inf, 50.0, 7.0])
@pytest.mark.parametrize("size", [1, 7, 333, 5000])
def test_streamed_statistics_equal_the_whole_log_ones(dump_log, size, rate):
    imu, mag = dump_log.imu, dump_log.mag
    if size == 1:
        imu = ImuSamples(imu.t[:800], imu.omega_b[:800], imu.f_b[:800])
    _same_stats(_stats(imu, mag, size, rate), LogStats.of(imu, mag, rate))


def test_streamed_saturation_levels_of_a_clipped_rail():
    t = np.arange(0, 200, 0.01)
    w = np.column_stack([8 * np.sin(t), 0.2 * np.sin(2 * t), np.round(3 * np.sin(0.3 * t) / 0.01) * 0.01])
    w[:, 0] = np.clip(w[:, 0], -4.0, 4.0)
    imu = ImuSamples(t, w, np.tile([0.0, 0.0, -9.8], (t.shape[0], 1)))
    whole = LogStats.of(imu, None)
    assert whole.saturation[0] == pytest.approx(4.0, rel=1e-5) and np.all(np.isinf(whole.saturation[1:]))
    for size in (17, 1000, 7777):
        _same_stats(_stats(imu, None, size), whole)


def test_streamed_statistics_refuse_what_they_cannot_give_exactly():
    t = np.arange(0, 100, 0.01)
    w = np.zeros((t.shape[0], 3))
    w[:, 0] = np.sin(t)
    w[::50, 0] = 5.0  # a coarse rail far above the rest: the rule needs readings 80 % below the top
    imu = ImuSamples(t, w, np.zeros((t.shape[0], 3)))
    _same_stats(_stats(imu, None, 100), LogStats.of(imu, None))  # every distinct reading kept: exact
    with pytest.raises(NotStreamable):  # only those near the top kept: refused
        _stats(imu, None, 100, cap=100)
    acc = StatsAccumulator(cap=100)
    jitter = ImuSamples(np.cumsum(np.random.default_rng(0).uniform(0.009, 0.011, 5000)), w[:5000], w[:5000])
    with pytest.raises(NotStreamable):
        for chunk in log_chunks(jitter, None, 1000):
            acc.add(chunk)


@pytest.mark.parametrize("size", [1, 97, 1000, 4096])
def test_initialisation_from_chunks_equals_one_pass(flight, size):
    cfg = EkfConfig()
    imu, mag = flight.imu, flight.mag
    one = initialise(imu, mag, cfg)
    stats = LogStats.of(imu, mag)
    read = []

    def chunks():
        for c in log_chunks(imu, mag, size):
            read.append(c.offset)
            yield c.imu, c.mag

    ch = initialise_chunks(chunks, cfg, n_imu=len(imu), dt_median=stats.dt_median, n_mag=len(mag))
    np.testing.assert_array_equal(ch.x0, one.x0)
    np.testing.assert_array_equal(ch.P0, one.P0)
    assert ch.still == one.still and ch.field_norm == one.field_norm
    assert one.still is not None and one.still.t_end < 30.0
    assert read[-1] < one.still.stop + 50  # only the chunks up to the first moving window (0.5 s) were read


def test_initialisation_without_a_still_start(flight):
    cfg = EkfConfig()
    moving = simulate("paper-flight", duration=60.0, seed=1).log
    imu = ImuSamples(moving.imu.t[3000:] - moving.imu.t[3000], moving.imu.omega_b[3000:], moving.imu.f_b[3000:])
    mag = MagSamples(moving.mag.t[600:] - moving.imu.t[3000], moving.mag.m_b[600:])
    one = initialise(imu, mag, cfg)
    assert one.still is None
    stats = LogStats.of(imu, mag)
    for size in (5, 300):
        ch = initialise_chunks(lambda: ((c.imu, c.mag) for c in log_chunks(imu, mag, size)), cfg, n_imu=len(imu),
                               dt_median=stats.dt_median, n_mag=len(mag))
        np.testing.assert_array_equal(ch.x0, one.x0)
        np.testing.assert_array_equal(ch.P0, one.P0)


def test_gyro_integration_in_chunks(flight):
    imu = flight.imu
    q0 = np.array([0.9, 0.1, -0.2, 0.3])
    q0 /= np.linalg.norm(q0)
    one = integrate_gyro(imu, q0, np.full(3, 0.01), np.full(3, 1.01), max_dt=0.1).q_nb
    g = GyroIntegrator(q0, np.full(3, 0.01), np.full(3, 1.01), max_dt=0.1)
    parts = [g.step(c.imu).q_nb for c in log_chunks(imu, None, 777)]
    np.testing.assert_array_equal(np.concatenate(parts), one)


def test_sensor_models_convert_rows_independently():
    from attlog.calibration.device_profile import load_device_profile

    model = load_device_profile(None)
    rng = np.random.default_rng(5)
    raw = rng.integers(0, 1024, size=(1000, 3)).astype(float)
    whole = model.gyro.apply(raw)
    np.testing.assert_array_equal(np.concatenate([model.gyro.apply(raw[i:i + 1]) for i in range(1000)]), whole)
