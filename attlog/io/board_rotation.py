"""The board rotation (docs/formats.md, "Board rotation"): a sensor board mounted turned in the
vehicle, given as Euler angles (``roll=180``, ``yaw=90``, ``roll=180,yaw=90``) or ArduPilot's
AHRS_ORIENTATION names (``ROLL_180``, ``YAW_90``, ``ROLL_180_YAW_90``, ``PITCH_180_YAW_270``).

The rotation C_bs takes sensor-axis vectors into the body: v_b = C_bs · v_s, with
C_bs = Rz(yaw) · Ry(pitch) · Rx(roll), the ZYX construction of attlog.conventions (C_nb of the
same Euler angles, attlog.geometry.euler.euler_to_quat) and of ArduPilot's rotations. It is
applied to the gyro, the accelerometer and the magnetometer, and to a reference attitude
(q_wb = q_ws ⊗ q(C_bsᵀ)), after the reader's own conversions and before a calibration.

A board mounted upside down (roll=180) at rest reads +g on its z axis (specific force, up);
after the rotation the body reads −g on z, a level FRD body (tests/test_board_rotation.py).
"""
from __future__ import annotations

import re
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..types import AttitudeTrack, ImuLog, ImuSamples, MagSamples

__all__ = ["parse_board_rotation", "board_rotation_matrix", "rotate_samples", "rotate_log"]

_AXES = ("roll", "pitch", "yaw")
_HELP = ("give roll=, pitch=, yaw= in degrees (e.g. roll=180,yaw=90) or an ArduPilot AHRS_ORIENTATION name "
         "(e.g. ROLL_180, YAW_90, ROLL_180_YAW_90)")


def parse_board_rotation(spec: Any) -> tuple[float, float, float] | None:
    """(roll, pitch, yaw) in degrees of a board-rotation spec (see the module docstring);
    None, "", "none" and ArduPilot's "NONE" are no rotation (None). A (roll, pitch, yaw)
    sequence is taken as it is. ConfigError (one line) for anything else."""
    if spec is None:
        return None
    if not isinstance(spec, str):
        try:
            angles = tuple(float(v) for v in spec)
        except (TypeError, ValueError):
            raise ConfigError(f"board rotation {spec!r}: {_HELP}") from None
        if len(angles) != 3 or not all(np.isfinite(angles)):
            raise ConfigError(f"board rotation {spec!r}: expected (roll, pitch, yaw) in degrees")
        return None if angles == (0.0, 0.0, 0.0) else angles  # type: ignore[return-value]
    text = spec.strip()
    if text.lower() in ("", "none"):
        return None
    values = dict.fromkeys(_AXES, 0.0)
    if "=" in text:
        seen = set()
        for part in text.split(","):
            key, eq, value = part.partition("=")
            key = key.strip().lower()
            if not eq or key not in values or key in seen:
                raise ConfigError(f"board rotation {spec!r}: {_HELP}")
            try:
                v = float(value)
            except ValueError:
                raise ConfigError(f"board rotation {spec!r}: {value.strip()!r} is not a number of degrees") from None
            if not np.isfinite(v):
                raise ConfigError(f"board rotation {spec!r}: {value.strip()!r} is not a number of degrees")
            values[key] = v
            seen.add(key)
    else:
        m = re.fullmatch(r"(?:(ROLL|PITCH|YAW)_(\d+(?:\.\d+)?)_?)+", text.upper())
        if m is None:
            raise ConfigError(f"board rotation {spec!r}: {_HELP}")
        seen = set()
        for key, value in re.findall(r"(ROLL|PITCH|YAW)_(\d+(?:\.\d+)?)", text.upper()):
            key = key.lower()
            if key in seen:
                raise ConfigError(f"board rotation {spec!r}: {key} given twice")
            values[key] = float(value)
            seen.add(key)
    angles = tuple(values[k] for k in _AXES)
    return None if angles == (0.0, 0.0, 0.0) else angles  # type: ignore[return-value]


def board_rotation_matrix(spec: Any) -> np.ndarray | None:
    """C_bs = Rz(yaw) · Ry(pitch) · Rx(roll) of a spec (parse_board_rotation), or None; entries
    within 1e-15 of 0 or ±1 (the multiples of 90°) are set to them exactly, so that a sign
    change or an axis swap stays exact."""
    angles = parse_board_rotation(spec)
    if angles is None:
        return None
    from ..geometry.euler import euler_to_quat
    from ..geometry.quaternion import quat_to_dcm

    c = quat_to_dcm(euler_to_quat(np.radians(np.array([angles], dtype=float)))[0])
    for exact in (0.0, 1.0, -1.0):
        c[np.abs(c - exact) < 1e-15] = exact
    return c


def rotate_samples(imu: ImuSamples, mag: MagSamples | None, c_bs: np.ndarray) -> tuple[ImuSamples, MagSamples | None]:
    """The samples in body axes: ω_b = C_bs ω_s, f_b = C_bs f_s, m_b = C_bs m_s."""
    imu = ImuSamples(imu.t, imu.omega_b @ c_bs.T, imu.f_b @ c_bs.T)
    if mag is not None:
        mag = MagSamples(mag.t, mag.m_b @ c_bs.T)
    return imu, mag


def rotate_log(log: ImuLog, spec: Any) -> ImuLog:
    """The log with its board rotation applied (rotate_samples; the reference q_wb = q_ws ⊗
    q(C_bsᵀ)); meta.extra["board_rotation_deg"] records (roll, pitch, yaw). The log itself for
    no rotation."""
    angles = parse_board_rotation(spec)
    if angles is None:
        return log
    c = board_rotation_matrix(angles)
    assert c is not None
    imu, mag = rotate_samples(log.imu, log.mag, c)
    ref = log.reference
    if ref is not None:
        from ..geometry.quaternion import dcm_to_quat, quat_multiply

        q_sb = dcm_to_quat(c.T)
        ref = AttitudeTrack(ref.t, quat_multiply(ref.q_nb, q_sb), ref.source, ref.world)
    meta = replace(log.meta, extra={**log.meta.extra, "board_rotation_deg": list(angles)})
    return replace(log, imu=imu, mag=mag, reference=ref, meta=meta)
