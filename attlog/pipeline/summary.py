"""What a run did: RunSummary (the lines `attlog run` prints, the dict of `--json`) and its
counts added up chunk by chunk (SummaryCounts)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..estimation.logstats import LogStats
from ..types import (
    FLAG_BAD_DT,
    FLAG_GATED,
    FLAG_HEADING_REJECTED,
    FLAG_INVALID_MEAS,
    FLAG_MAG_DISTURBED,
    FLAG_MAG_USED,
    FLAG_SKIPPED,
    FLAG_TILT_REJECTED,
    EkfResult,
    ReadReport,
)
from ..world import declination_text
from .chunks import EstimateChunk, result_rows

if TYPE_CHECKING:
    from .estimate import Estimate


@dataclass
class RunSummary:
    """What a run did, for people (`attlog run`) and scripts (`--json`). The *_pct counts are
    percentages of the magnetometer's update instants: the IMU samples holding a magnetometer
    sample the filter updates with (at most max_update_hz per second)."""

    input: str
    samples: int
    duration_s: float
    imu_rate_hz: float
    mag_samples: int
    mag_rate_hz: float  # the magnetometer's mean rate over the log
    update_rate_hz: float  # the filter's measurement updates per second (at most max_update_hz)
    mag_used_pct: float
    tilt_used_pct: float
    heading_used_pct: float
    gated_pct: float
    tilt_rejected_pct: float
    heading_rejected_pct: float
    mag_disturbed_pct: float
    invalid_accel_mag: int
    skipped_samples: int
    bad_time_steps: int
    still_start_s: float
    init: str
    inclination_deg: float | None
    bias_dps: list[float]
    bias_sigma_dps: list[float]
    scale: list[float]
    scale_sigma: list[float]
    smoothed: bool = False
    mag_delay_ms: float = 0.0  # removed from the magnetometer's time stamps (calibration.timing)
    mag_delay_note: str = ""  # why none was removed, when the log could not tell
    tuning: dict[str, Any] | None = None
    read_skipped: dict[str, int] = field(default_factory=dict)
    input_rows: int = 0
    outputs: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    #: the warnings that say what the result rests on (units, a reference's frame, guessed from
    #: the data): printed even with -q
    assumptions: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0
    declination_deg: float | None = None  # the filter's, ° (world.resolve_declination)
    declination_source: str = ""  # "given", "log" (the log's metadata) or "default" (0)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def read_warning(self) -> str | None:
        """One warning line about what the reader dropped or flagged, with counts, or None."""
        skipped = {k: v for k, v in self.read_skipped.items() if v}
        if not skipped:
            return None
        truncated = skipped.pop("truncated file", 0)
        nonfinite = skipped.pop("non-finite values", 0)
        parts = []
        if truncated:
            parts.append("the file is truncated (compressed stream ends early; the rest of the log is lost)")
        if skipped:
            reasons = ", ".join(f"{k}: {v}" for k, v in skipped.items())
            parts.append(f"damaged or skipped input ({reasons}; {self.input_rows} records read)")
        if nonfinite:
            parts.append(f"{nonfinite} samples with NaN/inf values kept but not used by the filter")
        return (f"attlog: warning: {self.input}: " + "; ".join(parts)
                + f"; used {self.samples} IMU samples over {self.duration_s:.1f} s")

    def lines(self) -> list[str]:
        """The summary as `attlog run` prints it, line by line."""
        lines = [
            f"{self.input or '<arrays>'}: {self.samples} IMU samples over {self.duration_s:.1f} s "
            f"({self.imu_rate_hz:.1f} Hz), {self.mag_samples} magnetometer samples ({self.mag_rate_hz:.1f} Hz); "
            f"filter updates at {self.update_rate_hz:.1f} Hz",
            f"  still start-up {self.still_start_s:.1f} s; init {self.init}"
            + (f", inclination {self.inclination_deg:.1f}°" if self.inclination_deg is not None else "")
            + (f", {declination_text(self.declination_deg, self.declination_source)}" if self.init == "ned" else ""),
            (f"  magnetometer updates used {self.mag_used_pct:.1f} % (tilt {self.tilt_used_pct:.1f} %, heading "
             f"{self.heading_used_pct:.1f} %); accelerometer gated {self.gated_pct:.1f} %, tilt rejected "
             f"{self.tilt_rejected_pct:.1f} %, heading rejected {self.heading_rejected_pct:.1f} %, field disturbed "
             f"{self.mag_disturbed_pct:.1f} %, invalid {self.invalid_accel_mag}") if self.mag_samples else
            (f"  tilt updates used {self.tilt_used_pct:.1f} % (no magnetometer: the accelerometer alone, at "
             f"{self.update_rate_hz:.1f} Hz); accelerometer gated {self.gated_pct:.1f} %, tilt rejected "
             f"{self.tilt_rejected_pct:.1f} %"),
            f"  skipped samples {self.skipped_samples}, bad time steps {self.bad_time_steps}"
            + ("; RTS-smoothed" if self.smoothed else ""),
            f"  magnetometer delay behind the gyro {self.mag_delay_ms:.1f} ms removed"
            + (f" (none: {self.mag_delay_note})" if self.mag_delay_note else ""),
            f"  final gyro bias (°/s)   x y z: {_pm(self.bias_dps, self.bias_sigma_dps, 3)}",
            f"  final gyro scale factor x y z: {_pm(self.scale, self.scale_sigma, 4)}",
        ]
        if self.tuning:
            vals = ", ".join(f"{k} = {_short(p['tuned'])}" for k, p in self.tuning.get("params", {}).items())
            lines.append(f"  tuned from the log: {vals}")
        if self.outputs:
            lines.append("  wrote " + ", ".join(self.outputs))
        return lines

    def __str__(self) -> str:
        return "\n".join(self.lines())


def _pm(values: Sequence[float], sigmas: Sequence[float], digits: int) -> str:
    """'+1.040±0.015  +0.819±0.017 ...' for the summary's final estimates."""
    return "  ".join(f"{a:+.{digits}f}±{s:.{digits}f}" for a, s in zip(values, sigmas))


def _short(v: Any) -> str:
    """A tuned setting in 3 significant digits (a list as [a, b, c])."""
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]" if isinstance(v, list) else f"{v:.3g}"



class SummaryCounts:
    """The counts of a RunSummary, added up chunk by chunk (EstimateChunk)."""

    def __init__(self, quaternion_model: bool) -> None:
        self.quaternion_model = quaternion_model
        self.rows = 0  # the update instants (LogStats.mag_update_rows), set by summary()
        self.used = self.tilt_used = self.heading_used = 0
        self.gated = self.tilt_rejected = self.heading_rejected = self.disturbed = 0
        self.invalid = self.skipped = self.bad_dt = 0
        self.last: EkfResult | None = None

    def add(self, piece: EstimateChunk) -> None:
        r = piece.result
        meas = piece.measurements
        if meas is not None:
            self.invalid += int(np.count_nonzero(~meas.valid))
            # the IMU intervals that held a magnetometer sample (flags only at the update instants)
            f = r.flags[np.unique(meas.imu_index)]
            used = f & FLAG_MAG_USED > 0
            bad_tilt = (f & (FLAG_GATED | FLAG_TILT_REJECTED | FLAG_INVALID_MEAS)) > 0
            bad_heading = (f & (FLAG_HEADING_REJECTED | FLAG_MAG_DISTURBED | FLAG_INVALID_MEAS)) > 0
            if self.quaternion_model:  # the paper's measurement: both or nothing
                bad_tilt = bad_heading = ~used
            self.used += int(np.count_nonzero(used))
            self.tilt_used += int(np.count_nonzero(used & ~bad_tilt))
            self.heading_used += int(np.count_nonzero(used & ~bad_heading))
            self.gated += int(np.count_nonzero(f & FLAG_GATED))
            self.tilt_rejected += int(np.count_nonzero(f & FLAG_TILT_REJECTED))
            self.heading_rejected += int(np.count_nonzero(f & FLAG_HEADING_REJECTED))
            self.disturbed += int(np.count_nonzero(f & FLAG_MAG_DISTURBED))
        elif not self.quaternion_model:
            # no magnetometer: the tilt is measured at the (thinned) IMU instants, flagged there alone
            f = r.flags
            self.used += int(np.count_nonzero(f & FLAG_MAG_USED))
            self.tilt_used += int(np.count_nonzero(f & FLAG_MAG_USED))
            self.gated += int(np.count_nonzero(f & FLAG_GATED))
            self.tilt_rejected += int(np.count_nonzero(f & FLAG_TILT_REJECTED))
        self.skipped += int(np.count_nonzero(r.flags & FLAG_SKIPPED))
        self.bad_dt += int(np.count_nonzero(r.flags & FLAG_BAD_DT))
        if len(r):
            self.last = result_rows(r, len(r) - 1, len(r))

    def pct(self, count: int) -> float:
        return 100.0 * count / self.rows if self.rows else 0.0

    def summary(self, input_name: str, stats: LogStats, init: Any, update_rate_hz: float, report: ReadReport,
                smoothed: bool, mag_delay: Any = None) -> RunSummary:
        """The RunSummary of the counts, with the whole log's statistics, initialisation and the
        magnetometer delay removed (calibration.timing.MagDelay)."""
        n, n_mag = stats.n_imu, stats.n_mag
        # flags are set at update instants only: the magnetometer's, or without one the IMU's
        self.rows = stats.mag_update_rows if n_mag else stats.imu_update_instants
        duration = float(stats.t_last - stats.t_first)
        warnings = []
        if n_mag == 0:
            warnings.append("no magnetometer samples: attitude from gyro integration only (no correction)"
                            if self.quaternion_model else
                            "no magnetometer samples: heading from gyro integration only (tilt from the accelerometer)")
        if self.rows and self.disturbed > 0.5 * self.rows:
            warnings.append(f"the magnetometer disagreed with the start-up field on {self.pct(self.disturbed):.0f} % "
                            "of its samples (heading from the gyros there): calibrate it or check for magnetic disturbance")
        still = init.still
        if still is None:
            warnings.append("no still start-up period found: initial gyro biases set to 0")
        last = self.last
        assert last is not None
        return RunSummary(
            input=input_name,
            samples=n,
            duration_s=duration,
            imu_rate_hz=(n - 1) / duration if duration > 0 else 0.0,
            mag_samples=n_mag,
            mag_rate_hz=n_mag / duration if duration > 0 else 0.0,
            update_rate_hz=update_rate_hz,
            mag_used_pct=self.pct(self.used),
            tilt_used_pct=self.pct(self.tilt_used),
            heading_used_pct=self.pct(self.heading_used),
            gated_pct=self.pct(self.gated),
            tilt_rejected_pct=self.pct(self.tilt_rejected),
            heading_rejected_pct=self.pct(self.heading_rejected),
            mag_disturbed_pct=self.pct(self.disturbed),
            invalid_accel_mag=self.invalid,
            skipped_samples=self.skipped,
            bad_time_steps=self.bad_dt,
            still_start_s=still.duration if still is not None else 0.0,
            init=init.mode,
            inclination_deg=init.inclination_deg,
            bias_dps=np.degrees(last.bias_b[0]).tolist(),
            bias_sigma_dps=np.degrees(last.sigma_bias[0]).tolist(),
            scale=last.scale_b[0].tolist(),
            scale_sigma=last.sigma_scale[0].tolist(),
            smoothed=smoothed,
            mag_delay_ms=1000.0 * mag_delay.delay_s if mag_delay is not None else 0.0,
            mag_delay_note=mag_delay.reason if mag_delay is not None else "",
            read_skipped=dict(report.skipped),
            input_rows=int(report.rows),
            warnings=warnings,
        )


def summarize(est: Estimate, input_name: str = "") -> RunSummary:
    """Counts and final estimates of a run (samples, rates, % magnetometer updates used, % gated,
    final bias and scale with 1σ)."""
    counts = SummaryCounts(est.config.measurement_model == "quaternion")
    for piece in est.pieces():
        counts.add(piece)
    stats = LogStats.of(est.log.imu, est.log.mag, est.config.max_update_hz)
    summary = counts.summary(input_name, stats, est.ekf.init, est.ekf.update_rate_hz, est.log.report,
                             est.smoothed is not None, est.ekf.mag_delay)
    summary.declination_deg, summary.declination_source = est.config.declination_deg or 0.0, est.declination_source
    summary.warnings[:0] = est.log.meta.extra.get("warnings", [])
    summary.assumptions = list(est.log.meta.extra.get("assumptions", []))
    return summary
