"""Damaged and hostile CSV input: decompression bombs, huge lines, line ends of every kind, and
random damage to a small valid log (hypothesis). The reader keeps every intact sample and
counts every dropped row, in bounded memory, and raises nothing but a one-line LogFormatError.
"""
from __future__ import annotations

import functools
import json
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from attlog.errors import LogFormatError
from attlog.io import line_stream
from attlog.io.tables import reader as csv_log
from attlog.io.tables.reader import read_csv_log
from attlog.io.line_stream import LINE_LIMIT, LineStream, drop_bad_lines

MIB = 1 << 20
GIB = 1 << 30
HEADER = b"t,gx,gy,gz,ax,ay,az,mx,my,mz\n"
ROW = b"0.01,0.1,0.2,0.3,0.0,0.0,9.8,20.0,0.0,40.0\n"


def gzip_member(data: bytes) -> bytes:
    """One gzip member holding data."""
    z = zlib.compressobj(9, zlib.DEFLATED, 16 + zlib.MAX_WBITS)
    return z.compress(data) + z.flush()


def gzip_bomb(pattern: bytes, n: int, head: bytes = b"") -> bytes:
    """A gzip file of `head` then `pattern` repeated to about n bytes: one member of 64 MiB
    compressed once and repeated (a valid multi-member stream; about 1000:1)."""
    unit = 64 * MIB
    member = gzip_member(pattern * (unit // len(pattern)))
    return (gzip_member(head) if head else b"") + member * (n // unit)


# --------------------------------------------------------------------------------------------
# Decompression bombs and huge lines, in bounded memory
# --------------------------------------------------------------------------------------------

# The measuring process imports nothing big, so that its child's peak RSS is the reader's own.
_MEASURE = r"""
import json, resource, subprocess, sys
code = '''
import json, sys
from attlog.errors import LogFormatError
from attlog.io.tables.reader import read_csv_log
from attlog.io.readers import read_log
from attlog.compare import load_attitude
try:
    if sys.argv[2] == "table":
        print(json.dumps({"attitudes": len(load_attitude(sys.argv[1]))}))
    else:
        log = read_csv_log(sys.argv[1]) if sys.argv[2] == "csv" else read_log(sys.argv[1], sys.argv[2])
        print(json.dumps({"imu": len(log.imu), "skipped": log.report.skipped}))
except LogFormatError as exc:
    print(json.dumps({"error": str(exc)}))
'''
run = subprocess.run([sys.executable, "-c", code, *sys.argv[1:]], capture_output=True, text=True)
out = json.loads(run.stdout) if run.returncode == 0 else {"crash": run.stderr[-2000:]}
out["peak_mb"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
print(json.dumps(out))
"""


def read_measured(path: Path, how: str = "csv") -> dict:
    """read_csv_log(path) ("csv"; a format: read_log, "table": compare's load_attitude) in a fresh
    process: its result (or error) and its peak RSS (MB)."""
    run = subprocess.run([sys.executable, "-c", _MEASURE, str(path), how], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert "crash" not in out, out["crash"]
    return out


JUNK = b"hello world junk\n"
N_JUNK = 16 * (64 * MIB // len(JUNK))
N_ROWS = 4 * (64 * MIB // len(ROW))
BOMBS = {
    # name: (file bytes, words of the one-line error)
    "1 GiB of zeros": (lambda: gzip_bomb(b"\0", GIB), "line 1 is longer than 1 MiB"),
    "header, then 1 GiB of zeros": (lambda: gzip_bomb(b"\0", GIB, HEADER), "skipped 1 of 1 rows (overlong line: 1)"),
    "header, then 1 GiB of junk lines": (lambda: gzip_bomb(JUNK, GIB, HEADER),
                                         f"skipped {N_JUNK} of {N_JUNK} rows (wrong field count: {N_JUNK})"),
    "header, then 256 MiB of one valid row": (lambda: gzip_bomb(ROW, GIB // 4, HEADER),
                                              f"only 1 IMU sample; at least 2 are needed; skipped {N_ROWS - 1} of "
                                              f"{N_ROWS} rows (duplicate time: {N_ROWS - 1})"),
}


@pytest.mark.parametrize("name", list(BOMBS))
def test_decompression_bomb_is_one_line_in_bounded_memory(tmp_path: Path, name: str) -> None:
    make, words = BOMBS[name]
    p = tmp_path / "bomb.csv.gz"
    p.write_bytes(make())
    assert p.stat().st_size < 5 * MIB
    out = read_measured(p)
    assert "error" in out, out
    assert words in out["error"] and "\n" not in out["error"] and str(p) in out["error"], out
    assert out["peak_mb"] < 1000, out


TEXT_DUMP_HEAD = (b"attlog-sim serial console\nboard: simulated IMU streaming at 100 Hz\npress any key to stop\n"
                  b"0,0.02,0.01,-0.002,-0.37,-0.25,-9.77\n0.005,,,,,,,10.08,-16.08,-13.08\n")


@pytest.mark.parametrize("how, name, make", [
    ("text-dump", "dump.txt.gz", lambda: gzip_bomb(b"0.01,0.1,0.2,0.3,0.0,0.0,9.8\n", GIB, TEXT_DUMP_HEAD)),
    ("table", "est.csv.gz", lambda: gzip_bomb(b"0.1,1,0,0,0\n", GIB, b"t,q_w,q_x,q_y,q_z\n")),
])
def test_bomb_read_whole_is_refused_before_it_fills_memory(tmp_path: Path, how: str, name: str, make) -> None:
    p = tmp_path / name
    p.write_bytes(make())
    out = read_measured(p, how)
    assert out["error"].startswith(f"{p}: the gzip stream expands more than 50 times"), out
    assert "a decompression bomb, not a log" in out["error"] and out["peak_mb"] < 1000, out


def test_compressible_log_read_whole_is_not_refused(tmp_path: Path) -> None:
    from attlog.io.tables.source import EXPANSION_FLOOR, _read_source

    rows = "".join(f"{i * 0.01:.2f},0.002,0.001,0.003,0.1,0.2,9.8\n" for i in range(2_000_000))  # constant: 16:1
    data = TEXT_DUMP_HEAD + rows.encode()
    p = tmp_path / "still.txt.gz"
    p.write_bytes(gzip_member(data))
    assert len(data) > EXPANSION_FLOOR and p.stat().st_size * 10 < len(data)
    assert _read_source(p) == (data, str(p), True, False)


def test_line_of_50_mb_is_skipped_and_counted_in_bounded_memory(tmp_path: Path) -> None:
    p = tmp_path / "commas.csv"
    rows = [b"%d,0.1,0.2,0.3,0.0,0.0,9.8,20.0,0.0,40.0\n" % i for i in range(10)]
    p.write_bytes(HEADER + b"".join(rows[:5]) + b"," * (50 * MIB) + b"\n" + b"".join(rows[5:]))
    out = read_measured(p)
    assert out == {"imu": 10, "skipped": {"overlong line": 1}, "peak_mb": out["peak_mb"]}
    assert out["peak_mb"] < 1000, out


@pytest.mark.parametrize("line", [b"," * (2 * MIB), b"t" * (2 * MIB) + b",gx"])
def test_huge_header_line_is_one_line_error(tmp_path: Path, line: bytes) -> None:
    p = tmp_path / "header.csv"
    p.write_bytes(line + b"\n" + ROW)
    with pytest.raises(LogFormatError, match=r"line 1 is longer than 1 MiB") as err:
        read_csv_log(p)
    assert "\n" not in str(err.value) and str(p) in str(err.value)


def test_header_with_too_many_cells_is_one_line_error(tmp_path: Path) -> None:
    p = tmp_path / "wide.csv"
    p.write_bytes(b"t,gx,gy,gz,ax,ay,az" + b",x" * 100_000 + b"\n" + ROW)
    with pytest.raises(LogFormatError, match=r"the header has 100007 cells; an IMU log has at most 4096"):
        read_csv_log(p)


def test_line_of_exactly_the_limit_is_read(tmp_path: Path) -> None:
    p = tmp_path / "long.csv"
    pad = b" " * (LINE_LIMIT - len(ROW))  # a number's spaces are trimmed: the row is valid
    p.write_bytes(HEADER + b"0," + pad + ROW[5:] + b"0.02" + ROW[4:] + b"0.03" + b"," * (LINE_LIMIT + 1) + b"\n")
    log = read_csv_log(p)
    assert len(log.imu) == 2 and log.report.skipped == {"overlong line": 1}


def test_long_lines_across_blocks_are_dropped_and_counted() -> None:
    import io

    good = b"1,2,3\n"
    data = good * 3 + b"x" * (LINE_LIMIT + 5) + b"\r\n" + good + b"y" * (3 * LINE_LIMIT) + b"\n" + good + b"z" * (LINE_LIMIT + 1)
    for size in (1000, 65536, LINE_LIMIT // 3, 2 * LINE_LIMIT, 16 * LINE_LIMIT):
        lines = LineStream(io.BytesIO(data).read, "x", block_size=size)
        kept = b"".join(bytes(b) for b in lines.blocks())
        assert kept.replace(b"\n", b"") == good.replace(b"\n", b"") * 5, size
        assert lines.overlong == 3, size


def test_drop_bad_lines_counts_as_pyarrow_does() -> None:
    kept, wrong, comment = drop_bad_lines(b"1,2,3\n1,2\n  #x,\n\t# y\n\n1,2,3\r4,5\r\n6,7,8", 3)
    assert (kept, wrong, comment) == (b"1,2,3\n\n1,2,3\r6,7,8", 2, 2)


# --------------------------------------------------------------------------------------------
# Line ends, blocks and gzip members
# --------------------------------------------------------------------------------------------


def _rows(n: int, t0: int = 0) -> list[bytes]:
    """n rows of the default schema at integer times."""
    return [b"%d,%d,0,0,0,0,9.8,20,0,40" % (t0 + i, i) for i in range(n)]


@pytest.mark.parametrize("end", [b"\n", b"\r\n", b"\r"])
def test_every_line_end_is_a_line_end(tmp_path: Path, end: bytes) -> None:
    p = tmp_path / "ends.csv"
    p.write_bytes(end.join([b"# declination_deg: 3", HEADER.strip(), *_rows(5)]) + end)
    log = read_csv_log(p)
    assert log.imu.t.tolist() == [0, 1, 2, 3, 4] and not log.report.skipped
    assert log.meta.extra["world"].declination_deg == 3


@pytest.mark.parametrize("block", [64, 100, 1000])
def test_small_blocks_give_the_same_log(tmp_path: Path, monkeypatch, block: int) -> None:
    rows = _rows(200)
    rows[50] = rows[50] + b",extra"
    rows[120] = b"# note"
    rows[130] = rows[130].replace(b"9.8", b"abc")
    rows[150] = rows[149]
    rows[170] = b"3" + rows[170][1:]
    p = tmp_path / "x.csv"
    p.write_bytes(HEADER + b"\n".join(rows) + b"\n")
    whole = read_csv_log(p)
    monkeypatch.setattr(csv_log, "LineStream", functools.partial(line_stream.LineStream, block_size=block))
    cut = read_csv_log(p)
    assert np.array_equal(cut.imu.t, whole.imu.t) and np.array_equal(cut.imu.f_b, whole.imu.f_b)
    assert np.array_equal(cut.mag.m_b, whole.mag.m_b)
    assert cut.report == whole.report
    assert whole.report.skipped == {"wrong field count": 1, "comment line": 1, "non-numeric": 1,
                                    "time not increasing": 1, "duplicate time": 1}


def test_multi_member_and_truncated_gzip(tmp_path: Path) -> None:
    rows = _rows(20)
    members = gzip_member(HEADER + b"\n".join(rows[:10]) + b"\n") + gzip_member(b"\n".join(rows[10:]) + b"\n")
    p = tmp_path / "m.csv.gz"
    p.write_bytes(members + b"\0\0\0 trailing garbage")
    log = read_csv_log(p)
    assert len(log.imu) == 20 and not log.report.skipped and log.meta.format == "csv.gz"
    p.write_bytes(members[:-30])
    log = read_csv_log(p)
    assert 10 <= len(log.imu) < 20 and log.report.skipped.get("truncated file") == 1
    p.write_bytes(b"\x1f\x8b" + b"\xff" * 100)
    with pytest.raises(LogFormatError, match="not a valid gzip file"):
        read_csv_log(p)


# --------------------------------------------------------------------------------------------
# attlog compare reads attitude tables
# --------------------------------------------------------------------------------------------


def _attitude_table(path: Path, rows: list[str]) -> Path:
    """An attitude table (t, q_w..q_z in NED) of these rows at path."""
    path.write_text("# world_frame: NED\nt,q_w,q_x,q_y,q_z\n" + "\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("bad, words", [
    ("0.5,abc,0,0,0", "column q_w: 1 cell(s) not a number (the first in data row 6: 'abc')"),
    ("x,1,0,0,0", "column t: 1 cell(s) not a number (the first in data row 6: 'x')"),
    ("0.01,1,0,0,0", "times must increase: t = 0.01 after 0.4 (1 time(s) not later than the one before)"),
])
def test_compare_refuses_a_damaged_table_in_one_line(tmp_path: Path, bad: str, words: str) -> None:
    from attlog.compare import load_attitude

    rows = [f"{k / 10},1,0,0,0" for k in range(10)]
    rows[5] = bad
    p = _attitude_table(tmp_path / "est.csv", rows)
    with pytest.raises(LogFormatError) as err:
        load_attitude(str(p))
    assert str(err.value) == f"{p}: {words}"


def test_compare_cli_names_the_cell(tmp_path: Path) -> None:
    rows = [f"{k / 10},1,0,0,0" for k in range(10)]
    ref = _attitude_table(tmp_path / "ref.csv", rows)
    rows[3] = "0.3,\x1b[31m,0,0,0"
    est = _attitude_table(tmp_path / "est.csv", rows)
    run = subprocess.run([sys.executable, "-m", "attlog", "compare", str(est), str(ref)], capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 1 and run.stdout == ""
    assert run.stderr == f"attlog: error: {est}: column q_w: 1 cell(s) not a number (the first in data row 4: '\\x1b[31m')\n"


def test_compare_keeps_rows_without_attitude_out(tmp_path: Path) -> None:
    from attlog.compare import load_attitude

    rows = [f"{k / 10},1,0,0,0" for k in range(10)]
    rows[2] = "0.2,nan,nan,nan,nan"
    rows[4] = "0.4,,,,"
    rows[6] = "0.6,0,0,0,0"
    track = load_attitude(str(_attitude_table(tmp_path / "est.csv", rows)))
    assert len(track) == 7 and np.all(np.isfinite(track.q_nb))
    with pytest.raises(LogFormatError, match="fewer than two attitudes"):
        load_attitude(str(_attitude_table(tmp_path / "one.csv", ["0,1,0,0,0"])))


# --------------------------------------------------------------------------------------------
# Random damage to a small valid log (property test)
# --------------------------------------------------------------------------------------------

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

COLUMNS = ["t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"]
JUNK_CELLS = ["", " ", "abc", "nan", "-NaN", "inf", "-inf", "1e400", "-1e400", "1e308", "-1e308", "1e-400",
              "0x10", "1e", ".", "+", "--1", " 5 ", "5 6", "#", "\x00", "é", "1,5", "1e5", "0"]
JUNK_TEXT = st.text(alphabet=st.characters(blacklist_characters="\r\n", blacklist_categories=("Cs",)), max_size=6)


def intact_rows(seed: int, n: int) -> list[list[str | None]]:
    """n rows of the default schema with increasing times; each an IMU row, a magnetometer row
    or both (None: an empty cell)."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        kind = rng.choice(3, p=[0.4, 0.4, 0.2])
        cells: list[str | None] = [repr(i * 0.01)] + [repr(float(v)) for v in np.round(rng.normal(size=9), 4)]
        if kind == 1:
            cells[7:] = [None] * 3
        elif kind == 2:
            cells[1:7] = [None] * 6
        rows.append(cells)
    return rows


@st.composite
def damaged_logs(draw):
    """(intact rows, damaged lines, file bytes, gzip?): each damaged line is [text, origin row or
    None, set of altered columns]."""
    rows = intact_rows(draw(st.integers(0, 1000)), draw(st.integers(4, 20)))
    lines = [[",".join(c or "" for c in r), i, set()] for i, r in enumerate(rows)]
    for _ in range(draw(st.integers(0, 6))):
        if not lines:
            break
        i = draw(st.integers(0, len(lines) - 1))
        kind = draw(st.sampled_from(["cell", "cell", "duplicate", "truncate", "insert", "delete", "cut file"]))
        text, origin, altered = lines[i]
        if kind == "cell":
            cells = text.split(",")
            j = draw(st.integers(0, len(cells) - 1))
            cells[j] = draw(st.one_of(st.sampled_from(JUNK_CELLS), JUNK_TEXT))
            lines[i] = [",".join(cells), origin, altered | {j}]
        elif kind == "duplicate":
            lines.insert(i, [text, origin, set(altered)])
        elif kind in ("truncate", "cut file"):
            k = draw(st.integers(0, len(text)))
            lines[i] = [text[:k], origin, altered | {text[:k].count(",")}]
            if kind == "cut file":
                del lines[i + 1:]
        elif kind == "insert":
            junk = draw(st.one_of(JUNK_TEXT, st.sampled_from([",,,,,,,,,", "#,1,2,3,4,5,6,7,8,9", "  ",
                                                              "nan,1,2,3,4,5,6,7,8,9", "abc,1,2,3,4,5,6,,,"])))
            lines.insert(i, [junk, None, set()])
        else:
            del lines[i]
    ends = [draw(st.sampled_from(["\n", "\n", "\r\n", "\r"])) for _ in lines]
    body = "".join(text + end for (text, _, _), end in zip(lines, ends))
    data = ("# t_first_s: 0.0\n" + ",".join(COLUMNS) + "\n" + body).encode("utf-8")
    return rows, lines, data, draw(st.booleans())


def _matches(sample: np.ndarray, cols: list[int], rows: list, lines: list) -> bool:
    """sample (values of columns cols) equals an intact row in every column no damage touched."""
    for r, row in enumerate(rows):
        touched = set().union(*(a for _, origin, a in lines if origin == r))
        if all(j in touched or (row[j] is not None and float(row[j]) == v) for j, v in zip(cols, sample)):
            return True
    return False


@settings(max_examples=600, deadline=None)
@given(case=damaged_logs(), block=st.sampled_from([64, 200, 1 << 24]))
def test_random_damage_keeps_intact_samples_and_counts_every_dropped_row(tmp_path_factory, case, block) -> None:
    from unittest import mock

    rows, lines, data, compressed = case
    p = tmp_path_factory.mktemp("fuzz") / ("log.csv.gz" if compressed else "log.csv")
    if compressed:  # two gzip members, split anywhere
        k = len(data) // 3
        data = gzip_member(data[:k]) + gzip_member(data[k:])
    p.write_bytes(data)
    with mock.patch.object(csv_log, "LineStream", functools.partial(line_stream.LineStream, block_size=block)):
        try:
            log = read_csv_log(p)
        except LogFormatError as exc:
            assert "\n" not in str(exc) and str(p) in str(exc)
            hypothesis.event("LogFormatError")
            return
    hypothesis.event("read" + (" with damage counted" if log.report.skipped else ""))
    streams = [(log.imu.t, np.column_stack([log.imu.t, log.imu.omega_b, log.imu.f_b]), list(range(7)))]
    if log.mag is not None:
        streams.append((log.mag.t, np.column_stack([log.mag.t, log.mag.m_b]), [0, 7, 8, 9]))
    for t, samples, cols in streams:
        assert np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)
        for sample in samples:
            assert _matches(sample, cols, rows, lines), (sample, lines)
    n_lines = sum(1 for text, _, _ in lines if text)
    assert log.report.rows == n_lines
    kept = len(log.imu) + (len(log.mag) if log.mag is not None else 0)
    assert n_lines <= kept + log.report.total_skipped
    if all(origin is not None and not altered for _, origin, altered in lines) and \
            [origin for _, origin, _ in lines] == list(range(len(rows))):
        assert not log.report.skipped
        assert kept == sum((r[1] is not None) + (r[7] is not None) for r in rows)


@settings(max_examples=300, deadline=None)
@given(times=st.lists(st.integers(0, 12), min_size=0, max_size=40), cuts=st.lists(st.integers(0, 40), max_size=6))
def test_streamed_order_decides_as_the_whole_array_does(times, cuts) -> None:
    from attlog.io.tables.reader import _NO_ROWS, _Stream, _order

    t = np.array(times, dtype=float)
    keep, back, dup = _order(t)
    st_ = _Stream(1)
    flagged = [[], []]
    bounds = sorted({0, len(t), *(c for c in cuts if c <= len(t))})
    for a, b in zip(bounds[:-1], bounds[1:]):
        for j, rows in enumerate(st_.feed(t[a:b], t[a:b, None], np.arange(a, b))[:2]):
            flagged[j].extend(rows.tolist())
    for j, rows in enumerate(st_.feed(t[:0], t[:0, None], _NO_ROWS, final=True)[:2]):
        flagged[j].extend(rows.tolist())
    kept_t, (kept_v,) = st_.kept((1,))
    assert kept_t.tolist() == t[keep].tolist() and kept_v[:, 0].tolist() == t[keep].tolist()
    assert sorted(flagged[0]) == np.flatnonzero(back).tolist()
    assert sorted(flagged[1]) == np.flatnonzero(dup).tolist()
