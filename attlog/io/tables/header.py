"""A CSV header that names its columns and units in words ("Time (s)", "Gyroscope X (deg/s)",
"accel_y [m/s^2]", "MagZ (uT)") read as a column mapping: no mapping file needed, nothing guessed.

Each name is a quantity (time; gyro, accelerometer or magnetometer), an axis for the sensors
(x, y, z, as the name's last letter or word) and an optional unit in brackets. A header is
taken only when it names exactly one time column and the three axes of the gyro and of the
accelerometer (the magnetometer's three, or none); anything else is left to the reader's
one-line error. Units not given are the schema's (s, rad/s, m/s², µT): the readings are
checked against them (attlog.io.units). The body axes are the sensor's as logged.
"""
from __future__ import annotations

import re

from .mapping import ColumnMapping

#: Words that name each quantity (matched at the start of the name, lower case).
QUANTITY_WORDS = {
    "time": ("time", "timestamp", "t"),
    "gyro": ("gyroscope", "gyro", "angular_velocity", "angular velocity", "gyr", "omega", "w"),
    "accel": ("accelerometer", "acceleration", "accel", "acc", "linear_acceleration", "a"),
    "mag": ("magnetometer", "magnetic_field", "magnetic field", "mag", "m"),
}
#: Unit spellings → the unit names ColumnMapping takes (time: its factor to seconds).
TIME_UNITS = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "μs": 1e-6, "ns": 1e-9}
GYRO_UNITS = {"rad/s": "rad/s", "deg/s": "deg/s", "dps": "deg/s", "°/s": "deg/s"}
ACCEL_UNITS = {"m/s^2": "m/s2", "m/s2": "m/s2", "m/s²": "m/s2", "mps2": "m/s2", "g": "g"}
MAG_UNITS = {"ut": "uT", "µt": "uT", "μt": "uT", "nt": "nT", "mg": "mG", "g": "G", "gauss": "G", "t": "T"}

_UNIT = re.compile(r"^(?P<name>.*?)\s*[(\[](?P<unit>[^)\]]*)[)\]]\s*$")
_AXIS = re.compile(r"^(?P<stem>.*?)[\s_.-]*(?P<axis>[xyz])$")


def _parts(name: str) -> tuple[str, str | None, str | None]:
    """(quantity word part, axis, unit) of one header name, lower case where it does not matter."""
    name = name.strip().strip('"').strip()
    unit = None
    m = _UNIT.match(name)
    if m:
        name, unit = m.group("name"), m.group("unit").strip()
    axis = None
    a = _AXIS.match(name.lower())
    stem = name.lower()
    if a and a.group("stem"):
        stem, axis = a.group("stem").rstrip(" _.-"), a.group("axis")
    return stem, axis, unit


def _quantity(stem: str) -> str | None:
    """The quantity a name's stem names, None for none."""
    for q, words in QUANTITY_WORDS.items():
        if stem in words:
            return q
    for q, words in QUANTITY_WORDS.items():
        if any(len(w) > 2 and stem.startswith(w) for w in words):
            return q
    return None


def mapping_from_header(names: list[str]) -> ColumnMapping | None:
    """The ColumnMapping a worded header spells out (module docstring), or None."""
    time: list[tuple[str, str | None]] = []
    axes: dict[str, dict[str, tuple[str, str | None]]] = {"gyro": {}, "accel": {}, "mag": {}}
    for raw in names:
        stem, axis, unit = _parts(raw)
        q = _quantity(stem)
        if q == "time" and axis is None:
            time.append((raw, unit))
        elif q in axes and axis is not None:
            if axis in axes[q]:
                return None  # two columns for one axis: not for a guess
            axes[q][axis] = (raw, unit)
    if len(time) != 1 or len(axes["gyro"]) != 3 or len(axes["accel"]) != 3 or len(axes["mag"]) not in (0, 3):
        return None
    t_name, t_unit = time[0]
    kwargs: dict = {"t": t_name}
    if t_unit is not None:
        if t_unit.lower() not in TIME_UNITS:
            return None
        kwargs["time_scale"] = TIME_UNITS[t_unit.lower()]
    for q, key, table in (("gyro", "gyro_unit", GYRO_UNITS), ("accel", "accel_unit", ACCEL_UNITS),
                          ("mag", "mag_unit", MAG_UNITS)):
        cols = axes[q]
        kwargs[q] = tuple(cols[a][0] for a in "xyz") if cols else ()
        units = {cols[a][1] for a in cols}
        if len(units) > 1:
            return None
        unit = next(iter(units)) if units else None
        if unit is not None:
            spelled = table.get(unit if q == "gyro" else unit.lower(), table.get(unit))
            if spelled is None:
                return None
            kwargs[key] = spelled
    return ColumnMapping(quat=(), body_frame="sensor", **kwargs)  # the axes as logged: not known to be FRD
