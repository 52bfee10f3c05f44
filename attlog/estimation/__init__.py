"""Attitude estimation: quaternion and Euler primitives, Wahba solvers, gyro integration, the EKF."""
