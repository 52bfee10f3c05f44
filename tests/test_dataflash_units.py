"""ArduPilot DataFlash, the vectorised reader (attlog.io.dataflash.scan_dataflash): the same
result whatever the chunk size, header-like bytes inside payloads, units from FMTU / UNIT / MULT
records, the GYR / ACC batch messages, AHR2 and XKQ as the reference. Logs are written with the
small writer of test_dataflash.py."""
from __future__ import annotations

import struct

import numpy as np
import pytest
from test_dataflash import DataFlashWriter, make_log
from typer.testing import CliRunner

from attlog.cli import app
from attlog.errors import LogFormatError
from attlog.geometry.euler import euler_to_quat
from attlog.io.dataflash import _keep, scan_dataflash
from attlog.io.readers import read_log

runner = CliRunner()
HEAD = b"\xa3\x95"


def _write(tmp_path, w: DataFlashWriter, name: str = "log.bin"):
    f = tmp_path / name
    f.write_bytes(bytes(w.out))
    return f


def _same(a, b) -> None:
    assert np.array_equal(a.counts, b.counts)
    assert a.skipped == b.skipped and a.messages == b.messages
    assert set(a.records) == set(b.records)
    for t in a.records:
        assert np.array_equal(a.table(t), b.table(t))


def test_chunk_size_does_not_change_the_result(tmp_path):
    path = tmp_path / "f.bin"
    make_log(path, seconds=3.0)
    clean = path.read_bytes()
    damaged = bytearray(clean)
    for frac in (0.3, 0.6):  # two corrupt header bytes
        at = damaged.find(HEAD + bytes([65]), int(len(damaged) * frac))
        damaged[at] ^= 0xFF
    cut = clean[: len(clean) * 2 // 3 + 5]
    for data in (clean, bytes(damaged), cut):
        whole = scan_dataflash(data, _keep(0, 0), chunk=len(data) + 1)
        for chunk in (257, 1000, 4099, 65536):
            _same(scan_dataflash(data, _keep(0, 0), chunk=chunk), whole)
    assert scan_dataflash(bytes(damaged), _keep(0, 0)).skipped["corrupt message"] == 2
    assert scan_dataflash(cut, _keep(0, 0)).skipped["truncated file"] == 1
    # read from the file (windows read from disk) as from its bytes
    _same(scan_dataflash(str(path), _keep(0, 0), chunk=5000), scan_dataflash(clean, _keep(0, 0)))


def test_header_bytes_inside_payloads_are_not_messages(tmp_path):
    """Every IMU message's GyrX holds the bytes A3 95 41 (a header of type 65, IMU itself): each
    false header is followed, one IMU length later, by the next message's false header, a chain
    of false messages beside the true one. The values are read exactly, nothing counted."""
    fake = struct.unpack("<f", HEAD + bytes([65, 0x3C]))[0]
    w = DataFlashWriter()
    w.fmt("IMU", 65, "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    n = 3000
    t = 1_000_000 + 2500 * np.arange(n)
    for k in range(n):
        w.msg("IMU", int(t[k]), 0, fake, 0.01 * (k % 7), 0.0, 0.0, 0.0, -9.8)
    f = _write(tmp_path, w)
    assert bytes(w.out).count(HEAD + bytes([65])) == 2 * n
    for chunk in (1000, 1 << 20):
        s = scan_dataflash(str(f), _keep(0, 0), chunk=chunk)
        assert s.skipped == {} and s.counts[65] == n
    log = read_log(str(f))
    assert len(log.imu) == n and log.report.skipped == {}
    np.testing.assert_array_equal(log.imu.omega_b[:, 0], np.full(n, np.float32(fake), np.float64))
    np.testing.assert_array_equal(log.imu.omega_b[:, 1], np.float32(0.01 * (np.arange(n) % 7)).astype(np.float64))


def _units_log(gyro_unit: str = "k", with_fmtu: bool = True) -> tuple[DataFlashWriter, dict]:
    """IMU gyro in deg/s (unit 'k'), MAG as float32 gauss ('G', multiplier '0'): what FMTU says."""
    w = DataFlashWriter()
    w.fmt("UNIT", 70, "QbZ", "TimeUS,Id,Label")
    w.fmt("MULT", 71, "Qbd", "TimeUS,Id,Mult")
    w.fmt("FMTU", 72, "QBNN", "TimeUS,FmtType,UnitIds,MultIds")
    w.fmt("IMU", 65, "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    w.fmt("MAG", 66, "QBfff", "TimeUS,I,MagX,MagY,MagZ")
    for uid, label in ((b"s", b"s"), (b"#", b"instance"), (b"k", b"deg/s"), (b"E", b"rad/s"), (b"o", b"m/s/s"),
                       (b"G", b"Gauss"), (b"w", b"Ohm")):
        w.msg("UNIT", 1, uid[0] - 256 if uid[0] > 127 else uid[0], label)
    for mid, mult in ((b"F", 1e-6), (b"0", 1.0), (b"-", 0.0)):
        w.msg("MULT", 2, mid[0], mult)
    if with_fmtu:
        w.msg("FMTU", 3, 65, f"s#{gyro_unit * 3}ooo".encode(), b"F-000000")
        w.msg("FMTU", 4, 66, b"s#GGG", b"F-000")
    rng = np.random.default_rng(5)
    n = 400
    gyro = rng.normal(0, 20.0, (n, 3)).astype(np.float32)
    acc = (rng.normal(0, 0.1, (n, 3)) + [0, 0, -9.8]).astype(np.float32)
    mag = (rng.normal(0, 0.01, (n // 4, 3)) + [0.2, 0.05, 0.4]).astype(np.float32)
    t = 2_000_000 + 2500 * np.arange(n)
    for k in range(n):
        w.msg("IMU", int(t[k]), 0, *map(float, gyro[k]), *map(float, acc[k]))
        if k % 4 == 0:
            w.msg("MAG", int(t[k]) + 7, 0, *map(float, mag[k // 4]))
    return w, {"gyro": gyro, "acc": acc, "mag": mag}


def test_units_and_multipliers_from_fmtu(tmp_path):
    w, v = _units_log()
    log = read_log(str(_write(tmp_path, w)))
    np.testing.assert_array_equal(log.imu.omega_b, v["gyro"].astype(np.float64) * (np.pi / 180.0))  # deg/s → rad/s
    np.testing.assert_array_equal(log.imu.f_b, v["acc"].astype(np.float64))
    np.testing.assert_array_equal(log.mag.m_b, v["mag"].astype(np.float64) * 100.0)  # gauss → µT
    assert log.meta.extra["units_from"] == "FMTU"
    # without FMTU: ArduPilot's documented units (rad/s; MagX milligauss)
    w, v = _units_log(with_fmtu=False)
    log = read_log(str(_write(tmp_path, w, "plain.bin")))
    np.testing.assert_array_equal(log.imu.omega_b, v["gyro"].astype(np.float64))
    np.testing.assert_array_equal(log.mag.m_b, v["mag"].astype(np.float64) * 0.1)
    assert log.meta.extra["units_from"] == "documented"


def test_a_unit_attlog_does_not_read_is_one_line(tmp_path):
    w, _ = _units_log(gyro_unit="w")  # the gyro in ohm
    f = _write(tmp_path, w)
    with pytest.raises(LogFormatError, match=r"IMU\.GyrX is in Ohm \(FMTU\); attlog reads rad/s, deg/s"):
        read_log(str(f))
    r = runner.invoke(app, ["run", str(f), "-o", str(tmp_path / "o.csv"), "--no-plots"])
    assert r.exit_code == 1 and r.stderr.count("\n") == 1 and "Traceback" not in r.output


def _batch_log(acc_offset_us: int = 0, acc_every: int = 1) -> tuple[DataFlashWriter, dict]:
    """IMU at 100 Hz; GYR and ACC batches (instances 0 and 1) at 1 kHz, sample times SampleUS."""
    w = DataFlashWriter()
    w.fmt("IMU", 65, "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    w.fmt("GYR", 73, "QBQfff", "TimeUS,I,SampleUS,GyrX,GyrY,GyrZ")
    w.fmt("ACC", 74, "QBQfff", "TimeUS,I,SampleUS,AccX,AccY,AccZ")
    rng = np.random.default_rng(9)
    n = 2000
    ts = 3_000_000 + 1000 * np.arange(n)
    gyro = rng.normal(0, 0.02, (2, n, 3)).astype(np.float32)
    acc = (rng.normal(0, 0.05, (2, n, 3)) + [0, 0, -9.8]).astype(np.float32)
    for b in range(0, n, 50):  # batches of 50 samples, logged later than sampled
        for inst in (0, 1):
            for k in range(b, b + 50):
                w.msg("GYR", int(ts[b + 49]) + 200, inst, int(ts[k]), *map(float, gyro[inst, k]))
            for k in range(b, b + 50, acc_every):
                w.msg("ACC", int(ts[b + 49]) + 300, inst, int(ts[k]) + acc_offset_us, *map(float, acc[inst, k]))
        for k in range(b, b + 50, 10):
            w.msg("IMU", int(ts[k]) + 5, 0, *map(float, gyro[0, k]), *map(float, acc[0, k]))
    return w, {"t": ts, "gyro": gyro, "acc": acc}


def test_batch_messages_are_preferred_when_they_have_more_samples(tmp_path):
    w, v = _batch_log()
    f = _write(tmp_path, w)
    for inst in (0, 1):
        log = read_log(str(f), imu_instance=inst)
        assert log.meta.extra["imu_source"] == f"GYR[{inst}] + ACC[{inst}]"
        assert len(log.imu) == 2000 and log.report.skipped == {}
        np.testing.assert_array_equal(log.imu.t, (v["t"] - v["t"][0]) * 1e-6)
        np.testing.assert_array_equal(log.imu.omega_b, v["gyro"][inst].astype(np.float64))
        np.testing.assert_array_equal(log.imu.f_b, v["acc"][inst].astype(np.float64))
    assert read_log(str(f)).report.counts == {"IMU[0] messages not used (the batch messages have more samples)": 200}
    r = runner.invoke(app, ["info", str(f)])
    assert r.exit_code == 0 and "GYR/ACC batch instances 0, 1" in r.stdout


def test_batch_accelerometer_at_another_rate_is_interpolated(tmp_path):
    w, v = _batch_log(acc_every=2)  # the accelerometer at 500 Hz
    log = read_log(str(_write(tmp_path, w)))
    assert log.meta.extra["imu_source"] == "GYR[0] + ACC[0] (accelerometer interpolated)"
    assert any("interpolated linearly" in s for s in log.meta.extra["warnings"])
    assert len(log.imu) == 1999  # the last gyro sample is after the last accelerometer one
    np.testing.assert_array_equal(log.imu.omega_b, v["gyro"][0, :1999].astype(np.float64))
    acc = v["acc"][0].astype(np.float64)
    np.testing.assert_array_equal(log.imu.f_b[0::2], acc[0:1999:2])  # at the accelerometer's own times
    np.testing.assert_allclose(log.imu.f_b[1::2], (acc[0:1998:2] + acc[2:1999:2]) / 2, rtol=0, atol=1e-12)


def _ref_log(kind: str) -> DataFlashWriter:
    w = DataFlashWriter()
    w.fmt("IMU", 65, "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    w.fmt("AHR2", 75, "QccCfLLffff", "TimeUS,Roll,Pitch,Yaw,Alt,Lat,Lng,Q1,Q2,Q3,Q4")
    w.fmt("XKQ", 76, "QBffff", "TimeUS,C,Q1,Q2,Q3,Q4")
    for k in range(200):
        t = 1_000_000 + 10_000 * k
        w.msg("IMU", t, 0, 0.0, 0.0, 0.0, 0.0, 0.0, -9.8)
        if k % 10 == 0:
            if kind in ("ahr2", "ahr2-euler"):
                q = (0.0, 0.0, 0.0, 0.0) if kind == "ahr2-euler" else (0.9, 0.1, -0.2, 0.3)
                w.msg("AHR2", t + 1, 150, -250, 4500, 0.0, 0, 0, *q)
            else:
                w.msg("XKQ", t + 1, 1, 0.5, 0.5, 0.5, 0.5)
                w.msg("XKQ", t + 2, 0, 0.9, 0.1, -0.2, 0.3)
    return w


def test_ahr2_then_xkq_are_the_reference_without_att(tmp_path):
    log = read_log(str(_write(tmp_path, _ref_log("ahr2"), "a.bin")))
    assert log.meta.extra["reference_source"] == "AHR2 (Q1..Q4)" and len(log.reference) == 20
    np.testing.assert_array_equal(log.reference.q_nb, np.tile(np.float32([0.9, 0.1, -0.2, 0.3]).astype(np.float64),
                                                              (20, 1)))
    log = read_log(str(_write(tmp_path, _ref_log("ahr2-euler"), "e.bin")))  # no quaternion logged: the angles
    assert log.meta.extra["reference_source"] == "AHR2 (Roll, Pitch, Yaw)"
    e = np.radians([1.5, -2.5, 45.0])
    np.testing.assert_allclose(log.reference.q_nb[0], euler_to_quat(e[None])[0], atol=1e-15)
    log = read_log(str(_write(tmp_path, _ref_log("xkq"), "x.bin")))  # core 0, the lowest
    assert log.meta.extra["reference_source"] == "XKQ[0] (Q1..Q4)" and len(log.reference) == 20
    np.testing.assert_array_equal(log.reference.t, (1_000_002 + 100_000 * np.arange(20) - 1_000_000) * 1e-6)
