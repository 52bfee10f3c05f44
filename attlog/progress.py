"""Progress of `attlog run` on stderr: a rich progress bar when stderr is a terminal (and not
--quiet), nothing at all otherwise, so that a pipe or a log file receives only diagnostics.

rich is imported only when a bar is shown (`attlog --help` stays fast). While the bar is live,
lines meant for the terminal go through its console so that they scroll above the bar; lines
for a redirected stdout are written there unchanged.

    with progress_bar(enabled, total=len(files), what="files") as bar:
        for outcome in run_batch(...):
            bar.advance()
            bar.out("a line of results")      # stdout
            bar.err("attlog: error: ...")     # stderr
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TextIO


def is_terminal(stream: TextIO | None = None) -> bool:
    """True when ``stream`` (default stderr) is an interactive terminal that can draw a bar."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty()) and os.environ.get("TERM") != "dumb"
    except (AttributeError, ValueError, OSError):
        return False


class Reporter:
    """Where `attlog run` prints: results to stdout, diagnostics to stderr; no bar."""

    def stage(self, name: str, done: int | None = None, total: int | None = None) -> None:
        """A single run entered a stage (attlog.pipeline.STAGES), or, with done and total, has
        done that many of the stage's samples."""

    def advance(self, label: str = "") -> None:
        """One more item (a batch's file) is done."""

    def out(self, line: str) -> None:
        print(line, file=sys.stdout, flush=True)

    def err(self, line: str) -> None:
        print(line, file=sys.stderr, flush=True)


class _RichReporter(Reporter):
    def __init__(self, progress: Any, task: Any, what: str, total: int, name: str) -> None:
        self._p, self._task, self._what, self._total, self._name = progress, task, what, total, name
        self._done = 0
        self._since = time.monotonic()

    def stage(self, name: str, done: int | None = None, total: int | None = None) -> None:
        if done is None or not total:
            self._done += 1
            self._since = time.monotonic()
            self._p.update(self._task, completed=self._done - 1, description=f"{self._name}: {name}")
            return
        # inside the stage: its share done, the rate and the time left at that rate
        share = min(done / total, 1.0)
        spent = time.monotonic() - self._since
        rate = done / spent if spent > 0 else 0.0
        left = f", {(total - done) / rate:.0f} s left" if rate > 0 and done < total else ""
        self._p.update(self._task, completed=self._done - 1 + share,
                       description=f"{self._name}: {name} {100 * share:.0f} % of {total:,} samples "
                                   f"({rate / 1e3:.0f} k/s{left})")

    def advance(self, label: str = "") -> None:
        self._done += 1
        self._p.update(self._task, completed=self._done,
                       description=f"{self._done} of {self._total} {self._what}" + (f" ({label})" if label else ""))

    def out(self, line: str) -> None:
        if is_terminal(sys.stdout):  # the same screen: print above the bar
            self._p.console.print(line, markup=False, highlight=False, soft_wrap=True)
        else:
            super().out(line)

    def err(self, line: str) -> None:
        self._p.console.print(line, markup=False, highlight=False, soft_wrap=True)


@contextmanager
def progress_bar(enabled: bool, *, total: int, what: str = "", name: str = "") -> Iterator[Reporter]:
    """A Reporter: with ``enabled`` (see :func:`is_terminal`) a transient rich bar on stderr over
    ``total`` steps — a batch's files (``what="files"``) or a single run's stages (``name``: the
    input shown beside the stage) — otherwise plain printing. The bar is gone when the block ends."""
    if not enabled:
        yield Reporter()
        return
    from rich.console import Console  # rich only for a bar on a terminal (start-up of every run)
    from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    console = Console(file=sys.stderr)
    p = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                 console=console, transient=True, redirect_stdout=False, redirect_stderr=False)
    p.start()
    try:
        first = f"0 of {total} {what}" if what else f"{name}: starting"
        task = p.add_task(first, total=total)
        yield _RichReporter(p, task, what, total, name)
    finally:
        try:
            p.stop()
        except OSError:  # the terminal hung up (SIGHUP): the run's own outcome goes on
            pass
