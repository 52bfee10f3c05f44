"""Layout descriptions of text serial dumps and custom binary frames (docs/layouts.md).

A layout is a small TOML file with a ``[text]`` table (read by :mod:`attlog.io.text_dump`)
and/or a ``[binary]`` table (read by :mod:`attlog.io.binary_layout`). This module only parses
and validates: :func:`load_layout` (a file), :func:`layout_from_dict` (parsed TOML),
:func:`default_text_layout` (``attlog/data/text_layout_default.toml``) and
:func:`resolve_layout` (whatever a caller passes as ``layout=``). Every problem raises
:class:`~attlog.errors.ConfigError` naming the file, the table and the key.

The end of the module holds what both readers share: :func:`read_source_bytes` (path,
stdin, bytes, gzip), :func:`unwrap_clock` and :func:`build_log` (candidate samples → time
order checks → ImuLog or RawImuLog with its ReadReport).

Values are converted at the reader, in this order: ``raw × scale + offset`` (binary fields
only), then the unit factor when ``values = "si"`` (gyro → rad/s, accel → m/s², mag → µT,
time → s). With ``values = "counts"`` the readers return a :class:`~attlog.types.RawImuLog`
and a :class:`~attlog.calibration.models.DeviceModel` is the only path to SI.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, LogFormatError
from ..toml_file import read_toml
from ..types import ImuLog, ImuSamples, LogMeta, MagSamples, RawImuLog, ReadReport
from .tables.mapping import ACCEL_UNITS, GYRO_UNITS, MAG_UNITS
from .tables.reader import _order
from .tables.source import _GZIP_MAGIC, _gunzip, _read_source

__all__ = [
    "TIME_UNITS",
    "FIELD_TYPES",
    "CHECKSUMS",
    "Units",
    "TextLine",
    "TextLayout",
    "BinaryField",
    "BinaryFrame",
    "BinaryLayout",
    "Layout",
    "load_layout",
    "layout_from_dict",
    "default_text_layout",
    "resolve_layout",
    "DEFAULT_TEXT_LAYOUT_PATH",
    "read_source_bytes",
    "unwrap_clock",
    "build_log",
]

#: Time units: factor to seconds.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: Binary field types: numpy type code (without byte order).
FIELD_TYPES = {"u8": "u1", "i8": "i1", "u16": "u2", "i16": "i2", "u32": "u4", "i32": "i4", "f32": "f4", "f64": "f8"}
#: Checksum kinds: size in bytes of the checksum field (0: no checksum).
CHECKSUMS = {"none": 0, "xor8": 1, "sum8": 1, "crc16-ccitt": 2, "crc32": 4}
_CRC_DEFAULT_INIT = {"crc16-ccitt": 0xFFFF, "crc32": 0}

GYRO = ("gx", "gy", "gz")
ACCEL = ("ax", "ay", "az")
MAG = ("mx", "my", "mz")
SENSOR_NAMES = ("t", *GYRO, *ACCEL, *MAG)
IGNORE = "_"

DEFAULT_TEXT_LAYOUT_PATH = Path(__file__).resolve().parents[1] / "data" / "text_layout_default.toml"

_UNIT_KEYS = ("values", "gyro_unit", "accel_unit", "mag_unit", "time_unit", "time_wrap_bits")


def _fail(where: str, msg: str) -> ConfigError:
    return ConfigError(f"{where}: {msg}")


def _check_keys(data: Any, allowed: tuple[str, ...], where: str) -> None:
    if not isinstance(data, Mapping):
        raise _fail(where, f"expected a table, got {data!r}")
    for key in data:
        if key not in allowed:
            raise _fail(where, f"unknown key {key!r} (known: {', '.join(allowed)})")


def _string(data: Mapping[str, Any], key: str, default: str, where: str, choices: Any = None) -> str:
    value = data.get(key, default)
    if not isinstance(value, str):
        raise _fail(where, f"key {key!r}: expected a string, got {value!r}")
    if choices is not None and value not in choices:
        raise _fail(where, f"key {key!r}: unknown value {value!r} (one of {', '.join(choices)})")
    return value


def _number(data: Mapping[str, Any], key: str, default: float, where: str, *, nonzero: bool = False) -> float:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(where, f"key {key!r}: expected a finite number, got {value!r}")
    if nonzero and value == 0:
        raise _fail(where, f"key {key!r}: must not be zero")
    return float(value)


def _integer(data: Mapping[str, Any], key: str, default: int | None, where: str, lo: int, hi: int) -> int | None:
    value = data.get(key, default)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise _fail(where, f"key {key!r}: expected an integer in [{lo}, {hi}], got {value!r}")
    return value


# --------------------------------------------------------------------------------------------
# Units (shared by [text] and [binary])
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Units:
    """What the numbers in a dump mean.

    values: "si" (gyro/accel/mag in the units below; the reader returns an ImuLog) or
    "counts" (raw readings; the reader returns a RawImuLog, unit keys do not apply).
    time_unit: "s" | "ms" | "us" | "ns". time_wrap_bits: 0, or the width of a device counter
    that wraps (32 for a u32 µs clock); the reader unwraps it."""

    values: str = "si"
    gyro_unit: str = "rad/s"
    accel_unit: str = "m/s2"
    mag_unit: str = "uT"
    time_unit: str = "s"
    time_wrap_bits: int = 0

    @property
    def counts(self) -> bool:
        return self.values == "counts"

    @property
    def time_scale(self) -> float:
        return TIME_UNITS[self.time_unit]

    @property
    def factors(self) -> tuple[float, float, float]:
        """(gyro, accel, mag) multipliers to rad/s, m/s², µT (1, 1, 1 for counts)."""
        if self.counts:
            return 1.0, 1.0, 1.0
        return GYRO_UNITS[self.gyro_unit], ACCEL_UNITS[self.accel_unit], MAG_UNITS[self.mag_unit]

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str) -> Units:
        values = _string(data, "values", "si", where, ("si", "counts"))
        if values == "counts":
            for key in ("gyro_unit", "accel_unit", "mag_unit"):
                if key in data:
                    raise _fail(where, f"key {key!r} has no meaning with values = \"counts\" (a device profile converts counts)")
        units = cls(
            values=values,
            gyro_unit=_string(data, "gyro_unit", "rad/s", where, tuple(GYRO_UNITS)),
            accel_unit=_string(data, "accel_unit", "m/s2", where, tuple(ACCEL_UNITS)),
            mag_unit=_string(data, "mag_unit", "uT", where, tuple(MAG_UNITS)),
            time_unit=_string(data, "time_unit", "s", where, tuple(TIME_UNITS)),
            time_wrap_bits=int(_integer(data, "time_wrap_bits", 0, where, 0, 64) or 0),
        )
        if 0 < units.time_wrap_bits < 8:
            raise _fail(where, f"key 'time_wrap_bits': expected 0 or 8..64, got {units.time_wrap_bits}")
        return units


def _check_groups(names: list[str], where: str, key: str, need_imu: bool) -> None:
    """t present; gyro, accel, mag each complete or absent; no sensor name twice."""
    used = [n for n in names if n in SENSOR_NAMES]
    dup = sorted({n for n in used if used.count(n) > 1})
    if dup:
        raise _fail(where, f"key {key!r}: column(s) {', '.join(dup)} given more than once")
    for group in (GYRO, ACCEL, MAG):
        have = [n for n in group if n in names]
        if have and len(have) != 3:
            raise _fail(where, f"key {key!r}: has {', '.join(have)} but lacks {', '.join(n for n in group if n not in names)}")
    if need_imu:
        missing = [n for n in ("t", *GYRO, *ACCEL) if n not in names]
        if missing:
            raise _fail(where, f"key {key!r}: missing required column(s) {', '.join(missing)}")
    elif any(n in names for n in SENSOR_NAMES[1:]) and "t" not in names:
        raise _fail(where, f"key {key!r}: sensor columns need a 't' column")


# --------------------------------------------------------------------------------------------
# [text]
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TextLine:
    """One kind of data line: lines starting with ``prefix`` ("" = every line) whose fields
    (after the prefix, split on the separator) are ``columns`` in order ("_" = ignored)."""

    prefix: str
    columns: tuple[str, ...]

    def index(self, name: str) -> int | None:
        return self.columns.index(name) if name in self.columns else None

    @property
    def n_full(self) -> int:
        return len(self.columns)

    @property
    def n_required(self) -> int:
        """Fields a line must have: mag columns after every t/gyro/accel column are optional
        trailing fields (``t,gx,gy,gz,ax,ay,az[,mx,my,mz]``); else every column is needed."""
        core = [i for i, c in enumerate(self.columns) if c in ("t", *GYRO, *ACCEL)]
        mag = [i for i, c in enumerate(self.columns) if c in MAG]
        if core and mag and min(mag) > max(core):
            return max(core) + 1
        return len(self.columns)


@dataclass(frozen=True)
class TextLayout:
    """A text dump: ``separator`` ("," by default; "whitespace" = runs of spaces/tabs), the
    IMU line (``line``), an optional separate magnetometer line (``mag_line``), and units."""

    line: TextLine
    mag_line: TextLine | None = None
    separator: str = ","
    units: Units = Units()

    @property
    def has_mag(self) -> bool:
        return self.mag_line is not None or any(c in MAG for c in self.line.columns)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "[text]") -> TextLayout:
        _check_keys(data, ("separator", "line_prefix", "columns", "mag", *_UNIT_KEYS), where)
        sep = _string(data, "separator", ",", where)
        if sep == "" or "\n" in sep or "\r" in sep:
            raise _fail(where, f"key 'separator': expected a non-empty string without newlines, got {sep!r}")
        units = Units.from_dict(data, where)
        line = _text_line(data, where, need_imu=True)
        mag_line = None
        if "mag" in data:
            sub = f"{where[:-1]}.mag]" if where.endswith("]") else f"{where}.mag"
            _check_keys(data["mag"], ("line_prefix", "columns"), sub)
            mag_line = _text_line(data["mag"], sub, need_imu=False)
            if not all(n in mag_line.columns for n in ("t", *MAG)):
                missing = [n for n in ("t", *MAG) if n not in mag_line.columns]
                raise _fail(sub, f"key 'columns': missing required column(s) {', '.join(missing)}")
            if any(n in mag_line.columns for n in (*GYRO, *ACCEL)):
                raise _fail(sub, "key 'columns': magnetometer lines carry only t, mx, my, mz and '_'")
            if any(n in MAG for n in line.columns):
                raise _fail(where, "key 'columns': mx, my, mz are on [text.mag] lines; remove them from the IMU columns")
            if not mag_line.prefix or mag_line.prefix == line.prefix:
                raise _fail(sub, "key 'line_prefix': magnetometer lines need their own non-empty prefix")
        return cls(line=line, mag_line=mag_line, separator=sep, units=units)


def _text_line(data: Mapping[str, Any], where: str, need_imu: bool) -> TextLine:
    prefix = _string(data, "line_prefix", "", where)
    if "\n" in prefix or "\r" in prefix:
        raise _fail(where, "key 'line_prefix': must not contain newlines")
    cols = data.get("columns")
    if cols is None:
        raise _fail(where, "missing key 'columns'")
    if not isinstance(cols, list) or not cols or not all(isinstance(c, str) for c in cols):
        raise _fail(where, f"key 'columns': expected a list of names, got {cols!r}")
    for c in cols:
        if c not in SENSOR_NAMES and c != IGNORE:
            raise _fail(where, f"key 'columns': unknown column {c!r} (one of {', '.join(SENSOR_NAMES)}, or '_' to ignore)")
    _check_groups(list(cols), where, "columns", need_imu)
    return TextLine(prefix=prefix, columns=tuple(cols))


# --------------------------------------------------------------------------------------------
# [binary]
# --------------------------------------------------------------------------------------------

_SPECIAL_FIELDS = ("type", "length", "checksum")


@dataclass(frozen=True)
class BinaryField:
    """One field of a frame. ``name``: a sensor name (t, gx…mz), "_" (ignored bytes),
    "type" / "length" (checked against ``value``) or "checksum". Decoded value =
    raw × scale + offset. ``byteorder`` "<" or ">"."""

    name: str
    type: str
    scale: float = 1.0
    offset: float = 0.0
    value: int | None = None
    byteorder: str = "<"

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(self.byteorder + FIELD_TYPES[self.type])

    @property
    def size(self) -> int:
        return self.dtype.itemsize

    @property
    def is_int(self) -> bool:
        return self.type[0] in "ui"


@dataclass(frozen=True)
class BinaryFrame:
    """A fixed-size frame: ``sync`` bytes (stream order) then ``fields`` in order. The checksum
    (if any) covers frame bytes [checksum_start, checksum_end) counted from the first sync byte."""

    name: str
    sync: bytes
    fields: tuple[BinaryField, ...]
    checksum: str = "none"
    checksum_start: int = 0
    checksum_end: int = 0
    crc_init: int = 0

    @property
    def offsets(self) -> tuple[int, ...]:
        out, pos = [], len(self.sync)
        for f in self.fields:
            out.append(pos)
            pos += f.size
        return tuple(out)

    @property
    def size(self) -> int:
        return len(self.sync) + sum(f.size for f in self.fields)

    def field(self, name: str) -> tuple[BinaryField, int] | None:
        for f, off in zip(self.fields, self.offsets):
            if f.name == name:
                return f, off
        return None

    def names(self) -> list[str]:
        return [f.name for f in self.fields]

    @property
    def dtype(self) -> np.dtype:
        """Structured dtype of one whole frame (sync as raw bytes; '_' fields as _pad<i>)."""
        names, formats, offsets = ["sync"], [f"V{len(self.sync)}"], [0]
        for i, (f, off) in enumerate(zip(self.fields, self.offsets)):
            names.append(f"_pad{i}" if f.name == IGNORE else f.name)
            formats.append(f.dtype)
            offsets.append(off)
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": self.size})

    @property
    def streams(self) -> tuple[str, ...]:
        """"imu" and/or "mag": the sensor streams this frame carries."""
        names = self.names()
        out = []
        if "gx" in names and "ax" in names:
            out.append("imu")
        if "mx" in names:
            out.append("mag")
        return tuple(out)


@dataclass(frozen=True)
class BinaryLayout:
    """Frames of a custom binary dump, their byte order and units."""

    frames: tuple[BinaryFrame, ...]
    endianness: str = "little"
    units: Units = Units()

    def frame_for(self, stream: str) -> BinaryFrame | None:
        for f in self.frames:
            if stream in f.streams:
                return f
        return None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "[binary]") -> BinaryLayout:
        frame_keys = ("name", "sync", "fields", "checksum", "checksum_start", "checksum_end", "crc_init")
        _check_keys(data, ("endianness", "frames", *[k for k in frame_keys if k not in ("name", "fields")], *_UNIT_KEYS), where)
        endian = _string(data, "endianness", "little", where, ("little", "big"))
        units = Units.from_dict(data, where)
        frames_data = data.get("frames")
        if not isinstance(frames_data, list) or not frames_data:
            raise _fail(where, "key 'frames': expected one or more [[binary.frames]] tables")
        defaults = {k: data[k] for k in ("sync", "checksum", "checksum_start", "checksum_end", "crc_init") if k in data}
        frames = []
        for i, fd in enumerate(frames_data):
            fw = f"[binary.frames.{i}]"
            _check_keys(fd, frame_keys, fw)
            frames.append(_frame(fd, defaults, endian, units, fw))
        names = [f.name for f in frames]
        if len(set(names)) != len(names):
            raise _fail(where, f"key 'frames': frame names must be distinct, got {names}")
        for i, a in enumerate(frames):
            for b in frames[i + 1 :]:
                if a.sync != b.sync:
                    continue
                ta, tb = a.field("type"), b.field("type")
                if ta is None or tb is None:
                    raise _fail(where, f"frames {a.name!r} and {b.name!r} share a sync: both need a 'type' field with a value")
                if ta[1] == tb[1] and ta[0].value == tb[0].value and ta[0].type == tb[0].type:
                    raise _fail(where, f"frames {a.name!r} and {b.name!r} have the same sync and type value {ta[0].value}")
        if sum("imu" in f.streams for f in frames) != 1:
            raise _fail(where, "exactly one frame must carry t, gx, gy, gz, ax, ay, az (the IMU)")
        if sum("mag" in f.streams for f in frames) > 1:
            raise _fail(where, "at most one frame may carry mx, my, mz")
        tfields = {(t[0].type, t[0].scale, t[0].offset) for t in (f.field("t") for f in frames) if t is not None}
        if units.time_wrap_bits and len(tfields) > 1:
            raise _fail(where, "key 'time_wrap_bits': every frame's 't' field needs the same type, scale and offset (one device clock)")
        return cls(frames=tuple(frames), endianness=endian, units=units)


def _parse_sync(value: Any, where: str) -> bytes:
    if not isinstance(value, str):
        raise _fail(where, f"key 'sync': expected a hex string such as \"AA55\", got {value!r}")
    text = value.strip().replace(" ", "").replace("_", "")
    if text.lower().startswith("0x"):
        text = text[2:]
    try:
        sync = bytes.fromhex(text)
    except ValueError:
        raise _fail(where, f"key 'sync': not a hex string: {value!r}") from None
    if not 1 <= len(sync) <= 8:
        raise _fail(where, f"key 'sync': expected 1 to 8 bytes, got {len(sync)}")
    return sync


def _frame(fd: Mapping[str, Any], defaults: Mapping[str, Any], endian: str, units: Units, where: str) -> BinaryFrame:
    merged = {**defaults, **fd}
    name = _string(fd, "name", "", where)
    if not name:
        raise _fail(where, "missing key 'name'")
    where = f"[binary.frames.{name}]"
    if "sync" not in merged:
        raise _fail(where, "missing key 'sync' (in the frame or in [binary])")
    sync = _parse_sync(merged["sync"], where)
    kind = _string(merged, "checksum", "none", where, tuple(CHECKSUMS))
    fields_data = fd.get("fields")
    if not isinstance(fields_data, list) or not fields_data:
        raise _fail(where, "key 'fields': expected a list of {name = ..., type = ...} tables")
    order = "<" if endian == "little" else ">"
    fields = []
    for j, fdat in enumerate(fields_data):
        fw = f"{where} fields[{j}]"
        _check_keys(fdat, ("name", "type", "scale", "offset", "value", "endianness"), fw)
        fname = _string(fdat, "name", "", fw)
        if fname not in SENSOR_NAMES and fname not in _SPECIAL_FIELDS and fname != IGNORE:
            raise _fail(fw, f"key 'name': unknown field {fname!r} (one of {', '.join(SENSOR_NAMES + _SPECIAL_FIELDS)}, or '_')")
        ftype = _string(fdat, "type", "", fw)
        if ftype not in FIELD_TYPES:
            raise _fail(fw, f"key 'type': unknown type {ftype!r} (one of {', '.join(FIELD_TYPES)})")
        fe = _string(fdat, "endianness", endian, fw, ("little", "big"))
        f = BinaryField(
            name=fname,
            type=ftype,
            scale=_number(fdat, "scale", 1.0, fw, nonzero=True),
            offset=_number(fdat, "offset", 0.0, fw),
            value=None,
            byteorder=order if "endianness" not in fdat else ("<" if fe == "little" else ">"),
        )
        if fname in ("type", "length"):
            if not f.is_int:
                raise _fail(fw, f"key 'type': a {fname!r} field needs an integer type, got {ftype!r}")
            if "value" not in fdat:
                raise _fail(fw, f"missing key 'value' (the value a {fname!r} field holds)")
            info = np.iinfo(f.dtype)
            val = _integer(fdat, "value", None, fw, int(info.min), int(info.max))
            f = BinaryField(f.name, f.type, 1.0, 0.0, val, f.byteorder)
            if "scale" in fdat or "offset" in fdat:
                raise _fail(fw, f"keys 'scale'/'offset' do not apply to a {fname!r} field")
        elif "value" in fdat:
            raise _fail(fw, "key 'value' applies only to 'type' and 'length' fields")
        if fname == "checksum" and ("scale" in fdat or "offset" in fdat):
            raise _fail(fw, "keys 'scale'/'offset' do not apply to the checksum field")
        fields.append(f)
    names = [f.name for f in fields]
    for special in _SPECIAL_FIELDS:
        if names.count(special) > 1:
            raise _fail(where, f"key 'fields': more than one {special!r} field")
    _check_groups(names, where, "fields", need_imu=False)
    if ("gx" in names) != ("ax" in names):
        raise _fail(where, "key 'fields': gyro and accelerometer fields belong in the same frame (one IMU time base)")
    if units.time_wrap_bits and "t" in names:
        tf = fields[names.index("t")]
        if not tf.is_int or units.time_wrap_bits > 8 * tf.size:
            raise _fail(where, f"key 'time_wrap_bits': {units.time_wrap_bits} needs an integer 't' field of at least that many bits")
    frame = BinaryFrame(name=name, sync=sync, fields=tuple(fields))
    size = frame.size
    ck = frame.field("checksum")
    if kind == "none":
        if ck is not None:
            raise _fail(where, "a 'checksum' field needs key 'checksum' (xor8, sum8, crc16-ccitt, crc32)")
        for key in ("checksum_start", "checksum_end", "crc_init"):
            if key in fd:
                raise _fail(where, f"key {key!r} needs a checksum kind")
        return frame
    if ck is None:
        raise _fail(where, f"checksum = {kind!r} needs a field named 'checksum'")
    cfield, coff = ck
    if cfield.size != CHECKSUMS[kind] or cfield.type[0] != "u":
        want = {1: "u8", 2: "u16", 4: "u32"}[CHECKSUMS[kind]]
        raise _fail(where, f"key 'checksum': {kind} needs a {want} checksum field, got {cfield.type}")
    start = int(_integer(merged, "checksum_start", 0, where, 0, size) or 0)
    end = int(_integer(merged, "checksum_end", coff, where, 1, size) or 0)
    if not start < end or (start < coff + cfield.size and coff < end):
        raise _fail(where, f"keys 'checksum_start'/'checksum_end': range [{start}, {end}) must be non-empty and exclude the checksum field at [{coff}, {coff + cfield.size})")
    if kind in _CRC_DEFAULT_INIT:
        hi = 0xFFFF if kind == "crc16-ccitt" else 0xFFFFFFFF
        init = int(_integer(merged, "crc_init", _CRC_DEFAULT_INIT[kind], where, 0, hi) or 0)
    elif "crc_init" in fd:
        raise _fail(where, f"key 'crc_init' applies only to crc16-ccitt and crc32, not {kind}")
    else:
        init = 0
    return BinaryFrame(name, sync, tuple(fields), kind, start, end, init)


# --------------------------------------------------------------------------------------------
# The whole file
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Layout:
    """A parsed layout file: ``text`` and/or ``binary`` sections; ``source`` names the file."""

    name: str = ""
    description: str = ""
    text: TextLayout | None = None
    binary: BinaryLayout | None = None
    source: str = ""


def layout_from_dict(data: Mapping[str, Any], *, source: str = "layout") -> Layout:
    """Build a Layout from parsed TOML (keys: name, description, [text], [binary])."""
    try:
        _check_keys(data, ("name", "description", "text", "binary"), "top level")
        name = _string(data, "name", "", "top level")
        desc = _string(data, "description", "", "top level")
        text = TextLayout.from_dict(data["text"]) if "text" in data else None
        binary = BinaryLayout.from_dict(data["binary"]) if "binary" in data else None
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    if text is None and binary is None:
        raise ConfigError(f"{source}: a layout needs a [text] or a [binary] table")
    return Layout(name=name, description=desc, text=text, binary=binary, source=source)


def load_layout(path: str | Path) -> Layout:
    """Read and validate a layout TOML file (docs/layouts.md lists every key)."""

    return layout_from_dict(read_toml(path, "layout"), source=str(path))


_DEFAULT: Layout | None = None


def default_text_layout() -> Layout:
    """The default text layout: ``t,gx,gy,gz,ax,ay,az[,mx,my,mz]`` in s, rad/s, m/s², µT."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = load_layout(DEFAULT_TEXT_LAYOUT_PATH)
    return _DEFAULT


def resolve_layout(layout: Any, section: str) -> tuple[Any, str]:
    """(TextLayout | BinaryLayout, name) from None (default text layout), a Layout, a section
    object, a path to a TOML file or a parsed dict. ``section`` is "text" or "binary"."""
    if layout is None:
        if section != "text":
            raise ConfigError("a binary layout must be given (there is no default binary layout)")
        layout = default_text_layout()
    if isinstance(layout, (str, Path)):
        layout = load_layout(layout)
    elif isinstance(layout, Mapping):
        layout = layout_from_dict(layout)
    if isinstance(layout, (TextLayout, BinaryLayout)):
        want = TextLayout if section == "text" else BinaryLayout
        if not isinstance(layout, want):
            raise ConfigError(f"expected a [{section}] layout, got {type(layout).__name__}")
        return layout, ""
    if not isinstance(layout, Layout):
        raise ConfigError(f"layout: expected a Layout, a path or a dict, got {type(layout).__name__}")
    part = getattr(layout, section)
    if part is None:
        raise ConfigError(f"{layout.source or 'layout'}: has no [{section}] table")
    return part, layout.name or layout.source


# --------------------------------------------------------------------------------------------
# Shared by the text and binary readers: bytes in, clock unwrapping, streams → log
# --------------------------------------------------------------------------------------------


def read_source_bytes(source: Any) -> tuple[bytes, str, bool, bool]:
    """(bytes, label, was_gzip, truncated) of a path, "-" (stdin) or a bytes object; gzip is
    decompressed (a truncated gzip stream gives what it holds, ``truncated`` = True)."""

    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
        if data.startswith(_GZIP_MAGIC):
            data, truncated = _gunzip(data, "<bytes>")
            return data, "<bytes>", True, truncated
        return data, "<bytes>", False, False
    return _read_source(source)


def unwrap_clock(raw: np.ndarray, period: float) -> tuple[np.ndarray, int]:
    """Unwrap a device counter whose values repeat every ``period`` (2**bits counts for a
    ``bits``-bit counter), samples in stream order: (times, wraps).

    A wrap is a drop of more than half the period from one sample to the next. A
    single corrupted sample (a jump of more than half the range immediately undone by the
    next sample) is not a wrap: the jump pair cancels, and the sample itself is later dropped
    as "time not increasing"."""
    t = np.asarray(raw, dtype=np.float64)
    if not period > 0 or t.size < 2:
        return t, 0
    d = np.diff(t)
    down = d < -period / 2
    up = d > period / 2
    cancel = np.zeros(d.size, bool)
    pair = (up[:-1] & down[1:]) | (down[:-1] & up[1:])
    cancel[:-1] |= pair
    cancel[1:] |= pair
    down &= ~cancel
    up &= ~cancel
    if not (down.any() or up.any()):
        return t, 0
    steps = np.concatenate(([0], np.cumsum(down.astype(np.int64) - up.astype(np.int64))))
    return t + steps * period, int(down.sum())


def build_log(
    *,
    label: str,
    fmt: str,
    units: Units,
    imu: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    mag: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    rows: int,
    skipped: dict[str, int],
    counts: dict[str, int],
    extra: dict[str, Any],
    wrap_period: float | None = None,
    record_name: str = "records",
) -> Any:
    """Candidate samples → ImuLog (values = "si") or RawImuLog (values = "counts").

    ``imu`` = (record ids, raw times, gyro (n, 3), accel (n, 3)); ``mag`` = (record ids, raw
    times, mag (m, 3)) or None. Record ids (line numbers, byte positions) give the stream
    order for clock unwrapping and count a record once per reason. Raw times are in the
    layout's time unit; with ``time_wrap_bits`` they are unwrapped with period
    ``wrap_period`` (default 2**bits: the counter is the time value itself). Samples whose time is not later than every earlier kept sample of
    their stream are dropped ("time not increasing", "duplicate time"; the CSV reader's rule, which
    keeps the longest time-increasing run: a short stretch out of order is dropped rather than
    the timeline after it)."""

    streams = {"imu": imu, "mag": mag}
    if units.time_wrap_bits:
        ids = np.concatenate([s[0] for s in streams.values() if s is not None])
        traw = np.concatenate([s[1] for s in streams.values() if s is not None])
        order = np.argsort(ids, kind="stable")
        period = float(2**units.time_wrap_bits) if wrap_period is None else wrap_period
        un, wraps = unwrap_clock(traw[order], period)
        traw = traw.copy()
        traw[order] = un
        n_imu = imu[0].shape[0]
        streams["imu"] = (imu[0], traw[:n_imu], *imu[2:])
        if mag is not None:
            streams["mag"] = (mag[0], traw[n_imu:], *mag[2:])
        counts = {**counts, "clock wraps": wraps}
    back_ids, dup_ids, kept = [], [], {}
    for name, s in streams.items():
        if s is None:
            continue
        keep, back, dup = _order(s[1])
        back_ids.append(s[0][back])
        dup_ids.append(s[0][dup])
        kept[name] = tuple(a[keep] for a in s)
    skipped = dict(skipped)
    nb = np.unique(np.concatenate(back_ids)).size
    nd = np.unique(np.concatenate(dup_ids)).size
    if nb:
        skipped["time not increasing"] = skipped.get("time not increasing", 0) + nb
    if nd:
        skipped["duplicate time"] = skipped.get("duplicate time", 0) + nd
    skipped = {k: int(v) for k, v in skipped.items() if v}
    k_imu, k_mag = kept["imu"], kept.get("mag")
    if k_mag is not None and k_mag[0].size == 0:
        k_mag = None
    nonfinite = int((~np.isfinite(np.column_stack(k_imu[2:]))).any(axis=1).sum())
    if k_mag is not None:
        nonfinite += int((~np.isfinite(k_mag[2])).any(axis=1).sum())
    counts = {**counts, "imu samples": int(k_imu[0].size), "mag samples": 0 if k_mag is None else int(k_mag[0].size)}
    if nonfinite:
        counts["non-finite values"] = nonfinite
    report = ReadReport(rows=int(rows), skipped=skipped, counts=counts)
    if k_imu[0].size < 2:
        detail = f"; {report.summary_line()}" if report.total_skipped else ""
        raise LogFormatError(
            f"{label}: {k_imu[0].size} IMU sample(s) in {rows} {record_name} (at least 2 are needed){detail}"
        )
    t0 = float(k_imu[1][0]) if k_mag is None else float(min(k_imu[1][0], k_mag[1][0]))
    scale = units.time_scale

    def times(t: np.ndarray) -> np.ndarray:
        return (t - t0) * scale

    fg, fa, fm = units.factors
    meta = LogMeta(source=label, format=fmt, extra={"t_first_s": t0 * scale, **extra})
    try:
        if units.counts:
            mt = np.zeros(0) if k_mag is None else times(k_mag[1])
            mv = np.zeros((0, 3)) if k_mag is None else k_mag[2]
            return RawImuLog(times(k_imu[1]), k_imu[2], k_imu[3], mt, mv, meta, report)
        samples = ImuSamples(times(k_imu[1]), k_imu[2] * fg, k_imu[3] * fa)
        mags = None if k_mag is None else MagSamples(times(k_mag[1]), k_mag[2] * fm)
        return ImuLog(imu=samples, mag=mags, meta=meta, report=report)
    except ValueError as exc:  # e.g. two raw times that become equal once scaled
        raise LogFormatError(f"{label}: {exc}") from None
