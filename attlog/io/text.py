"""Text taken from input files, made safe to print in one-line messages."""
from __future__ import annotations

__all__ = ["printable"]

#: Longest text kept by :func:`printable` before it is cut.
MAX_CHARS = 200


def _escape(ch: str) -> str:
    """One non-printable character as a Python-style escape (\\x1b, \\u202e, \\U0001f000)."""
    code = ord(ch)
    if code < 0x100:
        return f"\\x{code:02x}"
    if code < 0x10000:
        return f"\\u{code:04x}"
    return f"\\U{code:08x}"


def printable(text: object, limit: int = MAX_CHARS) -> str:
    """`text` with control, format and other non-printable characters escaped, cut to `limit` characters."""
    s = text if isinstance(text, str) else str(text)
    if len(s) > limit:
        s = f"{s[:limit]}... ({len(s) - limit} more characters)"
    if s.isprintable():
        return s
    return "".join(ch if ch.isprintable() else _escape(ch) for ch in s)
