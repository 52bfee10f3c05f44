"""A log's estimate: the EKF (and the RTS smoother), the gyro-only and the accel+mag attitudes,
held in memory (Estimate, estimate()) or chunk by chunk over a log source (EstimateStream,
estimate_stream(), smoothed_stream())."""
from __future__ import annotations

import functools
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..estimation.config import EkfConfig, resolve_sensor_ranges
from ..estimation.ekf import EkfRun, KernelOutputs, nominal_step, run_ekf
from ..estimation.ekf_model import N_STATE
from ..estimation.gyro_integration import GyroIntegrator, integrate_gyro
from ..estimation.initialisation import EkfInit, initialise_chunks
from ..estimation.measurements import accel_mag_track
from ..estimation.smoother import SmootherStore
from ..estimation.smoother import smooth as rts
from ..estimation.stream import EkfStream
from ..schema import COLUMNS, result_columns
from ..types import AttitudeTrack, EkfResult, ImuLog
from ..world import resolve_declination
from .chunks import EstimateChunk, result_rows
from .figures import figure_sink, write_plots
from .outputs import _check_world, check_columns, output_metadata, output_stem, write_outputs
from .sources import LogSource
from .summary import RunSummary, summarize

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from ..simulation.simulate import Truth


@dataclass(frozen=True)
class Estimate:
    """Everything estimated from one log: the EKF run and Fig. 5's other two sources."""

    log: ImuLog
    config: EkfConfig
    ekf: EkfRun
    gyro: AttitudeTrack
    accel_mag: AttitudeTrack | None
    smoothed: EkfResult | None = None
    name: str = ""  # how the input is called in the summary and the outputs' metadata
    declination_source: str = "default"  # of config.declination_deg: "given", "log" or "default" (world)

    @property
    def result(self) -> EkfResult:
        """The estimate written out: the smoothed one when there is one, else the forward EKF's."""
        return self.smoothed if self.smoothed is not None else self.ekf.result

    @functools.cached_property
    def summary(self) -> RunSummary:
        """What the run did (RunSummary); its str is what `attlog run` prints."""
        return summarize(self, self.name)

    def to_dataframe(self, *, world: str = "ned", columns: str | Sequence[str] | None = None) -> pd.DataFrame:
        """The output table as a pandas DataFrame, one row per IMU sample: the columns, names and
        units of the CSV that `attlog run` writes (attlog.schema.COLUMNS; angles in degrees, rates
        in °/s). attrs["units"] maps each column to its unit, attrs["metadata"] holds the lines
        the CSV carries (frames, quaternion convention, provenance). world "enu" as --world."""
        import pandas as pd  # pandas only for a DataFrame: `attlog run` never loads it

        chosen = check_columns(columns, None)
        _check_world(world, self.ekf.init.mode)
        meas = self.ekf.measurements
        cols = result_columns(self.result, self.gyro, self.accel_mag, meas.imu_index if meas is not None else None,
                              world)
        if chosen is not None:
            cols = {name: cols[name] for name in chosen}
        df = pd.DataFrame(cols, copy=False)
        units = dict((name, unit) for name, unit, _ in COLUMNS)
        df.attrs["units"] = {name: units[name] for name in df.columns}
        df.attrs["metadata"] = output_metadata(self, self.name, world)
        return df

    def figures(self, *, truth: Truth | None = None) -> tuple[Figure, Figure]:
        """The Fig. 5-style attitude comparison and the Fig. 6-style gyro calibration figures as
        matplotlib Figures, as `attlog run --plots` draws them (truth drawn when given)."""
        stem = output_stem(self.name) if self.name else "attlog"
        return figure_sink(self).figures(stem, reference=self.drawn_reference, truth=truth)

    def write(self, output: str | Path, *, plots: str | Path | None = None, plot_format: str = "png",
              world: str = "ned", columns: str | Sequence[str] | None = None,
              include_raw: bool = False) -> list[str]:
        """Write the output table as `attlog run` does (.csv, .csv.gz, .parquet, .mcap, or '-' for
        CSV on stdout; atomically, never over the input) and, with plots, the two figures into that
        directory; returns the paths written."""
        paths = [write_outputs(self, output, self.name, include_raw=include_raw, world=world,
                               columns=columns)]
        if plots is not None:
            paths += write_plots(self, plots, output_stem(output), plot_format)
        return paths

    @property
    def drawn_reference(self) -> AttitudeTrack | None:
        """The log's reference attitude when the figures can draw it (an absolute attitude, init ned)."""
        return self.log.reference if self.ekf.init.mode == "ned" else None

    def pieces(self, size: int | None = None) -> Iterator[EstimateChunk]:
        """The estimate as EstimateChunks of `size` IMU samples (default: one), views of its arrays."""
        n = len(self.ekf.result)
        size = max(1, int(size or n))
        meas = self.ekf.measurements
        for a in range(0, n, size):
            b = min(n, a + size)
            part = None
            am = None
            if meas is not None:
                i, j = np.searchsorted(meas.imu_index, [a, b], side="left")
                part = meas.rows(i, j, a)
                if self.accel_mag is not None:
                    am = AttitudeTrack(self.accel_mag.t[i:j], self.accel_mag.q_nb[i:j], self.accel_mag.source)
            gyro = AttitudeTrack(self.gyro.t[a:b], self.gyro.q_nb[a:b], self.gyro.source)
            yield EstimateChunk(a, result_rows(self.ekf.result, a, b), gyro, part, am,
                                result_rows(self.smoothed, a, b) if self.smoothed is not None else None)


class EstimateStream:
    """The estimate of a log given as chunks (pipeline.sources.LogSource), chunk by chunk: the EKF
    (estimation.stream.EkfStream), the gyro-only integration and the accel+mag attitudes, each
    carrying its state across chunks. Initialisation reads the chunks up to the end of the
    still start-up period first. Iterating gives one EstimateChunk per chunk of the source.
    smoothed: a SmootherStore whose backward pass has run; its rows are attached as each chunk's
    smoothed rows. init: the initialisation already made for this source (a second pass)."""

    def __init__(self, source: LogSource, config: EkfConfig, *, smoothed: SmootherStore | None = None,
                 init: EkfInit | None = None) -> None:
        stats = source.stats
        self.source = source
        self.config = config
        self.smoothed = smoothed
        self.init = init if init is not None else initialise_chunks(
            source.init_chunks, config, n_imu=stats.n_imu, dt_median=stats.dt_median, n_mag=stats.n_mag)
        self.ekf = EkfStream(config, self.init, stats)
        x0 = self.init.x0
        self.gyro = GyroIntegrator(x0[:4], x0[4:7], x0[7:10], max_dt=config.max_dt_factor * stats.nominal_step)

    @property
    def update_rate_hz(self) -> float:
        return self.ekf.settings.update_rate_hz

    def __iter__(self) -> Iterator[EstimateChunk]:
        for chunk in self.source.chunks():
            step = self.ekf.step(chunk)
            am = accel_mag_track(step.measurements) if step.measurements is not None else None
            sm = self.smoothed.rows(chunk.offset, step.result) if self.smoothed is not None else None
            yield EstimateChunk(chunk.offset, step.result, self.gyro.step(chunk.imu), step.measurements, am, sm)


def estimate_stream(source: LogSource, config: EkfConfig) -> EstimateStream:
    """The estimate of a log source, chunk by chunk (EstimateStream)."""
    return EstimateStream(source, config)


def smoothed_stream(forward: EstimateStream,
                    progress: Callable[[str], None] | None = None) -> tuple[EstimateStream, SmootherStore]:
    """The RTS-smoothed estimate of a log source, chunk by chunk, from its (not yet iterated)
    forward stream, in three passes over the source: the forward EKF with its covariances kept
    on disk (estimation.smoother.SmootherStore), the backward pass from the end, then the
    forward EKF again with the smoothed rows attached (the returned stream). Memory holds a
    chunk; the disk holds 712 bytes per sample until the store is closed (the caller's job).
    progress, when given, is called with "smoothing" as the backward pass starts."""
    source, ekf = forward.source, forward.ekf
    s = ekf.settings
    store = SmootherStore(source.stats.n_imu, s.params, s.calibrate, s.world_axes)
    try:
        for chunk in source.chunks():
            m = len(chunk.imu)
            step = ekf.step(chunk, KernelOutputs.allocate(m, np.empty((m, N_STATE, N_STATE))))
            store.add(chunk.imu.omega_b, step.out)
        if progress is not None:
            progress("smoothing")
        store.backward(source.chunk_samples)
        return EstimateStream(source, forward.config, smoothed=store, init=forward.init), store
    except BaseException:
        store.close()
        raise



def estimate(log: ImuLog, config: EkfConfig | None = None, *, smooth: bool = False, name: str = "") -> Estimate:
    """Run the EKF (and, with smooth, the RTS smoother after it) and the two single-source
    attitudes (gyro-only from the EKF's initial state, accel+mag alone) on a log held in
    memory; name is how the summary and the outputs' metadata call the input."""
    config, declination_source = resolve_declination(config or EkfConfig(), log.meta)
    config = resolve_sensor_ranges(config, log.meta)
    ekf = run_ekf(log.imu, log.mag, config, store_covariance=smooth)
    x0 = ekf.init.x0
    gyro = integrate_gyro(log.imu, x0[:4], x0[4:7], x0[7:10],
                          max_dt=config.max_dt_factor * nominal_step(log.imu.t))
    am = accel_mag_track(ekf.measurements) if ekf.measurements is not None else None
    smoothed = None
    if smooth:
        smoothed = rts(log.imu, ekf, config)
        ekf = replace(ekf, x_post=None, P_post=None, prop=None)  # release the stored covariances
    return Estimate(log, config, ekf, gyro, am, smoothed, name, declination_source)
