"""Shared test fixtures and settings.

Property tests (hypothesis) run the same examples every time, with no deadline or speed health
check (a loaded machine must not fail them) and no example database written to the checkout.

The real recordings are read from ../shared/data next to the repository, or from the folder
named by the environment variable ATTLOG_SHARED_DATA; tests that need them skip when the folder
is absent (``ATTLOG_SHARED_DATA=/nonexistent python -m pytest`` shows the skips).

Simulated flights and the files written from them are built once per test session and shared
(``simulated``, ``paper_flight_60s``, ``paper_flight_300s``; ``sim_file``, ``short_static_csv``):
the same arguments give the same bytes, so a test that needs its own seed asks for it and still
shares it with the other tests that ask for the same one. Shared objects are never modified by
a test: a test that writes beside a simulated file copies it first (``sim_file(..., into=dir)``).
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any, Callable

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


def _key(args: dict[str, Any]) -> tuple:
    """A cache key of keyword arguments (an unhashable value, a sensor set say, by identity)."""
    out = []
    for k, v in sorted(args.items()):
        try:
            hash(v)
        except TypeError:
            v = ("id", id(v))
        out.append((k, v))
    return tuple(out)


@pytest.fixture(scope="session")
def simulated() -> Callable[..., Any]:
    """simulated(scenario="paper-flight", **kwargs) -> SimulatedFlight: attlog.simulation.simulate
    with these arguments, built once per session (shared: read it, do not modify it)."""
    from attlog.simulation import simulate

    cache: dict[tuple, Any] = {}

    def get(scenario: str = "paper-flight", **kwargs: Any) -> Any:
        key = (scenario, _key(kwargs))
        if key not in cache:
            cache[key] = simulate(scenario, **kwargs)
        return cache[key]

    return get


@pytest.fixture(scope="session")
def paper_flight_60s(simulated):
    """The paper's flight, 60 s at 100 Hz (magnetometer 20 Hz), seed 4."""
    return simulated("paper-flight", duration=60.0, seed=4)


@pytest.fixture(scope="session")
def paper_flight_300s(simulated):
    """The paper's flight, 300 s at 100 Hz (magnetometer 20 Hz), seed 3."""
    return simulated("paper-flight", duration=300.0, seed=3)


@pytest.fixture(scope="session")
def sim_file(tmp_path_factory) -> Callable[..., Path]:
    """sim_file(name, *, into=None, **kwargs) -> Path: a simulated log written once per session:
    attlog.simulation.files.write_simulation for a name ending in .csv or .csv.gz, else
    attlog.simulation.dump.write_simulation_dump (.bin, or fmt="txt"); with kwargs (scenario,
    duration, seed, faults, ...) as those functions take them. The file lives in a shared
    directory: into=DIR copies it to DIR/name and returns that path (for a test that writes
    beside its inputs or needs them in a directory of its own)."""
    from attlog.simulation.dump import write_simulation_dump
    from attlog.simulation.files import write_simulation

    root = tmp_path_factory.mktemp("simulated")
    made: dict[tuple, Path] = {}

    def get(name: str, *, into: Path | None = None, **kwargs: Any) -> Path:
        key = (Path(name).suffixes, _key(kwargs))
        key = (tuple(key[0]), key[1])
        if key not in made:
            d = root / f"{len(made)}"
            d.mkdir()
            path = d / Path(name).name
            if name.endswith((".csv", ".csv.gz")):
                write_simulation(path, **kwargs)
            else:
                write_simulation_dump(path, **kwargs)
            made[key] = path
        src = made[key]
        if into is None:
            return src
        dest = Path(into) / name
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dest)
        return dest

    return get


@pytest.fixture(scope="session")
def short_static_csv(sim_file) -> Path:
    """A 30 s simulated log at rest (CSV, seed 1): the quickest input that runs every stage."""
    return sim_file("static.csv", scenario="static", duration=30.0, seed=1)
