"""Attitude estimation: Wahba solvers, gyro integration, the EKF."""
