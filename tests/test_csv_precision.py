"""The run's CSV reads as decimals: time to the µs, angles and rates to 1e-6, quaternions and
scale factors to 1e-9 (no binary float noise such as 0.049999999999999996); Parquet keeps
every bit."""
from __future__ import annotations

import csv

import numpy as np
import pyarrow.parquet as pq
from typer.testing import CliRunner

from attlog.cli import app
from attlog.schema import CSV_DECIMALS


def _decimals(text: str) -> int:
    return len(text.split(".")[1]) if "." in text and "e" not in text.lower() else 0


def test_csv_values_read_as_their_decimals_and_parquet_keeps_every_bit(tmp_path, sim_file):
    log = sim_file("precision.csv", duration=60.0, seed=3)
    runner = CliRunner()
    for out in ("o.csv", "o.parquet"):
        r = runner.invoke(app, ["run", str(log), "-o", str(tmp_path / out), "--no-plots", "-q"])
        assert r.exit_code == 0, r.output
    with open(tmp_path / "o.csv", newline="") as fh:
        rows = [row for row in csv.reader(line for line in fh if not line.startswith("#"))]
    header, body = rows[0], rows[1:]
    full = pq.read_table(tmp_path / "o.parquet").to_pydict()
    assert len(body) == len(full["t"]) > 1000
    for j, name in enumerate(header):
        if name not in CSV_DECIMALS:
            continue
        texts = [row[j] for row in body if row[j] not in ("", "nan")]
        places = CSV_DECIMALS[name]
        assert max(_decimals(x) for x in texts) <= places, name
        written = np.array([float(row[j]) if row[j] else np.nan for row in body])
        exact = np.asarray(full[name], dtype=float)
        # the text is the Parquet value rounded to its decimal places, and nothing else
        np.testing.assert_array_equal(written, np.round(exact, places), err_msg=name)
    t = [row[header.index("t")] for row in body]
    assert t[:3] == ["0", "0.01", "0.02"], t[:3]  # the simulated 100 Hz log
    # Parquet keeps the filter's full float64 (somewhere below the CSV's last place)
    assert any(v != round(v, 9) for v in full["q_w"])
