"""Logs larger than memory: every stage of `attlog run` fed chunk by chunk gives the bits of one
pass."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.estimation.gyro_integration import GyroIntegrator, integrate_gyro
from attlog.estimation.initialisation import initialise, initialise_chunks
from attlog.estimation.logstats import LogStats, NotStreamable, StatsAccumulator
from attlog.types import ImuSamples, MagSamples, log_chunks


@pytest.fixture(scope="module")
def flight(paper_flight_60s):
    return paper_flight_60s.log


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


def test_initialisation_without_a_still_start(flight, simulated):
    cfg = EkfConfig()
    moving = simulated("paper-flight", duration=60.0, seed=1).log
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


# ------------------------------------------------------------------ the whole pipeline


@pytest.fixture(scope="module")
def dump(tmp_path_factory):
    """A serial dump with faults (lost and repeated frames, flipped bits, a cut end)."""
    from attlog.simulation.dump import write_simulation_dump

    p = tmp_path_factory.mktemp("pipe") / "f.bin"
    write_simulation_dump(p, duration=120.0, seed=3, faults="loss=1e-3,flips=1e-5,dups=1e-3,truncate")
    return p


@pytest.fixture(scope="module")
def short_dump(tmp_path_factory):
    """The first half of the bytes of the shortest paper flight's serial dump (60 s; the 20 s
    still start and 10 s of manoeuvres, cut mid-frame), with the same kinds of faults, denser:
    for runs in chunks so small that their cost is per chunk."""
    from attlog.simulation.dump import write_simulation_dump

    d = tmp_path_factory.mktemp("pipe")
    write_simulation_dump(d / "whole.bin", duration=60.0, seed=3, faults="loss=3e-3,flips=3e-5,dups=3e-3")
    data = (d / "whole.bin").read_bytes()
    (d / "short.bin").write_bytes(data[: len(data) // 2])
    return d / "short.bin"


@pytest.mark.parametrize("byte_chunk", [4096, 100_003])
def test_serial_dump_streamed_in_chunks_is_the_dump_read_whole(dump, byte_chunk):
    from attlog.io.readers import read_log
    from attlog.pipeline.sources import SerialFileSource

    from attlog.pipeline.sources import MemorySource

    whole = read_log(str(dump))
    mem = MemorySource(whole, config=EkfConfig(), chunk_samples=1000)
    src = SerialFileSource(dump, chunk_samples=1000, byte_chunk=byte_chunk, config=EkfConfig())
    _same_stats(src.stats, mem.stats)
    assert src.mag_delay == mem.mag_delay
    assert src.report == whole.report
    assert src.meta.extra == whole.meta.extra
    ref = list(mem.chunks())
    got = list(src.chunks())
    assert len(got) == len(ref)
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a.imu.t, b.imu.t)
        np.testing.assert_array_equal(a.imu.omega_b, b.imu.omega_b)
        np.testing.assert_array_equal(a.imu.f_b, b.imu.f_b)
        np.testing.assert_array_equal(a.mag_or_empty().t, b.mag_or_empty().t)
        np.testing.assert_array_equal(a.mag_or_empty().m_b, b.mag_or_empty().m_b)
        assert (a.offset, a.next_t_imu, a.next_t_mag) == (b.offset, b.next_t_imu, b.next_t_mag)


def _same_run(one, s) -> None:
    d1, d2 = one.to_dict(), s.to_dict()
    for k in ("outputs", "elapsed_s"):
        d1.pop(k), d2.pop(k)
    assert d1 == d2


@pytest.mark.parametrize("suffix", [".parquet", ".csv", ".csv.gz"])
def test_run_in_chunks_writes_the_bytes_of_one_pass(dump, tmp_path, suffix):
    """Chunked and one-pass outputs are the same bytes
    (table and figures' data), for the dump read whole and streamed from the file."""
    from attlog import pipeline

    one = pipeline.run(str(dump), str(tmp_path / f"one{suffix}"), None, chunk_samples=1 << 30)
    for name, kw in {"c777": dict(chunk_samples=777), "stream": dict(chunk_samples=5000, in_memory_bytes=0)}.items():
        s = pipeline.run(str(dump), str(tmp_path / f"{name}{suffix}"), None, **kw)
        assert (tmp_path / f"{name}{suffix}").read_bytes() == (tmp_path / f"one{suffix}").read_bytes(), name
        _same_run(one, s)
    assert one.samples > 10_000 and one.read_skipped["lost frames"] > 0


def test_run_streamed_in_three_sample_chunks_writes_the_bytes_of_one_pass(short_dump, tmp_path):
    """Chunks shorter than the magnetometer's period (5 IMU samples), streamed from the file:
    still the bytes of one pass."""
    from attlog import pipeline

    one = pipeline.run(str(short_dump), str(tmp_path / "one.parquet"), None, chunk_samples=1 << 30)
    s = pipeline.run(str(short_dump), str(tmp_path / "stream3.parquet"), None, chunk_samples=3, in_memory_bytes=0)
    assert (tmp_path / "stream3.parquet").read_bytes() == (tmp_path / "one.parquet").read_bytes()
    _same_run(one, s)
    assert one.samples > 2_500
    assert all(one.read_skipped[k] > 0 for k in ("lost frames", "duplicates", "crc failures", "truncated frame")), \
        one.read_skipped


def test_large_serial_dumps_are_streamed_others_read_whole(dump, sim_file):
    from attlog.pipeline.sources import MemorySource, SerialFileSource, open_source

    assert isinstance(open_source(str(dump), in_memory_bytes=0), SerialFileSource)
    cli_defaults = {"fmt": None, "layout": None, "profile": None, "imu_topic": None, "mag_topic": None,
                    "time": "header", "frame": None}  # what `attlog run` passes
    assert isinstance(open_source(str(dump), cli_defaults, in_memory_bytes=0), SerialFileSource)
    assert isinstance(open_source(str(dump)), MemorySource)
    csv = sim_file("f.csv", duration=60.0, seed=1)
    assert isinstance(open_source(str(csv), in_memory_bytes=0), MemorySource)


def test_figures_of_a_run_in_chunks_equal_the_whole_array_ones(flight):
    from attlog.pipeline import FigureSink, estimate
    from attlog.report.axes import envelope_computed, flag_spans
    from attlog.report.figures import attitude_lines

    est = estimate(flight, EkfConfig())
    n = len(est.ekf.result)
    for size, mp in ((n, 20000), (333, 1000), (1, 50)):
        sink = FigureSink(n, len(est.accel_mag), False, max_points=mp)
        for piece in est.pieces(size):
            sink.add(piece)
        for name, track in (("gyro", est.gyro), ("accel+mag", est.accel_mag)):
            for (x1, y1), (x2, y2) in zip(sink.lines[name].lines(), attitude_lines(track, mp)):
                np.testing.assert_array_equal(x1, x2)
                np.testing.assert_array_equal(y1, y2)
        r = est.result
        b, sb = np.degrees(r.bias_b[:, 1]), np.degrees(r.sigma_bias[:, 1])
        want = envelope_computed(r.t, lambda a, c: (b[a:c] - sb[a:c], b[a:c], b[a:c] + sb[a:c]), mp)
        got = sink.bands[(0, 1)].envelope()
        for u, v in zip([*got[0], *got[1]], [*want[0], *want[1]]):
            np.testing.assert_array_equal(u, v)
        meas = est.ekf.measurements
        assert sink.gated.finish() == flag_spans(meas.t, meas.gated.astype(np.uint8), 1)


def test_span_accumulator_edge_cases():
    from attlog.report.axes import flag_spans
    from attlog.report.streaming import SpanAccumulator

    rng = np.random.default_rng(1)
    for _ in range(50):
        n = int(rng.integers(1, 40))
        t = np.cumsum(rng.uniform(0.1, 1.0, n))
        on = rng.random(n) < 0.4
        want = flag_spans(t, on.astype(np.uint8), 1)
        for size in (1, 2, 5, n):
            acc = SpanAccumulator()
            for a in range(0, n, size):
                acc.add(t[a:a + size], on[a:a + size])
            assert acc.finish() == want


@pytest.fixture(scope="module")
def late_dump(tmp_path_factory, paper_flight_300s):
    """A serial dump whose magnetometer is stamped 40 ms late (its delay estimated and removed)."""
    from attlog.calibration.device_profile import device_model_to_counts, load_device_profile_info
    from attlog.io.serial_protocol import HeaderInfo
    from attlog.io.serial_writer import write_serial_dump
    from attlog.types import RawImuLog

    info = load_device_profile_info(None)
    log = paper_flight_300s.log
    c = device_model_to_counts(info, log.imu.omega_b, log.imu.f_b, log.mag.m_b)
    raw = RawImuLog(log.imu.t, c.gyro, c.accel, log.mag.t + 0.04, c.mag)
    header = HeaderInfo(device_id=info.device_id, adc_ref_mv=int(round(info.adc_reference_mv)),
                        adc_bits=info.adc_bits, imu_rate_hz=100.0, mag_rate_hz=20.0,
                        gyro_range_dps=tuple(int(round(v)) for v in info.gyro_range_dps),
                        accel_range_mg=int(round(info.accel_range_g * 1000)), mag_range_ut=int(round(info.mag_range_ut)))
    p = tmp_path_factory.mktemp("late") / "late.bin"
    write_serial_dump(p, raw, header)
    return p


@pytest.mark.parametrize("prefix", [None, 12_000])
def test_the_magnetometer_delay_is_removed_in_chunks_as_in_one_pass(late_dump, tmp_path, monkeypatch, prefix):
    """The delay is estimated on the log's first MAG_DELAY_SAMPLES IMU samples, whether the log
    is in memory (run_ekf, estimate, a MemorySource) or streamed from the file."""
    import attlog.estimation.ekf as ekf
    from attlog import pipeline
    from attlog.io.tables.reader import read_attitude_table
    from attlog.io.readers import read_log
    from attlog.pipeline.sources import open_source

    if prefix is not None:
        monkeypatch.setattr(ekf, "MAG_DELAY_SAMPLES", prefix)
    streamed = open_source(str(late_dump), in_memory_bytes=0, chunk_samples=4000)
    whole = open_source(str(late_dump))
    assert abs(streamed.mag_delay.delay_s - 0.04) <= 0.003
    assert streamed.mag_delay == whole.mag_delay
    pipeline.run(str(late_dump), str(tmp_path / "s.parquet"), None, in_memory_bytes=0, chunk_samples=4000)
    pipeline.run(str(late_dump), str(tmp_path / "w.parquet"), None)
    assert (tmp_path / "s.parquet").read_bytes() == (tmp_path / "w.parquet").read_bytes()
    est = pipeline.estimate(read_log(str(late_dump)), EkfConfig())
    assert est.ekf.mag_delay == whole.mag_delay
    from attlog.schema import result_columns

    cols, _ = read_attitude_table(tmp_path / "s.parquet")
    want = result_columns(est.result, est.gyro, est.accel_mag, est.ekf.measurements.imu_index)
    for name, v in want.items():  # the streamed run is the in-memory API's estimate, bit for bit
        np.testing.assert_array_equal(cols[name], v, err_msg=name)


def test_an_interrupted_background_writer_does_not_hang():
    """Ctrl-C while the writer thread is stuck (stdout piped into a reader that stopped reading):
    abort returns while the write is still stuck, the rows waiting behind it are dropped, and
    the thread ends once the stuck write does."""
    import threading

    from attlog.io.tables.writers import TableWriter, _Background

    entered, gate = threading.Event(), threading.Event()
    written = []

    class Stuck(TableWriter):
        def write(self, columns):
            written.append(columns)
            entered.set()
            gate.wait(120)  # released below; the bound only keeps a broken run from hanging

    bg = _Background(Stuck(), depth=1)
    try:
        bg.write({"n": 1})
        assert entered.wait(60)  # the thread is inside the stuck write
        bg.write({"n": 2})  # waits in the queue behind it
        aborter = threading.Thread(target=bg.abort, daemon=True)
        aborter.start()
        aborter.join(60)  # a guard against a hang, not a time bound: the outcome is asserted
        assert not aborter.is_alive(), "abort waited for the stuck write"
        assert bg.aborted and bg.thread.is_alive() and not gate.is_set()
    finally:
        gate.set()
    bg.thread.join(60)
    assert not bg.thread.is_alive()
    assert written == [{"n": 1}]  # the waiting rows were dropped, never written


def test_a_smoothed_run_in_chunks_writes_the_bytes_of_the_smoother_in_memory(dump, tmp_path):
    """--smooth streams: forward pass to disk, backward pass, forward again with the smoothed rows
    (pipeline.smoothed_stream). Its output is the bytes of the whole-array smoother's
    (estimate(smooth=True) then write_outputs), and its summary the same."""
    from attlog import pipeline
    from attlog.io.readers import read_log

    est = pipeline.estimate(read_log(str(dump)), EkfConfig(), smooth=True)
    whole = tmp_path / "whole.parquet"
    pipeline.write_outputs(est, whole, str(dump))
    ref = pipeline.summarize(est, str(dump)).to_dict()
    for name, kw in {"c777": dict(chunk_samples=777), "stream": dict(chunk_samples=5000, in_memory_bytes=0)}.items():
        s = pipeline.run(str(dump), str(tmp_path / f"{name}.parquet"), None, smooth=True, **kw)
        assert (tmp_path / f"{name}.parquet").read_bytes() == whole.read_bytes(), name
        d = s.to_dict()
        for k in ("outputs", "elapsed_s"):
            d.pop(k), ref.pop(k, None)
        assert d == ref and s.smoothed


@pytest.mark.skipif(not __import__("os").path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_under_the_smoother_is_one_clear_error(dump, tmp_path, monkeypatch):
    """The smoother's temporary file cannot be written (a full disk: /dev/full): the run fails
    with one line that names the file's directory and TMPDIR, and leaves no output."""
    from attlog import pipeline
    from attlog.estimation import smoother

    monkeypatch.setattr(smoother.tempfile, "TemporaryFile", lambda **kw: open("/dev/full", "w+b"))
    out = tmp_path / "s.parquet"
    with pytest.raises(OSError, match="smoother's temporary file .*TMPDIR"):
        pipeline.run(str(dump), str(out), None, smooth=True)
    assert not out.exists() and list(tmp_path.iterdir()) == []
