"""attlog: trustworthy attitude from low-cost IMU logs (quaternion EKF with online gyro calibration).

From Python (attlog.api): ``attlog.run(path_or_log) -> Estimate``; ``attlog.from_arrays(...)``
and ``attlog.from_dataframe(df)`` make a log of data already in memory; ``EkfConfig`` holds
the filter's settings. The ``attlog`` command is a thin wrapper over the same functions.
"""
from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

#: Names attlog.api provides, imported on first use so that `attlog --help` does not pay for
#: numpy, numba and pandas.
_API = ("run", "from_arrays", "from_dataframe", "layered_config", "Estimate", "EkfConfig")

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    if name in _API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'attlog' has no attribute {name!r}")
