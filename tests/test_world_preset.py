"""--world enu output and the `paper` preset."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.estimation.presets import preset_config
from attlog.geometry.quaternion import quat_rotate
from attlog.pipeline import estimate
from attlog.schema import result_columns
from attlog.errors import ConfigError


@pytest.fixture(scope="module")
def est(paper_flight_60s):
    return estimate(paper_flight_60s.log)


def test_enu_columns_rotate_body_vectors_into_enu(est):
    ned = result_columns(est.result, est.gyro, est.accel_mag, est.ekf.measurements.imu_index)
    enu = result_columns(est.result, est.gyro, est.accel_mag, est.ekf.measurements.imu_index, "enu")
    q_ned = np.column_stack([ned[f"q_{c}"] for c in "wxyz"])
    q_enu = np.column_stack([enu[f"q_{c}"] for c in "wxyz"])
    v = np.array([1.0, 0.0, 0.0])  # body x
    n = quat_rotate(q_ned, v)
    e = quat_rotate(q_enu, v)
    # ENU x = NED y (east), ENU y = NED x (north), ENU z = −NED z (up)
    np.testing.assert_allclose(e, np.column_stack([n[:, 1], n[:, 0], -n[:, 2]]), atol=1e-12)
    assert np.all(q_enu[:, 0] >= 0)
    with pytest.raises(ValueError):
        result_columns(est.result, est.gyro, est.accel_mag, None, "ecef")


def test_paper_preset_is_the_published_method():
    cfg = preset_config("paper")
    assert cfg.measurement_model == "quaternion" and cfg.wahba_method == "improved"
    assert cfg.accel_lowpass_s == 0 and np.isinf(cfg.tilt_gate_deg) and np.isinf(cfg.dip_tol_deg)
    assert cfg.online_calibration  # the paper's filter calibrates; its Fig. 5 ran with it off
    assert preset_config("default") == EkfConfig()
    with pytest.raises(ConfigError):
        preset_config("fastest")
