"""A reference attitude's world frame is told by gravity, never guessed from the header: a CSV in
the documented schema with a NED reference is read as NED (it was taken for BROAD's ENU)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from attlog.cli import app
from attlog.io.tables.mapping import BROAD_HEADER
from attlog.io.readers import read_log
from attlog.io.reference_frame import down_in_reference_world, told_world

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


@pytest.fixture(scope="module")
def ned_reference_csv(tmp_path_factory) -> Path:
    """The sample flight (60 s) with its true body→NED attitude as qw..qz: BROAD's exact header."""
    log = pd.read_csv(SAMPLES / "paper_flight.csv.gz", comment="#").iloc[:12000]
    truth = pd.read_csv(SAMPLES / "paper_flight_truth.csv.gz", comment="#")
    q = truth.set_index(np.round(truth.t, 6))[["q_w", "q_x", "q_y", "q_z"]]
    imu = log.gx.notna()
    for src, dst in zip(["q_w", "q_x", "q_y", "q_z"], ["qw", "qx", "qy", "qz"]):
        log[dst] = np.where(imu, q[src].reindex(np.round(log.t, 6)).to_numpy(), np.nan)
    assert ",".join(log.columns) == BROAD_HEADER
    path = tmp_path_factory.mktemp("ref") / "ned_ref.csv"
    log.to_csv(path, index=False, na_rep="", float_format="%.17g")
    return path


def test_ned_reference_in_the_documented_schema_is_read_as_ned(ned_reference_csv):
    log = read_log(str(ned_reference_csv))
    assert log.reference.world == "ned"
    assert down_in_reference_world(log) == pytest.approx(1.0, abs=0.05)
    assert any("read as body→NED" in w for w in log.meta.extra["warnings"])


def test_declared_frame_is_kept_and_a_contradiction_said(ned_reference_csv, tmp_path):
    p = tmp_path / "declared.csv"
    p.write_text("# reference_world: enu\n" + ned_reference_csv.read_text())
    log = read_log(str(p))
    assert log.reference.world == "enu"
    assert any("declared body→ENU" in w for w in log.meta.extra["warnings"])


def test_compare_against_the_files_own_ned_reference(ned_reference_csv, tmp_path):
    out = tmp_path / "est.csv"
    # the file records no world: its true-north reference needs the simulated declination
    r = CliRunner().invoke(app, ["run", str(ned_reference_csv), "-o", str(out), "--no-plots", "--declination", "-21"])
    assert r.exit_code == 0, r.output
    assert "reference quaternions read as body→NED" in r.stderr
    c = CliRunner().invoke(app, ["compare", str(out), str(ned_reference_csv), "--json"])
    assert c.exit_code == 0, c.output
    import json

    result = json.loads(c.stdout)
    assert result["world_ref"] == "ned" and result["world_est"] == "ned"
    total = result["total"]["rmse"]
    assert total < 3.0  # was 179.9° with the reference taken for ENU


def test_broad_recordings_stay_enu(shared_data):
    for p in sorted((shared_data / "broad-dev").glob("*.csv.gz"))[:3]:
        log = read_log(str(p))
        assert log.reference.world == "enu" and "warnings" not in log.meta.extra, p.name


def test_compare_says_the_frames(ned_reference_csv, tmp_path):
    out = tmp_path / "est.csv"
    assert CliRunner().invoke(app, ["run", str(ned_reference_csv), "-o", str(out), "--no-plots", "-q"]).exit_code == 0
    c = CliRunner().invoke(app, ["compare", str(out), str(ned_reference_csv)])
    assert "  frames: EST body→NED, REF body→NED" in c.stdout.splitlines()


def test_told_world_by_hand():
    assert told_world(0.99) == "ned" and told_world(-0.97) == "enu"
    assert told_world(0.3) is None and told_world(None) is None
