"""`attlog run` over many logs: one process per file up to N, every file on its own (a failing
file does not stop the others), one outcome per file."""
from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Read-report reasons that do not mean lost input (values kept, only flagged).
_NOT_LOST = {"non-finite values", "banner/noise lines", "comment line"}


@dataclass(frozen=True)
class FileOutcome:
    """What happened to one input: ok with its outputs and summary, or the one-line error."""

    input: str
    ok: bool
    outputs: tuple[str, ...] = ()
    error: str = ""
    summary: dict[str, Any] | None = None

    @property
    def data_lost(self) -> bool:
        """Outputs were written but part of the input was skipped (damaged frames, bad rows)."""
        if not self.ok or self.summary is None:
            return False
        skipped = self.summary.get("read_skipped", {})
        return any(v for k, v in skipped.items() if k not in _NOT_LOST)


def output_path(log_path: str, out_dir: str | Path, suffix: str) -> Path:
    """OUT_DIR/<log name without its extensions>.attlog<suffix>."""
    name = Path(log_path).name
    stem = name.split(".")[0] or name
    return Path(out_dir) / f"{stem}.attlog{suffix}"


def colliding_outputs(paths: Sequence[str], out_dir: str | Path, suffix: str) -> list[str]:
    """Inputs whose output name another input already takes (e.g. a/f.bin and b/f.csv)."""
    seen: dict[Path, str] = {}
    clash = []
    for p in paths:
        o = output_path(p, out_dir, suffix)
        if o in seen:
            clash.append(f"{seen[o]} and {p} -> {o}")
        seen[o] = p
    return clash


def _one(log_path: str, out: str, plots_dir: str | None, kwargs: dict[str, Any]) -> FileOutcome:
    from .errors import AttlogError
    from .pipeline import run

    try:
        summary = run(log_path, out, plots_dir, **kwargs)
    except (AttlogError, OSError, ValueError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return FileOutcome(log_path, False, error=msg)
    return FileOutcome(log_path, True, tuple(summary.outputs), summary=summary.to_dict())


def run_batch(paths: Sequence[str], out_dir: str | Path, *, jobs: int = 1, suffix: str = ".csv",
              plots_dir: str | None = None, **run_kwargs: Any) -> Iterator[FileOutcome]:
    """Run the pipeline on every path (attlog.pipeline.run with run_kwargs), writing
    OUT_DIR/<name>.attlog<suffix> (and figures per file into plots_dir when given); outcomes
    are yielded as files finish. jobs > 1 uses that many worker processes."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    tasks = [(p, str(output_path(p, out_dir, suffix))) for p in paths]
    if jobs <= 1 or len(tasks) <= 1:
        for p, out in tasks:
            yield _one(p, out, plots_dir, run_kwargs)
        return
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks), os.cpu_count() or 1)) as pool:
        futures = [pool.submit(_one, p, out, plots_dir, run_kwargs) for p, out in tasks]
        for fut in as_completed(futures):
            yield fut.result()
