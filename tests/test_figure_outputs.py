"""Figures that cannot be written (a file where the plots directory should be, a directory where a
figure should be, a read-only directory) stop `attlog run`, `compare` and `calibrate` with one
line naming the path; no command ever writes a figure over one of its input files."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
from matplotlib.figure import Figure
from typer.testing import CliRunner

from attlog.cli import app
from attlog.errors import AttlogError
from attlog.report.figures import save_figure


def invoke(*args: object):
    return CliRunner().invoke(app, [str(a) for a in args])


def one_error_line(r, code: int = 1) -> str:
    assert r.exit_code == code, (r.exit_code, r.output)
    assert "Traceback" not in r.output and r.stdout == ""
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("attlog: compiling")]
    assert len(lines) == 1 and lines[0].startswith("attlog: error: "), r.stderr
    return lines[0]


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> dict[str, Path]:
    """A still 60 s log, its truth and the attitude attlog estimates from it."""
    d = tmp_path_factory.mktemp("flight")
    r = invoke("simulate", "-o", d / "f.csv", "--truth", d / "truth.csv", "--scenario", "static", "--duration", "60")
    assert r.exit_code == 0, r.output
    r = invoke("run", d / "f.csv", "-o", d / "est.csv", "--no-plots")
    assert r.exit_code == 0, r.output
    return {"log": d / "f.csv", "truth": d / "truth.csv", "est": d / "est.csv"}


def test_save_figure_names_the_path_when_a_file_is_where_its_directory_should_be(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x")
    for target in ("afile/x.png", "afile/sub/x.png"):
        with pytest.raises(AttlogError) as err:
            save_figure(Figure(), tmp_path / target)
        assert str(err.value) == f"cannot write {tmp_path / target}: {tmp_path / 'afile'} is not a directory"
    (tmp_path / "x.png").mkdir()
    with pytest.raises(AttlogError, match=rf"^cannot write {tmp_path / 'x.png'}: Is a directory$"):
        save_figure(Figure(), tmp_path / "x.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "x.png"]  # no temporary left


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="needs POSIX permissions, not root")
def test_save_figure_names_the_path_in_a_read_only_directory(tmp_path: Path) -> None:
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        with pytest.raises(AttlogError, match=rf"^cannot write {d / 'x.png'}: Permission denied$"):
            save_figure(Figure(), d / "x.png")
    finally:
        d.chmod(0o755)


@pytest.mark.parametrize("command", ["run", "compare", "calibrate"])
def test_plots_directory_that_is_a_file_is_one_line_naming_it(flight, tmp_path: Path, command: str) -> None:
    (tmp_path / "afile").write_text("x")
    plots = tmp_path / "afile" / "sub"
    args = {"run": ["run", flight["log"], "-o", tmp_path / "o.csv"],
            "compare": ["compare", flight["est"], flight["truth"]],
            "calibrate": ["calibrate", flight["log"], "-o", tmp_path / "cal.toml"]}[command]
    line = one_error_line(invoke(*args, "--plots", f"{plots}/"))
    assert line == f"attlog: error: cannot write plots to {plots}: {tmp_path / 'afile'} is not a directory"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.parametrize("command, figure", [("run", "o_attitude.png"), ("compare", "est_errors.png"),
                                             ("calibrate", "allan.png")])
def test_figure_that_cannot_be_written_is_one_line_naming_it(flight, tmp_path: Path, command: str, figure: str) -> None:
    plots = tmp_path / "plots"
    (plots / figure).mkdir(parents=True)  # a directory where the figure goes
    args = {"run": ["run", flight["log"], "-o", tmp_path / "o.csv"],
            "compare": ["compare", flight["est"], flight["truth"]],
            "calibrate": ["calibrate", flight["log"], "-o", tmp_path / "cal.toml"]}[command]
    r = invoke(*args, "--plots", plots)
    assert r.exit_code == 1 and "Traceback" not in r.output, r.output
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("attlog: error: ")]
    assert errors == [f"attlog: error: cannot write {plots / figure}: Is a directory"], r.stderr
    assert not [p for p in plots.rglob("*") if p.is_file()]


def test_compare_never_writes_its_figure_over_an_input(flight, tmp_path: Path) -> None:
    ref = tmp_path / "est_errors.png"  # the name compare gives the figure of est.csv
    ref.write_bytes(flight["truth"].read_bytes())
    line = one_error_line(invoke("compare", flight["est"], ref, "--plots", tmp_path))
    assert line == f"attlog: error: refusing to overwrite the input {ref} (choose another output path)"
    assert ref.read_bytes() == flight["truth"].read_bytes()


@pytest.mark.parametrize("name", ["allan.png", "mag_calibration.png", "accel_residuals.png"])
def test_calibrate_never_writes_a_figure_over_an_input(flight, tmp_path: Path, name: str) -> None:
    log = tmp_path / name
    log.write_bytes(flight["log"].read_bytes())
    line = one_error_line(invoke("calibrate", log, "-o", tmp_path / "cal.toml", "--plots", tmp_path))
    assert line == f"attlog: error: refusing to overwrite the input {log} (choose another output path)"
    assert log.read_bytes() == flight["log"].read_bytes()
    assert not (tmp_path / "cal.toml").exists()


def test_dpi_and_figsize_set_the_png_size(tmp_path: Path) -> None:
    """--figsize 14,9 --dpi 60: each PNG is 14·60 × 9·60 pixels (read from its IHDR chunk);
    a size or resolution out of range is one usage line, exit 2, and nothing written."""
    import struct

    dump = Path(__file__).resolve().parents[1] / "sample_logs" / "flight.bin"
    runner = CliRunner()
    r = runner.invoke(app, ["run", str(dump), "-o", str(tmp_path / "f.csv"), "--plots", str(tmp_path / "p"),
                            "--dpi", "60", "--figsize", "14,9", "-q"])
    assert r.exit_code == 0, r.output
    for name in ("f_attitude.png", "f_gyro_calibration.png"):
        head = (tmp_path / "p" / name).read_bytes()[:24]
        assert struct.unpack(">II", head[16:24]) == (14 * 60, 9 * 60)
    for bad in (["--dpi", "5"], ["--figsize", "2,9"], ["--figsize", "wide"]):
        r = runner.invoke(app, ["run", str(dump), "-o", str(tmp_path / "g.csv"), *bad])
        assert r.exit_code == 2 and r.stderr.count("\n") == 1 and bad[0] in r.stderr, (bad, r.stderr)
        assert not (tmp_path / "g.csv").exists()
