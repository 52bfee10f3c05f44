"""Ctrl-C, SIGTERM and SIGHUP: stop at once, leave no partial output, exit 130, 143 or 129.

Python turns SIGINT (Ctrl-C) into KeyboardInterrupt. :func:`handle_termination` makes SIGTERM
(``kill PID``, a scheduler or container stopping the job) and SIGHUP (the terminal or SSH session
closed) do the same, as :class:`Terminated`, a KeyboardInterrupt subclass, so that one path serves
all three: every output is written through :mod:`attlog.atomic` (temporary file + rename),
whose cleanup runs on any exception, so an interrupted run leaves the previous file (or none) and
no temporary file.

Batch workers (:func:`start_worker`) leave SIGINT and SIGHUP to the parent, which stops them and
removes what they left (:mod:`attlog.batch`). A worker dies with its parent: when the parent is
gone (killed with SIGKILL, which it cannot catch), the worker removes its temporary files and
exits — told by the kernel on Linux (``prctl(PR_SET_PDEATHSIG)``), and everywhere by a thread
that watches the parent.

Exit codes follow the shell's 128 + signal number: 130 after SIGINT, 143 after SIGTERM, 129 after
SIGHUP (:func:`exit_code`).
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Any

__all__ = ["Terminated", "exit_code", "handle_termination", "message", "start_worker"]

#: The signals handled like SIGTERM (SIGHUP does not exist on Windows).
TERMINATING = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))
#: Seconds between two looks of a batch worker at its parent.
WATCH_INTERVAL_S = 0.2


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised like Ctrl-C's KeyboardInterrupt (cleanup code that handles one handles all)."""

    signum = signal.SIGTERM

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        super().__init__()
        self.signum = signal.Signals(signum)


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated(signum)


def handle_termination() -> None:
    """From now on SIGTERM and SIGHUP raise :class:`Terminated` in the main thread (the command
    line calls this once; a signal already set to be ignored, as by nohup, stays ignored)."""
    for sig in TERMINATING:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _raise_terminated)


def _exit_worker(signum: int = signal.SIGTERM, frame: Any = None) -> None:
    """Remove the temporary files this worker is writing and end it at once."""
    from .atomic import remove_own_temporaries  # not at the top: `attlog --help` imports this module (socket, tempfile)

    remove_own_temporaries()
    os._exit(128 + int(signum))


def _die_with_parent() -> None:
    """Linux: have the kernel send SIGTERM to this process when its parent ends."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(ctypes.c_int(pr_set_pdeathsig), ctypes.c_ulong(int(signal.SIGTERM)),
                   ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0))
    except (OSError, AttributeError):  # no libc to call: the watching thread alone
        pass


def _parent_gone(parent_pid: int, ppid: int) -> bool:
    """True once this process has a new parent or the batch process ``parent_pid`` no longer runs."""
    from .atomic import pid_running  # as in _exit_worker

    return os.getppid() != ppid or not pid_running(parent_pid)


def _watch_parent(parent_pid: int, ppid: int) -> None:
    """Thread body: wait until the parent is gone, then end this worker (_exit_worker)."""
    while not _parent_gone(parent_pid, ppid):
        time.sleep(WATCH_INTERVAL_S)
    _exit_worker()


def start_worker(parent_pid: int) -> None:
    """Initializer of a batch worker process started by ``parent_pid``: Ctrl-C and SIGHUP (sent
    by the terminal to the whole process group) are left to the parent; SIGTERM, or the parent's
    end, removes the worker's temporary files and ends it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_worker)
    _die_with_parent()
    ppid = os.getppid()
    if _parent_gone(parent_pid, ppid):  # ended before the kernel was told to signal
        _exit_worker()
    threading.Thread(target=_watch_parent, args=(parent_pid, ppid), name="attlog-parent-watch", daemon=True).start()


def exit_code(exc: BaseException) -> int:
    """130 for Ctrl-C (KeyboardInterrupt), 128 + the signal's number for :class:`Terminated` (143, 129)."""
    return 128 + int(exc.signum) if isinstance(exc, Terminated) else 130


def message(exc: BaseException) -> str:
    """The one line printed when a run stops on a signal."""
    if not isinstance(exc, Terminated):
        return "attlog: interrupted"
    return "attlog: terminated" if exc.signum == signal.SIGTERM else f"attlog: terminated ({exc.signum.name})"
