"""attlog: trustworthy attitude from low-cost IMU logs (quaternion EKF with online gyro calibration)."""

__version__ = "0.1.0"
