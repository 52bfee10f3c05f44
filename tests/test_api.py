"""The Python API (attlog.run, from_arrays, from_dataframe, Estimate): the same columns, values,
summary and bytes as the command line, and units converted as told."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import attlog
from attlog.cli import app
from attlog.errors import ConfigError, LogFormatError
from attlog.io.tables.reader import read_attitude_table
from attlog.schema import COLUMNS, COLUMN_NAMES, CSV_DECIMALS

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
DUMP = SAMPLES / "flight.bin"
CSV = SAMPLES / "paper_flight.csv.gz"


@pytest.fixture(scope="module")
def sample_estimate() -> attlog.Estimate:
    return attlog.run(DUMP)


@pytest.fixture(scope="module")
def sample_frame() -> pd.DataFrame:
    return pd.read_csv(CSV, comment="#")


def test_to_dataframe_has_the_csv_columns_and_values(sample_estimate, tmp_path):
    df = sample_estimate.to_dataframe()
    out = tmp_path / "f.csv"
    r = CliRunner().invoke(app, ["run", str(DUMP), "-o", str(out), "--no-plots", "-q"])
    assert r.exit_code == 0, r.output
    cols, _ = read_attitude_table(out)
    assert list(df.columns) == list(cols) == list(COLUMN_NAMES)
    assert len(df) == len(cols["t"]) == len(sample_estimate.log.imu)
    for name in COLUMN_NAMES:
        # the CSV holds each value rounded to its column's decimal places, the frame every bit
        full = df[name].to_numpy(dtype=float)
        np.testing.assert_array_equal(np.round(full, CSV_DECIMALS[name]) if name in CSV_DECIMALS else full,
                                      cols[name], err_msg=name)
    units = {n: u for n, u, _ in COLUMNS}
    assert df.attrs["units"] == units
    assert df.attrs["units"]["bias_x_dps"] == "°/s"
    # the bias columns are in °/s: the EKF's rad/s times 180/π
    np.testing.assert_allclose(df["bias_z_dps"].to_numpy(), np.degrees(sample_estimate.result.bias_b[:, 2]))


def test_write_gives_the_bytes_of_the_command_line(sample_estimate, tmp_path):
    cli_out, api_out = tmp_path / "cli.csv", tmp_path / "api.csv"
    r = CliRunner().invoke(app, ["run", str(DUMP), "-o", str(cli_out), "--no-plots", "-q"])
    assert r.exit_code == 0, r.output
    assert sample_estimate.write(api_out) == [str(api_out)]
    assert api_out.read_bytes() == cli_out.read_bytes()


def test_summary_str_is_what_the_command_line_prints(sample_estimate, tmp_path):
    out = tmp_path / "f.csv"
    r = CliRunner().invoke(app, ["run", str(DUMP), "-o", str(out), "--no-plots"])
    assert r.exit_code == 0, r.output
    printed = r.stdout.strip().splitlines()
    assert printed[-1] == f"  wrote {out}"
    assert str(sample_estimate.summary).splitlines() == printed[:-1]
    assert sample_estimate.summary.samples == len(sample_estimate.log.imu) > 10000


def test_figures_are_the_two_run_figures(sample_estimate):
    import matplotlib.pyplot as plt

    fig5, fig6 = sample_estimate.figures()
    try:
        assert "Fig. 5" in fig5._suptitle.get_text() and "Fig. 6" in fig6._suptitle.get_text()
        labels = {line.get_label() for ax in fig5.axes for line in ax.get_lines()}
        assert {"gyro integration", "accel+mag", "EKF"} <= labels
    finally:
        plt.close(fig5)
        plt.close(fig6)


def test_dataframe_source_equals_the_csv_file(sample_frame):
    from_file = attlog.run(CSV)
    from_frame = attlog.run(sample_frame, declination_deg=-21.0)  # the file's world; a DataFrame has no metadata
    assert len(from_frame.log.mag) == len(from_file.log.mag) == 2400
    np.testing.assert_allclose(from_frame.result.q_nb, from_file.result.q_nb, atol=1e-12)
    assert str(from_frame.summary).startswith("<DataFrame>: 12001 IMU samples")


def test_from_arrays_converts_the_units_it_is_told(sample_frame):
    imu = sample_frame.dropna(subset=["gx"])
    mag = sample_frame.dropna(subset=["mx"])
    si = attlog.from_arrays(imu.t, imu[["gx", "gy", "gz"]], imu[["ax", "ay", "az"]],
                            mag[["mx", "my", "mz"]], mag.t)
    other = attlog.from_arrays(imu.t * 1000.0 + 5e6, np.degrees(imu[["gx", "gy", "gz"]]),
                               imu[["ax", "ay", "az"]] / 9.80665, mag[["mx", "my", "mz"]] * 10.0,
                               mag.t * 1000.0 + 5e6, units={"time": "ms", "gyro": "deg/s", "accel": "g", "mag": "mG"})
    np.testing.assert_allclose(other.imu.t, si.imu.t, atol=1e-9)
    np.testing.assert_allclose(other.imu.omega_b, si.imu.omega_b, rtol=1e-12)
    np.testing.assert_allclose(other.imu.f_b, si.imu.f_b, rtol=1e-12)
    np.testing.assert_allclose(other.mag.m_b, si.mag.m_b, rtol=1e-12)
    assert other.meta.extra["t_first_s"] == pytest.approx(5000.0)
    a, b = attlog.run(si), attlog.run(other)
    np.testing.assert_allclose(a.result.q_nb, b.result.q_nb, atol=1e-6)


def test_from_arrays_magnetometer_on_the_imu_times():
    t = np.arange(200) * 0.01
    gyro = np.zeros((200, 3))
    accel = np.tile([0.0, 0.0, -9.80665], (200, 1))
    mag = np.tile([20.0, 0.0, 40.0], (200, 1))
    log = attlog.from_arrays(t + 3.0, gyro, accel, mag)
    np.testing.assert_array_equal(log.mag.t, log.imu.t)
    assert log.imu.t[0] == 0.0
    est = attlog.run(log)
    # level, still, field along +x north with a downward dip: roll = pitch = yaw = 0
    df = est.to_dataframe()
    np.testing.assert_allclose(df[["roll_deg", "pitch_deg", "yaw_deg"]].iloc[-1], 0.0, atol=1e-6)


def test_settings_layer_over_the_config():
    t = np.arange(200) * 0.01
    log = attlog.from_arrays(t, np.zeros((200, 3)), np.tile([0.0, 0.0, -9.80665], (200, 1)),
                             np.tile([20.0, 0.0, 40.0], (200, 1)))
    est = attlog.run(log, declination_deg=-21.0)
    assert est.config.declination_deg == -21.0
    # magnetic north is 21° west of true north: a board facing magnetic north heads 339° (−21°)
    assert est.to_dataframe()["yaw_deg"].iloc[-1] == pytest.approx(-21.0, abs=1e-6)
    assert attlog.run(log, preset="paper").config.measurement_model == "quaternion"


@pytest.mark.parametrize("call, error, text", [
    (lambda: attlog.from_arrays([0.0, 0.02, 0.01], np.zeros((3, 3)), np.zeros((3, 3))), LogFormatError,
     "strictly increasing"),
    (lambda: attlog.from_arrays([0.0, 0.01], np.zeros((2, 3)), np.zeros((2, 3)), units={"gyro": "rpm"}),
     ConfigError, "unknown gyro unit 'rpm'"),
    (lambda: attlog.from_arrays([0.0, 0.01], np.zeros((2, 3)), np.zeros((2, 2))), LogFormatError, "shape"),
    (lambda: attlog.from_dataframe(pd.DataFrame({"t": [0.0], "gx": [0.0]})), LogFormatError, "gy"),
    (lambda: attlog.run(pd.DataFrame({"t": [0.0]}), preset="fast"), ConfigError, "unknown preset"),
    (lambda: attlog.run(12), TypeError, "path, an ImuLog or a pandas DataFrame"),
])
def test_bad_api_input_is_one_clear_error(call, error, text):
    with pytest.raises(error, match=text):
        call()


def test_readme_python_example_runs(tmp_path, sample_frame, monkeypatch):
    """The README's Python block, run as written from a copy of the project's sample logs."""
    import re
    import shutil

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    block = re.search(r"### From Python.*?```python\n(.*?)```", readme, re.S).group(1)
    shutil.copytree(SAMPLES, tmp_path / "sample_logs")
    shutil.copy(Path(__file__).resolve().parents[1] / "docs" / "config-example.toml", tmp_path / "my_filter.toml")
    monkeypatch.chdir(tmp_path)
    imu, mag = sample_frame.dropna(subset=["gx"]), sample_frame.dropna(subset=["mx"])
    names = dict(t=imu.t.to_numpy(), gyro=np.degrees(imu[["gx", "gy", "gz"]].to_numpy()),
                 accel=imu[["ax", "ay", "az"]].to_numpy() / 9.80665, mag=mag[["mx", "my", "mz"]].to_numpy(),
                 mag_t=mag.t.to_numpy(), print=lambda *a: None)
    exec(compile(block, "README.md", "exec"), names)
    assert list(names["df"].columns) == list(COLUMN_NAMES)
    assert (tmp_path / "out" / "flight.parquet").stat().st_size > 0
    assert (tmp_path / "out" / "flight_attitude.png").stat().st_size > 0
    est = names["est"]
    assert est.config.measurement_model == "decoupled" and len(est.result) == 12001
