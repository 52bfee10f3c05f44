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
