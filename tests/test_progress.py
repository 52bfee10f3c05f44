"""Progress bars of `attlog run`: on a terminal's stderr only, never with --quiet, and when stderr is
a pipe or file it receives nothing but diagnostics (no bar, no escape codes, rich not imported)."""
from __future__ import annotations

import os
import select
import subprocess
import sys

import pytest


@pytest.fixture(scope="module")
def logs(tmp_path_factory, sim_file):
    d = tmp_path_factory.mktemp("progress")
    sim_file("a.csv", into=d, duration=60.0, seed=1)
    sim_file("b.csv", into=d, duration=60.0, seed=2)
    return d


def _run(*args, **kw):
    return subprocess.run([sys.executable, "-m", "attlog", "run", *map(str, args)], capture_output=True, text=True,
                          **kw)


def test_no_progress_when_stderr_is_not_a_terminal(logs, tmp_path):
    one = _run(logs / "a.csv", "-o", tmp_path / "a.csv", "--no-plots")
    assert one.returncode == 0 and one.stderr == ""  # the summary goes to stdout, nothing else is said
    assert one.stdout.startswith(f"{logs / 'a.csv'}: 6001 IMU samples")
    piped = _run(logs / "a.csv", "-o", "-", "--no-plots")
    assert piped.returncode == 0
    assert piped.stderr.splitlines()[0] == one.stdout.splitlines()[0]  # the summary, on stderr, and only it
    assert len(piped.stderr.splitlines()) == len(one.stdout.splitlines())
    batch = _run(logs / "a.csv", logs / "b.csv", "-o", f"{tmp_path / 'out'}/", "-j", "2")
    assert batch.returncode == 0
    assert batch.stderr == "attlog: 2 of 2 files ok, 0 failed\n"
    for text in (one.stderr, piped.stderr, batch.stderr, batch.stdout):
        assert "\x1b" not in text and "\r" not in text


def test_rich_and_dask_are_not_imported_without_need(logs, tmp_path):
    code = ("import sys\nfrom typer.testing import CliRunner\nfrom attlog.cli import app\n"
            f"r = CliRunner().invoke(app, ['run', {str(logs / 'a.csv')!r}, '-o', {str(tmp_path / 'a.csv')!r}, '--no-plots'])\n"
            "assert r.exit_code == 0, r.output\n"
            f"r = CliRunner().invoke(app, ['run', {str(logs / 'a.csv')!r}, {str(logs / 'b.csv')!r}, '-o', {str(tmp_path)!r} + '/'])\n"
            "assert r.exit_code == 0, r.output\n"
            "print([m for m in ('rich.progress', 'distributed', 'dask') if m in sys.modules])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _run_on_pty(args, env_extra=None):
    """Run with stderr on a pseudo-terminal, stdout a pipe: (exit code, what the terminal got, stdout)."""
    pty = pytest.importorskip("pty")
    master, slave = pty.openpty()
    env = dict(os.environ, TERM="xterm", COLUMNS="100", **(env_extra or {}))
    proc = subprocess.Popen([sys.executable, "-m", "attlog", "run", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=slave, env=env)
    os.close(slave)
    screen = b""
    while True:
        ready, _, _ = select.select([master], [], [], 0.1)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            screen += chunk
        elif proc.poll() is not None:
            break
    stdout = proc.stdout.read().decode()
    proc.wait(timeout=60)
    os.close(master)
    return proc.returncode, screen.decode("utf-8", "replace"), stdout


@pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals")
def test_progress_on_a_terminal_and_results_unchanged(logs, tmp_path):
    code, screen, stdout = _run_on_pty([logs / "a.csv", logs / "b.csv", "-o", f"{tmp_path / 'out'}/", "-j", "2"])
    assert code == 0
    assert "of 2 files" in screen and "attlog: 2 of 2 files ok, 0 failed" in screen
    assert sorted(stdout.splitlines()) == sorted(f"{logs / n}.csv: ok, 6001 samples, 60.0 s -> {tmp_path / 'out' / n}.attlog.csv"
                                                 for n in "ab")
    code, screen, stdout = _run_on_pty([logs / "a.csv", "-o", tmp_path / "a.csv", "--no-plots"])
    assert code == 0
    assert any(f"a.csv: {stage}" in screen for stage in ("starting", "reading", "filtering", "writing"))
    assert stdout.startswith(f"{logs / 'a.csv'}: 6001 IMU samples")


@pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals")
def test_quiet_draws_no_bar(logs, tmp_path):
    code, screen, stdout = _run_on_pty([logs / "a.csv", "-o", tmp_path / "a.csv", "--no-plots", "-q"])
    assert code == 0 and screen == "" and stdout == ""


def test_progress_inside_the_filtering_stage(logs, tmp_path):
    """pipeline.run's progress callback: each stage by name as it starts, then, chunk by chunk
    while the log streams through the filter, (stage, samples done, samples in all): done grows
    with every chunk and ends at the log's sample count."""
    from attlog.pipeline import STAGES, run

    calls = []
    run(str(logs / "a.csv"), str(tmp_path / "p.csv"), None, progress=lambda *a: calls.append(a), chunk_samples=1000)
    names = [c[0] for c in calls if len(c) == 1]
    assert names[:2] == ["reading", "filtering"] and set(names) <= set(STAGES)
    inside = [c for c in calls if len(c) == 3]
    assert [c[0] for c in inside] == ["filtering"] * len(inside) and len(inside) >= 6
    done = [c[1] for c in inside]
    assert done == sorted(done) and done[-1] == inside[-1][2] == 6001
    assert calls.index(inside[-1]) < calls.index(("writing",))
