"""MCAP in and out (attlog.io.mcap: reader, writer, ros_cdr; attlog.io.convert; docs/mcap.md).

Fixture files are generated in tmp_path with the official writers: mcap_ros2.writer.Writer for
ROS 2 CDR, mcap.writer.Writer for JSON channels, mcap_protobuf.writer.Writer for protobuf.
"""
from __future__ import annotations

import json
import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
from mcap_ros2.writer import Writer as Ros2Writer

from attlog.conventions import QUATERNION_CONVENTION, STANDARD_GRAVITY
from attlog.errors import LogFormatError
from attlog.geometry.euler import quat_to_euler
from attlog.io.convert import convert
from attlog.io.mcap import ros_cdr
from attlog.io.mcap.decoders import JSON_SCHEMAS
from attlog.io.mcap.info import mcap_info
from attlog.io.mcap.reader import read_mcap_log
from attlog.io.mcap.records import looks_like_mcap
from attlog.io.tables.reader import read_csv_log
from attlog.io.tables.writers import write_log_csv, write_log_parquet
from attlog.io.mcap.writer import (
    FRAME_BODY_FRD, FRAME_NED, TOPIC_POSE, TOPIC_STATE, TOPIC_TF, TOPIC_TF_STATIC, write_mcap_log, write_mcap_result,
)
from attlog.types import AttitudeTrack, EkfResult, ImuLog, ImuSamples, LogMeta, MagSamples

T0 = 1_700_000_000_123_456_789  # ns, first header stamp of the fixtures
G = STANDARD_GRAVITY


# --------------------------------------------------------------------------------------------
# Fixture data and writers
# --------------------------------------------------------------------------------------------


def _data(n: int = 60, m: int = 12, seed: int = 0) -> dict[str, np.ndarray]:
    """Sensor values in ROS conventions (FLU body, ENU world, tesla) and header stamps (ns)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return {
        "t_imu": T0 + np.arange(n, dtype=np.int64) * 10_000_000 + np.r_[0, rng.integers(0, 1000, n - 1)],
        "gyro": rng.normal(0, 0.5, (n, 3)),
        "accel": rng.normal(0, 1, (n, 3)) + [0, 0, G],
        "quat_xyzw": q,
        "t_mag": T0 + 5_000_000 + np.arange(m, dtype=np.int64) * 50_000_000,
        "field_t": rng.normal(0, 3e-5, (m, 3)),
    }


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": int(ns) // 10**9, "nanosec": int(ns) % 10**9}


def _imu_msg(d, i, frame_id="imu_link", orientation=True):
    g, a, q = d["gyro"][i], d["accel"][i], d["quat_xyzw"][i]
    return {
        "header": {"stamp": _stamp(d["t_imu"][i]), "frame_id": frame_id},
        "orientation": dict(zip("xyzw", map(float, q))),
        "orientation_covariance": [0.0] * 9 if orientation else [-1.0] + [0.0] * 8,
        "angular_velocity": dict(zip("xyz", map(float, g))),
        "angular_velocity_covariance": [0.0] * 9,
        "linear_acceleration": dict(zip("xyz", map(float, a))),
        "linear_acceleration_covariance": [0.0] * 9,
    }


def _mag_msg(d, i, frame_id="imu_link"):
    return {"header": {"stamp": _stamp(d["t_mag"][i]), "frame_id": frame_id},
            "magnetic_field": dict(zip("xyz", map(float, d["field_t"][i]))), "magnetic_field_covariance": [0.0] * 9}


def write_ros2(path: Path, d, *, imu_topics=("/imu/data",), mag_topic="/imu/mag", log_offset_ns=0, order=None,
               chunk_size=1024 * 1024, compression=CompressionType.ZSTD, orientation=True, extra=None) -> Path:
    """A ROS 2 bag written with mcap_ros2's writer; log_time = header stamp + log_offset_ns."""
    with open(path, "wb") as fh:
        w = Ros2Writer(fh, chunk_size=chunk_size, compression=compression)
        s_imu = w.register_msgdef(ros_cdr.IMU_SCHEMA, ros_cdr.IMU_MSGDEF)
        s_mag = w.register_msgdef(ros_cdr.MAG_SCHEMA, ros_cdr.MAG_MSGDEF)
        n = len(d["t_imu"])
        idx = range(n) if order is None else order
        for k, i in enumerate(idx):
            for topic in imu_topics:
                lt = int(d["t_imu"][k] if order is not None else d["t_imu"][i]) + log_offset_ns
                w.write_message(topic, s_imu, _imu_msg(d, i, orientation=orientation), log_time=lt, publish_time=lt,
                                sequence=k)
        if mag_topic:
            for i in range(len(d["t_mag"])):
                lt = int(d["t_mag"][i]) + log_offset_ns
                w.write_message(mag_topic, s_mag, _mag_msg(d, i), log_time=lt, publish_time=lt, sequence=i)
        if extra:
            extra(w)
        w.finish()
    return path


def write_json(path: Path, d, **writer_kw) -> Path:
    with open(path, "wb") as fh:
        w = McapWriter(fh, **writer_kw)
        w.start()
        s1 = w.register_schema("sensor_msgs/msg/Imu", "jsonschema", json.dumps(JSON_SCHEMAS["sensor_msgs/msg/Imu"]).encode())
        s2 = w.register_schema("sensor_msgs/msg/MagneticField", "jsonschema",
                               json.dumps(JSON_SCHEMAS["sensor_msgs/msg/MagneticField"]).encode())
        c1 = w.register_channel("/imu", "json", s1)
        c2 = w.register_channel("/mag", "json", s2)
        for i in range(len(d["t_imu"])):
            lt = int(d["t_imu"][i])
            w.add_message(c1, lt, json.dumps(_imu_msg(d, i)).encode(), lt, i)
        for i in range(len(d["t_mag"])):
            lt = int(d["t_mag"][i])
            w.add_message(c2, lt, json.dumps(_mag_msg(d, i)).encode(), lt, i)
        w.finish()
    return path


def _proto_classes():
    """Imu / MagneticField protobuf classes (foxglove style: google.protobuf.Timestamp timestamp,
    frame_id, then the sensor_msgs field names), built from descriptors at run time."""
    from google.protobuf import descriptor_pb2, descriptor_pool, timestamp_pb2
    from google.protobuf.message_factory import GetMessageClass

    F = descriptor_pb2.FieldDescriptorProto
    pool = descriptor_pool.DescriptorPool()
    ts = descriptor_pb2.FileDescriptorProto()
    timestamp_pb2.DESCRIPTOR.CopyToProto(ts)
    pool.Add(ts)
    fd = descriptor_pb2.FileDescriptorProto(name="attlog_test/sensors.proto", package="attlog_test", syntax="proto3",
                                            dependency=["google/protobuf/timestamp.proto"])

    def msg(name, fields):
        m = fd.message_type.add(name=name)
        for k, (fname, ftype, tname) in enumerate(fields, start=1):
            f = m.field.add(name=fname, number=k, type=ftype, label=F.LABEL_OPTIONAL)
            if tname:
                f.type_name = tname

    dbl = F.TYPE_DOUBLE
    msg("Vector3", [(c, dbl, None) for c in "xyz"])
    msg("Quaternion", [(c, dbl, None) for c in "xyzw"])
    head = [("timestamp", F.TYPE_MESSAGE, ".google.protobuf.Timestamp"), ("frame_id", F.TYPE_STRING, None)]
    msg("Imu", head + [("orientation", F.TYPE_MESSAGE, ".attlog_test.Quaternion"),
                       ("angular_velocity", F.TYPE_MESSAGE, ".attlog_test.Vector3"),
                       ("linear_acceleration", F.TYPE_MESSAGE, ".attlog_test.Vector3")])
    msg("MagneticField", head + [("magnetic_field", F.TYPE_MESSAGE, ".attlog_test.Vector3")])
    pool.Add(fd)
    return (GetMessageClass(pool.FindMessageTypeByName("attlog_test.Imu")),
            GetMessageClass(pool.FindMessageTypeByName("attlog_test.MagneticField")))


def write_proto(path: Path, d) -> Path:
    from mcap_protobuf.writer import Writer as ProtoWriter

    Imu, Mag = _proto_classes()
    with open(path, "wb") as fh, ProtoWriter(fh) as w:
        for i in range(len(d["t_imu"])):
            m = Imu()
            ns = int(d["t_imu"][i])
            m.timestamp.seconds, m.timestamp.nanos = divmod(ns, 10**9)
            m.frame_id = "imu_link"
            for c, v in zip("xyzw", d["quat_xyzw"][i]):
                setattr(m.orientation, c, float(v))
            for c, v in zip("xyz", d["gyro"][i]):
                setattr(m.angular_velocity, c, float(v))
            for c, v in zip("xyz", d["accel"][i]):
                setattr(m.linear_acceleration, c, float(v))
            w.write_message("/imu", m, log_time=ns, publish_time=ns, sequence=i)
        for i in range(len(d["t_mag"])):
            m = Mag()
            ns = int(d["t_mag"][i])
            m.timestamp.seconds, m.timestamp.nanos = divmod(ns, 10**9)
            for c, v in zip("xyz", d["field_t"][i]):
                setattr(m.magnetic_field, c, float(v))
            w.write_message("/mag", m, log_time=ns, publish_time=ns, sequence=i)
    return path


def _same_log(a: ImuLog, b: ImuLog) -> None:
    for x, y in [(a.imu.t, b.imu.t), (a.imu.omega_b, b.imu.omega_b), (a.imu.f_b, b.imu.f_b),
                 (a.mag.t, b.mag.t), (a.mag.m_b, b.mag.m_b), (a.reference.q_nb, b.reference.q_nb)]:
        assert np.array_equal(x, y)
    assert a.meta.t0_utc_ns == b.meta.t0_utc_ns


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def test_magic_sniffing(tmp_path):
    p = write_ros2(tmp_path / "a.mcap", _data(5, 1))
    assert looks_like_mcap(p.read_bytes()[:16])
    assert not looks_like_mcap(b"t,gx,gy\n")


def test_every_encoding_gives_the_same_log(tmp_path):
    d = _data()
    ros = read_mcap_log(str(write_ros2(tmp_path / "ros.mcap", d)))
    js = read_mcap_log(str(write_json(tmp_path / "json.mcap", d)))
    pb = read_mcap_log(str(write_proto(tmp_path / "pb.mcap", d)))
    for other in (js, pb):
        _same_log(ros, other)
    assert ros.meta.t0_utc_ns == T0 and ros.imu.t[0] == 0.0
    assert ros.report.counts["imu messages (fast CDR path)"] == 60
    assert ros.meta.extra["imu_topic"] == "/imu/data" and ros.meta.extra["mag_topic"] == "/imu/mag"
    assert ros.meta.extra["frame_id"] == "imu_link"
    assert pb.meta.extra["imu_encoding"] == "protobuf"
    # values: FLU → FRD, tesla → µT, times relative to the first stamp
    assert np.array_equal(ros.imu.omega_b, d["gyro"] * [1, -1, -1])
    assert np.array_equal(ros.imu.f_b, d["accel"] * [1, -1, -1])
    assert np.array_equal(ros.mag.m_b, d["field_t"] * 1e6 * [1, -1, -1])
    assert np.array_equal(ros.imu.t, (d["t_imu"] - T0) / 1e9)
    assert np.array_equal(ros.mag.t, (d["t_mag"] - T0) / 1e9)


def test_fast_path_and_generic_decoder_give_the_same_log(tmp_path, monkeypatch):
    p = str(write_ros2(tmp_path / "a.mcap", _data()))
    fast = read_mcap_log(p)
    monkeypatch.setattr(ros_cdr, "fast_layout", lambda *a: None)
    slow = read_mcap_log(p)
    _same_log(fast, slow)
    assert slow.report.counts["imu messages (generic decoder)"] == 60
    assert "imu messages (fast CDR path)" not in slow.report.counts


def _one_sample_file(path, accel, gyro, field_t, q_xyzw=(0.0, 0.0, 0.0, 1.0)):
    d = {"t_imu": np.array([T0, T0 + 10_000_000]), "gyro": np.array([gyro, gyro], float),
         "accel": np.array([accel, accel], float), "quat_xyzw": np.array([q_xyzw, q_xyzw], float),
         "t_mag": np.array([T0]), "field_t": np.array([field_t], float)}
    return write_ros2(path, d)


def test_flu_to_frd_hand_cases(tmp_path):
    # level at rest, z up (ROS reads +g on z), turning left (yaw rate +0.5 about ROS z up),
    # rolling right... field pointing forward and up in FLU
    p = _one_sample_file(tmp_path / "a.mcap", accel=(0.0, 0.0, G), gyro=(0.1, 0.2, 0.5), field_t=(2e-5, 1e-5, 4e-5))
    log = read_mcap_log(str(p))
    assert np.array_equal(log.imu.f_b[0], [0.0, 0.0, -G])  # specific force, FRD: level reads [0, 0, -g]
    assert np.array_equal(log.imu.omega_b[0], [0.1, -0.2, -0.5])  # yaw left = negative FRD z rate
    np.testing.assert_allclose(log.mag.m_b[0], [20.0, -10.0, -40.0], rtol=1e-15)  # tesla → µT, FRD
    # ROS identity orientation: body x (forward) points east → NED yaw +90°, level
    e = np.degrees(quat_to_euler(log.reference.q_nb))[0]
    np.testing.assert_allclose(e, [0.0, 0.0, 90.0], atol=1e-12)
    assert log.reference.world == "ned"
    # ROS yaw +90° about z up (facing north) → NED yaw 0; nose down 30° in ROS = pitch +30°? no:
    # ROS pitch +30° about y-left tilts the nose *down*; aerospace pitch is nose up → −30°
    s, c = np.sin(np.radians(15)), np.cos(np.radians(15))
    h = np.sqrt(0.5)
    q_yaw = np.array([0, 0, h, h])  # x y z w
    q_pitch = np.array([0, s, 0, c])
    from attlog.geometry.quaternion import quat_multiply

    q = quat_multiply(np.r_[q_yaw[3], q_yaw[:3]], np.r_[q_pitch[3], q_pitch[:3]])  # w x y z
    p2 = _one_sample_file(tmp_path / "b.mcap", accel=(0, 0, G), gyro=(0, 0, 0), field_t=(0, 0, 0),
                          q_xyzw=(q[1], q[2], q[3], q[0]))
    e2 = np.degrees(quat_to_euler(read_mcap_log(str(p2)).reference.q_nb))[0]
    np.testing.assert_allclose(e2, [0.0, -30.0, 0.0], atol=1e-9)


def test_frame_frd_keeps_values(tmp_path):
    p = _one_sample_file(tmp_path / "a.mcap", accel=(0, 0, -G), gyro=(0.1, 0.2, 0.3), field_t=(1e-5, 0, 0))
    log = read_mcap_log(str(p), frame="frd")
    assert np.array_equal(log.imu.f_b[0], [0, 0, -G]) and np.array_equal(log.imu.omega_b[0], [0.1, 0.2, 0.3])
    assert log.meta.extra["frame"] == "frd"
    np.testing.assert_allclose(log.reference.q_nb[0], [1, 0, 0, 0])
    with pytest.raises(LogFormatError, match="frame must be"):
        read_mcap_log(str(p), frame="xyz")


def test_header_time_and_log_time(tmp_path):
    d = _data()
    p = str(write_ros2(tmp_path / "a.mcap", d, log_offset_ns=7_000_000))  # recorded 7 ms late
    h = read_mcap_log(p)
    lg = read_mcap_log(p, time="log")
    assert h.meta.t0_utc_ns == T0 and lg.meta.t0_utc_ns == T0 + 7_000_000
    assert np.array_equal(h.imu.t, lg.imu.t)  # same offset on both streams: same relative times
    with pytest.raises(LogFormatError, match="time must be"):
        read_mcap_log(p, time="bogus")


def test_header_and_log_time_differ_per_message(tmp_path):
    d = _data()
    jitter = np.random.default_rng(3).integers(0, 3_000_000, len(d["t_imu"]))
    path = tmp_path / "a.mcap"
    with open(path, "wb") as fh:
        w = Ros2Writer(fh)
        s = w.register_msgdef(ros_cdr.IMU_SCHEMA, ros_cdr.IMU_MSGDEF)
        for i in range(len(d["t_imu"])):
            lt = int(d["t_imu"][i] + 10_000_000 + jitter[i])
            w.write_message("/imu", s, _imu_msg(d, i), log_time=lt, publish_time=lt)
        w.finish()
    h = read_mcap_log(str(path))
    lg = read_mcap_log(str(path), time="log")
    assert np.array_equal(h.imu.t, (d["t_imu"] - T0) / 1e9)
    lt = d["t_imu"] + 10_000_000 + jitter
    assert np.array_equal(lg.imu.t, (lt - lt.min()) / 1e9) and lg.meta.extra["time"] == "log"


def test_all_zero_header_stamps_say_use_log_time(tmp_path):
    d = _data(5, 0)
    d["t_imu"] = np.zeros(5, np.int64)
    path = tmp_path / "a.mcap"
    with open(path, "wb") as fh:
        w = Ros2Writer(fh)
        s = w.register_msgdef(ros_cdr.IMU_SCHEMA, ros_cdr.IMU_MSGDEF)
        for i in range(5):
            w.write_message("/imu", s, _imu_msg(d, i), log_time=T0 + i * 10**7, publish_time=T0 + i * 10**7)
        w.finish()
    with pytest.raises(LogFormatError, match="header.stamp is zero.*time='log'"):
        read_mcap_log(str(path))
    assert len(read_mcap_log(str(path), time="log").imu) == 5


def test_out_of_order_messages_are_sorted_per_stream(tmp_path):
    d = _data()
    order = np.random.default_rng(1).permutation(len(d["t_imu"]))
    # message k in the file carries the sensor sample order[k] (stamp and values), log_time in file order
    p = str(write_ros2(tmp_path / "a.mcap", d, order=order))
    log = read_mcap_log(p)
    ref = read_mcap_log(str(write_ros2(tmp_path / "b.mcap", d)))
    _same_log(log, ref)
    assert log.report.counts["out-of-order messages sorted (imu)"] > 0


def test_duplicate_stamps_dropped_and_counted(tmp_path):
    d = _data(10, 2)
    d["t_imu"][5] = d["t_imu"][4]
    log = read_mcap_log(str(write_ros2(tmp_path / "a.mcap", d)))
    assert len(log.imu) == 9 and log.report.skipped["duplicate time"] == 1
    assert np.array_equal(log.imu.omega_b[4], d["gyro"][4] * [1, -1, -1])  # the first one is kept


def test_covariance_minus_one_means_absent(tmp_path):
    log = read_mcap_log(str(write_ros2(tmp_path / "a.mcap", _data(), orientation=False)))
    assert log.reference is None
    d = _data(5, 0)
    path = tmp_path / "b.mcap"
    with open(path, "wb") as fh:
        w = Ros2Writer(fh)
        s = w.register_msgdef(ros_cdr.IMU_SCHEMA, ros_cdr.IMU_MSGDEF)
        for i in range(5):
            m = _imu_msg(d, i)
            if i == 2:
                m["angular_velocity_covariance"] = [-1.0] + [0.0] * 8
            w.write_message("/imu", s, m, log_time=int(d["t_imu"][i]))
        w.finish()
    log = read_mcap_log(str(path))
    assert np.isnan(log.imu.omega_b[2]).all() and np.isfinite(log.imu.f_b[2]).all()
    assert np.isfinite(np.delete(log.imu.omega_b, 2, axis=0)).all()


# --------------------------------------------------------------------------------------------
# Damage: truncation, CRC, unindexed
# --------------------------------------------------------------------------------------------


def _nonseeking_count(path: Path) -> int:
    """mcap's NonSeekingReader (validating) as the oracle: messages before it stops."""
    n = 0
    try:
        with open(path, "rb") as fh:
            for _ in NonSeekingReader(fh, validate_crcs=True).iter_messages(log_time_order=False):
                n += 1
    except Exception:  # noqa: BLE001 - it ends a truncated file with EndOfFile or a struct error
        pass
    return n


def test_truncated_file_recovers_complete_chunks(tmp_path):
    d = _data(400, 0)
    full = write_ros2(tmp_path / "full.mcap", d, mag_topic=None, chunk_size=4096)
    data = full.read_bytes()
    info = mcap_info(str(full))
    assert info["chunks"] > 10 and info["complete"] and not info["truncated"]
    # record boundaries: cut inside chunks, inside a record header, just after a chunk's indexes,
    # inside the summary, and the last magic byte
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    for cut in (len(data) // 3, len(data) // 2 + 5, int(len(data) * 0.8), summary_start + 3, len(data) - 1):
        p = tmp_path / f"cut{cut}.mcap"
        p.write_bytes(data[:cut])
        log = read_mcap_log(str(p))
        expect = _nonseeking_count(p)
        assert len(log.imu) == expect > 0, cut
        assert np.array_equal(log.imu.omega_b, d["gyro"][:expect] * [1, -1, -1])
        assert log.report.skipped["truncated"] == 1
        ex = log.meta.extra
        assert 0 < ex["stopped_at"] <= cut and "truncated" in ex["stop_reason"], ex["stop_reason"]
        assert ex["truncated"] is True
        i = mcap_info(str(p))
        assert i["truncated"] and i["stopped_at"] == ex["stopped_at"] and not i["complete"]
    # the seeking reader gives nothing on a truncated file (why attlog streams)
    p = tmp_path / f"cut{len(data) // 2 + 5}.mcap"
    with open(p, "rb") as fh, pytest.raises(Exception):  # noqa: B017 - whatever mcap raises
        list(make_reader(fh).iter_messages(log_time_order=False))


def test_truncated_before_two_samples_is_an_error(tmp_path):
    full = write_ros2(tmp_path / "full.mcap", _data(400, 0), mag_topic=None, chunk_size=4096)
    p = tmp_path / "cut.mcap"
    p.write_bytes(full.read_bytes()[:_chunk_offsets(full)[0] + 20])
    with pytest.raises(LogFormatError, match="no IMU channel found.*the file has no channels.*truncated"):
        read_mcap_log(str(p))


def _chunk_offsets(path: Path) -> list[int]:
    with open(path, "rb") as fh:
        return [ci.chunk_start_offset for ci in make_reader(fh).get_summary().chunk_indexes]


def test_flipped_byte_in_chunk_is_reported_not_read(tmp_path):
    d = _data(400, 0)
    full = write_ros2(tmp_path / "full.mcap", d, mag_topic=None, chunk_size=4096, compression=CompressionType.NONE)
    data = bytearray(full.read_bytes())
    offs = _chunk_offsets(full)
    at = offs[2] + (offs[3] - offs[2]) // 2
    data[at] ^= 0x40
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    # mcap's default (validate_crcs=False) hands back whatever is there
    with open(bad, "rb") as fh:
        vals = [m.data for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]
    with open(full, "rb") as fh:
        good = [m.data for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]
    assert len(vals) == len(good) and sum(a != b for a, b in zip(vals, good)) == 1
    log = read_mcap_log(str(bad))
    assert log.report.skipped["corrupt chunk"] == 1
    assert any("CRC mismatch" in f for f in log.meta.extra["findings"])
    lost = log.report.counts["messages in corrupt chunks (all topics)"]
    assert len(log.imu) == 400 - lost and lost > 0
    # every value kept is a value that was written (no silently wrong float)
    kept = np.isin((d["t_imu"] - T0) / 1e9, log.imu.t)
    assert np.array_equal(log.imu.omega_b, d["gyro"][kept] * [1, -1, -1])
    info = mcap_info(str(bad))
    assert info["chunk_crc"]["mismatch"] == 1 and info["corrupt_chunks"][0]["offset"] == offs[2]


def test_flipped_byte_in_compressed_chunk(tmp_path):
    full = write_ros2(tmp_path / "full.mcap", _data(400, 0), mag_topic=None, chunk_size=4096)
    data = bytearray(full.read_bytes())
    offs = _chunk_offsets(full)
    data[offs[1] + (offs[2] - offs[1]) // 2] ^= 0x01
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = read_mcap_log(str(bad))
    assert log.report.skipped["corrupt chunk"] == 1 and len(log.imu) < 400


def test_unindexed_and_unchunked_files(tmp_path):
    d = _data()
    p1 = write_json(tmp_path / "noindex.mcap", d, index_types=IndexType.NONE, use_summary_offsets=False,
                    repeat_channels=False, repeat_schemas=False, use_statistics=False)
    p2 = write_json(tmp_path / "nochunk.mcap", d, use_chunking=False)
    ref = read_mcap_log(str(write_json(tmp_path / "ref.mcap", d)))
    for p in (p1, p2):
        _same_log(read_mcap_log(str(p)), ref)
    i1 = mcap_info(str(p1))
    assert not i1["indexed"] and i1["statistics"] is None and i1["complete"]
    assert mcap_info(str(p2))["messages_outside_chunks"] == 72


def test_not_mcap_and_empty(tmp_path):
    (tmp_path / "e.mcap").write_bytes(b"")
    (tmp_path / "x.mcap").write_bytes(b"t,gx\n1,2\n")
    with pytest.raises(LogFormatError, match="empty file"):
        read_mcap_log(str(tmp_path / "e.mcap"))
    with pytest.raises(LogFormatError, match="not an MCAP file"):
        read_mcap_log(str(tmp_path / "x.mcap"))
    with pytest.raises(LogFormatError, match="no such file"):
        read_mcap_log(str(tmp_path / "missing.mcap"))


# --------------------------------------------------------------------------------------------
# Topic selection
# --------------------------------------------------------------------------------------------


def test_no_imu_channel_lists_topics(tmp_path):
    p = tmp_path / "a.mcap"
    with open(p, "wb") as fh:
        w = McapWriter(fh)
        w.start()
        c = w.register_channel("/tf", "json", w.register_schema("foxglove.FrameTransform", "jsonschema", b"{}"))
        for i in range(3):
            w.add_message(c, i, b"{}", i)
        w.finish()
    with pytest.raises(LogFormatError, match=r"no IMU channel found.*topics found: /tf \(foxglove.FrameTransform, json, 3 msgs\)"):
        read_mcap_log(str(p))


def test_two_imu_topics_need_a_choice(tmp_path):
    d = _data()
    p = str(write_ros2(tmp_path / "a.mcap", d, imu_topics=("/imu_a", "/imu_b")))
    with pytest.raises(LogFormatError, match=r"several IMU channels \(/imu_a, /imu_b\).*--imu-topic.*topics found"):
        read_mcap_log(p)
    log = read_mcap_log(p, imu_topic="/imu_b")
    assert log.meta.extra["imu_topic"] == "/imu_b" and len(log.imu) == 60
    with pytest.raises(LogFormatError, match="no topic '/nope'.*topics found"):
        read_mcap_log(p, imu_topic="/nope")
    with pytest.raises(LogFormatError, match="carries sensor_msgs/msg/MagneticField"):
        read_mcap_log(p, imu_topic="/imu/mag")
    assert read_mcap_log(p, imu_topic="/imu_a", mag_topic="").mag is None


def test_two_mag_topics_need_a_choice(tmp_path):
    d = _data()

    def more(w):
        s = w.register_msgdef(ros_cdr.MAG_SCHEMA, ros_cdr.MAG_MSGDEF)
        w.write_message("/mag2", s, _mag_msg(d, 0), log_time=int(d["t_mag"][0]))

    p = str(write_ros2(tmp_path / "a.mcap", d, extra=more))
    with pytest.raises(LogFormatError, match=r"several magnetometer channels.*--mag-topic"):
        read_mcap_log(p)
    assert len(read_mcap_log(p, mag_topic="/mag2").mag) == 1


# --------------------------------------------------------------------------------------------
# Fast path: bit-identical to mcap_ros2
# --------------------------------------------------------------------------------------------


def _random_floats(rng, shape):
    """float64 with arbitrary bit patterns (NaN payloads, ±inf, -0.0, subnormals) mixed with normals."""
    bits = rng.integers(0, 2**63, size=shape, dtype=np.int64).astype(np.uint64) | (
        rng.integers(0, 2, size=shape).astype(np.uint64) << np.uint64(63))
    out = bits.view(np.float64).copy()
    normal = rng.random(shape) < 0.5
    out[normal] = rng.normal(size=shape)[normal]
    out.flat[:4] = [np.inf, -0.0, np.nan, 5e-324]
    return out


_IDS = ["", "a", "imu", "imu_link", "base_link_frd", "ü/ß", "x" * 13, "frame-with-17-chr", "日本"]


def _fields_equal(kind, fields, ids, decoded, i_row, i_msg):
    def same(a, b):
        return np.asarray(a, np.float64).view(np.uint64).tolist() == np.asarray(b, np.float64).view(np.uint64).tolist()

    m = decoded
    assert fields["sec"][i_row] == m.header.stamp.sec and fields["nanosec"][i_row] == m.header.stamp.nanosec
    assert ids[fields["frame_id_code"][i_row]] == m.header.frame_id
    if kind == "imu":
        o = m.orientation
        assert same(fields["orientation"][i_row], [o.x, o.y, o.z, o.w])
        for name in ("angular_velocity", "linear_acceleration"):
            v = getattr(m, name)
            assert same(fields[name][i_row], [v.x, v.y, v.z])
        for name in ("orientation_covariance", "angular_velocity_covariance", "linear_acceleration_covariance"):
            assert same(fields[name][i_row], getattr(m, name))
    else:
        v = m.magnetic_field
        assert same(fields["magnetic_field"][i_row], [v.x, v.y, v.z])
        assert same(fields["magnetic_field_covariance"][i_row], m.magnetic_field_covariance)


def _random_messages(kind, rng, n, unsigned_sec=False):
    msgs = []
    for _ in range(n):
        f = _random_floats(rng, 37 if kind == "imu" else 12).tolist()
        sec = int(rng.integers(0, 2**32)) if unsigned_sec else int(rng.integers(-2**31, 2**31))
        m = {"header": {"stamp": {"sec": sec, "nanosec": int(rng.integers(0, 2**32))},
                        "frame_id": _IDS[int(rng.integers(len(_IDS)))]}}
        if kind == "imu":
            m |= {"orientation": dict(zip("xyzw", f[0:4])), "orientation_covariance": f[4:13],
                  "angular_velocity": dict(zip("xyz", f[13:16])), "angular_velocity_covariance": f[16:25],
                  "linear_acceleration": dict(zip("xyz", f[25:28])), "linear_acceleration_covariance": f[28:37]}
        else:
            m |= {"magnetic_field": dict(zip("xyz", f[0:3])), "magnetic_field_covariance": f[3:12]}
        msgs.append(m)
    return msgs


def _check_fast_equals_generic(kind, schema, msgdef, msgs):
    enc = serialize_dynamic(schema, msgdef)[schema]
    dec = generate_dynamic(schema, msgdef)[schema]
    layout = ros_cdr.fast_layout(schema, msgdef)
    assert layout is not None and layout.kind == kind
    payloads = [enc(m) for m in msgs]
    by_len: dict[int, list[int]] = {}
    for i, p in enumerate(payloads):
        by_len.setdefault(len(p), []).append(i)
    for length, idx in by_len.items():
        rows = np.frombuffer(b"".join(payloads[i] for i in idx), np.uint8).reshape(len(idx), length)
        ok, fields, ids = ros_cdr.decode_batch(rows, layout)
        assert ok.all()
        for r, i in enumerate(idx):
            _fields_equal(kind, fields, ids, dec(payloads[i]), r, i)
    return payloads


@pytest.mark.parametrize("kind,schema,msgdef", [("imu", ros_cdr.IMU_SCHEMA, ros_cdr.IMU_MSGDEF),
                                                ("mag", ros_cdr.MAG_SCHEMA, ros_cdr.MAG_MSGDEF)])
def test_fast_path_bit_identical_to_mcap_ros2(kind, schema, msgdef):
    rng = np.random.default_rng(7)
    msgs = _random_messages(kind, rng, 400)
    payloads = _check_fast_equals_generic(kind, schema, msgdef, msgs)
    # the encoder writes mcap_ros2's bytes
    for m, p in zip(msgs[:200], payloads):
        h = m["header"]
        vals = {}
        if kind == "imu":
            vals = {"orientation": [[m["orientation"][c] for c in "xyzw"]],
                    "orientation_covariance": [m["orientation_covariance"]],
                    "angular_velocity": [[m["angular_velocity"][c] for c in "xyz"]],
                    "angular_velocity_covariance": [m["angular_velocity_covariance"]],
                    "linear_acceleration": [[m["linear_acceleration"][c] for c in "xyz"]],
                    "linear_acceleration_covariance": [m["linear_acceleration_covariance"]]}
        else:
            vals = {"magnetic_field": [[m["magnetic_field"][c] for c in "xyz"]],
                    "magnetic_field_covariance": [m["magnetic_field_covariance"]]}
        rows = ros_cdr.encode_batch(kind, [h["stamp"]["sec"]], [h["stamp"]["nanosec"]], h["frame_id"], vals)
        assert rows.tobytes() == p


def test_fast_path_schema_without_time_definition_uses_uint32_sec():
    text = ros_cdr.IMU_MSGDEF.replace("MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n", "MSG: unused/Pad\nuint8 pad\n")
    layout = ros_cdr.fast_layout(ros_cdr.IMU_SCHEMA, text)
    assert layout is not None and layout.sec_dtype == "<u4"
    msgs = _random_messages("imu", np.random.default_rng(2), 100, unsigned_sec=True)
    _check_fast_equals_generic("imu", ros_cdr.IMU_SCHEMA, text, msgs)


def test_fast_path_refuses_other_layouts_and_bad_rows():
    assert ros_cdr.fast_layout("sensor_msgs/msg/Imu", "float64 x\n") is None
    swapped = ros_cdr.IMU_MSGDEF.replace("float64 x 0\nfloat64 y 0", "float64 y 0\nfloat64 x 0")
    assert ros_cdr.fast_layout(ros_cdr.IMU_SCHEMA, swapped) is None
    assert ros_cdr.fast_layout("std_msgs/msg/String", "string data\n") is None
    layout = ros_cdr.fast_layout(ros_cdr.IMU_SCHEMA, ros_cdr.IMU_MSGDEF)
    rows = ros_cdr.encode_batch("imu", [1, 2, 3, 4], [0, 0, 0, 0], "imu", {})
    rows[1, 1] = 0  # big-endian encapsulation: generic decoder
    rows[2, 12] = 60  # string length that does not fit the payload
    rows[3, 16] = 0xFF  # not UTF-8
    ok, fields, _ = ros_cdr.decode_batch(rows, layout)
    assert ok.tolist() == [True, False, False, False] and fields["sec"].tolist() == [1]


def test_fast_path_property_hypothesis():
    hyp = pytest.importorskip("hypothesis")
    st = pytest.importorskip("hypothesis.strategies")
    dec = generate_dynamic(ros_cdr.IMU_SCHEMA, ros_cdr.IMU_MSGDEF)[ros_cdr.IMU_SCHEMA]
    layout = ros_cdr.fast_layout(ros_cdr.IMU_SCHEMA, ros_cdr.IMU_MSGDEF)

    @hyp.settings(max_examples=60, deadline=None)
    @hyp.given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=37, max_size=37),
               st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1), st.text(max_size=12))
    def check(f, sec, nsec, frame_id):
        vals = {"orientation": [f[0:4]], "orientation_covariance": [f[4:13]], "angular_velocity": [f[13:16]],
                "angular_velocity_covariance": [f[16:25]], "linear_acceleration": [f[25:28]],
                "linear_acceleration_covariance": [f[28:37]]}
        try:
            frame_id.encode("utf-8")
        except UnicodeEncodeError:
            return
        rows = ros_cdr.encode_batch("imu", [sec], [nsec], frame_id, vals)
        ok, fields, ids = ros_cdr.decode_batch(rows, layout)
        assert ok.all()
        _fields_equal("imu", fields, ids, dec(rows.tobytes()), 0, 0)

    check()


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _fake_estimate(log: ImuLog):
    """An object with the attributes write_mcap_result reads (no EKF run needed)."""
    n = len(log.imu)
    rng = np.random.default_rng(5)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    flags = rng.integers(0, 512, n).astype(np.uint16)
    res = EkfResult(t=log.imu.t, q_nb=q, bias_b=np.full((n, 3), 1e-3), scale_b=np.ones((n, 3)),
                    sigma_att=np.full((n, 3), 0.01), sigma_bias=np.full((n, 3), 1e-4),
                    sigma_scale=np.full((n, 3), 1e-3), flags=flags, x_final=np.zeros(10), P_final=np.eye(10))
    gyro = AttitudeTrack(log.imu.t, q, "gyro")
    ekf = SimpleNamespace(result=res, measurements=None, init=SimpleNamespace(mode="ned"))
    return SimpleNamespace(log=log, ekf=ekf, gyro=gyro, accel_mag=None)


def _messages(path):
    with open(path, "rb") as fh:
        r = make_reader(fh, validate_crcs=True)
        return r.get_summary(), list(r.iter_messages()), {m.name: m.metadata for m in r.iter_metadata()}


def test_result_mcap_for_foxglove(tmp_path):
    src = write_ros2(tmp_path / "in.mcap", _data())
    log = read_mcap_log(str(src))
    est = _fake_estimate(log)
    out = write_mcap_result(tmp_path / "out.mcap", est, include_raw_from=str(src), metadata={"input": "in.mcap"})
    summary, msgs, meta = _messages(out)
    assert summary is not None and summary.statistics is not None and summary.chunk_indexes
    topics = {c.id: c.topic for c in summary.channels.values()}
    counts = {topics[k]: v for k, v in summary.statistics.channel_message_counts.items()}
    assert counts == {TOPIC_TF: 60, TOPIC_TF_STATIC: 2, TOPIC_POSE: 60, TOPIC_STATE: 60, "/imu/data": 60, "/imu/mag": 12}
    assert summary.statistics.message_count == len(msgs) == 254
    ns = T0 + np.rint(log.imu.t * 1e9).astype(np.int64)
    tf = [(m, json.loads(m.data)) for s, c, m in msgs if c.topic == TOPIC_TF]
    assert [m.log_time for m, _ in tf] == ns.tolist()
    for m, j in tf:
        assert m.log_time == m.publish_time == j["timestamp"]["sec"] * 10**9 + j["timestamp"]["nsec"]
        assert j["parent_frame_id"] == FRAME_NED and j["child_frame_id"] == FRAME_BODY_FRD
    q = np.array([[j["rotation"][c] for c in "wxyz"] for _, j in tf])
    assert np.array_equal(q, est.ekf.result.q_nb)
    statics = [json.loads(m.data) for s, c, m in msgs if c.topic == TOPIC_TF_STATIC]
    assert {(j["parent_frame_id"], j["child_frame_id"]) for j in statics} == {("map", "ned"), ("base_link_frd", "base_link")}
    states = [json.loads(m.data) for s, c, m in msgs if c.topic == TOPIC_STATE]
    from attlog.schema import COLUMN_NAMES

    assert set(COLUMN_NAMES) <= set(states[0]) and states[0]["am_roll_deg"] is None  # NaN → null
    assert [s["flags"] for s in states] == est.ekf.result.flags.tolist()
    def strict(data):  # Foxglove's JSON parser takes no NaN / Infinity
        def refuse(token):
            raise ValueError(f"non-JSON constant {token}")

        return json.loads(data, parse_constant=refuse)

    parsed = [strict(m.data) for _, c, m in msgs if c.message_encoding == "json"]
    assert len(parsed) == 182
    assert meta["attlog"]["quaternion"] == QUATERNION_CONVENTION and meta["attlog"]["world_frame"] == "NED"
    assert meta["attlog"]["input"] == "in.mcap"
    info = mcap_info(str(out))
    assert info["indexed"] and info["statistics_match"] and info["data_section_crc"] == "ok"
    assert info["chunk_crc"].get("ok") == info["chunks"]


def _raw_view(path, topics):
    with open(path, "rb") as fh:
        r = make_reader(fh)
        out = {}
        for s, c, m in r.iter_messages(topics=topics, log_time_order=True):
            key = (c.topic, c.message_encoding, tuple(sorted(c.metadata.items())), s.name, s.encoding, s.data)
            out.setdefault(key, []).append((m.log_time, m.publish_time, m.sequence, m.data))
        return out


def test_include_raw_copies_bytes(tmp_path):
    src = write_ros2(tmp_path / "in.mcap", _data(), log_offset_ns=123)
    log = read_mcap_log(str(src))
    out = write_mcap_result(tmp_path / "out.mcap", _fake_estimate(log), include_raw_from=str(src))
    assert _raw_view(out, ["/imu/data", "/imu/mag"]) == _raw_view(src, ["/imu/data", "/imu/mag"])
    # and the copy reads back as the same log
    _same_log(read_mcap_log(str(out)), log)
    # without include_raw: no sensor channels; world="enu": map → base_link
    out2 = write_mcap_result(tmp_path / "out2.mcap", _fake_estimate(log), world="enu")
    summary, msgs, _ = _messages(out2)
    assert {c.topic for c in summary.channels.values()} == {TOPIC_TF, TOPIC_TF_STATIC, TOPIC_POSE, TOPIC_STATE}
    j = json.loads(next(m.data for s, c, m in msgs if c.topic == TOPIC_TF))
    assert (j["parent_frame_id"], j["child_frame_id"]) == ("map", "base_link")


def test_result_written_atomically(tmp_path):
    log = read_mcap_log(str(write_ros2(tmp_path / "in.mcap", _data())))
    (tmp_path / "out.mcap").write_bytes(b"old")
    (tmp_path / "not.mcap").write_bytes(b"not an mcap")
    with pytest.raises(LogFormatError, match="not an MCAP"):  # fails half-way through writing
        write_mcap_result(tmp_path / "out.mcap", _fake_estimate(log), include_raw_from=str(tmp_path / "not.mcap"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.mcap", "not.mcap", "out.mcap"]
    assert (tmp_path / "out.mcap").read_bytes() == b"old"


def test_rosbags_reads_attlog_mcap(tmp_path):
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader

    log = read_mcap_log(str(write_ros2(tmp_path / "in.mcap", _data())))
    p, counts = write_mcap_log(tmp_path / "log.mcap", log)
    with AnyReader([p]) as r:
        conns = {c.topic: (c.msgtype, c.msgcount) for c in r.connections}
        assert conns == {"/imu/data": ("sensor_msgs/msg/Imu", 60), "/imu/mag": ("sensor_msgs/msg/MagneticField", 12)}
        first = next(r.deserialize(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == "/imu/data")
        assert first.header.stamp.sec * 10**9 + first.header.stamp.nanosec == T0


# --------------------------------------------------------------------------------------------
# Convert and round trips
# --------------------------------------------------------------------------------------------


def _sim_log() -> ImuLog:
    rng = np.random.default_rng(11)
    n, m = 500, 100
    t = np.arange(n) * 0.01
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return ImuLog(imu=ImuSamples(t, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) + [0, 0, -G]),
                  mag=MagSamples(0.005 + np.arange(m) * 0.05, rng.normal(0, 40, (m, 3))),
                  reference=AttitudeTrack(t[::2], q[::2], "reference", world="ned"),
                  meta=LogMeta(source="sim", extra={"t_first_s": 12.345}))


def test_csv_mcap_csv_round_trip(tmp_path):
    log = _sim_log()
    csv1 = tmp_path / "a.csv"
    write_log_csv(csv1, log)
    a = read_csv_log(csv1)
    rep = convert(str(csv1), str(tmp_path / "b.mcap"))
    assert rep.counts["written imu"] == 500 and rep.counts["written mag"] == 100 and rep.counts["written reference"] == 250
    convert(str(tmp_path / "b.mcap"), str(tmp_path / "c.csv"))
    c = read_csv_log(tmp_path / "c.csv")
    for x, y in [(a.imu.t, c.imu.t), (a.mag.t, c.mag.t), (a.reference.t, c.reference.t)]:
        assert x.shape == y.shape and np.max(np.abs(x - y)) <= 0.5e-9  # MCAP times are integer ns
    assert np.array_equal(a.imu.omega_b, c.imu.omega_b) and np.array_equal(a.imu.f_b, c.imu.f_b)
    np.testing.assert_array_max_ulp(a.mag.m_b, c.mag.m_b, maxulp=1)  # µT → T → µT
    np.testing.assert_allclose(c.reference.q_nb, a.reference.q_nb, rtol=0, atol=4e-16)  # through ENU/FLU
    assert c.meta.t0_utc_ns is None and c.meta.extra["t_first_s"] == 12.345
    # times as loggers print them (at most 9 decimals) come back bit for bit
    dec = ImuLog(imu=ImuSamples(np.rint(log.imu.t * 1e9) / 1e9, log.imu.omega_b, log.imu.f_b),
                 mag=MagSamples(np.rint(log.mag.t * 1e9) / 1e9, log.mag.m_b), meta=log.meta)
    write_log_csv(tmp_path / "dec.csv", dec)
    convert(str(tmp_path / "dec.csv"), str(tmp_path / "dec.mcap"))
    back = read_mcap_log(str(tmp_path / "dec.mcap"))
    assert np.array_equal(back.imu.t, dec.imu.t) and np.array_equal(back.mag.t, dec.mag.t)
    # MCAP → CSV → MCAP: identical stamps and payloads
    convert(str(tmp_path / "c.csv"), str(tmp_path / "d.mcap"))
    view_b = {k[0]: [(lt, pt, d) for lt, pt, _, d in v] for k, v in _raw_view(tmp_path / "b.mcap", None).items()}
    view_d = {k[0]: [(lt, pt, d) for lt, pt, _, d in v] for k, v in _raw_view(tmp_path / "d.mcap", None).items()}
    assert view_b["/imu/data"][0][0] == 12_345_000_000
    assert [x[:2] for x in view_b["/imu/mag"]] == [x[:2] for x in view_d["/imu/mag"]]
    assert [x[:2] for x in view_b["/imu/data"]] == [x[:2] for x in view_d["/imu/data"]]


def test_convert_to_parquet_and_utc_time_base(tmp_path):
    import pyarrow.parquet as pq

    src = write_ros2(tmp_path / "in.mcap", _data())
    convert(str(src), str(tmp_path / "o.parquet"))
    convert(str(src), str(tmp_path / "o.csv"))
    table = pq.read_table(tmp_path / "o.parquet")
    back = read_csv_log(tmp_path / "o.csv")
    assert back.meta.t0_utc_ns == T0
    md = {k.decode(): v.decode() for k, v in table.schema.metadata.items()}
    assert md["t0_utc_ns"] == str(T0) and md["format"] == "attlog-imu-csv 1"
    imu_rows = ~np.isnan(table.column("gx").to_numpy(zero_copy_only=False).astype(float))
    assert np.array_equal(table.column("t").to_numpy()[imu_rows], back.imu.t)
    convert(str(tmp_path / "o.csv"), str(tmp_path / "o.mcap"))
    again = read_mcap_log(str(tmp_path / "o.mcap"))
    orig = read_mcap_log(str(src))
    assert again.meta.t0_utc_ns == T0 and np.array_equal(again.imu.t, orig.imu.t)
    assert np.array_equal(again.imu.omega_b, orig.imu.omega_b)
    with pytest.raises(LogFormatError, match="MCAP input only"):
        convert(str(tmp_path / "o.csv"), str(tmp_path / "p.csv"), imu_topic="/imu")
    with pytest.raises(Exception, match="refusing to overwrite"):
        convert(str(src), str(src))


def test_convert_passes_mcap_options(tmp_path):
    src = write_ros2(tmp_path / "in.mcap", _data(), imu_topics=("/a", "/b"))
    with pytest.raises(LogFormatError, match="several IMU channels"):
        convert(str(src), str(tmp_path / "o.csv"))
    convert(str(src), str(tmp_path / "o.csv"), imu_topic="/b", time="log")
    assert len(read_csv_log(tmp_path / "o.csv").imu) == 60


def test_parquet_log_has_csv_columns(tmp_path):
    import pyarrow.parquet as pq

    log = _sim_log()
    write_log_parquet(tmp_path / "a.parquet", log)
    t = pq.read_table(tmp_path / "a.parquet")
    assert t.column_names == ["t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz", "qw", "qx", "qy", "qz"]
    assert t.num_rows == len(np.unique(np.concatenate([log.imu.t, log.mag.t])))


def test_simulated_flight_same_attitude_from_csv_and_mcap(tmp_path):
    """Acceptance: a simulated flight → MCAP (ROS 2 and JSON) → EKF gives the CSV attitude."""
    from attlog.pipeline import estimate
    from attlog.simulation.simulate import simulate

    flight = simulate("paper-flight", duration=60, rate=50, mag_rate=10, seed=3)
    # times as a logger prints them (decimal, at most 9 places): these survive integer ns exactly.
    # (The simulator's k·dt floats are not all nearest to a decimal; through MCAP they move by
    # < 1 ns, which here moves magnetometer samples that sit exactly midway between two IMU
    # samples onto the other neighbour.)
    lg = flight.log
    dec = ImuLog(imu=ImuSamples(np.rint(lg.imu.t * 1e9) / 1e9, lg.imu.omega_b, lg.imu.f_b),
                 mag=MagSamples(np.rint(lg.mag.t * 1e9) / 1e9, lg.mag.m_b), meta=lg.meta)
    write_log_csv(tmp_path / "f.csv", dec)
    from_csv = read_csv_log(tmp_path / "f.csv")
    convert(str(tmp_path / "f.csv"), str(tmp_path / "f.mcap"))
    ros = read_mcap_log(str(tmp_path / "f.mcap"))
    # the same content as JSON channels, written with mcap's writer
    js_path = tmp_path / "fj.mcap"
    with open(js_path, "wb") as fh:
        w = McapWriter(fh)
        w.start()
        c1 = w.register_channel("/imu", "json", w.register_schema("sensor_msgs/msg/Imu", "jsonschema", b"{}"))
        c2 = w.register_channel("/mag", "json", w.register_schema("sensor_msgs/msg/MagneticField", "jsonschema", b"{}"))
        s = [1, -1, -1]
        for stream, ch in ((ros.imu, c1), (ros.mag, c2)):
            for i, t in enumerate(np.rint(stream.t * 1e9).astype(np.int64).tolist()):
                h = {"header": {"stamp": _stamp(t), "frame_id": "imu"}}
                if ch == c1:
                    h |= {"angular_velocity": dict(zip("xyz", (stream.omega_b[i] * s).tolist())),
                          "linear_acceleration": dict(zip("xyz", (stream.f_b[i] * s).tolist()))}
                else:
                    h |= {"magnetic_field": dict(zip("xyz", (stream.m_b[i] * s / 1e6).tolist()))}
                w.add_message(ch, t, json.dumps(h).encode(), t)
        w.finish()
    js = read_mcap_log(str(js_path))
    from attlog.estimation.config import EkfConfig

    same_world = EkfConfig(declination_deg=0.0)  # the CSV records the simulated world's declination
    q_csv = estimate(from_csv, same_world).ekf.result.q_nb
    for lg in (ros, js):
        q = estimate(lg, same_world).ekf.result.q_nb
        assert np.array_equal(lg.imu.t, from_csv.imu.t) and np.array_equal(lg.mag.t, from_csv.mag.t)
        assert np.max(np.abs(q - q_csv)) < 1e-12


# --------------------------------------------------------------------------------------------
# info and the JSON schema file
# --------------------------------------------------------------------------------------------


def test_mcap_info_counts_and_rates(tmp_path):
    info = mcap_info(str(write_ros2(tmp_path / "a.mcap", _data())))
    ch = {c["topic"]: c for c in info["channels"]}
    assert ch["/imu/data"]["messages"] == 60 and ch["/imu/data"]["role"] == "imu"
    assert ch["/imu/mag"]["role"] == "mag" and abs(ch["/imu/mag"]["rate_hz"] - 20.0) < 1e-9
    assert abs(ch["/imu/data"]["rate_hz"] - 100.0) < 0.1
    assert info["messages"] == 72 and info["profile"] == "ros2" and info["statistics_match"]
    assert info["indexed"] and info["summary"] and info["complete"] and info["stop_reason"] is None
    assert {s["name"] for s in info["schemas"]} == {ros_cdr.IMU_SCHEMA, ros_cdr.MAG_SCHEMA}
    assert info["data_section_crc"] in ("ok", "not recorded") and info["chunk_crc"] == {"ok": info["chunks"]}


def test_json_schema_file_matches_the_reader():
    path = Path(__file__).resolve().parents[1] / "attlog" / "data" / "imu_json_schema.json"
    doc = json.loads(path.read_text(encoding="utf-8"))
    assert doc["$defs"] == {k.rsplit("/", 1)[1]: v for k, v in JSON_SCHEMAS.items()}
