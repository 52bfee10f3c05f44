"""Temporary files of atomic writes: named for their writer, stale ones swept, live ones kept."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from attlog.errors import AttlogError
from attlog.atomic import (
    atomic_write,
    check_not_inputs,
    new_temporary,
    pid_running,
    release_temporary,
    remove_own_temporaries,
    remove_temporaries,
)

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX process ids")


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _as_written_by(tmp, pid: int):
    """The temporary file tmp renamed as if process pid had created it."""
    release_temporary(tmp)
    other = tmp.with_name(tmp.name.replace(f"-{os.getpid()}.", f"-{pid}."))
    tmp.rename(other)
    return other


def test_temporary_names_carry_the_writer_and_stale_ones_go(tmp_path):
    target = tmp_path / "out.csv"
    mine = new_temporary(target)
    assert mine.name.startswith(".out.csv.") and f"-{os.getpid()}." in mine.name and mine.name.endswith(".tmp")
    dead = _as_written_by(new_temporary(target), _dead_pid())
    elsewhere = tmp_path / f".out.csv.otherhost-{_dead_pid()}.abcdefgh.tmp"  # another machine's writer
    unrelated = [tmp_path / n for n in (".out.csv.x.tmp", ".out.csv.gz.h-1.abcdefgh.tmp", ".other.csv.h-1.a.tmp")]
    for p in (elsewhere, *unrelated):
        p.write_text("")
    assert remove_temporaries(target) == [dead]
    assert mine.exists() and elsewhere.exists() and all(p.exists() for p in unrelated)
    atomic_write(target, lambda fh: fh.write("ok"))
    assert mine.exists() and target.read_text() == "ok"
    assert remove_own_temporaries() == [mine]
    assert not mine.exists()


def test_pid_running():
    assert pid_running(os.getpid())
    assert not pid_running(_dead_pid())
    assert not pid_running(0)


def test_check_not_inputs_sees_links_and_names_the_input(tmp_path):
    src = tmp_path / "in.csv"
    src.write_text("x")
    os.link(src, tmp_path / "hard.png")
    (tmp_path / "soft.png").symlink_to(src)
    check_not_inputs([tmp_path / "new.png"], [src])
    for p in ("hard.png", "soft.png", "in.csv"):
        with pytest.raises(AttlogError, match=f"refusing to overwrite the input {src}"):
            check_not_inputs([tmp_path / "new.png", tmp_path / p], [src])
