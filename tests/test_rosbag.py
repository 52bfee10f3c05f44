"""ROS bags (attlog.io.rosbag): rosbag2 .db3 and ROS 1 .bag files written here with rosbags'
writers (sensor_msgs Imu + MagneticField of known values), read back exactly in attlog's
frames (FLU/ENU → FRD/NED, tesla → µT), topics chosen as for MCAP, damaged files refused in one
line, and the CLI."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from attlog.cli import app  # noqa: E402
from attlog.errors import LogFormatError  # noqa: E402
from attlog.io.formats import detect  # noqa: E402
from attlog.io.readers import read_log  # noqa: E402

runner = CliRunner()
N_IMU, N_MAG = 400, 100
T0_NS = 1_700_000_000_000_000_000


def _write_bag(path: Path, ros1: bool, *, imu_topics=("/imu/data",), seed: int = 1) -> dict:
    """IMU at 100 Hz on each of imu_topics, magnetometer at 25 Hz on /imu/mag; header stamps 2 ms
    before the bag's receive times. FLU body, ENU world: the vehicle level at rest facing east."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    Imu, Mag = T["sensor_msgs/msg/Imu"], T["sensor_msgs/msg/MagneticField"]
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    rng = np.random.default_rng(seed)
    gyro = rng.normal(0, 0.01, (N_IMU, 3))
    acc = rng.normal(0, 0.05, (N_IMU, 3)) + [0, 0, 9.80665]  # FLU at rest: +g on z (up)
    field = rng.normal(0, 1e-7, (N_MAG, 3)) + [0.0, 20e-6, -40e-6]  # tesla, FLU facing east: north is +y (left)
    t_imu = T0_NS + np.arange(N_IMU, dtype=np.int64) * 10_000_000
    t_mag = T0_NS + 3_000_000 + np.arange(N_MAG, dtype=np.int64) * 40_000_000

    def header(k: int, t: int, frame: str):
        stamp = Time(sec=int(t // 10**9), nanosec=int(t % 10**9))
        return Header(seq=k, stamp=stamp, frame_id=frame) if ros1 else Header(stamp=stamp, frame_id=frame)

    def ser(msg, typ):
        return ts.serialize_ros1(msg, typ) if ros1 else ts.serialize_cdr(msg, typ)

    writer = Writer1(path) if ros1 else Writer2(path, version=9)
    with writer as w:
        cons = [w.add_connection(t, Imu.__msgtype__, typestore=ts) for t in imu_topics]
        cm = w.add_connection("/imu/mag", Mag.__msgtype__, typestore=ts)
        events = [(int(t), "imu", k) for k, t in enumerate(t_imu)] + [(int(t), "mag", k) for k, t in enumerate(t_mag)]
        for t, kind, k in sorted(events):
            if kind == "imu":
                for j, c in enumerate(cons):
                    m = Imu(header=header(k, t - 2_000_000, "imu_link"), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                            orientation_covariance=np.zeros(9),
                            angular_velocity=V3(x=gyro[k, 0] + j, y=gyro[k, 1], z=gyro[k, 2]),
                            angular_velocity_covariance=np.zeros(9),
                            linear_acceleration=V3(x=acc[k, 0], y=acc[k, 1], z=acc[k, 2]),
                            linear_acceleration_covariance=np.zeros(9))
                    w.write(c, t, ser(m, Imu.__msgtype__))
            else:
                m = Mag(header=header(k, t - 2_000_000, "mag_link"),
                        magnetic_field=V3(x=field[k, 0], y=field[k, 1], z=field[k, 2]),
                        magnetic_field_covariance=np.zeros(9))
                w.write(cm, t, ser(m, Mag.__msgtype__))
    return {"gyro": gyro, "acc": acc, "field": field, "t_imu": t_imu, "t_mag": t_mag}


@pytest.fixture(scope="module", params=["rosbag2", "rosbag1"])
def bag(request, tmp_path_factory):
    d = tmp_path_factory.mktemp(request.param)
    ros1 = request.param == "rosbag1"
    target = d / ("flight.bag" if ros1 else "flight")
    w = _write_bag(target, ros1)
    path = target if ros1 else next(target.glob("*.db3"))
    return request.param, path, w


FLU_TO_FRD = np.array([1.0, -1.0, -1.0])


def test_detected_by_content(bag):
    kind, path, _ = bag
    assert detect(path.read_bytes()[:65536]) == kind


def test_round_trip_in_attlog_frames(bag):
    kind, path, w = bag
    log = read_log(str(path))
    assert log.meta.format == kind and log.meta.extra["imu_topic"] == "/imu/data"
    assert log.meta.extra["mag_topic"] == "/imu/mag" and log.meta.extra["frame_id"] == "imu_link"
    t0 = int(w["t_imu"][0]) - 2_000_000  # the first header stamp
    assert log.meta.t0_utc_ns == t0
    np.testing.assert_array_equal(log.imu.t, (w["t_imu"] - 2_000_000 - t0) / 1e9)
    np.testing.assert_array_equal(log.imu.omega_b, w["gyro"] * FLU_TO_FRD)
    np.testing.assert_array_equal(log.imu.f_b, w["acc"] * FLU_TO_FRD)  # at rest: −g on FRD z
    np.testing.assert_array_equal(log.mag.t, (w["t_mag"] - 2_000_000 - t0) / 1e9)
    np.testing.assert_array_equal(log.mag.m_b, w["field"] * FLU_TO_FRD * 1e6)  # tesla → µT
    # orientation identity in ENU/FLU: facing east, level: yaw +90° in NED (q and −q are one attitude)
    q = log.reference.q_nb
    h = np.sqrt(0.5)
    np.testing.assert_allclose(np.abs(q), np.tile([h, 0, 0, h], (N_IMU, 1)), atol=1e-15)
    assert np.all(q[:, 0] * q[:, 3] > 0)
    assert log.report.skipped == {} and log.report.counts.get("imu messages (fast CDR path)") == N_IMU


def test_bag_receive_time(bag):
    kind, path, w = bag
    log = read_log(str(path), time="log", mag_topic="")
    assert log.mag is None and log.meta.t0_utc_ns == int(w["t_imu"][0])
    np.testing.assert_array_equal(log.imu.t, (w["t_imu"] - w["t_imu"][0]) / 1e9)


def test_topics_chosen_as_for_mcap(tmp_path):
    for ros1 in (False, True):
        target = tmp_path / ("two.bag" if ros1 else "two")
        w = _write_bag(target, ros1, imu_topics=("/imu/a", "/imu/b"))
        path = target if ros1 else next(target.glob("*.db3"))
        with pytest.raises(LogFormatError, match=r"several IMU channels \(/imu/a, /imu/b\): choose one with imu_topic"):
            read_log(str(path))
        log = read_log(str(path), imu_topic="/imu/b")
        np.testing.assert_array_equal(log.imu.omega_b[:, 0], w["gyro"][:, 0] + 1)
        with pytest.raises(LogFormatError, match=r"no topic '/nope'; topics found: /imu/a"):
            read_log(str(path), imu_topic="/nope")
        with pytest.raises(LogFormatError, match=r"topic /imu/mag carries sensor_msgs/msg/MagneticField, not IMU"):
            read_log(str(path), imu_topic="/imu/mag")


def _one_line_error(r, needle: str) -> None:
    assert r.exit_code == 1, r.output
    assert r.stderr.startswith("attlog: error:") and r.stderr.count("\n") == 1 and "Traceback" not in r.output
    assert needle in r.stderr, r.stderr


def test_cli_run_info_and_damage(bag, tmp_path):
    kind, path, _ = bag
    out = tmp_path / "o.csv"
    r = runner.invoke(app, ["run", str(path), "-o", str(out), "--no-plots", "-q"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["compare", str(out), "--json"])  # against the IMU orientation (ref_* columns)
    assert r.exit_code == 0, r.output
    got = json.loads(r.stdout)
    assert got["heading"]["rmse"] < 1.0 and got["inclination"]["rmse"] < 1.0, got  # facing east, level
    r = runner.invoke(app, ["info", str(path)])
    assert r.exit_code == 0, r.output
    assert f"  {kind:<9} 2 topics, 500 messages" in r.stdout and "/imu/data  sensor_msgs/msg/Imu  400 msgs" in r.stdout
    data = path.read_bytes()
    cut = tmp_path / ("cut.bag" if kind == "rosbag1" else "cut.db3")
    cut.write_bytes(data[: len(data) // 2])
    r = runner.invoke(app, ["run", str(cut), "-o", str(tmp_path / "c.csv"), "--no-plots"])
    _one_line_error(r, "ROS 1 bag" if kind == "rosbag1" else "rosbag2")


def test_stdin_is_spooled(bag, tmp_path):
    kind, path, w = bag
    r = runner.invoke(app, ["convert", "-", "-o", str(tmp_path / "s.csv")], input=path.read_bytes())
    assert r.exit_code == 0, r.output
    back = read_log(str(tmp_path / "s.csv"))
    np.testing.assert_allclose(back.imu.omega_b, w["gyro"] * FLU_TO_FRD, rtol=0, atol=1e-15)


def test_a_db3_under_another_name(tmp_path):
    target = tmp_path / "b"
    w = _write_bag(target, False)
    other = tmp_path / "recording.sqlite"
    shutil.copy(next(target.glob("*.db3")), other)
    np.testing.assert_array_equal(read_log(str(other)).imu.omega_b, w["gyro"] * FLU_TO_FRD)
