"""A run's .mcap as a ROS 2 bag (attlog.io.mcap.ros2_result, docs/mcap.md): the CDR layouts
against mcap_ros2's encoder, the ENU/FLU attitude against hand-derived cases, and whole runs
read back with rosbags and mcap_ros2 against the CSV and Parquet outputs of the same run."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.reader import read_ros2_messages
from typer.testing import CliRunner

from attlog.cli import app
from attlog.conventions import Q_ENU_NED, Q_FRD_FLU
from attlog.errors import AttlogError
from attlog.geometry.euler import euler_to_quat
from attlog.geometry.quaternion import quat_conj, quat_multiply, quat_to_dcm
from attlog.io.convert import convert
from attlog.io.mcap import ros2_result as rr
from attlog.io.mcap import ros_cdr
from attlog.pipeline import run

SAMPLE = Path(__file__).resolve().parent.parent / "sample_logs" / "flight.bin"
ROS_TOPICS = {"/tf": "tf2_msgs/msg/TFMessage", "/tf_static": "tf2_msgs/msg/TFMessage",
              "/attlog/imu": "sensor_msgs/msg/Imu", "/attlog/gyro_bias": "geometry_msgs/msg/Vector3Stamped",
              "/attlog/gyro_scale": "geometry_msgs/msg/Vector3Stamped"}


# --------------------------------------------------------------------------------------------
# Layouts and frames
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("parent,child", [("map", "base_link"), ("", "x"), ("ned", "base_link_frd"), ("ü", "abcdefg")])
def test_tf_layout_bytes_equal_mcap_ros2(parent, child):
    rng = np.random.default_rng(1)
    q = rng.normal(size=(5, 4))
    sec = rng.integers(0, 2**31 - 1, 5)
    nsec = rng.integers(0, 10**9, 5)
    rows = rr.tf_layout(parent, child).encode(5, {"sec": sec, "nanosec": nsec, "count": 1, "rotation": q})
    enc = serialize_dynamic(rr.TF_SCHEMA, rr.TF_MSGDEF)[rr.TF_SCHEMA]
    for i in range(5):
        msg = {"transforms": [{"header": {"stamp": {"sec": int(sec[i]), "nanosec": int(nsec[i])}, "frame_id": parent},
                               "child_frame_id": child,
                               "transform": {"translation": {"x": 0.0, "y": 0.0, "z": 0.0},
                                             "rotation": dict(zip("xyzw", map(float, q[i])))}}]}
        assert rows[i].tobytes() == bytes(enc(msg))


@pytest.mark.parametrize("frame_id", ["base_link", "", "abc", "日本"])
def test_vector3_stamped_layout_bytes_equal_mcap_ros2(frame_id):
    v = np.array([[1.5, -2.25, np.nan], [0.0, -0.0, 1e-300]])
    rows = rr.vector3_stamped_layout(frame_id).encode(2, {"sec": [1, 2], "nanosec": [3, 999_999_999], "vector": v})
    enc = serialize_dynamic(rr.VECTOR3_STAMPED_SCHEMA, rr.VECTOR3_STAMPED_MSGDEF)[rr.VECTOR3_STAMPED_SCHEMA]
    for i, (s, ns) in enumerate([(1, 3), (2, 999_999_999)]):
        msg = {"header": {"stamp": {"sec": s, "nanosec": ns}, "frame_id": frame_id},
               "vector": dict(zip("xyz", map(float, v[i])))}
        assert rows[i].tobytes() == bytes(enc(msg))


def _columns(c):  # a rotation matrix from its columns
    return np.array(c, dtype=float).T


@pytest.mark.parametrize("roll,pitch,yaw,axes", [
    # level, nose north: body x (north) is ENU +y, body left (west) is ENU −x, body up is ENU +z
    (0, 0, 0, [(0, 1, 0), (-1, 0, 0), (0, 0, 1)]),
    # level, nose east: FLU body axes coincide with ENU
    (0, 0, 90, [(1, 0, 0), (0, 1, 0), (0, 0, 1)]),
    # nose north, 30° up: body x = (0, cos30, sin30), left still west, up tilted back to (0, −sin30, cos30)
    (0, 30, 0, [(0, math.cos(math.radians(30)), math.sin(math.radians(30))), (-1, 0, 0),
                (0, -math.sin(math.radians(30)), math.cos(math.radians(30)))]),
    # nose north, right wing 90° down (roll +90° in FRD): body left points up, body up points east
    (90, 0, 0, [(0, 1, 0), (0, 0, 1), (1, 0, 0)]),
])
def test_ros_quaternion_hand_cases(roll, pitch, yaw, axes):
    q_nb = euler_to_quat(np.radians([[roll, pitch, yaw]]))
    q = rr.ros_quaternion(q_nb)
    assert q[0, 0] >= 0
    np.testing.assert_allclose(quat_to_dcm(q[0]), _columns(axes), atol=1e-12)


def test_ros_quaternion_relative_start_frame():
    # attitude relative to the start: a yaw of +90° in FRD (nose to the right) is −90° about FLU z (up)
    q = rr.ros_quaternion(euler_to_quat(np.radians([[0, 0, 90]])), init_mode="relative")
    np.testing.assert_allclose(quat_to_dcm(q[0]), _columns([(0, -1, 0), (1, 0, 0), (0, 0, 1)]), atol=1e-12)


# --------------------------------------------------------------------------------------------
# A run written as a ROS 2 bag, read back
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("ros2")
    paths = {k: d / f"f.{k}" for k in ("mcap", "csv", "parquet")}
    for p in paths.values():
        run(str(SAMPLE), str(p), None, chunk_samples=5000)  # the .mcap streamed in three chunks
    return paths


def _rosbags(path):
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([path]) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, r.deserialize(raw, c.msgtype)))
    return types, out


def _stamp_ns(msg):
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def _back_to_q_nb(xyzw):
    """q_nb from ROS orientations: q_NED_ENU ⊗ q_ENU_FLU ⊗ q_FLU_FRD, w ≥ 0."""
    q = np.asarray(xyzw)[:, [3, 0, 1, 2]]
    q = quat_multiply(quat_multiply(quat_conj(Q_ENU_NED), q), quat_conj(Q_FRD_FLU))
    return np.where(q[:, :1] < 0, -q, q)


def test_rosbags_reads_the_run_and_values_equal_the_tables(outputs):
    pytest.importorskip("rosbags")
    csv = pd.read_csv(outputs["csv"], comment="#")
    par = pq.read_table(outputs["parquet"]).to_pandas()
    n = len(csv)
    types, msgs = _rosbags(outputs["mcap"])
    assert types == ROS_TOPICS
    assert {k: len(v) for k, v in msgs.items()} == {"/tf": n, "/tf_static": 2, "/attlog/imu": n,
                                                   "/attlog/gyro_bias": n, "/attlog/gyro_scale": n}
    imu = [m for _, m in msgs["/attlog/imu"]]
    # times: the log's own clock, header.stamp = log time, steps as the table's t (µs in the CSV)
    stamps = np.array([_stamp_ns(m) for m in imu])
    assert [t for t, _ in msgs["/attlog/imu"]] == stamps.tolist()
    for topic in ("/attlog/gyro_bias", "/attlog/gyro_scale"):
        assert [_stamp_ns(m) for _, m in msgs[topic]] == stamps.tolist()
    assert [_stamp_ns(m.transforms[0]) for _, m in msgs["/tf"]] == stamps.tolist()
    np.testing.assert_allclose((stamps - stamps[0]) / 1e9, csv["t"] - csv["t"][0], atol=1e-6)
    np.testing.assert_array_equal(stamps - stamps[0], np.rint(par["t"].to_numpy() * 1e9).astype(np.int64)
                                  - np.int64(round(par["t"][0] * 1e9)))
    # orientation: back to NED/FRD it is the table's quaternion (CSV to its 1e-9 decimals, Parquet to 1e-15)
    q_ros = np.array([[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w] for m in imu])
    q_tf = np.array([[m.transforms[0].transform.rotation.x, m.transforms[0].transform.rotation.y,
                      m.transforms[0].transform.rotation.z, m.transforms[0].transform.rotation.w]
                     for _, m in msgs["/tf"]])
    np.testing.assert_array_equal(q_ros, q_tf)
    assert (q_ros[:, 3] >= 0).all()
    q_back = _back_to_q_nb(q_ros)
    cols = ["q_w", "q_x", "q_y", "q_z"]
    np.testing.assert_allclose(q_back, csv[cols].to_numpy(), atol=1.5e-9)
    np.testing.assert_allclose(q_back, par[cols].to_numpy(), atol=1e-15)
    # frames
    assert {(m.transforms[0].header.frame_id, m.transforms[0].child_frame_id) for _, m in msgs["/tf"]} == {("map", "base_link")}
    statics = {(m.transforms[0].header.frame_id, m.transforms[0].child_frame_id): m.transforms[0].transform.rotation
               for _, m in msgs["/tf_static"]}
    assert set(statics) == {("map", "ned"), ("base_link", "base_link_frd")}
    r = statics[("map", "ned")]  # ENU ← NED: 180° about (1, 1, 0)/√2
    np.testing.assert_allclose([r.w, r.x, r.y, r.z], [0, math.sqrt(0.5), math.sqrt(0.5), 0], atol=1e-15)
    r = statics[("base_link", "base_link_frd")]  # FLU ← FRD: 180° about x
    assert abs(abs(r.x) - 1) < 1e-15 and abs(r.w) < 1e-15
    assert {m.header.frame_id for m in imu} == {"base_link"}
    # covariance: diag(σ²) in rad², row-major, about x, y, z; no rates or accelerations given
    cov = np.array([m.orientation_covariance for m in imu])
    assert (cov[:, [1, 2, 3, 5, 6, 7]] == 0).all()
    sig = ["sigma_att_x_deg", "sigma_att_y_deg", "sigma_att_z_deg"]
    np.testing.assert_allclose(np.degrees(np.sqrt(cov[:, [0, 4, 8]])), csv[sig].to_numpy(), atol=6e-7)
    np.testing.assert_allclose(cov[:, [0, 4, 8]], np.radians(par[sig].to_numpy()) ** 2, rtol=1e-13)
    assert all(m.angular_velocity_covariance[0] == -1 and m.linear_acceleration_covariance[0] == -1 for m in imu)
    # gyro bias: rad/s on FLU axes (y and z turned round); scale factors per axis as they are
    b = np.array([[m.vector.x, m.vector.y, m.vector.z] for _, m in msgs["/attlog/gyro_bias"]])
    bias = ["bias_x_dps", "bias_y_dps", "bias_z_dps"]
    np.testing.assert_allclose(np.degrees(b) * [1, -1, -1], csv[bias].to_numpy(), atol=6e-7)
    np.testing.assert_allclose(b * [1, -1, -1], np.radians(par[bias].to_numpy()), rtol=1e-13, atol=1e-18)
    s = np.array([[m.vector.x, m.vector.y, m.vector.z] for _, m in msgs["/attlog/gyro_scale"]])
    scale = ["scale_x", "scale_y", "scale_z"]
    np.testing.assert_allclose(s, csv[scale].to_numpy(), atol=6e-10)
    np.testing.assert_array_equal(s, par[scale].to_numpy())


def test_mcap_ros2_decoder_reads_the_same(outputs):
    types, msgs = _rosbags(outputs["mcap"])
    with open(outputs["mcap"], "rb") as fh:
        r = make_reader(fh)
        assert r.get_header().profile == "ros2"
        summary = r.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        meta = {m.name: m.metadata for m in r.iter_metadata()}["attlog"]
    assert "REP 103" in meta["ros_frames"] and meta["input"] == str(SAMPLE)
    got: dict[str, list] = {}
    for m in read_ros2_messages(str(outputs["mcap"])):
        got.setdefault(m.channel.topic, []).append(m)
    assert {k: len(v) for k, v in got.items()} == {k: len(v) for k, v in msgs.items()}
    for a, (t, b) in zip(got["/attlog/imu"], msgs["/attlog/imu"]):
        assert a.log_time_ns == a.publish_time_ns == t
        assert [a.ros_msg.orientation.x, a.ros_msg.orientation.w] == [b.orientation.x, b.orientation.w]
        assert list(a.ros_msg.orientation_covariance) == list(b.orientation_covariance)
    for a, (_, b) in zip(got["/attlog/gyro_bias"], msgs["/attlog/gyro_bias"]):
        assert (a.ros_msg.vector.x, a.ros_msg.vector.y, a.ros_msg.vector.z) == (b.vector.x, b.vector.y, b.vector.z)


def _payloads(path):
    with open(path, "rb") as fh:
        return [(c.topic, m.log_time, m.sequence, m.data) for _, c, m in make_reader(fh).iter_messages(log_time_order=False)]


def test_streamed_bag_equals_the_one_written_whole(outputs, tmp_path):
    # --tune-free whole path: include_raw needs the whole estimate; without raw channels to copy
    # from a .bin input there are none, so the file must be the streamed one's messages
    from attlog.io.readers import read_log
    from attlog.pipeline import estimate, write_outputs

    est = estimate(read_log(str(SAMPLE)))
    out = write_outputs(est, tmp_path / "whole.mcap", str(SAMPLE))
    assert _payloads(out) == _payloads(outputs["mcap"])


def test_include_raw_copies_ros2_channels_in_time_order(tmp_path):
    src = tmp_path / "in.mcap"
    convert(str(SAMPLE), str(src))
    out = tmp_path / "out.mcap"
    res = CliRunner().invoke(app, ["run", str(src), "-o", str(out), "--include-raw", "--no-plots", "-q"])
    assert res.exit_code == 0, res.output
    got = _payloads(out)
    raw = [x for x in got if x[0] in ("/imu/data", "/imu/mag")]
    assert sorted(raw, key=lambda x: (x[0], x[1])) == sorted(_payloads(src), key=lambda x: (x[0], x[1]))
    from rosbags.highlevel import AnyReader

    with AnyReader([out]) as r:
        assert {c.topic: c.msgtype for c in r.connections} == ROS_TOPICS | {"/imu/data": ros_cdr.IMU_SCHEMA,
                                                                             "/imu/mag": ros_cdr.MAG_SCHEMA}
        times = [t for _, t, _ in r.messages()]
    assert len(times) == len(got) and times == sorted(times)
    ours = [t for topic, t, _, _ in got if topic == "/attlog/imu"]
    imu_in = [t for topic, t, _, _ in got if topic == "/imu/data"]
    assert ours == imu_in  # one estimate per IMU message, at its stamp


def test_include_raw_of_json_channels_is_refused_and_nothing_written(tmp_path):
    from test_mcap import _data, write_json

    src = write_json(tmp_path / "in.mcap", _data(300, 60))
    out = tmp_path / "out.mcap"
    out.write_bytes(b"old")
    res = CliRunner().invoke(app, ["run", str(src), "-o", str(out), "--include-raw", "--no-plots", "-q"])
    assert res.exit_code == 1 and "is json, not cdr" in res.stderr and "Traceback" not in res.output
    assert len(res.stderr.strip().splitlines()) == 1
    assert out.read_bytes() == b"old"
    res = CliRunner().invoke(app, ["run", str(src), "-o", str(out), "--include-raw", "--no-plots", "-q",
                                   "--mcap-profile", "foxglove"])
    assert res.exit_code == 0, res.output


def test_foxglove_profile_and_bad_profile(tmp_path):
    out = tmp_path / "fox.mcap"
    res = CliRunner().invoke(app, ["run", str(SAMPLE), "-o", str(out), "--mcap-profile", "foxglove", "--no-plots", "-q"])
    assert res.exit_code == 0, res.output
    with open(out, "rb") as fh:
        r = make_reader(fh)
        assert r.get_header().profile == ""
        assert {c.topic for c in r.get_summary().channels.values()} == {"/attlog/tf", "/attlog/tf_static",
                                                                          "/attlog/pose", "/attlog/state"}
    res = CliRunner().invoke(app, ["run", str(SAMPLE), "-o", str(tmp_path / "x.mcap"), "--mcap-profile", "ros1"])
    assert res.exit_code == 2 and "'ros1' is not one of ros2, foxglove" in res.stderr
    assert not (tmp_path / "x.mcap").exists()
    with pytest.raises(AttlogError, match="unknown MCAP profile"):
        run(str(SAMPLE), str(tmp_path / "y.mcap"), None, mcap_profile="ros1")


def test_relative_attitude_has_no_ned_frame(tmp_path):
    out = tmp_path / "rel.mcap"
    res = CliRunner().invoke(app, ["run", str(SAMPLE), "-o", str(out), "--init", "relative", "--no-plots", "-q"])
    assert res.exit_code == 0, res.output
    _, msgs = _rosbags(out)
    statics = [(m.transforms[0].header.frame_id, m.transforms[0].child_frame_id) for _, m in msgs["/tf_static"]]
    assert statics == [("base_link", "base_link_frd")]
    first = msgs["/tf"][0][1].transforms[0].transform.rotation
    np.testing.assert_allclose([first.w, first.x, first.y, first.z], [1, 0, 0, 0], atol=1e-9)  # starts at identity
    with open(out, "rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}["attlog"]
    assert "start body frame" in meta["ros_frames"] and "ned:" not in meta["ros_frames"]


def test_stamps_beyond_2038_refused(tmp_path):
    from attlog.types import LogMeta

    class Piece:
        result = type("R", (), {"t": np.array([0.0]), "q_nb": np.array([[1.0, 0, 0, 0]]),
                                "sigma_att": np.zeros((1, 3)), "bias_b": np.zeros((1, 3)), "scale_b": np.ones((1, 3))})

    with pytest.raises(AttlogError, match="2038"):
        with rr.open_ros2_result(tmp_path / "a.mcap", LogMeta(source="x", t0_utc_ns=2**31 * 10**9)) as w:
            w.add(Piece())
    assert not (tmp_path / "a.mcap").exists()
    json.dumps(rr._conventions("ned"))  # the metadata is plain text


def test_the_estimate_is_not_read_as_an_imu(tmp_path, outputs):
    from attlog.errors import LogFormatError
    from attlog.io.mcap.reader import ESTIMATE_TOPICS, read_mcap_log

    assert ESTIMATE_TOPICS == (rr.TOPIC_IMU,)
    with pytest.raises(LogFormatError, match="no IMU channel found"):
        read_mcap_log(str(outputs["mcap"]))
    # with the raw channels copied in, the bag reads back as the input log
    src = tmp_path / "in.mcap"
    convert(str(SAMPLE), str(src))
    out = tmp_path / "out.mcap"
    run(str(src), str(out), None, include_raw=True)
    a, b = read_mcap_log(str(src)), read_mcap_log(str(out))
    np.testing.assert_array_equal(a.imu.t, b.imu.t)
    np.testing.assert_array_equal(a.imu.omega_b, b.imu.omega_b)
    np.testing.assert_array_equal(a.mag.m_b, b.mag.m_b)
