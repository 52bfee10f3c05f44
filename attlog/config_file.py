"""Filter settings from a TOML file (docs/config.md): a `[filter]` table of EkfConfig fields."""
from __future__ import annotations

import sys
from pathlib import Path

from .errors import ConfigError
from .estimation.config import EkfConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def config_from_mapping(table: dict, source: str = "config") -> EkfConfig:
    """EkfConfig from a dict of settings; unknown keys and bad values raise ConfigError."""
    known = set(EkfConfig.field_names())
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"{source}: unknown filter setting(s) {', '.join(unknown)}; "
                          f"known: {', '.join(sorted(known))}")
    values = dict(table)
    if "gyro_noise_dps_rthz" in values and isinstance(values["gyro_noise_dps_rthz"], list):
        values["gyro_noise_dps_rthz"] = tuple(values["gyro_noise_dps_rthz"])
    try:
        return EkfConfig(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_config(path: str | Path | None) -> EkfConfig:
    """Read `[filter]` settings from a TOML file; None gives the documented defaults."""
    if path is None:
        return EkfConfig()
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    extra = sorted(set(data) - {"filter"})
    if extra:
        raise ConfigError(f"{p}: unknown table(s) {', '.join(extra)}; settings go under [filter]")
    return config_from_mapping(data.get("filter", {}), str(p))
