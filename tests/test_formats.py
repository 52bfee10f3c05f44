"""The format registry (attlog.io.formats): one module per format, one list each for input and
output, and every choice made from them (detection, --format, output by name)."""
from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path

import pytest

from attlog.io import formats
from attlog.io.convert import convert
from attlog.io.formats import FORMATS, OUTPUT_SUFFIXES, OUTPUTS, detect, output_format
from attlog.io.formats.base import HEAD_BYTES
from attlog.io.mcap.records import MCAP_MAGIC
from attlog.io.readers import read_log

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


def _head(path: Path) -> bytes:
    with open(path, "rb") as fh:
        return fh.read(HEAD_BYTES)


def _in_order(names, known):
    return [n for n in names if n in known] == list(known)


def test_the_registry_lists_the_formats_in_their_order():
    """The order the help texts and messages have always shown (a new format may go anywhere)."""
    assert _in_order(FORMATS, ["attlog-serial", "mcap", "text-dump", "csv", "binary-layout"])
    assert _in_order(OUTPUTS, ["csv", "parquet", "mcap"]) and next(iter(OUTPUTS)) == "csv"
    assert OUTPUT_SUFFIXES[:4] == (".csv", ".csv.gz", ".parquet", ".mcap")
    assert _in_order(formats.detected_formats(), ["attlog-serial", "mcap", "text-dump", "csv"])
    assert "binary-layout" not in formats.detected_formats()


@pytest.mark.parametrize("name", list(FORMATS))
def test_every_input_format_module_has_the_interface(name):
    f = FORMATS[name]
    assert f.NAME == name and f.DESCRIPTION and f.SUFFIXES
    assert callable(f.detect) and callable(f.read)
    assert isinstance(f.AUTO, bool) and (f.MAGIC is None or isinstance(f.MAGIC, bytes))


@pytest.mark.parametrize("name", list(OUTPUTS))
def test_every_output_format_module_has_the_interface(name):
    f = OUTPUTS[name]
    assert f.NAME == name and f.OUTPUT_SUFFIXES and isinstance(f.TABLE, bool) and callable(f.write_log)
    assert f.TABLE or callable(f.write_result)


def test_the_mcap_magic_is_the_readers():
    assert FORMATS["mcap"].MAGIC == MCAP_MAGIC


def test_sample_logs_are_detected(tmp_path):
    assert detect(_head(SAMPLES / "flight.bin")) == "attlog-serial"
    assert detect(_head(SAMPLES / "paper_flight.csv.gz")) == "csv"
    convert(str(SAMPLES / "flight.bin"), str(tmp_path / "f.mcap"))
    assert detect(_head(tmp_path / "f.mcap")) == "mcap"
    log = read_log(str(SAMPLES / "flight.bin"))
    FORMATS["text-dump"].write(tmp_path / "f.txt", log)
    assert detect(_head(tmp_path / "f.txt")) == "text-dump"


def test_a_magic_number_wins_over_content():
    """An MCAP file whose head also holds a valid serial frame is MCAP (the magic is conclusive)."""
    frames = _head(SAMPLES / "flight.bin")[:4096]
    assert FORMATS["attlog-serial"].detect(frames)
    assert detect(MCAP_MAGIC + frames) == "mcap"


def test_nothing_detects_as_a_binary_layout_and_unknown_bytes_are_none():
    assert detect(bytes(range(256)) * 4) is None
    assert detect(b"\x1f\x8b not gzip") is None
    assert not FORMATS["binary-layout"].detect(_head(SAMPLES / "flight.bin"))


@pytest.mark.parametrize("path,name", [
    ("out.csv", "csv"), ("out.csv.gz", "csv"), ("-", "csv"), ("out.txt", "csv"), ("out.parquet", "parquet"),
    ("dir/out.mcap", "mcap"), (".mcap", "mcap"), ("out.MCAP", "csv"),
])
def test_the_output_format_is_chosen_by_the_name(path, name):
    assert output_format(path).NAME == name


def test_the_registry_loads_no_reader_at_import():
    """`attlog --help` builds its --format choices from the registry: numpy and the readers stay unloaded."""
    code = ("import sys, attlog.io.formats; "
            "print(sorted(m for m in ('numpy', 'pyarrow', 'mcap', 'attlog.io.readers') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_a_format_added_to_the_registry_is_detected_read_and_offered(tmp_path, monkeypatch):
    """What adding a format takes: a module with the interface and its line in FORMATS."""
    log = read_log(str(SAMPLES / "flight.bin"))
    seen = []
    new = types.ModuleType("attlog.io.formats.example")
    new.NAME, new.DESCRIPTION, new.SUFFIXES, new.MAGIC, new.AUTO = "example", "a test format", (".ex",), b"EXMP", True
    new.detect = lambda head: head.startswith(new.MAGIC)
    new.read = lambda source, label, **options: seen.append((str(source), label)) or log
    monkeypatch.setitem(FORMATS, "example", new)
    path = tmp_path / "f.ex"
    path.write_bytes(b"EXMP" + bytes(100))
    assert detect(_head(path)) == "example" and "example" in formats.detected_formats()
    assert len(read_log(str(path)).imu) == len(log.imu) and seen == [(str(path), str(path))]
    assert len(read_log(str(path), "example").imu) == len(log.imu)
