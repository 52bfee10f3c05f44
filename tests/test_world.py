"""The world a log records (declination, field, gravity): written by the simulator, read back,
used by `attlog run` when no declination is given, and by `attlog compare` to score in one world."""
from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from attlog.cli import app
from attlog.compare import declination_correction, load_attitude_declination, turn_world
from attlog.errors import LogFormatError
from attlog.estimation.config import EkfConfig
from attlog.geometry.euler import euler_to_quat, quat_to_euler
from attlog.io.tables.reader import read_attitude_table, read_csv_log
from attlog.io.tables.writers import write_log_csv
from attlog.simulation import simulate
from attlog.types import AttitudeTrack, LogMeta
from attlog.world import World, resolve_declination, table_declination, world_of

runner = CliRunner()


@pytest.fixture(scope="module")
def sim_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("world")
    log, truth = d / "f.csv", d / "t.csv"
    r = runner.invoke(app, ["simulate", "-o", str(log), "--truth", str(truth), "--duration", "60"])
    assert r.exit_code == 0, r.output
    return d, log, truth


def _run(log, out, *extra):
    r = runner.invoke(app, ["run", str(log), "-o", str(out), "--no-plots", *extra])
    assert r.exit_code == 0, r.output
    return r.stdout


def _compare(est, ref, *extra):
    r = runner.invoke(app, ["compare", str(est), str(ref), "--json", *extra])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


def test_world_metadata_round_trip():
    w = World(declination_deg=-21.0, inclination_deg=-35.0, field_ut=23.0, gravity_mps2=9.80665)
    md = w.metadata()
    assert md == {"declination_deg": "-21.0", "inclination_deg": "-35.0", "field_ut": "23.0",
                  "gravity_mps2": "9.80665"}
    assert World.from_metadata(md) == w
    assert World.from_metadata({"declination_deg": " 4.25 "}) == World(declination_deg=4.25)
    assert World.from_metadata({"source": "x"}) is None
    for bad in ({"declination_deg": "east"}, {"declination_deg": "200"}, {"inclination_deg": "-91"},
                {"field_ut": "0"}, {"gravity_mps2": "nan"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            World.from_metadata(bad)


def test_simulated_log_records_its_world_and_csv_keeps_it(tmp_path):
    flight = simulate("paper-flight", duration=60.0, seed=1, declination_deg=7.5, inclination_deg=60.0,
                      field_ut=48.0)
    assert world_of(flight.log.meta) == World(7.5, 60.0, 48.0, 9.80665)
    path = tmp_path / "f.csv.gz"
    write_log_csv(path, flight.log)
    back = read_csv_log(path)
    assert world_of(back.meta) == World(7.5, 60.0, 48.0, 9.80665)
    np.testing.assert_array_equal(back.imu.omega_b, flight.log.imu.omega_b)
    # a hand-written CSV log with a bad value: one line naming the key
    bad = tmp_path / "bad.csv"
    bad.write_text("# declination_deg: lots\nt,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,-9.8\n0.01,0,0,0,0,0,-9.8\n")
    with pytest.raises(LogFormatError, match="bad.csv: metadata declination_deg"):
        read_csv_log(bad)


def test_truth_file_records_the_world(sim_files):
    _, _, truth = sim_files
    _, meta = read_attitude_table(truth)
    assert World.from_metadata(meta) == World(-21.0, -35.0, 23.0, 9.80665)
    assert table_declination(meta) == -21.0


def test_declination_precedence():
    meta = LogMeta(extra={"world": World(declination_deg=-21.0)})
    cfg, src = resolve_declination(EkfConfig(), meta)
    assert (cfg.declination_deg, src) == (-21.0, "log")
    cfg, src = resolve_declination(EkfConfig(declination_deg=3.0), meta)
    assert (cfg.declination_deg, src) == (3.0, "given")
    cfg, src = resolve_declination(EkfConfig(), LogMeta())
    assert (cfg.declination_deg, src) == (None, "default")


def test_simulate_run_compare_needs_no_declination_flag(sim_files):
    d, log, truth = sim_files
    out = d / "o.csv"
    printed = _run(log, out)
    assert "declination -21.0° (from the log's metadata)" in printed
    _, meta = read_attitude_table(out)
    assert meta["declination_deg"] == "-21.0"
    res = _compare(out, truth)
    assert res["declination_correction_deg"] == 0.0
    assert 0 < res["total"]["rmse"] < 1.5 and res["heading"]["rmse"] < 1.5
    # what the run filtered with, the compare must not need to be told
    plain = runner.invoke(app, ["compare", str(out), str(truth)])
    assert plain.exit_code == 0 and "world:" not in plain.stdout


def test_estimate_in_another_world_is_turned_and_said_so(sim_files):
    d, log, truth = sim_files
    out0 = d / "o0.csv"
    printed = _run(log, out0, "--declination", "0")
    assert "declination 0.0° (as given)" in printed
    res = _compare(out0, truth)
    assert res["declination_est_deg"] == 0.0 and res["declination_ref_deg"] == -21.0
    assert res["declination_correction_deg"] == pytest.approx(-21.0)
    assert res["total"]["rmse"] < 1.5
    as_is = _compare(out0, truth, "--no-declination-correction")
    assert as_is["declination_correction_deg"] == 0.0
    assert 19.0 < as_is["heading"]["rmse"] < 23.0
    text = runner.invoke(app, ["compare", str(out0), str(truth)]).stdout.splitlines()
    assert text[1].startswith("  world: EST was made with declination +0.00°, REF's world has -21.00°; "
                              "EST turned by -21.00°")


def test_run_without_world_metadata_says_default(sim_files, tmp_path):
    _, log, _ = sim_files
    bare = tmp_path / "bare.csv"
    bare.write_text("".join(line for line in log.read_text().splitlines(keepends=True)
                            if not line.startswith("# declination_deg")))
    printed = _run(bare, tmp_path / "o.csv")
    assert "declination 0.0° (default: yaw from magnetic north; --declination for true north)" in printed


def test_declination_correction_turns_about_down():
    assert declination_correction(0.0, -21.0) == -21.0
    assert declination_correction(170.0, -170.0) == pytest.approx(20.0)
    assert declination_correction(None, -21.0) == 0.0 and declination_correction(5.0, None) == 0.0
    t = np.array([0.0, 1.0])
    q = euler_to_quat(np.radians([[10.0, 5.0, 56.0], [0.0, -3.0, 100.0]]))
    turned = turn_world(AttitudeTrack(t, q, "x", "ned"), -21.0)
    np.testing.assert_allclose(np.degrees(quat_to_euler(turned.q_nb)), [[10.0, 5.0, 35.0], [0.0, -3.0, 79.0]],
                               atol=1e-9)


def test_older_output_declination_from_its_config_line(tmp_path):
    p = tmp_path / "old.csv"
    p.write_text("# attlog_version: 0.1.0\n# world_frame: NED\n"
                 "# config: EkfConfig(init='ned', inclination_deg=None, declination_deg=0.0, wahba_method='triad')\n"
                 "t,q_w,q_x,q_y,q_z\n0,1,0,0,0\n1,1,0,0,0\n")
    _, decl = load_attitude_declination(str(p))
    assert decl == 0.0
