"""Reading the TOML files a user writes (filter settings, calibration, mappings, layouts,
device profiles): one place for the errors, each one line naming the file."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from .errors import ConfigError

#: Deepest nesting of arrays and tables accepted: no attlog file needs more than a few levels,
#: and a deeper document (``x = [[[[...]]]]``) could only exhaust the parser's stack.
MAX_DEPTH = 32

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """The TOML document in `text`; ConfigError naming `source` when it is not valid TOML or
    nests arrays and tables deeper than MAX_DEPTH."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML ({_first_line(exc)})") from None
    except RecursionError:
        raise ConfigError(f"{source}: not valid TOML (nested deeper than {MAX_DEPTH} levels)") from None
    if _depth(doc) > MAX_DEPTH:
        raise ConfigError(f"{source}: not valid TOML (nested deeper than {MAX_DEPTH} levels)")
    return doc


def _depth(doc: Any) -> int:
    """How deep lists and dicts nest in a parsed document (iteratively: no recursion)."""
    deepest = 0
    todo = [(doc, 1)]
    while todo:
        value, level = todo.pop()
        deepest = max(deepest, level)
        items = value.values() if isinstance(value, dict) else value
        todo.extend((v, level + 1) for v in items if isinstance(v, (dict, list)))
    return deepest


def _first_line(exc: BaseException) -> str:
    """The first line of an exception's message."""
    lines = str(exc).strip().splitlines()
    return lines[0] if lines else type(exc).__name__


def shown(value: Any, limit: int = 60) -> str:
    """repr(value) for a message, cut to about `limit` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 1] + "…"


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
