"""MAVLink tlog input (attlog.io.tlog): logs written here by a small tlog writer built from the
MAVLink framing (v1 and v2 frames, CRC-16/MCRF4XX with each message's CRC_EXTRA), read back
exactly, damaged (a bad CRC, a cut file, junk bytes) and run through the CLI."""
from __future__ import annotations

import struct

import numpy as np
import pytest
from typer.testing import CliRunner

from attlog.cli import app
from attlog.errors import LogFormatError
from attlog.geometry.euler import euler_to_quat
from attlog.io.formats import detect
from attlog.io.readers import read_log

runner = CliRunner()

#: id: (CRC_EXTRA, struct format of the base fields, struct format of the extensions) from common.xml
DEFS = {
    "RAW_IMU": (27, 144, "<Q9h", "<Bh"),
    "SCALED_IMU": (26, 170, "<I9h", "<h"),
    "SCALED_IMU2": (116, 76, "<I9h", "<h"),
    "SCALED_IMU3": (129, 46, "<I9h", "<h"),
    "HIGHRES_IMU": (105, 93, "<Q13fH", "<B"),
    "ATTITUDE": (30, 39, "<I6f", ""),
    "ATTITUDE_QUATERNION": (31, 246, "<I7f", "<4f"),
    "HEARTBEAT": (0, 50, "<IBBBBB", ""),
}


def x25(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX, written from its definition (X.25: reflected 0x1021, init 0xFFFF, no final xor)."""
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
    return crc


class TlogWriter:
    """Records [u64 big-endian µs][MAVLink frame]."""

    def __init__(self) -> None:
        self.out = bytearray()
        self.seq = 0

    def frame(self, name: str, base: tuple, ext: tuple = (), *, v2: bool = True, sysid: int = 1, compid: int = 1,
              signed: bool = False) -> bytes:
        msgid, extra, fb, fe = DEFS[name]
        payload = struct.pack(fb, *base) + (struct.pack(fe, *ext) if ext and v2 else b"")  # MAVLink 1: no extensions
        if v2:
            payload = payload.rstrip(b"\x00") or b"\x00"  # MAVLink 2 drops trailing zeros (one byte stays)
            head = bytes([len(payload), 0x01 if signed else 0, 0, self.seq & 0xFF, sysid, compid]) + \
                struct.pack("<I", msgid)[:3]
            stx = b"\xfd"
        else:
            head = bytes([len(payload), self.seq & 0xFF, sysid, compid, msgid])
            stx = b"\xfe"
        crc = x25(bytes([extra]), x25(head + payload))
        self.seq += 1
        return stx + head + payload + struct.pack("<H", crc) + (bytes(13) if signed else b"")

    def add(self, t_us: int, frame: bytes) -> None:
        self.out += struct.pack(">Q", t_us) + frame


UNIX0 = 1_700_000_000_000_000
GYRO_ONLY = np.array([0, 0, 0, 1, 1, 1, 0, 0, 0], np.float32)  # instance 1 differs in its gyro  # µs since the epoch (2023-11-14)


def make_tlog(path, *, n: int = 1000, v2: bool = True, seed: int = 2) -> dict:
    """SCALED_IMU at 50 Hz (instance 0) and SCALED_IMU2 (instance 1), ATTITUDE at 10 Hz, heartbeats
    of the vehicle and of a ground station (system 255) and a second vehicle's SCALED_IMU."""
    rng = np.random.default_rng(seed)
    w = TlogWriter()
    t_boot = 120_000 + 20 * np.arange(n)  # ms
    acc = np.round(rng.normal(0, 15, (2, n, 3)) + [0, 0, -1000]).astype(np.int16)  # mG
    gyr = np.round(rng.normal(0, 5, (2, n, 3))).astype(np.int16)  # mrad/s
    mag = np.round(rng.normal(0, 3, (2, n, 3)) + [200, 40, 420]).astype(np.int16)  # mgauss
    att = []
    for k in range(n):
        t_rx = UNIX0 + int(t_boot[k]) * 1000 + 3000
        if k % 50 == 0:
            w.add(t_rx - 10, w.frame("HEARTBEAT", (0, 6, 8, 0, 4, 3), v2=v2, sysid=255, compid=190))
            w.add(t_rx - 5, w.frame("HEARTBEAT", (0, 2, 3, 81, 4, 3), v2=v2))
        for inst, name in enumerate(("SCALED_IMU", "SCALED_IMU2")):
            w.add(t_rx + inst, w.frame(name, (int(t_boot[k]), *acc[inst, k], *gyr[inst, k], *mag[inst, k]),
                                       (3500,) if v2 else (), v2=v2))
        if k % 10 == 0:
            e = (0.01 * (k % 7), -0.02, 0.5 + 0.001 * k)
            w.add(t_rx + 2, w.frame("ATTITUDE", (int(t_boot[k]) + 1, *e, 0.0, 0.0, 0.0), v2=v2))
            att.append((int(t_boot[k]) + 1, *e))
        if k % 25 == 0:
            w.add(t_rx + 3, w.frame("SCALED_IMU", (int(t_boot[k]), 0, 0, -1000, 0, 0, 0, 0, 0, 0), (0,), v2=v2,
                                    sysid=2))
    path.write_bytes(bytes(w.out))
    return {"t_boot": t_boot, "acc": acc, "gyr": gyr, "mag": mag, "att": np.array(att), "writer": w}


@pytest.fixture(scope="module", params=[True, False], ids=["v2", "v1"])
def written(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("tlog") / "flight.tlog"
    return path, make_tlog(path, v2=request.param)


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _one_line_error(r, *needles) -> None:
    assert r.exit_code == 1, r.output
    assert r.stderr.startswith("attlog: error:") and r.stderr.count("\n") == 1 and "Traceback" not in r.output
    for s in needles:
        assert s in r.stderr, r.stderr


def test_crc_of_the_spec():
    """CRC-16/MCRF4XX check value ("123456789" → 0x6F91), and the reader's table-free version agrees."""
    from attlog.io.tlog import crc_bytes, crc_x25

    assert x25(b"123456789") == 0x6F91 and crc_bytes(b"123456789") == 0x6F91
    rows = np.frombuffer(b"123456789" * 3, np.uint8).reshape(3, 9)
    assert crc_x25(rows).tolist() == [0x6F91] * 3


def test_detected_by_its_records(written):
    path, _ = written
    head = path.read_bytes()[:65536]
    assert detect(head) == "tlog"
    assert detect(b"\x00" * 8 + head[8:]) != "tlog"  # a time stamp of 1970 is not a tlog's


def test_round_trip_is_exact(written):
    path, w = written
    log = read_log(str(path))
    t0 = int(w["t_boot"][0]) * 1000
    assert log.meta.format == "tlog" and log.meta.extra["imu_source"] == "SCALED_IMU"
    assert log.meta.extra["system_id"] == 1
    np.testing.assert_array_equal(log.imu.t, (w["t_boot"] * 1000 - t0) * 1e-6)
    np.testing.assert_array_equal(log.imu.omega_b, w["gyr"][0] * 1e-3)  # mrad/s → rad/s
    np.testing.assert_array_equal(log.imu.f_b, w["acc"][0] * (9.80665 * 1e-3))  # mG → m/s²
    np.testing.assert_array_equal(log.mag.m_b, w["mag"][0] * 0.1)  # mgauss → µT
    att = w["att"]
    np.testing.assert_array_equal(log.reference.t, (att[:, 0] * 1000 - t0) * 1e-6)
    e = np.column_stack([np.float32(att[:, k]).astype(np.float64) for k in (1, 2, 3)])
    np.testing.assert_array_equal(log.reference.q_nb, euler_to_quat(e))
    assert log.meta.extra["reference_source"] == "ATTITUDE (roll, pitch, yaw)"
    assert log.report.skipped == {}
    assert log.report.counts == {"SCALED_IMU messages of other systems (not read)": 40}
    assert log.meta.t0_utc_ns == (UNIX0 + t0 + 3000) * 1000  # the receive time of the first sample
    log2 = read_log(str(path), imu_instance=1)
    assert log2.meta.extra["imu_source"] == "SCALED_IMU2"
    np.testing.assert_array_equal(log2.imu.omega_b, w["gyr"][1] * 1e-3)
    np.testing.assert_array_equal(log2.mag.m_b, w["mag"][1] * 0.1)
    with pytest.raises(LogFormatError, match=r"no IMU instance 2 \(.*IMU instances: 0, 1;"):
        read_log(str(path), imu_instance=2)


def test_highres_imu_and_attitude_quaternion(tmp_path):
    w = TlogWriter()
    rng = np.random.default_rng(4)
    n = 300
    vals = (rng.normal(0, 0.1, (n, 9)) + [0, 0, -9.8, 0, 0, 0, 0.2, 0.05, 0.4]).astype(np.float32)
    for k in range(n):
        t = 5_000_000 + 4000 * k
        upd = 0x1FF if k % 4 == 0 else 0x3F  # the field is new in every fourth message
        for inst in (0, 1):
            w.add(UNIX0 + t, w.frame("HIGHRES_IMU", (t, *map(float, vals[k] + inst * GYRO_ONLY), 1000.0, 0.0, 0.0, 25.0, upd),
                                     (inst,)))
        if k % 5 == 0:
            w.add(UNIX0 + t + 1, w.frame("ATTITUDE_QUATERNION", (t // 1000, 0.5, 0.5, -0.5, 0.5, 0.0, 0.0, 0.0)))
    f = tmp_path / "hr.tlog"
    f.write_bytes(bytes(w.out))
    log = read_log(str(f), imu_instance=1)
    assert log.meta.extra["imu_source"] == "HIGHRES_IMU[1]" and len(log.imu) == n
    np.testing.assert_array_equal(log.imu.f_b, vals[:, 0:3].astype(np.float64))
    np.testing.assert_array_equal(log.imu.omega_b, (vals[:, 3:6] + np.float32(1)).astype(np.float64))
    np.testing.assert_array_equal(log.mag.m_b, vals[0::4, 6:9].astype(np.float64) * 100.0)  # gauss → µT
    assert len(log.mag) == n // 4
    np.testing.assert_array_equal(log.reference.q_nb, np.tile([0.5, 0.5, -0.5, 0.5], (n // 5, 1)))
    assert log.meta.extra["reference_source"] == "ATTITUDE_QUATERNION (q1..q4)"


def test_raw_imu_needs_its_scale(tmp_path):
    w = TlogWriter()
    n = 200
    for k in range(n):
        t = 1_000_000 + 10_000 * k
        w.add(UNIX0 + t, w.frame("RAW_IMU", (t, 10, -20, -4096, 3, 4, 5, 100, 200, 300), (0, 0)))
    f = tmp_path / "raw.tlog"
    f.write_bytes(bytes(w.out))
    r = invoke("run", f, "-o", tmp_path / "o.csv", "--no-plots")
    _one_line_error(r, "RAW_IMU, raw sensor counts", "--raw-scale GYRO,ACCEL,MAG")
    log = read_log(str(f), raw_scale="0.001,0.0024,0.15")
    np.testing.assert_array_equal(log.imu.omega_b, np.tile(np.array([3, 4, 5]) * 0.001, (n, 1)))
    np.testing.assert_array_equal(log.imu.f_b, np.tile(np.array([10, -20, -4096]) * 0.0024, (n, 1)))
    np.testing.assert_array_equal(log.mag.m_b, np.tile(np.array([100, 200, 300]) * 0.15, (n, 1)))
    assert log.meta.extra["raw_scale"] == [0.001, 0.0024, 0.15]
    r = invoke("info", f, "--raw-scale", "0.001,0.0024,0.15")
    assert r.exit_code == 0, r.output
    assert "tlog      200 frames" in r.stdout and "RAW_IMU 200" in r.stdout
    r = invoke("info", f, "--raw-scale", "0.001,x")
    assert r.exit_code == 2 and "--raw-scale" in r.output


def test_a_bad_crc_is_counted_and_dropped(written, tmp_path):
    path, w = written
    data = bytearray(path.read_bytes())
    # the 101st SCALED_IMU2 frame: flip one payload byte (its CRC no longer matches)
    log0 = read_log(str(path), imu_instance=1)
    target = 100
    pos, k = 0, 0
    while True:  # walk the records
        stx = data[pos + 8]
        length = data[pos + 9]
        size = 8 + (12 if stx == 0xFD else 8) + length + (13 if stx == 0xFD and data[pos + 10] & 1 else 0)
        msgid = data[pos + 15] if stx == 0xFD else data[pos + 13]
        if msgid == 116:
            if k == target:
                data[pos + 8 + (10 if stx == 0xFD else 6) + 5] ^= 0x40  # inside xgyro
                break
            k += 1
        pos += size
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(bytes(data))
    log = read_log(str(bad), imu_instance=1)
    assert log.report.skipped == {"bad CRC": 1}
    assert len(log.imu) == len(log0.imu) - 1
    keep = np.ones(len(w["t_boot"]), bool)
    keep[target] = False
    np.testing.assert_array_equal(log.imu.omega_b, w["gyr"][1][keep] * 1e-3)


def test_a_cut_file_and_junk_bytes(written, tmp_path):
    path, w = written
    data = path.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) // 2 + 5])
    log = read_log(str(cut))
    assert log.report.skipped == {"truncated file": 1}
    k = len(log.imu)
    assert 400 < k < 600
    np.testing.assert_array_equal(log.imu.omega_b, w["gyr"][0][:k] * 1e-3)
    # 37 junk bytes between two records: one resynchronisation, nothing else lost
    at = data.index(b"\xfd" if data[8] == 0xFD else b"\xfe", len(data) // 3) - 8
    while not 1_600_000_000_000_000 < int.from_bytes(data[at:at + 8], "big") < 1_800_000_000_000_000:
        at = data.index(data[8:9], at + 9) - 8
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(data[:at] + bytes(range(100, 137)) + data[at:])
    log = read_log(str(junk))
    assert log.report.skipped == {"corrupt record": 1, "bytes skipped": 37}
    np.testing.assert_array_equal(log.imu.omega_b, w["gyr"][0] * 1e-3)


def test_run_and_bad_input(written, tmp_path):
    path, _ = written
    out = tmp_path / "o.csv"
    r = invoke("run", path, "-o", out, "--no-plots", "-q")
    assert r.exit_code == 0, r.output
    r = invoke("compare", out, "--json")
    assert r.exit_code == 0, r.output
    w = TlogWriter()
    for k in range(5):
        w.add(UNIX0 + k, w.frame("HEARTBEAT", (0, 2, 3, 81, 4, 3)))
    f = tmp_path / "hb.tlog"
    f.write_bytes(bytes(w.out))
    _one_line_error(invoke("run", f, "-o", tmp_path / "x.csv", "--no-plots"), "no IMU instance 0", "5 frames")
    _one_line_error(invoke("run", f, "--format", "tlog", "--raw-scale", "1,1,1", "-o", tmp_path / "y.csv",
                           "--no-plots"), "no IMU instance 0")
    csv = tmp_path / "a.csv"
    csv.write_text("t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,-9.8\n0.01,0,0,0,0,0,-9.8\n")
    _one_line_error(invoke("run", csv, "--raw-scale", "1,1,1", "-o", tmp_path / "z.csv", "--no-plots"),
                    "applies to MAVLink tlogs only")


def test_a_second_session_days_later_is_read(tmp_path):
    """Two recordings in one file, the second three days later: every frame is read, nothing is
    counted as damage (the records after the jump agree with its new time)."""
    from attlog.io.tlog import walk_tlog

    a = make_tlog(tmp_path / "a.tlog", n=200)["writer"].out
    later = bytearray()
    pos = 0
    while pos < len(a):  # the same records, 3 days later
        stx, length = a[pos + 8], a[pos + 9]
        size = 8 + (12 if stx == 0xFD else 8) + length
        later += struct.pack(">Q", int.from_bytes(a[pos:pos + 8], "big") + 3 * 86_400_000_000) + a[pos + 8:pos + size]
        pos += size
    one = walk_tlog(bytes(a))
    both = walk_tlog(bytes(a) + bytes(later))
    assert both.skipped == {} and both.starts.size == 2 * one.starts.size
