"""ArduPilot DataFlash (``.bin``) input (docs/formats.md, "ArduPilot DataFlash"): IMU,
magnetometer and the onboard attitude of a flight log → ImuLog, parsed here (no pymavlink).

The file is a sequence of messages ``0xA3 0x95 <type> <payload>``. FMT messages (type 128, 89
bytes) describe every type: its length (header included), name, format string (one character
per field: struct-like, little-endian, packed) and column names. FMTU, UNIT and MULT give units
and multipliers per column; they are read for `attlog info`, the units of the fields used here
are ArduPilot's documented ones:

* ``IMU``: GyrX/Y/Z rad/s, AccX/Y/Z m/s² (specific force), TimeUS; instance ``I`` (older logs:
  IMU, IMU2, IMU3 messages).
* ``MAG``: MagX/Y/Z milligauss → µT (×0.1); instance ``I`` (older: MAG, MAG2, MAG3).
* ``ATT``: Roll, Pitch, Yaw in degrees (ZYX, body FRD → NED): the reference attitude, as a
  quaternion.
* ``PARM``: ``COMPASS_DEC`` (radians) → the log's declination in degrees; ``AHRS_ORIENTATION``
  (the board's mounting, already applied to the logged IMU and MAG: recorded, not applied).

Damage: the walk resynchronises on the next 0xA3 0x95 after bytes that are no message (a
corrupt header byte, an unknown type, a message not followed by the next header): counted as
"corrupt message" (each resynchronisation) and "bytes skipped"; a file that ends inside a
message is counted as "truncated file". A message type whose FMT does not fit its format string
is counted ("bad FMT record") and its messages skipped.
"""
from __future__ import annotations

import os
from array import array
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import LogFormatError
from .flight_controller import MILLIGAUSS_TO_UT, FlightLog, Stream, assemble, in_time_order
from .text import printable

HEAD = b"\xa3\x95"
FMT_TYPE = 128
FMT_LENGTH = 89  # 3 header + type, length, name[4], format[16], columns[64]
MAGIC = HEAD + bytes([FMT_TYPE])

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


@dataclass
class Walk:
    """Where every message of each type starts (payload offsets), and what the walk met."""

    formats: dict[int, MessageFormat]
    positions: dict[int, array]  # int64 offsets (8 bytes a message, not a Python int's 36)
    counts: Counter
    skipped: Counter
    messages: int = 0


def walk_dataflash(data: bytes) -> Walk:
    """One pass over the messages (module docstring: damage and resynchronisation)."""
    n = len(data)
    formats: dict[int, MessageFormat] = {}
    positions: dict[int, array] = {}
    counts: Counter[str] = Counter()
    skipped: Counter[str] = Counter()
    bad_fmt: set[int] = set()
    messages = 0
    pos = 0
    find = data.find

    def resync(start: int) -> int:
        nxt = find(HEAD, start)
        end = n if nxt < 0 else nxt
        skipped["corrupt message"] += 1
        skipped["bytes skipped"] += end - pos
        return end

    while pos < n:
        if data[pos:pos + 2] != HEAD:
            if n - pos < 3 and HEAD.startswith(data[pos:]):
                skipped["truncated file"] += 1
                break
            pos = resync(pos + 1)
            continue
        if pos + 3 > n:
            skipped["truncated file"] += 1
            break
        typ = data[pos + 2]
        if typ == FMT_TYPE:
            length = FMT_LENGTH
        elif typ in formats:
            length = formats[typ].length
        elif typ in bad_fmt:
            length = -1
        else:
            pos = resync(pos + 1)
            continue
        if length > 0 and pos + length > n:
            skipped["truncated file"] += 1
            break
        if length > 0:
            after = data[pos + length:pos + length + 2]
            if after and after != HEAD[:len(after)]:
                pos = resync(pos + 1)  # not followed by a message: this one is not what it seems
                continue
        else:  # a type whose FMT was refused: skip to the next header
            nxt = find(HEAD, pos + 3)
            skipped["messages of a bad FMT type"] += 1
            pos = n if nxt < 0 else nxt
            continue
        payload_at = pos + 3
        if typ == FMT_TYPE:
            mf = _message_format(data[payload_at:payload_at + FMT_LENGTH - 3])
            described = data[payload_at]
            if mf is None:
                if described != FMT_TYPE:
                    bad_fmt.add(described)
                    skipped["bad FMT record"] += 1
            elif described != FMT_TYPE:
                formats[described] = mf
                bad_fmt.discard(described)
        else:
            got = positions.get(typ)
            if got is None:
                got = positions[typ] = array("q")
            got.append(payload_at)
        messages += 1
        pos += length
    return Walk(formats, positions, counts, skipped, messages)


def _table(data: bytes, walk: Walk, typ: int) -> dict[str, np.ndarray]:
    """The columns of every message of one type (multipliers applied to c, C, e, E, L fields)."""
    mf = walk.formats[typ]
    at = np.frombuffer(walk.positions.get(typ, array("q")), dtype=np.int64)
    size = mf.dtype.itemsize
    raw = np.frombuffer(data, dtype=np.uint8)
    rows = raw[at[:, None] + np.arange(size)] if at.size else np.zeros((0, size), np.uint8)
    rec = np.ascontiguousarray(rows).view(mf.dtype).reshape(-1)
    out: dict[str, np.ndarray] = {}
    for c, k in zip(mf.columns, mf.scale):
        v = rec[c]
        out[c] = v.astype(np.float64) * k if k != 1.0 else v
    return out


def _types_named(walk: Walk) -> dict[str, int]:
    return {mf.name: t for t, mf in walk.formats.items()}


def _instance_table(data: bytes, walk: Walk, base: str, instance: int, need: tuple[str, ...]) -> \
        tuple[dict[str, np.ndarray], str] | None:
    """The rows of instance N of a sensor message: column I == N of BASE, or (older logs)
    the message BASE (N = 0), BASE2, BASE3 ..."""
    named = _types_named(walk)
    typ = named.get(base)
    if typ is not None and all(c in walk.formats[typ].columns for c in need):
        tab = _table(data, walk, typ)
        if "I" in tab:
            keep = tab["I"].astype(np.int64) == instance
            if keep.any():
                return {k: v[keep] for k, v in tab.items()}, f"{base}[{instance}]"
        elif instance == 0:
            return tab, base
    old = named.get(f"{base}{instance + 1}") if instance > 0 else None
    if old is not None and all(c in walk.formats[old].columns for c in need):
        return _table(data, walk, old), f"{base}{instance + 1}"
    return None


def _instances(data: bytes, walk: Walk, base: str) -> str:
    named = _types_named(walk)
    found: list[int] = []
    typ = named.get(base)
    if typ is not None and walk.positions.get(typ):
        tab = _table(data, walk, typ)
        found = sorted({int(i) for i in tab["I"]}) if "I" in tab else [0]
    found += [k - 1 for k in range(2, 10) if walk.positions.get(named.get(f"{base}{k}", -1))]
    return ", ".join(str(i) for i in sorted(set(found))) or "none"


def parameters(data: bytes, walk: Walk) -> dict[str, float]:
    """The first value of each parameter in PARM messages."""
    typ = _types_named(walk).get("PARM")
    if typ is None or not walk.positions.get(typ):
        return {}
    tab = _table(data, walk, typ)
    if "Name" not in tab or "Value" not in tab:
        return {}
    out: dict[str, float] = {}
    for name, value in zip(tab["Name"], tab["Value"]):
        key = printable(_text(bytes(name)))
        out.setdefault(key, float(value))
    return out


def _read_bytes(source: Any) -> bytes:
    if isinstance(source, (str, os.PathLike)):
        with open(source, "rb") as fh:
            return fh.read()
    return bytes(source)


def read_dataflash_log(source: Any, label: str, *, imu_instance: int | None = None,
                       mag_instance: int | None = None) -> Any:
    """Read an ArduPilot DataFlash log (a path or its bytes) into an ImuLog (module docstring)."""
    data = _read_bytes(source)
    if not data.startswith(MAGIC):
        raise LogFormatError(f"{label}: not an ArduPilot DataFlash log (it does not start with an FMT message)")
    walk = walk_dataflash(data)
    skipped, counts = walk.skipped, walk.counts
    warnings: list[str] = []
    n_imu = 0 if imu_instance is None else int(imu_instance)
    imu_cols = ("TimeUS", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ")
    got = _instance_table(data, walk, "IMU", n_imu, imu_cols)
    if got is None:
        raise LogFormatError(f"{label}: no IMU instance {n_imu} (IMU instances: {_instances(data, walk, 'IMU')}; "
                             f"{walk.messages} messages read)")
    tab, src = got
    imu = Stream(tab["TimeUS"].astype(np.int64),
                 np.column_stack([tab[c].astype(np.float64) for c in imu_cols[1:]]), src)
    mag = None
    n_mag = 0 if mag_instance is None else int(mag_instance)
    got = _instance_table(data, walk, "MAG", n_mag, ("TimeUS", "MagX", "MagY", "MagZ"))
    if got is not None:
        tab, src = got
        mag = Stream(tab["TimeUS"].astype(np.int64),
                     np.column_stack([tab[c].astype(np.float64) for c in ("MagX", "MagY", "MagZ")]) * MILLIGAUSS_TO_UT,
                     src)
    elif mag_instance is not None:
        raise LogFormatError(f"{label}: no magnetometer instance {n_mag} (MAG instances: "
                             f"{_instances(data, walk, 'MAG')})")
    ref = None
    att = _types_named(walk).get("ATT")
    if att is not None and all(c in walk.formats[att].columns for c in ("TimeUS", "Roll", "Pitch", "Yaw")):
        from ..geometry.euler import euler_to_quat

        tab = _table(data, walk, att)
        e = np.radians(np.column_stack([tab[c].astype(np.float64) for c in ("Roll", "Pitch", "Yaw")]))
        ok = np.all(np.isfinite(e), axis=1)
        if ok.any():
            ref = Stream(tab["TimeUS"].astype(np.int64)[ok], euler_to_quat(e[ok]), "ATT (Roll, Pitch, Yaw)")
    rows = len(imu) + (len(mag) if mag is not None else 0) + (len(ref) if ref is not None else 0)
    imu = in_time_order(imu, skipped, "IMU")
    mag = in_time_order(mag, skipped, "magnetometer") if mag is not None else None
    ref = in_time_order(ref, skipped, "reference") if ref is not None else None
    if len(imu) < 2:
        lost = ", ".join(f"{k}: {v}" for k, v in skipped.items() if v)
        raise LogFormatError(f"{label}: {len(imu)} IMU samples in {imu.source}{f' ({lost})' if lost else ''}; "
                             "at least 2 are needed")
    params = parameters(data, walk)
    used = {k: params[k] for k in PARAMETERS_USED if k in params}
    dec = used.get("COMPASS_DEC")
    declination = float(np.degrees(dec)) if dec is not None and np.isfinite(dec) and abs(dec) <= np.pi else None
    orientation = used.get("AHRS_ORIENTATION")
    if orientation:
        warnings.append(f"AHRS_ORIENTATION is {orientation:g}: the logged IMU and MAG are taken as already "
                        "rotated into the vehicle's body frame (ArduPilot logs them after the board rotation)")
    extra: dict[str, Any] = {
        "parameters": used,
        "declination_from": "COMPASS_DEC" if declination is not None else None,
        "warnings": warnings,
    }
    fl = FlightLog("dataflash", str(label), imu, mag, ref, declination, None, extra)
    return assemble(fl, rows=rows, skipped=skipped, counts=counts)


def dataflash_info(path: str) -> dict[str, Any]:
    """What `attlog info` tells of a DataFlash log: every message type with its count and rate
    (TimeUS), the instances of IMU and MAG, the parameters used, and the damage met."""
    data = _read_bytes(path)
    walk = walk_dataflash(data)
    types = []
    for typ, mf in sorted(walk.formats.items(), key=lambda kv: kv[1].name):
        count = len(walk.positions.get(typ, []))
        rate = None
        if count > 1 and "TimeUS" in mf.columns:  # the mean rate: the instances of a type share it
            t = _table(data, walk, typ)["TimeUS"].astype(np.int64)
            span = float(t.max() - t.min()) * 1e-6
            rate = (count - 1) / span if span >= 0.1 else None
        types.append({"name": printable(mf.name), "type": typ, "messages": count, "rate_hz": rate,
                      "format": printable(mf.format), "columns": [printable(c) for c in mf.columns]})
    params = parameters(data, walk)
    return {
        "path": str(path),
        "format": "dataflash",
        "size_bytes": len(data),
        "messages": walk.messages,
        "message_types": types,
        "imu_instances": _instances(data, walk, "IMU"),
        "mag_instances": _instances(data, walk, "MAG"),
        "parameters_used": {k: params[k] for k in PARAMETERS_USED if k in params},
        "parameters": len(params),
        "damage": {k: int(v) for k, v in walk.skipped.items() if v},
    }
