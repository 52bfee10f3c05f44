import numpy as np
import pytest

from attlog.geometry.euler import euler_to_quat
from attlog.metrics import attitude_errors_deg, rmse


def test_pure_heading_error_is_heading_only():
    q_ref = euler_to_quat(np.radians([10.0, 20.0, 30.0]))
    q_est = euler_to_quat(np.radians([0, 0, 5.0]))  # world-frame yaw on the left
    from attlog.geometry.quaternion import quat_multiply
    total, head, incl = attitude_errors_deg(quat_multiply(q_est, q_ref), q_ref)
    assert total == pytest.approx(5.0)
    assert head == pytest.approx(5.0)
    assert incl == pytest.approx(0.0, abs=1e-6)


def test_pure_tilt_error_is_inclination_only_and_sign_invariant():
    from attlog.geometry.quaternion import quat_multiply
    q_ref = euler_to_quat(np.radians([0, 0, 70.0]))
    tilt = euler_to_quat(np.radians([3.0, 0, 0]))
    total, head, incl = attitude_errors_deg(-quat_multiply(tilt, q_ref), q_ref)
    assert total == pytest.approx(3.0)
    assert incl == pytest.approx(3.0)
    assert head == pytest.approx(0.0, abs=1e-9)


def test_rmse_skips_nan_and_masks():
    a = np.array([3.0, 4.0, np.nan, 100.0])
    assert rmse(a, np.array([True, True, True, False])) == pytest.approx(np.sqrt(12.5))
    assert np.isnan(rmse(np.array([np.nan])))
