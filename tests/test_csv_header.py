"""A CSV whose header names its columns in words is read by those words and units, never taken
for a header-less text dump with its header line counted as damage."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from attlog.cli import app
from attlog.io.tables.header import mapping_from_header
from attlog.io.tables.reader import read_attitude_table
from attlog.io.readers import read_log, sniff_format

SAMPLE_CSV = Path(__file__).resolve().parents[1] / "sample_logs" / "paper_flight.csv.gz"
FUSION = ["Time (s)", "Gyroscope X (deg/s)", "Gyroscope Y (deg/s)", "Gyroscope Z (deg/s)", "Accelerometer X (g)",
          "Accelerometer Y (g)", "Accelerometer Z (g)", "Magnetometer X (uT)", "Magnetometer Y (uT)",
          "Magnetometer Z (uT)"]


@pytest.mark.parametrize("header, expect", [
    (FUSION, dict(t="Time (s)", gyro_unit="deg/s", accel_unit="g", mag_unit="uT", time_scale=1.0)),
    ("timestamp [ms],accel_x [m/s^2],accel_y [m/s^2],accel_z [m/s^2],gyro_x [rad/s],gyro_y [rad/s],gyro_z [rad/s]"
     .split(","), dict(t="timestamp [ms]", time_scale=1e-3, accel=("accel_x [m/s^2]", "accel_y [m/s^2]",
                                                                   "accel_z [m/s^2]"), mag=())),
    ("time,AccX,AccY,AccZ,GyrX,GyrY,GyrZ,MagX,MagY,MagZ".split(","),
     dict(gyro=("GyrX", "GyrY", "GyrZ"), mag=("MagX", "MagY", "MagZ"), gyro_unit="rad/s")),
])
def test_worded_headers_by_hand(header, expect):
    m = mapping_from_header(header)
    assert m is not None
    for key, value in expect.items():
        assert getattr(m, key) == value, key
    assert m.body_frame == "sensor"


@pytest.mark.parametrize("header", [
    FUSION[:3] + FUSION[4:],  # a gyro axis missing
    ["Time (s)", "Time (ms)"] + FUSION[1:7],  # two time columns
    ["Time (fortnights)"] + FUSION[1:7],  # a unit it does not know
    ["Time (s)", "Gyroscope X (deg/s)", "Gyroscope Y (rad/s)", "Gyroscope Z (deg/s)"] + FUSION[4:7],  # mixed units
    ["foo", "bar", "baz", "qux"],
])
def test_headers_it_cannot_read_are_not_guessed(header):
    assert mapping_from_header(header) is None


@pytest.fixture(scope="module")
def fusion_csv(tmp_path_factory) -> tuple[Path, Path]:
    """The sample flight (60 s) in imufusion's example layout and units, and in attlog's schema."""
    df = pd.read_csv(SAMPLE_CSV, comment="#").iloc[:12000]
    d = tmp_path_factory.mktemp("fusion")
    si = d / "si.csv"
    df.to_csv(si, index=False, na_rep="", float_format="%.17g")
    worded = pd.DataFrame({FUSION[0]: df.t})
    for i, c in enumerate(("gx", "gy", "gz")):
        worded[FUSION[1 + i]] = np.degrees(df[c])
    for i, c in enumerate(("ax", "ay", "az")):
        worded[FUSION[4 + i]] = df[c] / 9.80665
    for i, c in enumerate(("mx", "my", "mz")):
        worded[FUSION[7 + i]] = df[c]
    path = d / "sensor_data.csv"
    worded.to_csv(path, index=False, na_rep="", float_format="%.17g")
    return path, si


def test_a_worded_csv_is_a_csv_not_a_text_dump(fusion_csv):
    path, _ = fusion_csv
    assert sniff_format(path.read_bytes()[:65536]) == "csv"
    log = read_log(str(path))
    assert log.meta.extra["mapping"] == "header" and not log.report.skipped
    assert "warnings" not in log.meta.extra  # the units were read from the header: nothing to convert


def test_a_worded_csv_gives_the_schema_files_attitude(fusion_csv, tmp_path):
    path, si = fusion_csv
    outs = []
    for src in (path, si):
        out = tmp_path / f"{src.stem}.out.csv"
        r = CliRunner().invoke(app, ["run", str(src), "-o", str(out), "--no-plots", "-q"])
        assert r.exit_code == 0, r.output
        outs.append(read_attitude_table(out)[0])
    for name in ("q_w", "q_x", "q_y", "q_z"):
        np.testing.assert_allclose(outs[0][name], outs[1][name], atol=1e-6)


def test_an_unreadable_header_is_one_line_not_a_dump(tmp_path):
    p = tmp_path / "odd.csv"
    p.write_text("foo,bar,baz,qux,quux,corge,grault\n" + "0.01,0,0,0,0,0,-9.8\n" * 300)
    r = CliRunner().invoke(app, ["run", str(p), "-o", str(tmp_path / "o.csv"), "--no-plots"])
    assert r.exit_code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "header lacks required column(s)" in lines[0]
