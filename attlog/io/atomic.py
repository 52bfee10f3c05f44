"""Atomic file output: write to a temporary file beside the target, rename into place on success.

A reader of the target path sees either the old file or the complete new one, never a
partial write: the data goes to a hidden temporary file in the target's own directory (so
that the final ``os.replace`` is a same-filesystem rename) and the temporary file is removed
on *any* exception, KeyboardInterrupt included. Parent directories are created.

``protect`` lists input paths that must not be overwritten (``attlog run in.csv -o in.csv``):
writing onto one of them raises :class:`~attlog.errors.AttlogError` before anything is touched.
OS failures (permission denied, disk full, ...) are re-raised as ``AttlogError`` naming the path.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from attlog.errors import AttlogError

__all__ = ["atomic_output", "atomic_write", "check_not_input", "remove_temporaries", "temporary_prefix"]


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)  # also catches hard links and symlinks
    except OSError:
        pass
    return a.resolve() == b.resolve()


def check_not_input(path: str | os.PathLike[str], protect: Sequence[str | os.PathLike[str]] = ()) -> None:
    """Raise AttlogError if ``path`` is (the same file as) one of the ``protect`` paths."""
    target = Path(path)
    for p in protect:
        if str(p) == "-":
            continue
        if _same_file(target, Path(p)):
            raise AttlogError(f"refusing to overwrite the input {p} (choose another output path)")


def temporary_prefix(path: str | os.PathLike[str]) -> str:
    """Name prefix of the temporary files written beside ``path`` (``.NAME.``; suffix ``.tmp``)."""
    return f".{Path(path).name}."


def remove_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files an atomic write of ``path`` left behind when its process was
    killed before its own cleanup could run (a batch worker stopped by the parent). Only for
    writers known to be dead: a live writer's temporary file would vanish under it. Returns
    the files removed; ``path`` itself is never touched."""
    target = Path(path)
    removed = []
    prefix = temporary_prefix(target)
    try:
        names = os.listdir(target.parent)
    except OSError:
        return removed
    for name in names:
        if name.startswith(prefix) and name.endswith(".tmp") and "." not in name[len(prefix):-4]:
            p = target.parent / name
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    return removed


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(
    path: str | os.PathLike[str], *, protect: Sequence[str | os.PathLike[str]] = (), fsync: bool = True
) -> Iterator[Path]:
    """Context manager yielding a temporary path in ``path``'s directory.

    Write the output to the yielded path; when the block ends normally the file is renamed
    onto ``path`` with ``os.replace``. If the block raises (anything, KeyboardInterrupt
    included) the temporary file is removed and ``path`` is left as it was.
    """
    target = Path(path)
    check_not_input(target, protect)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=temporary_prefix(target), suffix=".tmp", dir=target.parent)
        os.close(fd)
    except OSError as exc:
        raise AttlogError(f"cannot write {target}: {exc.strerror or exc}") from exc
    tmp = Path(tmp_name)
    try:
        yield tmp
        if fsync:
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise AttlogError(f"cannot write {target}: {exc.strerror or exc}") from exc
        raise


def atomic_write(
    path: str | os.PathLike[str],
    write_fn: Callable[[IO[Any]], object],
    *,
    binary: bool = False,
    protect: Sequence[str | os.PathLike[str]] = (),
    encoding: str = "utf-8",
) -> Path:
    """Open a temporary file beside ``path``, call ``write_fn(file)``, rename it onto ``path``.

    ``binary`` opens the file in ``"wb"`` mode, else text ``"w"`` (UTF-8, ``newline=""``).
    Returns ``Path(path)``. On any exception the temporary file is removed and the exception
    propagates (OS errors as AttlogError).
    """
    target = Path(path)
    with atomic_output(target, protect=protect) as tmp:
        if binary:
            with open(tmp, "wb") as fh:
                write_fn(fh)
        else:
            with open(tmp, "w", encoding=encoding, newline="") as fh:
                write_fn(fh)
    return target
