"""The attlog error family and the CLI's one error boundary.

Each error class carries its context (file, line or byte offset, column or key) and writes it in
front of its one-line message; the CLI prints an AttlogError as `attlog: error: …` (exit 1) and
anything else, a bug, as an internal error (exit 1), never as bad input; --tune goes on untuned
only when there is nothing to tune (NothingToTune), and lets a bug through.
"""
from __future__ import annotations

import pickle

import pytest
from typer.testing import CliRunner

import attlog.pipeline.compose as compose
from attlog.batch import run_batch, run_file
from attlog.cli import app
from attlog.errors import (
    AttlogError,
    CalibrationError,
    ConfigError,
    InputError,
    LogFormatError,
    NothingToTune,
    internal_error_message,
)
from attlog.pipeline import run as run_pipeline

runner = CliRunner()


def _one_error_line(result, code: int = 1) -> str:
    assert result.exit_code == code, (result.exit_code, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("attlog: error: ")
    assert result.stdout == ""
    return lines[0]


# ----------------------------------------------------------------------------- the classes


def test_every_class_is_an_attlog_error_and_not_a_value_error():
    for cls in (InputError, ConfigError, CalibrationError, NothingToTune):
        assert issubclass(cls, AttlogError)
        assert not issubclass(cls, ValueError)  # a ValueError is a bug, never bad input
    assert LogFormatError is InputError  # the older name catches every InputError


def test_input_error_carries_and_prints_its_context():
    e = InputError("not a number: 'x1'", file="flight.csv", line=12, column="gx")
    assert (e.file, e.line, e.offset, e.column, e.key) == ("flight.csv", 12, None, "gx", None)
    assert e.message == "not a number: 'x1'"
    assert str(e) == "flight.csv: line 12: column gx: not a number: 'x1'"
    e = InputError("frame CRC mismatch", file="dump.bin", offset=4096)
    assert str(e) == "dump.bin: byte 4096: frame CRC mismatch"
    assert str(InputError("unknown topic", file="a.mcap", key="/imu")) == "a.mcap: key /imu: unknown topic"
    # a message with its context already written in (the older style) prints as it is
    assert str(LogFormatError("a.csv: no column t")) == "a.csv: no column t"
    # one line, whatever the message holds
    assert str(InputError("first\nsecond", file="a.csv")) == "a.csv: first; second"


def test_config_error_carries_and_prints_file_and_key():
    e = ConfigError("expected a number, got 'fast'", file="cfg.toml", key="[filter] tilt_noise_deg_rthz")
    assert (e.file, e.key) == ("cfg.toml", "[filter] tilt_noise_deg_rthz")
    assert str(e) == "cfg.toml: [filter] tilt_noise_deg_rthz: expected a number, got 'fast'"
    assert str(ConfigError("must be > 0", key="--rate")) == "--rate: must be > 0"
    assert str(CalibrationError("no still period")) == "no still period"
    assert str(NothingToTune("no magnetometer")) == "no magnetometer"


def test_context_survives_pickling():  # batch workers send errors across processes
    e = pickle.loads(pickle.dumps(InputError("bad", file="a.csv", line=3, column="ax")))
    assert type(e) is InputError and (e.file, e.line, e.column) == ("a.csv", 3, "ax")
    assert str(e) == "a.csv: line 3: column ax: bad"
    c = pickle.loads(pickle.dumps(ConfigError("bad", file="c.toml", key="k")))
    assert str(c) == "c.toml: k: bad"


def test_internal_error_message_names_the_exception_and_where_to_report():
    text = internal_error_message(KeyError("q_w"))
    assert text.startswith("internal error (KeyError: 'q_w')") and "please report it" in text
    assert internal_error_message(ValueError()).startswith("internal error (ValueError: ValueError)")


# ----------------------------------------------------------------------------- the CLI boundary


@pytest.fixture
def log_csv(short_static_csv):
    return short_static_csv


@pytest.mark.parametrize("bug", [ValueError("shapes (3,) and (4,) not aligned"), KeyError("q_w"),
                                 TypeError("unsupported operand")])
def test_a_bug_in_a_stage_is_an_internal_error_not_bad_input(monkeypatch, tmp_path, log_csv, bug):
    def broken(*args, **kwargs):
        raise bug

    monkeypatch.setattr(compose, "open_source", broken)
    monkeypatch.delenv("ATTLOG_DEBUG", raising=False)
    result = runner.invoke(app, ["run", str(log_csv), "-o", str(tmp_path / "out.csv"), "--no-plots", "-q"])
    line = _one_error_line(result)
    assert line.startswith(f"attlog: error: internal error ({type(bug).__name__}: "), line
    assert "please report it" in line
    assert not (tmp_path / "out.csv").exists()


def test_a_bug_in_info_is_an_internal_error(monkeypatch, log_csv):
    import attlog.info

    def broken(*args, **kwargs):
        raise ValueError("could not broadcast")

    monkeypatch.setattr(attlog.info, "log_info", broken)
    line = _one_error_line(runner.invoke(app, ["info", str(log_csv)]))
    assert line == ("attlog: error: internal error (ValueError: could not broadcast); "
                    "please report it (ATTLOG_DEBUG=1 shows the traceback)")


def test_attlog_debug_lets_the_bug_through(monkeypatch, tmp_path, log_csv):
    def broken(*args, **kwargs):
        raise KeyError("q_w")

    monkeypatch.setattr(compose, "open_source", broken)
    monkeypatch.setenv("ATTLOG_DEBUG", "1")
    result = runner.invoke(app, ["run", str(log_csv), "-o", str(tmp_path / "out.csv"), "--no-plots", "-q"])
    assert isinstance(result.exception, KeyError)


@pytest.mark.parametrize("error, shown", [
    (InputError("not a number: 'x1'", file="flight.csv", line=12, column="gx"),
     "flight.csv: line 12: column gx: not a number: 'x1'"),
    (ConfigError("expected a number", file="cfg.toml", key="[filter] gate"), "cfg.toml: [filter] gate: expected a number"),
    (CalibrationError("no still period"), "no still period"),
])
def test_an_attlog_error_is_one_line_of_bad_input(monkeypatch, tmp_path, log_csv, error, shown):
    def refuse(*args, **kwargs):
        raise error

    monkeypatch.setattr(compose, "open_source", refuse)
    result = runner.invoke(app, ["run", str(log_csv), "-o", str(tmp_path / "out.csv"), "--no-plots", "-q"])
    assert _one_error_line(result) == f"attlog: error: {shown}"


def test_a_batch_job_fails_its_file_on_bad_input_and_lets_a_bug_through(monkeypatch, tmp_path, log_csv):
    outcome = run_file(str(tmp_path / "missing.csv"), str(tmp_path / "out.csv"), None, {})
    assert not outcome.ok and "missing.csv" in outcome.error and "internal error" not in outcome.error

    def broken(*args, **kwargs):
        raise KeyError("q_w")

    monkeypatch.setattr(compose, "open_source", broken)
    with pytest.raises(KeyError):  # run_batch's executors report it as the file's internal error
        run_file(str(log_csv), str(tmp_path / "out.csv"), None, {})
    outcomes = list(run_batch([str(log_csv)], tmp_path / "batch", jobs=1))
    assert [o.error for o in outcomes] == ["internal error: KeyError: 'q_w'"]


# ----------------------------------------------------------------------------- --tune


def test_tune_with_a_bug_propagates(monkeypatch, tmp_path, log_csv):
    def broken(*args, **kwargs):
        raise ValueError("operands could not be broadcast together")

    monkeypatch.setattr(compose, "tune_noise", broken)
    with pytest.raises(ValueError, match="broadcast"):
        run_pipeline(str(log_csv), str(tmp_path / "out.csv"), None, tune=True)
    assert not (tmp_path / "out.csv").exists()
    monkeypatch.delenv("ATTLOG_DEBUG", raising=False)
    result = runner.invoke(app, ["run", str(log_csv), "-o", str(tmp_path / "out.csv"), "--no-plots", "-q", "--tune"])
    assert _one_error_line(result).startswith("attlog: error: internal error (ValueError: operands")


def test_tune_with_nothing_to_tune_runs_untuned_and_says_why(monkeypatch, tmp_path, log_csv):
    def nothing(*args, **kwargs):
        raise NothingToTune("noise tuning needs accel+mag updates, and this log gives none")

    monkeypatch.setattr(compose, "tune_noise", nothing)
    summary = run_pipeline(str(log_csv), str(tmp_path / "out.csv"), None, tune=True)
    assert summary.tuning is None
    assert summary.warnings == ["--tune skipped: noise tuning needs accel+mag updates, and this log gives none"]
    assert (tmp_path / "out.csv").exists()
