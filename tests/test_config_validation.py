"""Settings that pass validation run; settings that would break a run are refused in one line
naming the file and the key: filter settings (ranges, docs/config.md), device profiles,
column mappings, and TOML documents nested too deep for the parser."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

import attlog
from attlog.calibration.calfile import load_calibration
from attlog.calibration.device_profile import load_device_profile_info, paper_profile_path
from attlog.config_file import load_config
from attlog.errors import ConfigError
from attlog.estimation.config import INF_MEANS_OFF, RANGES, EkfConfig, range_text
from attlog.estimation.presets import PRESETS, preset_config
from attlog.io.tables.mapping import load_mapping
from attlog.io.layout import load_layout

DOCS = Path(__file__).resolve().parents[1] / "docs"


def write(tmp_path: Path, text: str, name: str = "settings.toml") -> Path:
    """text written to tmp_path/name."""
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def one_line_error(load, path: Path, *words: str) -> str:
    """The message of the ConfigError load(path) raises: one line, naming the file and the words."""
    with pytest.raises(ConfigError) as err:
        load(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


def toml_value(name: str, v: float) -> str:
    """v as the TOML value of setting name (three of it for the per-axis gyro noise)."""
    return f"[{v!r}, {v!r}, {v!r}]" if name == "gyro_noise_dps_rthz" else repr(float(v))


# --------------------------------------------------------------------------------------------
# Filter settings: each has a range
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(RANGES))
def test_a_value_past_its_range_is_one_line_naming_file_and_key(tmp_path: Path, name: str) -> None:
    lo, hi, _ = RANGES[name]
    for bad in (1e308, -1e308, hi * 2 if hi > 0 else 1.0, lo - 1.0 if lo <= 0 else lo / 2):
        p = write(tmp_path, f"[filter]\n{name} = {toml_value(name, bad)}\n")
        msg = one_line_error(load_config, p, f"[filter] {name}: must be within {range_text(name)}")
        assert msg.endswith(f"got {bad:g}"), msg


def test_bias_random_walk_of_1e12_is_refused(tmp_path: Path) -> None:
    p = write(tmp_path, "[filter]\nbias_rw_dps_rts = 1e12\n")
    msg = one_line_error(load_config, p)
    assert msg == f"{p}: [filter] bias_rw_dps_rts: must be within 0 to 1 (°/s)/√s, got 1e+12"


def test_python_config_checks_the_same_ranges() -> None:
    for name, (lo, hi, _) in RANGES.items():
        for v in (lo, hi):
            EkfConfig().updated(**{name: v})
        with pytest.raises(ConfigError, match=rf"^{name} must be within"):
            EkfConfig().updated(**{name: 1e308})
        with pytest.raises(ConfigError, match=rf"^{name} must be within"):
            EkfConfig().updated(**{name: math.nan})
        if name in INF_MEANS_OFF:
            EkfConfig().updated(**{name: math.inf})
        else:
            with pytest.raises(ConfigError, match=rf"^{name} must be within"):
                EkfConfig().updated(**{name: math.inf})
    for name in PRESETS:
        preset_config(name)


def test_config_md_gives_every_range() -> None:
    rows = {}
    for line in (DOCS / "config.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"^\| `(\w+)` \| [^|]* \| [^|]* \| (.*) \|$", line)
        if m:
            rows[m.group(1)] = m.group(2)
    for name in RANGES:
        assert rows[name].endswith(f"; range {range_text(name)}"), name


@pytest.fixture(scope="module")
def flight(simulated):
    """A simulated 60 s flight."""
    return simulated("paper-flight", duration=60.0, seed=5).log


def _finite_run(flight, config: EkfConfig, smooth: bool = False) -> None:
    """The run of config on flight gives a finite attitude and σ on every sample."""
    est = attlog.run(flight, config=config, smooth=smooth)
    assert np.all(np.isfinite(est.result.q_nb)), config
    assert np.all(np.isfinite(est.result.sigma_att)), config


@pytest.mark.parametrize("name", list(RANGES))
def test_every_bound_runs_to_a_finite_attitude(flight, name: str) -> None:
    lo, hi, _ = RANGES[name]
    for v in (lo, hi):
        _finite_run(flight, EkfConfig().updated(**{name: v}))


@pytest.mark.parametrize("end", [0, 1])
def test_all_lower_or_all_upper_bounds_at_once_run_and_smooth(flight, end: int) -> None:
    values = {name: r[end] for name, r in RANGES.items()}
    _finite_run(flight, EkfConfig(**values), smooth=True)


def test_calibration_filter_table_is_checked_with_the_file(tmp_path: Path) -> None:
    head = '[calibration]\nformat = "attlog-calibration"\nversion = 1\n'
    p = write(tmp_path, head + "[filter]\nbias_rw_dps_rts = 1e12\n", "cal.toml")
    one_line_error(load_calibration, p, "[filter] bias_rw_dps_rts: must be within 0 to 1")
    p = write(tmp_path, head + "[filter]\nbias_rw = 1\n", "cal.toml")
    one_line_error(load_calibration, p, "[filter] unknown setting 'bias_rw'")
    p = write(tmp_path, head + "[gyro]\noffset = [0, 0, 0]\nmatrix = [[1, 0, 0], [0, 1, 0], [1, 0, 0]]\n", "cal.toml")
    one_line_error(load_calibration, p, "[gyro] matrix: sensor model matrix is singular")


# --------------------------------------------------------------------------------------------
# Device profiles
# --------------------------------------------------------------------------------------------


def _profile(tmp_path: Path, old: str, new: str) -> Path:
    """The shipped device profile with one text replaced, written to tmp_path."""
    text = paper_profile_path().read_text(encoding="utf-8")
    assert text.count(old) == 1
    return write(tmp_path, text.replace(old, new), "board.toml")


@pytest.mark.parametrize("old, new, words", [
    ("counts_per_ut = [", "counts_per_ut = [1e200, 1e200, 1e200] #", "[mag] counts_per_ut must be within 1e-06 to 1e+06"),
    ("sensitivity_mv_per_dps = [", "sensitivity_mv_per_dps = [1e-300, 2, 2] #", "[gyro] sensitivity_mv_per_dps must"),
    ("zero_mv = [1500.0", "zero_mv = [1e308", "[gyro] zero_mv must be within ±1e+09"),
    ("reference_mv = 3300.0", "reference_mv = 1e-300", "[adc] reference_mv must be within"),
])
def test_device_profile_that_makes_no_model_names_file_and_key(tmp_path: Path, old: str, new: str, words: str) -> None:
    one_line_error(load_device_profile_info, _profile(tmp_path, old, new), words)


def test_singular_model_is_named_with_its_table_and_key(tmp_path: Path, monkeypatch) -> None:
    from attlog.calibration import device_profile

    monkeypatch.setattr(device_profile, "GAIN_MAX", 1e300)
    monkeypatch.setattr(device_profile, "VALUE_MAX", 1e300)
    p = _profile(tmp_path, "counts_per_ut = [", "counts_per_ut = [1e200, 1e200, 1e200] #")
    one_line_error(load_device_profile_info, p, "[mag] counts_per_ut (with divider and [adc]) gives no usable",
                   "singular")


# --------------------------------------------------------------------------------------------
# TOML nested too deep, mapping values of the wrong type
# --------------------------------------------------------------------------------------------


DEEP = ["x = " + "[" * 100_000 + "]" * 100_000, "x = " + "{a = " * 5000 + "1" + "}" * 5000,
        "x = " + "[" * 40 + "]" * 40, "[" + ".".join(["a"] * 40) + "]\nb = 1"]


@pytest.mark.parametrize("text", DEEP, ids=["arrays 1e5", "tables 5000", "arrays 40", "dotted 40"])
@pytest.mark.parametrize("load", [load_config, load_mapping, load_calibration, load_device_profile_info, load_layout])
def test_deeply_nested_toml_is_one_line(tmp_path: Path, text: str, load) -> None:
    p = write(tmp_path, text + "\n")
    one_line_error(load, p, "not valid TOML (nested deeper than 32 levels)")


@pytest.mark.parametrize("text, words", [
    ('gyro_unit = ["deg/s"]', "mapping key 'gyro_unit': expected a unit name (one of rad/s, deg/s), got ['deg/s']"),
    ("accel_unit = {g = 1}", "mapping key 'accel_unit': expected a unit name"),
    ("mag_unit = 3", "mapping key 'mag_unit': expected a unit name"),
    ('reference_world = ["ned"]', "mapping key 'reference_world'"),
    ("accel_sign = [1]", "mapping key 'accel_sign'"),
    ('preset = ["broad"]', "mapping key 'preset': expected default or broad"),
    ('preset = "sideways"', "mapping key 'preset': unknown preset 'sideways'"),
    ('body_rotation = [["a"]]', "mapping key 'body_rotation'"),
    ("gyro = [" + ", ".join(['"g"'] * 10_000) + "]", "mapping key 'gyro': expected 3 column names, got ['g', "),
])
def test_mapping_value_of_the_wrong_type_names_the_key(tmp_path: Path, text: str, words: str) -> None:
    msg = one_line_error(load_mapping, write(tmp_path, text + "\n"), words)
    assert len(msg) < 300
