"""Text serial dumps: terminal captures of numeric lines (docs/layouts.md).

:func:`read_text_dump` reads a capture described by a text layout (:mod:`attlog.io.layout`;
by default ``t,gx,gy,gz,ax,ay,az[,mx,my,mz]`` in s, rad/s, m/s², µT). Lines that cannot be
used are skipped and counted in the log's :class:`~attlog.types.ReadReport` by reason
(:data:`REASONS`). :func:`looks_like_text_dump` sniffs content; :func:`write_text_dump` writes
a realistic capture (banner, noise and partial lines) of a log.

Parsing is vectorised with pyarrow.compute: the whole buffer is split into lines, lines are
sorted by prefix, split into fields and each used column is converted to float64 in one call
(a column with a damaged cell is converted again with a number check). No Python loop runs
per line; 360 k lines parse in about 0.3 s.
"""
from __future__ import annotations

import gzip
import os
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from attlog.errors import ConfigError
from attlog.atomic import atomic_output, check_not_input
from attlog.io.tables.reader import _NUMBER_RE
from attlog.io.layout import ACCEL, GYRO, MAG, TextLayout, TextLine, build_log, read_source_bytes, resolve_layout
from attlog.types import ImuLog, RawImuLog

__all__ = ["REASONS", "read_text_dump", "looks_like_text_dump", "write_text_dump", "classify_line"]

#: Reasons counted in ReadReport.skipped (lines, except where noted). Each line is counted once.
REASONS = (
    "banner/noise lines",  # no data prefix, or a wrong field count with a field that is not a number
    "partial lines",  # a data line with a wrong field count (cut short, or two lines run together)
    "non-numeric",  # right field count, but a used field is not a number (or a group is partly empty)
    "time not increasing",  # earlier than a kept sample of the same stream, or a short stretch out of order
    "duplicate time",  # same time as the previous kept sample of the stream
    "truncated file",  # the gzip stream ended early (counted once)
)

_NUM = re.compile(_NUMBER_RE, re.IGNORECASE)
_WS = "whitespace"
_BOM = b"\xef\xbb\xbf"


# --------------------------------------------------------------------------------------------
# Vectorised parsing
# --------------------------------------------------------------------------------------------


def _lines(data: bytes) -> pa.Array:
    """All lines of ``data`` (\\n, \\r\\n or \\r ends; bytes ≥ 0x80 become '?') as strings."""
    if data.startswith(_BOM):
        data = data[3:]
    arr = np.frombuffer(data, np.uint8)
    if arr.size and (arr.max() >= 0x80 or (arr == 13).any()):
        arr = arr.copy()
        arr[arr >= 0x80] = 0x3F
        arr[arr == 13] = 10
    whole = pa.LargeStringArray.from_buffers(1, pa.py_buffer(np.array([0, arr.size], np.int64)), pa.py_buffer(arr))
    return pc.split_pattern(whole, "\n").flatten()


def _split(content: pa.Array, sep: str) -> pa.Array:
    if sep == _WS:
        return pc.utf8_split_whitespace(pc.utf8_trim_whitespace(content))
    return pc.split_pattern(content, sep)


def _numbers(col: pa.Array) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(values, empty, not-a-number) of a string column; empty and bad cells are NaN."""
    n = len(col)
    try:
        v = pc.cast(col, pa.float64())
        return np.asarray(v.to_numpy(zero_copy_only=False), np.float64), np.zeros(n, bool), np.zeros(n, bool)
    except pa.ArrowInvalid:
        pass
    s = pc.utf8_trim_whitespace(col)
    empty = pc.equal(pc.utf8_length(s), 0)
    numeric = pc.match_substring_regex(s, _NUMBER_RE, ignore_case=True)
    try:
        v = pc.cast(pc.if_else(numeric, s, pa.scalar(None, s.type)), pa.float64())
        values = np.asarray(v.to_numpy(zero_copy_only=False), np.float64)
    except pa.ArrowInvalid:  # a spelling the regex admits and Arrow does not: one by one
        texts = s.to_pylist()
        ok = numeric.to_numpy(zero_copy_only=False)
        values = np.array([float(x) if good else np.nan for x, good in zip(texts, ok)])
    e = empty.to_numpy(zero_copy_only=False)
    return values, e, ~e & ~numeric.to_numpy(zero_copy_only=False)


class _Kind:
    """The parsed lines of one kind (IMU lines or MAG lines)."""

    def __init__(self, line_ids: np.ndarray, content: pa.Array, tl: TextLine, sep: str) -> None:
        self.tl = tl
        fields = _split(content, sep)
        nf = np.asarray(pc.list_value_length(fields).to_numpy(zero_copy_only=False), np.int64)
        offs = np.asarray(fields.offsets.to_numpy(), np.int64)
        flat = fields.flatten()
        offs = offs[:-1] - offs[0]
        full = nf == tl.n_full
        valid = full | (nf == tl.n_required)
        # wrong field count: partial line, or noise when some field is not a number
        wrong = np.flatnonzero(~valid)
        self.partial = self.noise = 0
        if wrong.size:
            if tl.prefix:
                self.partial = int(wrong.size)
            else:
                sub = fields.take(pa.array(wrong))
                s = pc.utf8_trim_whitespace(sub.flatten())
                okf = pc.or_(pc.equal(pc.utf8_length(s), 0), pc.match_substring_regex(s, _NUMBER_RE, ignore_case=True))
                parents = np.asarray(pc.list_parent_indices(sub).to_numpy(), np.int64)
                bad = np.bincount(parents[~okf.to_numpy(zero_copy_only=False)], minlength=wrong.size)
                self.noise = int(np.count_nonzero(bad))
                self.partial = int(wrong.size - self.noise)
        vi = np.flatnonzero(valid)
        vfull = full[vi]
        k = vi.size

        def column(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            j = tl.columns.index(name)
            if j < tl.n_required:
                return _numbers(flat.take(pa.array(offs[vi] + j)))
            vals, empty, bad = np.full(k, np.nan), np.ones(k, bool), np.zeros(k, bool)
            rows = np.flatnonzero(vfull)
            if rows.size:
                vals[rows], empty[rows], bad[rows] = _numbers(flat.take(pa.array(offs[vi[rows]] + j)))
            return vals, empty, bad

        def group(names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            """values (k, 3), all present, all empty."""
            if names[0] not in tl.columns:
                return np.zeros((k, 3)), np.zeros(k, bool), np.ones(k, bool)
            cols = [column(n) for n in names]
            ok = np.logical_and.reduce([~e & ~b for _, e, b in cols])
            none = np.logical_and.reduce([e for _, e, _ in cols])
            return np.column_stack([v for v, _, _ in cols]), ok, none

        t, et, bt = column("t")
        bad_t = et | bt | ~np.isfinite(t)
        gyro, g_ok, g_none = group(GYRO)
        accel, a_ok, a_none = group(ACCEL)
        mag, m_ok, m_none = group(MAG)
        core_ok, core_none = g_ok & a_ok, g_none & a_none
        core_bad = ~(core_ok | core_none)
        mag_bad = ~(m_ok | m_none)
        nonnum = bad_t | core_bad | mag_bad | (~core_ok & ~m_ok)
        self.nonnumeric = int(nonnum.sum())
        ids = line_ids[vi]
        imu_rows = ~nonnum & core_ok
        mag_rows = ~nonnum & m_ok
        self.imu = (ids[imu_rows], t[imu_rows], gyro[imu_rows], accel[imu_rows])
        self.mag = (ids[mag_rows], t[mag_rows], mag[mag_rows])


def read_text_dump(source: Any, layout: Any = None) -> ImuLog | RawImuLog:
    """Read a text serial dump: a path (``.gz`` by content), ``"-"`` for stdin, or bytes.

    ``layout``: None (the default layout), a :class:`~attlog.io.layout.Layout` or
    ``TextLayout``, a path to a layout TOML file, or a parsed dict. Returns an ImuLog when
    the layout has ``values = "si"``, a RawImuLog (apply a DeviceModel) for ``"counts"``.
    Times are s relative to the first kept sample (its absolute time in
    ``meta.extra["t_first_s"]``); a wrapping device clock is unwrapped first.

    Report: ``rows`` = non-blank lines; ``skipped`` by :data:`REASONS`; ``counts`` holds
    "imu samples", "mag samples", "clock wraps" (with ``time_wrap_bits``) and "non-finite
    values" (kept samples with a NaN/inf value). Raises LogFormatError (one line naming the
    source) when fewer than two IMU samples remain, ConfigError for a bad layout."""
    lay, lname = resolve_layout(layout, "text")
    data, label, was_gzip, truncated = read_source_bytes(source)
    lines = _lines(data)
    nonblank = pc.greater(pc.utf8_length(pc.utf8_trim_whitespace(lines)), 0).to_numpy(zero_copy_only=False)
    kinds: list[tuple[TextLine, np.ndarray]] = []
    taken = np.zeros(len(lines), bool)
    for tl in ([lay.mag_line] if lay.mag_line is not None else []) + [lay.line]:
        sel = nonblank & ~taken
        if tl.prefix:
            sel &= pc.starts_with(lines, tl.prefix).to_numpy(zero_copy_only=False)
        taken |= sel
        kinds.append((tl, np.flatnonzero(sel)))
    noise = int(np.count_nonzero(nonblank & ~taken))
    partial = nonnum = 0
    parsed: dict[str, _Kind] = {}
    for tl, idx in kinds:
        content = lines.take(pa.array(idx))
        if tl.prefix:
            content = pc.utf8_slice_codeunits(content, len(tl.prefix))
        kind = _Kind(idx, content, tl, lay.separator)
        noise += kind.noise
        partial += kind.partial
        nonnum += kind.nonnumeric
        parsed["mag" if tl is lay.mag_line else "imu"] = kind
    main = parsed["imu"]
    imu = main.imu
    mag = None
    if lay.has_mag:
        mk = parsed.get("mag", main)
        mag = mk.mag
    skipped = {"banner/noise lines": noise, "partial lines": partial, "non-numeric": nonnum, "truncated file": int(truncated)}
    return build_log(
        label=label,
        fmt="text-dump.gz" if was_gzip else "text-dump",
        units=lay.units,
        imu=imu,
        mag=mag,
        rows=int(np.count_nonzero(nonblank)),
        skipped=skipped,
        counts={},
        extra={"layout": lname, "truncated": truncated},
        record_name="lines",
    )


# --------------------------------------------------------------------------------------------
# One line at a time (sniffing, the writer's own noise accounting)
# --------------------------------------------------------------------------------------------


def classify_line(line: str, layout: TextLayout) -> str | None:
    """What the reader makes of one line: None (blank), "imu", "mag", "imu+mag", or the
    skip reason. Same rules as :func:`read_text_dump` (which applies them vectorised), minus
    the time-order checks."""
    line = "".join(c if ord(c) < 0x80 else "?" for c in line)
    if not line.strip():
        return None
    tl = None
    if layout.mag_line is not None and line.startswith(layout.mag_line.prefix):
        tl = layout.mag_line
    elif line.startswith(layout.line.prefix):
        tl = layout.line
    if tl is None:
        return "banner/noise lines"
    content = line[len(tl.prefix) :]
    fields = content.split() if layout.separator == _WS else content.split(layout.separator)
    n = len(fields)
    if n not in (tl.n_full, tl.n_required):
        if tl.prefix or not all(not f.strip() or _NUM.match(f.strip()) for f in fields):
            return "partial lines" if tl.prefix else "banner/noise lines"
        return "partial lines"

    def state(names: tuple[str, ...]) -> str:
        if names[0] not in tl.columns:
            return "none"
        cells = [fields[j].strip() if j < n else "" for j in (tl.columns.index(c) for c in names)]
        if all(c and _NUM.match(c) for c in cells):
            return "ok"
        return "none" if all(not c for c in cells) else "bad"

    tcell = fields[tl.columns.index("t")].strip()
    try:
        t_ok = bool(_NUM.match(tcell)) and np.isfinite(float(tcell))
    except ValueError:
        t_ok = False
    g, a, m = state(GYRO), state(ACCEL), state(MAG)
    core = "ok" if g == a == "ok" else ("none" if g == a == "none" else "bad")
    if not t_ok or core == "bad" or m == "bad" or (core != "ok" and m != "ok"):
        return "non-numeric"
    return "+".join(k for k, s in (("imu", core), ("mag", m)) if s == "ok")


#: A CSV header cell: a name starting with a letter, with the spaces, brackets and unit signs of
#: names such as "Gyroscope X (deg/s)" or "Magnetometer Z (µT)" (never a number word: nan, inf).
_HEADER_CELL = re.compile(r'^"?[A-Za-z_][\w .\[\]()/°µ%²*^-]*"?$')
_NUMBER_WORDS = {"nan", "inf", "+inf", "-inf", "infinity"}


def looks_like_text_dump(head: bytes, layout: Any = None) -> bool:
    """True if ``head`` (the first bytes of a file, gzip looked through) reads as a text dump.

    The rule: the bytes are text (≥ 90 % printable ASCII, tab, CR, LF), and among the first
    200 non-blank lines (a last line that is not a data line is left out: the head may have
    cut it) at least 2 and at least half are data lines of the layout. A file whose first line (after leading '#'
    lines) is a **CSV header** — two or more cells that are all names, as many as a data
    line's fields (e.g. ``t,gx,gy,gz,ax,ay,az,mx,my,mz``) — is not a text dump: the CSV
    reader reads it. A bad ``layout`` raises ConfigError."""
    lay, _ = resolve_layout(layout, "text")  # a bad layout is the caller's error, not "no"
    if head[:2] == b"\x1f\x8b":
        import zlib

        try:
            head = zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(head, 1 << 16)
        except zlib.error:
            return False
    if head.startswith(_BOM):
        head = head[3:]
    if not head:
        return False
    arr = np.frombuffer(head, np.uint8)
    printable = ((arr >= 32) & (arr < 127)) | (arr == 9) | (arr == 10) | (arr == 13)
    if printable.mean() < 0.9:
        return False
    text = [ln for ln in head.decode("latin-1").replace("\r", "\n").split("\n")[:400] if ln.strip()][:201]
    results = [classify_line(ln, lay) for ln in text]
    if len(text) > 1 and results[-1] not in ("imu", "mag", "imu+mag"):
        text, results = text[:-1], results[:-1]  # the head may have cut the last line
    lines, results = text[:200], results[:200]
    if not lines:
        return False
    data = [i for i, r in enumerate(results) if r in ("imu", "mag", "imu+mag")]
    first = next((ln for ln in lines if not ln.lstrip().startswith("#")), None)
    if first is not None and lay.separator != _WS:
        cells = [c.strip() for c in first.split(lay.separator)]
        if len(cells) >= 2 and all(_HEADER_CELL.match(c) and c.strip('"').lower() not in _NUMBER_WORDS
                                   for c in cells):
            counts = {len(lines[i].split(lay.separator)) for i in data}
            if not data or len(cells) in counts:
                return False
    return len(data) >= 2 and 2 * len(data) >= len(lines)


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------

_NOISE_MESSAGES = (
    "WARN: mag I2C timeout",
    "ERR buffer overrun",
    "*** watchdog reset ***",
    "calibrating gyro... done",
    "+++",
    "ATZ",
    "OK",
    "[boot] ARM7 @ 60 MHz",
)


def _streams_for_write(log: ImuLog | RawImuLog, lay: TextLayout | Any) -> tuple[np.ndarray, ...]:
    """(imu_t, gyro, accel, mag_t, mag) in the layout's value units; times in s (absolute)."""
    units = lay.units
    if isinstance(log, RawImuLog):
        if not units.counts:
            raise ConfigError('the layout has values = "si": write an ImuLog (or use a layout with values = "counts")')
        imu_t, gyro, accel, mag_t, mag = log.imu_t, log.gyro, log.accel, log.mag_t, log.mag
    elif isinstance(log, ImuLog):
        if units.counts:
            raise ConfigError('the layout has values = "counts": write a RawImuLog (or use a layout with values = "si")')
        fg, fa, fm = units.factors
        imu_t, gyro, accel = log.imu.t, log.imu.omega_b / fg, log.imu.f_b / fa
        if log.mag is not None:
            mag_t, mag = log.mag.t, log.mag.m_b / fm
        else:
            mag_t, mag = np.zeros(0), np.zeros((0, 3))
    else:
        raise TypeError(f"expected an ImuLog or a RawImuLog, got {type(log).__name__}")
    t_first = float(log.meta.extra.get("t_first_s", 0.0) or 0.0)
    return imu_t + t_first, gyro, accel, mag_t + t_first, mag


def _fmt(values: np.ndarray) -> pa.Array:
    """Shortest round-trip text of float64 values (integers without a decimal point)."""
    v = np.asarray(values, np.float64)
    if v.size and np.all(np.isfinite(v)) and np.all(v == np.rint(v)) and np.all(np.abs(v) < 2**53):
        return pc.cast(pa.array(v.astype(np.int64)), pa.string())
    return pc.cast(pa.array(v), pa.string())


def _time_strings(t_s: np.ndarray, lay: TextLayout) -> pa.Array:
    units = lay.units
    raw = t_s / units.time_scale
    if units.time_wrap_bits or units.time_unit in ("us", "ns"):
        ticks = np.rint(raw).astype(np.int64)
        if units.time_wrap_bits:
            ticks = np.mod(ticks, np.int64(2) ** units.time_wrap_bits) if units.time_wrap_bits < 63 else ticks
        return pc.cast(pa.array(ticks), pa.string())
    return pc.cast(pa.array(raw), pa.string())


def _join(cols: list[pa.Array], sep: str) -> pa.Array:
    return pc.binary_join_element_wise(*cols, " " if sep == _WS else sep)


def _data_lines(log: ImuLog | RawImuLog, lay: TextLayout) -> tuple[pa.Array, np.ndarray, int]:
    """(lines, kind per line 0 imu-line / 1 mag-line, mag samples not written)."""
    imu_t, gyro, accel, mag_t, mag = _streams_for_write(log, lay)
    values = {**{n: gyro[:, i] for i, n in enumerate(GYRO)}, **{n: accel[:, i] for i, n in enumerate(ACCEL)}}
    mvalues = {n: mag[:, i] for i, n in enumerate(MAG)}
    tl = lay.line
    dropped = 0
    if lay.mag_line is not None:
        ml = lay.mag_line
        imu_lines = _join([_time_strings(imu_t, lay) if c == "t" else _fmt(values[c]) if c in values else _fmt(np.zeros(len(imu_t))) for c in tl.columns], lay.separator)
        mag_lines = _join([_time_strings(mag_t, lay) if c == "t" else _fmt(mvalues[c]) if c in mvalues else _fmt(np.zeros(len(mag_t))) for c in ml.columns], lay.separator)
        imu_lines = pc.binary_join_element_wise(pa.scalar(tl.prefix), imu_lines, "")
        mag_lines = pc.binary_join_element_wise(pa.scalar(ml.prefix), mag_lines, "")
        keys = np.concatenate([imu_t, mag_t])
        kind = np.concatenate([np.zeros(len(imu_t), np.int8), np.ones(len(mag_t), np.int8)])
        order = np.lexsort((kind, keys))
        lines = pa.concat_arrays([imu_lines, mag_lines]).take(pa.array(order))
        return lines, kind[order], 0
    has_mag_cols = any(c in MAG for c in tl.columns)
    if not has_mag_cols:
        dropped, mag_t = len(mag_t), np.zeros(0)
    t_rows = np.union1d(imu_t, mag_t) if len(mag_t) else imu_t
    n = len(t_rows)
    ii = np.searchsorted(t_rows, imu_t)
    mi = np.searchsorted(t_rows, mag_t)
    has_imu = np.zeros(n, bool)
    has_imu[ii] = True
    has_mag = np.zeros(n, bool)
    has_mag[mi] = True
    cols = []
    for c in tl.columns:
        if c == "t":
            cols.append(_time_strings(t_rows, lay))
        elif c == "_":
            cols.append(_fmt(np.zeros(n)))
        else:
            src, idx, present = (values, ii, has_imu) if c in values else (mvalues, mi, has_mag)
            full = np.zeros(n)
            full[idx] = src[c]
            cols.append(pc.if_else(pa.array(present), _fmt(full), pa.scalar("")))
    lines = _join(cols, lay.separator)
    if tl.n_required < tl.n_full:
        lines = pc.if_else(pa.array(has_mag), lines, _join(cols[: tl.n_required], lay.separator))
    if tl.prefix:
        lines = pc.binary_join_element_wise(pa.scalar(tl.prefix), lines, "")
    return lines, np.zeros(n, np.int8), dropped


def write_text_dump(
    path: str | os.PathLike[str],
    log: ImuLog | RawImuLog,
    layout: Any = None,
    *,
    banner: bool = True,
    noise_lines: int = 0,
    seed: int = 0,
) -> dict[str, int]:
    """Write ``log`` as a terminal capture in ``layout`` (default: the default layout).

    An ImuLog needs a layout with ``values = "si"`` (values are converted to its units), a
    RawImuLog one with ``"counts"``. Lines end in CRLF, as a terminal program saves them.
    ``banner`` writes three console lines first; ``noise_lines`` inserts that many junk lines
    at random places (seeded): console messages, runs of garbage bytes, and partial lines (a
    copy of a neighbouring data line cut before a separator). Every sample of ``log`` is
    written, so that reading the file back gives the log again (within the text's
    precision: shortest round-trip floats; integer µs/ns or wrapped counter ticks).
    With magnetometer columns on the IMU line, a mag sample at an IMU time shares its line;
    other mag samples get lines with empty IMU fields. A layout without magnetometer columns
    drops the magnetometer stream.

    Writes atomically (``.gz`` → gzip; ``"-"`` → stdout). Returns what was written, counted
    with the reader's reasons: {"data lines": n, "banner/noise lines": ..., "partial
    lines": ..., "mag samples not written": ...} (zero entries left out)."""
    lay, _ = resolve_layout(layout, "text")
    if str(path) != "-":
        check_not_input(path, ())
    lines, kind, dropped = _data_lines(log, lay)
    ends = pc.binary_join_element_wise(lines, pa.scalar(""), "\r\n") if len(lines) else lines
    ends = ends.cast(pa.large_string())
    if len(ends):
        off = np.frombuffer(ends.buffers()[1], np.int64)[ends.offset : ends.offset + len(ends) + 1].copy()
        body = ends.buffers()[2].to_pybytes()[off[0] : off[-1]]
    else:
        off, body = np.zeros(1, np.int64), b""
    off = off - off[0]
    rng = np.random.default_rng(seed)
    stats: dict[str, int] = {"data lines": len(lines)}

    def count(text: str) -> None:
        reason = classify_line(text, lay)
        if reason is not None and reason not in ("imu", "mag", "imu+mag"):
            stats[reason] = stats.get(reason, 0) + 1

    head: list[bytes] = []
    if banner:
        rate = 1.0 / float(np.median(np.diff(log.imu_t if isinstance(log, RawImuLog) else log.imu.t)))
        for text in ("attlog-sim serial console", f"board: simulated IMU streaming at {rate:.0f} Hz", "press any key to stop"):
            count(text)
            head.append(text.encode("ascii") + b"\r\n")
    inserts: list[tuple[int, bytes]] = []
    n = len(lines)
    for _ in range(int(noise_lines)):
        pos = int(rng.integers(0, n + 1))
        what = rng.choice(3, p=[0.4, 0.2, 0.4])
        if what == 0:
            raw = str(rng.choice(_NOISE_MESSAGES)).encode("ascii")
        elif what == 1:
            pool = np.concatenate([np.arange(0x80, 0x100), np.arange(1, 9)]).astype(np.uint8)
            raw = rng.choice(pool, size=int(rng.integers(3, 24))).tobytes()
        else:
            src = min(pos, n - 1)
            text = body[off[src] : off[src + 1]].decode("ascii").rstrip("\r\n")
            tl = lay.mag_line if kind[src] == 1 and lay.mag_line is not None else lay.line
            sep = " " if lay.separator == _WS else lay.separator
            fields = text[len(tl.prefix) :].split(sep)
            k = int(rng.integers(1, max(2, min(tl.n_required, len(fields)))))
            raw = (tl.prefix + sep.join(fields[:k])).encode("ascii")
        count(raw.decode("latin-1"))
        inserts.append((pos, raw + b"\r\n"))
    inserts.sort(key=lambda x: x[0])
    pieces, prev = head, 0
    for pos, raw in inserts:
        pieces.append(body[off[prev] : off[pos]])
        pieces.append(raw)
        prev = pos
    pieces.append(body[off[prev] :])
    out = b"".join(pieces)
    if dropped:
        stats["mag samples not written"] = dropped
    if str(path) == "-":
        buf = getattr(sys.stdout, "buffer", None)
        sys.stdout.flush()
        if buf is not None:
            buf.write(out)
            buf.flush()
        else:
            sys.stdout.write(out.decode("latin-1"))
        return {k: v for k, v in stats.items() if v}
    target = Path(path)
    if target.name.endswith(".gz"):
        out = gzip.compress(out, compresslevel=6, mtime=0)
    with atomic_output(target) as tmp:
        tmp.write_bytes(out)
    return {k: v for k, v in stats.items() if v}
