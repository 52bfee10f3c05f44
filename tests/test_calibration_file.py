"""The calibration file: TOML round trip, merge, malformed files, applying it to SI and raw logs."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.calibration.calfile import (
    Calibration,
    SensorEntry,
    apply_calibration,
    calibration_to_toml,
    load_calibration,
    merge_calibrations,
    write_calibration,
)
from attlog.calibration.calibrate import calibrate
from attlog.calibration.models import DeviceModel, LinearSensorModel
from attlog.conventions import STANDARD_GRAVITY
from attlog.errors import CalibrationError, ConfigError
from attlog.simulation import simulate
from attlog.types import LogMeta, RawImuLog
from uncalibrated_device import DEVICE


@pytest.fixture(scope="module")
def six():
    return simulate("six-position", duration=150.0, seed=5, sensors=DEVICE)


@pytest.fixture(scope="module")
def sweep():
    return simulate("mag-sweep", duration=120.0, seed=5, sensors=DEVICE)


@pytest.fixture(scope="module")
def result(six, sweep):
    return calibrate([six.log, sweep.log], what=("gyro", "accel", "mag"))


def test_round_trip(result, tmp_path):
    path = write_calibration(tmp_path / "calib.toml", result)
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# attlog calibration file")
    assert 'format = "attlog-calibration"' in text and "version = 1" in text
    assert "\n[gyro]\n" in text and "\n[accel]\n" in text and "\n[mag]\n" in text and "[[source]]" in text
    back = load_calibration(path)
    for name, e in result.calibration.sensors.items():
        b = back.sensors[name]
        assert np.array_equal(b.model.offset, e.model.offset) and np.array_equal(b.model.matrix, e.model.matrix)
        assert (b.input, b.frame, b.sources, b.model.unit) == (e.input, e.frame, e.sources, e.model.unit)
    assert back.sensors["gyro"].info["scale_note"] == result.gyro.scale_note
    assert back.sources == result.calibration.sources and back.created == result.calibration.created
    assert calibration_to_toml(back) == text  # stable


def test_filter_table_is_ekf_config(tmp_path):
    from attlog.config_file import config_from_mapping

    static = simulate("static", duration=60.0, seed=2)
    r = calibrate([static.log], what=("gyro", "noise"))
    back = load_calibration(write_calibration(tmp_path / "c.toml", r))
    assert set(back.filter) <= {"gyro_noise_dps_rthz", "bias_rw_dps_rts", "declination_deg"}
    cfg = config_from_mapping(back.filter_settings, "c.toml")
    assert cfg.gyro_noise_dps_rthz == pytest.approx((0.014, 0.014, 0.05), rel=0.1)


def test_merge_keeps_every_sensor_and_source(six, sweep, tmp_path):
    a = calibrate([six.log], what=("gyro", "accel"))
    b = calibrate([sweep.log], what=("mag", "gyro"))
    path = tmp_path / "merged.toml"
    write_calibration(path, a)
    write_calibration(path, b, merge=True)
    m = load_calibration(path)
    assert set(m.sensors) == {"gyro", "accel", "mag"}
    assert m.sensors["gyro"].sources == ("simulate:mag-sweep",)  # the newer gyro table wins
    assert [s["path"] for s in m.sources] == ["simulate:six-position", "simulate:mag-sweep"]
    mm = merge_calibrations(a.calibration, b.calibration)
    assert np.array_equal(mm.sensors["accel"].model.matrix, a.calibration.sensors["accel"].model.matrix)
    assert merge_calibrations(b.calibration, b.calibration).sources == b.calibration.sources
    # without merge the file is replaced
    write_calibration(path, b)
    assert set(load_calibration(path).sensors) == {"gyro", "mag"}


def test_apply_to_an_si_log(result, six, sweep):
    cal = apply_calibration(six.log, result.calibration)
    for s in result.accel.orientations:
        sl = (six.log.imu.t >= s.periods[0][1]) & (six.log.imu.t <= s.periods[0][2])
        assert abs(np.linalg.norm(cal.imu.f_b[sl].mean(axis=0)) - STANDARD_GRAVITY) < 0.005
    still = result.logs[0].still[0].period
    # the bias random-walks (0.002 °/s/√s) and z is noisy: a few hundredths of °/s remain per period
    assert np.degrees(np.abs(cal.imu.omega_b[still.start:still.stop].mean(axis=0))).max() < 0.1
    swept = apply_calibration(sweep.log, result.calibration)
    norm = np.linalg.norm(swept.mag.m_b, axis=1)
    assert norm.std() < 0.2 and np.array_equal(swept.mag.t, sweep.log.mag.t)
    # the frame must match
    other = type(six.log)(six.log.imu, six.log.mag, None, LogMeta(body_frame="sensor"))
    with pytest.raises(CalibrationError, match="'FRD' frame but the log is in the 'sensor' frame"):
        apply_calibration(other, result.calibration)


def test_apply_to_raw_counts(sweep):
    # A device sending counts: gyro 100 counts per rad/s, accel 50 per m/s², mag 10 per µT, 512 zero.
    dev = DeviceModel(LinearSensorModel.per_axis(512, 100.0, "rad/s"), LinearSensorModel.per_axis(512, 50.0, "m/s2"),
                      LinearSensorModel.per_axis(512, 10.0, "uT"), np.diag([1.0, -1.0, -1.0]))
    lg = sweep.log
    r_inv = np.diag([1.0, -1.0, -1.0])  # body = R sensor → sensor = Rᵀ body
    raw = RawImuLog(lg.imu.t, lg.imu.omega_b @ r_inv * 100 + 512, lg.imu.f_b @ r_inv * 50 + 512,
                    lg.mag.t, lg.mag.m_b @ r_inv * 10 + 512, lg.meta)
    res = calibrate([raw], what=("gyro", "mag"), device=dev)
    assert all(e.input == "raw" for e in res.calibration.sensors.values())
    si = apply_calibration(raw, res.calibration, device=dev)
    assert np.linalg.norm(si.mag.m_b, axis=1).std() < 0.2
    ref = apply_calibration(lg, calibrate([lg], what=("gyro", "mag")).calibration)
    assert np.allclose(si.mag.m_b, ref.mag.m_b, atol=1e-6)
    assert np.allclose(si.imu.f_b, lg.imu.f_b, atol=1e-9)  # accel: device model only
    with pytest.raises(CalibrationError, match="device profile"):
        apply_calibration(raw, res.calibration)  # the accelerometer has no raw model
    with pytest.raises(CalibrationError, match="already in SI"):
        apply_calibration(lg, res.calibration)
    with pytest.raises(CalibrationError, match="device profile"):
        calibrate([raw])


@pytest.mark.parametrize(
    "text, message",
    [
        ("not toml [", "not valid TOML"),
        ('[calibration]\nformat = "other"\n', "not an attlog calibration file"),
        ('[calibration]\nformat = "attlog-calibration"\nversion = 7\n', "version 7 is newer"),
        ('[calibration]\nformat = "attlog-calibration"\nversion = 1\n[gyro]\noffset = [0, 0]\nmatrix = '
         "[[1,0,0],[0,1,0],[0,0,1]]\n", r"\[gyro\] offset: expected a list of 3 numbers"),
        ('[calibration]\nformat = "attlog-calibration"\nversion = 1\n[mag]\noffset = [0, 0, 0]\nmatrix = '
         "[[1,0,0],[0,1,0],[0,0,0]]\n", "singular"),
        ('[calibration]\nformat = "attlog-calibration"\nversion = 1\n[accel]\nunit = "g"\noffset = [0, 0, 0]\n'
         "matrix = [[1,0,0],[0,1,0],[0,0,1]]\n", "unit must be 'm/s2'"),
        ('[calibration]\nformat = "attlog-calibration"\nversion = 1\n[compass]\n', "unknown table"),
    ],
)
def test_malformed_files(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=message):
        load_calibration(p)


def test_missing_file_and_atomic_write(tmp_path, result):
    with pytest.raises(ConfigError, match="no such calibration file"):
        load_calibration(tmp_path / "nope.toml")
    target = tmp_path / "c.toml"
    target.write_text("old", encoding="utf-8")

    bad = Calibration({"gyro": SensorEntry(LinearSensorModel(np.zeros(3), np.eye(3), "rad/s"), info={"x": object()})})
    with pytest.raises(TypeError):
        write_calibration(target, bad)
    assert target.read_text(encoding="utf-8") == "old"  # untouched
    assert [p.name for p in tmp_path.iterdir()] == ["c.toml"]  # no temporary file left
