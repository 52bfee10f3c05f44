"""Ctrl-C and SIGTERM: stop at once, leave no partial output, exit 130 or 143.

Python turns SIGINT (Ctrl-C) into KeyboardInterrupt. :func:`handle_termination` makes SIGTERM
(``kill PID``, a scheduler or container stopping the job) do the same, as :class:`Terminated`, a
KeyboardInterrupt subclass, so that one path serves both: every output is written through
:mod:`attlog.io.atomic` (temporary file + rename), whose cleanup runs on any exception, so an
interrupted run leaves the previous file (or none) and no temporary file. Batch workers ignore
both signals (:func:`ignore_in_worker`): the parent stops them and removes what they left
(:mod:`attlog.batch`).

Exit codes follow the shell's 128 + signal number: 130 after SIGINT, 143 after SIGTERM
(:func:`exit_code`).
"""
from __future__ import annotations

import signal
from typing import Any

__all__ = ["Terminated", "exit_code", "handle_termination", "ignore_in_worker"]


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt (cleanup code that handles one handles both)."""

    signum = signal.SIGTERM


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated()


def handle_termination() -> None:
    """From now on SIGTERM raises :class:`Terminated` in the main thread (the command line calls
    this once; a SIGTERM already set to be ignored stays ignored)."""
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_IGN:
        signal.signal(signal.SIGTERM, _raise_terminated)


def ignore_in_worker() -> None:
    """Initializer of a batch worker process: Ctrl-C (sent by the terminal to the whole process
    group) is left to the parent, and SIGTERM from the parent ends the worker at once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def exit_code(exc: BaseException) -> int:
    """130 for Ctrl-C (KeyboardInterrupt), 143 for SIGTERM (:class:`Terminated`)."""
    return 128 + int(exc.signum) if isinstance(exc, Terminated) else 130


def message(exc: BaseException) -> str:
    """The one line printed when a run stops on a signal."""
    return "attlog: terminated" if isinstance(exc, Terminated) else "attlog: interrupted"
