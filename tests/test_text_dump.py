"""Text serial dumps and the layout TOML: round trips, damaged lines counted exactly, units by
hand, layout validation, content sniffing, a long capture."""
from __future__ import annotations

import io
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from attlog.calibration.models import DeviceModel, LinearSensorModel
from attlog.conventions import STANDARD_GRAVITY
from attlog.errors import ConfigError, LogFormatError
from attlog.io.tables.mapping import BROAD_HEADER
from attlog.io.tables.writers import write_log_csv
from attlog.io.layout import DEFAULT_TEXT_LAYOUT_PATH, default_text_layout, layout_from_dict, load_layout
from attlog.io.text_dump import REASONS, classify_line, looks_like_text_dump, read_text_dump, write_text_dump
from attlog.types import ImuLog, ImuSamples, LogMeta, MagSamples, RawImuLog

DOCS = Path(__file__).resolve().parents[1] / "docs"
EXAMPLES = DOCS / "layout-examples"


def _log(n: int = 400, seed: int = 3) -> ImuLog:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    mt = np.concatenate([t[::5], t[2::10] + 0.004])  # most at IMU times, some between them
    mt.sort()
    return ImuLog(
        ImuSamples(t, rng.normal(0, 0.5, (n, 3)), rng.normal(0, 3, (n, 3)) + [0, 0, -9.81]),
        MagSamples(mt, rng.normal(0, 30, (mt.size, 3))),
    )


def _raw(n: int = 300, t0_us: int = 2**32 - 1_000_000) -> RawImuLog:
    rng = np.random.default_rng(5)
    t_us = t0_us + np.arange(n) * 10_000  # 100 Hz, crosses the u32 wrap after 100 samples
    mt_us = t_us[::4] + 3_000
    t = (t_us - t_us[0]) * 1e-6
    mt = (mt_us - t_us[0]) * 1e-6
    return RawImuLog(
        t, rng.integers(400, 600, (n, 3)), rng.integers(300, 700, (n, 3)), mt, rng.integers(1800, 2300, (mt.size, 3)),
        meta=LogMeta(extra={"t_first_s": t0_us * 1e-6}),
    )


def _same(a: ImuLog, b: ImuLog) -> None:
    np.testing.assert_array_equal(a.imu.t, b.imu.t)
    np.testing.assert_array_equal(a.imu.omega_b, b.imu.omega_b)
    np.testing.assert_array_equal(a.imu.f_b, b.imu.f_b)
    np.testing.assert_array_equal(a.mag.t, b.mag.t)
    np.testing.assert_array_equal(a.mag.m_b, b.mag.m_b)


# ------------------------------------------------------------------------------------------
# Round trips
# ------------------------------------------------------------------------------------------


def test_default_layout_round_trip_is_exact(tmp_path: Path) -> None:
    log = _log()
    stats = write_text_dump(tmp_path / "d.txt", log, banner=False)
    assert stats == {"data lines": len(np.union1d(log.imu.t, log.mag.t))}
    back = read_text_dump(str(tmp_path / "d.txt"))
    assert isinstance(back, ImuLog)
    _same(back, log)
    assert back.report.skipped == {}
    assert back.report.counts["imu samples"] == 400 and back.report.counts["mag samples"] == len(log.mag)
    assert back.meta.format == "text-dump"
    text = (tmp_path / "d.txt").read_bytes()
    assert text.startswith(b"0,") and b"\r\n" in text
    first_imu_only = text.split(b"\r\n")[1]  # t = 0.01: no mag sample there → 7 fields
    assert first_imu_only.count(b",") == 6


def test_banner_noise_and_partial_lines_are_counted_exactly(tmp_path: Path) -> None:
    log = _log()
    stats = write_text_dump(tmp_path / "d.txt", log, banner=True, noise_lines=60, seed=11)
    assert stats["banner/noise lines"] >= 3 and stats["partial lines"] > 0
    assert stats["banner/noise lines"] + stats["partial lines"] == 63
    back = read_text_dump(tmp_path / "d.txt")
    _same(back, log)
    expected = {k: v for k, v in stats.items() if k in REASONS}
    assert back.report.skipped == expected
    assert back.report.rows == stats["data lines"] + 63


def test_hand_written_capture_counts_every_reason() -> None:
    capture = (
        b"\xef\xbb\xbfIMU board v2 ready\r\n"  # banner                        -> noise
        b"\r\n"  # blank: ignored, not counted
        b"0.00,0.1,0.2,0.3,0.0,0.0,-9.8\r\n"  # ok
        b"0.01,0.1,0.2,0.3,0.0,0.0,-9.8,20,0,40\r\n"  # ok, with mag
        b"0.02,0.1,0.2\r\n"  # cut short                      -> partial
        b"0.03,0.1,0.2,0.3,0.0,0.0,-9.8,,,\r\n"  # empty mag fields: IMU only, ok
        b"0.04,0.1,x.2,0.3,0.0,0.0,-9.8\r\n"  # garbled number                 -> non-numeric
        b"0.04,0.1,0.2,0.3,0.0,0.0,-9.8,20,0\r\n"  # 9 fields                      -> partial
        b"\x93\xff\x01garbage\r\n"  # line noise                     -> noise
        b"0.05,0.1,0.2,0.3,0.0,0.0,-9.8,20,,40\r\n"  # mag group partly empty       -> non-numeric
        b"0.06,0.1,0.2,0.3,0.0,0.0,-9.8\r\n"  # ok
        b"0.06,0.1,0.2,0.3,0.0,0.0,-9.8\r\n"  # same time again                -> duplicate time
        b"0.055,0.1,0.2,0.3,0.0,0.0,-9.8\r\n"  # back in time                   -> time not increasing
        b"0.07,,,,,,,21,1,41\r\n"  # mag-only line: ok
        b"nan,0.1,0.2,0.3,0.0,0.0,-9.8\r\n"  # time not finite                -> non-numeric
        b"0.08,0.1,0.2,0.3,0.0,0.0,-9.8\r\n"  # ok
        b"0.09,0.1,0.2,0.3,0.0"  # capture stopped mid-line       -> partial
    )
    log = read_text_dump(capture)
    assert log.report.skipped == {
        "banner/noise lines": 2,
        "partial lines": 3,
        "non-numeric": 3,
        "duplicate time": 1,
        "time not increasing": 1,
    }
    assert log.report.rows == 16
    np.testing.assert_allclose(log.imu.t, [0.0, 0.01, 0.03, 0.06, 0.08])
    np.testing.assert_allclose(log.mag.t, [0.01, 0.07])
    np.testing.assert_allclose(log.mag.m_b, [[20, 0, 40], [21, 1, 41]])
    # the one-line classifier (sniffing, the writer's accounting) agrees line by line
    lines = capture[3:].replace(b"\r", b"").split(b"\n")
    tally: dict[str, int] = {}
    for ln in lines:
        r = classify_line(ln.decode("latin-1"), default_text_layout().text)
        if r is not None and r not in ("imu", "mag", "imu+mag"):
            tally[r] = tally.get(r, 0) + 1
    assert tally == {"banner/noise lines": 2, "partial lines": 3, "non-numeric": 3}


def test_non_finite_values_are_kept_and_counted() -> None:
    log = read_text_dump(b"0,1,2,3,4,5,6\n0.01,nan,2,3,4,5,6\n0.02,1,2,3,4,5,inf\n")
    assert len(log.imu) == 3 and log.report.counts["non-finite values"] == 2
    assert log.report.skipped == {}


def test_gzip_and_truncated_gzip(tmp_path: Path) -> None:
    log = _log()
    write_text_dump(tmp_path / "d.txt.gz", log, noise_lines=5)
    raw = (tmp_path / "d.txt.gz").read_bytes()
    assert raw[:2] == b"\x1f\x8b"
    back = read_text_dump(tmp_path / "d.txt.gz")
    _same(back, log)
    assert back.meta.format == "text-dump.gz"
    (tmp_path / "cut.gz").write_bytes(raw[: len(raw) // 2])
    cut = read_text_dump(tmp_path / "cut.gz")
    assert cut.report.skipped["truncated file"] == 1
    assert 10 < len(cut.imu) < len(log.imu)
    np.testing.assert_array_equal(cut.imu.omega_b, log.imu.omega_b[: len(cut.imu)])


def test_stdin(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    log = _log()
    write_text_dump(tmp_path / "d.txt", log, noise_lines=3)
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO((tmp_path / "d.txt").read_bytes())))
    back = read_text_dump("-")
    _same(back, log)
    assert back.meta.source == "<stdin>"


def test_write_to_stdout(capsysbinary: pytest.CaptureFixture[bytes]) -> None:
    log = _log(50)
    write_text_dump("-", log, banner=False)
    out = capsysbinary.readouterr().out
    _same(read_text_dump(out), log)


def test_no_data_is_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match=r"<bytes>: 0 IMU sample\(s\) in 2 lines .*banner/noise lines: 2"):
        read_text_dump(b"hello\nworld\n")
    with pytest.raises(LogFormatError, match="no such file"):
        read_text_dump(tmp_path / "missing.txt")


# ------------------------------------------------------------------------------------------
# Units and layouts by hand
# ------------------------------------------------------------------------------------------


def test_unit_conversions_by_hand() -> None:
    layout = {
        "text": {
            "separator": ";",
            "columns": ["t", "_", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"],
            "time_unit": "ms",
            "gyro_unit": "deg/s",
            "accel_unit": "g",
            "mag_unit": "mG",
        }
    }
    dump = b"1000;7;180;-90;0;1;0;-0.5;1000;-250;0\n1010;7;0;0;360;0;0;-1;500;0;0\n"
    log = read_text_dump(dump, layout)
    np.testing.assert_allclose(log.imu.t, [0.0, 0.01])
    assert log.meta.extra["t_first_s"] == pytest.approx(1.0)
    np.testing.assert_allclose(log.imu.omega_b[0], [math.pi, -math.pi / 2, 0])
    np.testing.assert_allclose(log.imu.omega_b[1], [0, 0, 2 * math.pi])
    np.testing.assert_allclose(log.imu.f_b[0], [STANDARD_GRAVITY, 0, -0.5 * STANDARD_GRAVITY])
    np.testing.assert_allclose(log.mag.m_b, [[100.0, -25.0, 0.0], [50.0, 0, 0]])  # 1 mG = 0.1 µT


def test_nT_and_gauss_and_microsecond_time() -> None:
    base = {"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"], "time_unit": "us"}
    log = read_text_dump(b"5,0,0,0,0,0,0,20000,0,0\n10,0,0,0,0,0,0,0,1,0\n", {"text": {**base, "mag_unit": "nT"}})
    np.testing.assert_allclose(log.mag.m_b[0], [20.0, 0, 0])
    np.testing.assert_allclose(log.imu.t, [0.0, 5e-6])
    log = read_text_dump(b"5,0,0,0,0,0,0,0.5,0,0\n10,0,0,0,0,0,0,0,1,0\n", {"text": {**base, "mag_unit": "G"}})
    np.testing.assert_allclose(log.mag.m_b[:, :2], [[50.0, 0], [0, 100.0]])


def test_whitespace_separator_and_prefix() -> None:
    layout = {"text": {"separator": "whitespace", "line_prefix": "D ", "columns": ["t", "gx", "gy", "gz", "ax", "ay", "az"]}}
    dump = b"boot ok\nD 0.0  1 2 3\t4 5 6\nD 0.1 1 2 3 4 5 6  \nX 0.2 1 2 3 4 5 6\nD 0.3 1 2\n"
    log = read_text_dump(dump, layout)
    assert len(log.imu) == 2 and log.mag is None
    assert log.report.skipped == {"banner/noise lines": 2, "partial lines": 1}


def test_separate_mag_lines_in_counts_with_clock_wrap(tmp_path: Path) -> None:
    layout = load_layout(EXAMPLES / "text_imu_mag_counts.toml")
    raw = _raw()
    stats = write_text_dump(tmp_path / "c.txt", raw, layout, noise_lines=20, seed=2)
    text = (tmp_path / "c.txt").read_text(encoding="latin-1")
    assert "$IMU,4293967296," in text  # t0 = 2**32 - 1e6 µs
    assert "$MAG," in text
    # the GPS sentence of a board that also prints other lines is noise
    text += "$GPGGA,123519,4807.038,N,01131.000,E\r\n"
    back = read_text_dump(text.encode("latin-1"), layout)
    assert isinstance(back, RawImuLog)
    np.testing.assert_allclose(back.imu_t, raw.imu_t, atol=1e-12)
    np.testing.assert_array_equal(back.gyro, raw.gyro)
    np.testing.assert_array_equal(back.accel, raw.accel)
    np.testing.assert_allclose(back.mag_t, raw.mag_t, atol=1e-12)
    np.testing.assert_array_equal(back.mag, raw.mag)
    assert back.report.counts["clock wraps"] == 1
    assert np.all(np.diff(back.imu_t) > 0)
    assert back.meta.extra["t_first_s"] == pytest.approx(raw.meta.extra["t_first_s"])
    expected = {k: v for k, v in stats.items() if k in REASONS}
    expected["banner/noise lines"] = expected.get("banner/noise lines", 0) + 1
    assert back.report.skipped == expected
    # counts → SI only through a device model
    model = DeviceModel(
        LinearSensorModel.per_axis(512, 100.0, "rad/s"),
        LinearSensorModel.per_axis(512, 10.0, "m/s2"),
        LinearSensorModel.per_axis(2048, 20.0, "uT"),
    )
    si = model.to_imu_log(back)
    np.testing.assert_allclose(si.imu.omega_b, (raw.gyro - 512) / 100.0)


def test_writer_refuses_mismatched_values(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="counts"):
        write_text_dump(tmp_path / "x.txt", _log(), EXAMPLES / "text_imu_mag_counts.toml")
    with pytest.raises(ConfigError, match="si"):
        write_text_dump(tmp_path / "x.txt", _raw())
    assert not (tmp_path / "x.txt").exists()


# ------------------------------------------------------------------------------------------
# Layout validation
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ({"colums": ["t"]}, "unknown key 'colums'"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az", "temp"]}, "unknown column 'temp'"),
        ({"columns": ["gx", "gy", "gz", "ax", "ay", "az"]}, r"'columns': missing required column\(s\) t"),
        ({"columns": ["t", "ax", "ay", "az"]}, r"missing required column\(s\) gx, gy, gz"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my"]}, "lacks mz"),
        ({"columns": ["t", "t", "gx", "gy", "gz", "ax", "ay", "az"]}, "more than once"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az"], "gyro_unit": "rpm"}, "'gyro_unit': unknown value 'rpm'"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az"], "time_unit": "min"}, "'time_unit'"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az"], "values": "adc"}, "'values'"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az"], "values": "counts", "mag_unit": "uT"}, "'mag_unit' has no meaning"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az"], "separator": ""}, "'separator'"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az"], "time_wrap_bits": 4}, "'time_wrap_bits'"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az"], "mag": {"columns": ["t", "mx", "my", "mz"]}}, r"\[text.mag\].*'line_prefix'"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az"], "mag": {"line_prefix": "M", "columns": ["t", "mx"]}}, r"\[text.mag\].*lacks my, mz"),
        ({"columns": ["t", "gx", "gy", "gz", "ax", "ay", "az"], "mag": {"line_prefix": "M", "cols": []}}, r"\[text.mag\].*unknown key 'cols'"),
    ],
)
def test_text_layout_errors_name_the_key(text: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        layout_from_dict({"text": text}, source="my.toml")


def test_layout_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown key 'txt'"):
        layout_from_dict({"txt": {}})
    with pytest.raises(ConfigError, match=r"needs a \[text\] or a \[binary\]"):
        layout_from_dict({"name": "x"})
    (tmp_path / "bad.toml").write_text("[text\ncolumns = 1")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        load_layout(tmp_path / "bad.toml")
    with pytest.raises(ConfigError, match="no such layout file"):
        read_text_dump(b"0,1,2,3,4,5,6\n", tmp_path / "none.toml")
    with pytest.raises(ConfigError, match=r"has no \[text\] table"):
        read_text_dump(b"0,1,2,3,4,5,6\n", EXAMPLES / "binary_aa55_board.toml")


def test_default_layout_file_and_docs_agree() -> None:
    lay = default_text_layout()
    assert lay.text.line.columns == ("t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz")
    assert lay.text.line.n_required == 7 and lay.text.separator == ","
    assert (lay.text.units.gyro_unit, lay.text.units.accel_unit, lay.text.units.mag_unit) == ("rad/s", "m/s2", "uT")
    doc = (DOCS / "layouts.md").read_text()
    body = DEFAULT_TEXT_LAYOUT_PATH.read_text()
    assert body.split("[text]")[1].strip() in doc  # the doc quotes the default layout's table
    for key in ("separator", "line_prefix", "columns", "values", "time_unit", "time_wrap_bits", "gyro_unit",
                "accel_unit", "mag_unit", "endianness", "sync", "fields", "checksum", "checksum_start",
                "checksum_end", "crc_init", "scale", "offset", "value", "[text.mag]", "[[binary.frames]]"):
        assert f"`{key}`" in doc, key
    for reason in REASONS:
        assert f"`{reason}`" in doc, reason
    for example in EXAMPLES.glob("*.toml"):
        load_layout(example)


# ------------------------------------------------------------------------------------------
# Sniffing
# ------------------------------------------------------------------------------------------


def test_sniffing(tmp_path: Path) -> None:
    log = _log()
    write_text_dump(tmp_path / "d.txt", log, noise_lines=10)
    assert looks_like_text_dump((tmp_path / "d.txt").read_bytes()[:65536])
    write_text_dump(tmp_path / "d.txt.gz", log, noise_lines=10)
    assert looks_like_text_dump((tmp_path / "d.txt.gz").read_bytes()[:4096])
    # header-less, no banner
    assert looks_like_text_dump(b"0,1,2,3,4,5,6\n0.01,1,2,3,4,5,6\n0.02,1,2,3,4,5,6\n")
    # CSV logs with a header belong to the CSV reader
    assert not looks_like_text_dump((BROAD_HEADER + "\n" + "0,1,2,3,4,5,6,7,8,9,1,0,0,0\n" * 20).encode())
    assert not looks_like_text_dump(b"t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,6\n0.01,1,2,3,4,5,6\n")
    write_log_csv(tmp_path / "log.csv", log)
    assert not looks_like_text_dump((tmp_path / "log.csv").read_bytes()[:65536])
    # not text, or not enough data
    rng = np.random.default_rng(0)
    assert not looks_like_text_dump(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    assert not looks_like_text_dump(b"\x89PNG\r\n\x1a\n" + bytes(200))
    assert not looks_like_text_dump(b"")
    assert not looks_like_text_dump(b"hello world\nthis is a readme\n0,1\n")
    # a prefix layout's dump is one only for that layout
    counts = EXAMPLES / "text_imu_mag_counts.toml"
    write_text_dump(tmp_path / "c.txt", _raw(), counts)
    head = (tmp_path / "c.txt").read_bytes()[:8192]
    assert looks_like_text_dump(head, counts)
    assert not looks_like_text_dump(head)


# ------------------------------------------------------------------------------------------
# Size
# ------------------------------------------------------------------------------------------


def test_a_long_capture_reads_back_every_sample(tmp_path: Path) -> None:
    """Ten minutes at 100 Hz (60 000 lines, 100 junk lines among them) read back sample for
    sample, every junk line counted. The parse rate of an hour's capture is a figure of
    benchmarks/bench_readers.py."""
    n = 60_000
    rng = np.random.default_rng(1)
    t = np.arange(n) * 0.01
    mt = t[::5]
    log = ImuLog(
        ImuSamples(t, np.round(rng.normal(0, 0.3, (n, 3)), 5), np.round(rng.normal(0, 3, (n, 3)), 4)),
        MagSamples(mt, np.round(rng.normal(0, 30, (mt.size, 3)), 2)),
    )
    stats = write_text_dump(tmp_path / "long.txt", log, noise_lines=100)
    back = read_text_dump(tmp_path / "long.txt")
    assert len(back.imu) == n and len(back.mag) == mt.size
    _same(back, log)
    assert back.report.skipped == {k: v for k, v in stats.items() if k in REASONS}
    assert back.report.rows == stats["data lines"] + 103  # the banner's three lines and the junk
