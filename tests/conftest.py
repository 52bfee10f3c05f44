"""Shared test fixtures.

The real recordings are read from ../shared/data next to the repository, or from the folder
named by the environment variable ATTLOG_SHARED_DATA; tests that need them skip when the folder
is absent (``ATTLOG_SHARED_DATA=/nonexistent python -m pytest`` shows the skips).
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

_SHARED_DATA = Path(os.environ.get("ATTLOG_SHARED_DATA") or Path(__file__).resolve().parents[2] / "shared" / "data")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The shared real-data folder (../shared/data); skips the test when it is absent."""
    if not _SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {_SHARED_DATA}")
    return _SHARED_DATA
