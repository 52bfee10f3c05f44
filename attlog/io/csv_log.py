"""CSV input and output: IMU logs in, attitude tables out (docs/formats.md).

Input: :func:`read_csv_log` reads the default schema ``t,gx,gy,gz,ax,ay,az,mx,my,mz[,qw,qx,qy,qz]``
(s, rad/s, m/s² specific force, µT; empty cells where a sensor did not sample; rows are the
union of the sensors' timestamps) or any other column layout and units described by a
:class:`ColumnMapping` (Python or TOML, :func:`load_mapping`). Each sensor keeps its own time
base: the IMU stream is built from rows with all six gyro+accel cells, the magnetometer stream
from rows with the three mag cells, the reference attitude from rows with the four q cells.
Damaged rows are dropped and counted by reason in the log's :class:`~attlog.types.ReadReport`
(see ``REASONS``); non-finite sensor *values* are kept (as NaN/inf) and counted.

Output: :func:`write_attitude_csv` / :func:`write_attitude_parquet` write a table of columns
atomically, with metadata as leading ``# key: value`` comment lines (CSV) or in the schema
metadata (Parquet); :func:`read_attitude_table` reads either back. :func:`write_log_csv` writes
an :class:`~attlog.types.ImuLog` in the default schema so that ``read_csv_log`` gives back
every sample bit for bit.

Input is read as a stream (attlog.io.line_stream: gzip decompressed as it is read, lines over
1 MiB skipped and counted), in blocks of 16 MiB of whole lines, each parsed by pyarrow's CSV
reader with float64 column types (what ``pandas.read_csv(engine="pyarrow")`` runs underneath);
a block with non-numeric cells is read again with every cell as text and converted cell by cell
(pandas.to_numeric), so that only the damaged rows are lost. Lines with the wrong number of
fields are removed from their block and counted first. Only the kept samples are held.
"""
from __future__ import annotations

import contextlib
import dataclasses
import gzip
import math
import os
import re
import sys
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from attlog.conventions import C_FRD_FLU, STANDARD_GRAVITY
from attlog.errors import AttlogError, ConfigError, LogFormatError
from attlog.io.atomic import atomic_output, check_not_input
from attlog.io.line_stream import BLOCK_SIZE, LineStream, drop_bad_lines, open_stream
from attlog.io.text import printable
from attlog.toml_file import shown
from attlog.types import AttitudeTrack, ImuLog, ImuSamples, LogMeta, MagSamples, ReadReport
from attlog.world import World, world_of

__all__ = [
    "BROAD_HEADER",
    "REASONS",
    "ColumnMapping",
    "load_mapping",
    "read_csv_log",
    "write_log_csv",
    "write_attitude_csv",
    "write_attitude_parquet",
    "read_attitude_table",
]

PathLike = str | os.PathLike[str]

#: Header of the default schema with reference columns (BROAD's layout, as given in
#: shared/data/broad-dev/README.md). A file whose header is exactly this line is read with the
#: "broad" preset (reference quaternions rotate sensor vectors into ENU) unless a leading
#: comment says otherwise (``# reference_world: ned`` or ``# mapping: default``).
BROAD_HEADER = "t,gx,gy,gz,ax,ay,az,mx,my,mz,qw,qx,qy,qz"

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
    "time not increasing",  # earlier than a kept sample of the same stream (or a lone spike)
    "duplicate time",  # same time as the previous kept sample of the stream (later row dropped)
    "non-finite values",  # NaN/inf sensor values: KEPT, counted so the user knows
    "truncated file",  # the gzip stream ended early (counted once; the tail is lost)
)

#: Most cells a header may have (an IMU log has a few dozen columns at most).
MAX_COLUMNS = 4096

GYRO_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180.0}
ACCEL_UNITS = {"m/s2": 1.0, "g": STANDARD_GRAVITY}
MAG_UNITS = {"uT": 1.0, "nT": 1e-3, "mG": 0.1, "G": 100.0, "T": 1e6}
NAMED_ROTATIONS = {"identity": np.eye(3), "flu_to_frd": C_FRD_FLU}
WORLDS = ("ned", "enu")

#: A number as Arrow's float parser takes it (after trimming whitespace).
_NUMBER_RE = r"^[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|inf|infinity|nan)$"
_NON_SPACE = re.compile(rb"\S")

_GZIP_MAGIC = b"\x1f\x8b"
_BOM = b"\xef\xbb\xbf"
_PARQUET_MAGIC = b"PAR1"


# --------------------------------------------------------------------------------------------
# Column mapping
# --------------------------------------------------------------------------------------------


def _names(value: Any, n: int, key: str, allow_empty: bool) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, (list, tuple)):
        raise ConfigError(f"mapping key {key!r}: expected a list of {n} column names, got {shown(value)}")
    names = tuple(value)
    if allow_empty and not names:
        return ()
    if len(names) != n or not all(isinstance(v, str) and v.strip() for v in names):
        raise ConfigError(f"mapping key {key!r}: expected {n} column names, got {shown(value)}")
    return tuple(v.strip() for v in names)


@dataclass(frozen=True)
class ColumnMapping:
    """How the columns of a CSV log map onto attlog's streams, and their units.

    Columns: ``t``; ``gyro`` (x, y, z); ``accel`` (x, y, z); ``mag`` (x, y, z) or ``()`` for
    none; ``quat`` (w, x, y, z) of a reference attitude or ``()`` for none. gyro and accel
    are required in the file; mag and quat groups absent from the header give no stream.

    Units: ``time_scale`` multiplies the time column into seconds (1e-3 ms, 1e-6 µs, 1e-9
    ns); ``gyro_unit`` "rad/s" | "deg/s"; ``accel_unit`` "m/s2" | "g" (× 9.80665);
    ``mag_unit`` "uT" | "nT" | "mG" | "G" | "T" (converted to µT).

    Frames: ``accel_sign`` +1 if the accelerometer logs specific force (a level board reads
    +g on its up axis), -1 if it logs "acceleration with gravity down" (level reads -g on
    the up axis). ``body_rotation`` is an optional fixed 3×3 rotation C_bs taking sensor-frame
    vectors into the body frame (v_b = C_bs v_s), applied to gyro, accel and mag, and to the
    reference (q_wb = q_ws ⊗ q(C_bsᵀ)); "flu_to_frd" names conventions.C_FRD_FLU.
    ``reference_world`` "ned" | "enu" is the world frame of the reference quaternions (which
    rotate body vectors into that world). ``body_frame`` is a label recorded in
    LogMeta.body_frame ("FRD" when the columns already are attlog's body frame).
    """

    t: str = "t"
    gyro: tuple[str, ...] = ("gx", "gy", "gz")
    accel: tuple[str, ...] = ("ax", "ay", "az")
    mag: tuple[str, ...] = ("mx", "my", "mz")
    quat: tuple[str, ...] = ("qw", "qx", "qy", "qz")
    time_scale: float = 1.0
    gyro_unit: str = "rad/s"
    accel_unit: str = "m/s2"
    mag_unit: str = "uT"
    accel_sign: float = 1.0
    body_rotation: Any = None
    reference_world: str = "ned"
    body_frame: str = "FRD"

    def __post_init__(self) -> None:
        if not isinstance(self.t, str) or not self.t.strip():
            raise ConfigError(f"mapping key 't': expected a column name, got {shown(self.t)}")
        object.__setattr__(self, "t", self.t.strip())
        object.__setattr__(self, "gyro", _names(self.gyro, 3, "gyro", False))
        object.__setattr__(self, "accel", _names(self.accel, 3, "accel", False))
        object.__setattr__(self, "mag", _names(self.mag, 3, "mag", True))
        object.__setattr__(self, "quat", _names(self.quat, 4, "quat", True))
        try:
            scale = float(self.time_scale)
        except (TypeError, ValueError):
            scale = float("nan")
        if not (math.isfinite(scale) and scale > 0) or isinstance(self.time_scale, bool):
            raise ConfigError(f"mapping key 'time_scale': expected a positive number, got {shown(self.time_scale)}")
        object.__setattr__(self, "time_scale", scale)
        for key, table in (("gyro_unit", GYRO_UNITS), ("accel_unit", ACCEL_UNITS), ("mag_unit", MAG_UNITS)):
            unit = getattr(self, key)
            if not isinstance(unit, str):
                raise ConfigError(f"mapping key {key!r}: expected a unit name (one of {', '.join(table)}), "
                                  f"got {shown(unit)}")
            if unit not in table:
                raise ConfigError(f"mapping key {key!r}: unknown unit {shown(unit)} (one of {', '.join(table)})")
        if isinstance(self.accel_sign, bool) or not isinstance(self.accel_sign, (int, float)) or \
                self.accel_sign not in (1, -1):
            raise ConfigError(f"mapping key 'accel_sign': expected +1 or -1, got {shown(self.accel_sign)}")
        object.__setattr__(self, "accel_sign", float(self.accel_sign))
        object.__setattr__(self, "body_rotation", _rotation_tuple(self.body_rotation))
        if not isinstance(self.reference_world, str) or self.reference_world not in WORLDS:
            raise ConfigError(f"mapping key 'reference_world': expected 'ned' or 'enu', got {shown(self.reference_world)}")
        if not isinstance(self.body_frame, str) or not self.body_frame:
            raise ConfigError(f"mapping key 'body_frame': expected a label, got {shown(self.body_frame)}")
        names = [self.t, *self.gyro, *self.accel, *self.mag, *self.quat]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"mapping uses column(s) {', '.join(dup)} for more than one quantity")

    @property
    def rotation_matrix(self) -> np.ndarray | None:
        """body_rotation as a (3, 3) array C_bs, or None."""
        return None if self.body_rotation is None else np.array(self.body_rotation, dtype=float)

    @classmethod
    def preset(cls, name: str) -> ColumnMapping:
        """A built-in mapping: "default" (attlog's schema, reference in NED, body FRD) or
        "broad" (same columns; BROAD's reference rotates sensor vectors into ENU, and the body
        frame is the IMU's own sensor frame: no remapping)."""
        if name == "default":
            return cls()
        if name == "broad":
            return cls(reference_world="enu", body_frame="sensor")
        raise ConfigError(f"mapping key 'preset': unknown preset {shown(name)} (one of default, broad)")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "mapping") -> ColumnMapping:
        """Build from a dict of the TOML keys (field names plus ``preset``, the base mapping).

        Unknown keys raise ConfigError naming the key (and ``source``)."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = [k for k in data if k not in fields and k != "preset"]
        if unknown:
            raise ConfigError(
                f"{source}: unknown mapping key {shown(unknown[0])} (known: preset, {', '.join(sorted(fields))})"
            )
        name = data.get("preset", "default")
        if not isinstance(name, str):
            raise ConfigError(f"{source}: mapping key 'preset': expected default or broad, got {shown(name)}")
        kwargs = {k: v for k, v in data.items() if k != "preset"}
        try:
            return dataclasses.replace(cls.preset(name), **kwargs)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None


def _rotation_tuple(value: Any) -> tuple[tuple[float, ...], ...] | None:
    if value is None:
        return None
    if isinstance(value, str):
        if value not in NAMED_ROTATIONS:
            raise ConfigError(
                f"mapping key 'body_rotation': unknown rotation {shown(value)} (one of {', '.join(NAMED_ROTATIONS)}, or a 3x3 matrix)"
            )
        value = NAMED_ROTATIONS[value]
    try:
        m = np.array(value, dtype=float)
    except (TypeError, ValueError):
        m = np.full((1,), np.nan)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ConfigError(f"mapping key 'body_rotation': expected a 3x3 matrix, got {shown(value)}")
    if not np.allclose(m @ m.T, np.eye(3), atol=1e-6) or np.linalg.det(m) <= 0:
        raise ConfigError("mapping key 'body_rotation': not a rotation (orthonormal, det +1)")
    if np.array_equal(m, np.eye(3)):
        return None
    return tuple(tuple(float(x) for x in row) for row in m)


def load_mapping(path: PathLike) -> ColumnMapping:
    """Read a ColumnMapping from a TOML file (docs/mapping-example.toml lists every key)."""
    from ..toml_file import read_toml

    p = Path(path)
    data = read_toml(p, "mapping")
    if isinstance(data.get("mapping"), dict) and len(data) == 1:
        data = data["mapping"]  # allow the keys under a [mapping] table too
    return ColumnMapping.from_dict(data, source=str(p))


# --------------------------------------------------------------------------------------------
# Bytes in: files, gzip, stdin, leading comments
# --------------------------------------------------------------------------------------------


def _gunzip(data: bytes, label: str) -> tuple[bytes, bool]:
    """Decompress (possibly multi-member) gzip; a truncated stream keeps what was decoded."""
    out: list[bytes] = []
    rest = data
    truncated = False
    while rest:
        d = zlib.decompressobj(16 + zlib.MAX_WBITS)
        try:
            out.append(d.decompress(rest))
        except zlib.error as exc:
            if not out or not any(out):
                raise LogFormatError(f"{label}: not a valid gzip file ({exc})") from None
            truncated = True
            break
        if not d.eof:
            truncated = True
            break
        rest = d.unused_data
        if rest and not rest.startswith(_GZIP_MAGIC):
            break  # trailing garbage after the last member
    return b"".join(out), truncated


#: A gzip file read whole (text and binary dumps, attitude tables) may expand at most this many
#: times its compressed size once it is past EXPANSION_FLOOR bytes: logs compress 2-12 times,
#: a decompression bomb about 1000 times.
MAX_EXPANSION = 50
EXPANSION_FLOOR = 64 << 20


def _read_source(path: PathLike) -> tuple[bytes, str, bool, bool]:
    """(bytes, label, was_gzip, truncated) of a file path or "-" (stdin), gzip decompressed;
    LogFormatError for a decompression bomb (MAX_EXPANSION) before it fills memory."""
    with open_stream(path) as src:
        if not src.was_gzip:
            return src.read_plain(), src.label, False, False
        pieces: list[bytes] = []
        size = 0
        while chunk := src.read(BLOCK_SIZE):
            pieces.append(chunk)
            size += len(chunk)
            if size > EXPANSION_FLOOR and size > MAX_EXPANSION * src.raw_bytes:
                raise LogFormatError(f"{src.label}: the gzip stream expands more than {MAX_EXPANSION} times "
                                     f"(past {size >> 20} MiB from {src.raw_bytes >> 10} KiB): a decompression bomb, "
                                     "not a log")
        return b"".join(pieces), src.label, True, src.truncated


def _read_preamble(lines: LineStream) -> tuple[dict[str, str], str | None]:
    """Leading blank and '# key: value' lines, and the header line (None when there is none)."""
    comments: dict[str, str] = {}
    first = True
    while (raw := lines.readline()) is not None:
        if first and raw.startswith(_BOM):
            raw = raw[len(_BOM):]
        first = False
        line = raw.decode("utf-8", errors="replace").strip()
        if not line:
            continue
        if line.startswith("#"):
            key, sep, value = line[1:].partition(":")
            if sep and key.strip():
                comments[key.strip()] = value.strip()
            continue
        return comments, line
    return comments, None


def _split_preamble(data: bytes, label: str = "<bytes>") -> tuple[dict[str, str], str | None, int]:
    """Leading blank and '# key: value' lines, the header line, and the offset after it."""
    import io

    lines = LineStream(io.BytesIO(data).read, label)
    comments, header = _read_preamble(lines)
    return comments, header, lines.offset


# --------------------------------------------------------------------------------------------
# Cells → float arrays + presence masks
# --------------------------------------------------------------------------------------------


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
    import pyarrow.compute as pc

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
            import pandas as pd

            v = pd.to_numeric(pd.Series(s.to_numpy(zero_copy_only=False), dtype=object), errors="coerce")
            values[c] = np.asarray(v, dtype=np.float64)
            nonnum |= ~absent & np.isnan(values[c]) & ~_is_nan_word(s)
        present[c] = ~absent
    return _Cells(values, present, nonnum, block.wrong, block.comment)


def _is_nan_word(s: pa.ChunkedArray) -> np.ndarray:
    import pyarrow.compute as pc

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


def _order(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """keep, not-increasing, duplicate masks for the candidate times of one stream.

    A sample is kept when it is later than every earlier sample of the stream (a duplicate
    time is the later row dropped); a lone forward spike (later than both neighbours and the
    one after) is dropped instead of everything that follows it."""
    n = t.shape[0]
    keep = np.ones(n, bool)
    none = np.zeros(n, bool)
    if n < 2 or np.all(np.diff(t) > 0):
        return keep, none, none
    spike = np.zeros(n, bool)
    if n >= 3:
        nxt2 = np.append(t[3:], -np.inf) if n > 3 else np.full(1, -np.inf)
        spike[1:-1] = (t[1:-1] > t[2:]) & (t[:-2] < t[2:]) & (t[1:-1] > nxt2[: n - 2])
    rest = np.flatnonzero(~spike)
    tt = t[rest]
    prev = np.concatenate(([-np.inf], np.maximum.accumulate(tt)[:-1]))
    back = np.zeros(n, bool)
    dup = np.zeros(n, bool)
    back[rest] = tt < prev
    dup[rest] = tt == prev
    back |= spike
    keep = ~(back | dup)
    return keep, back, dup


class _Stream:
    """One sensor group's candidate samples, in file order, turned into kept samples as blocks
    arrive, by the rule of _order: a sample is decided once the two after it are known."""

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
        """Take the next candidates (times, values, row numbers); decide all but the last two
        (all when final). Returns the rows found not increasing, duplicate, and kept with a
        non-finite value."""
        p = self.t.shape[0]
        tt = np.concatenate([self.t, t])
        rr = np.concatenate([self.rows, rows])
        m = tt.shape[0]
        k = m if final else max(m - 2, 0)
        if k == 0:
            self.t, self.rows, self.v = tt, rr, np.concatenate([self.v, v])
            return _NO_ROWS, _NO_ROWS, _NO_ROWS
        t_k = tt[:k]
        prev = np.concatenate(([self.before], tt[:k - 1]))
        nxt = np.full(k, np.nan)
        nxt[:min(k, m - 1)] = tt[1:min(k, m - 1) + 1]
        nxt2 = np.full(k, -np.inf)
        if m > 2:
            nxt2[:min(k, m - 2)] = tt[2:min(k, m - 2) + 2]
        spike = (t_k > nxt) & (prev < nxt) & (t_k > nxt2)
        rest = np.flatnonzero(~spike)
        t_rest = t_k[rest]
        top = np.maximum.accumulate(np.concatenate(([self.top], t_rest)))
        back = t_rest < top[:-1]
        dup = t_rest == top[:-1]
        self.top = float(top[-1])
        self.before = float(t_k[-1])
        keep = rest[~(back | dup)]
        pieces = self._kept_values(v, p, k, keep)
        self.kept_t.append(t_k[keep])
        self.kept_v.extend(pieces)
        finite = np.concatenate([np.all(np.isfinite(piece), axis=1) for piece in pieces]) if pieces else keep < 0
        self.v = v[k - p:].copy() if k >= p else np.concatenate([self.v[k:], v])
        self.t, self.rows = tt[k:], rr[k:]
        return np.concatenate([rr[:k][spike], rr[rest[back]]]), rr[rest[dup]], rr[keep][~finite]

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


# --------------------------------------------------------------------------------------------
# read_csv_log
# --------------------------------------------------------------------------------------------


def _choose_mapping(mapping: ColumnMapping | None, header: str, comments: dict[str, str], label: str) -> tuple[ColumnMapping, str]:
    if mapping is not None:
        return mapping, "given"
    names = _header_names(header)
    if "mapping" not in comments and not {"t", "gx", "ax"} <= set(names):
        from .csv_header import mapping_from_header  # (it builds on ColumnMapping, defined here)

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
                from attlog.geometry.quaternion import dcm_to_quat, quat_multiply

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


# --------------------------------------------------------------------------------------------
# Tables out
# --------------------------------------------------------------------------------------------


def _metadata_lines(metadata: Mapping[str, Any] | None) -> bytes:
    out = []
    for key, value in (metadata or {}).items():
        k = str(key).strip()
        if not k or ":" in k or "\n" in k or "\r" in k:
            raise ValueError(f"metadata key {key!r} must be non-empty without ':' or newlines")
        v = " ".join(str(value).splitlines()).strip()
        out.append(f"# {k}: {v}\n")
    return "".join(out).encode("utf-8")


def _arrow(values: Any) -> pa.Array:
    """A numpy column as an Arrow array: numbers without a copy when contiguous (and without
    pa.array, whose first call imports pandas: 0.2 s of every run's start-up)."""
    a = np.asarray(values)
    if a.ndim == 1 and a.dtype.kind in "fiu" and a.dtype.byteorder in "=|":
        a = np.ascontiguousarray(a)
        return pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), a.shape[0], [None, pa.py_buffer(a)])
    return pa.array(a)


def _to_table(columns: Mapping[str, Any], metadata: Mapping[str, Any] | None = None) -> pa.Table:
    if len(columns) == 0:
        raise ValueError("no columns to write")
    arrays, lengths = {}, set()
    for name, values in columns.items():
        if "," in name or "\n" in name or name.startswith("#"):
            raise ValueError(f"column name {name!r} must not contain ',' or newlines or start with '#'")
        arrays[name] = arr = values if isinstance(values, (pa.Array, pa.ChunkedArray)) else _arrow(values)
        lengths.add(len(arr))
    if len(lengths) != 1:
        raise ValueError(f"columns have different lengths: {sorted(lengths)}")
    table = pa.table(arrays)
    if metadata:
        table = table.replace_schema_metadata({str(k): str(v) for k, v in metadata.items()})
    return table


_WRITE_OPTIONS = dict(quoting_style="needed", quoting_header="none")

#: Rows per Parquet row group: the output is cut into groups of this many rows whatever the
#: chunks it was written in, so a log written chunk by chunk gives the bytes of one write.
PARQUET_ROW_GROUP = 1 << 17


class TableWriter:
    """Rows of an output table written incrementally (open_table): write(columns) appends rows;
    every call must give the same columns in the same order and dtypes."""

    def write(self, columns: Mapping[str, Any]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass


class _CsvWriter(TableWriter):
    """`# key: value` lines, a header, then rows in shortest round-trip form (pyarrow)."""

    def __init__(self, fh: Any, metadata: Mapping[str, Any] | None) -> None:
        self.fh = fh
        self.metadata = metadata
        self.writer: Any = None

    def write(self, columns: Mapping[str, Any]) -> None:
        table = _to_table(columns)
        if self.writer is None:
            self.fh.write(_metadata_lines(self.metadata))
            self.writer = pacsv.CSVWriter(self.fh, table.schema, write_options=pacsv.WriteOptions(**_WRITE_OPTIONS))
        self.writer.write_table(table)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


class _ParquetWriter(TableWriter):
    """Parquet (zstd; floats byte-stream-split, small integer columns dictionary-encoded; no
    dictionary attempt on float columns, which never pays) in row groups of PARQUET_ROW_GROUP
    rows, the metadata in the schema."""

    def __init__(self, path: PathLike, metadata: Mapping[str, Any] | None) -> None:
        self.path = path
        self.metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self.writer: Any = None
        self.pending: list[pa.Table] = []
        self.rows = 0

    def write(self, columns: Mapping[str, Any]) -> None:
        import pyarrow.parquet as pq

        table = _to_table(columns)
        if self.writer is None:
            schema = table.schema.with_metadata(self.metadata) if self.metadata else table.schema
            floats = [f.name for f in schema if pa.types.is_floating(f.type)]
            others = [f.name for f in schema if not pa.types.is_floating(f.type)]
            self.writer = pq.ParquetWriter(self.path, schema, compression="zstd", use_dictionary=others,
                                           column_encoding={name: "BYTE_STREAM_SPLIT" for name in floats})
            self.schema = schema
        self.pending.append(table.replace_schema_metadata(self.schema.metadata))
        self.rows += table.num_rows
        if self.rows >= PARQUET_ROW_GROUP:
            self._flush(final=False)

    def _flush(self, final: bool) -> None:
        whole = pa.concat_tables(self.pending)
        k = self.rows if final else self.rows // PARQUET_ROW_GROUP * PARQUET_ROW_GROUP
        if k:
            self.writer.write_table(whole.slice(0, k), row_group_size=PARQUET_ROW_GROUP)
        rest = whole.slice(k)
        self.pending = [rest] if rest.num_rows else []
        self.rows = rest.num_rows

    def close(self) -> None:
        if self.writer is not None:
            if self.rows:
                self._flush(final=True)
            self.writer.close()


class _Background(TableWriter):
    """Another TableWriter run on a thread: pyarrow encodes and compresses (without the GIL)
    while the caller computes the next rows. At most `depth` calls wait; an error of the
    writer is raised at the caller's next write or at finish."""

    def __init__(self, inner: TableWriter, depth: int = 2) -> None:
        import queue
        import threading

        self.inner = inner
        self.queue: Any = queue.Queue(maxsize=depth)
        self.error: BaseException | None = None
        self.aborted = False
        self.thread = threading.Thread(target=self._work, name="attlog-writer", daemon=True)
        self.thread.start()

    def _work(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            if self.error is None and not self.aborted:
                try:
                    self.inner.write(item)
                except BaseException as exc:  # noqa: BLE001 - handed to the caller
                    self.error = exc

    def write(self, columns: Mapping[str, Any]) -> None:
        if self.error is not None:
            raise self.error
        self.queue.put(columns)

    def stop(self) -> None:
        """Let the thread finish the rows already given, then end it."""
        if self.thread.is_alive():
            self.queue.put(None)
            self.thread.join()

    def abort(self) -> None:
        """Drop the rows still waiting and end the thread without waiting long for it: a write
        stuck on a pipe nobody reads must not keep an interrupted run from exiting (the
        thread is a daemon; the output is discarded)."""
        import queue

        self.aborted = True
        with contextlib.suppress(queue.Empty):
            while True:
                self.queue.get_nowait()
        with contextlib.suppress(queue.Full):
            self.queue.put_nowait(None)
        self.thread.join(timeout=2.0)

    def close(self) -> None:
        self.stop()
        if self.error is not None:
            raise self.error
        self.inner.close()


@contextlib.contextmanager
def _threaded(inner: TableWriter, background: bool) -> Iterator[TableWriter]:
    """inner, or inner run on a thread (_Background); closed when the block ends normally."""
    bg = _Background(inner) if background else None
    try:
        yield bg or inner
    except BaseException:
        if bg is not None:
            bg.abort()
            if bg.thread.is_alive():  # still writing: leave the file to it, it is discarded anyway
                raise
        with contextlib.suppress(Exception):  # release the file; the output is discarded anyway
            inner.close()
        raise
    (bg or inner).close()


class _TextStdout:
    """A binary sink onto a text-only stdout (e.g. under a test runner)."""

    def write(self, data: bytes) -> int:
        sys.stdout.write(bytes(data).decode("utf-8"))
        return len(data)

    def flush(self) -> None:
        sys.stdout.flush()


@contextlib.contextmanager
def open_table(path: PathLike, metadata: Mapping[str, Any] | None = None, *,
               protect: Sequence[PathLike] = (), background: bool = False) -> Iterator[TableWriter]:
    """A TableWriter onto `path`: .parquet, .csv, .csv.gz, or '-' for CSV on stdout. Files are
    written atomically (attlog.io.atomic: a temporary file renamed into place when the block
    ends normally, removed on any exception); stdout gets the rows as they are written.
    background: encode and write on a thread while the caller computes the next rows."""
    if str(path) == "-":
        buf = getattr(sys.stdout, "buffer", None)
        sys.stdout.flush()
        with _threaded(_CsvWriter(buf if buf is not None else _TextStdout(), metadata), background) as w:
            yield w
        (buf or sys.stdout).flush()
        return
    target = Path(path)
    with atomic_output(target, protect=protect) as tmp_path:
        if target.name.endswith(".parquet"):
            with _threaded(_ParquetWriter(tmp_path, metadata), background) as w:
                yield w
            return
        with open(tmp_path, "wb") as fh:
            if target.name.endswith(".gz"):
                with gzip.GzipFile(filename="", fileobj=fh, mode="wb", compresslevel=6, mtime=0) as z:
                    with _threaded(_CsvWriter(z, metadata), background) as w:
                        yield w
            else:
                with _threaded(_CsvWriter(fh, metadata), background) as w:
                    yield w


def write_attitude_csv(
    path: PathLike,
    columns: Mapping[str, np.ndarray],
    metadata: Mapping[str, str] | None = None,
    *,
    protect: Sequence[PathLike] = (),
) -> Path | None:
    """Write ``columns`` (in the given order) as CSV, atomically; ``"-"`` writes to stdout.

    ``metadata`` becomes leading ``# key: value`` lines (keys without ':'; newlines in values
    become spaces). Floats are written in shortest round-trip form (float64 exact), NaN as
    ``nan``; a path ending in ``.gz`` is gzip-compressed. Returns the path (None for stdout).
    """
    _to_table(columns)  # bad columns fail before any output exists
    _metadata_lines(metadata)
    with open_table(path, metadata, protect=protect) as w:
        w.write(columns)
    return None if str(path) == "-" else Path(path)


def write_attitude_parquet(
    path: PathLike,
    columns: Mapping[str, np.ndarray],
    metadata: Mapping[str, str] | None = None,
    *,
    protect: Sequence[PathLike] = (),
) -> Path:
    """Write ``columns`` as a Parquet file (open_table), atomically, ``metadata`` in the schema metadata."""
    if str(path) == "-":
        raise AttlogError("Parquet output needs a file path, not '-' (use CSV for stdout)")
    _to_table(columns)
    with open_table(path, metadata, protect=protect) as w:
        w.write(columns)
    return Path(path)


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
            import pyarrow.parquet as pq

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


# --------------------------------------------------------------------------------------------
# ImuLog out (default schema)
# --------------------------------------------------------------------------------------------


def log_table(log: ImuLog) -> tuple[dict[str, pa.Array], dict[str, str]]:
    """The default-schema columns of an ImuLog (the sorted union of the IMU, magnetometer and
    reference times, nulls where a stream has no sample) and the metadata that lets
    read_csv_log return every array bit for bit on the same time base."""
    m = ColumnMapping()
    streams: list[tuple[np.ndarray, np.ndarray, tuple[str, ...]]] = [
        (log.imu.t, np.column_stack([log.imu.omega_b, log.imu.f_b]), (*m.gyro, *m.accel))
    ]
    if log.mag is not None and len(log.mag):
        streams.append((log.mag.t, log.mag.m_b, m.mag))
    if log.reference is not None and len(log.reference):
        streams.append((log.reference.t, log.reference.q_nb, m.quat))
    t = np.unique(np.concatenate([s[0] for s in streams]))
    columns: dict[str, pa.Array] = {m.t: pa.array(t)}
    for ts, vals, names in streams:
        idx = np.searchsorted(t, ts)
        absent = np.ones(t.shape[0], bool)
        absent[idx] = False
        for j, name in enumerate(names):
            col = np.zeros(t.shape[0])
            col[idx] = vals[:, j]
            columns[name] = pa.array(col, mask=absent)
    has_reference = log.reference is not None and len(log.reference) > 0
    return columns, log_metadata(log.meta, log.reference.world if has_reference else None)


def log_metadata(meta: LogMeta, reference_world: str | None = None) -> dict[str, str]:
    """The leading metadata of a log in the default schema (log_table): format, frames, time
    origin, source and world; reference_world when the log has reference columns."""
    metadata: dict[str, str] = {"format": "attlog-imu-csv 1", "body_frame": meta.body_frame}
    if reference_world is not None:
        metadata["reference_world"] = reference_world
    metadata["t_first_s"] = repr(float(meta.extra.get("t_first_s", 0.0) or 0.0))
    if meta.t0_utc_ns is not None:
        metadata["t0_utc_ns"] = str(int(meta.t0_utc_ns))
    if meta.source:
        metadata["source"] = meta.source
    return metadata | world_metadata(meta)


def world_metadata(meta: LogMeta) -> dict[str, str]:
    """The metadata lines of the world a log records (attlog.world: declination, field, gravity)."""
    w = world_of(meta)
    return w.metadata() if w is not None else {}


def write_log_csv(path: PathLike, log: ImuLog, *, protect: Sequence[PathLike] = ()) -> Path | None:
    """Write ``log`` in the default schema (log_table), atomically (``.gz`` → gzip; ``"-"`` →
    stdout). NaN values are written as ``nan``, distinct from empty cells. Returns the path."""
    if str(path) != "-":
        check_not_input(path, protect)
    columns, metadata = log_table(log)
    with open_table(path, metadata, protect=protect) as w:
        w.write(columns)
    return None if str(path) == "-" else Path(path)
