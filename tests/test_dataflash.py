"""ArduPilot DataFlash input (attlog.io.dataflash): logs written here by a small DataFlash
writer (FMT records, then messages) whose samples are known, read back exactly, run through the
filter against their ATT attitude, and damaged (cut, a corrupt header byte)."""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from attlog.cli import app
from attlog.compare import compare_tracks, load_attitude, load_table_reference
from attlog.errors import LogFormatError
from attlog.geometry.euler import euler_to_quat
from attlog.io.formats import detect
from attlog.io.readers import read_log
from attlog.io.tables.reader import read_attitude_table
from attlog.schema import COLUMN_NAMES, REFERENCE_COLUMN_NAMES

runner = CliRunner()
HEAD = b"\xa3\x95"
#: DataFlash format characters → struct codes.
_CODES = {"b": "b", "B": "B", "h": "h", "H": "H", "i": "i", "I": "I", "f": "f", "d": "d", "n": "4s", "N": "16s",
          "Z": "64s", "c": "h", "C": "H", "e": "i", "E": "I", "L": "i", "M": "B", "q": "q", "Q": "Q"}


class DataFlashWriter:
    """Messages of a DataFlash log: FMT records (type 128) and messages of the types they describe."""

    def __init__(self) -> None:
        self.out = bytearray()
        self.types: dict[str, tuple[int, str]] = {}
        self.fmt("FMT", 128, "BBnNZ", "Type,Length,Name,Format,Columns")

    def fmt(self, name: str, typ: int, fmt: str, columns: str) -> None:
        code = "<" + "".join(_CODES[c] for c in fmt)
        length = 3 + struct.calcsize(code)
        self.out += HEAD + bytes([128]) + struct.pack("<BB4s16s64s", typ, length, name.encode(), fmt.encode(),
                                                      columns.encode())
        self.types[name] = (typ, code)

    def msg(self, name: str, *values) -> None:
        typ, code = self.types[name]
        self.out += HEAD + bytes([typ]) + struct.pack(code, *values)


def _mag_body(yaw_deg: float, declination_deg: float, field_mg=(200.0, 0.0, 400.0)) -> np.ndarray:
    """The field (mG) a level vehicle heading yaw_deg (true) reads, north component turned by the declination."""
    d, y = np.radians(declination_deg), np.radians(yaw_deg)
    m_n = np.array([field_mg[0] * np.cos(d), field_mg[0] * np.sin(d), field_mg[2]])
    c, s = np.cos(y), np.sin(y)
    return np.array([c * m_n[0] + s * m_n[1], -s * m_n[0] + c * m_n[1], m_n[2]])


def make_log(path: Path, *, seconds: float = 20.0, yaw_deg: float = 30.0, declination_rad: float = 0.2,
             seed: int = 3) -> dict[str, np.ndarray]:
    """A level vehicle at rest heading yaw_deg: IMU instances 0 and 1 at 400 Hz, MAG at 50 Hz
    (int16 mG), ATT at 10 Hz (centidegrees); COMPASS_DEC and AHRS_ORIENTATION. Returns what was
    written (float32 values as written)."""
    rng = np.random.default_rng(seed)
    w = DataFlashWriter()
    w.fmt("PARM", 64, "QNf", "TimeUS,Name,Value")
    w.fmt("IMU", 65, "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    w.fmt("MAG", 66, "QBhhh", "TimeUS,I,MagX,MagY,MagZ")
    w.fmt("ATT", 67, "QccC", "TimeUS,Roll,Pitch,Yaw")
    w.fmt("MSG", 68, "QZ", "TimeUS,Message")
    t0 = 5_000_000
    w.msg("PARM", t0 - 10, b"COMPASS_DEC", declination_rad)
    w.msg("PARM", t0 - 9, b"AHRS_ORIENTATION", 0.0)
    w.msg("MSG", t0 - 8, b"ArduCopter V4.5.0 (test)")
    n = int(seconds * 400)
    t_imu = t0 + np.arange(n, dtype=np.int64) * 2500
    gyro = (rng.normal(0, 0.002, (n, 3)) + [0.001, -0.002, 0.0005]).astype(np.float32)
    acc = (rng.normal(0, 0.03, (n, 3)) + [0.0, 0.0, -9.80665]).astype(np.float32)
    m_b = _mag_body(yaw_deg, np.degrees(declination_rad))
    mag_t, mag = [], []
    att_t, att = [], []
    for k in range(n):
        for inst in (0, 1):
            g = gyro[k] if inst == 0 else gyro[k] * 2
            w.msg("IMU", int(t_imu[k]) + inst, inst, *map(float, g), *map(float, acc[k]))
        if k % 8 == 3:
            v = np.round(m_b + rng.normal(0, 2.0, 3)).astype(np.int16)
            w.msg("MAG", int(t_imu[k]) + 300, 0, *map(int, v))
            mag_t.append(int(t_imu[k]) + 300)
            mag.append(v)
        if k % 40 == 7:
            e = (0, 0, int(round(yaw_deg * 100)))
            w.msg("ATT", int(t_imu[k]) + 100, *e)
            att_t.append(int(t_imu[k]) + 100)
            att.append(e)
    path.write_bytes(bytes(w.out))
    return {"t_imu": t_imu, "gyro": gyro, "acc": acc, "t_mag": np.array(mag_t), "mag": np.array(mag),
            "t_att": np.array(att_t), "att": np.array(att, dtype=np.float64)}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    path = tmp_path_factory.mktemp("dataflash") / "flight.bin"
    return path, make_log(path)


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_detected_by_its_first_fmt_record(written):
    path, _ = written
    assert detect(path.read_bytes()[:65536]) == "dataflash"


def test_round_trip_is_exact(written):
    path, w = written
    log = read_log(str(path))
    t0 = int(w["t_imu"][0])
    assert log.meta.format == "dataflash" and log.meta.extra["t_first_s"] == t0 * 1e-6
    assert len(log.imu) == len(w["t_imu"])
    np.testing.assert_array_equal(log.imu.t, (w["t_imu"] - t0) * 1e-6)
    np.testing.assert_array_equal(log.imu.omega_b, w["gyro"].astype(np.float64))
    np.testing.assert_array_equal(log.imu.f_b, w["acc"].astype(np.float64))
    np.testing.assert_array_equal(log.mag.t, (w["t_mag"] - t0) * 1e-6)
    np.testing.assert_array_equal(log.mag.m_b, w["mag"].astype(np.float64) * 0.1)  # mG → µT
    np.testing.assert_array_equal(log.reference.t, (w["t_att"] - t0) * 1e-6)
    np.testing.assert_allclose(log.reference.q_nb, euler_to_quat(np.radians(w["att"] * 0.01)), atol=1e-15)
    assert log.meta.extra["world"].declination_deg == pytest.approx(np.degrees(np.float32(0.2)))
    assert log.meta.extra["parameters"] == {"COMPASS_DEC": float(np.float32(0.2)), "AHRS_ORIENTATION": 0.0}
    assert log.report.skipped == {}
    assert log.meta.extra["imu_source"] == "IMU[0]" and log.meta.extra["mag_source"] == "MAG[0]"


def test_instances(written):
    path, w = written
    log = read_log(str(path), imu_instance=1)
    np.testing.assert_array_equal(log.imu.omega_b, (w["gyro"] * 2).astype(np.float64))
    assert log.meta.extra["t_first_s"] == (w["t_imu"][0] + 1) * 1e-6  # its first sample is the log's first
    np.testing.assert_array_equal(log.imu.t, (w["t_imu"] - w["t_imu"][0]) * 1e-6)
    with pytest.raises(LogFormatError, match=r"no IMU instance 2 \(IMU instances: 0, 1;"):
        read_log(str(path), imu_instance=2)
    with pytest.raises(LogFormatError, match=r"no magnetometer instance 1 \(MAG instances: 0\)"):
        read_log(str(path), mag_instance=1)


def test_older_logs_number_their_instances_in_the_name(tmp_path):
    w = DataFlashWriter()
    w.fmt("IMU", 65, "Qffffff", "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    w.fmt("IMU2", 66, "Qffffff", "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    for k in range(50):
        w.msg("IMU", 1000 + 2500 * k, 0.0, 0.0, 0.0, 0.0, 0.0, -9.75)
        w.msg("IMU2", 1001 + 2500 * k, 0.5, 0.0, 0.0, 0.0, 0.0, -9.75)
    f = tmp_path / "old.bin"
    f.write_bytes(bytes(w.out))
    assert np.all(read_log(str(f)).imu.omega_b[:, 0] == 0.0)
    log2 = read_log(str(f), imu_instance=1)
    assert log2.meta.extra["imu_source"] == "IMU2" and np.all(log2.imu.omega_b[:, 0] == 0.5)
    assert log2.mag is None and log2.reference is None


def test_run_agrees_with_att(written, tmp_path):
    """Level at rest heading 30° true, the field turned by COMPASS_DEC (11.46°): attlog's
    attitude is ATT's (measured: total error max 0.041°, RMSE 0.020°)."""
    path, _ = written
    out = tmp_path / "o.csv"
    r = invoke("run", path, "-o", out, "--no-plots")
    assert r.exit_code == 0, r.output
    assert "declination 11.5° (from the log's metadata)" in r.output
    cols, meta = read_attitude_table(out)
    assert list(cols) == list(COLUMN_NAMES) + list(REFERENCE_COLUMN_NAMES)
    assert "ATT (Roll, Pitch, Yaw)" in meta["reference"]
    est, (ref, decl) = load_attitude(str(out)), load_table_reference(str(out))
    assert decl == pytest.approx(np.degrees(np.float32(0.2)))
    c = compare_tracks(est, ref)
    assert c.stats["total"].max < 0.08 and c.stats["inclination"].max < 0.06, c.stats
    assert np.nanmedian(cols["ref_yaw_deg"]) == pytest.approx(30.0)
    r = invoke("compare", out, "--json")
    assert r.exit_code == 0 and json.loads(r.stdout)["heading"]["rmse"] < 0.03


def test_info_lists_message_types_and_parameters(written):
    path, _ = written
    r = invoke("info", path)
    assert r.exit_code == 0, r.output
    assert "from      imu IMU[0], mag MAG[0], reference ATT (Roll, Pitch, Yaw)" in r.stdout
    assert "IMU instances 0, 1, MAG instances 0; no damage found" in r.stdout
    assert "COMPASS_DEC=0.2" in r.stdout and "IMU  16000 msgs  800.0 Hz  (QBffffff)" in r.stdout


def test_a_cut_file_keeps_what_precedes_the_cut(written, tmp_path):
    path, w = written
    data = path.read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[: len(data) // 2 + 7])  # inside a message
    log = read_log(str(cut))
    assert log.report.skipped == {"truncated file": 1}
    k = len(log.imu)
    assert 3000 < k < len(w["t_imu"])
    np.testing.assert_array_equal(log.imu.omega_b, w["gyro"][:k].astype(np.float64))


def test_a_corrupt_header_byte_is_counted_not_fatal(written, tmp_path):
    path, w = written
    data = bytearray(path.read_bytes())
    at = data.find(HEAD + bytes([65]), len(data) // 3)  # an IMU message a third into the file
    data[at] ^= 0xFF
    bad = tmp_path / "bad.bin"
    bad.write_bytes(bytes(data))
    log = read_log(str(bad))
    assert log.report.skipped["corrupt message"] == 1 and log.report.skipped["bytes skipped"] > 0
    n = len(w["t_imu"])
    assert n - 2 <= len(log.imu) < n  # the damaged message (and at most the one before it)
    kept = np.searchsorted(w["t_imu"], np.round(log.imu.t * 1e6).astype(np.int64) + w["t_imu"][0])
    np.testing.assert_array_equal(log.imu.omega_b, w["gyro"][kept].astype(np.float64))  # as written
    r = invoke("run", bad, "-o", tmp_path / "o.csv", "--no-plots")  # without -q: the read report is printed
    assert r.exit_code == 0 and "corrupt message: 1" in r.stderr


def test_bad_input_is_one_line(tmp_path):
    for name, data in (("junk.bin", b"\xa3\x95\x80" + bytes(range(256)) * 8), ("fmt_only.bin", b"\xa3\x95\x80")):
        f = tmp_path / name
        f.write_bytes(data)
        r = invoke("run", f, "-o", tmp_path / "o.csv", "--no-plots")
        assert r.exit_code == 1, r.output
        assert r.stderr.startswith("attlog: error:") and r.stderr.count("\n") == 1 and "Traceback" not in r.output
        assert "no IMU instance 0" in r.stderr
