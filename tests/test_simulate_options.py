"""`attlog simulate` option errors: a bad value, a value out of range, an unknown option or a bad
fault spec is a usage error, one `attlog: error: …` line naming the option, exit 2, no file written."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from attlog.cli import app

CASES = [
    (["--duration", "-5"], "Invalid value for '--duration': -5 is not a positive finite number"),
    (["--duration", "0"], "Invalid value for '--duration': 0 is not a positive finite number"),
    (["--duration", "inf"], "Invalid value for '--duration': inf is not a positive finite number"),
    (["--duration", "1e308"], "Invalid value for '--duration': 1e+308 s at 100 Hz is more samples than can be counted"),
    (["--duration", "1e-9"], "Invalid value for '--duration': 1e-09 s at 100 Hz is less than two IMU samples"),
    (["--duration", "abc"], "Invalid value for '--duration'"),
    (["--rate", "nan"], "Invalid value for '--rate': nan is not a positive finite number"),
    (["--rate", "0"], "Invalid value for '--rate': 0 is not a positive finite number"),
    (["--mag-rate", "-1"], "Invalid value for '--mag-rate': -1 is not a positive finite number"),
    # once held every magnetometer sample of a chunk of IMU samples in memory: killed by the OOM killer
    (["--mag-rate", "1e6"], "Invalid value for '--mag-rate': 1e+06 Hz is faster than the IMU (100 Hz)"),
    (["--scenario", "moon"], "Invalid value for '--scenario': 'moon' is not one of static, paper-flight,"),
    (["--format", "bin", "--faults", "loss=2"], "Invalid value for '--faults': loss must be a probability in [0, 1]"),
    (["--format", "bin", "--faults", "colour=1"], "Invalid value for '--faults': unknown item 'colour'"),
    (["--seed", "-1"], "Invalid value for '--seed'"),
    (["--bogus", "1"], "No such option: --bogus"),
]


@pytest.mark.parametrize("args, words", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_simulate_option_error_is_one_usage_line(tmp_path: Path, monkeypatch, args: list[str], words: str) -> None:
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(app, ["simulate", "-o", "s.csv", "--truth", "t.csv", *args], prog_name="attlog")
    assert r.exit_code == 2, (r.exit_code, r.output)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("attlog: error: " + words), r.stderr
    assert lines[0].endswith("(see 'attlog simulate --help')") and "Traceback" not in r.output
    assert r.stdout == "" and list(tmp_path.iterdir()) == []


def test_simulate_option_error_exits_2_from_the_console(tmp_path: Path) -> None:
    run = subprocess.run([sys.executable, "-m", "attlog", "simulate", "-o", "s.csv", "--format", "txt",
                          "--duration", "1e308"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr == ("attlog: error: Invalid value for '--duration': 1e+308 s at 100 Hz is more samples than "
                          "can be counted (see 'python -m attlog simulate --help')\n")
    assert list(tmp_path.iterdir()) == []
