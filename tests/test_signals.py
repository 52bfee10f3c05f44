"""Ctrl-C (SIGINT), SIGTERM and SIGHUP during `attlog run`, in a real process: exit 130 / 143 / 129,
one line on stderr, no file under the output name, no temporary file left, no worker left running;
what SIGKILL leaves is removed by the next run, and a killed batch's workers end too."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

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
    deadline = time.monotonic() + 60  # a wait for the workers to end, not a time bound
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [k for k in kids if _alive(k)], "worker processes left running"
    files = sorted(p.name for p in out_dir.rglob("*"))
    return proc.returncode, out, err, files


@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated"),
                                             (signal.SIGHUP, 129, "terminated (SIGHUP)")])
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


#: A process that creates a temporary file for the output argv[2] (attlog.atomic), prints its
#: path and sleeps; with argv[1] it first starts as a batch worker of that parent PID.
_HOLDER = """
import sys, time
from attlog.interrupt import start_worker
from attlog.atomic import new_temporary
if sys.argv[1] != "-":
    start_worker(int(sys.argv[1]))
print(new_temporary(sys.argv[2]), flush=True)
time.sleep(600)
"""


def _hold_temporary(target, parent="-"):
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(parent), str(target)], stdout=subprocess.PIPE, text=True)
    return proc, Path(proc.stdout.readline().strip())


def _gone(proc):
    """Wait (at most WAIT_S) for a process to end; True when it did."""
    try:
        proc.wait(timeout=WAIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return False
    return True


def test_sigkill_leftovers_are_removed_by_the_next_run_live_ones_kept(long_logs, tmp_path):
    out = tmp_path / "out"
    args = [long_logs / "a.csv", "-o", out / "a.attlog.csv", "--plots", out]
    proc = _start(args)
    _wait_for_writing(proc, out)
    proc.kill()  # nothing can clean up after SIGKILL
    proc.communicate(timeout=60)
    left = [p for p in out.iterdir() if p.name.endswith(".tmp")]
    assert left
    dead_fig, dead_fig_tmp = _hold_temporary(out / "a_attitude.png")
    dead_fig.kill()
    dead_fig.wait()
    live, live_tmp = _hold_temporary(out / "a.attlog.csv")  # another run, still writing
    try:
        rerun = _start(args)
        _, err = rerun.communicate(timeout=WAIT_S)
        assert rerun.returncode == 0, err
        assert not [p for p in [*left, dead_fig_tmp] if p.exists()]
        assert live_tmp.exists()
        assert sorted(p.name for p in out.iterdir()) == sorted(
            [live_tmp.name, "a.attlog.csv", "a_attitude.png", "a_gyro_calibration.png"])
    finally:
        live.kill()
        live.wait()


def test_workers_end_when_the_batch_parent_is_killed(long_logs, tmp_path):
    shutil.copy(long_logs / "a.csv", tmp_path / "c.csv")
    out = tmp_path / "out"
    proc = _start([long_logs / "a.csv", long_logs / "b.csv", tmp_path / "c.csv", "-o", f"{out}/", "-j", "2",
                   "--plots", out])
    _wait_for_writing(proc, out)
    kids = _children(proc.pid)
    proc.kill()
    proc.wait(timeout=60)
    deadline = time.monotonic() + WAIT_S
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = [k for k in kids if _alive(k)]
    for k in alive:
        os.kill(k, signal.SIGKILL)
    proc.communicate(timeout=60)
    assert kids and not alive, "workers outlived their parent"
    names = {p.name for p in out.iterdir()}
    assert not [n for n in names if n.endswith(".tmp")]  # the workers removed what they were writing
    assert not [n for n in names if n.startswith("c")]  # the file waiting for a worker never ran


@pytest.mark.parametrize("how", ["parent ends", "SIGTERM"])
def test_a_worker_removes_its_temporary_file_and_ends(tmp_path, how):
    """Without the kernel's parent-death signal too: the worker watches its parent's PID."""
    parent = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    worker, tmp = _hold_temporary(tmp_path / "x.attlog.csv", parent.pid)
    assert tmp.exists()
    if how == "SIGTERM":
        worker.send_signal(signal.SIGTERM)
    else:
        parent.kill()
    ended = _gone(worker)
    parent.kill()
    parent.wait()
    assert ended
    assert not tmp.exists()
