"""CSV input/output layer: round trips, real files, damaged files, units, atomic writes."""
from __future__ import annotations

import gzip
import io
import math
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest

from attlog.conventions import STANDARD_GRAVITY
from attlog.errors import AttlogError, ConfigError, LogFormatError
from attlog.atomic import atomic_output, atomic_write
from attlog.io.tables.mapping import BROAD_HEADER, ColumnMapping, load_mapping
from attlog.io.tables.reader import REASONS, read_attitude_table, read_csv_log
from attlog.io.tables.writers import write_attitude_csv, write_attitude_parquet, write_log_csv
from attlog.types import AttitudeTrack, ImuLog, ImuSamples, LogMeta, MagSamples

DOCS = Path(__file__).resolve().parents[1] / "docs"
HEADER10 = "t,gx,gy,gz,ax,ay,az,mx,my,mz"


def _synthetic_log(t_imu0: float = 0.0, world: str = "ned", with_ref: bool = True) -> ImuLog:
    rng = np.random.default_rng(7)
    n_imu, n_mag = 300, 60
    t_imu = t_imu0 + np.arange(n_imu) * 0.01  # 100 Hz
    t_mag = 0.003 + np.arange(n_mag) * 0.05  # 20 Hz, offset clock
    omega = rng.normal(size=(n_imu, 3)) * 10.0 ** rng.integers(-12, 3, size=(n_imu, 3))
    f = rng.normal(size=(n_imu, 3)) * 9.8
    omega[5, 1] = np.nan  # non-finite values survive the trip
    f[7, 2] = np.inf
    omega[9, 0] = -0.0
    m = rng.normal(size=(n_mag, 3)) * 50.0
    ref = None
    if with_ref:
        q = rng.normal(size=(n_imu, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        ref = AttitudeTrack(t_imu, q, source="reference", world=world)
    meta = LogMeta(source="sim", format="sim", t0_utc_ns=1_700_000_000_123_456_789, extra={"t_first_s": 1234.5678})
    return ImuLog(ImuSamples(t_imu, omega, f), MagSamples(t_mag, m), ref, meta)


def _assert_same(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape
    assert a.tobytes() == b.tobytes()  # bit for bit (NaN payload and -0.0 included)


@pytest.mark.parametrize("name", ["log.csv", "log.csv.gz"])
def test_round_trip_exact(tmp_path: Path, name: str) -> None:
    log = _synthetic_log()
    out = write_log_csv(tmp_path / "sub" / name, log)
    assert out == tmp_path / "sub" / name
    back = read_csv_log(out)
    for a, b in [
        (log.imu.t, back.imu.t),
        (log.imu.omega_b, back.imu.omega_b),
        (log.imu.f_b, back.imu.f_b),
        (log.mag.t, back.mag.t),
        (log.mag.m_b, back.mag.m_b),
        (log.reference.t, back.reference.t),
        (log.reference.q_nb, back.reference.q_nb),
    ]:
        _assert_same(a, b)
    assert back.reference.world == "ned"  # the broad-like header does not win over the comment
    assert back.meta.body_frame == "FRD"
    assert back.meta.extra["t_first_s"] == 1234.5678
    assert back.meta.t0_utc_ns == 1_700_000_000_123_456_789
    assert back.meta.format == ("csv.gz" if name.endswith(".gz") else "csv")
    assert back.report.skipped == {"non-finite values": 2}
    assert back.report.rows == len(np.union1d(log.imu.t, log.mag.t))
    if name.endswith(".gz"):
        assert out.read_bytes()[:2] == b"\x1f\x8b"


def test_round_trip_keeps_time_base_not_starting_at_zero(tmp_path: Path) -> None:
    log = _synthetic_log(t_imu0=0.01, world="enu", with_ref=False)
    back = read_csv_log(write_log_csv(tmp_path / "x.csv", log))
    _assert_same(log.imu.t, back.imu.t)
    _assert_same(log.mag.t, back.mag.t)
    assert back.reference is None
    header = [ln for ln in (tmp_path / "x.csv").read_text().splitlines() if not ln.startswith("#")][0]
    assert header == HEADER10


def test_enu_reference_round_trip(tmp_path: Path) -> None:
    log = _synthetic_log(world="enu")
    path = write_log_csv(tmp_path / "x.csv", log)
    assert BROAD_HEADER in path.read_text().splitlines()
    assert read_csv_log(path).reference.world == "enu"


# ---------------------------------------------------------------------------------------------
# Real files


def _data_rows(path: Path) -> int:
    with gzip.open(path, "rt") as fh:
        return sum(1 for _ in fh) - 1


def test_broad_dev_files(shared_data: Path) -> None:
    files = sorted((shared_data / "broad-dev").glob("*.csv.gz"))
    files = [f for f in files if not f.name.endswith(".phases.csv")]
    if not files:
        pytest.skip("no broad-dev files")
    for f in files:
        log = read_csv_log(f)
        rows = _data_rows(f)
        assert len(log.imu) == rows and len(log.mag) == rows, f.name
        assert log.report.total_skipped == 0 and log.report.rows == rows
        rate = (len(log.imu) - 1) / (log.imu.t[-1] - log.imu.t[0])
        assert rate == pytest.approx(285.714, abs=0.01)
        assert (len(log.mag) - 1) / (log.mag.t[-1] - log.mag.t[0]) == pytest.approx(285.714, abs=0.01)
        assert log.imu.t[0] == 0.0 and log.meta.extra["t_first_s"] == 0.0
        ref = log.reference
        assert ref is not None and ref.world == "enu" and ref.source == "reference"
        assert 0.85 * rows < len(ref) <= rows
        assert np.allclose(np.linalg.norm(ref.q_nb, axis=1), 1.0, atol=1e-5)
        assert log.meta.body_frame == "sensor"
        # at rest at the start the accelerometer reads about +g on the sensor's up (z) axis
        assert 9.5 < np.median(log.imu.f_b[:200, 2]) < 10.2


def test_consumer_imu_files(shared_data: Path) -> None:
    files = sorted((shared_data / "consumer-imu").glob("*.csv.gz"))
    if not files:
        pytest.skip("no consumer-imu files")
    for f in files:
        log = read_csv_log(f)
        rows = _data_rows(f)
        assert len(log.imu) + len(log.mag) == rows, f.name
        assert log.report.total_skipped == 0
        assert log.reference is None
        imu_rate = (len(log.imu) - 1) / (log.imu.t[-1] - log.imu.t[0])
        mag_rate = (len(log.mag) - 1) / (log.mag.t[-1] - log.mag.t[0])
        assert imu_rate == pytest.approx(99.0, abs=1.5)
        assert mag_rate == pytest.approx(77.0, abs=1.5)
        assert min(log.imu.t[0], log.mag.t[0]) == 0.0
        assert np.all(np.diff(log.mag.t) > 0)


# ---------------------------------------------------------------------------------------------
# Damaged input

MESSY_LINES = [
    ("0.00,1,2,3,4,5,6,,,", None),
    ("0.005,,,,,,,10,20,30", None),
    ("0.01,1,2,3,4,5,6,,,", None),
    ("hello world", "wrong field count"),
    ("0.02,1,2,x,4,5,6,,,", "non-numeric"),
    ("0.03,1,2,3,4,5,,,,", "partial sensor row"),
    ("0.03,1,2,3,4,5,6,,,", None),
    ("0.03,1,2,3,4,5,6,,,", "duplicate time"),
    ("0.025,1,2,3,4,5,6,,,", "time not increasing"),
    ("0.015,,,,,,,11,21,31", None),
    ("0.04,nan,2,3,4,5,6,,,", "non-finite values"),
    ("inf,1,2,3,4,5,6,,,", "non-finite time"),
    (",1,2,3,4,5,6,,,", "non-finite time"),
    ("# a comment in the middle", "comment line"),
    ("0.05,,,,,,,,,", "no sensor data"),
    ("0.045,,,,,,,12,22,", "partial sensor row"),
    ("0.06,1,2,3,4,5,6,12,22", "wrong field count"),  # truncated last line
]


@pytest.mark.parametrize("with_garbage", [True, False])  # text fallback path / typed fast path
def test_damaged_rows_counted_by_reason(tmp_path: Path, with_garbage: bool) -> None:
    lines = [(ln, r) for ln, r in MESSY_LINES if with_garbage or r != "non-numeric"]
    path = tmp_path / "messy.csv"
    path.write_text(HEADER10 + "\n" + "\n".join(ln for ln, _ in lines) + "\n")
    log = read_csv_log(path)
    expected: dict[str, int] = {}
    for _, r in lines:
        if r:
            expected[r] = expected.get(r, 0) + 1
    assert log.report.skipped == expected
    assert list(log.report.skipped) == [r for r in REASONS if r in expected]  # stable order
    assert log.report.rows == len(lines)
    np.testing.assert_array_equal(log.imu.t, [0.0, 0.01, 0.03, 0.04])
    np.testing.assert_array_equal(log.mag.t, [0.005, 0.015])
    np.testing.assert_array_equal(log.imu.omega_b[:3], [[1, 2, 3]] * 3)
    assert np.isnan(log.imu.omega_b[3, 0]) and log.imu.omega_b[3, 1] == 2.0
    np.testing.assert_array_equal(log.mag.m_b, [[10, 20, 30], [11, 21, 31]])
    assert "wrong field count" in log.report.summary_line()


def test_forward_spike_drops_only_the_spike(tmp_path: Path) -> None:
    times = [0, 1, 2, 100, 3, 4, 5]
    path = tmp_path / "spike.csv"
    path.write_text("t,gx,gy,gz,ax,ay,az\n" + "".join(f"{t},0,0,0,0,0,-9.8\n" for t in times))
    log = read_csv_log(path)
    np.testing.assert_array_equal(log.imu.t, [0, 1, 2, 3, 4, 5])
    assert log.report.skipped == {"time not increasing": 1}
    assert log.mag is None and log.reference is None


def test_truncated_gzip_keeps_the_head(tmp_path: Path) -> None:
    body = HEADER10 + "\n" + "".join(f"{k * 0.01:.2f},1,2,3,4,5,6,7,8,9\n" for k in range(5000))
    blob = gzip.compress(body.encode())
    path = tmp_path / "cut.csv.gz"
    path.write_bytes(blob[: len(blob) // 2])
    log = read_csv_log(path)
    assert 100 < len(log.imu) < 5000
    assert log.report.skipped.get("truncated file") == 1
    assert log.meta.extra["truncated"] is True


def test_gzip_detected_by_content(tmp_path: Path) -> None:
    path = tmp_path / "plain_name.csv"
    path.write_bytes(gzip.compress(b"t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,1\n1,0,0,0,0,0,1\n"))
    assert len(read_csv_log(path).imu) == 2


def test_crlf_and_bom(tmp_path: Path) -> None:
    path = tmp_path / "win.csv"
    path.write_bytes(b"\xef\xbb\xbft,gx,gy,gz,ax,ay,az\r\n0,1,0,0,0,0,1\r\n1,1,0,0,0,0,1\r\n")
    log = read_csv_log(path)
    np.testing.assert_array_equal(log.imu.t, [0, 1])
    assert log.report.total_skipped == 0


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("t,gx,gy,ax,ay,az,mx\n0,1,2,3,4,5,6\n", "gz"),
        ("time,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,6\n", "required column(s) t"),
        ("t,gx,gy,gz,ax,ay,az,mx,my\n0,1,2,3,4,5,6,7,8\n", "lacks column(s) mz"),
        ("t,gx,gy,gz,ax,ay,az,gx\n0,1,2,3,4,5,6,7\n", "'gx' appears more than once"),
        ("", "empty file"),
        ("\n\n# only: comments\n", "empty file"),
        (HEADER10 + "\n", "no IMU rows"),
        (HEADER10 + "\n0,,,,,,,1,2,3\n", "no IMU rows"),
        (HEADER10 + "\n0,1,2,3,4,5,6,,,\n", "only 1 IMU sample"),
        (HEADER10 + "\n0,1,2,3,4,5,6,,,\n0,1,2,3,4,5,6,,,\n", "only 1 IMU sample"),
    ],
)
def test_format_errors_name_the_path(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(LogFormatError) as err:
        read_csv_log(path)
    msg = str(err.value)
    assert needle in msg and str(path) in msg and "\n" not in msg


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match="no such file"):
        read_csv_log(tmp_path / "nope.csv")
    with pytest.raises(LogFormatError, match="directory"):
        read_csv_log(tmp_path)
    (tmp_path / "bad.gz").write_bytes(b"\x1f\x8b\x08garbage-garbage")
    with pytest.raises(LogFormatError, match="gzip"):
        read_csv_log(tmp_path / "bad.gz")


def test_random_bytes_never_leak_library_errors(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    good = (HEADER10 + "\n" + "".join(f"{k},1,2,3,4,5,6,7,8,9\n" for k in range(50))).encode()
    for i in range(30):
        data = bytearray(good)
        for pos in rng.integers(0, len(data), size=int(rng.integers(1, 40))):
            data[pos] = int(rng.integers(0, 256))
        path = tmp_path / f"fuzz{i}.csv"
        path.write_bytes(bytes(data))
        try:
            log = read_csv_log(path)
        except LogFormatError:
            continue
        assert len(log.imu) >= 2 and np.all(np.diff(log.imu.t) > 0)


# ---------------------------------------------------------------------------------------------
# stdin, units, mapping


class _FakeStdin:
    def __init__(self, data: bytes) -> None:
        self.buffer = io.BytesIO(data)


def test_stdin(monkeypatch: pytest.MonkeyPatch) -> None:
    text = "t,gx,gy,gz,ax,ay,az\n5,1,2,3,4,5,6\n5.5,1,2,3,4,5,6\n"
    monkeypatch.setattr(sys, "stdin", _FakeStdin(text.encode()))
    log = read_csv_log("-")
    np.testing.assert_array_equal(log.imu.t, [0.0, 0.5])
    assert log.meta.extra["t_first_s"] == 5.0 and log.meta.source == "<stdin>"
    monkeypatch.setattr(sys, "stdin", io.StringIO(text))  # a text stream without .buffer
    assert len(read_csv_log("-").imu) == 2


def test_units_mapping_hand_cases(tmp_path: Path) -> None:
    path = tmp_path / "units.csv"
    path.write_text(
        "time_ms,wx,wy,wz,fx,fy,fz,bx,by,bz\n"
        "1000,90,0,-180,0,0,1,50000,0,-20000\n"
        "1010,0,45,0,1,0,0,,,\n"
        "1015,,,,,,,0,1000,0\n"
    )
    mapping = ColumnMapping(
        t="time_ms", gyro=("wx", "wy", "wz"), accel=("fx", "fy", "fz"), mag=("bx", "by", "bz"),
        quat=(), time_scale=1e-3, gyro_unit="deg/s", accel_unit="g", mag_unit="nT",
    )
    log = read_csv_log(path, mapping)
    np.testing.assert_allclose(log.imu.t, [0.0, 0.01], atol=1e-15)
    np.testing.assert_allclose(log.mag.t, [0.0, 0.015], atol=1e-15)
    assert log.meta.extra["t_first_s"] == pytest.approx(1.0)
    np.testing.assert_allclose(log.imu.omega_b, [[math.pi / 2, 0, -math.pi], [0, math.pi / 4, 0]])
    np.testing.assert_allclose(log.imu.f_b, [[0, 0, STANDARD_GRAVITY], [STANDARD_GRAVITY, 0, 0]])
    np.testing.assert_allclose(log.mag.m_b, [[50.0, 0, -20.0], [0, 1.0, 0]])

    flipped = read_csv_log(path, ColumnMapping(
        t="time_ms", gyro=("wx", "wy", "wz"), accel=("fx", "fy", "fz"), mag=(), quat=(),
        time_scale=1e-3, accel_unit="g", accel_sign=-1,
    ))
    np.testing.assert_allclose(flipped.imu.f_b[0], [0, 0, -STANDARD_GRAVITY])
    assert flipped.mag is None


def test_body_rotation_applies_to_sensors_and_reference(tmp_path: Path) -> None:
    path = tmp_path / "flu.csv"
    path.write_text(
        "t,gx,gy,gz,ax,ay,az,mx,my,mz,qw,qx,qy,qz\n"
        "0,1,2,3,0,0,9.8,10,20,30,1,0,0,0\n"
        "0.01,1,2,3,0,0,9.8,10,20,30,1,0,0,0\n"
    )
    log = read_csv_log(path, ColumnMapping(body_rotation="flu_to_frd"))
    np.testing.assert_array_equal(log.imu.omega_b[0], [1, -2, -3])
    np.testing.assert_array_equal(log.imu.f_b[0], [0, 0, -9.8])  # level FRD reads [0, 0, -g]
    np.testing.assert_array_equal(log.mag.m_b[0], [10, -20, -30])
    # sensor frame == world (q_ws = 1) ⇒ q_wb = q(C_sb) = 180° about x
    np.testing.assert_allclose(log.reference.q_nb[0], [0, 1, 0, 0], atol=1e-15)
    assert log.reference.world == "ned"  # explicit mapping: its reference_world, not "broad"
    with pytest.raises(ConfigError, match="body_rotation"):
        ColumnMapping(body_rotation=[[1, 0, 0], [0, 1, 0], [0, 0, -1]])  # a reflection


def test_mapping_presets_and_comment_overrides(tmp_path: Path) -> None:
    assert ColumnMapping.preset("broad").reference_world == "enu"
    assert ColumnMapping().reference_world == "ned"
    rows = "0,0,0,0,0,0,9.8,1,2,3,1,0,0,0\n0.01,0,0,0,0,0,9.8,1,2,3,1,0,0,0\n"
    p = tmp_path / "a.csv"
    p.write_text(BROAD_HEADER + "\n" + rows)
    assert read_csv_log(p).reference.world == "enu"
    p.write_text("# reference_world: ned\n" + BROAD_HEADER + "\n" + rows)
    assert read_csv_log(p).reference.world == "ned"
    p.write_text("# mapping: default\n" + BROAD_HEADER + "\n" + rows)
    assert read_csv_log(p).reference.world == "ned"
    p.write_text("t,gx,gy,gz,ax,ay,az,qw,qx,qy,qz\n" + "0,0,0,0,0,0,9.8,1,0,0,0\n0.1,0,0,0,0,0,9.8,1,0,0,0\n")
    assert read_csv_log(p).reference.world == "ned"  # not the broad header
    p.write_text("# reference_world: up\n" + BROAD_HEADER + "\n" + rows)
    with pytest.raises(LogFormatError, match="reference_world"):
        read_csv_log(p)


def test_load_mapping_toml(tmp_path: Path) -> None:
    example = load_mapping(DOCS / "mapping-example.toml")
    assert example.t == "time_us" and example.time_scale == 1e-6 and example.gyro_unit == "deg/s"
    assert example.quat == () and example.rotation_matrix is not None
    p = tmp_path / "m.toml"
    p.write_text('preset = "broad"\nt = "time"\n')
    m = load_mapping(p)
    assert m.t == "time" and m.reference_world == "enu"
    p.write_text('t = "time"\ngyro_units = "deg/s"\n')
    with pytest.raises(ConfigError, match="gyro_units"):
        load_mapping(p)
    p.write_text('mag_unit = "gauss"\n')
    with pytest.raises(ConfigError, match="mag_unit"):
        load_mapping(p)
    p.write_text('gyro = ["a", "b"]\n')
    with pytest.raises(ConfigError, match="gyro"):
        load_mapping(p)
    p.write_text("t = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_mapping(p)
    with pytest.raises(ConfigError, match="no such"):
        load_mapping(tmp_path / "none.toml")


def test_reads_200k_rows_across_read_blocks(tmp_path: Path) -> None:
    """A file of several of the reader's blocks (12 MB): every row, in order, with its values.
    The read rate is a figure of benchmarks/bench_readers.py."""
    n = 200_000
    rng = np.random.default_rng(0)
    cols = {"t": np.arange(n) * 0.005}
    for name in ("gx", "gy", "gz", "ax", "ay", "az"):
        cols[name] = np.round(rng.normal(size=n), 6)
    path = tmp_path / "big.csv"
    pacsv.write_csv(pa.table(cols), path, pacsv.WriteOptions(quoting_header="none"))
    assert path.stat().st_size > 2 * (1 << 22)
    log = read_csv_log(path)
    assert len(log.imu) == n
    np.testing.assert_array_equal(log.imu.t, cols["t"])
    np.testing.assert_array_equal(log.imu.omega_b, np.column_stack([cols[k] for k in ("gx", "gy", "gz")]))
    np.testing.assert_array_equal(log.imu.f_b, np.column_stack([cols[k] for k in ("ax", "ay", "az")]))


# ---------------------------------------------------------------------------------------------
# Output tables and atomic writes


def _table() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(11)
    q = rng.normal(size=(50, 4))
    return {
        "t": np.arange(50) * 0.01,
        "q_w": q[:, 0], "q_x": q[:, 1], "q_y": q[:, 2], "q_z": q[:, 3],
        "yaw_deg": np.where(np.arange(50) == 3, np.nan, rng.normal(size=50) * 100),
        "flags": (np.arange(50) % 4).astype(np.uint8),
    }


@pytest.mark.parametrize("name", ["att.csv", "att.csv.gz", "att.parquet"])
def test_attitude_table_round_trip(tmp_path: Path, name: str) -> None:
    cols = _table()
    meta = {"attlog_version": "0.1.0", "quaternion": "Hamilton, scalar first", "input": "a: b.csv"}
    writer = write_attitude_parquet if name.endswith(".parquet") else write_attitude_csv
    path = writer(tmp_path / name, cols, meta)
    back, back_meta = read_attitude_table(path)
    assert list(back) == list(cols)
    for k in cols:
        if k == "flags":
            np.testing.assert_array_equal(back[k], cols[k])
        else:
            _assert_same(back[k], cols[k])
    assert back_meta == meta
    if name == "att.csv":
        lines = path.read_text().splitlines()
        assert lines[0] == "# attlog_version: 0.1.0" and lines[3] == ",".join(cols)
        assert ",nan," in lines[4 + 3]


def test_attitude_csv_to_stdout(capsysbinary: pytest.CaptureFixture[bytes]) -> None:
    assert write_attitude_csv("-", {"t": np.array([0.0, 0.5]), "roll_deg": np.array([1.25, -3.0])}, {"k": "v"}) is None
    out = capsysbinary.readouterr().out.decode()
    assert out.splitlines() == ["# k: v", "t,roll_deg", "0,1.25", "0.5,-3"]


def test_comment_lines_skipped_by_log_reader(tmp_path: Path) -> None:
    cols = {k: np.arange(3.0) for k in ("t", "gx", "gy", "gz", "ax", "ay", "az")}
    path = write_attitude_csv(tmp_path / "x.csv", cols, {"note": "hello"})
    log = read_csv_log(path)
    assert len(log.imu) == 3 and log.meta.extra["comments"] == {"note": "hello"}


def test_atomic_write_success_and_failure(tmp_path: Path) -> None:
    target = tmp_path / "deep" / "dir" / "out.txt"
    assert atomic_write(target, lambda fh: fh.write("hello")) == target
    assert target.read_text() == "hello"

    def boom(fh: io.TextIOBase) -> None:
        fh.write("partial")
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        atomic_write(target, boom)
    assert target.read_text() == "hello"  # old content intact
    fresh = tmp_path / "fresh.bin"
    with pytest.raises(KeyboardInterrupt):
        with atomic_output(fresh) as tmp:
            tmp.write_bytes(b"x")
            raise KeyboardInterrupt
    assert not fresh.exists()
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["out.txt"]  # no temp left
    atomic_write(fresh, lambda fh: fh.write(b"\x00\x01"), binary=True)
    assert fresh.read_bytes() == b"\x00\x01"


def test_writers_leave_no_file_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "att.csv"
    with pytest.raises(ValueError):
        write_attitude_csv(target, {"t": np.arange(3.0), "x": np.arange(4.0)}, {})
    with pytest.raises(ValueError):
        write_attitude_csv(target, {"t": np.arange(3.0)}, {"bad:key": "v"})
    assert list(tmp_path.iterdir()) == []


def test_protect_refuses_to_overwrite_input(tmp_path: Path) -> None:
    src = tmp_path / "in.csv"
    src.write_text("original")
    with pytest.raises(AttlogError, match="refusing to overwrite the input"):
        atomic_write(src, lambda fh: fh.write("new"), protect=[src])
    with pytest.raises(AttlogError, match="refusing to overwrite the input"):
        write_attitude_csv(tmp_path / "." / "in.csv", {"t": np.arange(2.0)}, {}, protect=[src])
    with pytest.raises(AttlogError, match="refusing to overwrite the input"):
        write_log_csv(src, _synthetic_log(), protect=["-", src])
    assert src.read_text() == "original"
    atomic_write(tmp_path / "other.csv", lambda fh: fh.write("ok"), protect=[src])
