"""`attlog calibrate` and `attlog run -c` on simulated logs with known sensor errors."""
from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from attlog.cli import app
from attlog.io.tables.writers import write_log_csv
from attlog.simulation import simulate


def test_calibrate_then_run_with_the_calibration(tmp_path):
    runner = CliRunner()
    still = simulate("static", duration=120.0, seed=2)
    path = tmp_path / "still.csv"
    write_log_csv(path, still.log)
    out = tmp_path / "calib.toml"
    res = runner.invoke(app, ["calibrate", str(path), "-o", str(out), "--only", "gyro,noise", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert "gyro" in d["calibrated"]
    assert out.read_text().startswith("# attlog calibration file")
    # the calibration removes the bias: the run's still-period bias estimate is then near zero
    flight = tmp_path / "flight.csv"
    assert runner.invoke(app, ["simulate", "-o", str(flight), "--duration", "60", "--seed", "2"]).exit_code == 0
    res = runner.invoke(app, ["run", str(flight), "-c", str(out), "-o", str(tmp_path / "o.csv"), "--no-plots", "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    true_bias = np.degrees(still.truth.bias_b.mean(axis=0))
    assert np.all(np.abs(np.array(s["bias_dps"])) < 0.3 * np.abs(true_bias).max())


def test_calibrate_refuses_what_it_cannot_do(tmp_path):
    runner = CliRunner()
    still = simulate("static", duration=60.0, seed=1)
    path = tmp_path / "still.csv"
    write_log_csv(path, still.log)
    res = runner.invoke(app, ["calibrate", str(path), "-o", str(tmp_path / "c.toml"), "--only", "accel"])
    assert res.exit_code == 1
    assert res.stderr.count("attlog: error:") == 1 and "orientation" in res.stderr
    assert not (tmp_path / "c.toml").exists()
    res = runner.invoke(app, ["calibrate", str(path), "-o", str(tmp_path / "c.toml"), "--only", "wings"])
    assert res.exit_code == 2
