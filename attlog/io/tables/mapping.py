"""How a CSV log's columns map to attlog's quantities (docs/formats.md): ColumnMapping (names,
units, body rotation, reference world; Python, TOML via load_mapping, or a named preset) and the
unit factors the readers share (GYRO_UNITS, ACCEL_UNITS, MAG_UNITS)."""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...conventions import C_FRD_FLU, STANDARD_GRAVITY
from ...errors import ConfigError
from ...toml_file import read_toml, shown
from .source import PathLike

#: Header of the default schema with reference columns (BROAD's layout, as given in
#: shared/data/broad-dev/README.md). A file whose header is exactly this line is read with the
#: "broad" preset (reference quaternions rotate sensor vectors into ENU) unless a leading
#: comment says otherwise (``# reference_world: ned`` or ``# mapping: default``).
BROAD_HEADER = "t,gx,gy,gz,ax,ay,az,mx,my,mz,qw,qx,qy,qz"

GYRO_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180.0}
ACCEL_UNITS = {"m/s2": 1.0, "g": STANDARD_GRAVITY}
MAG_UNITS = {"uT": 1.0, "nT": 1e-3, "mG": 0.1, "G": 100.0, "T": 1e6}
NAMED_ROTATIONS = {"identity": np.eye(3), "flu_to_frd": C_FRD_FLU}
WORLDS = ("ned", "enu")


def _names(value: Any, n: int, key: str, allow_empty: bool) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, (list, tuple)):
        raise ConfigError(f"mapping key {key!r}: expected a list of {n} column names, got {shown(value)}")
    names = tuple(value)
    if allow_empty and not names:
        return ()
    if len(names) != n or not all(isinstance(v, str) and v.strip() for v in names):
        raise ConfigError(f"mapping key {key!r}: expected {n} column names, got {shown(value)}")
    return tuple(v.strip() for v in names)


@dataclass(frozen=True)
class ColumnMapping:
    """How the columns of a CSV log map onto attlog's streams, and their units.

    Columns: ``t``; ``gyro`` (x, y, z); ``accel`` (x, y, z); ``mag`` (x, y, z) or ``()`` for
    none; ``quat`` (w, x, y, z) of a reference attitude or ``()`` for none. gyro and accel
    are required in the file; mag and quat groups absent from the header give no stream.

    Units: ``time_scale`` multiplies the time column into seconds (1e-3 ms, 1e-6 µs, 1e-9
    ns); ``gyro_unit`` "rad/s" | "deg/s"; ``accel_unit`` "m/s2" | "g" (× 9.80665);
    ``mag_unit`` "uT" | "nT" | "mG" | "G" | "T" (converted to µT).

    Frames: ``accel_sign`` +1 if the accelerometer logs specific force (a level board reads
    +g on its up axis), -1 if it logs "acceleration with gravity down" (level reads -g on
    the up axis). ``body_rotation`` is an optional fixed 3×3 rotation C_bs taking sensor-frame
    vectors into the body frame (v_b = C_bs v_s), applied to gyro, accel and mag, and to the
    reference (q_wb = q_ws ⊗ q(C_bsᵀ)); "flu_to_frd" names conventions.C_FRD_FLU.
    ``reference_world`` "ned" | "enu" is the world frame of the reference quaternions (which
    rotate body vectors into that world). ``body_frame`` is a label recorded in
    LogMeta.body_frame ("FRD" when the columns already are attlog's body frame).
    """

    t: str = "t"
    gyro: tuple[str, ...] = ("gx", "gy", "gz")
    accel: tuple[str, ...] = ("ax", "ay", "az")
    mag: tuple[str, ...] = ("mx", "my", "mz")
    quat: tuple[str, ...] = ("qw", "qx", "qy", "qz")
    time_scale: float = 1.0
    gyro_unit: str = "rad/s"
    accel_unit: str = "m/s2"
    mag_unit: str = "uT"
    accel_sign: float = 1.0
    body_rotation: Any = None
    reference_world: str = "ned"
    body_frame: str = "FRD"

    def __post_init__(self) -> None:
        if not isinstance(self.t, str) or not self.t.strip():
            raise ConfigError(f"mapping key 't': expected a column name, got {shown(self.t)}")
        object.__setattr__(self, "t", self.t.strip())
        object.__setattr__(self, "gyro", _names(self.gyro, 3, "gyro", False))
        object.__setattr__(self, "accel", _names(self.accel, 3, "accel", False))
        object.__setattr__(self, "mag", _names(self.mag, 3, "mag", True))
        object.__setattr__(self, "quat", _names(self.quat, 4, "quat", True))
        try:
            scale = float(self.time_scale)
        except (TypeError, ValueError):
            scale = float("nan")
        if not (math.isfinite(scale) and scale > 0) or isinstance(self.time_scale, bool):
            raise ConfigError(f"mapping key 'time_scale': expected a positive number, got {shown(self.time_scale)}")
        object.__setattr__(self, "time_scale", scale)
        for key, table in (("gyro_unit", GYRO_UNITS), ("accel_unit", ACCEL_UNITS), ("mag_unit", MAG_UNITS)):
            unit = getattr(self, key)
            if not isinstance(unit, str):
                raise ConfigError(f"mapping key {key!r}: expected a unit name (one of {', '.join(table)}), "
                                  f"got {shown(unit)}")
            if unit not in table:
                raise ConfigError(f"mapping key {key!r}: unknown unit {shown(unit)} (one of {', '.join(table)})")
        if isinstance(self.accel_sign, bool) or not isinstance(self.accel_sign, (int, float)) or \
                self.accel_sign not in (1, -1):
            raise ConfigError(f"mapping key 'accel_sign': expected +1 or -1, got {shown(self.accel_sign)}")
        object.__setattr__(self, "accel_sign", float(self.accel_sign))
        object.__setattr__(self, "body_rotation", _rotation_tuple(self.body_rotation))
        if not isinstance(self.reference_world, str) or self.reference_world not in WORLDS:
            raise ConfigError(f"mapping key 'reference_world': expected 'ned' or 'enu', got {shown(self.reference_world)}")
        if not isinstance(self.body_frame, str) or not self.body_frame:
            raise ConfigError(f"mapping key 'body_frame': expected a label, got {shown(self.body_frame)}")
        names = [self.t, *self.gyro, *self.accel, *self.mag, *self.quat]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"mapping uses column(s) {', '.join(dup)} for more than one quantity")

    @property
    def rotation_matrix(self) -> np.ndarray | None:
        """body_rotation as a (3, 3) array C_bs, or None."""
        return None if self.body_rotation is None else np.array(self.body_rotation, dtype=float)

    @classmethod
    def preset(cls, name: str) -> ColumnMapping:
        """A built-in mapping: "default" (attlog's schema, reference in NED, body FRD) or
        "broad" (same columns; BROAD's reference rotates sensor vectors into ENU, and the body
        frame is the IMU's own sensor frame: no remapping)."""
        if name == "default":
            return cls()
        if name == "broad":
            return cls(reference_world="enu", body_frame="sensor")
        raise ConfigError(f"mapping key 'preset': unknown preset {shown(name)} (one of default, broad)")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "mapping") -> ColumnMapping:
        """Build from a dict of the TOML keys (field names plus ``preset``, the base mapping).

        Unknown keys raise ConfigError naming the key (and ``source``)."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = [k for k in data if k not in fields and k != "preset"]
        if unknown:
            raise ConfigError(
                f"{source}: unknown mapping key {shown(unknown[0])} (known: preset, {', '.join(sorted(fields))})"
            )
        name = data.get("preset", "default")
        if not isinstance(name, str):
            raise ConfigError(f"{source}: mapping key 'preset': expected default or broad, got {shown(name)}")
        kwargs = {k: v for k, v in data.items() if k != "preset"}
        try:
            return dataclasses.replace(cls.preset(name), **kwargs)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None


def _rotation_tuple(value: Any) -> tuple[tuple[float, ...], ...] | None:
    if value is None:
        return None
    if isinstance(value, str):
        if value not in NAMED_ROTATIONS:
            raise ConfigError(
                f"mapping key 'body_rotation': unknown rotation {shown(value)} (one of {', '.join(NAMED_ROTATIONS)}, or a 3x3 matrix)"
            )
        value = NAMED_ROTATIONS[value]
    try:
        m = np.array(value, dtype=float)
    except (TypeError, ValueError):
        m = np.full((1,), np.nan)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ConfigError(f"mapping key 'body_rotation': expected a 3x3 matrix, got {shown(value)}")
    if not np.allclose(m @ m.T, np.eye(3), atol=1e-6) or np.linalg.det(m) <= 0:
        raise ConfigError("mapping key 'body_rotation': not a rotation (orthonormal, det +1)")
    if np.array_equal(m, np.eye(3)):
        return None
    return tuple(tuple(float(x) for x in row) for row in m)


def load_mapping(path: PathLike) -> ColumnMapping:
    """Read a ColumnMapping from a TOML file (docs/mapping-example.toml lists every key)."""
    p = Path(path)
    data = read_toml(p, "mapping")
    if isinstance(data.get("mapping"), dict) and len(data) == 1:
        data = data["mapping"]  # allow the keys under a [mapping] table too
    return ColumnMapping.from_dict(data, source=str(p))
