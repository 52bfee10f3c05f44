"""`attlog run` over many logs: one process per file up to N (or the workers of a Dask cluster),
every file on its own (a failing file does not stop the others), one outcome per file.

The same job, :func:`run_file`, runs everywhere: in this process (``jobs=1``), in a local
process pool (``jobs=N``) or on a dask.distributed cluster (``scheduler="tcp://host:8786"``,
the ``attlog[dask]`` extra; docs/batch.md). Outcomes and output bytes are the same whichever
executor ran them. Outputs never replace an input and never each other (plan_outputs,
check_outputs). Ctrl-C, SIGTERM or SIGHUP stops the local workers at once and removes the
temporary files they left; a worker whose parent is killed ends too (attlog.interrupt); a Dask
run cancels what has not started.
"""
from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

#: Read-report reasons that do not mean lost input (values kept, only flagged).
_NOT_LOST = {"non-finite values", "banner/noise lines", "comment line"}

#: The one line when Dask is asked for but not installed.
DASK_MISSING = "--scheduler needs Dask, which is not installed: pip install 'attlog[dask]'"
#: Seconds to wait for a Dask scheduler to answer.
DASK_CONNECT_TIMEOUT_S = 10


@dataclass(frozen=True)
class FileOutcome:
    """What happened to one input: ok with its outputs and summary, or the one-line error."""

    input: str
    ok: bool
    outputs: tuple[str, ...] = ()
    error: str = ""
    summary: dict[str, Any] | None = None
    note: str = ""  # why the output is not named after the input alone (plan_outputs)

    @property
    def data_lost(self) -> bool:
        """Outputs were written but part of the input was skipped (damaged frames, bad rows)."""
        if not self.ok or self.summary is None:
            return False
        skipped = self.summary.get("read_skipped", {})
        return any(v for k, v in skipped.items() if k not in _NOT_LOST)


def output_path(log_path: str, out_dir: str | Path, suffix: str) -> Path:
    """OUT_DIR/<log name without its known endings>.attlog<suffix> (pipeline.output_stem)."""
    from .pipeline import output_stem

    return Path(out_dir) / f"{output_stem(Path(log_path).name)}.attlog{suffix}"


@dataclass(frozen=True)
class Task:
    """One file of a batch: its input, its output, and why the output's name is not the input's."""

    input: str
    output: str
    note: str = ""


def plan_outputs(paths: Sequence[str], out_dir: str | Path, suffix: str) -> list[Task]:
    """Every input's output, unique whatever the file system's case rule: an input whose name
    another input already takes (a/f.bin and b/f.csv both make `f`) gets `f-2` (then `f-3`, ...),
    in the order given, never the name of another input; its task says so."""
    from .pipeline import output_stem

    stems = [output_stem(Path(p).name) for p in paths]
    taken = {s.casefold() for s in stems}
    first: dict[str, str] = {}
    tasks = []
    for p, stem in zip(paths, stems):
        name, note = stem, ""
        if stem.casefold() in first:
            k = 2
            while f"{stem}-{k}".casefold() in taken:
                k += 1
            name, note = f"{stem}-{k}", f"named {stem}-{k}, as {first[stem.casefold()]} takes {stem}"
            taken.add(name.casefold())
        first.setdefault(name.casefold(), p)
        tasks.append(Task(p, str(Path(out_dir) / f"{name}.attlog{suffix}"), note))
    return tasks


def repeated_inputs(paths: Sequence[str]) -> list[str]:
    """Inputs given more than once, under the same or another name (a.csv and ./a.csv)."""
    seen: dict[Any, str] = {}
    repeats = []
    for p in paths:
        try:
            st = os.stat(p)
            key: Any = (st.st_dev, st.st_ino)
        except (OSError, ValueError):
            key = os.path.abspath(p)
        if key in seen:
            repeats.append(f"{seen[key]} and {p}")
        seen.setdefault(key, p)
    return repeats


def batch_inputs(paths: Sequence[str], run_kwargs: dict[str, Any]) -> list[str]:
    """Every file a batch reads: the logs, and the truth, layout and profile files of run_kwargs."""
    options = run_kwargs.get("read_options") or {}
    extra = [run_kwargs.get("truth_path"), options.get("layout"), options.get("profile")]
    return [*paths, *(str(x) for x in extra if x is not None)]


def check_outputs(tasks: Sequence[Task], plots_dir: str | None, plot_format: str, inputs: Sequence[str]) -> None:
    """AttlogError naming the input if a table or a figure of the tasks would overwrite one of inputs."""
    from .atomic import check_not_inputs
    from .pipeline import output_stem, plot_paths

    outputs: list[str | Path] = [t.output for t in tasks]
    if plots_dir is not None:
        outputs += [f for t in tasks for f in plot_paths(plots_dir, output_stem(t.output), plot_format)]
    check_not_inputs(outputs, inputs)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def run_file(log_path: str, out: str, plots_dir: str | None, kwargs: dict[str, Any],
             name: str | None = None) -> FileOutcome:
    """The per-file job of a batch: attlog.pipeline.run(log_path, out, plots_dir, **kwargs),
    its errors (bad input, OS errors) as a failed outcome. Any other exception is a bug and
    propagates: the executor reports it as that file's internal error. name: how the input is
    called in the outcome, the summary and the output's metadata (default log_path)."""
    from .errors import AttlogError
    from .pipeline import run

    label = log_path if name is None else name
    try:
        summary = run(log_path, out, plots_dir, name=name, **kwargs)
    except (AttlogError, OSError) as exc:
        return FileOutcome(label, False, error=_first_line(exc))
    return FileOutcome(label, True, tuple(summary.outputs), summary=summary.to_dict())


def run_batch(paths: Sequence[str], out_dir: str | Path, *, jobs: int = 1, suffix: str = ".csv",
              plots_dir: str | None = None, scheduler: str | None = None, protect: Sequence[str] = (),
              **run_kwargs: Any) -> Iterator[FileOutcome]:
    """Run the pipeline on every path (attlog.pipeline.run with run_kwargs), writing
    OUT_DIR/<name>.attlog<suffix> (names made unique: plan_outputs) and figures per file into
    plots_dir when given; outcomes are yielded as files finish. No table or figure may replace
    an input (the paths, the truth, layout and profile files, protect): AttlogError before any
    work. jobs > 1 uses that many worker processes; scheduler (the address of a
    dask.distributed scheduler, e.g. "tcp://host:8786") sends every file to that cluster
    instead (its workers need attlog installed and the same paths)."""
    plan = plan_outputs(paths, out_dir, suffix)
    check_outputs(plan, plots_dir, run_kwargs.get("plot_format", "png"), [*batch_inputs(paths, run_kwargs), *protect])
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    notes = {t.input: t.note for t in plan}
    with contextlib.closing(_outcomes([(t.input, t.output) for t in plan], jobs, plots_dir, scheduler,
                                      run_kwargs)) as outcomes:
        for o in outcomes:
            yield replace(o, note=notes.get(o.input, ""))


def _outcomes(tasks: list[tuple[str, str]], jobs: int, plots_dir: str | None, scheduler: str | None,
              run_kwargs: dict[str, Any]) -> Iterator[FileOutcome]:
    """The outcome of every (input, output) task, on the executor that run_batch chose."""
    if scheduler is not None:
        yield from _run_dask(tasks, scheduler, plots_dir, run_kwargs)
        return
    if jobs <= 1 or len(tasks) <= 1:
        for p, out in tasks:
            try:
                outcome = run_file(p, out, plots_dir, run_kwargs)
            except Exception as exc:  # noqa: BLE001 - as in a worker: one broken file never stops the batch
                if os.environ.get("ATTLOG_DEBUG"):
                    raise
                outcome = _failed(p, exc, "internal error")
            yield outcome
        return
    yield from _run_pool(tasks, min(jobs, len(tasks), os.cpu_count() or 1), plots_dir, run_kwargs)


def _failed(log_path: str, exc: BaseException, what: str = "worker failed") -> FileOutcome:
    """A job that raised instead of returning an outcome (a worker died or could not import
    attlog, an internal error): a failed file like any other."""
    return FileOutcome(log_path, False, error=f"{what}: {type(exc).__name__}: {_first_line(exc)}")


def _remove_partial_outputs(tasks: Sequence[tuple[str, str]], plots_dir: str | None, plot_format: str) -> None:
    """Remove the temporary files of the tasks' outputs and figures left by killed workers."""
    from .atomic import remove_temporaries
    from .pipeline import output_stem, plot_paths

    for _, out in tasks:
        remove_temporaries(out)
        if plots_dir is not None:
            for p in plot_paths(plots_dir, output_stem(out), plot_format):
                remove_temporaries(p)


def _run_pool(tasks: list[tuple[str, str]], workers: int, plots_dir: str | None,
              run_kwargs: dict[str, Any]) -> Iterator[FileOutcome]:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from .interrupt import start_worker

    # the workers die with this process (and, on Linux, with the thread that starts them: this one)
    pool = ProcessPoolExecutor(max_workers=workers, initializer=start_worker, initargs=(os.getpid(),))
    try:
        futures = {pool.submit(run_file, p, out, plots_dir, run_kwargs): p for p, out in tasks}
        for fut in as_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:  # noqa: BLE001 - one broken file never stops the batch
                yield _failed(futures[fut], exc)
    except BaseException:  # Ctrl-C, SIGTERM, or the caller stopped iterating: stop every worker now
        _kill_workers(pool)
        pool.shutdown(wait=True, cancel_futures=True)
        _remove_partial_outputs(tasks, plots_dir, run_kwargs.get("plot_format", "png"))
        raise
    pool.shutdown(wait=True)


def _kill_workers(pool: Any) -> None:
    """Kill a ProcessPoolExecutor's workers (Python ≥ 3.14 has kill_workers for this)."""
    if hasattr(pool, "kill_workers"):
        pool.kill_workers()
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        try:
            proc.kill()
        except (OSError, AttributeError):
            pass
    for proc in procs:
        proc.join(timeout=5)


def check_scheduler_address(address: str) -> str:
    """The normalised address of a Dask scheduler ("host:8786" → "tcp://host:8786"); ConfigError
    for one that cannot be an address (no port, unknown scheme). Needs Dask (ImportError)."""
    from distributed.comm.addressing import get_address_host_port, normalize_address

    from .errors import ConfigError

    try:
        normal = normalize_address(address.strip())
        get_address_host_port(normal)
    except ValueError as exc:
        raise ConfigError(f"{address!r} is not a Dask scheduler address like tcp://host:8786: {_first_line(exc)}") from None
    return normal


def _absolute(path: str | None) -> str | None:
    return None if path is None else os.path.abspath(path)


def _run_dask(tasks: list[tuple[str, str]], scheduler: str, plots_dir: str | None,
              run_kwargs: dict[str, Any]) -> Iterator[FileOutcome]:
    """Every task on the cluster at `scheduler`. Paths go out absolute (a worker's working
    directory is not ours) and come back as given, so lines and bytes match a local batch."""
    from .errors import AttlogError

    try:
        from distributed import Client, as_completed
    except ImportError:
        raise AttlogError(DASK_MISSING) from None
    scheduler = check_scheduler_address(scheduler)  # before any Client exists (a failed one hangs on exit)
    kwargs = dict(run_kwargs)
    if kwargs.get("truth_path") is not None:
        kwargs["truth_path"] = _absolute(kwargs["truth_path"])
    if kwargs.get("read_options"):
        kwargs["read_options"] = {k: (_absolute(v) if k in ("layout", "profile") else v)
                                  for k, v in kwargs["read_options"].items()}
    try:
        client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise AttlogError(f"cannot reach the Dask scheduler {scheduler}: {_first_line(exc)}") from None
    try:
        futures = {}
        for p, out in tasks:
            fut = client.submit(run_file, _absolute(p), _absolute(out), _absolute(plots_dir), kwargs, p, pure=False)
            futures[fut] = (p, out)
        for fut in as_completed(list(futures), loop=client.loop):
            p, out = futures[fut]
            try:
                outcome = fut.result()
            except Exception as exc:  # noqa: BLE001 - a worker without attlog, a killed worker...
                yield _failed(p, exc)
                continue
            yield _as_given(outcome, p, out, plots_dir)
    except BaseException:
        client.cancel(list(futures), force=True)
        raise
    finally:
        client.close()


def _as_given(outcome: FileOutcome, log_path: str, out: str, plots_dir: str | None) -> FileOutcome:
    """A worker's outcome with its absolute paths written the way a local run writes them."""
    error = outcome.error
    for absolute, given in ((_absolute(log_path), log_path), (_absolute(out), out)):
        if absolute != given:
            error = error.replace(absolute, given)
    mapping = {_absolute(out): out}
    if plots_dir is not None:
        for o in outcome.outputs:
            if Path(o).parent == Path(_absolute(plots_dir)):
                mapping[o] = str(Path(plots_dir) / Path(o).name)
    outputs = tuple(mapping.get(o, o) for o in outcome.outputs)
    summary = None if outcome.summary is None else outcome.summary | {"outputs": list(outputs)}
    return replace(outcome, outputs=outputs, summary=summary, error=error)
