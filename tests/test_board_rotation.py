"""--board-rotation and --mapping (attlog.io.board_rotation, read_log's mapping path, the CLI):
hand-derived rotations, a board mounted upside down, a CSV of any layout from the command line."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from attlog.cli import app
from attlog.conventions import STANDARD_GRAVITY as G
from attlog.errors import ConfigError
from attlog.io.board_rotation import board_rotation_matrix, parse_board_rotation, rotate_log
from attlog.io.readers import read_log
from attlog.pipeline.sources import open_source

SAMPLE = Path(__file__).resolve().parent.parent / "sample_logs" / "flight.bin"
YAW_90 = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # sensor x lies along body y (right): column 0 = (0, 1, 0)
ROLL_180 = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]  # sensor y along body −y, sensor z along body −z
# roll 180° then yaw 90°: Rz(90)·Rx(180) = (x, y, z) → (y, x, −z), ArduPilot's rotate() for ROLL_180_YAW_90
ROLL_180_YAW_90 = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]


@pytest.mark.parametrize("spec,matrix", [
    ("roll=180", ROLL_180), ("ROLL_180", ROLL_180), ("yaw=90", YAW_90), ("YAW_90", YAW_90),
    ("roll=180,yaw=90", ROLL_180_YAW_90), ("yaw=90, roll=180", ROLL_180_YAW_90), ("ROLL_180_YAW_90", ROLL_180_YAW_90),
    ("PITCH_180_YAW_270", ROLL_180_YAW_90),  # ArduPilot treats the two names as one rotation
    ("pitch=90", [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]),  # Ry(90°): sensor z (down) lies along body x (forward)
])
def test_rotation_matrices_by_hand(spec, matrix):
    np.testing.assert_array_equal(board_rotation_matrix(spec), np.array(matrix, dtype=float))


def test_pitch_90_moves_sensor_down_axis_to_body_forward():
    c = board_rotation_matrix("pitch=90")
    assert (c @ [0, 0, 1]).tolist() == [1, 0, 0]  # what the sensor calls down is the body's forward


@pytest.mark.parametrize("spec", [None, "", "none", "NONE", "roll=0", (0, 0, 0)])
def test_no_rotation(spec):
    assert parse_board_rotation(spec) is None and board_rotation_matrix(spec) is None


@pytest.mark.parametrize("spec", ["roll=abc", "spin=90", "ROLL_X", "roll=180,roll=90", "roll", "ROLL_180_ROLL_90",
                                  "roll=inf", (1, 2)])
def test_bad_specs_are_one_line(spec):
    with pytest.raises(ConfigError) as e:
        parse_board_rotation(spec)
    assert "\n" not in str(e.value)


# --------------------------------------------------------------------------------------------
# A board mounted upside down
# --------------------------------------------------------------------------------------------

M_NED = np.array([20.0, 0.0, 40.0])  # µT, a field north and down


def _upside_down_csv(path: Path, n: int = 3000) -> Path:
    """A still board at rest, level, heading north, mounted upside down (roll 180°): in its own
    axes the specific force is +g on z (pointing up = the sensor's +z) and the field is
    diag(1, −1, −1)·m_n."""
    rng = np.random.default_rng(3)
    t = np.arange(n) * 0.01
    gyro = rng.normal(0, 1e-3, (n, 3))
    accel = np.array([0.0, 0.0, G]) + rng.normal(0, 0.02, (n, 3))
    mag = M_NED * [1, -1, -1] + rng.normal(0, 0.2, (n, 3))
    df = pd.DataFrame(np.column_stack([t, gyro, accel, mag]),
                      columns=["t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"])
    df.to_csv(path, index=False)
    return path


def test_upside_down_board_reads_level_after_roll_180(tmp_path):
    p = _upside_down_csv(tmp_path / "upside.csv")
    raw = read_log(str(p))
    log = read_log(str(p), board_rotation="roll=180")
    np.testing.assert_array_equal(log.imu.f_b, raw.imu.f_b * [1, -1, -1])  # exact: a sign change
    assert abs(log.imu.f_b[:, 2].mean() + G) < 0.01 and abs(log.imu.f_b[:, :2].mean()) < 0.01  # −g on z: FRD at rest
    np.testing.assert_allclose(log.mag.m_b.mean(axis=0), M_NED, atol=0.05)
    assert log.meta.extra["board_rotation_deg"] == [180.0, 0.0, 0.0]
    for spec in ("ROLL_180", (180, 0, 0)):
        np.testing.assert_array_equal(read_log(str(p), board_rotation=spec).imu.f_b, log.imu.f_b)
    out = tmp_path / "att.csv"
    res = CliRunner().invoke(app, ["run", str(p), "-o", str(out), "--board-rotation", "roll=180", "--no-plots", "-q"])
    assert res.exit_code == 0, res.output
    att = pd.read_csv(out, comment="#").iloc[-100:]
    for col in ("roll_deg", "pitch_deg", "yaw_deg"):
        assert att[col].abs().max() < 1.0, col  # level, heading north
    # without the rotation the same log is a board on its back
    res = CliRunner().invoke(app, ["run", str(p), "-o", str(out), "--no-plots", "-q"])
    assert res.exit_code == 0, res.output
    assert (pd.read_csv(out, comment="#")["roll_deg"].abs().iloc[-100:] > 179).all()


def test_reference_turns_with_the_board(tmp_path):
    from attlog.types import AttitudeTrack

    log = read_log(str(_upside_down_csv(tmp_path / "u.csv", 300)))
    # the sensor frame's attitude, upside down and heading north: q_ws = 180° about x
    ref = AttitudeTrack(log.imu.t, np.tile([0.0, 1.0, 0.0, 0.0], (len(log.imu), 1)), "reference")
    from dataclasses import replace

    out = rotate_log(replace(log, reference=ref), "roll=180")
    q = out.reference.q_nb * np.sign(out.reference.q_nb[:, :1])
    np.testing.assert_allclose(q, np.tile([1.0, 0, 0, 0], (len(q), 1)), atol=1e-15)  # the body is level


def test_streamed_dump_turns_as_the_log_read_whole():
    whole = read_log(str(SAMPLE), board_rotation="ROLL_180_YAW_90")
    src = open_source(str(SAMPLE), {"board_rotation": "ROLL_180_YAW_90"}, in_memory_bytes=0, chunk_samples=4000)
    try:
        assert type(src).__name__ == "SerialFileSource"
        gyro = np.concatenate([c.imu.omega_b for c in src.chunks()])
        accel = np.concatenate([c.imu.f_b for c in src.chunks()])
        assert src.meta.extra["board_rotation_deg"] == [180.0, 0.0, 90.0]
    finally:
        src.close()
    np.testing.assert_array_equal(gyro, whole.imu.omega_b)
    np.testing.assert_array_equal(accel, whole.imu.f_b)
    raw = read_log(str(SAMPLE))
    np.testing.assert_array_equal(whole.imu.f_b, raw.imu.f_b[:, [1, 0, 2]] * [1, 1, -1])  # (y, x, −z)


# --------------------------------------------------------------------------------------------
# --mapping
# --------------------------------------------------------------------------------------------


def _custom_csv(tmp_path: Path, n: int = 3000) -> tuple[Path, Path]:
    """A logger's own layout: µs, deg/s, g, nT, upside down; and its mapping file."""
    rng = np.random.default_rng(4)
    t_us = 5_000_000 + np.arange(n) * 10_000
    gyro_dps = rng.normal(0, 0.05, (n, 3))
    accel_g = np.array([0.0, 0.0, 1.0]) + rng.normal(0, 0.002, (n, 3))
    mag_nt = (M_NED * [1, -1, -1]) * 1000 + rng.normal(0, 100, (n, 3))
    df = pd.DataFrame({"time_us": t_us, "gyr_x": gyro_dps[:, 0], "gyr_y": gyro_dps[:, 1], "gyr_z": gyro_dps[:, 2],
                       "acc_x": accel_g[:, 0], "acc_y": accel_g[:, 1], "acc_z": accel_g[:, 2],
                       "mag_x": mag_nt[:, 0], "mag_y": mag_nt[:, 1], "mag_z": mag_nt[:, 2]})
    csv = tmp_path / "logger.csv"
    df.to_csv(csv, index=False)
    mapping = tmp_path / "logger.toml"
    mapping.write_text('t = "time_us"\ntime_scale = 1e-6\ngyro = ["gyr_x", "gyr_y", "gyr_z"]\n'
                       'accel = ["acc_x", "acc_y", "acc_z"]\nmag = ["mag_x", "mag_y", "mag_z"]\n'
                       'gyro_unit = "deg/s"\naccel_unit = "g"\nmag_unit = "nT"\n')
    return csv, mapping


def test_mapping_from_the_command_line(tmp_path):
    csv, mapping = _custom_csv(tmp_path)
    runner = CliRunner()
    res = runner.invoke(app, ["info", str(csv), "--mapping", str(mapping), "--json"])
    assert res.exit_code == 0, res.output
    assert '"samples": 3000' in res.stdout
    # convert: the default schema in SI units, turned by the board rotation
    out = tmp_path / "si.csv"
    res = runner.invoke(app, ["convert", str(csv), "-o", str(out), "--mapping", str(mapping), "--board-rotation", "ROLL_180"])
    assert res.exit_code == 0, res.output
    src = pd.read_csv(csv)
    got = pd.read_csv(out, comment="#")
    np.testing.assert_allclose(got["t"] - got["t"][0], (src["time_us"] - src["time_us"][0]) * 1e-6, atol=1e-9)
    np.testing.assert_allclose(got["gx"], np.radians(src["gyr_x"]), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got["gy"], -np.radians(src["gyr_y"]), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got["az"], -src["acc_z"] * 9.80665, rtol=1e-9)
    np.testing.assert_allclose(got["mz"], -src["mag_z"] / 1000, rtol=1e-9)
    # run: level and north, as the upside-down board above
    att = tmp_path / "att.csv"
    res = runner.invoke(app, ["run", str(csv), "-o", str(att), "--mapping", str(mapping), "--board-rotation", "roll=180",
                              "--no-plots", "-q"])
    assert res.exit_code == 0, res.output
    tail = pd.read_csv(att, comment="#").iloc[-100:]
    assert tail[["roll_deg", "pitch_deg", "yaw_deg"]].abs().max().max() < 1.0
    # and the Python API under the CLI
    log = read_log(str(csv), mapping=str(mapping), board_rotation="roll=180")
    assert abs(log.imu.f_b[:, 2].mean() + G) < 0.01


def _one_line_error(res, code, text):
    assert res.exit_code == code, res.output
    assert text in res.stderr and "Traceback" not in res.output
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_bad_mapping_and_rotation_are_one_line(tmp_path):
    csv, mapping = _custom_csv(tmp_path, 300)
    runner = CliRunner()
    _one_line_error(runner.invoke(app, ["run", str(csv), "--board-rotation", "spin=90", "--no-plots"]), 2,
                    "--board-rotation")
    _one_line_error(runner.invoke(app, ["info", str(csv), "--board-rotation", "ROLL_X"]), 2, "--board-rotation")
    _one_line_error(runner.invoke(app, ["info", str(csv), "--mapping", str(tmp_path / "none.toml")]), 1, "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('gyro_unit = "furlongs"\n')
    _one_line_error(runner.invoke(app, ["info", str(csv), "--mapping", str(bad)]), 1, "gyro_unit")
    _one_line_error(runner.invoke(app, ["info", str(SAMPLE), "--mapping", str(mapping)]), 1, "CSV input only")
    odd = tmp_path / "odd.csv"
    odd.write_text("foo,bar,baz\n1,2,3\n2,3,4\n")
    res = runner.invoke(app, ["convert", str(odd), "-o", str(tmp_path / "x.csv"), "--mapping", str(mapping)])
    _one_line_error(res, 1, "odd.csv")
    assert not (tmp_path / "x.csv").exists()
