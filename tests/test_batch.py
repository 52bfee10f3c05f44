"""Batch runs: a failing file does not stop the others, exit codes, JSON lines, determinism."""
from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from attlog.cli import app


@pytest.fixture(scope="module")
def logs(tmp_path_factory, sim_file):
    d = tmp_path_factory.mktemp("batch")
    sim_file("a.csv", into=d, duration=60.0, seed=1)
    sim_file("b.csv", into=d, duration=60.0, seed=2)
    sim_file("c.bin", into=d, duration=60.0, seed=3, faults="loss=1e-3,flips=1e-4")
    (d / "bad.bin").write_bytes(b"\x00\x01garbage" * 10)
    return d


def test_one_corrupt_file_among_good_ones(logs, tmp_path):
    res = CliRunner().invoke(app, ["run", str(logs / "a.csv"), str(logs / "bad.bin"), str(logs / "b.csv"),
                                   "-o", str(tmp_path) + "/", "-j", "2"])
    assert res.exit_code == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.attlog.csv", "b.attlog.csv"]
    assert res.stderr.count("attlog: error:") == 1 and "bad.bin" in res.stderr
    assert "2 of 3 files ok, 1 failed" in res.stderr


def test_strict_exit_3_when_input_data_was_lost_and_json_lines(logs, tmp_path):
    res = CliRunner().invoke(app, ["run", str(logs / "a.csv"), str(logs / "c.bin"), "-o", str(tmp_path) + "/",
                                   "--strict", "--json"])
    assert res.exit_code == 3
    lines = [json.loads(x) for x in res.stdout.splitlines()]
    assert {d["input"].split("/")[-1]: d["data_lost"] for d in lines} == {"a.csv": False, "c.bin": True}
    assert all(d["ok"] for d in lines)
    ok = CliRunner().invoke(app, ["run", str(logs / "a.csv"), str(logs / "b.csv"), "-o", str(tmp_path / "x") + "/",
                                  "--strict", "-q"])
    assert ok.exit_code == 0 and ok.stdout == ""


def test_parallel_and_serial_outputs_are_identical_bytes(logs, tmp_path):
    runner = CliRunner()
    args = [str(logs / "a.csv"), str(logs / "b.csv"), "--out-format", ".parquet"]
    assert runner.invoke(app, ["run", *args, "-o", str(tmp_path / "s") + "/"]).exit_code == 0
    assert runner.invoke(app, ["run", *args, "-o", str(tmp_path / "p") + "/", "-j", "2"]).exit_code == 0
    for name in ("a.attlog.parquet", "b.attlog.parquet"):
        assert (tmp_path / "s" / name).read_bytes() == (tmp_path / "p" / name).read_bytes()


def test_from_list_and_usage_errors(logs, tmp_path):
    runner = CliRunner()
    lst = f"{logs / 'a.csv'}\n# a comment\n{logs / 'b.csv'}\n"
    res = runner.invoke(app, ["run", "--from-list", "-", "-o", str(tmp_path) + "/"], input=lst)
    assert res.exit_code == 0, res.output
    assert len(list(tmp_path.glob("*.attlog.csv"))) == 2
    assert runner.invoke(app, ["run", str(logs / "a.csv"), str(logs / "b.csv")]).exit_code == 2  # no -o DIR
    assert runner.invoke(app, ["run", str(logs / "a.csv"), "-j", "2"]).exit_code == 2
    clash = runner.invoke(app, ["run", str(logs / "a.csv"), str(logs / "a.csv"), "-o", str(tmp_path / "c") + "/"])
    assert clash.exit_code == 2


def test_an_unexpected_error_fails_that_file_only(logs, tmp_path, monkeypatch):
    import attlog.pipeline.compose as pipeline

    real, calls = pipeline.estimate_stream, []

    def estimate_stream(source, *a, **k):  # the second file hits a bug
        calls.append(source)
        if len(calls) == 2:
            raise RuntimeError("boom")
        return real(source, *a, **k)

    monkeypatch.setattr(pipeline, "estimate_stream", estimate_stream)
    monkeypatch.delenv("ATTLOG_DEBUG", raising=False)
    res = CliRunner().invoke(app, ["run", str(logs / "a.csv"), str(logs / "b.csv"), "-o", str(tmp_path) + "/"])
    assert res.exit_code == 1
    assert f"attlog: error: {logs / 'b.csv'}: internal error: RuntimeError: boom" in res.stderr
    assert "1 of 2 files ok, 1 failed" in res.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["a.attlog.csv"]
