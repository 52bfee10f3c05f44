"""Ctrl-C (SIGINT) and SIGTERM during `attlog run`, in a real process: exit 130 / 143, one line on
stderr, no file under the output name, no temporary file left, no worker left running."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from attlog.simulation.files import write_simulation

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

#: Longest wait for a run to reach the point where the signal is sent.
WAIT_S = 120.0


@pytest.fixture(scope="module")
def long_logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("signals")
    # a takes about 1.5 s to run, b twice that: when a's table is being written, b is still filtering
    write_simulation(d / "a.csv", duration=600.0, seed=1)
    write_simulation(d / "b.csv", duration=1200.0, seed=2)
    return d


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(x) for x in fh.read().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False


def _start(args, **kw):
    return subprocess.Popen([sys.executable, "-m", "attlog", "run", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _wait_for_writing(proc, out_dir):
    """Poll until a temporary output file exists in out_dir: the signal then lands mid-write."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the run ended before it was interrupted: " + proc.stderr.read()
        if out_dir.is_dir() and any(p.name.endswith(".tmp") for p in out_dir.iterdir()):
            return
        time.sleep(0.005)
    proc.kill()
    pytest.fail("no output was being written")


def _interrupt(args, sig, out_dir):
    proc = _start(args)
    _wait_for_writing(proc, out_dir)
    kids = _children(proc.pid)
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    deadline = time.monotonic() + 10
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [k for k in kids if _alive(k)], "worker processes left running"
    files = sorted(p.name for p in out_dir.rglob("*"))
    return proc.returncode, out, err, files


@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")])
def test_single_run_stops_mid_write_without_partial_output(long_logs, tmp_path, sig, code, word):
    out = tmp_path / "out"
    rc, _, err, files = _interrupt([long_logs / "a.csv", "-o", out / "a.attlog.csv", "--plots", out], sig, out)
    assert rc == code
    assert err.strip() == f"attlog: {word}"
    assert files == []  # neither the table nor a figure nor a temporary file


def test_batch_with_two_workers_stops_without_partial_output(long_logs, tmp_path):
    out = tmp_path / "out"
    rc, stdout, err, files = _interrupt([long_logs / "a.csv", long_logs / "b.csv", "-o", f"{out}/", "-j", "2",
                                         "--plots", out], signal.SIGINT, out)
    assert rc == 130
    assert err.strip() == "attlog: interrupted"
    assert stdout == ""
    assert files == []  # the worker killed mid-write left its temporary file: removed by the parent


def test_ctrl_c_to_the_process_group(long_logs, tmp_path):
    """A terminal's Ctrl-C reaches the workers too: they leave it to the parent."""
    out = tmp_path / "out"
    proc = _start([long_logs / "a.csv", long_logs / "b.csv", "-o", f"{out}/", "-j", "2"], start_new_session=True)
    _wait_for_writing(proc, out)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err.strip() == "attlog: interrupted"
    assert list(out.iterdir()) == []
