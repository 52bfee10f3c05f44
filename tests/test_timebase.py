import numpy as np

from attlog.timebase import is_bursty, regular_time_base


def test_bursty_host_stamps_get_their_steady_rate_back():
    rng = np.random.default_rng(0)
    true_t = np.arange(2000) * 0.01
    # the PC reads its buffer every ~50 ms and stamps 5 samples within 1–2 ms
    stamps = np.floor(true_t / 0.05) * 0.05 + 0.05 + (np.arange(2000) % 5) * 0.0004 + rng.uniform(0, 2e-4, 2000)
    assert is_bursty(stamps) and not is_bursty(true_t)
    t = regular_time_base(stamps)
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(np.diff(t), 0.01, rtol=1e-3)
    # the steady line keeps the stamps' mean latency and removes the bursts around it
    assert abs((t - true_t).mean() - (stamps - true_t).mean()) < 1e-3
    assert np.abs((t - true_t) - (t - true_t).mean()).max() < 1e-3


def test_real_gaps_are_kept():
    t = np.concatenate([np.arange(500) * 0.01, 20 + np.arange(500) * 0.01])
    burst = np.floor(t / 0.04) * 0.04  # bursty, with a 15 s gap in the middle
    burst = burst + np.arange(1000) * 1e-6
    out = regular_time_base(burst)
    assert np.all(np.diff(out) > 0)
    gap = np.diff(out).max()
    assert 14 < gap < 16


def test_a_long_gap_is_not_a_burst():
    """A steady 50 Hz stream with half of it lost in one gap: the mean step is twice the median,
    but the gap is left out of the mean (steps over GAP_STEPS mean steps), so the stream is not
    re-timed — streamed (logstats' table of steps) as in one array."""
    from attlog.estimation.logstats import _StreamClock

    t = np.concatenate([np.arange(100) * 0.02, 10.0 + np.arange(100) * 0.02])
    assert np.median(np.diff(t)) < 0.5 * (t[-1] - t[0]) / (t.shape[0] - 1)  # the old rule's trap
    assert not is_bursty(t)
    clock = _StreamClock(1 << 10)
    for part in np.array_split(t, 7):
        clock.add(part)
    assert not clock.bursty()
    burst = np.floor(t / 0.1) * 0.1 + np.arange(t.shape[0]) * 1e-6  # 5 samples per 0.1 s read, same gap
    assert is_bursty(burst)
