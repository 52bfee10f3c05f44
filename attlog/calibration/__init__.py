"""Sensor calibration: still-period detection and gyro bias (more models come with `attlog calibrate`)."""
