"""attlog.settings: the filter's layered configuration (defaults → calibration → preset → config
file → flags, each layer over the one before) that `attlog run` and attlog.api.run share, and the
checks run_settings makes of the command line before any work."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

import attlog.api
from attlog.cli import app
from attlog.errors import ConfigError, OptionError
from attlog.estimation.config import EkfConfig
from attlog.settings import layered_config, run_settings

DEFAULT = EkfConfig()


def _toml(path, **settings):
    lines = ["[filter]"] + [f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v}" for k, v in settings.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _calibration(**settings):
    """A calibration as layered_config sees it: its measured noise as filter settings."""
    return SimpleNamespace(filter_settings=settings)


def test_the_api_and_the_cli_share_one_layering():
    assert attlog.api.layered_config is layered_config


def test_each_layer_by_hand(tmp_path):
    # the defaults
    assert layered_config() == DEFAULT
    # a calibration's measured noise over the defaults
    cfg = layered_config(calibration=_calibration(tilt_noise_deg_rthz=0.3))
    assert cfg.tilt_noise_deg_rthz == 0.3 and cfg.wahba_method == DEFAULT.wahba_method
    # a preset over the defaults
    cfg = layered_config(preset="paper")
    assert (cfg.measurement_model, cfg.wahba_method, cfg.tilt_noise_deg_rthz) == ("quaternion", "improved", 0.5)
    assert cfg.declination_deg == DEFAULT.declination_deg
    # a config file over the defaults
    cfg = layered_config(_toml(tmp_path / "c.toml", declination_deg=5.0))
    assert cfg.declination_deg == 5.0 and cfg.measurement_model == DEFAULT.measurement_model
    # a flag over the defaults (None: not given)
    cfg = layered_config(declination_deg=-21.0, init=None)
    assert cfg.declination_deg == -21.0 and cfg.init == DEFAULT.init


def test_a_flag_beats_the_file_beats_the_preset_beats_the_calibration_beats_the_default(tmp_path):
    calib = _calibration(tilt_noise_deg_rthz=0.3, bias_rw_dps_rts=0.002)
    cfg_file = _toml(tmp_path / "c.toml", tilt_noise_deg_rthz=0.7, declination_deg=5.0)
    assert DEFAULT.tilt_noise_deg_rthz not in (0.3, 0.5, 0.7, 0.9)
    assert layered_config(calibration=calib).tilt_noise_deg_rthz == 0.3
    assert layered_config(calibration=calib, preset="paper").tilt_noise_deg_rthz == 0.5
    assert layered_config(cfg_file, calibration=calib, preset="paper").tilt_noise_deg_rthz == 0.7
    cfg = layered_config(cfg_file, calibration=calib, preset="paper", tilt_noise_deg_rthz=0.9, declination_deg=-21.0)
    assert cfg.tilt_noise_deg_rthz == 0.9 and cfg.declination_deg == -21.0
    # what a later layer does not name, the earlier one keeps
    assert cfg.bias_rw_dps_rts == 0.002  # calibration
    assert cfg.wahba_method == "improved" and math.isinf(cfg.tilt_gate_deg)  # preset
    assert cfg.init == DEFAULT.init  # default


def test_an_ekf_config_is_taken_whole(tmp_path):
    given = EkfConfig(declination_deg=3.0)
    assert layered_config(given, preset="paper") == given  # a config object replaces the layers under it
    assert layered_config(given, init="relative") == given.updated(init="relative")


def test_layering_errors_name_the_setting(tmp_path):
    with pytest.raises(ConfigError, match="unknown preset 'fastest'"):
        layered_config(preset="fastest")
    with pytest.raises(ConfigError, match=r"c\.toml: \[filter\] declination_deg: must be within") as info:
        layered_config(_toml(tmp_path / "c.toml", declination_deg=400.0))
    assert (info.value.file, info.value.key) == (str(tmp_path / "c.toml"), "[filter] declination_deg")
    with pytest.raises(ConfigError, match="unknown filter setting") as info:
        layered_config(_toml(tmp_path / "d.toml", declinaton_deg=4.0))
    assert info.value.file == str(tmp_path / "d.toml") and "did you mean declination_deg?" in info.value.message
    with pytest.raises(ConfigError, match="init must be 'ned' or 'relative'"):
        layered_config(init="sideways")


# ----------------------------------------------------------------------------- the command line


def test_run_settings_layers_the_command_line_as_the_api_does(tmp_path):
    cfg_file = _toml(tmp_path / "c.toml", tilt_noise_deg_rthz=0.7, declination_deg=5.0)
    rs = run_settings([str(tmp_path / "f.csv")], config=cfg_file, preset="paper", declination=-21.0,
                      init="RELATIVE", no_plots=True)
    assert rs.config == layered_config(cfg_file, preset="paper", declination_deg=-21.0, init="relative")
    assert (rs.config.tilt_noise_deg_rthz, rs.config.declination_deg, rs.config.init) == (0.7, -21.0, "relative")
    assert rs.run_kwargs["config"] is rs.config
    assert not rs.batch and rs.log == str(tmp_path / "f.csv")
    assert rs.output == str(tmp_path / "f.attlog.csv") and rs.plots_dir is None
    assert rs.protect == (str(cfg_file),)


def test_run_settings_outputs_and_batches(tmp_path):
    a, b = str(tmp_path / "a.csv"), str(tmp_path / "b.csv")
    rs = run_settings([a])
    assert rs.plots_dir == str(tmp_path)  # figures beside the output by default
    rs = run_settings([a], output="-")
    assert rs.output == "-" and rs.plots_dir is None
    rs = run_settings([a, b], output=str(tmp_path / "out") + "/", plots=tmp_path / "p", out_format=".parquet")
    assert rs.batch and rs.logs == (a, b) and rs.plots_dir == str(tmp_path / "p")
    assert run_settings([a], output=str(tmp_path / "o") + "/").batch  # a directory output is a batch of one


@pytest.mark.parametrize("kwargs, option, message", [
    ({"init": "sideways"}, "'--init'", "'sideways' is not one of ned, relative"),
    ({"plot_format": "gif"}, "'--plot-format'", "'gif' is not one of png, svg, pdf"),
    ({"preset": "fastest"}, "'--preset'", "'fastest' is not one of default, paper"),
    ({"declination": 200.0}, "'--declination'", "must be within"),
    ({"output": "f.txt"}, "'-o' / '--output'", "'f.txt' must end in .csv, .csv.gz, .parquet, .mcap"),
    ({"output": "-", "as_json": True}, "'--json'", "cannot be combined with '-o -'"),
    ({"columns": "t,nope"}, "'--columns'", "unknown column nope"),
    ({"jobs": 2}, "'-j/--strict/--scheduler'", "are for batches"),
    ({"world": "ecef"}, "'--world'", "'ecef' is not ned or enu"),
    ({"include_raw": True}, "'--include-raw'", "needs a .mcap output"),
])
def test_run_settings_usage_errors_name_the_option(tmp_path, kwargs, option, message):
    with pytest.raises(OptionError) as info:
        run_settings([str(tmp_path / "f.csv")], **kwargs)
    assert info.value.option == option and message in info.value.message
    assert isinstance(info.value, ConfigError)


def test_the_cli_shows_an_option_error_as_a_usage_error(tmp_path):
    res = CliRunner().invoke(app, ["run", str(tmp_path / "f.csv"), "--init", "sideways"], prog_name="attlog")
    assert res.exit_code == 2
    assert res.stderr.strip() == ("attlog: error: Invalid value for '--init': 'sideways' is not one of ned, relative "
                                  "(see 'attlog run --help')")


def test_a_list_of_logs_skips_blank_and_comment_lines_and_names_a_file_that_is_not_text(tmp_path):
    from attlog.errors import InputError
    from attlog.settings import read_log_list

    listing = tmp_path / "logs.txt"
    listing.write_text("# flights of 2025-05-01\na.csv\n\n  b.bin  \n", encoding="utf-8")
    assert read_log_list(str(listing)) == ["a.csv", "b.bin"]
    listing.write_bytes(b"a.csv\n\xff\xfe\n")
    with pytest.raises(InputError, match="not UTF-8 text") as info:
        read_log_list(str(listing))
    assert info.value.file == str(listing)
    res = CliRunner().invoke(app, ["run", "--from-list", str(listing), "-o", str(tmp_path / "out") + "/"])
    assert res.exit_code == 1 and res.stderr.startswith(f"attlog: error: {listing}: not UTF-8 text")


def test_gyro_range_flag_is_one_or_three_numbers():
    from attlog.settings import parse_gyro_range

    assert parse_gyro_range(None) is None
    assert parse_gyro_range("2000") == (2000.0, 2000.0, 2000.0)
    assert parse_gyro_range("500,500,150") == (500.0, 500.0, 150.0)
    for bad in ("fast", "500,150", "0", "1e9", "500,,150"):
        with pytest.raises(OptionError, match="--gyro-range"):
            parse_gyro_range(bad)


def test_gyro_range_reaches_the_filter_and_a_bad_one_is_a_usage_error(tmp_path):
    import pandas as pd

    flight = tmp_path / "sat.csv"
    r = CliRunner().invoke(app, ["simulate", "--scenario", "saturation", "--duration", "60", "--seed", "8",
                                 "-o", str(flight)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["run", str(flight), "--gyro-range", "fast", "--no-plots", "-o", str(tmp_path / "o.csv")])
    assert r.exit_code == 2 and "--gyro-range" in r.output
    out = tmp_path / "o.csv"
    r = CliRunner().invoke(app, ["run", str(flight), "--gyro-range", "100", "--no-plots", "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    flags = pd.read_csv(out, comment="#")["flags"].to_numpy()
    assert (flags & 512).sum() > (flags.size // 10)  # with a 100 °/s range most of the turning is at the rail
