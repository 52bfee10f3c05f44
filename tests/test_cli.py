"""The `attlog` command line, in process (typer.testing.CliRunner): outputs, bad inputs,
atomic writes, interrupts, help and version.

The rules checked: bad input gives exactly one `attlog: error: …` line on stderr, nothing on
stdout, a non-zero exit (1 no useful output, 2 usage, 130 interrupted), no traceback, and no
file created; damaged-but-usable input gives one warning line with counts and exit 0; outputs
are written atomically and the input is never modified.

typer 0.29's CliRunner always captures stderr apart: `result.stdout`, `result.stderr`, and
`result.output` (both, interleaved). An exception that escapes the CLI shows up as
`result.exception` (not as traceback text), so `_assert_error` checks that too.
"""
from __future__ import annotations

import gzip
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from attlog import __version__
from attlog.cli import app
from attlog.io.tables.reader import read_attitude_table
from attlog.schema import COLUMN_NAMES

runner = CliRunner()

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
NO_NAN_COLUMNS = ["q_w", "q_x", "q_y", "q_z", "roll_deg", "pitch_deg", "yaw_deg",
                  "bias_x_dps", "bias_y_dps", "bias_z_dps"]


def invoke(*args: str, **kw):
    return runner.invoke(app, [str(a) for a in args], **kw)


def _files(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*")}


def _assert_ok(result) -> None:
    assert result.exit_code == 0, (result.exit_code, result.output, result.exception)
    assert result.exception is None
    assert "Traceback" not in result.output


def _assert_error(result, code: int = 1) -> str:
    """Exactly one stderr line, `attlog: error: …`; nothing on stdout; no escaped exception."""
    assert result.exit_code == code, (result.exit_code, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("attlog: error: "), result.stderr
    assert result.stdout == ""
    return lines[0]


def _warnings(result) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.startswith("attlog: warning:")]


def _read_table(path: Path) -> dict[str, np.ndarray]:
    cols, _ = read_attitude_table(path)
    return cols


# ------------------------------------------------------------------------------------------
# Fixtures: one simulated 60 s flight and one full run per module
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("sim")
    log, truth = d / "x.csv", d / "t.csv"
    r = invoke("simulate", "-o", log, "--truth", truth, "--duration", "60")
    _assert_ok(r)
    assert log.is_file() and truth.is_file()
    from attlog.io.readers import read_log

    return {"dir": d, "log": log, "truth": truth, "n_imu": len(read_log(str(log)).imu)}


@pytest.fixture()
def log_copy(sim, tmp_path) -> Path:
    """A private copy of the simulated log in an otherwise empty directory."""
    p = tmp_path / "in" / "x.csv"
    p.parent.mkdir()
    shutil.copyfile(sim["log"], p)
    return p


@pytest.fixture(scope="module")
def full_run(sim, tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("run")
    log = sim["log"]
    before = (log.read_bytes(), log.stat().st_mtime_ns)
    out = d / "out" / "f.csv"
    r = invoke("run", log, "-o", out, "--plots", d / "out", "--truth", sim["truth"])
    return {"result": r, "dir": d, "out": out, "log": log, "before": before}


# ------------------------------------------------------------------------------------------
# 1. Outputs
# ------------------------------------------------------------------------------------------


def test_run_writes_documented_columns_without_nan(full_run, sim):
    r = full_run["result"]
    _assert_ok(r)
    cols = _read_table(full_run["out"])
    assert list(cols) == list(COLUMN_NAMES)
    assert len(cols["t"]) == sim["n_imu"]
    for c in NO_NAN_COLUMNS:
        assert np.all(np.isfinite(cols[c])), c
    # the human summary is on stdout (results), nothing but warnings on stderr
    assert "IMU samples" in r.stdout
    assert "attlog: error" not in r.stderr


def test_run_writes_two_valid_pngs(full_run):
    _assert_ok(full_run["result"])
    pngs = sorted((full_run["dir"] / "out").glob("*.png"))
    assert [p.name for p in pngs] == ["f_attitude.png", "f_gyro_calibration.png"]
    for p in pngs:
        data = p.read_bytes()
        assert data.startswith(PNG_MAGIC)
        assert data[-12:-4] == b"\x00\x00\x00\x00IEND"  # complete file
    assert not [p for p in (full_run["dir"] / "out").iterdir() if p.name.startswith(".")]  # no temp files


def test_run_leaves_input_untouched(full_run):
    _assert_ok(full_run["result"])
    log = full_run["log"]
    assert (log.read_bytes(), log.stat().st_mtime_ns) == full_run["before"]


def test_plot_format_svg(sim, tmp_path):
    r = invoke("run", sim["log"], "-o", tmp_path / "f.csv", "--plots", tmp_path / "plots", "--plot-format", "svg")
    _assert_ok(r)
    svgs = sorted((tmp_path / "plots").iterdir())
    assert [p.name for p in svgs] == ["f_attitude.svg", "f_gyro_calibration.svg"]
    for p in svgs:
        text = p.read_text(encoding="utf-8")
        assert "<svg" in text and text.rstrip().endswith("</svg>")


def test_no_plots_writes_no_figures(sim, tmp_path):
    r = invoke("run", sim["log"], "-o", tmp_path / "f.csv", "--no-plots")
    _assert_ok(r)
    assert _files(tmp_path) == {"f.csv"}


def test_parquet_output_and_json_summary(sim, tmp_path):
    import pyarrow.parquet as pq

    out = tmp_path / "out.parquet"
    r = invoke("run", sim["log"], "-o", out, "--no-plots", "--json")
    _assert_ok(r)
    table = pq.read_table(out)
    assert table.column_names == list(COLUMN_NAMES)
    assert table.num_rows == sim["n_imu"]
    summary = json.loads(r.stdout)  # stdout is only the JSON
    assert summary["samples"] == sim["n_imu"]
    for key in ("mag_used_pct", "gated_pct"):
        assert 0.0 <= summary[key] <= 100.0
    assert len(summary["bias_dps"]) == 3 and len(summary["scale"]) == 3
    assert all(np.isfinite(summary["bias_dps"])) and all(np.isfinite(summary["scale"]))
    assert summary["outputs"] == [str(out)]


def test_stdout_output_is_the_table_and_summary_goes_to_stderr(sim, tmp_path):
    r = invoke("run", sim["log"], "-o", "-")
    _assert_ok(r)
    assert "IMU samples" in r.stderr and "IMU samples" not in r.stdout
    dumped = tmp_path / "stdout.csv"
    dumped.write_bytes(r.stdout_bytes)
    cols = _read_table(dumped)
    assert list(cols) == list(COLUMN_NAMES)
    assert len(cols["t"]) == sim["n_imu"]
    assert _files(tmp_path) == {"stdout.csv"}  # no figures (nowhere to put them) and no files


def test_stdin_input(sim, tmp_path):
    r = invoke("run", "-", "-o", tmp_path / "f.csv", input=sim["log"].read_bytes())
    _assert_ok(r)
    assert len(_read_table(tmp_path / "f.csv")["t"]) == sim["n_imu"]


def test_default_output_beside_input(log_copy):
    before = (log_copy.read_bytes(), log_copy.stat().st_mtime_ns)
    r = invoke("run", log_copy, "--no-plots")
    _assert_ok(r)
    assert _files(log_copy.parent) == {"x.csv", "x.attlog.csv"}
    assert list(_read_table(log_copy.parent / "x.attlog.csv")) == list(COLUMN_NAMES)
    assert (log_copy.read_bytes(), log_copy.stat().st_mtime_ns) == before


def test_json_with_stdout_table_is_a_usage_error(sim):
    _assert_error(invoke("run", sim["log"], "-o", "-", "--json"), code=2)


# ------------------------------------------------------------------------------------------
# 2. Bad inputs: one line, exit 1, nothing written
# ------------------------------------------------------------------------------------------


def _bad_input_run(tmp_path: Path, make) -> str:
    """Create the bad input in an empty directory, run, check the error and that no file appeared."""
    d = tmp_path / "w"
    d.mkdir()
    path = make(d)
    before = _files(d)
    r = invoke("run", path, "-o", d / "out.csv", "--plots", d / "plots")
    line = _assert_error(r)
    assert _files(d) == before
    return line


def _write(name: str, data: bytes | str):
    def make(d: Path) -> Path:
        p = d / name
        p.write_bytes(data.encode() if isinstance(data, str) else data)
        return p

    return make


def test_missing_file(tmp_path):
    line = _bad_input_run(tmp_path, lambda d: d / "nope.csv")
    assert "no such file" in line


def test_empty_file(tmp_path):
    assert "empty" in _bad_input_run(tmp_path, _write("empty.csv", b""))


def test_directory_as_input(tmp_path):
    def make(d: Path) -> Path:
        (d / "adir").mkdir()
        return d / "adir"

    assert "directory" in _bad_input_run(tmp_path, make)


def test_binary_garbage(tmp_path):
    data = np.random.default_rng(1).integers(0, 256, 20000, dtype=np.uint8).tobytes()
    assert "not a recognised log" in _bad_input_run(tmp_path, _write("garbage.bin", data))


def test_header_without_gyro_columns(tmp_path):
    line = _bad_input_run(tmp_path, _write("nogyro.csv", "t,ax,ay,az\n0,0,0,-9.8\n0.01,0,0,-9.8\n"))
    assert "gx" in line


def test_header_only(tmp_path):
    line = _bad_input_run(tmp_path, _write("hdr.csv", "t,gx,gy,gz,ax,ay,az\n"))
    assert "no data rows" in line


def test_single_data_row(tmp_path):
    line = _bad_input_run(tmp_path, _write("one.csv", "t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,-9.8\n"))
    assert "1 IMU sample" in line


def test_all_imu_samples_non_finite(tmp_path):
    rows = "".join(f"{k * 0.01:.2f},nan,0,0,0,0,-9.8\n" for k in range(50))
    line = _bad_input_run(tmp_path, _write("nan.csv", "t,gx,gy,gz,ax,ay,az\n" + rows))
    assert "NaN/inf" in line


def test_truncated_gzip_half_recovers_rows_with_warning(sim, tmp_path):
    gz = gzip.compress(sim["log"].read_bytes(), mtime=0)
    cut = tmp_path / "cut.csv.gz"
    cut.write_bytes(gz[: len(gz) // 2])
    out = tmp_path / "out.csv"
    r = invoke("run", cut, "-o", out, "--no-plots")
    _assert_ok(r)
    (w,) = _warnings(r)
    assert "truncated" in w and any(ch.isdigit() for ch in w)
    n = len(_read_table(out)["t"])
    assert 0 < n < sim["n_imu"]
    assert f"used {n} IMU samples" in w


def test_truncated_gzip_nothing_useful(sim, tmp_path):
    gz = gzip.compress(sim["log"].read_bytes(), mtime=0)
    line = _bad_input_run(tmp_path, _write("cut.csv.gz", gz[:60]))
    assert "truncated" in line


@pytest.mark.parametrize(
    "name, text, expect",
    [
        ("unknown.toml", "[filter]\naccel_gate = 1.0\n", "accel_gate_mps2"),  # did-you-mean
        ("type.toml", '[filter]\naccel_gate_mps2 = "big"\n', "expected a number"),
        ("bool.toml", '[filter]\nonline_calibration = "false"\n', "true or false"),
        ("boolnum.toml", "[filter]\ntilt_noise_deg_rthz = true\n", "expected a number"),
        ("range.toml", "[filter]\naccel_gate_mps2 = -1.0\n", "accel_gate_mps2"),
        ("nan.toml", "[filter]\nmax_dt_factor = nan\n", "finite"),
        ("incl.toml", "[filter]\ninclination_deg = 120.0\n", "inclination_deg"),
        ("invalid.toml", "[filter\naccel_gate_mps2 = 1\n", "not valid TOML"),
        ("nottable.toml", "filter = 3\n", "must be a table"),
        ("table.toml", "[ekf]\naccel_gate_mps2 = 1.0\n", "[filter]"),
    ],
)
def test_bad_config(sim, tmp_path, name, text, expect):
    cfg = tmp_path / name
    cfg.write_text(text, encoding="utf-8")
    line = _assert_error(invoke("run", sim["log"], "-o", tmp_path / "o.csv", "--config", cfg))
    assert expect in line and name in line
    assert _files(tmp_path) == {name}


def test_missing_config(sim, tmp_path):
    line = _assert_error(invoke("run", sim["log"], "-o", tmp_path / "o.csv", "--config", tmp_path / "nope.toml"))
    assert "no such config file" in line
    assert _files(tmp_path) == set()


def test_config_is_a_directory(sim, tmp_path):
    line = _assert_error(invoke("run", sim["log"], "-o", tmp_path / "o.csv", "--config", tmp_path))
    assert "directory" in line


def test_good_config_is_used(sim, tmp_path):
    cfg = tmp_path / "ok.toml"
    cfg.write_text("[filter]\naccel_gate_mps2 = 1\ninit = \"relative\"\n", encoding="utf-8")
    r = invoke("run", sim["log"], "-o", tmp_path / "o.csv", "--no-plots", "--config", cfg, "--json")
    _assert_ok(r)
    assert json.loads(r.stdout)["init"] == "relative"


@pytest.mark.parametrize(
    "args",
    [
        ["--init", "sideways"],
        ["--plot-format", "gif"],
        ["--declination", "nan"],
        ["--inclination", "200"],
        ["--bogus-option"],
    ],
)
def test_usage_errors_exit_2(sim, tmp_path, args):
    line = _assert_error(invoke("run", sim["log"], "-o", tmp_path / "o.csv", *args), code=2)
    assert "--help" in line
    assert _files(tmp_path) == set()


def test_output_with_unknown_extension_is_refused(sim, tmp_path):
    _assert_error(invoke("run", sim["log"], "-o", tmp_path / "o.txt"), code=2)
    assert _files(tmp_path) == set()


@pytest.mark.parametrize("spelling", ["same", "dot", "symlink"])
def test_output_equal_to_input_is_refused(log_copy, spelling):
    before = (log_copy.read_bytes(), log_copy.stat().st_mtime_ns)
    d = log_copy.parent
    if spelling == "same":
        log, out = log_copy, log_copy
    elif spelling == "dot":
        log, out = log_copy, Path(str(d / "." / "x.csv"))
    else:
        (d / "link.csv").symlink_to(log_copy)
        log, out = d / "link.csv", log_copy
    line = _assert_error(invoke("run", log, "-o", out, "--no-plots"))
    assert "refusing to overwrite the input" in line
    assert (log_copy.read_bytes(), log_copy.stat().st_mtime_ns) == before
    assert not [p for p in d.iterdir() if p.name.startswith(".")]


def test_output_equal_to_truth_is_refused(sim, tmp_path):
    truth = tmp_path / "t.csv"
    shutil.copyfile(sim["truth"], truth)
    before = truth.read_bytes()
    _assert_error(invoke("run", sim["log"], "-o", truth, "--truth", truth, "--no-plots"))
    assert truth.read_bytes() == before


def test_output_under_a_regular_file(sim, tmp_path):
    (tmp_path / "afile").write_text("x")
    line = _assert_error(invoke("run", sim["log"], "-o", tmp_path / "afile" / "o.csv", "--no-plots"))
    assert "not a directory" in line
    assert _files(tmp_path) == {"afile"}


def test_plots_under_a_regular_file(sim, tmp_path):
    (tmp_path / "afile").write_text("x")
    line = _assert_error(invoke("run", sim["log"], "-o", tmp_path / "o.csv", "--plots", tmp_path / "afile"))
    assert "not a directory" in line
    assert _files(tmp_path) == {"afile"}  # checked before any work: not even the table


def test_output_is_a_directory(sim, tmp_path):
    (tmp_path / "d.csv").mkdir()
    line = _assert_error(invoke("run", sim["log"], "-o", tmp_path / "d.csv", "--no-plots"))
    assert "directory" in line


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root can write anywhere")
def test_output_directory_not_writable(sim, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        line = _assert_error(invoke("run", sim["log"], "-o", ro / "o.csv", "--no-plots"))
        assert "permission" in line
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


# ------------------------------------------------------------------------------------------
# 3. Damaged rows in the middle: kept going, one warning with counts
# ------------------------------------------------------------------------------------------


def test_garbage_and_nan_rows_give_one_warning(sim, tmp_path):
    lines = sim["log"].read_text(encoding="utf-8").splitlines(keepends=True)
    h = next(i for i, line in enumerate(lines) if line.startswith("t,"))
    body = lines[h + 1:]
    imu_rows = [i for i, line in enumerate(body) if line.split(",")[1]]
    k1, k2 = imu_rows[2000], imu_rows[3000]
    cells = body[k2].rstrip("\n").split(",")
    cells[1] = "nan"
    body[k2] = ",".join(cells) + "\n"
    body.insert(k1, "this is not a row\n")
    body.insert(k1, "1.5,abc,0,0,0,0,-9.8,,,\n")
    dirty = tmp_path / "dirty.csv"
    dirty.write_text("".join(lines[: h + 1] + body), encoding="utf-8")
    out = tmp_path / "o.csv"
    r = invoke("run", dirty, "-o", out, "--no-plots")
    _assert_ok(r)
    (w,) = _warnings(r)
    assert len([line for line in r.stderr.splitlines() if line.strip()]) == 1
    assert "wrong field count: 1" in w and "non-numeric: 1" in w
    assert "1 samples with NaN/inf" in w
    cols = _read_table(out)
    assert len(cols["t"]) == sim["n_imu"]
    for c in NO_NAN_COLUMNS:
        assert np.all(np.isfinite(cols[c])), c
    assert int(cols["skipped"].sum()) == 1


# ------------------------------------------------------------------------------------------
# 4. Atomic output
# ------------------------------------------------------------------------------------------


def _failing_after_partial_write(exc: BaseException):
    def fake(self, columns):
        self.fh.write(b"# partial\nt,q_w\n0,1\n")
        raise exc

    return fake


@pytest.mark.parametrize(
    "exc, code",
    [(OSError(28, "No space left on device"), 1), (RuntimeError("boom"), 1), (KeyboardInterrupt(), 130)],
)
def test_csv_writer_failure_leaves_no_file(sim, tmp_path, monkeypatch, exc, code):
    import attlog.io.tables.writers as csv_log

    monkeypatch.setattr(csv_log._CsvWriter, "write", _failing_after_partial_write(exc))
    out = tmp_path / "f.csv"
    r = invoke("run", sim["log"], "-o", out, "--no-plots")
    assert r.exit_code == code
    assert "Traceback" not in r.output and (r.exception is None or isinstance(r.exception, SystemExit))
    assert _files(tmp_path) == set()  # neither the final name nor a temporary file
    if code == 1:
        _assert_error(r)
    else:
        assert r.stderr.strip() == "attlog: interrupted"


def test_failed_run_keeps_previous_output(sim, tmp_path, monkeypatch):
    import attlog.io.tables.writers as csv_log

    out = tmp_path / "f.csv"
    out.write_text("previous run\n")
    monkeypatch.setattr(csv_log._CsvWriter, "write", _failing_after_partial_write(OSError(28, "No space left")))
    _assert_error(invoke("run", sim["log"], "-o", out, "--no-plots"))
    assert out.read_text() == "previous run\n"
    assert _files(tmp_path) == {"f.csv"}


def test_parquet_writer_failure_leaves_no_file(sim, tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    def fake(self, table, row_group_size=None):
        raise OSError(28, "No space left on device")

    out = tmp_path / "f.parquet"
    out.write_bytes(b"old")
    monkeypatch.setattr(pq.ParquetWriter, "write_table", fake)
    line = _assert_error(invoke("run", sim["log"], "-o", out, "--no-plots"))
    assert "No space left" in line
    assert out.read_bytes() == b"old"
    assert _files(tmp_path) == {"f.parquet"}


def test_unexpected_error_is_one_line(sim, tmp_path, monkeypatch):
    import attlog.pipeline.compose as pipeline

    def boom(*a, **k):
        raise TypeError("unexpected")

    monkeypatch.setattr(pipeline, "estimate_stream", boom)
    line = _assert_error(invoke("run", sim["log"], "-o", tmp_path / "f.csv"))
    assert "internal error" in line and "TypeError" in line
    assert _files(tmp_path) == set()


# ------------------------------------------------------------------------------------------
# 5. Help and version
# ------------------------------------------------------------------------------------------


def test_help_and_version():
    r = invoke("--help")
    _assert_ok(r)
    assert "run" in r.stdout and "simulate" in r.stdout
    r = invoke("run", "--help")
    _assert_ok(r)
    assert "--plot-format" in r.stdout
    r = invoke("--version")
    _assert_ok(r)
    assert r.stdout.strip() == f"attlog {__version__}"


def test_unknown_command_and_missing_argument():
    _assert_error(invoke("frobnicate"), code=2)
    _assert_error(invoke("run"), code=2)


def test_python_dash_m():
    r = subprocess.run([sys.executable, "-m", "attlog", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "simulate" in r.stdout


# ------------------------------------------------------------------------------------------
# 6. Interrupt
# ------------------------------------------------------------------------------------------


def test_keyboard_interrupt_exits_130_without_output(sim, tmp_path, monkeypatch):
    import attlog.pipeline.compose as pipeline

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "estimate_stream", interrupted)
    r = invoke("run", sim["log"], "-o", tmp_path / "out" / "f.csv", "--plots", tmp_path / "out")
    assert r.exit_code == 130
    assert r.stderr.strip() == "attlog: interrupted"
    assert "Traceback" not in r.output
    assert not (tmp_path / "out" / "f.csv").exists()
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]


# ------------------------------------------------------------------------------------------
# simulate
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, code",
    [
        (["-o", "s.parquet"], 2),
        (["-o", "-"], 2),
        (["-o", "s.csv", "--truth", "s.csv"], 2),
        (["-o", "s.csv", "--seed", "-1"], 2),
        (["-o", "s.csv", "--duration", "1e9"], 2),
        (["-o", "s.csv", "--duration", "-5"], 2),
        (["-o", "s.csv", "--scenario", "moon"], 2),
        (["-o", "afile/s.csv", "--scenario", "static", "--duration", "5"], 1),
    ],
)
def test_simulate_bad_arguments(tmp_path, monkeypatch, args, code):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    _assert_error(invoke("simulate", *args), code=code)
    assert _files(tmp_path) == {"afile"}


def test_quiet_prints_errors_only(tmp_path):
    """-q: the sample dump is damaged on purpose, so a plain run warns with the counts of what
    was skipped; with -q nothing at all is printed (the table is still written), and --strict -q
    still fails with the one error line. (What the result rests on when it was read from the
    data — units, a reference's frame — is still said under -q: tests/test_units.py.)"""
    dump = Path(__file__).resolve().parents[1] / "sample_logs" / "flight.bin"
    runner = CliRunner()
    loud = runner.invoke(app, ["run", str(dump), "-o", str(tmp_path / "a.csv"), "--no-plots"])
    assert loud.exit_code == 0 and "warning" in loud.stderr and "crc failures: 5" in loud.stderr
    quiet = runner.invoke(app, ["run", str(dump), "-o", str(tmp_path / "b.csv"), "--no-plots", "-q"])
    assert quiet.exit_code == 0 and quiet.stderr == "" and quiet.stdout == ""
    assert (tmp_path / "b.csv").read_bytes().split(b"\n", 2)[2] == (tmp_path / "a.csv").read_bytes().split(b"\n", 2)[2]
    strict = runner.invoke(app, ["run", str(dump), "-o", str(tmp_path / "c.csv"), "--no-plots", "-q", "--strict"])
    assert strict.exit_code != 0 and strict.stderr.count("\n") == 1 and "error" in strict.stderr
