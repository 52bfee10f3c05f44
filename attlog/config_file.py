"""Filter settings from a TOML file (docs/config.md): a `[filter]` table of EkfConfig fields.

Values are checked against the field's type before EkfConfig validates its ranges: a number
where a number is expected (a TOML integer is fine, a boolean is not), true/false for a
boolean, a string for a string; NaN and ±inf are refused. Magnetic inclination must lie in
[-90, 90]° and declination in [-180, 180]°. Every failure is a one-line ConfigError naming
the file and the key.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .estimation.config import RANGES, EkfConfig, check_range
from .toml_file import read_toml


def _kinds() -> dict[str, str]:
    """Field name → 'float', 'bool', 'str', 'floats' (1 or 3 numbers) or '' (not checked)."""
    out = {}
    for f in dataclasses.fields(EkfConfig):
        t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        t = t.replace(" ", "")
        if t in ("float", "float|None", "Optional[float]", "int", "int|None"):
            out[f.name] = "float"
        elif t in ("bool",):
            out[f.name] = "bool"
        elif t in ("str", "str|None"):
            out[f.name] = "str"
        elif t.startswith("tuple[float"):
            out[f.name] = "floats"
        else:
            out[f.name] = ""
    return out


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_setting(name: str, value: Any) -> Any:
    """Check one setting's type and range (RANGES); returns the value as EkfConfig takes it.
    Raises ConfigError with the key as its context (its message starts with the key)."""
    kind = _kinds().get(name, "")
    if kind == "float":
        if not _is_number(value):
            raise ConfigError(f"expected a number, got {value!r}", key=name)
        if not math.isfinite(value):
            raise ConfigError(f"expected a finite number, got {value!r}", key=name)
        value = float(value)
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"expected true or false, got {value!r}", key=name)
    elif kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {value!r}", key=name)
    elif kind == "floats":
        items = value if isinstance(value, (list, tuple)) else [value]
        if not items or not all(_is_number(v) and math.isfinite(v) for v in items) or len(items) not in (1, 3):
            raise ConfigError(f"expected a finite number or a list of 3, got {value!r}", key=name)
        value = tuple(float(v) for v in items) if isinstance(value, (list, tuple)) else float(value)
    if name in RANGES:
        for v in value if isinstance(value, tuple) else (value,):
            try:
                check_range(name, v)
            except ConfigError as exc:
                raise ConfigError(str(exc).removeprefix(name + " "), key=name) from None
    return value


def config_from_mapping(table: dict, source: str = "config", base: EkfConfig | None = None) -> EkfConfig:
    """EkfConfig from a dict of settings (over `base`, default EkfConfig()); unknown keys,
    wrong types and bad values raise ConfigError naming `source` (its file) and the key."""
    if not isinstance(table, dict):
        raise ConfigError(f"'filter' must be a table ([filter] followed by key = value lines), "
                          f"got {type(table).__name__}", file=source)
    known = EkfConfig.field_names()
    unknown = [k for k in table if k not in known]
    if unknown:
        hints = []
        for k in unknown:
            close = difflib.get_close_matches(k, known, n=1)
            hints.append(f"{k} (did you mean {close[0]}?)" if close else k)
        raise ConfigError(f"unknown filter setting(s) {', '.join(hints)}; known: {', '.join(sorted(known))}",
                          file=source)
    values = {}
    for k, v in table.items():
        try:
            values[k] = check_setting(k, v)
        except ConfigError as exc:
            raise ConfigError(exc.message, file=source, key=f"[filter] {k}") from None
    try:
        return dataclasses.replace(base, **values) if base is not None else EkfConfig(**values)
    except ConfigError as exc:  # EkfConfig's own checks (one field against another)
        raise ConfigError(str(exc), file=source) from None


def load_config(path: str | Path | None, base: EkfConfig | None = None) -> EkfConfig:
    """Read `[filter]` settings from a TOML file over `base` (default: the documented
    defaults); None gives `base`."""
    if path is None:
        return base or EkfConfig()
    p = Path(path)
    data = read_toml(p, "config")
    extra = sorted(set(data) - {"filter"})
    if extra:
        raise ConfigError(f"unknown table(s) or key(s) {', '.join(extra)}; settings go under [filter]", file=p)
    return config_from_mapping(data.get("filter", {}), str(p), base=base)
