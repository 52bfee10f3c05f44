"""Shared test fixtures."""
from __future__ import annotations

from pathlib import Path

import pytest

_SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The shared real-data folder (../shared/data); skips the test when it is absent."""
    if not _SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {_SHARED_DATA}")
    return _SHARED_DATA
