"""Reading the TOML files a user writes (filter settings, calibration, mappings, layouts,
device profiles): one place for the errors, each one line naming the file."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from .errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """The TOML document in `text`; ConfigError naming `source` when it is not valid TOML."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML ({exc})") from None


def read_toml(path: str | Path, kind: str) -> dict[str, Any]:
    """Read the TOML file `path` (a `kind` of file: "config", "calibration", ... for the
    messages); ConfigError for a missing, unreadable, non-UTF-8 or invalid file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such {kind} file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a {kind} file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read {kind} file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text (UTF-8) TOML file") from None
    return parse_toml(text, str(p))
