"""`attlog calibrate` on the real consumer recordings (MPU6050 + HMC5883L, ../shared/data/consumer-imu).

Numbers measured when this was written (README there: sphere centre ≈ (−1.2, −11.0, +2.1) µT,
radius ≈ 53.7 µT, residual ≈ 3 µT): full-sphere ellipsoid residual 0.26 µT against the sphere
fit's 2.97 µT; ‖m‖ std over the sweep 7.61 µT raw → 0.26 µT calibrated; gyro bias of the
unmoved log (−4.531, −0.047, +1.122) °/s with σ ≈ 0.002 °/s.
"""
from __future__ import annotations

import numpy as np
import pytest

from attlog.calibration.calibrate import calibrate
from attlog.calibration.calfile import apply_calibration
from attlog.calibration.mag import FitError, calibrate_mag


def _read(shared_data, name):
    from attlog.io.tables.reader import read_csv_log

    path = shared_data / "consumer-imu" / f"{name}.csv.gz"
    if not path.exists():
        pytest.skip(f"{path} not found")
    return read_csv_log(path)


def test_full_sphere_ellipsoid_beats_sphere(shared_data):
    log = _read(shared_data, "full-sphere")
    r = calibrate([log], what=["mag"])
    m = r.mag
    # the plain sphere fit reproduces the README's numbers
    assert np.allclose(m.sphere_center, [-1.2, -11.0, 2.1], atol=0.5)
    assert abs(m.sphere_radius - 53.7) < 0.5 and 2.5 < m.sphere_residual_ut < 3.5
    # the ellipsoid fit does clearly better
    assert m.residual_ut < 0.25 * m.sphere_residual_ut
    assert m.residual_ut < 0.5
    # the field norm varies much less after calibration, over the same sweep
    before = np.linalg.norm(log.mag.m_b, axis=1).std()
    after = np.linalg.norm(apply_calibration(log, r.calibration).mag.m_b, axis=1).std()
    assert after < 0.1 * before and before > 5.0
    assert m.coverage > 0.8 and 45.0 < m.field_ut < 60.0
    assert 55.0 < m.dip_deg < 75.0 and m.dip_std_deg < 3.0  # Central Europe: dip ≈ 65°


def test_unmoved_gyro_bias(shared_data):
    log = _read(shared_data, "unmoved-with-x-pointing-forward")
    r = calibrate([log], what=["gyro", "noise"])
    g = r.gyro
    assert len(r.logs[0].still) == 1 and r.logs[0].still[0].duration > 120.0
    assert np.allclose(np.degrees(g.bias), [-4.5, 0.0, 1.1], atol=0.1)
    assert np.all(np.isfinite(g.bias_sigma)) and np.all(np.degrees(g.bias_sigma) < 0.01)
    assert "left to the EKF" in g.scale_note
    arw = np.array(r.calibration.filter["gyro_noise_dps_rthz"])
    assert np.all((arw > 0.003) & (arw < 0.05))  # MPU6050 class: ~0.005–0.02 °/s/√Hz


def test_yaw_only_rotation_is_refused_as_one_plane(shared_data):
    log = _read(shared_data, "rotate-ccw-around-z-pointing-up")
    with pytest.raises(FitError, match="one plane"):
        calibrate_mag([(log.mag.t, log.mag.m_b, None, None, None)])
