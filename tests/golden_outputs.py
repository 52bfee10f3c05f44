"""The outputs attlog's commands give on the sample logs and a few simulated ones: the golden
cases that a change of layout must leave as they are.

``make_outputs(workdir)`` runs every case in `workdir` (the sample logs linked in) and returns
{name: path} of what they wrote, text outputs included (what a command printed, as a file).
``fingerprint(path)`` reduces one output to what tests/test_golden.py compares: a table's
columns (row count, NaN count, sum, sum of |x|, first and last value of each), a text's lines.
Run as a script, it writes tests/golden/fingerprints.json from the current code (after a change
that is meant to alter the outputs), or with ``--bytes DIR`` copies the raw outputs into DIR, so
that two revisions can be compared byte for byte (``cmp -r``).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from typer.testing import CliRunner

from attlog.cli import app

ROOT = Path(__file__).resolve().parents[1]
FINGERPRINTS = ROOT / "tests" / "golden" / "fingerprints.json"

#: Each case: (name, the command's arguments, the outputs it writes); "{name}.txt" is what it printed.
CASES: list[tuple[str, list[str], list[str]]] = [
    ("sim_wrong_bias", ["simulate", "--scenario", "wrong-bias", "--duration", "40", "--seed", "11",
                        "-o", "wb.csv", "--truth", "wb_truth.csv"], ["wb.csv", "wb_truth.csv"]),
    ("sim_txt", ["simulate", "--duration", "60", "--seed", "5", "--format", "txt", "-o", "sim.txt"], ["sim.txt"]),
    ("run_bin_csv", ["run", "sample_logs/flight.bin", "-o", "bin.csv", "--no-plots"], ["bin.csv"]),
    ("run_bin_smooth_parquet", ["run", "sample_logs/flight.bin", "--smooth", "-o", "bin_s.parquet", "--no-plots"],
     ["bin_s.parquet"]),
    ("run_csv_paper", ["run", "sample_logs/paper_flight.csv.gz", "--preset", "paper", "-o", "paper.csv",
                       "--no-plots"], ["paper.csv"]),
    ("run_wrong_bias", ["run", "wb.csv", "-o", "wb_out.csv", "--no-plots"], ["wb_out.csv"]),
    ("run_txt", ["run", "sim.txt", "-o", "txt_out.csv", "--no-plots"], ["txt_out.csv"]),
    ("compare_wrong_bias", ["compare", "wb_out.csv", "wb_truth.csv"], []),
    ("info_bin", ["info", "sample_logs/flight.bin"], []),
    ("info_csv", ["info", "sample_logs/paper_flight.csv.gz"], []),
    ("convert_bin", ["convert", "sample_logs/flight.bin", "-o", "bin_raw.csv"], ["bin_raw.csv"]),
]


def make_outputs(workdir: Path) -> dict[str, Path]:
    """Run every case in `workdir`; {output name: path}, each case's printed text as NAME.txt."""
    workdir.mkdir(parents=True, exist_ok=True)
    if not (workdir / "sample_logs").exists():
        os.symlink(ROOT / "sample_logs", workdir / "sample_logs")
    outputs: dict[str, Path] = {}
    cwd = os.getcwd()
    os.chdir(workdir)
    try:
        for name, args, written in CASES:
            r = CliRunner().invoke(app, args)
            if r.exit_code != 0:
                raise AssertionError(f"{name}: exit {r.exit_code}: {r.output}")
            printed = workdir / f"{name}.txt"
            printed.write_text(r.stderr + r.stdout, encoding="utf-8")
            outputs[printed.name] = printed
            outputs.update({w: workdir / w for w in written})
    finally:
        os.chdir(cwd)
    return outputs


def _number(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def fingerprint(path: Path) -> dict[str, object]:
    """What the golden test compares of one output: per column of a table, its row and NaN
    counts, sum, sum of |x|, first and last value; a printed text's lines, a simulated text dump's SHA-256."""
    name = path.name
    if name.endswith(".txt") and not name.startswith("sim"):
        return {"lines": path.read_text(encoding="utf-8").splitlines()}
    if name.endswith(".txt"):  # a simulated text dump: its bytes (no float arithmetic formats them twice)
        return {"sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    if name.endswith(".parquet"):
        table = pd.read_parquet(path)
    else:
        table = pd.read_csv(path, comment="#")
    columns = {}
    for col in table.columns:
        v = pd.to_numeric(table[col], errors="coerce").to_numpy(dtype=float)
        ok = v[np.isfinite(v)]
        columns[str(col)] = [len(v), int(np.isnan(v).sum()), _number(ok.sum()), _number(np.abs(ok).sum()),
                             _number(v[0]) if len(v) else None, _number(v[-1]) if len(v) else None]
    return {"columns": columns}


def fingerprints(workdir: Path) -> dict[str, dict[str, object]]:
    """Fingerprint of every golden output, made in `workdir`."""
    return {name: fingerprint(path) for name, path in sorted(make_outputs(workdir).items())}


def main(argv: list[str]) -> None:
    import tempfile

    with tempfile.TemporaryDirectory(prefix="attlog-golden-") as tmp:
        if argv[:1] == ["--bytes"]:
            dest = Path(argv[1])
            dest.mkdir(parents=True, exist_ok=True)
            for name, path in make_outputs(Path(tmp)).items():
                shutil.copyfile(path, dest / name)
            return
        FINGERPRINTS.parent.mkdir(exist_ok=True)
        FINGERPRINTS.write_text(json.dumps(fingerprints(Path(tmp)), indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main(sys.argv[1:])
