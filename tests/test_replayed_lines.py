"""Lines out of time order in a text dump or a CSV log (a stretch sent again, or sent ahead of its
place): the longest time-increasing run of lines is kept, the short out-of-order stretch is
dropped and counted ("time not increasing", "duplicate time" for a line at the time of the one
kept before it), whether the file is read whole (text dump) or block by block (CSV)."""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from attlog.io import line_stream
from attlog.io.tables import reader as csv_log
from attlog.io.tables.reader import LOOKAHEAD, read_csv_log
from attlog.io.text_dump import read_text_dump


def _lines(ks) -> bytes:
    """One IMU line per tick k (time k/100 s; gyro x = k: the line's tag)."""
    return b"".join(f"{k / 100:.2f},{k},0,0,0,0,-9.8\r\n".encode() for k in ks)


R = range
# lines (ticks in file order), ticks kept, counts
CASES = {
    # ticks 20-24 sent ahead of their place, then the stream from 10 on (20-24 again among it)
    "a stretch sent ahead of its place": ([*R(10), *R(20, 25), *R(10, 31)], list(R(31)), {"time not increasing": 5}),
    "a longer stretch sent ahead": ([*R(10), *R(50, 70), *R(10, 101)], list(R(101)), {"time not increasing": 20}),
    "a stretch from far ahead, not repeated": ([*R(10), *R(900, 906), *R(10, 40)], list(R(40)),
                                               {"time not increasing": 6}),
    "two stretches sent ahead": ([*R(5), *R(30, 33), *R(5, 20), *R(60, 64), *R(20, 80)], list(R(80)),
                                 {"time not increasing": 7}),
    # what the reader already did: a stretch sent again later, a lone line from ahead
    "a stretch sent again later": ([*R(20), *R(10, 15), *R(20, 31)], list(R(31)), {"time not increasing": 5}),
    "a lone line from ahead": ([*R(10), 100, *R(10, 20)], list(R(20)), {"time not increasing": 1}),
    "a lone line from ahead, last but one": ([*R(10), 100, 10], list(R(11)), {"time not increasing": 1}),
    # the clock steps back for good: the lines before the step stay, the repeated times go
    "the clock steps back": ([*R(21), *R(17, 41)], list(R(41)), {"time not increasing": 3, "duplicate time": 1}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_text_dump_keeps_the_timeline(case):
    ticks, kept, counts = CASES[case]
    log = read_text_dump(_lines(ticks))
    assert log.imu.omega_b[:, 0].astype(int).tolist() == kept
    np.testing.assert_allclose(log.imu.t, np.array(kept) / 100 - kept[0] / 100, rtol=0, atol=1e-12)
    assert log.report.skipped == counts and log.report.rows == len(ticks)


@pytest.mark.parametrize("block", [64, 200, 1 << 20])
@pytest.mark.parametrize("case", list(CASES))
def test_csv_keeps_the_timeline_block_by_block(tmp_path: Path, monkeypatch, case, block):
    ticks, kept, counts = CASES[case]
    p = tmp_path / "x.csv"
    p.write_bytes(b"t,gx,gy,gz,ax,ay,az\r\n" + _lines(ticks))
    monkeypatch.setattr(csv_log, "LineStream", functools.partial(line_stream.LineStream, block_size=block))
    log = read_csv_log(p)
    assert log.imu.omega_b[:, 0].astype(int).tolist() == kept
    np.testing.assert_allclose(log.imu.t, np.array(kept) / 100 - kept[0] / 100, rtol=0, atol=1e-12)
    assert log.report.skipped == counts and log.report.rows == len(ticks)


@pytest.mark.parametrize("n", [LOOKAHEAD // 2, LOOKAHEAD // 2 + 1, LOOKAHEAD])
def test_a_stretch_ahead_is_dropped_up_to_half_the_look_ahead(n):
    """The decision looks LOOKAHEAD lines ahead: a stretch sent ahead of up to half of that is
    dropped; a longer one outweighs the lines after it in that window and is kept, and those
    lines go (counted) until the stream passes the stretch."""
    ticks = [*R(10), *R(1000, 1000 + n), *R(10, 1000 + n + 20)]
    log = read_text_dump(_lines(ticks))
    tags = log.imu.omega_b[:, 0].astype(int).tolist()
    if n <= LOOKAHEAD // 2:
        assert tags == list(R(1000 + n + 20))
        assert log.report.skipped == {"time not increasing": n}
    else:
        assert tags == [*R(10), *R(1000, 1000 + n + 20)]
        # lost: the lines from 10 to 999, then the stretch's own times again (the last one at the top)
        assert log.report.skipped == {"time not increasing": (1000 - 10) + (n - 1), "duplicate time": 1}


# ---------------------------------------------------------------- the rule, by its definition

def _longest_rise(values) -> int:
    best: list[int] = []  # best[j]: length of the longest strictly increasing run ending at j
    for j, v in enumerate(values):
        best.append(1 + max((best[i] for i in range(j) if values[i] < v), default=0))
    return max(best, default=0)


def _by_definition(t: list[float]) -> tuple[list[int], list[int], list[int]]:
    """kept, not increasing, duplicate indices, one candidate at a time (csv_log._decide's rule)."""
    kept, back, dup, top = [], [], [], -np.inf
    for i, x in enumerate(t):
        if x < top:
            back.append(i)
            continue
        if x == top:
            dup.append(i)
            continue
        above = [v for v in t[i + 1:i + 1 + LOOKAHEAD] if v > top]
        with_x, without = 1 + _longest_rise([v for v in above if v > x]), _longest_rise(above)
        prev = t[i - 1] if i else np.nan
        nxt = t[i + 1] if i + 1 < len(t) else np.nan
        nxt2 = t[i + 2] if i + 2 < len(t) else -np.inf
        spike = x > nxt and prev < nxt and x > nxt2
        if with_x > without or (with_x == without and not spike):
            kept.append(i)
            top = x
        else:
            back.append(i)
    return kept, back, dup


hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies


@st.composite
def _times(draw):
    """A rising timeline with stretches moved ahead or sent again, lone lines from anywhere."""
    t = list(range(draw(st.integers(0, 200))))
    for _ in range(draw(st.integers(0, 6))):
        if not t:
            break
        a = draw(st.integers(0, len(t) - 1))
        b = min(len(t), a + draw(st.integers(1, 80)))
        to = draw(st.integers(0, len(t)))
        kind = draw(st.sampled_from(["move", "copy", "line"]))
        if kind == "line":
            t.insert(to, draw(st.integers(-5, 400)))
        else:
            chunk = t[a:b]
            if kind == "move":
                del t[a:b]
                to = min(to, len(t))
            t[to:to] = chunk
    return [float(x) for x in t]


@hypothesis.settings(max_examples=200, deadline=None, derandomize=True, database=None)
@hypothesis.given(t=_times(), blocks=st.lists(st.integers(1, 150), min_size=1, max_size=8))
def test_the_streaming_rule_is_the_rule_whatever_the_blocks(t, blocks):
    kept, back, dup = _by_definition(t)
    assert sorted(kept + back + dup) == list(range(len(t)))
    assert all(t[a] < t[b] for a, b in zip(kept, kept[1:]))
    arr = np.array(t)
    keep_m, back_m, dup_m = csv_log._order(arr)
    assert (np.flatnonzero(keep_m).tolist(), np.flatnonzero(back_m).tolist(), np.flatnonzero(dup_m).tolist()) \
        == (kept, back, dup)
    stream = csv_log._Stream(1)
    got_back, got_dup = [], []
    at = 0
    for size in [*blocks, len(t)]:
        b = arr[at:at + size]
        r, d, _ = stream.feed(b, b[:, None].copy(), np.arange(at, at + b.size))
        got_back += r.tolist()
        got_dup += d.tolist()
        at += b.size
    r, d, _ = stream.feed(arr[:0], np.zeros((0, 1)), np.arange(0), final=True)
    got_back += r.tolist()
    got_dup += d.tolist()
    t_kept, (v_kept,) = stream.kept((1,))
    assert t_kept.tolist() == [t[i] for i in kept] and v_kept[:, 0].tolist() == t_kept.tolist()
    assert (sorted(got_back), sorted(got_dup)) == (back, dup)
