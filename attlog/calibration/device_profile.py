"""Device profiles: a board's nominal raw-counts → SI conversion, read from a TOML file.

The shipped profile (``attlog/data/paper_device.toml``) describes the paper's board; a user
copies and edits it for another board. The file format is documented in the file itself;
per axis of the analogue sensors

    counts = divider · (zero_mv + axis_sign · sensitivity · value) / lsb_mv,
    lsb_mv = reference_mv / 2**bits,

and for the magnetometer counts = zero_counts + axis_sign · counts_per_ut · B. The result is a
:class:`~attlog.calibration.models.DeviceModel` (three affine sensor models and the mounting
rotation), the one path from counts to SI; :func:`device_model_to_counts` is its inverse with
the ADC's rounding and saturation, which the simulator uses to make realistic raw dumps.

attlog.io imports this module and attlog.calibration.models (a raw dump is read through a
profile); both import only the bottom layer and attlog.toml_file (see models' docstring).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..conventions import STANDARD_GRAVITY
from ..errors import ConfigError
from ..toml_file import parse_toml, read_toml, shown
from .models import DeviceModel, LinearSensorModel, rows_times


__all__ = [
    "DeviceProfile",
    "SensorCounts",
    "device_model_from_counts",
    "device_model_to_counts",
    "load_device_profile",
    "load_device_profile_info",
    "paper_profile_path",
    "quantisation_steps",
]

_PAPER = "paper_device.toml"
_MAG_LIMITS = (-32768, 32767)


@dataclass(frozen=True)
class DeviceProfile:
    """A parsed profile: the DeviceModel plus what the protocol and the simulator need."""

    name: str
    device_id: int
    model: DeviceModel
    adc_bits: int
    adc_reference_mv: float
    gyro_range_dps: tuple[float, float, float]
    accel_range_g: float
    mag_range_ut: float
    description: str = ""
    parts: dict[str, list[str]] = field(default_factory=dict)
    source: str = ""

    @property
    def adc_max(self) -> int:
        """Largest ADC count (2**bits − 1)."""
        return (1 << self.adc_bits) - 1

    @property
    def lsb_mv(self) -> float:
        """One ADC count in mV at the ADC pin."""
        return self.adc_reference_mv / (1 << self.adc_bits)


@dataclass(frozen=True)
class SensorCounts:
    """Raw readings made from SI values: gyro (n, 3) and accel (n, 3) ADC counts, mag (m, 3)
    counts (all int64), and how many values were clipped per sensor."""

    gyro: np.ndarray
    accel: np.ndarray
    mag: np.ndarray
    saturated: dict[str, int]


def paper_profile_path() -> Path:
    """Path of the shipped paper profile (inside the installed package)."""
    return Path(str(resources.files("attlog").joinpath("data", _PAPER)))


# ---------------------------------------------------------------- parsing helpers

def _check_keys(table: dict[str, Any], allowed: set[str], required: set[str], where: str, src: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{src}: unknown key{'s' if len(unknown) > 1 else ''} in {where}: "
                          f"{', '.join(unknown)} (allowed: {', '.join(sorted(allowed))})")
    missing = sorted(required - set(table))
    if missing:
        raise ConfigError(f"{src}: missing key{'s' if len(missing) > 1 else ''} in {where}: {', '.join(missing)}")


def _table(doc: dict[str, Any], name: str, src: str) -> dict[str, Any]:
    t = doc.get(name)
    if not isinstance(t, dict):
        raise ConfigError(f"{src}: [{name}] must be a table")
    return t


#: Magnitude bounds of a profile's numbers: gains (sensitivities, counts per unit, dividers,
#: the ADC reference) within [GAIN_MIN, GAIN_MAX], offsets and ranges at most VALUE_MAX. Wide
#: for any real board, and narrow enough that every counts → SI model they make is invertible.
GAIN_MIN, GAIN_MAX = 1e-6, 1e6
VALUE_MAX = 1e9


def _num(value: Any, where: str, src: str, *, positive: bool = False, nonzero: bool = False) -> float:
    """A finite number; a gain (positive or nonzero) of magnitude GAIN_MIN .. GAIN_MAX, any
    other at most VALUE_MAX in magnitude. ConfigError naming the file and the key otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{src}: {where} must be a number, got {shown(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{src}: {where} must be finite, got {value!r}")
    if positive and v <= 0:
        raise ConfigError(f"{src}: {where} must be > 0, got {value!r}")
    if nonzero and v == 0:
        raise ConfigError(f"{src}: {where} must not be 0")
    if (positive or nonzero) and not GAIN_MIN <= abs(v) <= GAIN_MAX:
        raise ConfigError(f"{src}: {where} must be within {GAIN_MIN:g} to {GAIN_MAX:g} in magnitude, got {value!r}")
    if abs(v) > VALUE_MAX:
        raise ConfigError(f"{src}: {where} must be within ±{VALUE_MAX:g}, got {value!r}")
    return v


def _vec3(table: dict[str, Any], key: str, where: str, src: str, default: Any = None, **kw: bool) -> np.ndarray:
    value = table.get(key, default)
    if value is None:
        raise ConfigError(f"{src}: missing key {key} in [{where}]")
    vals = value if isinstance(value, list) else [value] * 3
    if len(vals) != 3:
        raise ConfigError(f"{src}: [{where}] {key} must have 3 values (x, y, z), got {len(vals)}")
    return np.array([_num(v, f"[{where}] {key}", src, **kw) for v in vals])


def _signs(table: dict[str, Any], where: str, src: str) -> np.ndarray:
    s = _vec3(table, "axis_sign", where, src, default=[1, 1, 1])
    if not np.all(np.isin(s, (-1.0, 1.0))):
        raise ConfigError(f"{src}: [{where}] axis_sign values must be 1 or -1, got {s.tolist()}")
    return s


def _parts(table: dict[str, Any], where: str, src: str) -> list[str]:
    p = table.get("parts", [])
    p = [p] * 3 if isinstance(p, str) else p
    if not isinstance(p, list) or not all(isinstance(x, str) for x in p):
        raise ConfigError(f"{src}: [{where}] parts must be a string or a list of strings")
    return list(p)


_TOP = {"name", "description", "device_id", "adc", "gyro", "accel", "mag", "mounting"}
_ADC = {"bits", "reference_mv"}
_GYRO = {"parts", "zero_mv", "sensitivity_mv_per_dps", "range_dps", "divider", "axis_sign"}
_ACCEL = {"parts", "g_select", "zero_mv", "sensitivity_mv_per_g", "range_g", "divider", "axis_sign"}
_MAG = {"parts", "period_select", "zero_counts", "counts_per_ut", "range_ut", "axis_sign"}
_MOUNT = {"body_from_sensor"}


def _parse(doc: dict[str, Any], src: str, default_name: str) -> DeviceProfile:
    _check_keys(doc, _TOP, {"adc", "gyro", "accel", "mag"}, "the top level", src)
    adc, gyro, accel, mag = (_table(doc, k, src) for k in ("adc", "gyro", "accel", "mag"))
    _check_keys(adc, _ADC, _ADC, "[adc]", src)
    _check_keys(gyro, _GYRO, {"zero_mv", "sensitivity_mv_per_dps"}, "[gyro]", src)
    _check_keys(accel, _ACCEL, {"zero_mv", "sensitivity_mv_per_g"}, "[accel]", src)
    _check_keys(mag, _MAG, {"counts_per_ut"}, "[mag]", src)

    bits = adc["bits"]
    if isinstance(bits, bool) or not isinstance(bits, int) or not 1 <= bits <= 16:
        raise ConfigError(f"{src}: [adc] bits must be an integer 1..16, got {bits!r}")
    ref_mv = _num(adc["reference_mv"], "[adc] reference_mv", src, positive=True)
    lsb = ref_mv / (1 << bits)

    # gyro: counts per (rad/s)
    g_sign = _signs(gyro, "gyro", src)
    g_div = _vec3(gyro, "divider", "gyro", src, default=1.0, positive=True)
    g_zero = _vec3(gyro, "zero_mv", "gyro", src) * g_div / lsb
    g_sens = _vec3(gyro, "sensitivity_mv_per_dps", "gyro", src, nonzero=True)
    g_counts_per_rads = g_sign * g_div * g_sens * (180.0 / math.pi) / lsb
    g_range = _vec3(gyro, "range_dps", "gyro", src, default=[0, 0, 0])

    a_sign = _signs(accel, "accel", src)
    a_div = _vec3(accel, "divider", "accel", src, default=1.0, positive=True)
    a_zero = _vec3(accel, "zero_mv", "accel", src) * a_div / lsb
    a_sens = _vec3(accel, "sensitivity_mv_per_g", "accel", src, nonzero=True)
    a_counts_per_ms2 = a_sign * a_div * a_sens / STANDARD_GRAVITY / lsb
    a_range = _num(accel.get("range_g", 0.0), "[accel] range_g", src)
    if "g_select" in accel:
        _num(accel["g_select"], "[accel] g_select", src, positive=True)

    m_sign = _signs(mag, "mag", src)
    m_zero = _vec3(mag, "zero_counts", "mag", src, default=0.0)
    m_counts_per_ut = m_sign * _vec3(mag, "counts_per_ut", "mag", src, nonzero=True)
    m_range = _num(mag.get("range_ut", 0.0), "[mag] range_ut", src)
    if "period_select" in mag:
        _num(mag["period_select"], "[mag] period_select", src, positive=True)

    rot = np.eye(3)
    if "mounting" in doc:
        mount = _table(doc, "mounting", src)
        _check_keys(mount, _MOUNT, set(), "[mounting]", src)
        if "body_from_sensor" in mount:
            m = mount["body_from_sensor"]
            if not (isinstance(m, list) and len(m) == 3 and all(isinstance(r, list) and len(r) == 3 for r in m)):
                raise ConfigError(f"{src}: [mounting] body_from_sensor must be a 3×3 array of rows")
            rot = np.array([[_num(v, "[mounting] body_from_sensor", src) for v in row] for row in m])
            if not (np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) and np.linalg.det(rot) > 0):
                raise ConfigError(f"{src}: [mounting] body_from_sensor must be a rotation (orthonormal, det +1)")

    name = doc.get("name", default_name)
    desc = doc.get("description", "")
    if not isinstance(name, str) or not isinstance(desc, str):
        raise ConfigError(f"{src}: name and description must be strings")
    dev_id = doc.get("device_id", 0)
    if isinstance(dev_id, bool) or not isinstance(dev_id, int) or not 0 <= dev_id <= 0xFFFFFFFF:
        raise ConfigError(f"{src}: device_id must be an integer 0 .. 0xFFFFFFFF, got {dev_id!r}")

    model = DeviceModel(
        gyro=_model("gyro", "sensitivity_mv_per_dps", g_zero, g_counts_per_rads, "rad/s", src),
        accel=_model("accel", "sensitivity_mv_per_g", a_zero, a_counts_per_ms2, "m/s2", src),
        mag=_model("mag", "counts_per_ut", m_zero, m_counts_per_ut, "uT", src),
        body_from_sensor=rot,
        name=name,
    )
    return DeviceProfile(
        name=name, device_id=dev_id, model=model, adc_bits=bits, adc_reference_mv=ref_mv,
        gyro_range_dps=tuple(float(v) for v in g_range), accel_range_g=a_range, mag_range_ut=m_range,
        description=desc,
        parts={k: _parts(t, k, src) for k, t in (("gyro", gyro), ("accel", accel), ("mag", mag))},
        source=src,
    )


def _model(sensor: str, key: str, zero: np.ndarray, gain: np.ndarray, unit: str, src: str) -> LinearSensorModel:
    """One sensor's counts → SI model; ConfigError naming the file, the table and its gain key
    when the numbers make no invertible model."""
    try:
        return LinearSensorModel.per_axis(zero, gain, unit)
    except ValueError as exc:
        raise ConfigError(f"{src}: [{sensor}] {key} (with divider and [adc]) gives no usable counts → {unit} "
                          f"model: {exc}") from None


def load_device_profile_info(path: str | Path | None = None) -> DeviceProfile:
    """Read a device profile TOML (None: the shipped paper profile). Raises ConfigError naming
    the file for a missing or malformed file, unknown keys (named) and out-of-range values."""
    if path is None:
        src = f"<attlog>/data/{_PAPER}"
        doc = parse_toml(resources.files("attlog").joinpath("data", _PAPER).read_text(encoding="utf-8"), src)
        default_name = "paper-board"
    else:
        src = str(path)
        doc = read_toml(path, "device profile")
        default_name = Path(path).stem
    return _parse(doc, src, default_name)


def load_device_profile(path: str | Path | None = None) -> DeviceModel:
    """The DeviceModel (counts → SI) of a profile file; None reads the shipped paper profile."""
    return load_device_profile_info(path).model


# ---------------------------------------------------------------- counts <-> SI

def _inverse(model: LinearSensorModel, si: np.ndarray) -> np.ndarray:
    """raw with model.apply(raw) == si: raw = M⁻¹ si + offset, row by row (the same bits for a
    row whatever the other rows: a dump converted in pieces gives the counts of one pass)."""
    return rows_times(si, np.linalg.inv(np.asarray(model.matrix, dtype=np.float64))) + model.offset


def device_model_to_counts(
    model: DeviceModel | DeviceProfile,
    omega_b: np.ndarray,
    f_b: np.ndarray,
    m_b: np.ndarray | None = None,
    *,
    adc_bits: int | None = None,
    mag_limits: tuple[int, int] = _MAG_LIMITS,
) -> SensorCounts:
    """SI body-frame readings → the integer counts the device would send.

    omega_b (n, 3) rad/s, f_b (n, 3) m/s², m_b (m, 3) µT (or None). Undoes the mounting
    rotation and the affine sensor models, rounds to the nearest count (an ideal mid-tread
    ADC) and clips gyro and accelerometer counts to 0 .. 2**adc_bits − 1 and magnetometer
    counts to `mag_limits`. `adc_bits` defaults to the profile's when a DeviceProfile is given
    (required for a bare DeviceModel)."""
    if isinstance(model, DeviceProfile):
        adc_bits = model.adc_bits if adc_bits is None else adc_bits
        model = model.model
    if adc_bits is None:
        raise ValueError("adc_bits is required with a DeviceModel (or pass a DeviceProfile)")
    top = (1 << int(adc_bits)) - 1
    r_inv = np.linalg.inv(np.asarray(model.body_from_sensor, dtype=np.float64))

    def counts(lin: LinearSensorModel, body: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, int]:
        raw = np.rint(_inverse(lin, rows_times(body, r_inv)))
        bad = ~np.isfinite(raw)
        raw[bad] = lo
        clipped = int(np.count_nonzero((raw < lo) | (raw > hi))) + int(np.count_nonzero(bad))
        return np.clip(raw, lo, hi).astype(np.int64), clipped

    g, ng = counts(model.gyro, omega_b, 0, top)
    a, na = counts(model.accel, f_b, 0, top)
    if m_b is None:
        m, nm = np.zeros((0, 3), dtype=np.int64), 0
    else:
        m, nm = counts(model.mag, m_b, mag_limits[0], mag_limits[1])
    return SensorCounts(g, a, m, {"gyro": ng, "accel": na, "mag": nm})


def device_model_from_counts(
    model: DeviceModel | DeviceProfile, gyro: np.ndarray, accel: np.ndarray, mag: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Counts → SI body-frame readings (omega_b rad/s, f_b m/s², m_b µT): what
    DeviceModel.to_imu_log does, on bare arrays."""
    if isinstance(model, DeviceProfile):
        model = model.model

    r = np.asarray(model.body_from_sensor, dtype=np.float64)
    w = rows_times(model.gyro.apply(gyro), r)
    f = rows_times(model.accel.apply(accel), r)
    m = None if mag is None else rows_times(model.mag.apply(mag), r)
    return w, f, m


def quantisation_steps(model: DeviceModel | DeviceProfile) -> dict[str, list[float]]:
    """One count in SI per body axis: gyro °/s, accel m/s² and mg, mag µT (column norms of
    mounting · matrix; for aligned axes simply 1/sensitivity)."""
    if isinstance(model, DeviceProfile):
        model = model.model
    r = np.asarray(model.body_from_sensor, dtype=np.float64)

    def step(lin: LinearSensorModel) -> np.ndarray:
        return np.abs(r @ lin.matrix).max(axis=1)

    acc = step(model.accel)
    return {
        "gyro_dps": np.degrees(step(model.gyro)).tolist(),
        "accel_ms2": acc.tolist(),
        "accel_mg": (acc / STANDARD_GRAVITY * 1000.0).tolist(),
        "mag_ut": step(model.mag).tolist(),
    }
