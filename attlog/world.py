"""The world a log was recorded in: magnetic declination, field intensity and inclination, gravity.

A log that knows its site records it as metadata (docs/formats.md, "World metadata"): the CSV
logs and truth files of `attlog simulate` carry ``# declination_deg: -21.0`` ... lines (any CSV
log may carry them, e.g. added by hand), and read_csv_log puts them into
``LogMeta.extra["world"]`` as a :class:`World`. `attlog run` takes the declination from there
when no setting gives one (:func:`resolve_declination`); `attlog compare` uses the declination
recorded with an estimate and with its reference to compare them in the same world frame.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

__all__ = ["DECLINATION_SOURCES", "WORLD_KEYS", "World", "declination_text", "resolve_declination",
           "table_declination", "world_of"]

#: Metadata key → what it means (unit and sign) and its allowed closed range.
WORLD_KEYS: dict[str, tuple[str, float, float]] = {
    "declination_deg": ("magnetic declination, degrees, + east (true north to magnetic north)", -180.0, 180.0),
    "inclination_deg": ("magnetic inclination (dip), degrees, + down", -90.0, 90.0),
    "field_ut": ("Earth field intensity, µT", 0.0, math.inf),
    "gravity_mps2": ("gravity, m/s²", 0.0, math.inf),
}

#: Where `attlog run` took the declination from (RunSummary.declination_source).
DECLINATION_SOURCES = {
    "given": "as given",
    "log": "from the log's metadata",
    "default": "default: yaw from magnetic north; --declination for true north",
}


@dataclass(frozen=True)
class World:
    """A site's magnetic field and gravity; None where the log does not say."""

    declination_deg: float | None = None
    inclination_deg: float | None = None
    field_ut: float | None = None
    gravity_mps2: float | None = None

    def metadata(self) -> dict[str, str]:
        """The known values as metadata lines' {key: value} (shortest round-trip floats)."""
        return {f.name: repr(float(v)) for f in fields(self) if (v := getattr(self, f.name)) is not None}

    @classmethod
    def from_metadata(cls, meta: Mapping[str, Any]) -> World | None:
        """The world recorded in `meta` ({key: value} strings), or None when it records none.
        Raises ValueError naming the key for a value that is not a number in its range."""
        values: dict[str, float] = {}
        for key, (_, lo, hi) in WORLD_KEYS.items():
            if key not in meta:
                continue
            try:
                v = float(str(meta[key]).strip())
            except ValueError:
                raise ValueError(f"metadata {key}: expected a number, got {meta[key]!r}") from None
            if not (math.isfinite(v) and lo <= v <= hi) or (hi == math.inf and v <= 0):
                raise ValueError(f"metadata {key}: {v!r} is out of range ({WORLD_KEYS[key][0]})")
            values[key] = v
        return cls(**values) if values else None


def world_of(meta: Any) -> World | None:
    """The World recorded in a LogMeta (extra["world"]), or None."""
    extra = getattr(meta, "extra", None) or {}
    w = extra.get("world")
    if isinstance(w, World):
        return w
    if isinstance(w, Mapping):
        return World(**{k: (None if v is None else float(v)) for k, v in w.items() if k in WORLD_KEYS})
    return None


def resolve_declination(config: Any, meta: Any) -> tuple[Any, str]:
    """(config, where its declination comes from: "given", "log" or "default").

    A declination in the settings (--declination, --config, a calibration file) wins; else the
    one the log's metadata records (world_of) is put into the config; else the config is left
    as it is, with None, which the filter takes as 0 (yaw relative to magnetic north)."""
    if config.declination_deg is not None:
        return config, "given"
    w = world_of(meta)
    if w is not None and w.declination_deg is not None:
        return config.updated(declination_deg=w.declination_deg), "log"
    return config, "default"


def declination_text(declination_deg: float | None, source: str) -> str:
    """'declination -21.0° (from the log's metadata)' for the run summary."""
    d = 0.0 if declination_deg is None else float(declination_deg)
    return f"declination {d:.1f}° ({DECLINATION_SOURCES.get(source, source)})"


_CONFIG_DECLINATION = re.compile(r"declination_deg=(None|[-+0-9.eE]+|nan|inf)")


def table_declination(meta: Mapping[str, str]) -> float | None:
    """The declination an attitude table's north refers to: its `declination_deg` metadata
    (truth files: the simulated world's; attlog outputs: the one the filter used), or for an
    older attlog output the one in its `config` line (None there means 0); None when unknown."""
    w = World.from_metadata(meta)
    if w is not None and w.declination_deg is not None:
        return w.declination_deg
    m = _CONFIG_DECLINATION.search(str(meta.get("config", ""))) if "attlog_version" in meta else None
    if m is None:
        return None
    return 0.0 if m.group(1) == "None" else float(m.group(1))
