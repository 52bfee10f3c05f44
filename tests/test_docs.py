"""The documentation cannot drift from the code: docs/config-example.toml is EkfConfig() field by
field, docs/config.md lists every setting with its current default, and docs/output.md carries
the column table generated from attlog.schema.COLUMNS and every flag bit.

Regenerate the column table of docs/output.md with:  python tests/test_docs.py
"""
from __future__ import annotations

import dataclasses
import math
import re
import sys
from pathlib import Path

import pytest

from attlog import types
from attlog.config_file import load_config
from attlog.estimation.config import EkfConfig
from attlog.schema import COLUMN_NAMES, COLUMNS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DOCS = Path(__file__).resolve().parents[1] / "docs"
EXAMPLE = DOCS / "config-example.toml"
BEGIN, END = "<!-- columns:begin -->", "<!-- columns:end -->"


def columns_table() -> str:
    """The Markdown table of the output columns, exactly as docs/output.md must carry it."""
    lines = ["| # | column | unit | meaning |", "| ---: | --- | --- | --- |"]
    for i, (name, unit, meaning) in enumerate(COLUMNS):
        lines.append(f"| {i} | `{name}` | {unit or '–'} | {meaning} |")
    return "\n".join(lines)


def _representable_in_toml(value: object) -> bool:
    """TOML has no None, and attlog's loader refuses NaN and ±inf."""
    if value is None:
        return False
    if isinstance(value, float) and not math.isfinite(value):
        return False
    return True


def test_config_example_loads_to_the_defaults():
    loaded = load_config(EXAMPLE)
    default = EkfConfig()
    for f in dataclasses.fields(EkfConfig):
        assert getattr(loaded, f.name) == getattr(default, f.name), f.name


def test_config_example_spells_out_every_setting():
    """Every field is set explicitly (so that a changed default fails the test above) or, when its
    default cannot be written in TOML (None, inf), shown as a commented-out line."""
    text = EXAMPLE.read_text(encoding="utf-8")
    table = tomllib.loads(text)["filter"]
    default = EkfConfig()
    for name in EkfConfig.field_names():
        if _representable_in_toml(getattr(default, name)):
            assert name in table, f"{name} missing from {EXAMPLE.name}"
        else:
            assert name not in table
            assert re.search(rf"^# {name} = ", text, re.M), f"{name} needs a commented-out line"


def _config_md_rows() -> dict[str, tuple[str, str, str]]:
    rows = {}
    for line in (DOCS / "config.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"^\| `(\w+)` \| ([^|]*) \| ([^|]*) \| (.*) \|$", line)
        if m:
            rows[m.group(1)] = (m.group(2).strip(), m.group(3).strip(), m.group(4).strip())
    return rows


def test_config_md_lists_every_setting_with_its_default():
    rows = _config_md_rows()
    default = EkfConfig()
    assert set(rows) == set(EkfConfig.field_names())
    for name, (_unit, cell, _meaning) in rows.items():
        value = getattr(default, name)
        if not _representable_in_toml(value):
            assert cell.startswith("*unset*"), name
            if value is not None:  # the non-finite default is named in the cell
                assert f"`{value}`" in cell, name
            continue
        m = re.fullmatch(r"`(.+)`", cell)
        assert m, f"{name}: default cell {cell!r} is not `toml`"
        doc_value = tomllib.loads(f"v = {m.group(1)}")["v"]
        if isinstance(value, tuple):
            doc_value = tuple(doc_value)
        assert doc_value == value, name
        assert type(doc_value) is type(value) or isinstance(value, float), name


def test_output_md_carries_the_generated_column_table():
    text = (DOCS / "output.md").read_text(encoding="utf-8")
    assert text.count(BEGIN) == 1 and text.count(END) == 1
    block = text.split(BEGIN, 1)[1].split(END, 1)[0].strip()
    assert block == columns_table(), "docs/output.md is stale: run python tests/test_docs.py"
    for name in COLUMN_NAMES:
        assert f"`{name}`" in block


def test_output_md_documents_every_flag_bit():
    text = (DOCS / "output.md").read_text(encoding="utf-8")
    flags = {k: v for k, v in vars(types).items() if k.startswith("FLAG_") and isinstance(v, int)}
    assert flags
    for name, value in flags.items():
        assert re.search(rf"^\| {value} \| `{name}` \|", text, re.M), f"{name} = {value} not in docs/output.md"


@pytest.mark.parametrize("doc", ["ekf.md", "conventions.md", "config.md", "output.md"])
def test_docs_links_resolve(doc):
    text = (DOCS / doc).read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if "://" in target:
            continue
        assert (DOCS / target).exists(), f"{doc} links to missing {target}"


if __name__ == "__main__":
    print(columns_table())
