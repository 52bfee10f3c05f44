"""Fixed conventions of attlog (docs/conventions.md): NED navigation frame, FRD body frame,
Hamilton scalar-first quaternions q_nb rotating body vectors into NED."""
from __future__ import annotations

import numpy as np

#: Standard gravity (m/s²), used unless the user gives a local value.
STANDARD_GRAVITY = 9.80665

#: Rotation matrix taking NED vectors to ENU vectors (x_e = y_n, y_e = x_n, z_e = -z_n).
C_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

#: Quaternion (w, x, y, z) of C_ENU_NED: a 180° turn about (1, 1, 0)/√2.
Q_ENU_NED = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])

#: Rotation matrix taking FLU body vectors (ROS REP 103) to FRD body vectors.
C_FRD_FLU = np.diag([1.0, -1.0, -1.0])

#: Quaternion of C_FRD_FLU: a 180° turn about x.
Q_FRD_FLU = np.array([0.0, 1.0, 0.0, 0.0])

#: Text recorded in every output so that a reader knows what the quaternion means.
QUATERNION_CONVENTION = (
    "Hamilton, scalar first (w,x,y,z); q rotates body-frame vectors into the world frame: "
    "v_world = q * [0, v_body] * conj(q)"
)


def magnetic_reference_ned(inclination_deg: float, declination_deg: float = 0.0) -> np.ndarray:
    """Unit Earth-field direction in NED from inclination (dip, + downward) and declination (+ east)."""
    inc = np.radians(inclination_deg)
    dec = np.radians(declination_deg)
    return np.array([np.cos(inc) * np.cos(dec), np.cos(inc) * np.sin(dec), np.sin(inc)])
