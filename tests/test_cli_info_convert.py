"""`attlog info` and `attlog convert` from the command line."""
from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from attlog.cli import app
from attlog.io.readers import read_log
from attlog.simulation.dump import write_simulation_dump


def test_info_and_convert_round_trip(tmp_path):
    runner = CliRunner()
    dump = tmp_path / "f.bin"
    write_simulation_dump(dump, duration=120.0, seed=0, faults="loss=1e-3")
    res = runner.invoke(app, ["info", str(dump), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["format"] == "attlog-serial"
    assert abs(d["imu"]["rate_hz"] - 100.0) < 0.5 and abs(d["mag"]["rate_hz"] - 20.0) < 0.5
    assert d["read_report"]["skipped"]["lost frames"] > 0
    assert d["still_periods"] and d["still_periods"][0]["t_start"] < 5.0
    assert d["mag_delay"]["delay_ms"] == 0.0 and abs(d["mag_delay"]["estimate_ms"]) <= 1.0  # on time
    assert "timing    magnetometer 0.0 ms behind the gyro (not corrected:" in runner.invoke(app, ["info", str(dump)]).stdout
    original = read_log(str(dump))
    for suffix in (".mcap", ".parquet", ".csv.gz"):
        out = tmp_path / f"g{suffix}"
        res = runner.invoke(app, ["convert", str(dump), "-o", str(out)])
        assert res.exit_code == 0, res.output
        back = read_log(str(out)) if suffix != ".parquet" else None
        if back is not None:
            assert len(back.imu) == len(original.imu) and len(back.mag) == len(original.mag)
            np.testing.assert_allclose(back.imu.t, original.imu.t, atol=1e-9)
            np.testing.assert_allclose(back.imu.omega_b, original.imu.omega_b, rtol=1e-12, atol=1e-12)
    assert runner.invoke(app, ["info", str(tmp_path / "g.mcap")]).exit_code == 0
    same = tmp_path / "g.csv.gz"
    before = same.read_bytes()
    assert runner.invoke(app, ["convert", str(same), "-o", str(same)]).exit_code == 1  # never onto the input
    assert same.read_bytes() == before
    assert runner.invoke(app, ["convert", str(dump), "-o", str(tmp_path / "x.txt")]).exit_code == 2
