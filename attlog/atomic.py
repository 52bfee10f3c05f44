"""Atomic file output: write to a temporary file beside the target, rename into place on success.

A reader of the target path sees either the old file or the complete new one, never a
partial write: the data goes to a hidden temporary file in the target's own directory (so
that the final ``os.replace`` is a same-filesystem rename) and the temporary file is removed
on *any* exception, KeyboardInterrupt included. Parent directories are created.

Temporary files are named ``.NAME.HOST-PID.RANDOM.tmp``: the machine and process writing them.
What a killed process (SIGKILL, a crash, a power cut) left behind is removed by the next write
of the same NAME in that directory, once no process of that PID runs on this machine
(:func:`remove_temporaries`); a live writer's temporary file is never touched.

Standard input copied to a file (:func:`spool_stdin`, for readers that need a file or read it
twice) is a temporary file of the same kind, ``.attlog-stdin.HOST-PID.RANDOM.tmp`` in the
system's temporary directory: a killed reader's spool is removed by the next spool.

``protect`` lists input paths that must not be overwritten (``attlog run in.csv -o in.csv``):
writing onto one of them raises :class:`~attlog.errors.AttlogError` before anything is touched.
OS failures (permission denied, disk full, ...) are re-raised as ``AttlogError`` naming the path.

Part of the bottom layer (with types, errors, conventions, geometry and timebase): every
package that writes a file (io, calibration, report, simulation) writes it through here, so it
imports only the standard library and attlog.errors (tests/test_layers.py).
"""
from __future__ import annotations

import contextlib
import os
import re
import socket
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from .errors import AttlogError

__all__ = ["atomic_output", "atomic_write", "check_not_input", "check_not_inputs", "new_temporary",
           "discard_spool", "pid_running", "release_temporary", "remove_own_temporaries", "remove_temporaries",
           "spool_stdin", "stdin_spool_name", "temporary_prefix"]

#: The temporary files this process is writing (path → PID of the process that created it).
_LIVE: dict[str, int] = {}


def _resolved(p: Path) -> Path:
    try:
        return p.resolve()
    except (OSError, RuntimeError):  # a symlink loop
        return p.absolute()


def _file_id(p: Path) -> tuple[int, int] | None:
    try:
        st = p.stat()
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def check_not_inputs(paths: Iterable[str | os.PathLike[str]], protect: Sequence[str | os.PathLike[str]] = ()) -> None:
    """Raise AttlogError naming the input if one of ``paths`` is (the same file as) one of ``protect``."""
    by_name: dict[Path, str | os.PathLike[str]] = {}
    by_id: dict[tuple[int, int], str | os.PathLike[str]] = {}
    for p in protect:
        if str(p) == "-":
            continue
        by_name.setdefault(_resolved(Path(p)), p)
        fid = _file_id(Path(p))
        if fid is not None:
            by_id.setdefault(fid, p)  # also catches hard links and symlinks
    if not by_name:
        return
    for path in paths:
        target = Path(path)
        hit = by_name.get(_resolved(target))
        if hit is None and by_id:
            fid = _file_id(target)
            hit = by_id.get(fid) if fid is not None else None
        if hit is not None:
            raise AttlogError(f"refusing to overwrite the input {hit} (choose another output path)")


def check_not_input(path: str | os.PathLike[str], protect: Sequence[str | os.PathLike[str]] = ()) -> None:
    """Raise AttlogError if ``path`` is (the same file as) one of the ``protect`` paths."""
    check_not_inputs([path], protect)


def temporary_prefix(path: str | os.PathLike[str]) -> str:
    """Name prefix of the temporary files written beside ``path`` (``.NAME.``; suffix ``.tmp``)."""
    return f".{Path(path).name}."


def _host() -> str:
    """This machine's name as temporary file names carry it (letters, digits, '-'; at most 16)."""
    name = re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname().split(".")[0])[:16]
    return name or "host"


def _owner(name: str, prefix: str) -> tuple[str, int] | None:
    """(host, PID) of the writer of the temporary file ``name`` (PREFIX + HOST-PID.RANDOM.tmp), else None."""
    if not (name.startswith(prefix) and name.endswith(".tmp")):
        return None
    owner, dot, rand = name[len(prefix):-len(".tmp")].partition(".")
    host, dash, pid = owner.rpartition("-")
    if not (dot and dash and host and rand) or "." in rand or not (pid.isascii() and pid.isdigit()):
        return None
    return host, int(pid)


def pid_running(pid: int) -> bool:
    """True unless no process ``pid`` runs here (a zombie counts as gone; unsure means running)."""
    if pid <= 0:
        return False
    if os.name == "nt":  # os.kill would terminate the process there
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: another user's process
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rpartition(b")")[2].split()[:1] != [b"Z"]
    except OSError:  # no /proc (macOS): alive as far as we can tell
        return True


def remove_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files of earlier writes of ``path`` whose writer no longer runs on
    this machine (killed before its own cleanup could run). A running writer's file, another
    machine's, and ``path`` itself are never touched. Returns the files removed."""
    target = Path(path)
    prefix, host = temporary_prefix(target), _host()
    try:
        names = os.listdir(target.parent)
    except OSError:
        return []
    removed = []
    for name in names:
        owner = _owner(name, prefix)
        if owner is None or owner[0] != host or owner[1] == os.getpid() or pid_running(owner[1]):
            continue
        p = target.parent / name
        with contextlib.suppress(OSError):
            p.unlink()
            removed.append(p)
    return removed


def new_temporary(path: str | os.PathLike[str]) -> Path:
    """A new empty temporary file beside ``path``, named for this process, after removing the
    stale ones of ``path`` (:func:`remove_temporaries`); hand it to :func:`release_temporary` when done."""
    target = Path(path)
    remove_temporaries(target)
    fd, name = tempfile.mkstemp(prefix=f"{temporary_prefix(target)}{_host()}-{os.getpid()}.", suffix=".tmp",
                                dir=target.parent)
    os.close(fd)
    _LIVE[name] = os.getpid()
    return Path(name)


def release_temporary(tmp: str | os.PathLike[str]) -> None:
    """Forget a temporary file of :func:`new_temporary` (renamed into place or removed)."""
    _LIVE.pop(str(tmp), None)


def remove_own_temporaries() -> list[Path]:
    """Remove the temporary files this process is writing (on the way out of a killed worker)."""
    removed = []
    for name, pid in list(_LIVE.items()):
        if pid == os.getpid():
            with contextlib.suppress(OSError):
                os.unlink(name)
                removed.append(Path(name))
            _LIVE.pop(name, None)
    return removed


def stdin_spool_name() -> Path:
    """The name standard input's spools are temporary files of (``TMPDIR/attlog-stdin``): they are
    ``.attlog-stdin.HOST-PID.RANDOM.tmp`` beside it, swept as temporary outputs are."""
    return Path(tempfile.gettempdir()) / "attlog-stdin"


def spool_stdin(stream: IO[bytes]) -> Path:
    """Copy ``stream`` (standard input) to a new temporary file named for this process, after
    removing the spools of killed processes; hand the path to :func:`discard_spool` when done (a
    signal's cleanup, :func:`remove_own_temporaries`, removes it too). OS errors: AttlogError."""
    import shutil

    try:
        tmp = new_temporary(stdin_spool_name())
    except OSError as exc:
        raise AttlogError(f"cannot spool standard input in {tempfile.gettempdir()}: {exc.strerror or exc}") from exc
    try:
        with open(tmp, "wb") as out:
            shutil.copyfileobj(stream, out, 1 << 20)
    except BaseException as exc:
        discard_spool(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, BrokenPipeError):
            raise AttlogError(f"cannot spool standard input to {tmp}: {exc.strerror or exc}") from exc
        raise
    return tmp


def discard_spool(tmp: str | os.PathLike[str]) -> None:
    """Remove a spool of :func:`spool_stdin` (gone already is fine)."""
    with contextlib.suppress(OSError):
        os.unlink(tmp)
    release_temporary(tmp)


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
        tmp = new_temporary(target)
    except OSError as exc:
        raise AttlogError(f"cannot write {target}: {exc.strerror or exc}") from exc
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
    finally:
        release_temporary(tmp)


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
