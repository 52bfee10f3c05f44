"""PX4 ULog input (attlog.io.ulog): the real logs of ../shared/data/px4-ulog (skipped when
absent), read against pyulog's own view of them, run through the filter and compared with
PX4's onboard attitude (vehicle_attitude), damaged copies in tmp_path, and the CLI."""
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
from attlog.io.formats import FORMATS, detect
from attlog.io.readers import read_log
from attlog.io.tables.reader import read_attitude_table
from attlog.io.ulog import scan_messages
from attlog.schema import COLUMN_NAMES, REFERENCE_COLUMN_NAMES

pyulog = pytest.importorskip("pyulog")

runner = CliRunner()
SMALL = "sample_log_small.ulg"  # CubeOrange, PX4 v1.11.2: vehicle_magnetometer, dropout, EKF2_MAG_DECL 3.99°
APPENDED = "sample_appended_multiple.ulg"  # PX4FMU-v4pro, v1.6 era: mag inside sensor_combined, appended data


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def px4(shared_data) -> Path:
    d = shared_data / "px4-ulog"
    if not (d / SMALL).is_file() or not (d / APPENDED).is_file():
        pytest.skip(f"PX4 ULog samples not found in {d}")
    return d


@pytest.fixture(scope="module")
def small(px4):
    return read_log(str(px4 / SMALL))


@pytest.fixture(scope="module")
def appended(px4):
    return read_log(str(px4 / APPENDED))


def _pyulog(path: Path, topic: str, instance: int = 0):
    return pyulog.ULog(str(path), [topic]).get_dataset(topic, instance).data


def _vec(d, name: str) -> np.ndarray:
    return np.column_stack([d[f"{name}[{i}]"].astype(np.float64) for i in range(3)])


def _bare_error(r) -> None:
    assert r.exit_code == 1, (r.exit_code, r.output)
    assert r.stderr.startswith("attlog: error:") and r.stderr.count("\n") == 1
    assert "Traceback" not in r.output


# ------------------------------------------------------------------------------------------
# detection and reading
# ------------------------------------------------------------------------------------------


def test_ulog_is_detected_by_its_magic(px4):
    head = (px4 / SMALL).read_bytes()[:65536]
    assert head.startswith(b"ULog\x01\x12\x35") and detect(head) == "ulog"
    assert FORMATS["ulog"].MAGIC == b"ULog\x01\x12\x35"
    assert detect(b"ULog\x00\x00\x00" + bytes(100)) is None  # magic, not the first bytes of a name


def test_samples_are_those_pyulog_reads_in_si_units(px4, small):
    sc = _pyulog(px4 / SMALL, "sensor_combined")
    mag = _pyulog(px4 / SMALL, "vehicle_magnetometer")
    att = _pyulog(px4 / SMALL, "vehicle_attitude")
    assert len(small.imu) == len(sc["timestamp"]) == 1298
    assert len(small.mag) == len(mag["timestamp"]) == 319
    assert len(small.reference) == len(att["timestamp"]) == 1298
    t0 = small.meta.extra["t_first_s"]
    assert t0 == min(sc["timestamp"][0], mag["timestamp"][0], att["timestamp"][0]) * 1e-6  # the log's own clock
    np.testing.assert_allclose(small.imu.t + t0, sc["timestamp"] * 1e-6, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(small.imu.omega_b, _vec(sc, "gyro_rad"))
    np.testing.assert_array_equal(small.imu.f_b, _vec(sc, "accelerometer_m_s2"))
    np.testing.assert_array_equal(small.mag.m_b, _vec(mag, "magnetometer_ga") * 100.0)  # gauss → µT
    q = np.column_stack([att[f"q[{i}]"].astype(np.float64) for i in range(4)])
    np.testing.assert_array_equal(small.reference.q_nb, q)
    assert small.reference.world == "ned" and small.meta.body_frame == "FRD" and small.meta.format == "ulog"
    assert small.meta.extra["imu_source"] == "sensor_combined[0]"
    assert small.meta.extra["mag_source"] == "vehicle_magnetometer[0]"


def test_frames_are_frd_ned_as_the_data_show(small, appended):
    """At rest before takeoff a level vehicle reads f ≈ [0, 0, −g] (FRD: z down), and PX4's
    attitude turns the body's down to NED's +z."""
    takeoff = 22.683736 - small.meta.extra["t_first_s"]  # "[commander] Takeoff detected"
    rest = small.imu.t < takeoff
    f = small.imu.f_b[rest]
    assert rest.sum() > 300
    assert abs(np.linalg.norm(f, axis=1).mean() - 9.80665) < 0.25  # 9.62 m/s² measured
    assert f[:, 2].mean() < -9.5 and np.all(np.abs(f[:, :2].mean(axis=0)) < 0.3)
    for log in (small, appended):
        fz = log.imu.f_b[:, 2]
        assert np.median(fz) < -9.5
        # the onboard attitude turns the body's down (−f) to +z of NED
        from attlog.geometry.quaternion import quat_rotate, quat_slerp

        q = quat_slerp(log.imu.t, log.reference.t, log.reference.q_nb)
        ok = np.all(np.isfinite(q), axis=1)
        down = -log.imu.f_b[ok] / np.linalg.norm(log.imu.f_b[ok], axis=1, keepdims=True)
        assert np.median(quat_rotate(q[ok], down)[:, 2]) > 0.999


def test_declination_dropouts_and_time_base_are_in_the_metadata(small):
    assert small.meta.extra["world"].declination_deg == pytest.approx(3.99082088470459)
    assert small.meta.extra["declination_from"] == "EKF2_MAG_DECL"
    assert small.meta.extra["parameters"]["EKF2_MAG_DECL"] == pytest.approx(3.99082088470459)
    assert small.report.skipped == {"logger dropout": 1}  # the logger's record of a 30 ms loss
    assert small.report.counts["logger dropout ms (total)"] == 30
    assert small.meta.t0_utc_ns is not None and 1.6e18 < small.meta.t0_utc_ns < 1.7e18  # from the GPS time (2021)
    assert small.meta.extra["system"]["version"].startswith("v1.11.2")


def test_old_logs_have_the_magnetometer_in_sensor_combined_and_appended_data(px4, appended):
    sc = _pyulog(px4 / APPENDED, "sensor_combined")
    assert len(appended.imu) == len(sc["timestamp"]) == 2373
    t_mag = sc["timestamp"].astype(np.int64) + sc["magnetometer_timestamp_relative"]
    new = np.concatenate([[True], np.diff(t_mag) != 0])
    assert len(appended.mag) == int(new.sum()) == 444  # each sample once, not once per row
    np.testing.assert_array_equal(appended.mag.m_b, _vec(sc, "magnetometer_ga")[new] * 100.0)
    assert appended.meta.extra["mag_source"] == "sensor_combined[0].magnetometer_ga"
    assert appended.report.counts["appended data sections"] == 3
    assert appended.report.counts["sensor_combined rows repeating the last magnetometer sample (not new samples)"] \
        == 2373 - 444
    assert appended.report.skipped == {}
    assert len(appended.reference) == len(_pyulog(px4 / APPENDED, "vehicle_attitude")["timestamp"]) == 306
    assert appended.meta.extra["world"].declination_deg == 0.0


def test_instances_are_chosen_and_a_missing_one_is_one_line(px4):
    log = read_log(str(px4 / SMALL), mag_instance=1)  # no vehicle_magnetometer[1]: the driver's sensor_mag[1]
    sm = _pyulog(px4 / SMALL, "sensor_mag", 1)
    assert log.meta.extra["mag_source"] == "sensor_mag[1]" and len(log.mag) == len(sm["timestamp"]) == 6
    assert any("before calibration" in w for w in log.meta.extra["warnings"])
    with pytest.raises(LogFormatError, match=r"no magnetometer instance 5 \(vehicle_magnetometer instances: 0; "
                                             r"sensor_mag instances: 0, 1\)"):
        read_log(str(px4 / SMALL), mag_instance=5)
    with pytest.raises(LogFormatError, match=r"vehicle_imu\[1\] is logged at .* Hz .* not a continuous IMU stream"):
        read_log(str(px4 / SMALL), imu_instance=1)  # vehicle_imu logged at 2 Hz
    with pytest.raises(LogFormatError, match="no IMU instance 7"):
        read_log(str(px4 / SMALL), imu_instance=7)


def test_instance_options_are_for_flight_controller_logs_only(tmp_path, px4):
    csv = tmp_path / "f.csv"
    csv.write_text("t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,-9.8\n0.01,0,0,0,0,0,-9.8\n0.02,0,0,0,0,0,-9.8\n")
    r = invoke("run", csv, "--imu", "1", "-o", tmp_path / "o.csv", "--no-plots")
    _bare_error(r)
    assert "flight-controller logs only" in r.stderr
    r = invoke("run", px4 / SMALL, "--mag", "-1", "-o", tmp_path / "o.csv", "--no-plots")
    assert r.exit_code == 2 and "'--mag'" in r.stderr and "Traceback" not in r.output


# ------------------------------------------------------------------------------------------
# damage
# ------------------------------------------------------------------------------------------


def test_a_cut_file_is_read_up_to_the_cut_and_counted(px4, tmp_path):
    data = (px4 / SMALL).read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) * 6 // 10])
    log = read_log(str(cut))
    full = read_log(str(px4 / SMALL))
    assert 100 < len(log.imu) < len(full.imu)
    np.testing.assert_array_equal(log.imu.f_b, full.imu.f_b[: len(log.imu)])  # what is kept is as written
    assert log.report.skipped["truncated file"] == 1
    assert scan_messages(data)["truncated"] == 0


def test_a_corrupt_message_header_is_counted_not_fatal(px4, tmp_path):
    data = bytearray((px4 / SMALL).read_bytes())
    pos = 16
    while True:  # the first data message past the middle of the file
        size, kind = struct.unpack("<HB", data[pos:pos + 3])
        if pos > len(data) // 2 and kind == ord("D"):
            break
        pos += 3 + size
    data[pos:pos + 2] = b"\xff\xff"  # its size
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(bytes(data))
    log = read_log(str(bad))
    assert log.report.skipped["corrupt data"] == 1
    assert 1000 < len(log.imu) < 1298
    assert np.all(np.diff(log.imu.t) > 0)


@pytest.mark.parametrize("keep", [16, 300])
def test_a_file_without_data_is_one_line(px4, tmp_path, keep):
    f = tmp_path / "head.ulg"
    f.write_bytes((px4 / SMALL).read_bytes()[:keep])
    r = invoke("run", f, "-o", tmp_path / "o.csv", "--no-plots")
    _bare_error(r)
    assert "without data messages" in r.stderr


def test_garbage_after_the_magic_is_one_line(tmp_path):
    f = tmp_path / "junk.ulg"
    f.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(range(256)) * 40)
    r = invoke("info", f)
    _bare_error(r)
    assert str(f) in r.stderr


# ------------------------------------------------------------------------------------------
# attlog run / compare / info / convert
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def runs(px4, tmp_path_factory):
    d = tmp_path_factory.mktemp("ulog_runs")
    out = {}
    for name in (SMALL, APPENDED):
        o = d / (Path(name).stem + ".csv")
        r = invoke("run", px4 / name, "-o", o, "--no-plots", "-q")
        assert r.exit_code == 0, r.output
        out[name] = o
    return out


def test_run_writes_the_onboard_attitude_as_ref_columns(runs, small):
    cols, meta = read_attitude_table(runs[SMALL])
    assert list(cols) == list(COLUMN_NAMES) + list(REFERENCE_COLUMN_NAMES)
    assert meta["declination_deg"] == meta["ref_declination_deg"] == repr(3.99082088470459)
    assert "vehicle_attitude[0].q" in meta["reference"] and "body→NED" in meta["reference"]
    ref, decl = load_table_reference(str(runs[SMALL]))
    assert decl == pytest.approx(3.99082088470459)
    # the reference samples are on the IMU times here (both ~205 Hz, same stamps): equal there
    # (the CSV's time is to the µs: the same stamp within half a µs)
    i = np.clip(np.searchsorted(small.reference.t, cols["t"] - 5e-7), 0, len(small.reference) - 1)
    same = np.abs(small.reference.t[i] - cols["t"]) < 5e-7
    q = small.reference.q_nb[i[same]]
    q = np.where(q[:, :1] < 0, -q, q) / np.linalg.norm(q, axis=1, keepdims=True)
    # equal to the CSV's 9 decimal places (half a unit of its last place)
    np.testing.assert_allclose(np.column_stack([cols[c][same] for c in REFERENCE_COLUMN_NAMES[:4]]), q, atol=5e-10,
                               rtol=0)
    assert same.sum() > 1200


def test_attlog_agrees_with_vehicle_attitude(runs):
    """Tilt on both logs; heading on the bench log (on the other the onboard yaw drifts 2° → 14°
    at rest while the field stays put: docs of the data). Measured: inclination max 0.10° and
    0.19°, heading max 0.06° on sample_appended_multiple."""
    for name, incl_max in ((SMALL, 0.2), (APPENDED, 0.3)):
        est = load_attitude(str(runs[name]))
        ref, _ = load_table_reference(str(runs[name]))
        c = compare_tracks(est, ref)
        assert c.stats["inclination"].max < incl_max, (name, c.stats)
        assert np.count_nonzero(c.scored) > 0.99 * len(est)
    c = compare_tracks(load_attitude(str(runs[APPENDED])), load_table_reference(str(runs[APPENDED]))[0])
    assert c.stats["heading"].max < 0.15 and c.stats["total"].rmse < 0.1


def test_small_log_heading_follows_its_magnetometer(runs, small):
    """attlog's yaw is the field's heading plus EKF2_MAG_DECL (the vehicle is level: 1° roll)."""
    cols, _ = read_attitude_table(runs[SMALL])
    m = small.mag.m_b.mean(axis=0)
    heading = np.degrees(np.arctan2(-m[1], m[0])) + 3.99082088470459
    assert abs(np.median(cols["yaw_deg"]) - heading) < 1.0


def test_compare_with_one_argument_uses_the_ref_columns(runs):
    r = invoke("compare", runs[APPENDED], "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["ref"].endswith("ref_* columns") and d["rows_scored"] > 2300
    assert d["inclination"]["max"] < 0.3 and d["heading"]["max"] < 0.15
    assert d["declination_correction_deg"] == 0.0


def test_compare_with_one_argument_needs_ref_columns(tmp_path):
    from attlog.simulation import simulate
    from attlog.io.tables.writers import write_log_csv

    sim = simulate("static", duration=5.0, seed=1)
    log = tmp_path / "s.csv"
    write_log_csv(log, sim.log)
    out = tmp_path / "o.csv"
    assert invoke("run", log, "-o", out, "--no-plots", "-q").exit_code == 0
    assert list(read_attitude_table(out)[0]) == list(COLUMN_NAMES)  # no reference: no ref_* columns
    r = invoke("compare", out)
    _bare_error(r)
    assert "no reference columns" in r.stderr


def test_info_lists_topics_instances_dropouts_and_parameters(px4):
    r = invoke("info", px4 / SMALL)
    assert r.exit_code == 0, r.output
    out = r.stdout
    assert "from      imu sensor_combined[0], mag vehicle_magnetometer[0], reference vehicle_attitude[0].q" in out
    assert "1 dropouts (30 ms in all)" in out and "dropout of 30 ms after 20.327 s since boot" in out
    assert "EKF2_MAG_DECL=3.99082" in out and "SENS_BOARD_ROT=4" in out
    assert "sensor_mag[1]  6 msgs" in out and "sensor_combined[0]  1298 msgs  204.6 Hz" in out
    d = json.loads(invoke("info", px4 / APPENDED, "--json").stdout)
    assert d["ulog"]["appended_data_sections"] == 3 and d["ulog"]["corrupt"] is False
    topics = {(t["topic"], t["instance"]): t["messages"] for t in d["ulog"]["topics"]}
    assert topics[("sensor_combined", 0)] == 2373 and topics[("actuator_outputs", 1)] == 96


def test_stdin_and_convert(px4, tmp_path):
    out = tmp_path / "o.csv"
    r = runner.invoke(app, ["run", "-", "-o", str(out), "--no-plots", "-q"], input=(px4 / APPENDED).read_bytes())
    assert r.exit_code == 0, r.output
    assert len(read_attitude_table(out)[0]["t"]) == 2373
    conv = tmp_path / "c.csv"
    r = invoke("convert", px4 / SMALL, "-o", conv)
    assert r.exit_code == 0, r.output
    assert "written imu: 1298" in r.stdout and "written mag: 319" in r.stdout and "written reference: 1298" in r.stdout
    back = read_log(str(conv))
    small = read_log(str(px4 / SMALL))
    np.testing.assert_array_equal(back.imu.omega_b, small.imu.omega_b)
    assert back.meta.extra["world"].declination_deg == pytest.approx(3.99082088470459)
