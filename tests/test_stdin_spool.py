"""Standard input spooled to a file (a serial dump read twice, an MCAP file): the spool is named
for its host and process like attlog's temporary outputs, removed when the read ends, and what a
killed reader (SIGKILL) left behind is swept by the next spool."""
from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from attlog.atomic import _host, discard_spool, spool_stdin, stdin_spool_name


def spools(d: Path) -> list[Path]:
    return sorted(d.glob(".attlog-stdin.*.tmp"))


def test_spool_is_named_for_this_process_and_discarded(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr("tempfile.tempdir", None)
    assert stdin_spool_name() == tmp_path / "attlog-stdin"
    tmp = spool_stdin(io.BytesIO(b"abc" * 1000))
    assert tmp.parent == tmp_path and tmp.name.startswith(f".attlog-stdin.{_host()}-{os.getpid()}.")
    assert tmp.read_bytes() == b"abc" * 1000
    discard_spool(tmp)
    assert spools(tmp_path) == []


@pytest.mark.skipif(os.name != "posix", reason="SIGKILL")
def test_spool_of_a_killed_reader_is_swept_by_the_next_run(tmp_path: Path, sim_file) -> None:
    dump = sim_file("f.bin", into=tmp_path, duration=60.0, seed=0)
    data = dump.read_bytes()
    spool_dir = tmp_path / "tmp"
    spool_dir.mkdir()
    env = {**os.environ, "TMPDIR": str(spool_dir)}
    cmd = [sys.executable, "-m", "attlog", "run", "-", "-o", str(tmp_path / "out.csv"), "--no-plots"]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    try:
        proc.stdin.write(data[: len(data) // 2])  # half the dump; the pipe stays open: still spooling
        proc.stdin.flush()
        for _ in range(6000):  # until the spool exists (or the process died)
            if spools(spool_dir) or proc.poll() is not None:
                break
            time.sleep(0.01)
        assert proc.poll() is None, proc.stderr.read()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdin.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    (stale,) = spools(spool_dir)
    assert stale.name.startswith(f".attlog-stdin.{_host()}-{proc.pid}.")
    assert not (tmp_path / "out.csv").exists()

    run = subprocess.run(cmd, input=data, capture_output=True, env=env, timeout=600)
    assert run.returncode == 0, run.stderr.decode()
    assert spools(spool_dir) == []  # the killed run's spool swept, this run's own removed
    assert list(spool_dir.iterdir()) == []
    assert (tmp_path / "out.csv").stat().st_size > 0
