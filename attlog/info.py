"""`attlog info` as a function: what a log holds, before any estimation."""
from __future__ import annotations

from typing import Any

import numpy as np

from .calibration.still_periods import detect_still_periods
from .estimation.config import EkfConfig
from .estimation.ekf import magnetometer_delay
from .io.formats import FORMATS
from .io.formats.base import HEAD_BYTES
from .io.readers import read_log, sniff_format
from .types import ImuLog


def stream_stats(t: np.ndarray, gap_factor: float = 5.0) -> dict[str, Any]:
    """Samples, span, median rate, step jitter (std of the step, relative to the median step) and
    gaps (steps longer than gap_factor median steps) of one time base."""
    n = int(t.shape[0])
    if n < 2:
        return {"samples": n, "duration_s": 0.0, "rate_hz": 0.0, "jitter_pct": 0.0, "gaps": 0, "longest_gap_s": 0.0}
    dt = np.diff(t)
    med = float(np.median(dt))
    gaps = dt > gap_factor * med
    return {
        "samples": n,
        "duration_s": float(t[-1] - t[0]),
        "rate_hz": 1.0 / med if med > 0 else 0.0,
        "mean_rate_hz": (n - 1) / float(t[-1] - t[0]) if t[-1] > t[0] else 0.0,
        "jitter_pct": 100.0 * float(np.std(dt)) / med if med > 0 else 0.0,
        "gaps": int(np.count_nonzero(gaps)),
        "longest_gap_s": float(dt.max()) if gaps.any() else 0.0,
    }


def log_info(path: str, **read_options: Any) -> dict[str, Any]:
    """Format, streams with measured rates (median, jitter), duration, gaps, the read report, the
    still periods and the magnetometer's delay behind the gyro (as `attlog run` estimates it:
    estimation.ekf.magnetometer_delay) of a log; a format with more to tell adds it under its
    name (attlog.io.formats: MCAP files their channels, CRC and index status)."""
    log: ImuLog = read_log(path, **read_options)
    out: dict[str, Any] = {
        "path": path,
        "format": log.meta.format or read_options.get("fmt") or "",
        "body_frame": log.meta.body_frame,
        "t0_utc_ns": log.meta.t0_utc_ns,
        "imu": stream_stats(log.imu.t),
        "mag": stream_stats(log.mag.t) if log.mag is not None else None,
        "reference": stream_stats(log.reference.t) if log.reference is not None else None,
        "read_report": {"rows": log.report.rows, "skipped": dict(log.report.skipped),
                        "counts": dict(log.report.counts)},
    }
    sources = {k: log.meta.extra.get(f"{k}_source") for k in ("imu", "mag", "reference")}
    if any(sources.values()):  # a log of named topics or messages (flight-controller logs)
        out["sources"] = sources
    stills = detect_still_periods(log.imu.t, log.imu.omega_b, log.imu.f_b)
    out["still_periods"] = [{"t_start": s.period.t_start, "t_end": s.period.t_end} for s in stills]
    if log.mag is not None:
        d = magnetometer_delay(log.imu, log.mag, EkfConfig())
        out["mag_delay"] = {"delay_ms": 1000.0 * d.delay_s, "estimate_ms": 1000.0 * d.estimate_s,
                            "quarters_ms": [1000.0 * q for q in d.quarters_s], "reason": d.reason}
    if path != "-":
        with open(path, "rb") as fh:
            head = fh.read(HEAD_BYTES)
        fmt = sniff_format(head)
        more = getattr(FORMATS[fmt], "info", None) if fmt is not None else None
        if more is not None:
            out[fmt] = more(path)
    return out
