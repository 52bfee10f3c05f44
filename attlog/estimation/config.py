"""Filter settings (Q, R, gate, initialisation) with documented defaults (docs/ekf.md, docs/config.md)."""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from ..conventions import STANDARD_GRAVITY
from ..errors import ConfigError
from .measurement_models import MODELS
from .wahba import ACCEL_MAG_METHODS, DEFAULT_ACCEL_MAG_METHOD


#: Accel+mag measurement models of the EKF (docs/ekf.md; measurement_models.MODELS).
MEASUREMENT_MODELS = tuple(MODELS)

#: The accepted closed range (low, high, unit) of each number setting (docs/config.md): what
#: the setting can mean physically, and small enough that no square or product the filter forms
#: from it (variances, densities² × rates) leaves float64. gyro_noise_dps_rthz: each axis.
RANGES: dict[str, tuple[float, float, str]] = {
    "gyro_noise_dps_rthz": (1e-6, 10.0, "°/s/√Hz"),
    "bias_rw_dps_rts": (0.0, 1.0, "(°/s)/√s"),
    "scale_rw_rts": (0.0, 0.1, "1/√s"),
    "tilt_noise_deg_rthz": (1e-4, 1e3, "°/√Hz"),
    "heading_noise_deg_rthz": (1e-4, 1e3, "°/√Hz"),
    "accel_gate_mps2": (1e-3, 1e3, "m/s²"),
    "gravity_mps2": (1.0, 30.0, "m/s²"),
    "inclination_deg": (-90.0, 90.0, "°"),
    "declination_deg": (-180.0, 180.0, "°"),
    "init_tilt_sigma_deg": (1e-3, 180.0, "°"),
    "init_heading_sigma_deg": (1e-3, 180.0, "°"),
    "init_bias_sigma_dps": (1e-6, 100.0, "°/s"),
    "no_still_bias_sigma_dps": (1e-6, 100.0, "°/s"),
    "init_scale_sigma": (1e-6, 1.0, ""),
    "scale_bound": (1e-4, 1.0, ""),
    "gyro_range_dps": (1.0, 1e5, "°/s"),
    "norm_obs_sigma": (1e-9, 1.0, ""),
    "norm_rw_sigma": (0.0, 1.0, ""),
    "meas_norm_sigma": (1e-6, 1.0, ""),
    "max_dt_factor": (1.0, 1e6, ""),
    "gap_rate_dps": (0.0, 1e4, "°/s"),
    "still_window_s": (0.01, 600.0, "s"),
    "still_min_s": (0.0, 3600.0, "s"),
    "max_update_hz": (1e-3, 1e4, "Hz"),
    "mag_delay_s": (-1.0, 1.0, "s"),
    "accel_lowpass_s": (0.0, 600.0, "s"),
    "accel_lowpass_quiet_s": (0.0, 600.0, "s"),
    "tilt_dynamic_factor": (0.0, 100.0, ""),
    "tilt_gate_deg": (0.0, 1e9, "°"),
    "heading_gate_deg": (0.0, 1e9, "°"),
    "field_norm_tol": (0.0, 1e9, ""),
    "new_field_s": (0.0, 1e9, "s"),
    "dip_tol_deg": (0.0, 1e9, "°"),
    "reacquire_s": (0.0, 1e9, "s"),
    "heading_reacquire_s": (0.0, 1e9, "s"),
}

#: Settings that also take inf, which turns their check or limit off (Python and presets; a
#: config file cannot write inf, and the largest value of the range does the same there).
INF_MEANS_OFF = frozenset({"scale_bound", "max_update_hz", "tilt_gate_deg", "heading_gate_deg", "field_norm_tol", "new_field_s", "dip_tol_deg",
                           "reacquire_s", "heading_reacquire_s"})


def _number(x: float) -> str:
    """x as docs/config.md writes a bound: 0.5, 600, 1e-6, 1e9."""
    if x == 0 or 1e-3 <= abs(x) < 1e4:
        return f"{x:g}"
    mantissa, exponent = f"{x:e}".split("e")
    return f"{float(mantissa):g}e{int(exponent)}"


def range_text(name: str) -> str:
    """The accepted range of a number setting as docs/config.md writes it, e.g. "0 to 1 (°/s)/√s"."""
    lo, hi, unit = RANGES[name]
    space = "" if unit.startswith("°") or not unit else " "
    return f"{_number(lo)} to {_number(hi)}{space}{unit}" + (" (or inf)" if name in INF_MEANS_OFF else "")


def check_range(name: str, value: float) -> None:
    """ConfigError, starting with the setting's name, when value is outside its RANGES range."""
    lo, hi, _ = RANGES[name]
    if lo <= value <= hi or (value == float("inf") and name in INF_MEANS_OFF):
        return
    shown = f"{value:g}" if isinstance(value, float) else repr(value)
    raise ConfigError(f"{name} must be within {range_text(name)}, got {shown}")


#: Settings given per gyro axis x, y, z (one number stands for all three).
PER_AXIS = ("gyro_noise_dps_rthz", "gyro_range_dps")
#: A gyro reading at least this fraction of its range is taken as saturated.
RAIL_FRACTION = 0.98


@dataclass(frozen=True)
class EkfConfig:
    """Settings of the 10-state EKF, in the units a person reads (converted once in run_ekf).

    Process noise Q (continuous → discrete per step Δt, docs/ekf.md):
      gyro_noise_dps_rthz — gyro white-noise density (angle random walk), °/s/√Hz, per axis x, y, z
      bias_rw_dps_rts — gyro bias random walk, (°/s)/√s
      scale_rw_rts — gyro scale-factor random walk, 1/√s
    Measurement noise R of the accel+mag quaternion, as densities so that the weight of the
    measurement does not depend on the magnetometer's rate (per-update σ = density·√rate):
      tilt_noise_deg_rthz — attitude error about the world N and E axes, °/√Hz
      heading_noise_deg_rthz — attitude error about the world D axis, °/√Hz
    Gate (paper): the accelerometer is ignored when (‖f‖ − g)² > accel_gate_mps2².
    accel_lowpass_s: the tilt is measured from the specific force low-passed (two first-order
    stages of this time constant in cascade) in a frame that does not turn with the body (vibration and the accelerations of
    bounded motion average out, gravity stays); 0 = the raw sample (paper). A second, quiet
    low-pass (accel_lowpass_quiet_s) is used instead whenever it passes the gate: more
    bandwidth when the body is not accelerating. The gate tests the low-passed norm.
    tilt_dynamic_factor: the tilt measurement's σ grows by this times |‖f̄‖ − g|/g (rad), the
    part of the inertial acceleration the low-pass did not remove.
    max_update_hz: accel+mag updates happen at most this often (the last magnetometer sample of
    each 1/max_update_hz interval); the measurement noise densities keep the information per
    second the same; inf = at every magnetometer sample (paper).
    mag_delay_s: how late the magnetometer's readings are behind the gyro's (s); its time stamps
    are moved back by it. None: estimated from the log (attlog.calibration.timing), 0 where the
    log cannot tell.
    declination_deg: magnetic declination (°, + east) for true-north heading. None: the one the
    log's metadata records when attlog.pipeline.run reads it (attlog.world), else 0 (magnetic north).
    Measurement model: "quaternion" (paper: the Wahba quaternion as a whole) or "decoupled"
    (tilt from the accelerometer, heading from the magnetometer about the vertical only).
    Innovation gates: a tilt / heading correction larger than tilt_gate_deg / heading_gate_deg
    (plus 3σ of the prediction) is rejected; field_norm_tol rejects the magnetometer when
    |‖m‖/‖m₀‖ − 1| exceeds it (‖m₀‖ the field strength at start-up), dip_tol_deg when the
    field's dip seen with the predicted tilt differs from the reference's by more (decoupled
    model). inf disables each. new_field_s: a field that departed from the reference and then
    held its norm, dip and direction in the world this long while the body turned through
    90° becomes the reference (a new room, a new mounting); inf: never.
    A rejected tilt is trusted again at rest; otherwise, after a stretch of rejected
    innovations that agree with each other (each within half its gate of their mean) lasting
    longer than reacquire_s (tilt) or heading_reacquire_s (heading, from a field that passed the
    norm and dip checks), the prediction is taken to be lost: the attitude variance is widened
    along the rejected axes and the measurement is used again.
    scale_bound: the gyro scale factors are kept within 1 ± scale_bound (a MEMS gyro's
    sensitivity is within a few % of its nominal value; inf: unbounded, as the paper): an
    estimate beyond it is projected back onto it, with the states correlated with it.
    gyro_range_dps: the gyro's measurement range per axis x, y, z (°/s; one number for all). None:
    the range the log's metadata records (resolve_sensor_ranges), else none. A reading within
    2 % of it, or at a rail the log itself shows (a level its readings pile up on), is taken
    as saturated: the rotation it missed widens the attitude's uncertainty (docs/ekf.md).
    """

    gyro_noise_dps_rthz: tuple[float, float, float] = (0.05, 0.05, 0.05)
    bias_rw_dps_rts: float = 0.002
    scale_rw_rts: float = 1e-5
    tilt_noise_deg_rthz: float = 2.0
    heading_noise_deg_rthz: float = 16.0
    accel_gate_mps2: float = 0.5
    gravity_mps2: float = STANDARD_GRAVITY
    online_calibration: bool = True
    init: str = "ned"
    inclination_deg: float | None = None
    declination_deg: float | None = None
    wahba_method: str = DEFAULT_ACCEL_MAG_METHOD
    init_tilt_sigma_deg: float = 2.0
    init_heading_sigma_deg: float = 5.0
    init_bias_sigma_dps: float = 0.05
    no_still_bias_sigma_dps: float = 1.0
    init_scale_sigma: float = 0.02
    scale_bound: float = 0.05
    norm_obs_sigma: float = 1e-4
    norm_rw_sigma: float = 1e-5
    meas_norm_sigma: float = 1e-2
    max_dt_factor: float = 10.0
    gap_rate_dps: float = 30.0
    still_window_s: float = 0.5
    still_min_s: float = 1.0
    measurement_model: str = "decoupled"
    max_update_hz: float = 25.0
    mag_delay_s: float | None = None
    accel_lowpass_s: float = 1.5
    accel_lowpass_quiet_s: float = 0.1
    tilt_dynamic_factor: float = 1.0
    tilt_gate_deg: float = 5.0
    heading_gate_deg: float = 10.0
    field_norm_tol: float = 0.1
    new_field_s: float = 45.0
    dip_tol_deg: float = 2.0
    reacquire_s: float = 10.0
    heading_reacquire_s: float = 5.0
    gyro_range_dps: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for name in PER_AXIS:
            g = getattr(self, name)
            if g is None and name == "gyro_range_dps":
                continue
            if isinstance(g, (int, float)) and not isinstance(g, bool):
                object.__setattr__(self, name, (float(g),) * 3)
            elif not isinstance(g, (tuple, list)) or len(g) != 3 or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in g):
                raise ConfigError(f"{name} needs 1 or 3 numbers, got {g!r}")
            else:
                object.__setattr__(self, name, tuple(float(v) for v in g))
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in PER_AXIS:
                continue
            if f.type in ("bool",) and not isinstance(value, bool):
                raise ConfigError(f"{f.name} must be true or false, got {value!r}")
            if f.type == "str" and not isinstance(value, str):
                raise ConfigError(f"{f.name} must be a string, got {value!r}")
            if f.type in ("float", "float | None") and value is not None and (
                    isinstance(value, bool) or not isinstance(value, (int, float))):
                raise ConfigError(f"{f.name} must be a number, got {value!r}")
        if self.init not in ("ned", "relative"):
            raise ConfigError(f"init must be 'ned' or 'relative', got {self.init!r}")
        if self.measurement_model not in MEASUREMENT_MODELS:
            raise ConfigError(f"measurement_model must be one of {', '.join(MEASUREMENT_MODELS)}, "
                              f"got {self.measurement_model!r}")
        raw_only = MODELS[self.measurement_model].raw_accel_only
        if raw_only and self.accel_lowpass_s > 0:
            others = " or ".join(repr(name) for name, m in MODELS.items() if not m.raw_accel_only)
            raise ConfigError(f"accel_lowpass_s needs measurement_model = {others} ({raw_only}): set it to 0")
        if self.wahba_method not in ACCEL_MAG_METHODS:
            raise ConfigError(f"wahba_method must be triad, improved or davenport, got {self.wahba_method!r}")
        for name in RANGES:
            value = getattr(self, name)
            for v in value if isinstance(value, tuple) else (value,):
                if v is not None:
                    check_range(name, v)

    def updated(self, **changes: Any) -> "EkfConfig":
        """A copy with some settings changed (validated)."""
        return replace(self, **changes)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def resolve_sensor_ranges(config: EkfConfig, meta: Any) -> EkfConfig:
    """The config with the gyro range the log's metadata records (meta.extra["gyro_range_dps"],
    °/s per axis: the simulator's, or a device's) when the settings give none."""
    extra = getattr(meta, "extra", None) or {}
    given = extra.get("gyro_range_dps")
    if config.gyro_range_dps is not None or given is None:
        return config
    try:
        return config.updated(gyro_range_dps=tuple(float(v) for v in given))
    except (TypeError, ValueError, ConfigError):
        return config  # metadata that is not a range is not one
