"""The README's sample output is what its main command really prints on the shipped sample."""
from __future__ import annotations

import os
import re
from pathlib import Path

from typer.testing import CliRunner

from attlog.cli import app

ROOT = Path(__file__).resolve().parents[1]


def test_readme_sample_output_is_what_the_sample_prints(tmp_path, monkeypatch):
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```\n\$ attlog run (sample_logs/flight.bin [^\n]*)\n(.*?)```", readme, re.S)
    args, shown = block.group(1).split(), block.group(2).splitlines()
    monkeypatch.chdir(tmp_path)
    os.symlink(ROOT / "sample_logs", tmp_path / "sample_logs")
    r = CliRunner().invoke(app, ["run", *args])
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines() + r.stdout.splitlines() == shown
