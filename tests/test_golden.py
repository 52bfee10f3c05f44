"""Golden outputs: every command on the sample logs and on a few simulated logs gives what it
gave when tests/golden/fingerprints.json was written (tests/golden_outputs.py, which also
rewrites that file after a change meant to alter the outputs). Tables are compared column by
column (counts exactly, sums and end values to 1e-9 relative), printed text line by line."""
from __future__ import annotations

import json
import math

import pytest

from golden_outputs import FINGERPRINTS, fingerprints


def _close(a: object, b: object) -> bool:
    if a is None or b is None:
        return a is b
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-9)


@pytest.fixture(scope="module")
def now(tmp_path_factory) -> dict[str, dict[str, object]]:
    return fingerprints(tmp_path_factory.mktemp("golden"))


GOLDEN = json.loads(FINGERPRINTS.read_text(encoding="utf-8"))


def test_the_same_outputs_are_written(now):
    assert sorted(now) == sorted(GOLDEN)


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_output_is_unchanged(now, name):
    want, got = GOLDEN[name], now[name]
    if "columns" not in want:
        assert got == want
        return
    assert list(got["columns"]) == list(want["columns"])
    for col, (w, g) in zip(want["columns"], zip(want["columns"].values(), got["columns"].values())):
        assert g[:2] == w[:2], f"{name}:{col} rows/NaN"
        assert all(_close(x, y) for x, y in zip(g[2:], w[2:])), f"{name}:{col}: {g} != {w}"
