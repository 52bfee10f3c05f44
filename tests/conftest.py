"""Shared test fixtures and settings.

Property tests (hypothesis) run the same examples every time, with no deadline or speed health
check (a loaded machine must not fail them) and no example database written to the checkout.

The real recordings are read from ../shared/data next to the repository, or from the folder
named by the environment variable ATTLOG_SHARED_DATA; tests that need them skip when the folder
is absent (``ATTLOG_SHARED_DATA=/nonexistent python -m pytest`` shows the skips).
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

try:
    from hypothesis import HealthCheck, settings
except ImportError:  # the property tests skip themselves
    pass
else:
    settings.register_profile("attlog", deadline=None, derandomize=True, database=None,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.load_profile("attlog")

_SHARED_DATA = Path(os.environ.get("ATTLOG_SHARED_DATA") or Path(__file__).resolve().parents[2] / "shared" / "data")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The shared real-data folder (../shared/data); skips the test when it is absent."""
    if not _SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {_SHARED_DATA}")
    return _SHARED_DATA
