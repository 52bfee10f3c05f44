"""CSV input (docs/formats.md): IMU logs in, and attitude tables read back.

Input: :func:`read_csv_log` reads the default schema ``t,gx,gy,gz,ax,ay,az,mx,my,mz[,qw,qx,qy,qz]``
(s, rad/s, m/s² specific force, µT; empty cells where a sensor did not sample; rows are the
union of the sensors' timestamps) or any other column layout and units described by a
:class:`ColumnMapping` (Python or TOML, :func:`load_mapping`). Each sensor keeps its own time
base: the IMU stream is built from rows with all six gyro+accel cells, the magnetometer stream
from rows with the three mag cells, the reference attitude from rows with the four q cells.
Damaged rows are dropped and counted by reason in the log's :class:`~attlog.types.ReadReport`
(see ``REASONS``); non-finite sensor *values* are kept (as NaN/inf) and counted.

:func:`read_attitude_table` reads back a table written by attlog.io.tables.writers (CSV with
leading ``# key: value`` lines, or Parquet with the metadata in its schema).

Input is read as a stream (attlog.io.line_stream: gzip decompressed as it is read, lines over
1 MiB skipped and counted), in blocks of 16 MiB of whole lines, each parsed by pyarrow's CSV
reader with float64 column types (what ``pandas.read_csv(engine="pyarrow")`` runs underneath);
a block with non-numeric cells is read again with every cell as text and converted cell by cell
(pandas.to_numeric), so that only the damaged rows are lost. Lines with the wrong number of
fields are removed from their block and counted first. Only the kept samples are held.
"""
from __future__ import annotations

import dataclasses
import math
import re
from bisect import bisect_left
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from ...errors import ConfigError, LogFormatError
from ...geometry.quaternion import dcm_to_quat, quat_multiply
from ...types import AttitudeTrack, ImuLog, ImuSamples, LogMeta, MagSamples, ReadReport
from ...world import World
from ..line_stream import LineStream, drop_bad_lines, open_stream
from ..text import printable
from .header import mapping_from_header
from .mapping import ACCEL_UNITS, BROAD_HEADER, GYRO_UNITS, MAG_UNITS, ColumnMapping
from .source import _PARQUET_MAGIC, PathLike, _read_preamble, _read_source, _split_preamble

#: Reasons counted in ReadReport.skipped, in the order they are tested. A row is counted
#: once per reason that applies to it (a row can lose its mag part and keep its IMU part).
REASONS = (
    "overlong line",  # longer than LINE_LIMIT (1 MiB; no IMU row is): skipped unread
    "wrong field count",  # a line with more or fewer cells than the header
    "comment line",  # a '#' line after the header
    "non-numeric",  # a used cell that is not a number (garbage); the whole row is dropped
    "non-finite time",  # empty, NaN or infinite time cell
    "partial sensor row",  # some but not all cells of a sensor group (that group is dropped)
    "no sensor data",  # a time and nothing else
    "time not increasing",  # earlier than a kept sample of the same stream, or a short stretch out of order
    "duplicate time",  # same time as the previous kept sample of the stream (later row dropped)
    "non-finite values",  # NaN/inf sensor values: KEPT, counted so the user knows
    "truncated file",  # the gzip stream ended early (counted once; the tail is lost)
)

#: Most cells a header may have (an IMU log has a few dozen columns at most).
MAX_COLUMNS = 4096

#: A number as Arrow's float parser takes it (after trimming whitespace).
_NUMBER_RE = r"^[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|inf|infinity|nan)$"
_NON_SPACE = re.compile(rb"\S")


class _BadRows:
    """pyarrow's handler of rows with the wrong number of cells. Armed (the first pass over a
    block) it stops the parse at the first one, so that drop_bad_lines can remove them all at
    numpy speed; disarmed it skips and counts whatever is left."""

    def __init__(self, armed: bool) -> None:
        self.armed = armed
        self.tripped = False
        self.wrong = 0
        self.comment = 0

    def __call__(self, row: Any) -> str:
        if self.armed:
            self.tripped = True
            return "error"
        try:
            text = row.text or ""
        except Exception:  # noqa: BLE001 - the row is skipped whatever its text
            text = ""
        if text.lstrip(" \t").startswith("#"):
            self.comment += 1
        else:
            self.wrong += 1
        return "skip"


def _read_arrow(body: bytes, names: list[str], needed: list[str], as_text: bool, handler: _BadRows) -> pa.Table:
    """The needed columns of a block of lines, as float64 (or text), by pyarrow's CSV reader."""
    kind = pa.string() if as_text else pa.float64()
    return pacsv.read_csv(
        pa.BufferReader(pa.py_buffer(body)),
        read_options=pacsv.ReadOptions(
            # latin-1 maps every byte to a character: no decoding error can stop the parse
            column_names=names, encoding="latin-1", block_size=1 << 22
        ),
        parse_options=pacsv.ParseOptions(quote_char=False, invalid_row_handler=handler),
        convert_options=pacsv.ConvertOptions(
            include_columns=needed,
            column_types={c: kind for c in needed},
            null_values=[""],
            strings_can_be_null=True,
        ),
    )


@dataclass
class _Block:
    """One block of whole lines on its way to columns, and the lines dropped from it."""

    body: bytes
    wrong: int = 0
    comment: int = 0
    cleaned: bool = False


def _parse(block: _Block, names: list[str], needed: list[str], as_text: bool, label: str) -> pa.Table | None:
    """The block's table (float64 columns, or text), None when a float cell is not a number.
    Rows with the wrong number of cells are removed from block.body and counted on the way."""
    while True:
        handler = _BadRows(armed=not block.cleaned)
        try:
            table = _read_arrow(block.body, names, needed, as_text, handler)
        except pa.ArrowInvalid as exc:
            if handler.tripped:
                block.body, block.wrong, block.comment = drop_bad_lines(block.body, len(names))
                block.cleaned = True
                if not len(block.body):
                    return _empty_table(needed, as_text)
                continue
            if not as_text:
                return None
            raise LogFormatError(f"{label}: cannot parse CSV: {_first_line(exc)}") from None
        except pa.ArrowException as exc:
            raise LogFormatError(f"{label}: cannot parse CSV: {_first_line(exc)}") from None
        block.wrong += handler.wrong
        block.comment += handler.comment
        return table


def _empty_table(needed: list[str], as_text: bool) -> pa.Table:
    """A table of the needed columns with no rows."""
    kind = pa.string() if as_text else pa.float64()
    return pa.table({c: pa.array([], kind) for c in needed})


@dataclass
class _Cells:
    """The used cells of one block: values (NaN where absent), presence, rows with a
    non-numeric cell, and the lines of the block that were no rows."""

    values: dict[str, np.ndarray]
    present: dict[str, np.ndarray]
    nonnum: np.ndarray
    wrong: int
    comment: int

    @property
    def n(self) -> int:
        """Rows parsed."""
        return self.nonnum.shape[0]


def _cells(body: bytes, names: list[str], needed: list[str], label: str) -> _Cells:
    """The used cells of a block of whole lines: the float64 fast path, or (when some cell is
    not a number) every cell as text converted one by one, so that only the damaged rows go."""
    block = _Block(body)
    table = _parse(block, names, needed, False, label) if len(body) else _empty_table(needed, False)
    if table is not None:
        values = {c: table.column(c).to_numpy() for c in needed}
        present = {c: pc.is_valid(table.column(c)).to_numpy() for c in needed}
        return _Cells(values, present, np.zeros(table.num_rows, bool), block.wrong, block.comment)
    table = _parse(block, names, needed, True, label)
    values, present = {}, {}
    nonnum = np.zeros(table.num_rows, bool)
    for c in needed:
        s = pc.utf8_trim_whitespace(table.column(c))
        absent = pc.fill_null(pc.equal(s, ""), True).to_numpy(zero_copy_only=False)
        numeric = pc.fill_null(pc.match_substring_regex(s, _NUMBER_RE, ignore_case=True), False)
        nonnum |= ~absent & ~numeric.to_numpy(zero_copy_only=False)
        try:
            v = pc.cast(pc.if_else(numeric, s, pa.scalar(None, pa.string())), pa.float64())
            values[c] = np.asarray(v.to_numpy(), dtype=np.float64)
        except pa.ArrowInvalid:  # a spelling the regex admits but Arrow does not: go slow
            import pandas as pd  # pandas only for this rare fallback: CSV reading never loads it otherwise

            v = pd.to_numeric(pd.Series(s.to_numpy(zero_copy_only=False), dtype=object), errors="coerce")
            values[c] = np.asarray(v, dtype=np.float64)
            nonnum |= ~absent & np.isnan(values[c]) & ~_is_nan_word(s)
        present[c] = ~absent
    return _Cells(values, present, nonnum, block.wrong, block.comment)


def _is_nan_word(s: pa.ChunkedArray) -> np.ndarray:
    return pc.fill_null(pc.match_substring_regex(s, r"^[+-]?nan$", ignore_case=True), False).to_numpy(zero_copy_only=False)


def _header_names(header: str) -> list[str]:
    """Header cells, whitespace and surrounding double quotes removed."""
    out = []
    for cell in header.split(","):
        cell = cell.strip()
        if len(cell) >= 2 and cell[0] == cell[-1] == '"':
            cell = cell[1:-1].strip()
        out.append(cell)
    return out


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


#: Candidates a stream looks ahead to decide one (bounded memory: a stream holds this many
#: undecided). A stretch of lines out of time order shorter than half of it is told from the
#: timeline around it.
LOOKAHEAD = 64


def _lis(values: list[float]) -> int:
    """Length of the longest strictly increasing subsequence of `values`."""
    tails: list[float] = []
    for v in values:
        j = bisect_left(tails, v)
        if j == len(tails):
            tails.append(v)
        else:
            tails[j] = v
    return len(tails)


def _decide(t: np.ndarray, k: int, top: float, before: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """keep, not-increasing, duplicate masks of the candidates t[:k] of one stream, in file
    order; t[k:] (LOOKAHEAD of them unless the stream ends) is look-ahead only. `top` is the
    latest time kept before t[0], `before` the candidate just before t[0] (NaN: none); returns
    the new top as well.

    A candidate not later than `top` is dropped (a duplicate when at `top`). A later one is
    kept when keeping it gives the longest time-increasing run through the LOOKAHEAD
    candidates after it: when 1 + the longest run above it is at least the longest run above
    `top` without it (on a tie, a lone forward spike, later than the two after it while the one
    before is earlier than the next, is dropped). So a short stretch out of order, ahead of the
    timeline or behind it, is what goes, never the timeline around it; each decision depends
    only on the LOOKAHEAD candidates after it, so blocks of any size give the same result."""
    m = t.shape[0]
    keep = np.zeros(k, bool)
    back = np.zeros(k, bool)
    dup = np.zeros(k, bool)
    if k == 0:
        return keep, back, dup, top
    # clean[i]: t rises strictly from i over the LOOKAHEAD candidates after it
    desc = np.flatnonzero(~(t[1:] > t[:-1])) + 1
    idx = np.arange(k)
    pos = np.searchsorted(desc, idx, side="right")
    next_desc = np.append(desc, m)[pos]
    not_clean = np.flatnonzero(next_desc <= idx + LOOKAHEAD)
    # stays[i]: t[i] is later than the candidate before it and no candidate of its look-ahead
    # lies between the two; right after a kept candidate, a run of these is kept (each one's
    # look-ahead has nothing between the top and it). Only a candidate that is not clean can
    # have one between in its look-ahead (a clean one has nothing at or before t[i]).
    not_stays = _NO_ROWS
    if not_clean.size:
        prev_t = np.concatenate(([before], t[:k - 1]))
        pad = np.concatenate((t, np.full(LOOKAHEAD, np.inf)))
        win = np.lib.stride_tricks.sliding_window_view(pad[1:], LOOKAHEAD)
        bad = [np.flatnonzero(~(t[:k] > prev_t))]
        for a in range(0, not_clean.size, 16384):
            at = not_clean[a:a + 16384]
            w = win[at]
            bad.append(at[((w > prev_t[at, None]) & (w <= t[at, None])).any(axis=1)])
        not_stays = np.unique(np.concatenate(bad))
    i = 0
    while i < k:
        x = t[i]
        if not x > top:  # behind the timeline: this one and those after it up to one later than top
            j = i + 1
            while j < k:
                seg = t[j:min(k, j + 4096)]
                later = np.flatnonzero(seg > top)
                if later.size:
                    j += int(later[0])
                    break
                j += seg.shape[0]
            seg = t[i:j]
            back[i:j] = seg < top
            dup[i:j] = seg == top
            i = j
            continue
        prev = t[i - 1] if i else before
        if prev == top:
            c = int(np.searchsorted(not_stays, i))
            j = int(not_stays[c]) if c < not_stays.size else k
            if j > i:
                keep[i:j] = True
                top = float(t[j - 1])
                i = j
                continue
        c = int(np.searchsorted(not_clean, i))
        j = int(not_clean[c]) if c < not_clean.size else k
        if j > i:  # a clean rise from a time later than top: all kept
            keep[i:j] = True
            top = float(t[j - 1])
            i = j
            continue
        w = t[i + 1:i + 1 + LOOKAHEAD]
        above = w[w > top]
        if np.any(above <= x):  # a later candidate between top and x: which run is longer?
            with_x = 1 + _lis(above[above > x].tolist())
            without = _lis(above.tolist())
            nxt = t[i + 1] if i + 1 < m else np.nan
            nxt2 = t[i + 2] if i + 2 < m else -np.inf
            spike = x > nxt and prev < nxt and x > nxt2
            take = with_x > without or (with_x == without and not spike)
        else:
            take = True
        if take:
            keep[i] = True
            top = float(x)
        else:
            back[i] = True
        i += 1
    return keep, back, dup, top


def _order(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """keep, not-increasing, duplicate masks for the candidate times of one stream, read whole
    (the rule of _decide)."""
    n = t.shape[0]
    if n < 2 or np.all(np.diff(t) > 0):
        keep = np.ones(n, bool)
        none = np.zeros(n, bool)
        return keep, none, none
    keep, back, dup, _ = _decide(t, n, -np.inf, np.nan)
    return keep, back, dup


class _Stream:
    """One sensor group's candidate samples, in file order, turned into kept samples as blocks
    arrive, by the rule of _decide: a sample is decided once the LOOKAHEAD after it are known."""

    def __init__(self, width: int) -> None:
        self.t = np.zeros(0)
        self.v = np.zeros((0, width))
        self.rows = np.zeros(0, np.int64)
        self.before = np.nan  # time of the candidate just before the pending ones (none yet)
        self.top = -np.inf  # the latest time kept so far
        self.kept_t: list[np.ndarray] = []
        self.kept_v: list[np.ndarray] = []

    @property
    def kept_count(self) -> int:
        """Samples kept so far."""
        return sum(t.shape[0] for t in self.kept_t)

    @property
    def first(self) -> float:
        """Time of the first kept sample (raw units); only when there is one."""
        return float(next(t[0] for t in self.kept_t if t.shape[0]))

    @property
    def frontier(self) -> float:
        """The first row not decided yet (inf when every candidate is decided)."""
        return float(self.rows[0]) if self.rows.size else np.inf

    def feed(self, t: np.ndarray, v: np.ndarray, rows: np.ndarray, final: bool = False) -> tuple[np.ndarray, ...]:
        """Take the next candidates (times, values, row numbers); decide all but the last
        LOOKAHEAD (all when final). Returns the rows found not increasing, duplicate, and kept
        with a non-finite value."""
        p = self.t.shape[0]
        tt = np.concatenate([self.t, t])
        rr = np.concatenate([self.rows, rows])
        m = tt.shape[0]
        k = m if final else max(m - LOOKAHEAD, 0)
        if k == 0:
            self.t, self.rows, self.v = tt, rr, np.concatenate([self.v, v])
            return _NO_ROWS, _NO_ROWS, _NO_ROWS
        keep_mask, back, dup, self.top = _decide(tt, k, self.top, self.before)
        self.before = float(tt[k - 1])
        keep = np.flatnonzero(keep_mask)
        pieces = self._kept_values(v, p, k, keep)
        self.kept_t.append(tt[keep])
        self.kept_v.extend(pieces)
        finite = np.concatenate([np.all(np.isfinite(piece), axis=1) for piece in pieces]) if pieces else keep < 0
        self.v = v[k - p:].copy() if k >= p else np.concatenate([self.v[k:], v])
        self.t, self.rows = tt[k:], rr[k:]
        decided = rr[:k]
        return decided[back], decided[dup], rr[keep][~finite]

    def _kept_values(self, v: np.ndarray, p: int, k: int, keep: np.ndarray) -> list[np.ndarray]:
        """The values of the kept candidates `keep` (indices into the p pending ones, then v),
        in order; the block's own array, not a copy, when all its decided candidates are kept."""
        split = np.searchsorted(keep, p)
        pieces = [self.v[keep[:split]]] if split else []
        new = keep[split:] - p
        if new.size and new.size == k - p:
            pieces.append(v[:k - p])
        elif new.size:
            pieces.append(v[new])
        return pieces

    def kept(self, widths: Sequence[int]) -> tuple[np.ndarray, list[np.ndarray]]:
        """The kept samples: times and the values cut into contiguous parts of these widths
        (gyro 3, accel 3), each piece freed once copied (the samples are held once)."""
        t = np.concatenate(self.kept_t) if self.kept_t else np.zeros(0)
        self.kept_t = [t]
        parts = [np.empty((t.shape[0], w)) for w in widths]
        pos = 0
        self.kept_v.reverse()
        while self.kept_v:
            piece = self.kept_v.pop()
            n = piece.shape[0]
            col = 0
            for part in parts:
                part[pos:pos + n] = piece[:, col:col + part.shape[1]]
                col += part.shape[1]
            pos += n
        return t, parts


_NO_ROWS = np.zeros(0, np.int64)


class _RowSet:
    """Rows flagged for one reason by any sensor group, each counted once."""

    def __init__(self) -> None:
        self.count = 0
        self.held = _NO_ROWS

    def add(self, rows: Sequence[np.ndarray], frontier: float) -> None:
        """Add flagged rows; count those below `frontier` (no group can flag them any more)."""
        allrows = np.concatenate([self.held, *rows])
        done = allrows < frontier
        if done.any():
            self.count += int(np.unique(allrows[done]).size)
        self.held = allrows[~done]


def _choose_mapping(mapping: ColumnMapping | None, header: str, comments: dict[str, str], label: str) -> tuple[ColumnMapping, str]:
    if mapping is not None:
        return mapping, "given"
    names = _header_names(header)
    if "mapping" not in comments and not {"t", "gx", "ax"} <= set(names):
        worded = mapping_from_header(names)
        if worded is not None:
            return worded, "header"
    try:
        name = comments.get("mapping")
        if name is None:
            name = "broad" if ",".join(names) == BROAD_HEADER else "default"
        chosen = ColumnMapping.preset(name)
        overrides = {k: comments[k] for k in ("reference_world", "body_frame") if k in comments}
        if overrides:
            chosen = dataclasses.replace(chosen, **overrides)
    except ConfigError as exc:
        raise LogFormatError(f"{label}: leading comment: {exc}") from None
    return chosen, name


def read_csv_log(path: PathLike, mapping: ColumnMapping | None = None) -> ImuLog:
    """Read a CSV (``.csv``, gzip-compressed ``.csv.gz``, or ``"-"`` for stdin) IMU log.

    With ``mapping=None`` the default schema is assumed, with the "broad" preset (reference
    in ENU) when the header is exactly :data:`BROAD_HEADER`; leading ``# mapping: <preset>``,
    ``# reference_world: ned|enu`` and ``# body_frame: ...`` comments override that choice.

    Times become float64 seconds relative to the first kept sample of any stream (the
    absolute time of t = 0 is stored in ``meta.extra["t_first_s"]``), except in files that
    carry a ``# t_first_s: <s>`` comment (as :func:`write_log_csv` writes): their times are
    already relative and are kept as they are.

    World metadata lines (``# declination_deg: -21.0``, ``inclination_deg``, ``field_ut``,
    ``gravity_mps2``; attlog.world) become ``meta.extra["world"]``, a World.

    The file is read as a stream, block by block (gzip decompressed as it is read), and only
    the kept samples are held: a decompression bomb of junk, zeros or repeated rows is read in
    bounded memory. Lines longer than LINE_LIMIT (1 MiB) are skipped unread and counted.

    Raises LogFormatError (one line, naming the path) for a missing or empty file, a line
    before the header longer than 1 MiB, a header lacking required columns or with more than
    MAX_COLUMNS cells, a world metadata value that is not a number in its range, or fewer than
    two IMU samples.
    """
    with open_stream(path) as src:
        label = src.label
        lines = LineStream(src.read, label)
        comments, header = _read_preamble(lines)
        if header is None:
            raise LogFormatError(f"{label}: empty file (no header line)")
        mapping, mapping_name = _choose_mapping(mapping, header, comments, label)
        names, groups = _columns(header, mapping, label)
        rows = _Rows(mapping.t, groups)
        for body in lines.blocks():
            rows.add(_cells(body, names, [mapping.t, *(c for cols in groups.values() for c in cols)], label))
        rows.finish(overlong=lines.overlong, truncated=src.truncated)
        was_gzip = src.was_gzip
        truncated = src.truncated
    report = rows.report()
    streams = rows.streams
    if not streams["imu"].kept_count:
        raise LogFormatError(
            f"{label}: no IMU rows (rows with numbers in all of {', '.join([mapping.t, *groups['imu']])}); {report.summary_line()}"
        )
    if streams["imu"].kept_count < 2:
        lost = f"; {report.summary_line()}" if report.skipped else ""
        raise LogFormatError(f"{label}: only 1 IMU sample; at least 2 are needed{lost}")

    # Time base --------------------------------------------------------------------------------
    scale = mapping.time_scale
    t0_raw = min(st.first for st in streams.values() if st.kept_count)
    given_first = _float_or_none(comments.get("t_first_s"))
    if given_first is not None:
        t_first_s, origin = given_first, 0.0
    else:
        t_first_s, origin = t0_raw * scale, t0_raw

    def times(t: np.ndarray) -> np.ndarray:
        """Raw times → seconds from the origin, in place."""
        if origin != 0.0:
            t -= origin
        if scale != 1.0:
            t *= scale
        return t

    rot = mapping.rotation_matrix

    def vectors(v: np.ndarray, factor: float) -> np.ndarray:
        """Readings in the file's unit → SI in the body frame (the unit in place)."""
        if factor != 1.0:
            v *= factor
        return v @ rot.T if rot is not None else v

    gyro_factor = GYRO_UNITS[mapping.gyro_unit]
    accel_factor = ACCEL_UNITS[mapping.accel_unit] * mapping.accel_sign
    try:
        imu_t, (gyro, accel) = streams["imu"].kept((3, 3))
        imu = ImuSamples(times(imu_t), vectors(gyro, gyro_factor), vectors(accel, accel_factor))
        mag = None
        if "mag" in streams and streams["mag"].kept_count:
            mag_t, (field,) = streams["mag"].kept((3,))
            mag = MagSamples(times(mag_t), vectors(field, MAG_UNITS[mapping.mag_unit]))
        reference = None
        if "quat" in streams and streams["quat"].kept_count:
            q_t, (q,) = streams["quat"].kept((4,))
            if rot is not None:  # q_wb = q_ws ⊗ q_sb, C_sb = C_bsᵀ
                q = quat_multiply(q, dcm_to_quat(rot.T))
            reference = AttitudeTrack(times(q_t), q, source="reference", world=mapping.reference_world)
    except ValueError as exc:  # e.g. two raw times that round to one after scaling
        raise LogFormatError(f"{label}: {exc}") from None

    try:
        world = World.from_metadata(comments)
    except ValueError as exc:
        raise LogFormatError(f"{label}: {exc}") from None
    meta = LogMeta(
        source=label,
        format="csv.gz" if was_gzip else "csv",
        t0_utc_ns=_int_or_none(comments.get("t0_utc_ns")),
        body_frame=mapping.body_frame,
        extra={
            "t_first_s": t_first_s,
            "mapping": mapping_name,
            "reference_world": mapping.reference_world,
            "comments": comments,
            "truncated": truncated,
        } | ({"world": world} if world is not None else {}),
    )
    return ImuLog(imu=imu, mag=mag, reference=reference, meta=meta, report=report)


def _columns(header: str, mapping: ColumnMapping, label: str) -> tuple[list[str], dict[str, list[str]]]:
    """The names to parse the header's cells by (unused ones made unique and unreadable) and
    the used columns of each group present ("imu", and "mag", "quat" when in the header)."""
    raw_names = _header_names(header)
    if len(raw_names) > MAX_COLUMNS:
        raise LogFormatError(f"{label}: the header has {len(raw_names)} cells; an IMU log has at most {MAX_COLUMNS}")
    groups = {"imu": [*mapping.gyro, *mapping.accel], "mag": list(mapping.mag), "quat": list(mapping.quat)}
    missing = [c for c in [mapping.t, *groups["imu"]] if c not in raw_names]
    if missing:
        shown = printable(header, 120)
        hint = " (cells must be separated by commas)" if "," not in header and (";" in header or "\t" in header) else ""
        raise LogFormatError(f"{label}: header lacks required column(s) {', '.join(missing)} (header: {shown}){hint}")
    for g in ("mag", "quat"):
        have = [c for c in groups[g] if c in raw_names]
        if have and len(have) != len(groups[g]):
            lack = [c for c in groups[g] if c not in raw_names]
            raise LogFormatError(f"{label}: header has {', '.join(have)} but lacks column(s) {', '.join(lack)}")
    groups = {g: cols for g, cols in groups.items() if g == "imu" or all(c in raw_names for c in cols) and cols}
    needed = [mapping.t, *(c for cols in groups.values() for c in cols)]
    for c in needed:
        if raw_names.count(c) > 1:
            raise LogFormatError(f"{label}: column {c!r} appears more than once in the header")
    names = [n if n in needed else f"\x00col{i}" for i, n in enumerate(raw_names)]
    return names, groups


class _Rows:
    """read_csv_log's row classification, block by block: counts by reason (REASONS) and the
    kept samples of each group (_Stream)."""

    def __init__(self, t_name: str, groups: dict[str, list[str]]) -> None:
        self.t_name = t_name
        self.groups = groups
        self.streams = {g: _Stream(len(cols)) for g, cols in groups.items()}
        self.counts = dict.fromkeys(REASONS, 0)
        self.flags = {r: _RowSet() for r in ("time not increasing", "duplicate time", "non-finite values")}
        self.parsed = 0  # rows parsed (lines with the header's number of cells)

    def add(self, cells: _Cells) -> None:
        """Classify the rows of one block and hand each group's candidates to its stream."""
        n = cells.n
        values, present, nonnum = cells.values, cells.present, cells.nonnum
        t_raw = values[self.t_name]
        bad_time = ~nonnum & ~(present[self.t_name] & np.isfinite(t_raw))
        usable = ~nonnum & ~bad_time
        partial = np.zeros(n, bool)
        anything = np.zeros(n, bool)
        flagged: list[tuple[np.ndarray, ...]] = []
        for g, cols in self.groups.items():
            allp = np.logical_and.reduce([present[c] for c in cols])
            anyp = np.logical_or.reduce([present[c] for c in cols])
            partial |= usable & anyp & ~allp
            anything |= anyp
            idx = np.flatnonzero(usable & allp)
            block = np.column_stack([values[c][idx] for c in cols]) if idx.size else np.zeros((0, len(cols)))
            flagged.append(self.streams[g].feed(t_raw[idx], block, idx + self.parsed))
        for reason, k in (("wrong field count", cells.wrong), ("comment line", cells.comment),
                          ("non-numeric", nonnum.sum()), ("non-finite time", bad_time.sum()),
                          ("partial sensor row", partial.sum()), ("no sensor data", (usable & ~anything).sum())):
            self.counts[reason] += int(k)
        self.parsed += n
        self._flag(flagged)

    def _flag(self, flagged: list[tuple[np.ndarray, ...]]) -> None:
        """Add the rows the streams flagged (not increasing, duplicate, non-finite)."""
        frontier = min((st.frontier for st in self.streams.values()), default=np.inf)
        for j, flags in enumerate(self.flags.values()):
            flags.add([f[j] for f in flagged], frontier)

    def finish(self, overlong: int, truncated: bool) -> None:
        """Decide the last samples of every stream; add the lines no block held."""
        empty = np.zeros(0)
        self._flag([st.feed(empty, st.v[:0], _NO_ROWS, final=True) for st in self.streams.values()])
        self.counts["overlong line"] = overlong
        self.counts["truncated file"] = int(truncated)
        for reason, flags in self.flags.items():
            self.counts[reason] = flags.count

    def report(self) -> ReadReport:
        """The ReadReport: rows = data lines (rows parsed and lines skipped unparsed)."""
        lines = self.parsed + self.counts["wrong field count"] + self.counts["comment line"] + self.counts["overlong line"]
        return ReadReport(rows=lines, skipped={k: v for k, v in self.counts.items() if v})


def _float_or_none(text: str | None) -> float | None:
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _int_or_none(text: str | None) -> int | None:
    if text is None:
        return None
    try:
        return int(text)
    except ValueError:
        return None


def read_attitude_table(path: PathLike) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Read a table written by write_attitude_csv / write_attitude_parquet (or any CSV with
    an optional ``# key: value`` preamble): ({column: array}, {key: value}).

    Empty cells in float columns come back as NaN (integer columns with gaps become float)."""
    label = "<stdin>" if str(path) == "-" else str(path)
    if str(path) != "-":
        p = Path(path)
        try:
            with open(p, "rb") as fh:
                magic = fh.read(4)
        except FileNotFoundError:
            raise LogFormatError(f"{label}: no such file") from None
        except OSError as exc:
            raise LogFormatError(f"{label}: cannot read: {exc.strerror or exc}") from None
        if magic == _PARQUET_MAGIC:
            import pyarrow.parquet as pq  # pyarrow.parquet (20 ms) only for a Parquet table

            try:
                table = pq.read_table(p)
            except (pa.ArrowException, OSError) as exc:
                raise LogFormatError(f"{label}: cannot read Parquet: {_first_line(exc)}") from None
            raw = table.schema.metadata or {}
            meta = {
                k.decode("utf-8", "replace"): v.decode("utf-8", "replace")
                for k, v in raw.items()
                if not k.startswith(b"ARROW:") and k != b"pandas"
            }
            return {name: _column_numpy(table.column(name)) for name in table.column_names}, meta
    data, label, _, _ = _read_source(path)
    comments, header, offset = _split_preamble(data, label)
    if header is None:
        raise LogFormatError(f"{label}: empty file (no header line)")
    names = _header_names(header)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise LogFormatError(f"{label}: column(s) {', '.join(dup)} appear more than once in the header")
    if _NON_SPACE.search(data, offset) is None:
        return {n: np.zeros(0) for n in names}, comments
    try:
        table = pacsv.read_csv(
            pa.BufferReader(pa.py_buffer(data).slice(offset)),
            read_options=pacsv.ReadOptions(column_names=names),
            convert_options=pacsv.ConvertOptions(null_values=[""], strings_can_be_null=True),
        )
    except pa.ArrowException as exc:
        raise LogFormatError(f"{label}: cannot parse CSV: {_first_line(exc)}") from None
    return {name: _column_numpy(table.column(name)) for name in table.column_names}, comments


def _column_numpy(col: pa.ChunkedArray) -> np.ndarray:
    if pa.types.is_integer(col.type) and col.null_count:
        col = col.cast(pa.float64())
    return col.to_numpy()
