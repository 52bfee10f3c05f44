"""Named sets of filter settings: `default` (attlog's robust defaults) and `paper` (the method
exactly as published: the Wahba quaternion from the improved TRIAD as the measurement, the
accelerometer-norm gate as the only rejection, no averaging, no field checks)."""
from __future__ import annotations

from typing import Any

from ..errors import ConfigError
from .config import EkfConfig

PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "paper": {
        "measurement_model": "quaternion",
        "max_update_hz": float("inf"),
        "mag_delay_s": 0.0,
        "tilt_noise_deg_rthz": 0.5,
        "heading_noise_deg_rthz": 2.0,
        "wahba_method": "improved",
        "accel_lowpass_s": 0.0,
        "accel_lowpass_quiet_s": 0.0,
        "tilt_dynamic_factor": 0.0,
        "tilt_gate_deg": float("inf"),
        "heading_gate_deg": float("inf"),
        "field_norm_tol": float("inf"),
        "new_field_s": float("inf"),
        "dip_tol_deg": float("inf"),
        "reacquire_s": float("inf"),
        "heading_reacquire_s": float("inf"),
        "scale_bound": float("inf"),
    },
}


def preset_config(name: str, base: EkfConfig | None = None) -> EkfConfig:
    """The settings of preset `name` applied over `base` (default: EkfConfig())."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    return (base or EkfConfig()).updated(**PRESETS[name])
