"""`attlog calibrate` as a function: every calibration the given logs support, in one result.

    result = calibrate([read_log("still.csv"), read_log("sweep.csv")], site=Site(48.1, 11.6, 520, date(2025, 5, 1)))
    write_calibration("calib.toml", result)
    print(result.summary())
    json.dumps(result.to_json_dict())

What comes from where (all logs together):
* still periods (`still_periods.detect_still_periods`) of every log;
* gyro: bias from all still periods, scale factors from whole turns (`gyro.py`);
* accel: 3×3 + offset from the distinct still orientations (`accel.py`);
* mag: hard + soft iron (`mag.py`) from the log that is the best rotation sweep on its own
  (the hard iron changes between recordings, so sweeps are not mixed; if no log is a sweep on
  its own, all magnetometer samples together), dip paired with the (calibrated)
  accelerometer, optional WMM check at `site`;
* noise: Allan analysis of the longest still period (`noise.py`), converted to the
  EkfConfig settings gyro_noise_dps_rthz and bias_rw_dps_rts ([filter] table).

A sensor the logs cannot calibrate is *skipped* with the reason (result.skipped); with
`strict=True` (or when nothing at all could be calibrated) that is a CalibrationError instead,
one message naming what is missing.
"""
from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import __version__
from ..conventions import STANDARD_GRAVITY
from ..errors import CalibrationError
from ..types import ImuLog, RawImuLog
from .accel import AccelCalibration, calibrate_accel
from .calfile import Calibration, SensorEntry
from .gyro import GyroCalibration, calibrate_gyro
from .mag import MIN_COVERAGE, FitError, MagCalibration, Site, calibrate_mag, sweep_coverage
from .models import DeviceModel, LinearSensorModel
from .noise import SensorNoise, analyse_noise
from .still_periods import StillInfo, detect_still_periods

__all__ = ["CALIBRATIONS", "CalibrationResult", "LogSummary", "MIN_NOISE_S", "calibrate"]

#: What `calibrate` can do, in order.
CALIBRATIONS = ("gyro", "accel", "mag", "noise")
#: Shortest still stretch (s) for the noise analysis; below `GOOD_NOISE_S` a warning is given.
MIN_NOISE_S = 20.0
GOOD_NOISE_S = 600.0


@dataclass(frozen=True)
class LogSummary:
    """One input log: name, duration, sample counts, body frame, and its still periods."""

    source: str
    duration_s: float
    imu_samples: int
    mag_samples: int
    frame: str
    still: list[StillInfo]

    def to_json_dict(self) -> dict:
        return {"source": self.source, "duration_s": self.duration_s, "imu_samples": self.imu_samples,
                "mag_samples": self.mag_samples, "frame": self.frame,
                "still_periods": [s.to_json_dict() for s in self.still]}


@dataclass(frozen=True)
class CalibrationResult:
    """Everything `calibrate` found. `calibration` is what `write_calibration` writes; the
    other fields carry the details (and the data the report figures draw)."""

    calibration: Calibration
    logs: list[LogSummary]
    gyro: GyroCalibration | None = None
    accel: AccelCalibration | None = None
    mag: MagCalibration | None = None
    noise: dict[str, SensorNoise] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def calibrated(self) -> list[str]:
        """Names of what was calibrated ("gyro", "accel", "mag", "noise")."""
        return [n for n in CALIBRATIONS if (self.noise if n == "noise" else getattr(self, n))]

    def to_json_dict(self) -> dict:
        """Plain JSON-able dict (NaN/inf become null) of every result, for `--json`."""
        out: dict[str, Any] = {
            "attlog_calibration_version": self.calibration.version,
            "created": self.calibration.created,
            "calibrated": self.calibrated,
            "skipped": dict(self.skipped),
            "warnings": list(self.warnings),
            "logs": [lg.to_json_dict() for lg in self.logs],
            "gyro": None if self.gyro is None else self.gyro.to_json_dict(),
            "accel": None if self.accel is None else self.accel.to_json_dict(),
            "mag": None if self.mag is None else self.mag.to_json_dict(),
            "noise": {k: v.to_json_dict() for k, v in self.noise.items()},
            "filter": dict(self.calibration.filter),
        }
        for name, table in self.calibration.noise.items():  # the R floors and the magnetometer's noise
            out["noise"].setdefault(name, {})
            for key, value in table.items():
                out["noise"][name].setdefault(key, value)
        return _json_safe(out)

    def summary(self) -> str:
        """A few human-readable lines (what the CLI prints)."""
        lines = []
        for lg in self.logs:
            spans = ", ".join(f"{s.t_start:.1f}–{s.t_end:.1f} s" for s in lg.still) or "none"
            lines.append(f"{lg.source}: {lg.duration_s:.1f} s; still periods: {spans}")
        if self.gyro is not None:
            g = self.gyro
            b = ", ".join(f"{v:+.4f} ± {s:.4f}" for v, s in zip(np.degrees(g.bias), np.degrees(g.bias_sigma)))
            lines.append(f"gyro bias (°/s): {b}  [{g.still_s:.1f} s still]")
            if np.any(g.scale_known):
                sc = ", ".join(f"{v:.5f} ± {s:.5f}" if k else "–"
                               for v, s, k in zip(g.scale, g.scale_sigma, g.scale_known))
                lines.append(f"gyro scale: {sc}")
            lines.append(f"gyro scale factors: {g.scale_note}")
        if self.accel is not None:
            a = self.accel
            lines.append(f"accel ({a.method}, {len(a.orientations)} orientations): offset (m/s²) "
                         + ", ".join(f"{v:+.4f}" for v in a.offset)
                         + f"; scale {', '.join(f'{v:.5f}' for v in np.diag(a.matrix))}"
                         + f"; residual {a.residual_mps2:.4f} m/s² (before {a.residual_before_mps2:.4f})")
        if self.mag is not None:
            m = self.mag
            lines.append(f"mag: hard iron (µT) {', '.join(f'{v:+.2f}' for v in m.offset)}; field {m.field_ut:.2f} µT; "
                         f"residual {m.residual_ut:.3f} µT (sphere fit {m.sphere_residual_ut:.3f}); "
                         f"‖m‖ std {m.norm_std_before:.3f} → {m.norm_std_after:.3f} µT; coverage {m.coverage:.0%}")
            if math.isfinite(m.dip_deg):
                lines.append(f"mag dip {m.dip_deg:.2f}° ± {m.dip_std_deg:.2f}°")
            if m.site is not None:
                lines.append(f"WMM ({m.site.model}, {m.site.date}): field {m.site.field_ut:.2f} µT, inclination "
                             f"{m.site.inclination_deg:.2f}°, declination {m.site.declination_deg:.2f}°")
        for name, nz in self.noise.items():
            if name == "gyro":
                lines.append("gyro ARW (°/s/√Hz): " + ", ".join(f"{v:.4g}" for v in np.degrees(nz.white))
                             + "; bias instability (°/s): " + ", ".join(f"{v:.3g}" for v in np.degrees(nz.bias_instability))
                             + "; RRW ((°/s)/√s): " + ", ".join(f"{v:.3g}" for v in np.degrees(nz.random_walk)))
            else:
                lines.append("accel VRW (m/s²/√Hz): " + ", ".join(f"{v:.4g}" for v in nz.white)
                             + "; bias instability (m/s²): " + ", ".join(f"{v:.3g}" for v in nz.bias_instability))
        if self.calibration.filter:
            lines.append("filter: " + ", ".join(f"{k} = {v}" for k, v in self.calibration.filter.items()))
        for name, why in self.skipped.items():
            lines.append(f"{name}: not calibrated: {why}")
        lines.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(lines)


def _json_safe(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    if isinstance(v, np.ndarray):
        return _json_safe(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    return v


def _finite_list(a: np.ndarray, digits: int = 9) -> list[float]:
    return [float(f"{x:.{digits}g}") for x in np.asarray(a, dtype=float).ravel()]


def _rows(m: np.ndarray) -> list[list[float]]:
    return [_finite_list(r) for r in np.asarray(m)]


def _to_si(logs: Sequence[ImuLog | RawImuLog], device: DeviceModel | None) -> tuple[list[ImuLog], bool]:
    raw = [isinstance(lg, RawImuLog) for lg in logs]
    if any(raw) and not all(raw):
        raise CalibrationError("calibrate raw (counts) and SI logs separately: the models differ")
    if all(raw):
        if device is None:
            raise CalibrationError("raw (counts) logs need the device profile's counts → SI models (device=...)")
        return [device.to_imu_log(lg) for lg in logs], True  # type: ignore[arg-type]
    for lg in logs:
        if not isinstance(lg, ImuLog):
            raise TypeError(f"calibrate needs ImuLog or RawImuLog objects, got {type(lg).__name__}")
    return list(logs), False  # type: ignore[arg-type]


def _raw_model(device: DeviceModel, name: str, corr: LinearSensorModel) -> LinearSensorModel:
    """counts → body SI in one model: the device's sensor model, its mounting rotation, then `corr`."""
    rot = LinearSensorModel(np.zeros(3), np.asarray(device.body_from_sensor, dtype=float), corr.unit)
    return getattr(device, name).then(rot).then(corr)


def calibrate(
    logs: Sequence[ImuLog | RawImuLog],
    *,
    what: Iterable[str] = CALIBRATIONS,
    site: Site | None = None,
    strict: bool = False,
    device: DeviceModel | None = None,
    gravity: float = STANDARD_GRAVITY,
    accel_method: str = "auto",
    sources: Sequence[str] | None = None,
) -> CalibrationResult:
    """Calibrate `what` (any of "gyro", "accel", "mag", "noise") from `logs` (module docstring).

    site: WMM check of the magnetometer's field strength and dip (and the declination written
    to [filter]); strict: a requested calibration that the logs do not support is an error
    (else it is skipped with its reason); device: the counts → SI models, needed for
    RawImuLog input (the file's models then map counts straight to SI, input = "raw");
    gravity m/s² for the accelerometer fit; accel_method see `accel.calibrate_accel`;
    sources: names of the logs (default: each log's meta.source, or log1, log2, ...).
    """
    what = tuple(what)
    bad = [w for w in what if w not in CALIBRATIONS]
    if bad or not what:
        raise ValueError(f"what must name some of {', '.join(CALIBRATIONS)}; got {', '.join(bad) or 'nothing'}")
    if not logs:
        raise CalibrationError("no log to calibrate from")
    si_logs, is_raw = _to_si(logs, device)
    names = list(sources) if sources is not None else [lg.meta.source or f"log{i + 1}" for i, lg in enumerate(si_logs)]
    if len(names) != len(si_logs):
        raise ValueError("sources must name every log")
    frames = {lg.meta.body_frame for lg in si_logs}
    if len(frames) > 1:
        raise CalibrationError(f"the logs are in different body frames ({', '.join(sorted(frames))}): read them "
                               "with the same mapping")
    frame = "body" if is_raw else (frames.pop() if frames else "")
    summaries = []
    for name, lg in zip(names, si_logs):
        still = detect_still_periods(lg.imu.t, lg.imu.omega_b, lg.imu.f_b)
        summaries.append(LogSummary(name, float(lg.imu.t[-1] - lg.imu.t[0]), len(lg.imu),
                                    0 if lg.mag is None else len(lg.mag), lg.meta.body_frame, still))
    skipped: dict[str, str] = {}
    notes: list[str] = []
    any_still = any(s.still for s in summaries)
    no_still = "no still period in the logs (the board must rest for at least 2 s)"

    gyro = None
    if "gyro" in what:
        if not any_still:
            skipped["gyro"] = no_still
        else:
            gyro = calibrate_gyro([(s.source, lg.imu.t, lg.imu.omega_b, s.still) for s, lg in zip(summaries, si_logs)])
            if gyro.period_bias.shape[0] > 1 and gyro.chi2_dof > 4.0:
                spread = np.degrees(gyro.period_bias.max(axis=0) - gyro.period_bias.min(axis=0))
                notes.append("the gyro bias differs between still periods by up to "
                             + ", ".join(f"{v:.3f}" for v in spread) + " °/s (drift, temperature or power-up): "
                             "the σ is widened; the EKF still estimates the bias online")

    accel = None
    if "accel" in what:
        try:
            accel = calibrate_accel([(s.source, p) for s in summaries for p in s.still], gravity=gravity,
                                    method=accel_method)
        except FitError as exc:
            skipped["accel"] = str(exc)

    mag = None
    if "mag" in what:
        # The log that is the best sweep on its own (hard iron changes between recordings, so
        # logs are not mixed); if none is a sweep, all magnetometer samples together.
        with_mag = [(n, lg) for n, lg in zip(names, si_logs) if lg.mag is not None and len(lg.mag)]
        cover = [sweep_coverage(lg.mag.m_b) for _, lg in with_mag]
        best_i = int(np.argmax(cover)) if cover else -1
        mag_logs = [with_mag[best_i]] if cover and cover[best_i] >= MIN_COVERAGE else with_mag
        if len(with_mag) > 1 and len(mag_logs) == 1:
            notes.append(f"magnetometer calibrated from {mag_logs[0][0]} (the best sweep); the other logs' "
                         "magnetometer samples were not used")
        streams = []
        for _, lg in mag_logs:
            f_b = lg.imu.f_b if accel is None else accel.model.apply(lg.imu.f_b)
            streams.append((lg.mag.t, lg.mag.m_b, lg.imu.t, f_b, lg.imu.omega_b))
        if not streams:
            skipped["mag"] = "no magnetometer samples in the logs"
        else:
            try:
                mag = calibrate_mag(streams, site=site)
                notes.extend(mag.warnings)
            except FitError as exc:  # (a WMM check that cannot run is a CalibrationError, not skipped)
                skipped["mag"] = str(exc)

    noise: dict[str, SensorNoise] = {}
    noise_tables: dict[str, dict[str, Any]] = {}
    filt: dict[str, Any] = {}
    if "noise" in what:
        best = max(((s, p, lg) for s, lg in zip(summaries, si_logs) for p in s.still), key=lambda x: x[1].duration,
                   default=None)
        if best is None:
            skipped["noise"] = no_still
        elif best[1].duration < MIN_NOISE_S:
            skipped["noise"] = (f"the noise analysis needs a still stretch of at least {MIN_NOISE_S:g} s (the longest is "
                                f"{best[1].duration:.1f} s); record the board still for several minutes")
        else:
            s, p, lg = best
            sl = slice(p.period.start, p.period.stop)
            t = lg.imu.t[sl]
            w = lg.imu.omega_b[sl] if gyro is None else gyro.model.apply(lg.imu.omega_b[sl])
            f = lg.imu.f_b[sl] if accel is None else accel.model.apply(lg.imu.f_b[sl])
            noise["gyro"] = analyse_noise(t, w, "gyro", source=s.source)
            noise["accel"] = analyse_noise(t, f, "accel", source=s.source)
            if p.duration + 1.0 < GOOD_NOISE_S:  # (still periods lose ~1 s to trimming)
                notes.append(f"noise from a {p.duration:.0f} s still stretch: bias instability and random-walk terms "
                             f"need a longer one (≥ {GOOD_NOISE_S:g} s; white noise is fine)")
            noise_tables, filt = _noise_tables(noise, lg, p, mag, gyro, accel, gravity)

    if mag is not None and mag.site is not None:
        filt["declination_deg"] = round(mag.site.declination_deg, 3)

    done = [n for n, v in (("gyro", gyro), ("accel", accel), ("mag", mag), ("noise", noise)) if v]
    if not done or (strict and skipped):
        raise CalibrationError("; ".join(f"{k}: {v}" for k, v in skipped.items()) or "nothing to calibrate")

    date = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    entries: dict[str, SensorEntry] = {}
    used: dict[str, set[str]] = {n: set() for n in names}
    if gyro is not None:
        srcs = tuple(dict.fromkeys(s for s, _, _ in gyro.period_times))
        for s in srcs:
            used[s].add("gyro")
        info = {"bias_dps": _finite_list(np.degrees(gyro.bias)), "bias_sigma_dps": _finite_list(np.degrees(gyro.bias_sigma)),
                "scale": _finite_list(gyro.scale), "scale_sigma": _finite_list(gyro.scale_sigma),
                "scale_known": [bool(v) for v in gyro.scale_known], "scale_note": gyro.scale_note,
                "still_s": round(gyro.still_s, 3), "still_periods": int(gyro.period_bias.shape[0]),
                "whole_turns": len(gyro.turns)}
        entries["gyro"] = SensorEntry(gyro.model, "si", frame, date, srcs, info)
    if accel is not None:
        srcs = tuple(dict.fromkeys(s for o in accel.orientations for s, _, _ in o.periods))
        for s in srcs:
            used[s].add("accel")
        info = {"method": accel.method, "residual_mps2": float(f"{accel.residual_mps2:.6g}"),
                "residual_before_mps2": float(f"{accel.residual_before_mps2:.6g}"),
                "offset_sigma_mps2": _finite_list(accel.offset_sigma), "orientations": len(accel.orientations),
                "gravity_mps2": accel.gravity, "notes": list(accel.notes)}
        entries["accel"] = SensorEntry(accel.model, "si", frame, date, srcs, info)
    if mag is not None:
        srcs = tuple(n for n, _ in mag_logs)
        for s in srcs:
            used[s].add("mag")
        info = {"field_ut": float(f"{mag.field_ut:.6g}"), "residual_ut": float(f"{mag.residual_ut:.6g}"),
                "hard_iron_sigma_ut": _finite_list(mag.offset_sigma),
                "sphere_residual_ut": float(f"{mag.sphere_residual_ut:.6g}"),
                "sphere_center_ut": _finite_list(mag.sphere_center), "sphere_radius_ut": float(f"{mag.sphere_radius:.6g}"),
                "norm_std_before_ut": float(f"{mag.norm_std_before:.6g}"),
                "norm_std_after_ut": float(f"{mag.norm_std_after:.6g}"),
                "coverage": round(mag.coverage, 4), "samples": mag.samples,
                "dip_deg": float(f"{mag.dip_deg:.6g}"), "dip_std_deg": float(f"{mag.dip_std_deg:.6g}")}
        if mag.site is not None and site is not None:
            info |= {"site_lat_deg": float(site.lat_deg), "site_lon_deg": float(site.lon_deg), "site_alt_m": float(site.alt_m),
                     "site_date": mag.site.date, "wmm_model": mag.site.model,
                     "wmm_field_ut": float(f"{mag.site.field_ut:.6g}"),
                     "wmm_inclination_deg": float(f"{mag.site.inclination_deg:.6g}"),
                     "wmm_declination_deg": float(f"{mag.site.declination_deg:.6g}"),
                     "field_ratio": float(f"{mag.field_ut / mag.site.field_ut:.6g}")}
        entries["mag"] = SensorEntry(mag.model, "si", frame, date, srcs, info)
    if noise:
        used[noise["gyro"].source].add("noise")
    if is_raw:
        assert device is not None
        entries = {k: SensorEntry(_raw_model(device, k, e.model), "raw", "body", e.date, e.sources, e.info)
                   for k, e in entries.items()}
    src_list = [{"path": s.source, "sensors": sorted(used[s.source]), "duration_s": round(s.duration_s, 3),
                 "imu_samples": s.imu_samples, "mag_samples": s.mag_samples, "still_periods": len(s.still)}
                for s in summaries]
    calib = Calibration(entries, noise_tables, filt, src_list, date, 1, __version__)
    return CalibrationResult(calib, summaries, gyro, accel, mag, noise, skipped, notes)


def _noise_tables(noise: dict[str, SensorNoise], lg: ImuLog, p: StillInfo, mag: MagCalibration | None,
                  gyro: GyroCalibration | None, accel: AccelCalibration | None,
                  gravity: float) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """[noise.*] tables (information) and [filter] settings (EkfConfig fields) from the Allan terms."""
    g, a = noise["gyro"], noise["accel"]
    arw = np.degrees(g.white)
    rrw = np.degrees(g.random_walk)
    tables: dict[str, dict[str, Any]] = {
        "gyro": {"arw_dps_rthz": _finite_list(arw, 6), "arw_deg_rth": _finite_list(60 * arw, 6),
                 "bias_instability_dps": _finite_list(np.degrees(g.bias_instability), 6),
                 "rrw_dps_rts": _finite_list(rrw, 6), "rate_hz": round(g.rate_hz, 4),
                 "source": g.source, "t_start_s": round(g.t_start, 3), "t_end_s": round(g.t_end, 3)},
        "accel": {"vrw_mps2_rthz": _finite_list(a.white, 6), "vrw_mps_rth": _finite_list(60 * a.white, 6),
                  "bias_instability_mps2": _finite_list(a.bias_instability, 6),
                  "random_walk_mps2_rts": _finite_list(a.random_walk, 6), "rate_hz": round(a.rate_hz, 4),
                  "source": a.source, "t_start_s": round(a.t_start, 3), "t_end_s": round(a.t_end, 3)},
    }
    filt: dict[str, Any] = {"gyro_noise_dps_rthz": _finite_list(arw, 4)}
    if np.any(rrw > 0):
        filt["bias_rw_dps_rts"] = float(f"{float(np.max(rrw)):.4g}")
    else:
        tables["gyro"]["note"] = ("rate random walk not seen in this stretch (too short): bias_rw_dps_rts keeps its "
                                  "default")
    # Sensor-noise floors of the accel+mag measurement densities (information: R also has to
    # cover unmodelled accelerations and disturbances, so these are not written to [filter]).
    if lg.mag is not None and len(lg.mag) > 1:
        f_mag = (len(lg.mag) - 1) / float(lg.mag.t[-1] - lg.mag.t[0])
        sigma_a = float(np.mean(a.white)) * np.sqrt(a.rate_hz)  # per-sample σ (Allan convention N·√rate)
        tables["accel"]["tilt_noise_floor_deg_rthz"] = float(f"{np.degrees(sigma_a / gravity) / np.sqrt(f_mag):.4g}")
        sel = (lg.mag.t >= p.t_start) & (lg.mag.t <= p.t_end)
        m = lg.mag.m_b[sel]
        m = m[np.all(np.isfinite(m), axis=1)]
        if m.shape[0] > 10:
            if mag is not None:
                m = mag.model.apply(m)
            sig = m.std(axis=0, ddof=1)
            mean = m.mean(axis=0)
            table: dict[str, Any] = {"sigma_ut": _finite_list(sig, 6), "rate_hz": round(f_mag, 4)}
            f_acc = p.accel_mean if accel is None else accel.model.apply(p.accel_mean[None])[0]
            down = -f_acc / np.linalg.norm(f_acc)
            horiz = float(np.linalg.norm(mean - (mean @ down) * down))
            if horiz > 0:
                table["heading_noise_floor_deg_rthz"] = float(
                    f"{np.degrees(float(np.mean(sig)) / horiz) / np.sqrt(f_mag):.4g}")
            tables["mag"] = table
    return tables, filt
