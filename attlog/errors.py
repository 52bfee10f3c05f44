"""The attlog error family: every failure a user can cause is one of these."""
from __future__ import annotations


class AttlogError(Exception):
    """Base of every error attlog raises on purpose; the CLI prints it as one line."""


class LogFormatError(AttlogError):
    """An input log cannot be read (unknown format, missing columns, no usable samples)."""


class ConfigError(AttlogError):
    """A configuration or calibration file is malformed or has out-of-range values."""


class CalibrationError(AttlogError):
    """A calibration cannot be computed from the given data."""
