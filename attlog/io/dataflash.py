"""ArduPilot DataFlash (``.bin``) input (docs/formats.md, "ArduPilot DataFlash"): IMU,
magnetometer and the onboard attitude of a flight log → ImuLog, parsed here (no pymavlink).

The file is a sequence of messages ``0xA3 0x95 <type> <payload>``. FMT messages (type 128, 89
bytes) describe every type: its length (header included), name, format string (one character
per field: struct-like, little-endian, packed) and column names.

Reading is vectorised and in bounded memory (:func:`scan_dataflash`): the file is read in
chunks of CHUNK bytes; in each, every ``0xA3 0x95`` is found with numpy, the FMT records among
them are parsed first, and the message chain (each message followed by the next header) is
followed by jumping over runs of candidates where the next header is exactly where the type's
length says; only where it is not (a header-like pair inside a payload, damage) is one
candidate looked at on its own. The messages of the types used are then decoded with one numpy
structured dtype per type, built from its FMT format string, and kept as records; the rest are
only counted.

Units: FMTU records (the unit and multiplier letter of each column) with the UNIT and MULT
tables of the log, when present; else ArduPilot's documented units (DEFAULT_UNITS). A
multiplier applies to plain numeric fields (``MagX`` int16 with multiplier 1e-3: milligauss);
the fields whose format character carries its own scale (``c C e E`` ×0.01, ``L`` ×1e-7) keep
that scale only. Units attlog converts: rad/s or deg/s (gyro), m/s/s (accelerometer), Gauss
(magnetometer, → µT), deg or rad (attitude angles); another unit on a field used is refused.

* IMU: the ``GYR`` + ``ACC`` messages (raw IMU logging: every sample at the sensor's rate, sample time
  ``SampleUS``; older logs ``GYR1``/``ACC1``...) when they hold more samples than ``IMU``
  (GyrX/Y/Z, AccX/Y/Z specific force, TimeUS; instance ``I``, older logs IMU, IMU2, IMU3).
* ``MAG``: MagX/Y/Z → µT; instance ``I`` (older: MAG, MAG2, MAG3).
* Reference attitude: ``ATT`` (Roll, Pitch, Yaw, ZYX, body FRD → NED); without ATT, ``AHR2``
  (its quaternion Q1..Q4 where logged, else Roll, Pitch, Yaw), then ``XKQ`` (EKF quaternion,
  the lowest core ``C``; older ``XKQ1``).
* ``PARM``: ``COMPASS_DEC`` (radians) → the log's declination in degrees; ``AHRS_ORIENTATION``
  (the board's mounting, already applied to the logged IMU and MAG: recorded, not applied).

Damage: the walk resynchronises on the next 0xA3 0x95 after bytes that are no message (a
corrupt header byte, an unknown type, a message not followed by the next header): counted as
"corrupt message" (each resynchronisation) and "bytes skipped"; a file that ends inside a
message is counted as "truncated file". A message type whose FMT does not fit its format string
is counted ("bad FMT record") and its messages skipped. An FMT record applies to the messages
of its chunk and after (ArduPilot writes each before the first message of its type).
"""
from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import LogFormatError
from .flight_controller import GAUSS_TO_UT, FlightLog, Stream, assemble, board_rotation, ordered_streams
from .text import printable

HEAD = b"\xa3\x95"
FMT_TYPE = 128
FMT_LENGTH = 89  # 3 header + type, length, name[4], format[16], columns[64]
MAGIC = HEAD + bytes([FMT_TYPE])
#: Bytes read at a time (the walk's memory does not grow with the file).
CHUNK = 16 << 20
#: Bytes read past a chunk's end: the longest message (a u8 length) and the next header.
_OVERLAP = 260

#: Format character → (numpy type, multiplier applied to the value).
FIELD_TYPES: dict[str, tuple[str, float]] = {
    "b": ("i1", 1.0), "B": ("u1", 1.0), "h": ("<i2", 1.0), "H": ("<u2", 1.0), "i": ("<i4", 1.0),
    "I": ("<u4", 1.0), "f": ("<f4", 1.0), "d": ("<f8", 1.0), "n": ("S4", 1.0), "N": ("S16", 1.0),
    "Z": ("S64", 1.0), "c": ("<i2", 0.01), "C": ("<u2", 0.01), "e": ("<i4", 0.01), "E": ("<u4", 0.01),
    "L": ("<i4", 1e-7), "M": ("u1", 1.0), "q": ("<i8", 1.0), "Q": ("<u8", 1.0), "a": ("(32,)<i2", 1.0),
}
#: Parameters recorded in the metadata and shown by `attlog info`.
PARAMETERS_USED = ("COMPASS_DEC", "AHRS_ORIENTATION", "INS_GYRO_FILTER", "INS_ACCEL_FILTER", "SCHED_LOOP_RATE",
                   "COMPASS_ORIENT", "COMPASS_EXTERNAL")

#: ArduPilot's unit letters (AP_Logger LogStructure.h, log_Units) for the units used here.
UNIT_LABELS = {"E": "rad/s", "k": "deg/s", "o": "m/s/s", "G": "Gauss", "d": "deg", "h": "degheading",
               "r": "rad", "s": "s", "#": "instance", "-": ""}
#: ArduPilot's multiplier letters (log_Multipliers).
MULTIPLIERS = {"-": 0.0, "?": 1.0, "2": 1e2, "1": 1e1, "0": 1.0, "A": 1e-1, "B": 1e-2, "C": 1e-3, "D": 1e-4,
               "E": 1e-5, "F": 1e-6, "G": 1e-7, "I": 1e-9, "!": 3.6, "/": 3600.0}
#: Documented (unit, multiplier) of the fields used, for logs without FMTU records.
DEFAULT_UNITS: dict[str, tuple[str, float]] = {
    **{f"Gyr{a}": ("rad/s", 1.0) for a in "XYZ"}, **{f"Acc{a}": ("m/s/s", 1.0) for a in "XYZ"},
    **{f"Mag{a}": ("Gauss", 1e-3) for a in "XYZ"},
    "Roll": ("deg", 1.0), "Pitch": ("deg", 1.0), "Yaw": ("deg", 1.0),
}
#: Unit → factor to attlog's unit, per quantity.
SI_FACTORS = {
    "gyro": {"rad/s": 1.0, "deg/s": np.pi / 180.0},
    "accel": {"m/s/s": 1.0, "m/s^2": 1.0, "m/s2": 1.0},
    "mag": {"Gauss": GAUSS_TO_UT, "G": GAUSS_TO_UT, "mGauss": GAUSS_TO_UT * 1e-3, "uT": 1.0, "T": 1e6},
    "angle": {"deg": np.pi / 180.0, "degheading": np.pi / 180.0, "rad": 1.0},
}
_SCALED_CHARS = frozenset("cCeEL")


@dataclass
class MessageFormat:
    type: int
    length: int
    name: str
    format: str
    columns: tuple[str, ...]
    dtype: np.dtype
    scale: tuple[float, ...]


def _text(b: bytes) -> str:
    return b.split(b"\x00", 1)[0].decode("ascii", "replace")


def _message_format(payload: bytes) -> MessageFormat | None:
    """The MessageFormat of an FMT payload, or None when its format string and columns do not
    describe a message of its length."""
    typ, length = payload[0], payload[1]
    name, fmt, cols = _text(payload[2:6]), _text(payload[6:22]), _text(payload[22:86])
    columns = tuple(c.strip() for c in cols.split(",")) if cols else ()
    if any(ch not in FIELD_TYPES for ch in fmt) or len(columns) != len(fmt) or len(set(columns)) != len(columns):
        return None
    try:
        dtype = np.dtype([(c, FIELD_TYPES[ch][0]) for c, ch in zip(columns, fmt)])
    except (TypeError, ValueError):
        return None
    if dtype.itemsize + 3 != length:
        return None
    return MessageFormat(typ, length, name, fmt, columns, dtype, tuple(FIELD_TYPES[ch][1] for ch in fmt))


#: Which records of a type to keep (a filter on one chunk's records), by message name.
Keep = dict[str, "Callable[[np.ndarray], np.ndarray] | None"]


@dataclass
class Scan:
    """What one pass over a log found: the formats, the messages of each type (counted; the
    records of the kept types), the damage met."""

    formats: dict[int, MessageFormat]
    counts: np.ndarray  # (256,) messages per type
    records: dict[int, list[np.ndarray]]
    instances: dict[int, set[int]]  # values of column I seen, per type
    time_range: dict[int, list[int]]  # TimeUS min, max per type (times=True)
    skipped: Counter
    size: int
    messages: int = 0
    names: dict[str, int] = field(default_factory=dict)

    def table(self, typ: int) -> np.ndarray:
        got = self.records.get(typ)
        if not got:
            return np.zeros(0, _used_dtype(self.formats[typ]))
        if len(got) > 1:  # one array, the chunks' records moved in one by one and released
            out = np.empty(sum(r.shape[0] for r in got), got[0].dtype)
            pos = 0
            got.reverse()
            while got:
                r = got.pop()
                out[pos:pos + r.shape[0]] = r
                pos += r.shape[0]
                del r
            self.records[typ] = got = [out]
        return got[0]

    def count(self, typ: int | None) -> int:
        return 0 if typ is None else int(self.counts[typ])


class _Source:
    """Bytes of a file or buffer, read window by window."""

    def __init__(self, source: Any) -> None:
        self.fh = None
        if isinstance(source, (str, os.PathLike)):
            self.fh = open(source, "rb")  # noqa: SIM115 - closed by close()
            self.size = os.fstat(self.fh.fileno()).st_size
            self.buf = bytearray()
        else:
            self.mv = memoryview(source).cast("B")
            self.size = len(self.mv)

    def window(self, start: int, stop: int) -> np.ndarray:
        if self.fh is None:
            return np.frombuffer(self.mv[start:stop], np.uint8)
        k = stop - start
        if len(self.buf) < k:
            self.buf = bytearray(k)
        self.fh.seek(start)
        got = self.fh.readinto(memoryview(self.buf)[:k])
        return np.frombuffer(self.buf, np.uint8, count=got)

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()


#: The columns of the kept message types that the reader uses (the others are not kept).
USED_COLUMNS = frozenset(("TimeUS", "I", "C", "SampleUS", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ", "MagX",
                          "MagY", "MagZ", "Roll", "Pitch", "Yaw", "Q1", "Q2", "Q3", "Q4", "Name", "Value", "Id",
                          "Label", "Mult", "FmtType", "UnitIds", "MultIds"))


def _used_dtype(mf: MessageFormat) -> np.dtype:
    """The packed dtype of a type's USED_COLUMNS."""
    got = getattr(mf, "_used", None)
    if got is None:
        got = np.dtype([(c, mf.dtype.fields[c][0]) for c in mf.columns if c in USED_COLUMNS])
        mf._used = got  # type: ignore[attr-defined]
    return got


def _records(a: np.ndarray, at: np.ndarray, dtype: np.dtype, packed: np.dtype | None = None) -> np.ndarray:
    """Records of `dtype` starting at the byte offsets `at` of `a` (a copy); with `packed`, only
    its fields, packed."""
    size = dtype.itemsize
    if at.size == 0 or a.size < size:
        return np.zeros(0, dtype if packed is None else packed)
    # opaque items of the record's size at every byte: the gather copies whole records (memcpy),
    # not field by field
    view = np.ndarray((a.size - size + 1,), dtype=np.dtype(f"V{size}"), buffer=a, offset=0, strides=(1,))
    rec = view[at].view(dtype)
    if packed is None or packed.itemsize == size:
        return rec
    out = np.empty(rec.shape[0], packed)
    for name in packed.names:
        out[name] = rec[name]
    return out


def _headers(a: np.ndarray) -> np.ndarray:
    """Offsets of every 0xA3 0x95 in `a`: two uint16 comparisons (even and odd offsets), interleaved."""
    m = np.empty(max(a.size - 1, 0), bool)
    if m.size:
        m[0::2] = np.frombuffer(a, "<u2", count=(m.size + 1) // 2) == 0x95A3
        m[1::2] = np.frombuffer(a, "<u2", count=m.size // 2, offset=1) == 0x95A3
    return np.flatnonzero(m)


def scan_dataflash(source: Any, keep: Keep, *, times: bool = False, chunk: int = CHUNK) -> Scan:
    """One pass over a log (a path or bytes): formats, counts, the records of the types named in
    `keep` (each chunk's records through its filter, when one is given), damage (module
    docstring). times: the TimeUS span of every type (for `attlog info`)."""
    src = _Source(source)
    n = src.size
    lengths = np.full(256, -1, np.int64)
    lengths[FMT_TYPE] = FMT_LENGTH
    bad = np.zeros(256, bool)
    formats: dict[int, MessageFormat] = {}
    scan = Scan(formats, np.zeros(256, np.int64), {}, {}, {}, Counter(), n)
    skipped = scan.skipped
    kept: dict[int, Callable | None] = {}
    pos = 0
    skip_from: int | None = None  # a resynchronisation in progress since this offset
    skip_kind = ""
    try:
        while pos < n:
            base = pos
            end = min(n, base + chunk)
            a = src.window(base, min(n, end + _OVERLAP))
            wlen = a.size
            at_eof = base + wlen == n
            c = _headers(a)
            c = c[c + 2 < wlen] if not at_eof else c
            ct = np.full(c.size, -1, np.int64)
            has_type = c + 2 < wlen
            ct[has_type] = a[c[has_type] + 2]
            # FMT records of this chunk first (their chain check: the next header follows)
            for p in c[(ct == FMT_TYPE) & (c + FMT_LENGTH <= wlen)].tolist():
                q = p + FMT_LENGTH
                if q < wlen - 1 and not (a[q] == 0xA3 and a[q + 1] == 0x95):
                    continue
                payload = a[p + 3:q].tobytes()
                described = payload[0]
                if described == FMT_TYPE:
                    continue
                mf = _message_format(payload)
                if mf is None:
                    if described not in formats and not bad[described]:
                        bad[described] = True
                        skipped["bad FMT record"] += 1
                    continue
                formats[described] = mf
                bad[described] = False
                lengths[described] = mf.length
                if mf.name in keep:
                    kept[described] = keep[mf.name]
            ln = np.where(ct >= 0, lengths[np.maximum(ct, 0)], -1)
            nxt = c + ln
            good = np.zeros(c.size, bool)
            if c.size > 1:
                good[:-1] = (ln[:-1] > 0) & (nxt[:-1] == c[1:])
            stops = np.flatnonzero(~good)  # candidates that need a look of their own
            limit = end - base  # messages starting before this belong to this chunk
            k_end = int(np.searchsorted(c, limit))
            accepted: list[tuple[int, int]] = []  # runs of candidates (first, last)
            singles: list[int] = []
            rel = pos - base

            def next_header(after: int) -> int:
                """Index of the first candidate at or after offset `after`, or c.size."""
                return int(np.searchsorted(c, after))

            def skip_corrupt(at: int) -> tuple[int, str]:
                """A corrupt message at offset `at`, counted, and where to go on: (the next header's
                offset, "next"); at the end of the file (at, "end"), the rest counted as skipped;
                else (where this chunk stops, "carry"), the skip carried into the next one."""
                nonlocal skip_from, skip_kind
                skipped["corrupt message"] += 1
                j = next_header(at + 1)
                if j < c.size:
                    skipped["bytes skipped"] += int(c[j]) - at
                    return int(c[j]), "next"
                if at_eof:
                    skipped["bytes skipped"] += wlen - at
                    return at, "end"
                skip_from, skip_kind = base + at, "corrupt"
                return max(at + 1, wlen - 1), "carry"

            if skip_from is not None:  # a resynchronisation from the previous chunk
                j = next_header(rel)
                if j < c.size:
                    if skip_kind == "corrupt":
                        skipped["bytes skipped"] += base + int(c[j]) - skip_from
                    skip_from = None
                    rel = int(c[j])
                elif at_eof:
                    if skip_kind == "corrupt":
                        skipped["bytes skipped"] += n - skip_from
                    pos = n
                    break
                else:
                    pos = base + max(rel, wlen - 1)
                    continue
            done = False
            while True:
                if rel >= limit:
                    break
                i = next_header(rel)
                if i >= c.size or c[i] != rel:  # not at a header
                    if at_eof and wlen - rel < 3 and HEAD.startswith(a[rel:].tobytes()):
                        skipped["truncated file"] += 1
                        done = True
                        break
                    rel, then = skip_corrupt(rel)
                    if then == "next":
                        continue
                    done = then == "end"
                    break
                # a run of messages each followed by the next one's header
                s = int(np.searchsorted(stops, i))
                j = int(stops[s]) if s < stops.size else c.size
                if j > i:
                    stop_at = min(j, k_end)
                    accepted.append((i, stop_at - 1))
                    if stop_at < j:  # the run goes on into the next chunk
                        rel = int(c[stop_at])
                        break
                    rel = int(c[j]) if j < c.size else wlen
                    if j >= c.size:
                        break
                    continue
                # candidate i on its own
                typ = int(ct[i])
                if typ < 0:
                    if at_eof:
                        skipped["truncated file"] += 1
                        done = True
                    break
                length = int(lengths[typ])
                if length < 0:
                    if bad[typ]:  # a type whose FMT was refused: skip to the next header
                        skipped["messages of a bad FMT type"] += 1
                        j = next_header(rel + 3)
                        if j < c.size:
                            rel = int(c[j])
                            continue
                        if at_eof:
                            done = True
                            break
                        skip_from, skip_kind = base + rel, "bad type"
                        rel = max(rel + 1, wlen - 1)
                        break
                    length = 0  # unknown type: resynchronise
                if length > 0 and rel + length > wlen:
                    skipped["truncated file"] += 1
                    done = True
                    break
                q = rel + length
                follows = length > 0 and (q >= wlen or (q == wlen - 1 and a[q] == 0xA3)
                                          or (q + 1 < wlen and a[q] == 0xA3 and a[q + 1] == 0x95))
                if not follows:
                    rel, then = skip_corrupt(rel)
                    if then == "next":
                        continue
                    done = then == "end"
                    break
                singles.append(i)
                rel = q
                if q >= wlen:
                    done = True
                    break
            on = np.zeros(c.size, bool)  # the candidates that are messages, in file order
            for r in accepted:
                on[r[0]:r[-1] + 1] = True
            on[singles] = True
            idx = np.flatnonzero(on)
            if idx.size:
                _take(scan, a, c[idx], ct[idx], kept, times)
            pos = n if done else base + rel
    finally:
        src.close()
    scan.names = {mf.name: t for t, mf in formats.items()}
    return scan


def _take(scan: Scan, a: np.ndarray, at: np.ndarray, types: np.ndarray, kept: dict[int, Any], times: bool) -> None:
    """Count one chunk's messages and keep the records of the kept types."""
    types = types.astype(np.uint8)
    counts = np.bincount(types, minlength=256)
    scan.counts += counts
    scan.messages += int(counts.sum())
    order = np.argsort(types, kind="stable")  # by type, each in file order (a radix sort)
    ends = np.cumsum(counts)
    for typ in np.flatnonzero(counts).tolist():
        if typ == FMT_TYPE:
            continue
        mf = scan.formats.get(typ)
        if mf is None:
            continue
        want = typ in kept
        if not want and not times:
            continue
        sel = at[order[ends[typ] - counts[typ]:ends[typ]]] + 3
        if want:
            rec = _records(a, sel, mf.dtype, _used_dtype(mf))
            if "I" in mf.columns:
                scan.instances.setdefault(typ, set()).update(np.unique(rec["I"]).tolist())
            f = kept[typ]
            if f is not None:
                rec = rec[f(rec)]
            scan.records.setdefault(typ, []).append(rec)
            if times and "TimeUS" in mf.columns:
                t = rec["TimeUS"] if f is None else None
            else:
                t = None
        else:
            t = None
        if times and "TimeUS" in mf.columns:
            if t is None:
                sub = np.dtype({"names": ["TimeUS"], "formats": [mf.dtype.fields["TimeUS"][0]],
                                "offsets": [mf.dtype.fields["TimeUS"][1]], "itemsize": mf.dtype.itemsize})
                t = _records(a, sel, sub)["TimeUS"]
            if t.size:
                lo, hi = int(t.min()), int(t.max())
                r = scan.time_range.get(typ)
                scan.time_range[typ] = [lo, hi] if r is None else [min(r[0], lo), max(r[1], hi)]


# ------------------------------------------------------------------------------------------
# units
# ------------------------------------------------------------------------------------------


@dataclass
class Units:
    """FMTU, UNIT and MULT of a log: per message type, per column, (unit label, multiplier)."""

    by_type: dict[int, dict[str, tuple[str, float]]]
    labels: dict[str, str]
    multipliers: dict[str, float]

    def of(self, scan: Scan, typ: int, column: str) -> tuple[str, float, str]:
        """(unit, multiplier, whence) of a column: the log's FMTU, else DEFAULT_UNITS."""
        got = self.by_type.get(typ, {}).get(column)
        if got is not None:
            return got[0], got[1], "FMTU"
        unit, mult = DEFAULT_UNITS.get(column, ("", 1.0))
        return unit, mult, "documented"


def read_units(scan: Scan) -> Units:
    labels = dict(UNIT_LABELS)
    mults = dict(MULTIPLIERS)
    unit_t, mult_t, fmtu_t = scan.names.get("UNIT"), scan.names.get("MULT"), scan.names.get("FMTU")
    if unit_t is not None and {"Id", "Label"} <= set(scan.formats[unit_t].columns):
        for r in scan.table(unit_t):
            labels[chr(int(r["Id"]) & 0xFF)] = printable(_text(bytes(r["Label"])))
    if mult_t is not None and {"Id", "Mult"} <= set(scan.formats[mult_t].columns):
        for r in scan.table(mult_t):
            mults[chr(int(r["Id"]) & 0xFF)] = float(r["Mult"])
    by_type: dict[int, dict[str, tuple[str, float]]] = {}
    if fmtu_t is not None and {"FmtType", "UnitIds", "MultIds"} <= set(scan.formats[fmtu_t].columns):
        for r in scan.table(fmtu_t):
            typ = int(r["FmtType"])
            mf = scan.formats.get(typ)
            if mf is None:
                continue
            units, mul = _text(bytes(r["UnitIds"])), _text(bytes(r["MultIds"]))
            cols: dict[str, tuple[str, float]] = {}
            for k, col in enumerate(mf.columns):
                u = labels.get(units[k], "?") if k < len(units) else "?"
                m = mults.get(mul[k], 1.0) if k < len(mul) else 1.0
                cols[col] = (u, m)
            by_type[typ] = cols
    return Units(by_type, labels, mults)


def _column(scan: Scan, units: Units, typ: int, rec: np.ndarray, column: str, quantity: str,
            label: str) -> np.ndarray:
    """A column in attlog's unit (µT, rad/s, m/s², rad): the format character's own scale for
    c C e E L fields, the FMTU (or documented) multiplier for plain numeric ones, then the unit."""
    mf = scan.formats[typ]
    ch = mf.format[mf.columns.index(column)]
    v = rec[column].astype(np.float64)
    unit, mult, whence = units.of(scan, typ, column)
    factor = SI_FACTORS[quantity].get(unit)
    if factor is None:
        known = ", ".join(SI_FACTORS[quantity])
        raise LogFormatError(f"{label}: {printable(mf.name)}.{printable(column)} is in {printable(unit or '?')} "
                             f"({whence}); attlog reads {known}")
    if ch in _SCALED_CHARS:
        v *= FIELD_TYPES[ch][1]  # the value in its unit (the multiplier is the same scale)
    elif mult not in (0.0, 1.0):
        factor = mult * factor  # one product: milligauss → µT is ×0.1 exactly
    if factor != 1.0:
        v *= factor
    return v


# ------------------------------------------------------------------------------------------
# streams
# ------------------------------------------------------------------------------------------


def _sensor_keep(names: tuple[str, ...], instance: int) -> Keep:
    """Keep only instance N of the sensor messages with an I column (the others are counted)."""
    def only(rec: np.ndarray) -> np.ndarray:
        if "I" not in (rec.dtype.names or ()):
            return np.ones(rec.shape[0], bool)
        return rec["I"].astype(np.int64) == instance
    return {name: only for name in names}


def _has(scan: Scan, typ: int | None, cols: tuple[str, ...]) -> bool:
    return typ is not None and all(c in scan.formats[typ].columns for c in cols)


def _instance_type(scan: Scan, base: str, instance: int, need: tuple[str, ...], numbered_from: int) -> \
        tuple[int, str] | None:
    """The type holding instance N of a sensor message, and its source name: BASE with column
    I == N (kept by the scan's filter), or (older logs) BASE, BASE2 ... (numbered_from 1: N = 0
    is BASE) or BASE1, BASE2 ... (numbered_from 0: ACC1 is instance 0)."""
    typ = scan.names.get(base)
    if _has(scan, typ, need):
        if "I" in scan.formats[typ].columns:
            if instance in scan.instances.get(typ, set()):
                return typ, f"{base}[{instance}]"
        elif instance == 0 and scan.count(typ):
            return typ, base
    k = instance + 1
    old = scan.names.get(f"{base}{k}") if (numbered_from == 0 or instance > 0) else None
    if _has(scan, old, need) and scan.count(old):
        return old, f"{base}{k}"
    return None


def _instances(scan: Scan, base: str, numbered_from: int = 1) -> str:
    found: set[int] = set()
    typ = scan.names.get(base)
    if typ is not None and scan.count(typ):
        found |= scan.instances.get(typ, set()) if "I" in scan.formats[typ].columns else {0}
    for k in range(1, 10):
        t = scan.names.get(f"{base}{k}")
        if t is not None and scan.count(t) and (k > 1 or numbered_from == 0):
            found.add(k - 1)
    return ", ".join(str(i) for i in sorted(found)) or "none"


def _vec(scan: Scan, units: Units, typ: int, rec: np.ndarray, names: tuple[str, ...], quantity: str,
         label: str, out: np.ndarray | None = None) -> np.ndarray:
    """Columns `names` in attlog's unit, as the columns of `out` (allocated when None)."""
    if out is None:
        out = np.empty((rec.shape[0], len(names)))
    for k, c in enumerate(names):
        out[:, k] = _column(scan, units, typ, rec, c, quantity, label)
    return out


_GYR = ("GyrX", "GyrY", "GyrZ")
_ACC = ("AccX", "AccY", "AccZ")
_MAG = ("MagX", "MagY", "MagZ")


def _batch_imu(scan: Scan, units: Units, instance: int, label: str, warnings: list[str]) -> Stream | None:
    """The IMU stream of the GYR + ACC batch messages of an instance (sample times SampleUS),
    or None. Samples of both at the same times (within half a gyro step) are paired one to one;
    otherwise the accelerometer is interpolated linearly onto the gyro's times (a warning says so)."""
    g = _instance_type(scan, "GYR", instance, ("TimeUS",) + _GYR, 0)
    a = _instance_type(scan, "ACC", instance, ("TimeUS",) + _ACC, 0)
    if g is None or a is None:
        return None
    (gt, gsrc), (at, asrc) = g, a
    grec, arec = scan.table(gt), scan.table(at)
    if "I" in scan.formats[gt].columns:
        grec = grec[grec["I"].astype(np.int64) == instance]
    if "I" in scan.formats[at].columns:
        arec = arec[arec["I"].astype(np.int64) == instance]
    if grec.size < 2 or arec.size < 2:
        return None

    def times(typ: int, rec: np.ndarray) -> np.ndarray:
        key = "SampleUS" if "SampleUS" in scan.formats[typ].columns else "TimeUS"
        return rec[key].astype(np.int64)

    tg, ta = times(gt, grec), times(at, arec)
    og, oa = np.argsort(tg, kind="stable"), np.argsort(ta, kind="stable")
    tg, ta, grec, arec = tg[og], ta[oa], grec[og], arec[oa]
    gyro = _vec(scan, units, gt, grec, _GYR, "gyro", label)
    acc = _vec(scan, units, at, arec, _ACC, "accel", label)
    step = float(np.median(np.diff(tg))) if tg.size > 1 else 0.0
    if tg.size == ta.size and np.all(np.abs(tg - ta) <= step / 2):
        return Stream(tg, np.column_stack([gyro, acc]), f"{gsrc} + {asrc}")
    inside = (tg >= ta[0]) & (tg <= ta[-1])
    tg, gyro = tg[inside], gyro[inside]
    acc_i = np.column_stack([np.interp(tg, ta, acc[:, k]) for k in range(3)])
    warnings.append(f"{gsrc} ({tg.size} samples) and {asrc} ({ta.size}) are not sampled together: the "
                    "accelerometer is interpolated linearly onto the gyro's sample times")
    return Stream(tg, np.column_stack([gyro, acc_i]), f"{gsrc} + {asrc} (accelerometer interpolated)")


def _reference(scan: Scan, units: Units, label: str) -> Stream | None:
    from ..geometry.euler import euler_to_quat

    def euler(typ: int, src: str) -> Stream | None:
        rec = scan.table(typ)
        e = np.column_stack([_column(scan, units, typ, rec, c, "angle", label) for c in ("Roll", "Pitch", "Yaw")])
        ok = np.all(np.isfinite(e), axis=1)
        return Stream(rec["TimeUS"].astype(np.int64)[ok], euler_to_quat(e[ok]), src) if ok.any() else None

    def quats(typ: int, rec: np.ndarray, src: str) -> Stream | None:
        q = np.column_stack([rec[c].astype(np.float64) for c in ("Q1", "Q2", "Q3", "Q4")])
        norm = np.linalg.norm(q, axis=1)
        ok = np.isfinite(norm) & (norm > 0.5) & (norm < 1.5)
        return Stream(rec["TimeUS"].astype(np.int64)[ok], q[ok], src) if ok.any() else None

    att = scan.names.get("ATT")
    if _has(scan, att, ("TimeUS", "Roll", "Pitch", "Yaw")) and scan.count(att):
        got = euler(att, "ATT (Roll, Pitch, Yaw)")
        if got is not None:
            return got
    ahr2 = scan.names.get("AHR2")
    if _has(scan, ahr2, ("TimeUS",)) and scan.count(ahr2):
        if _has(scan, ahr2, ("Q1", "Q2", "Q3", "Q4")):
            got = quats(ahr2, scan.table(ahr2), "AHR2 (Q1..Q4)")
            if got is not None:
                return got
        if _has(scan, ahr2, ("Roll", "Pitch", "Yaw")):
            got = euler(ahr2, "AHR2 (Roll, Pitch, Yaw)")
            if got is not None:
                return got
    need = ("TimeUS", "Q1", "Q2", "Q3", "Q4")
    xkq = scan.names.get("XKQ")
    if _has(scan, xkq, need) and scan.count(xkq):
        rec = scan.table(xkq)
        if "C" in scan.formats[xkq].columns:
            core = int(rec["C"].min())
            rec = rec[rec["C"] == core]
            return quats(xkq, rec, f"XKQ[{core}] (Q1..Q4)")
        return quats(xkq, rec, "XKQ (Q1..Q4)")
    xkq1 = scan.names.get("XKQ1")
    if _has(scan, xkq1, need) and scan.count(xkq1):
        return quats(xkq1, scan.table(xkq1), "XKQ1 (Q1..Q4)")
    return None


def parameters(scan: Scan) -> dict[str, float]:
    """The first value of each parameter in PARM messages."""
    typ = scan.names.get("PARM")
    if not _has(scan, typ, ("Name", "Value")) or not scan.count(typ):
        return {}
    tab = scan.table(typ)
    out: dict[str, float] = {}
    for name, value in zip(tab["Name"].tolist(), tab["Value"].tolist()):
        out.setdefault(printable(_text(name)), float(value))
    return out


#: Message names whose records the reader keeps (the sensor ones filtered to the instance read).
_TABLES = ("ATT", "AHR2", "XKQ", "XKQ1", "PARM", "FMTU", "UNIT", "MULT")


def _keep(imu: int, mag: int) -> Keep:
    keep: Keep = {name: None for name in _TABLES}
    keep.update(_sensor_keep(("IMU", "IMU2", "IMU3"), imu))
    keep.update(_sensor_keep(("GYR", "ACC", "GYR1", "GYR2", "GYR3", "ACC1", "ACC2", "ACC3"), imu))
    keep.update(_sensor_keep(("MAG", "MAG2", "MAG3"), mag))
    return keep


def _start(source: Any, label: str) -> None:
    if isinstance(source, (str, os.PathLike)):
        try:
            with open(source, "rb") as fh:
                head = fh.read(3)
        except FileNotFoundError:
            raise LogFormatError(f"{label}: no such file") from None
    else:
        head = bytes(memoryview(source)[:3])
    if head != MAGIC:
        raise LogFormatError(f"{label}: not an ArduPilot DataFlash log (it does not start with an FMT message)")


def read_dataflash_log(source: Any, label: str, *, imu_instance: int | None = None,
                       mag_instance: int | None = None) -> Any:
    """Read an ArduPilot DataFlash log (a path or its bytes) into an ImuLog (module docstring)."""
    _start(source, label)
    n_imu = 0 if imu_instance is None else int(imu_instance)
    n_mag = 0 if mag_instance is None else int(mag_instance)
    scan = scan_dataflash(source, _keep(n_imu, n_mag))
    units = read_units(scan)
    skipped, counts = scan.skipped, Counter()
    warnings: list[str] = []
    got = _instance_type(scan, "IMU", n_imu, ("TimeUS",) + _GYR + _ACC, 1)
    imu = None
    if got is not None:
        typ, src = got
        rec = scan.table(typ)
        gyro = _vec(scan, units, typ, rec, _GYR, "gyro", label)  # kept apart: ImuSamples takes them as they are
        accel = _vec(scan, units, typ, rec, _ACC, "accel", label)
        imu = Stream(rec["TimeUS"].astype(np.int64), (gyro, accel), src)
        del gyro, accel
        scan.records.pop(typ, None)  # the records are not needed again
        del rec
    batch = _batch_imu(scan, units, n_imu, label, warnings)
    if batch is not None and (imu is None or len(batch) > len(imu)):
        if imu is not None:
            counts[f"{imu.source} messages not used (the batch messages have more samples)"] += len(imu)
        imu = batch
    if imu is None:
        raise LogFormatError(f"{label}: no IMU instance {n_imu} (IMU instances: {_instances(scan, 'IMU')}; "
                             f"GYR/ACC batch instances: {_instances(scan, 'GYR', 0)}; {scan.messages} messages read)")
    mag = None
    got = _instance_type(scan, "MAG", n_mag, ("TimeUS",) + _MAG, 1)
    if got is not None:
        typ, src = got
        rec = scan.table(typ)
        mag = Stream(rec["TimeUS"].astype(np.int64), _vec(scan, units, typ, rec, _MAG, "mag", label), src)
    elif mag_instance is not None:
        raise LogFormatError(f"{label}: no magnetometer instance {n_mag} (MAG instances: {_instances(scan, 'MAG')})")
    ref = _reference(scan, units, label)
    imu, mag, ref, rows = ordered_streams(imu, mag, ref, skipped, label)
    params = parameters(scan)
    used = {k: params[k] for k in PARAMETERS_USED if k in params}
    dec = used.get("COMPASS_DEC")
    declination = float(np.degrees(dec)) if dec is not None and np.isfinite(dec) and abs(dec) <= np.pi else None
    orientation = used.get("AHRS_ORIENTATION")
    if orientation:
        warnings.append(f"AHRS_ORIENTATION is {orientation:g}: the logged IMU and MAG are taken as already "
                        "rotated into the vehicle's body frame (ArduPilot logs them after the board rotation)")
    extra: dict[str, Any] = {
        "parameters": used,
        "board_rotation": board_rotation("AHRS_ORIENTATION", used),
        "declination_from": "COMPASS_DEC" if declination is not None else None,
        "units_from": "FMTU" if units.by_type else "documented",
        "warnings": warnings,
    }
    fl = FlightLog("dataflash", str(label), imu, mag, ref, declination, None, extra)
    return assemble(fl, rows=rows, skipped=skipped, counts=counts)


def dataflash_info(path: str) -> dict[str, Any]:
    """What `attlog info` tells of a DataFlash log: every message type with its count and rate
    (TimeUS), the instances of IMU and MAG, the parameters used, and the damage met."""
    keep = {name: None for name in ("PARM", "FMTU", "UNIT", "MULT")}
    scan = scan_dataflash(path, {**keep, **{k: (lambda r: np.zeros(r.shape[0], bool)) for k in
                                             ("IMU", "MAG", "GYR", "ACC")}}, times=True)
    types = []
    for typ, mf in sorted(scan.formats.items(), key=lambda kv: kv[1].name):
        count = scan.count(typ)
        rate = None
        span_us = scan.time_range.get(typ)
        if count > 1 and span_us is not None:  # the mean rate: the instances of a type share it
            span = float(span_us[1] - span_us[0]) * 1e-6
            rate = (count - 1) / span if span >= 0.1 else None
        types.append({"name": printable(mf.name), "type": typ, "messages": count, "rate_hz": rate,
                      "format": printable(mf.format), "columns": [printable(c) for c in mf.columns]})
    params = parameters(scan)
    units = read_units(scan)
    return {
        "path": str(path),
        "format": "dataflash",
        "size_bytes": scan.size,
        "messages": scan.messages,
        "message_types": types,
        "imu_instances": _instances(scan, "IMU"),
        "mag_instances": _instances(scan, "MAG"),
        "batch_imu_instances": _instances(scan, "GYR", 0),
        "units_from": "FMTU" if units.by_type else "documented",
        "parameters_used": {k: params[k] for k in PARAMETERS_USED if k in params},
        "parameters": len(params),
        "board_rotation": board_rotation("AHRS_ORIENTATION", params),
        "damage": {k: int(v) for k, v in scan.skipped.items() if v},
    }
