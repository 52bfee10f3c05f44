"""`attlog run --columns`: only the chosen output columns, in the order given, for CSV, Parquet,
stdout and batches; unknown names are a one-line usage error listing the valid ones."""
from __future__ import annotations

import io

import numpy as np
import pyarrow.csv as pacsv
import pytest
from typer.testing import CliRunner

from attlog.cli import app
from attlog.io.tables.reader import read_attitude_table
from attlog.schema import COLUMN_NAMES, CSV_DECIMALS, select_columns
from attlog.errors import ConfigError

PICK = "t,q_w,q_x,q_y,q_z,roll_deg,pitch_deg,yaw_deg"


@pytest.fixture(scope="module")
def log(tmp_path_factory, sim_file):
    return sim_file("f.csv", into=tmp_path_factory.mktemp("columns"), duration=60.0, seed=4)


@pytest.fixture(scope="module")
def full(log, tmp_path_factory):
    """Every column of the run at full precision (Parquet)."""
    out = tmp_path_factory.mktemp("full") / "f.parquet"
    res = CliRunner().invoke(app, ["run", str(log), "-o", str(out), "--no-plots", "-q"])
    assert res.exit_code == 0, res.output
    return read_attitude_table(out)[0]


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.mark.parametrize("suffix", [".csv", ".csv.gz", ".parquet"])
def test_file_outputs_hold_only_the_chosen_columns(log, full, tmp_path, suffix):
    out = tmp_path / f"f{suffix}"
    res = invoke("run", log, "-o", out, "--no-plots", "-q", "--columns", PICK)
    assert res.exit_code == 0, res.output
    cols, meta = read_attitude_table(out)
    assert list(cols) == PICK.split(",")
    assert meta["quaternion"].startswith("Hamilton")  # the metadata stays
    for name in cols:
        # a CSV holds each value rounded to its column's decimal places, Parquet every bit
        want = full[name] if suffix == ".parquet" else np.round(full[name], CSV_DECIMALS[name])
        np.testing.assert_array_equal(cols[name], want)


def test_stdout_and_order_as_given(log, full):
    res = invoke("run", log, "-o", "-", "--columns", "yaw_deg, t,flags")
    assert res.exit_code == 0, res.stderr
    body = "".join(line + "\n" for line in res.stdout.splitlines() if not line.startswith("#"))
    table = pacsv.read_csv(io.BytesIO(body.encode()))
    assert table.column_names == ["yaw_deg", "t", "flags"]
    np.testing.assert_array_equal(table.column("t").to_numpy(), np.round(full["t"], CSV_DECIMALS["t"]))


def test_batch_with_columns(log, tmp_path, sim_file):
    other = sim_file("g.csv", into=tmp_path, duration=60.0, seed=5)
    res = invoke("run", log, other, "-o", f"{tmp_path / 'out'}/", "--out-format", ".parquet", "--columns", "t,q_w", "-q")
    assert res.exit_code == 0, res.output
    for name in ("f", "g"):
        assert list(read_attitude_table(tmp_path / "out" / f"{name}.attlog.parquet")[0]) == ["t", "q_w"]


@pytest.mark.parametrize("value, needle", [
    ("t,qw,roll", "unknown columns qw, roll; valid: " + ",".join(COLUMN_NAMES)),
    (",", "no column named"),
    ("t,t", "named twice"),
])
def test_bad_selection_is_one_line_exit_2(log, tmp_path, value, needle):
    res = invoke("run", log, "-o", tmp_path / "f.csv", "--columns", value)
    assert res.exit_code == 2
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("attlog: error:")
    assert needle in res.stderr and "Traceback" not in res.output
    assert not list(tmp_path.iterdir())


def test_mcap_output_refuses_a_selection(log, tmp_path):
    res = invoke("run", log, "-o", tmp_path / "f.mcap", "--columns", "t")
    assert res.exit_code == 2 and "not .mcap" in res.stderr
    res = invoke("run", log, log, "-o", f"{tmp_path}/", "--out-format", ".mcap", "--columns", "t")
    assert res.exit_code == 2


def test_select_columns_function():
    assert select_columns(["t", "q_w"]) == ("t", "q_w")
    assert select_columns(" t , flags ") == ("t", "flags")
    with pytest.raises(ConfigError, match="valid: t,q_w"):
        select_columns("nope")
