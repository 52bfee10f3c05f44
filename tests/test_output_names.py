"""Output and figure names: never an input's, never another output's (single runs and batches)."""
from __future__ import annotations

import shutil

import pytest
from typer.testing import CliRunner

from attlog.batch import plan_outputs
from attlog.cli import app
from attlog.pipeline import output_stem
from attlog.simulation.files import write_simulation


@pytest.fixture(scope="module")
def logs(tmp_path_factory, sim_file):
    d = tmp_path_factory.mktemp("names")
    sim_file("flight.bin", into=d, duration=60.0, seed=1)
    sim_file(".a.bin", into=d, duration=60.0, seed=2)
    sim_file(".b.bin", into=d, duration=60.0, seed=3)
    write_simulation(d / "sim.csv", d / "sim.truth.csv", duration=60.0, seed=4)
    return d


def _run(*args):
    return CliRunner().invoke(app, ["run", *map(str, args)])


def _names(d):
    return sorted(p.name for p in d.iterdir())


def _one_error(res, name):
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 1, res.output
    assert len(lines) == 1 and lines[0].startswith("attlog: error: refusing to overwrite the input"), lines
    assert name in lines[0]


def test_a_figure_never_replaces_the_truth_file(logs, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    truth = out / "sim_attitude.png"  # the name the Fig. 5 figure of out/sim.csv takes
    shutil.copy(logs / "sim.truth.csv", truth)
    before = truth.read_bytes()
    res = _run(logs / "sim.csv", "-o", out / "sim.csv", "--plots", out, "--truth", truth)
    _one_error(res, "sim_attitude.png")
    assert truth.read_bytes() == before
    assert _names(out) == ["sim_attitude.png"]  # refused before any work: no table either


def test_a_figure_never_replaces_an_input_of_the_batch(logs, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    other = out / "flight_gyro_calibration.png"  # an input log, named like flight.bin's Fig. 6
    shutil.copy(logs / ".a.bin", other)
    before = other.read_bytes()
    for jobs in ("1", "2"):
        res = _run(logs / "flight.bin", other, "-o", f"{out}/", "--plots", out, "-j", jobs)
        _one_error(res, "flight_gyro_calibration.png")
        assert other.read_bytes() == before
        assert _names(out) == ["flight_gyro_calibration.png"]


def test_a_table_never_replaces_another_input_of_the_batch(logs, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    earlier = out / "flight.attlog.csv"
    shutil.copy(logs / "sim.csv", earlier)
    res = _run(logs / "sim.csv", earlier, logs / "flight.bin", "-o", f"{out}/")
    _one_error(res, "flight.attlog.csv")  # earlier is flight.bin's output name (and its own)
    assert _names(out) == ["flight.attlog.csv"]


def test_output_stem_keeps_the_name_minus_known_endings():
    assert [output_stem(n) for n in ("out/f.attlog.csv", "F.BIN", "x.csv.gz", "f.v2.bin", ".a.bin", "-")] == [
        "f", "F", "x", "f.v2", ".a", "attlog"]


def test_plan_outputs_makes_every_name_unique_in_order():
    paths = ["d1/f.bin", "d2/f.csv", "f-2.bin", "F.mcap", ".a.bin", ".b.bin"]
    plan = plan_outputs(paths, "out", ".csv")
    assert [t.output for t in plan] == ["out/f.attlog.csv", "out/f-3.attlog.csv", "out/f-2.attlog.csv",
                                        "out/F-4.attlog.csv", "out/.a.attlog.csv", "out/.b.attlog.csv"]
    assert plan[1].note == "named f-3, as d1/f.bin takes f"
    assert [t.note for t in plan].count("") == 4
    assert plan_outputs(paths, "out", ".csv") == plan


def test_batch_of_names_that_meet_writes_every_table_and_figure(logs, tmp_path):
    d1, d2, out = tmp_path / "d1", tmp_path / "d2", tmp_path / "out"
    d1.mkdir()
    d2.mkdir()
    shutil.copy(logs / "flight.bin", d1 / "f.bin")
    shutil.copy(logs / ".a.bin", d2 / "f.bin")
    res = _run(d1 / "f.bin", d2 / "f.bin", logs / ".a.bin", logs / ".b.bin", "-o", f"{out}/", "--plots", out,
               "-j", "2")
    assert res.exit_code == 0, res.output
    assert _names(out) == [".a.attlog.csv", ".a_attitude.png", ".a_gyro_calibration.png",
                           ".b.attlog.csv", ".b_attitude.png", ".b_gyro_calibration.png",
                           "f-2.attlog.csv", "f-2_attitude.png", "f-2_gyro_calibration.png",
                           "f.attlog.csv", "f_attitude.png", "f_gyro_calibration.png"]
    line = next(x for x in res.stdout.splitlines() if x.startswith(f"{d2 / 'f.bin'}: ok"))
    assert line.endswith(f"(named f-2, as {d1 / 'f.bin'} takes f)")
    assert (out / "f.attlog.csv").read_bytes() != (out / "f-2.attlog.csv").read_bytes()


def test_the_same_log_twice_is_a_usage_error(logs, tmp_path):
    res = _run(logs / "flight.bin", logs / "." / "flight.bin", "-o", f"{tmp_path}/")
    assert res.exit_code == 2
    assert "the same log is given twice" in res.stderr
    assert list(tmp_path.iterdir()) == []
