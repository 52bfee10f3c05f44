"""ROS 2 CDR for sensor_msgs/msg/Imu and MagneticField: message definitions, a layout check, and a
fixed-layout batch decoder and encoder in numpy (docs/mcap.md, "Fast path").

A ROS 2 message is serialized as XCDR1 (a 4-byte encapsulation header ``00 01 00 00`` for little
endian, then each field aligned to its size, counted from the end of the header). For Imu and
MagneticField everything is fixed except ``header.frame_id``, so a payload is::

    0   encapsulation header (byte 1 = 1: CDR little endian)
    4   header.stamp.sec        int32 (uint32 when the schema text does not define Time)
    8   header.stamp.nanosec    uint32
    12  header.frame_id length  uint32 (bytes including the terminating NUL)
    16  frame_id bytes, NUL, zero padding up to the next multiple of 8 (counted from byte 4)
    L-296 (Imu): orientation x y z w, orientation_covariance[9], angular_velocity x y z,
        angular_velocity_covariance[9], linear_acceleration x y z,
        linear_acceleration_covariance[9]   (37 float64)
    L-96 (MagneticField): magnetic_field x y z, magnetic_field_covariance[9]   (12 float64)

so payloads of one length L have their floats at one offset, and a batch of them decodes with
one structured ``np.ndarray`` view. :func:`decode_batch` does that for the rows whose header
byte, string length and total length fit that layout exactly and says which rows it did not
take; those go to mcap_ros2's generic decoder. tests/test_mcap.py checks that the two agree bit
for bit on every field of random messages (NaN payloads, -0.0, odd frame ids, both ``sec``
types); the fast path is used only for schemas whose definition text flattens to exactly this
field list (:func:`fast_layout`).

:func:`encode_batch` is the inverse (used to write ImuLogs as MCAP and to make large benchmark
files); the tests check its bytes against mcap_ros2's encoder.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

__all__ = [
    "IMU_SCHEMA",
    "MAG_SCHEMA",
    "IMU_MSGDEF",
    "MAG_MSGDEF",
    "FastLayout",
    "fast_layout",
    "flatten_msgdef",
    "decode_batch",
    "encode_batch",
    "payload_length",
]

IMU_SCHEMA = "sensor_msgs/msg/Imu"
MAG_SCHEMA = "sensor_msgs/msg/MagneticField"

MSGDEF_SEP = "=" * 80

HEADER_MSGDEFS = f"""{MSGDEF_SEP}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{MSGDEF_SEP}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

VECTOR3_MSGDEF = f"""{MSGDEF_SEP}
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""

QUATERNION_MSGDEF = f"""{MSGDEF_SEP}
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
"""

#: Concatenated ROS 2 message definition of sensor_msgs/msg/Imu, as rosbag2 writes it into an
#: MCAP schema record (encoding "ros2msg"); comments dropped.
IMU_MSGDEF = (
    """std_msgs/Header header
geometry_msgs/Quaternion orientation
float64[9] orientation_covariance
geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance
geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance
"""
    + HEADER_MSGDEFS
    + QUATERNION_MSGDEF
    + VECTOR3_MSGDEF
)

#: Concatenated ROS 2 message definition of sensor_msgs/msg/MagneticField (field in tesla).
MAG_MSGDEF = (
    """std_msgs/Header header
geometry_msgs/Vector3 magnetic_field
float64[9] magnetic_field_covariance
"""
    + HEADER_MSGDEFS
    + VECTOR3_MSGDEF
)

_STAMP = [("header.stamp.sec", "int32"), ("header.stamp.nanosec", "uint32"), ("header.frame_id", "string")]
_XYZ = ("x", "y", "z")

#: Flattened primitive fields (path, type) of each message, after the header.
_BODY = {
    "imu": [(f"orientation.{c}", "float64") for c in (*_XYZ, "w")]
    + [("orientation_covariance", "float64[9]")]
    + [(f"angular_velocity.{c}", "float64") for c in _XYZ]
    + [("angular_velocity_covariance", "float64[9]")]
    + [(f"linear_acceleration.{c}", "float64") for c in _XYZ]
    + [("linear_acceleration_covariance", "float64[9]")],
    "mag": [(f"magnetic_field.{c}", "float64") for c in _XYZ] + [("magnetic_field_covariance", "float64[9]")],
}

#: numpy dtype of the float block at the end of a payload.
_BLOCK = {
    "imu": np.dtype(
        [
            ("orientation", "<f8", (4,)),  # x, y, z, w as in the message
            ("orientation_covariance", "<f8", (9,)),
            ("angular_velocity", "<f8", (3,)),
            ("angular_velocity_covariance", "<f8", (9,)),
            ("linear_acceleration", "<f8", (3,)),
            ("linear_acceleration_covariance", "<f8", (9,)),
        ]
    ),
    "mag": np.dtype([("magnetic_field", "<f8", (3,)), ("magnetic_field_covariance", "<f8", (9,))]),
}

_PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}


def _canonical_type(name: str, pkg: str) -> str:
    """'geometry_msgs/msg/Vector3' → 'geometry_msgs/Vector3'; 'Header' → 'std_msgs/Header'."""
    base = name.split("[", 1)[0]
    if base in _PRIMITIVES:
        return base
    parts = base.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    if len(parts) == 2:
        return base
    if base == "Header":
        return "std_msgs/Header"
    return f"{pkg}/{base}"


def flatten_msgdef(schema_name: str, text: str) -> list[tuple[str, str]] | None:
    """The primitive fields of a concatenated ROS 2 .msg definition in serialization order, as
    (dotted path, type[array]) pairs; None if the text cannot be understood (unknown nested type,
    dynamic arrays of messages, a recursion).

    ``builtin_interfaces/Time`` not defined in the text is taken as (uint32 sec, uint32 nanosec),
    as mcap_ros2's decoder does."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = _canonical_type(schema_name, schema_name.split("/")[0])
    chunks = re.split(r"^={3,}\s*$", text, flags=re.MULTILINE)
    for i, chunk in enumerate(chunks):
        lines = chunk.strip().splitlines()
        if i > 0:
            m = re.match(r"^MSG:\s+(\S+)$", lines[0].strip()) if lines else None
            if m is None:
                return None
            current = _canonical_type(m.group(1), m.group(1).split("/")[0])
            lines = lines[1:]
        fields = []
        pkg = current.split("/")[0]
        for line in lines:
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            if "=" in line:  # constant
                continue
            tokens = line.split()
            if len(tokens) < 2:
                return None
            ftype, fname = tokens[0], tokens[1]
            suffix = ""
            if "[" in ftype:
                suffix = ftype[ftype.index("["):]
            fields.append((fname, _canonical_type(ftype, pkg) + suffix))
        sections[current] = fields
    sections.setdefault("builtin_interfaces/Time", [("sec", "uint32"), ("nanosec", "uint32")])

    out: list[tuple[str, str]] = []

    def walk(type_name: str, prefix: str, depth: int) -> bool:
        if depth > 16 or type_name not in sections:
            return False
        for fname, ftype in sections[type_name]:
            base = ftype.split("[", 1)[0]
            path = f"{prefix}{fname}"
            if base in _PRIMITIVES:
                out.append((path, ftype))
            elif ftype != base:
                return False  # arrays of messages: not a fixed layout
            elif not walk(base, path + ".", depth + 1):
                return False
        return True

    top = _canonical_type(schema_name, schema_name.split("/")[0])
    return out if walk(top, "", 0) else None


@dataclass(frozen=True)
class FastLayout:
    """A schema the fast path decodes: kind "imu" or "mag", and the type of header.stamp.sec."""

    kind: str
    sec_dtype: str  # "<i4" or "<u4"

    @property
    def block(self) -> np.dtype:
        return _BLOCK[self.kind]


def fast_layout(schema_name: str, schema_text: str) -> FastLayout | None:
    """FastLayout of a ros2msg schema whose fields are exactly those of sensor_msgs Imu or
    MagneticField (names, types and order), else None (then the generic decoder is used)."""
    flat = flatten_msgdef(schema_name, schema_text)
    if flat is None or len(flat) < 3:
        return None
    head, body = flat[:3], flat[3:]
    if head[0][0] != _STAMP[0][0] or head[0][1] not in ("int32", "uint32") or head[1:] != _STAMP[1:]:
        return None
    for kind, expected in _BODY.items():
        if body == expected:
            return FastLayout(kind, "<i4" if head[0][1] == "int32" else "<u4")
    return None


def payload_length(kind: str, frame_id_bytes: int) -> int:
    """CDR payload length of one message whose frame id has `frame_id_bytes` UTF-8 bytes."""
    slen = frame_id_bytes + 1
    return 4 + ((12 + slen + 7) // 8) * 8 + _BLOCK[kind].itemsize


def _field(rows: np.ndarray, dtype: str | np.dtype, offset: int) -> np.ndarray:
    n, length = rows.shape
    return np.ndarray((n,), dtype=dtype, buffer=rows, offset=offset, strides=(length,))


def decode_batch(rows: np.ndarray, layout: FastLayout) -> tuple[np.ndarray, dict[str, np.ndarray], list[str]]:
    """Decode equal-length CDR payloads, one per row of the uint8 array `rows` (n, L).

    Returns (ok, fields, frame_ids): ok (n,) bool marks the rows decoded here (the others need the
    generic decoder: another encapsulation, a string length that does not fit L, a frame id that
    is not UTF-8); fields holds, for the ok rows in order, "sec", "nanosec", the float block's
    fields (see the module docstring; orientation as x, y, z, w) and "frame_id_code" (int32
    index into frame_ids, the distinct frame ids decoded as mcap_ros2 does)."""
    rows = np.ascontiguousarray(rows, dtype=np.uint8)
    n, length = rows.shape
    data_at = length - layout.block.itemsize
    if n == 0 or data_at < 16:
        return np.zeros(n, bool), {}, []
    slen = _field(rows, "<u4", 12).astype(np.int64)
    ok = (rows[:, 1] == 1) & (4 + ((12 + slen + 7) // 8) * 8 == data_at)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return ok, {}, []
    sub = rows if idx.size == n else rows[idx]
    fields, frame_ids, good = _decode_rows(sub, layout, data_at)
    if not good.all():
        ok[idx[~good]] = False
        if not good.any():
            return ok, {}, []
        fields, frame_ids, _ = _decode_rows(sub[good], layout, data_at)
    return ok, fields, frame_ids


def _decode_rows(rows: np.ndarray, layout: FastLayout, data_at: int) -> tuple[dict[str, np.ndarray], list[str], np.ndarray]:
    n = rows.shape[0]
    # frame ids: bytes 16 .. 16+slen-1 (without the NUL); "" when slen <= 1 (as mcap_ros2 reads them)
    id_area = rows[:, 12:data_at]
    if np.array_equal(id_area, np.broadcast_to(id_area[0], id_area.shape)):
        uniq, codes = id_area[:1], np.zeros(n, np.int32)
    else:
        uniq, inv = np.unique(id_area, axis=0, return_inverse=True)
        codes = inv.astype(np.int32).reshape(-1)
    frame_ids: list[str] = []
    good = np.ones(n, bool)
    for i, u in enumerate(uniq):
        k = int(np.frombuffer(u[:4].tobytes(), "<u4")[0])
        try:
            frame_ids.append("" if k <= 1 else u[4:4 + k - 1].tobytes().decode("utf-8"))
        except UnicodeDecodeError:
            frame_ids.append("")
            good &= codes != i
    fields: dict[str, np.ndarray] = {
        "sec": _field(rows, layout.sec_dtype, 4).astype(np.int64),
        "nanosec": _field(rows, "<u4", 8).astype(np.int64),
        "frame_id_code": codes,
    }
    view = _field(rows, layout.block, data_at)
    for name in layout.block.names:
        fields[name] = np.array(view[name], dtype=np.float64)
    return fields, frame_ids, good


def encode_batch(kind: str, sec: np.ndarray, nanosec: np.ndarray, frame_id: str,
                 values: dict[str, np.ndarray], sec_dtype: str = "<i4") -> np.ndarray:
    """CDR payloads (n, L) uint8 of n messages with one frame id: the bytes mcap_ros2's encoder
    writes for the same field values. `values` maps the float block's field names ("orientation"
    x y z w, "angular_velocity", ...) to (n, k) arrays; missing fields are written as zeros."""
    sec = np.asarray(sec)
    n = sec.shape[0]
    fid = frame_id.encode("utf-8")
    length = payload_length(kind, len(fid))
    block = _BLOCK[kind]
    rows = np.zeros((n, length), np.uint8)
    rows[:, 1] = 1
    _field(rows, sec_dtype, 4)[:] = sec
    _field(rows, "<u4", 8)[:] = nanosec
    _field(rows, "<u4", 12)[:] = len(fid) + 1
    if fid:
        rows[:, 16:16 + len(fid)] = np.frombuffer(fid, np.uint8)
    view = _field(rows, block, length - block.itemsize)
    for name in block.names:
        if name in values:
            view[name] = np.asarray(values[name], dtype=np.float64).reshape(n, -1)
    return rows
