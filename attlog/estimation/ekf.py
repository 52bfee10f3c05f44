"""The friendly API of the 10-state EKF over a whole log (run_ekf, EkfRun), and the
magnetometer delay it removes first. The compiled loop's door (settings → kernel arrays →
result) and the chunk-by-chunk filter are estimation.stream's; this module only imports it."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..calibration.timing import MagDelay, mag_delay
from ..types import EkfResult, ImuSamples, LogChunk, MagSamples, log_chunks
from .config import EkfConfig
from .initialisation import EkfInit, initialise
from .logstats import LogStats, nominal_step  # noqa: F401 - nominal_step: also this module's API
from .measurements import AccelMagMeasurements
from .stream import (  # noqa: F401 - kernel_state, run_kernel: also this module's API (benchmarks)
    ChunkInputs,
    EkfStream,
    KernelOutputs,
    KernelSettings,
    chunk_inputs,
    ekf_result,
    kernel_settings,
    kernel_state,
    rest_mask,
    run_kernel,
)


@dataclass(frozen=True)
class EkfRun:
    """An EKF run: the per-sample result, the initialisation and the accel+mag measurements."""

    result: EkfResult
    init: EkfInit
    measurements: AccelMagMeasurements | None
    nis: np.ndarray  # (n,) NIS of the accel+mag rows applied (1–4 dof), NaN where none
    r_tilt: np.ndarray  # (n,) variance of each applied tilt row (kernel units), NaN where none
    update_rate_hz: float  # magnetometer update rate the measurement noise was scaled with
    params: np.ndarray  # the kernel's settings vector (for the smoother)
    mag_delay: MagDelay  # the magnetometer delay corrected for (its time stamps were moved back by it)
    x_post: np.ndarray | None = None  # (n, 10) filtered state, unnormalised (store_covariance)
    P_post: np.ndarray | None = None  # (n, 10, 10) filtered covariance (store_covariance)
    prop: np.ndarray | None = None  # (n, 2) [Δt propagated, gap variance] per step (store_covariance)


def covariance_storage(n: int, directory: str | None = None, max_ram_bytes: int = 2 << 30) -> np.ndarray:
    """(n, 10, 10) float64 array for the smoother: in memory up to max_ram_bytes, else a
    temporary memory-mapped file (deleted when the array is released)."""
    nbytes = n * 100 * 8
    if nbytes <= max_ram_bytes:
        return np.empty((n, 10, 10))
    import tempfile

    fh = tempfile.TemporaryFile(dir=directory)
    fh.truncate(nbytes)
    return np.memmap(fh, dtype=np.float64, mode="w+", shape=(n, 10, 10))


def kernel_inputs(imu: ImuSamples, mag: MagSamples | None, config: EkfConfig,
                  init: EkfInit) -> tuple[ChunkInputs, KernelSettings]:
    """The compiled loop's inputs for a whole log (one chunk), as run_ekf prepares them: the
    magnetometer delay removed, kernel_settings from its statistics and chunk_inputs with its
    rest mask."""
    mag, _ = remove_mag_delay(imu, mag, config)
    stats = LogStats.of(imu, mag, config.max_update_hz)
    settings = kernel_settings(config, init, stats)
    return chunk_inputs(LogChunk(imu, mag), config, init, settings,
                        rest_mask(imu, init.x0[4:7], config.gravity_mps2)), settings


#: The magnetometer delay is estimated from the first this many IMU samples of a log (35 min at
#: 1 kHz, 5.8 h at 100 Hz) and the magnetometer samples up to the last of them: the estimate
#: needs far less (timing.MAX_SAMPLES turning samples), and a log read chunk by chunk holds its
#: first chunk of this size, not the whole log (docs/ekf.md §Logs larger than memory).
MAG_DELAY_SAMPLES = 1 << 21


def configured_mag_delay(config: EkfConfig, has_mag: bool) -> MagDelay | None:
    """The magnetometer delay when the log need not be read for it: config.mag_delay_s when set,
    0 without a magnetometer; None when it is to be estimated from the log."""
    if not has_mag:
        return MagDelay(0.0, 0.0, (), "no magnetometer")
    if config.mag_delay_s is not None:
        d = float(config.mag_delay_s)
        return MagDelay(d, d, (), "")
    return None


def magnetometer_delay(imu: ImuSamples, mag: MagSamples | None, config: EkfConfig) -> MagDelay:
    """The magnetometer's delay behind the gyro the filter corrects for: config.mag_delay_s, or
    estimated from the log when it is None (attlog.calibration.timing.mag_delay, on the log's
    first MAG_DELAY_SAMPLES IMU samples: its first LogChunk of that size)."""
    given = configured_mag_delay(config, mag is not None)
    if given is not None:
        return given
    assert mag is not None
    if len(imu) > MAG_DELAY_SAMPLES:
        first = next(log_chunks(imu, mag, MAG_DELAY_SAMPLES))
        imu, mag = first.imu, first.mag_or_empty()
    return mag_delay(imu, mag)


def remove_mag_delay(imu: ImuSamples, mag: MagSamples | None,
                     config: EkfConfig) -> tuple[MagSamples | None, MagDelay]:
    """The magnetometer with its delay behind the gyro (magnetometer_delay) removed from its time
    stamps, and that delay."""
    delay = magnetometer_delay(imu, mag, config)
    if mag is not None and delay.delay_s != 0.0:
        mag = MagSamples(mag.t - delay.delay_s, mag.m_b)
    return mag, delay


def run_ekf(imu: ImuSamples, mag: MagSamples | None, config: EkfConfig | None = None,
            init: EkfInit | None = None, *, store_covariance: bool = False,
            chunk_size: int | None = None) -> EkfRun:
    """Run the paper's 10-state EKF over a whole log (docs/ekf.md).

    imu: gyro (rad/s) and specific force (m/s²); mag: magnetometer on its own time base (any
    unit, only directions are used) or None. Returns per-sample attitude q_nb (body→NED in
    "ned" mode, body→start-frame in "relative" mode), gyro biases and scale factors with 1σ,
    and flags. Never raises on bad samples: non-finite samples and bad time steps hold the
    state and are flagged. store_covariance keeps what the RTS smoother needs (800 bytes per
    sample for the covariances, on disk beyond 2 GiB). chunk_size prepares the measurements
    and runs the compiled loop over that many samples at a time, everything carried across
    (estimation.stream.EkfStream, the pipeline's streaming path): the same result as one pass.
    """
    config = config or EkfConfig()
    mag, delay = remove_mag_delay(imu, mag, config)
    stats = LogStats.of(imu, mag, config.max_update_hz)
    if init is None:
        init = initialise(imu, mag, config)
    n = len(imu)
    stream = EkfStream(config, init, stats)
    out = KernelOutputs.allocate(n, covariance_storage(n) if store_covariance else None)
    parts = []
    for chunk in log_chunks(imu, mag, chunk_size or n):
        step = stream.step(chunk, out.rows(chunk.offset, chunk.offset + len(chunk.imu)))
        if step.measurements is not None:
            parts.append((chunk.offset, step.measurements))
    result = ekf_result(imu.t, out, stream.state)
    meas = AccelMagMeasurements.concat(parts) if stream.settings.use_mag else None
    s = stream.settings
    stored = (out.x, out.P, out.prop) if store_covariance else (None, None, None)
    return EkfRun(result, init, meas, out.nis, out.rtilt, s.update_rate_hz, s.params, delay, *stored)
