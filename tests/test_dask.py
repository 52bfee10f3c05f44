"""`attlog run ... --scheduler ADDRESS`: the batch's per-file job on a dask.distributed cluster (here
a LocalCluster of two single-thread workers over TCP on the loopback) gives the same lines, exit
codes and output bytes as the local batch; without Dask, one line."""
from __future__ import annotations

import json
import shutil
import sys

import pytest
from typer.testing import CliRunner

from attlog.cli import app


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp://",
                                  host="127.0.0.1", dashboard_address=None) as c:
        yield c.scheduler_address


@pytest.fixture(scope="module")
def sources(tmp_path_factory, sim_file):
    d = tmp_path_factory.mktemp("dask_logs")
    sim_file("a.csv", into=d, duration=60.0, seed=1)
    sim_file("c.bin", into=d, duration=60.0, seed=3, faults="loss=1e-3,flips=1e-4")
    (d / "bad.bin").write_bytes(b"\x00\x01garbage" * 10)
    return d


@pytest.fixture
def logs(sources, tmp_path, monkeypatch):
    """Relative paths, as a user gives them (the cluster gets them absolute and gives them back),
    in a fresh directory: a copy of the module's logs."""
    monkeypatch.chdir(tmp_path)
    shutil.copytree(sources, tmp_path / "logs")
    return tmp_path


def _invoke(*args):
    return CliRunner().invoke(app, ["run", *map(str, args)])


def _files(d):
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_cluster_run_equals_local_run(cluster, logs):
    args = ["logs/a.csv", "logs/bad.bin", "logs/c.bin", "-o", "out/", "--plots", "out/"]
    local = _invoke(*args, "-j", "2")
    shutil.move("out", "local")
    remote = _invoke(*args, "--scheduler", cluster)
    assert local.exit_code == remote.exit_code == 1
    assert sorted(remote.stdout.splitlines()) == sorted(local.stdout.splitlines())
    assert sorted(remote.stderr.splitlines()) == sorted(local.stderr.splitlines())
    assert "logs/a.csv: ok, 6001 samples, 60.0 s -> out/a.attlog.csv, out/a_attitude.png" in remote.stdout
    assert "attlog: error: logs/bad.bin: " in remote.stderr and "2 of 3 files ok, 1 failed" in remote.stderr
    got, want = _files(logs / "out"), _files(logs / "local")
    assert sorted(got) == sorted(want) and "c.attlog.csv" in got and "a_gyro_calibration.png" in got
    for name in want:
        assert got[name] == want[name], name  # byte for byte, figures included


def test_cluster_strict_json_lines_equal_local(cluster, logs):
    args = ["logs/a.csv", "logs/c.bin", "--strict", "--json", "--out-format", ".parquet", "--no-plots"]
    local = _invoke(*args, "-o", "local/")
    remote = _invoke(*args, "-o", "out/", "--scheduler", cluster)
    assert local.exit_code == remote.exit_code == 3

    def lines(res, out_dir):
        rows = []
        for line in res.stdout.splitlines():
            d = json.loads(line)
            d["summary"].pop("elapsed_s")
            rows.append(json.dumps(d, sort_keys=True).replace(out_dir, "DIR/"))
        return sorted(rows)

    assert lines(remote, "out/") == lines(local, "local/")
    assert _files(logs / "out") == _files(logs / "local")


def test_unreachable_scheduler_is_one_line(logs, monkeypatch):
    pytest.importorskip("distributed")
    import attlog.batch

    monkeypatch.setattr(attlog.batch, "DASK_CONNECT_TIMEOUT_S", 1)
    res = _invoke("logs/a.csv", "-o", "out/", "--scheduler", "tcp://127.0.0.1:9")
    assert res.exit_code == 1
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("attlog: error: cannot reach the Dask scheduler tcp://127.0.0.1:9")


def test_without_dask_one_line(logs, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    res = _invoke("logs/a.csv", "-o", "out/", "--scheduler", "tcp://127.0.0.1:8786")
    assert res.exit_code == 1
    assert res.stderr == "attlog: error: --scheduler needs Dask, which is not installed: pip install 'attlog[dask]'\n"


@pytest.mark.parametrize("args", [["logs/a.csv", "-o", "f.csv", "--scheduler", "tcp://h:1"],
                                  ["logs/a.csv", "-o", "out/", "-j", "2", "--scheduler", "tcp://h:1"],
                                  ["logs/a.csv", "-o", "out/", "--scheduler", " "]])
def test_scheduler_usage_errors(logs, args):
    res = _invoke(*args)
    assert res.exit_code == 2 and res.stderr.count("\n") == 1


@pytest.mark.parametrize("address", ["sched-host", "http://127.0.0.1:8786"])
def test_malformed_address_is_a_usage_error(logs, address):
    pytest.importorskip("distributed")
    res = _invoke("logs/a.csv", "-o", "out/", "--scheduler", address)
    assert res.exit_code == 2 and res.stderr.count("\n") == 1
    assert "is not a Dask scheduler address like tcp://host:8786" in res.stderr
