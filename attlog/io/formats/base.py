"""What every input format module of attlog.io.formats provides, and the helpers they share.

An input format is a module with

* ``NAME`` (what ``--format`` takes), ``DESCRIPTION`` (one line for help texts), ``SUFFIXES``
  (the usual file name endings, for people: detection never looks at them), ``MAGIC`` (bytes a
  file of the format starts with, or None) and ``AUTO`` (whether detection may choose it);
* ``detect(head) -> bool``: whether the first bytes of a file (up to 64 KiB, gzip not undone)
  are of this format;
* ``read(source, label, **options) -> ImuLog``: the log in SI units; ``source`` is a path or a
  binary stream (stdin after detection), ``options`` those of attlog.io.readers.read_log
  (each format takes the ones it needs and ignores the rest);
* ``info(path) -> dict`` where the format has more to tell than the log (MCAP), and ``write``
  where attlog writes the format (their signatures are the writers').

An output format is a module with ``NAME``, ``OUTPUT_SUFFIXES`` (the name endings that choose
it), ``TABLE`` (whether it is a table written through attlog.io.tables.writers.open_table,
chunk by chunk, whose columns can be chosen) and ``write_log(path, log, *, protect)`` (what
`attlog convert` writes; returns the counts written when the writer reports them, else None).

The reader modules (numpy, pyarrow, mcap...) are imported inside these functions: the registry
is read by `attlog --help` (the --format choices), which must not load them.
"""
from __future__ import annotations

import os
import zlib
from typing import Any

GZIP_MAGIC = b"\x1f\x8b"
#: Bytes of a file looked at to detect its format.
HEAD_BYTES = 65536


def gunzip_head(head: bytes, limit: int = 4096) -> bytes | None:
    """Up to `limit` decompressed bytes of the start of a gzip stream (a truncated stream gives
    what it holds), or None if it is not valid gzip."""
    d = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        return d.decompress(head, limit)
    except zlib.error:
        return None


def _is_text(text: bytes) -> bool:
    if b"\x00" in text:
        return False
    try:
        text.decode("utf-8")
    except UnicodeDecodeError:
        try:  # a cut in the middle of a multi-byte character at the end is fine
            text[:-3].decode("utf-8")
        except UnicodeDecodeError:
            return False
    return True


def text_head(head: bytes) -> bytes | None:
    """The start of a file as text (gzip looked through), or None when it is not text: the
    precondition of the text formats' detection."""
    inner = head
    if head[:2] == GZIP_MAGIC:
        inner = gunzip_head(head, HEAD_BYTES)
        if inner is None:
            return None
    return inner if _is_text(inner[:4096]) else None


def to_si(log: Any, profile: Any) -> Any:
    """An ImuLog as it is; a RawImuLog (counts) through the device profile (default: the paper's)."""
    # numpy loads with these: not at the top, the registry is read by `attlog --help`
    from ...calibration.device_profile import load_device_profile
    from ...calibration.models import DeviceModel
    from ...types import ImuLog

    if isinstance(log, ImuLog):
        return log
    model = profile if isinstance(profile, DeviceModel) else load_device_profile(profile)
    return model.to_imu_log(log)


def bytes_or_path(source: Any) -> Any:
    """Paths stay paths; a stream (stdin) is read into bytes for the readers that parse in memory."""
    if isinstance(source, (str, os.PathLike)):
        return source
    return source.read()
