"""The flight-controller and ROS logs' onboard attitude drawn in the Fig. 5 figure as a fourth
source (Estimate.drawn_reference), and the board rotation their parameters record
(AHRS_ORIENTATION, SENS_BOARD_ROT) reported by `attlog info`."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_dataflash import DataFlashWriter, make_log
from test_tlog import make_tlog
from typer.testing import CliRunner

import attlog
from attlog.cli import app
from attlog.io.readers import read_log

runner = CliRunner()
SOURCES = ["gyro integration", "accel+mag", "EKF", "reference"]


def _drawn(est, yaw_deg: float | None = None, samples: int | None = None) -> None:
    """Fig. 5 has the four sources on each of its roll, pitch and yaw axes; the reference line is
    the log's reference (its samples; its yaw, when given)."""
    import matplotlib.pyplot as plt

    assert est.drawn_reference is est.log.reference and est.log.reference is not None
    fig5, fig6 = est.figures()
    try:
        assert [ax.get_ylabel()[:3] for ax in fig5.axes] == ["rol", "pit", "yaw"]
        for ax in fig5.axes:
            assert [line.get_label() for line in ax.get_lines()] == SOURCES
        ref = fig5.axes[2].get_lines()[3]
        assert len(ref.get_xdata()) == (samples or len(est.log.reference))
        np.testing.assert_array_equal(ref.get_xdata(), est.log.reference.t)
        if yaw_deg is not None:
            np.testing.assert_allclose(ref.get_ydata(), yaw_deg, rtol=0, atol=1e-9)
    finally:
        plt.close(fig5)
        plt.close(fig6)


def test_dataflash_att_is_drawn(tmp_path):
    path = tmp_path / "f.bin"
    w = make_log(path, seconds=10.0, yaw_deg=30.0)
    _drawn(attlog.run(str(path)), yaw_deg=30.0, samples=len(w["t_att"]))


def test_tlog_attitude_is_drawn(tmp_path):
    path = tmp_path / "f.tlog"
    w = make_tlog(path, n=1000)
    yaw = np.degrees(np.float32(w["att"][:, 3]).astype(np.float64))
    est = attlog.run(str(path))
    _drawn(est, samples=len(w["att"]))
    import matplotlib.pyplot as plt

    fig5, fig6 = est.figures()
    try:
        np.testing.assert_allclose(fig5.axes[2].get_lines()[3].get_ydata(), yaw, rtol=0, atol=1e-9)
    finally:
        plt.close(fig5)
        plt.close(fig6)


def test_rosbag_orientation_is_drawn(tmp_path):
    pytest.importorskip("rosbags")
    from test_rosbag import N_IMU, _write_bag

    _write_bag(tmp_path / "b.bag", True)
    _drawn(attlog.run(str(tmp_path / "b.bag")), yaw_deg=90.0, samples=N_IMU)  # facing east in ENU


def test_ulog_vehicle_attitude_is_drawn_and_board_rotation_reported(shared_data):
    pyulog = pytest.importorskip("pyulog")
    path = shared_data / "px4-ulog" / "sample_log_small.ulg"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    _drawn(attlog.run(str(path)))
    rot = pyulog.ULog(str(path), []).initial_parameters["SENS_BOARD_ROT"]
    r = runner.invoke(app, ["info", str(path), "--json"])
    assert r.exit_code == 0, r.output
    got = json.loads(r.stdout)["ulog"]["board_rotation"]
    assert got == {"parameter": "SENS_BOARD_ROT", "value": rot, "name": "YAW_180", "applied_by_autopilot": True}
    assert rot == 4  # this log's board is mounted turned 180° about z (PX4: 4 = "Yaw 180°")
    r = runner.invoke(app, ["info", str(path)])
    assert "board rotation SENS_BOARD_ROT=4 (YAW_180): applied by the autopilot" in r.stdout


@pytest.mark.parametrize("value, name", [(0.0, "NONE"), (10.0, "ROLL_180_YAW_90"), (12.0, "PITCH_180"),
                                         (100.0, "CUSTOM"), (77.0, "unknown")])
def test_dataflash_ahrs_orientation_reported(tmp_path, value, name):
    w = DataFlashWriter()
    w.fmt("PARM", 64, "QNf", "TimeUS,Name,Value")
    w.fmt("IMU", 65, "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    w.msg("PARM", 1, b"AHRS_ORIENTATION", value)
    for k in range(100):
        w.msg("IMU", 1000 + 2500 * k, 0, 0.0, 0.0, 0.0, 0.0, 0.0, -9.8)
    f = Path(tmp_path) / "o.bin"
    f.write_bytes(bytes(w.out))
    r = runner.invoke(app, ["info", str(f), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)["dataflash"]["board_rotation"]
    assert d == {"parameter": "AHRS_ORIENTATION", "value": value, "name": name, "applied_by_autopilot": True}
    r = runner.invoke(app, ["info", str(f)])
    assert f"board rotation AHRS_ORIENTATION={value:g} ({name})" in r.stdout
    log = read_log(str(f))
    assert log.meta.extra["board_rotation"]["name"] == name
    assert any("AHRS_ORIENTATION" in s for s in log.meta.extra["warnings"]) == (value != 0)
