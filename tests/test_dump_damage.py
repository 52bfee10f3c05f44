"""Random damage to a small simulated flight written as a text dump and as a serial binary dump
(hypothesis), read end to end (read_log: sniffing, the reader, the validity checks). What is
read is the intact log's samples, bit for bit, at their own times; every loss is counted in the
read report; nothing but a one-line LogFormatError is raised; the filter gives a finite attitude.

A text line has no checksum: a flipped digit can make another plausible number, which no reader
can tell. The text test therefore tracks which cells of which line the damage touched and asks
the exact match of every cell it did not touch (as tests/test_csv_damage.py does); a cell
replaced by an impossible number (1e155, nan, inf) must come out NaN, and be counted, or drop
its line. Serial frames carry a CRC: every sample read must be an intact one, exactly.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from attlog.errors import LogFormatError
from attlog.io.readers import read_log
from attlog.io.validity import MAX_FIELD_UT, MAX_RATE_RADPS, MAX_SPECIFIC_FORCE_MPS2
from attlog.simulation import simulate

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies
SETTINGS = hypothesis.settings(max_examples=150, deadline=None, derandomize=True, database=None,
                               suppress_health_check=list(hypothesis.HealthCheck))


@functools.lru_cache(maxsize=1)
def flight():
    """A 4 s still flight at 50 Hz with a 10 Hz magnetometer."""
    return simulate("static", duration=4.0, rate=50.0, mag_rate=10.0, seed=3).log


def assert_one_line(exc: LogFormatError, path: Path) -> None:
    text = str(exc)
    assert "\n" not in text and text.isprintable() and text.startswith(str(path)), text


def assert_sane(log) -> None:
    """Times increase; no value beyond what a sensor can read; the filter's attitude is finite."""
    from attlog.pipeline import estimate

    for t in (log.imu.t, log.mag.t if log.mag is not None else np.zeros(0)):
        assert np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)
    for v, bound in ((log.imu.omega_b, MAX_RATE_RADPS), (log.imu.f_b, MAX_SPECIFIC_FORCE_MPS2),
                     (log.mag.m_b if log.mag is not None else np.zeros((0, 3)), MAX_FIELD_UT)):
        assert not np.any(np.abs(v[np.isfinite(v)]) > bound)
    assert "retimed" not in log.meta.extra
    q = estimate(log).ekf.result.q_nb
    assert q.shape == (len(log.imu), 4) and np.all(np.isfinite(q))


# --------------------------------------------------------------------------------------------
# Text dump
# --------------------------------------------------------------------------------------------

ABSURD = ["1e155", "-1e155", "1e400", "-1e400", "nan", "NaN", "inf", "-inf", "1e308"]
JUNK = ["", "abc", "1e", ".", "--1", "0x10", "1,5", "\x00", "é"]


@pytest.fixture(scope="module")
def text_intact(tmp_path_factory):
    """(lines of the intact dump, per line the IMU row index or -1 and the mag row index or -1,
    the intact log read back)."""
    from attlog.io.text_dump import write_text_dump

    p = tmp_path_factory.mktemp("text") / "f.txt"
    write_text_dump(p, flight(), banner=True)
    log = read_log(str(p), "text-dump")
    assert log.report.skipped == {"banner/noise lines": 3} and log.meta.extra["t_first_s"] == 0.0
    lines = p.read_bytes().decode("ascii").split("\r\n")[:-1]
    imu_row = {t: i for i, t in enumerate(log.imu.t)}
    mag_row = {t: i for i, t in enumerate(log.mag.t)}
    origin = []
    for ln in lines:
        cells = ln.split(",")
        if len(cells) < 7:
            origin.append((-1, -1))
            continue
        t = float(cells[0])
        origin.append((imu_row[t] if cells[1] else -1, mag_row[t] if len(cells) == 10 and cells[7] else -1))
    assert sum(i >= 0 for i, _ in origin) == len(log.imu) and sum(m >= 0 for _, m in origin) == len(log.mag)
    return lines, origin, log


@st.composite
def text_damage(draw, n_lines: int):
    """A list of damage operations on the dump's lines."""
    ops = []
    for _ in range(draw(st.integers(1, 6))):
        kind = draw(st.sampled_from(["absurd", "absurd", "junk", "flip", "insert", "delete", "duplicate",
                                     "noise line", "truncate"]))
        line = draw(st.integers(0, n_lines + 20))
        if kind in ("absurd", "junk"):
            ops.append((kind, line, draw(st.integers(0, 9)), draw(st.sampled_from(ABSURD if kind == "absurd" else JUNK))))
        elif kind in ("flip", "insert", "delete"):
            ops.append((kind, line, draw(st.integers(0, 80)), draw(st.integers(1, 255))))
        elif kind == "duplicate":
            ops.append((kind, line, draw(st.integers(1, 30)), draw(st.integers(0, 60))))
        elif kind == "noise line":
            ops.append((kind, line, draw(st.sampled_from(["OK", "ERR buffer overrun", ",,,,,,", "1,2,3"]))))
        else:
            ops.append((kind, draw(st.floats(0, 1))))
    return ops


def damage_text(lines: list[str], origin: list, ops: list) -> tuple[bytes, list]:
    """The damaged file and, per line, [text, origin line index or None, touched columns]."""
    rows = [[ln, k if origin[k] != (-1, -1) else None, set()] for k, ln in enumerate(lines)]
    truncate = None
    for op in ops:
        kind, at = op[0], op[1]
        if kind == "truncate":
            truncate = at
            continue
        i = at % len(rows)
        text, org, touched = rows[i]
        if kind in ("absurd", "junk"):
            cells = text.split(",")
            j = op[2] % len(cells)
            cells[j] = op[3]
            rows[i] = [",".join(cells), org, touched | {j}]
        elif kind in ("flip", "insert", "delete"):
            pos = op[2] % (len(text) + 1)
            if kind == "flip" and pos < len(text):
                text = text[:pos] + chr((ord(text[pos]) ^ op[3]) & 0x7F or 0x20) + text[pos + 1:]
            elif kind == "insert":
                text = text[:pos] + chr(op[3] & 0x7F or 0x20) + text[pos:]
            elif kind == "delete":
                text = text[:pos] + text[pos + 1:]
            # the cells changed, or every cell when the line no longer splits the same
            old, new = rows[i][0].split(","), text.split(",")
            changed = set(range(10)) if len(old) != len(new) else {j for j, (a, b) in enumerate(zip(old, new)) if a != b}
            rows[i] = [text, org, touched | changed]
        elif kind == "duplicate":
            chunk = [[t, o, set(c)] for t, o, c in rows[i:i + op[2]]]
            k = min(len(rows), i + len(chunk) + op[3])  # lines sent again later (a terminal's replay)
            rows[k:k] = chunk
        else:
            rows.insert(i, [op[2], None, set()])
    data = "".join(t + "\r\n" for t, _, _ in rows).encode("latin-1")
    if truncate is not None:
        cut = int(truncate * len(data))
        data = data[:cut]
        kept = data.decode("latin-1").split("\r\n")
        rows = [r for r in rows[:len(kept)]]
        if rows and len(kept) <= len(rows) and kept[-1] != rows[len(kept) - 1][0]:  # the last line cut
            last = rows[len(kept) - 1]
            rows[len(kept) - 1] = [kept[-1], last[1], set(range(10))]
        if kept[-1] == "":
            rows = rows[:len(kept) - 1]
    return data, rows


def sensor_cells(j: int) -> set[int]:
    """The cells of the sensor whose reading cell j holds (gyro 1-3, accelerometer 4-6, magnetometer 7-9)."""
    first = 1 + 3 * ((j - 1) // 3)
    return {first, first + 1, first + 2}


@SETTINGS
@hypothesis.given(data=st.data())
def test_text_dump_damage_keeps_intact_samples_and_counts_every_loss(tmp_path_factory, text_intact, data) -> None:
    lines, origin, intact = text_intact
    ops = data.draw(text_damage(len(lines)))
    raw, rows = damage_text(lines, origin, ops)
    p = tmp_path_factory.getbasetemp() / "damaged.txt"
    p.write_bytes(raw)
    try:
        log = read_log(str(p), "text-dump")
    except LogFormatError as exc:
        assert_one_line(exc, p)
        hypothesis.event("LogFormatError")
        return
    hypothesis.event("read" + (" with losses counted" if log.report.skipped else ""))
    t0 = log.meta.extra["t_first_s"]
    rep = log.report
    # a kept sample is an intact one in every cell the damage left alone, at its own time
    streams = [("imu", log.imu.t, np.column_stack([log.imu.omega_b, log.imu.f_b]),
                intact.imu.t, np.column_stack([intact.imu.omega_b, intact.imu.f_b]), 1, 0)]
    if log.mag is not None:
        streams.append(("mag", log.mag.t, log.mag.m_b, intact.mag.t, intact.mag.m_b, 7, 1))
    nan_samples = 0
    for name, t, vals, t_int, v_int, col0, which in streams:
        by_origin: dict[int, list[set]] = {}
        for _, org, touched in rows:
            if org is not None and origin[org][which] >= 0:
                by_origin.setdefault(origin[org][which], []).append(touched)
        for k in range(len(t)):
            nan_samples += bool(np.isnan(vals[k]).any())
            ok = False
            for i, touch_sets in by_origin.items():
                for touched in touch_sets:
                    if 0 not in touched and t_int[i] - t0 != t[k]:
                        continue
                    if all(col0 + c in touched or vals[k, c] == v_int[i, c]
                           or (np.isnan(vals[k, c]) and touched & sensor_cells(col0 + c))  # the sensor's sample
                           for c in range(vals.shape[1])):
                        ok = True
                        break
                if ok:
                    break
            assert ok, (name, t[k], vals[k], ops)
            for c in range(vals.shape[1]):  # an impossible number given is NaN when read
                if np.isfinite(vals[k, c]) and vals[k, c] != 0:
                    assert abs(vals[k, c]) < 1e150, (name, vals[k], ops)
    assert nan_samples <= rep.counts.get("non-finite values", 0) + rep.skipped.get("out-of-range values", 0) \
        + rep.skipped.get("all-zero readings", 0)
    # every line is a kept sample or counted; an untouched intact line present is read
    n_lines = sum(1 for text, _, _ in rows if text.strip())
    assert rep.rows == n_lines
    assert n_lines <= len(log.imu) + (len(log.mag) if log.mag is not None else 0) + rep.total_skipped
    present = {org for text, org, touched in rows if org is not None and not touched}
    read_imu = set((intact.imu.t[np.isin(intact.imu.t - t0, log.imu.t)]).tolist())
    missing = [org for org in present if origin[org][0] >= 0 and intact.imu.t[origin[org][0]] not in read_imu]
    assert len(missing) <= rep.skipped.get("time not increasing", 0) + rep.skipped.get("duplicate time", 0), \
        (missing, rep, ops)
    if np.count_nonzero(np.isfinite(log.imu.omega_b).all(1) & np.isfinite(log.imu.f_b).all(1)) >= 2:
        assert_sane(log)


# --------------------------------------------------------------------------------------------
# Serial binary dump
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def serial_intact(tmp_path_factory):
    """(dump bytes, IMU and MAG samples by absolute device time (µs): raw counts and SI values)."""
    from attlog.simulation.dump import write_simulation_dump

    p = tmp_path_factory.mktemp("serial") / "f.bin"
    write_simulation_dump(p, scenario="static", duration=4.0, rate=50.0, mag_rate=10.0, seed=3, header_every_s=1.0)
    data = p.read_bytes()
    raw, log = read_serial_pair(p)
    assert raw.report.total_skipped == 0 and len(log.imu) == 201 and len(log.mag) == 40
    return data, serial_samples(raw, log)


def read_serial_pair(p: Path):
    from attlog.io.serial_reader import read_serial

    return read_serial(str(p))


def serial_samples(raw, log) -> tuple[dict, dict]:
    t0 = raw.meta.extra["t0_device_us"]

    def key(t):
        return [(t0 + int(round(x * 1e6))) % 2**32 for x in t]

    imu = {k: (np.hstack([g, a]), np.hstack([w, f])) for k, g, a, w, f in
           zip(key(raw.imu_t), raw.gyro, raw.accel, log.imu.omega_b, log.imu.f_b)}
    mag = {k: (c, m) for k, c, m in zip(key(raw.mag_t), raw.mag, log.mag.m_b)} if log.mag is not None else {}
    return imu, mag


SERIAL_DAMAGE = st.one_of(
    st.tuples(st.just("flip"), st.floats(0, 1, exclude_max=True), st.integers(0, 7)),
    st.tuples(st.just("insert"), st.floats(0, 1), st.binary(min_size=1, max_size=40)),
    st.tuples(st.just("delete"), st.floats(0, 1, exclude_max=True), st.integers(1, 8)),
    st.tuples(st.just("truncate"), st.floats(0, 1, exclude_max=True)),
    st.tuples(st.just("resend"), st.floats(0, 1, exclude_max=True), st.integers(1, 600), st.integers(0, 3000)),
)


def damage_serial(data: bytes, op: tuple) -> bytes:
    kind, frac, *args = op
    at = int(frac * len(data))
    if kind == "flip":
        return data[:at] + bytes([data[at] ^ (1 << args[0])]) + data[at + 1:] if data else data
    if kind == "insert":
        return data[:at] + args[0] + data[at:]
    if kind == "delete":
        return data[:at] + data[at + args[0]:]
    if kind == "truncate":
        return data[:at]
    chunk = data[at:at + args[0]]  # a buffer re-sent after an overrun: a copy later in the stream
    pos = min(len(data), at + len(chunk) + args[1])
    return data[:pos] + chunk + data[pos:]


@SETTINGS
@hypothesis.given(ops=st.lists(SERIAL_DAMAGE, min_size=1, max_size=5))
def test_serial_dump_damage_keeps_only_intact_samples_and_counts_every_loss(tmp_path_factory, serial_intact, ops):
    data, (imu0, mag0) = serial_intact
    for op in ops:
        data = damage_serial(data, op)
    p = tmp_path_factory.getbasetemp() / "damaged.bin"
    p.write_bytes(data)
    try:
        log = read_log(str(p), "attlog-serial")
        raw, _ = read_serial_pair(p)
    except LogFormatError as exc:
        assert_one_line(exc, p)
        hypothesis.event("LogFormatError")
        return
    rep = log.report
    hypothesis.event("read" + (" with losses counted" if rep.total_skipped else ""))
    assert np.array_equal(raw.imu_t, log.imu.t) and rep.rows == raw.report.rows
    imu, mag = serial_samples(raw, log)
    missing_inside = 0
    for kept, whole in ((imu, imu0), (mag, mag0)):
        for k, (counts, si) in kept.items():
            assert k in whole, f"a sample at device time {k} µs was never sent"
            assert np.array_equal(counts, whole[k][0]) and np.array_equal(si, whole[k][1], equal_nan=True), k
        if kept:
            lo, hi = min(kept), max(kept)
            missing_inside += sum(1 for k in whole if lo < k < hi and k not in kept)
    # a sample lost between two read ones is a lost frame (or one dropped for its time, counted)
    assert missing_inside <= rep.skipped["lost frames"] + rep.skipped.get("time not increasing", 0) \
        + rep.skipped.get("malformed frames", 0), (missing_inside, rep, ops)
    lost = len(imu0) + len(mag0) - len(imu) - len(mag)
    if lost and not any(op[0] == "truncate" for op in ops):
        assert rep.total_skipped > 0, (lost, rep, ops)
    assert_sane(log)


def test_damaged_resent_buffer_is_not_a_clock_reset(tmp_path_factory, serial_intact):
    from attlog.io.serial_protocol import FRAME_IMU
    from attlog.io.serial_reader import frame_spans

    data, (imu0, _) = serial_intact
    for op in [("resend", 0.125, 90, 102), ("truncate", 0.5)]:
        data = damage_serial(data, op)
    sp = frame_spans(data)
    at = int(0.25 * len(data))  # the flipped byte: in the first copy of a frame the buffer re-sends
    hit = int(np.flatnonzero(sp["start"] <= at)[-1])
    assert at < sp["start"][hit] + sp["size"][hit] and sp["type"][hit] == FRAME_IMU
    assert np.count_nonzero((sp["seq"] == sp["seq"][hit]) & (sp["t_us"] == sp["t_us"][hit])) == 2
    data = damage_serial(data, ("flip", 0.25, 0))
    p = tmp_path_factory.getbasetemp() / "resent_damaged.bin"
    p.write_bytes(data)
    raw, log = read_serial_pair(p)
    imu, _ = serial_samples(raw, log)
    assert all(k in imu0 for k in imu)
    # every IMU frame up to the cut once, at its own time, but the one damaged (its late copy dropped)
    last_intact = int(sp["t_us"][sp["type"] == FRAME_IMU][-1])
    assert sorted(imu) == sorted(k for k in imu0 if k <= last_intact and k != sp["t_us"][hit])
    skipped = raw.report.skipped
    assert "clock resets" not in skipped and skipped["crc failures"] == 1 and skipped["lost frames"] == 1
    n_resent = int(np.sum(np.unique(np.column_stack([sp["seq"], sp["t_us"]]), axis=0, return_counts=True)[1] - 1))
    assert skipped["duplicates"] == n_resent  # the re-sent frames, the damaged frame's copy among them
