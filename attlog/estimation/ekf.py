"""The friendly API of the 10-state EKF: validate, convert settings, call the compiled loop."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..calibration.timing import MagDelay, mag_delay
from ..types import EkfResult, ImuSamples, LogChunk, MagSamples, log_chunks
from . import _ekf_kernel as kern
from .config import EkfConfig
from .ekf_model import kernel_array
from .initialisation import EkfInit, initialise
from .logstats import LogStats
from .measurements import AccelMagMeasurements, accel_mag_measurements, update_instants
from ..geometry.quaternion import quat_positive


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


#: The non-turning frame of the accelerometer low-pass is propagated with the filter's gyro bias
#: and its scale factors followed with this lag (s): fast enough to learn a 2–4 % scale error,
#: slow enough that the tilt measured while turning does not feed back at once on the scale.
FRAME_CALIBRATION_LAG_S = 30.0


def nominal_step(t: np.ndarray) -> float:
    """The IMU's nominal sample step: the larger of the median and the mean step, so that a log
    with bursty (host-side) timestamps is not read as full of gaps."""
    if t.shape[0] < 2:
        return 1.0
    return max(float(np.median(np.diff(t))), float(t[-1] - t[0]) / (t.shape[0] - 1))


def saturation_levels(omega_m: np.ndarray, min_repeats: int = 3) -> np.ndarray:
    """Per gyro axis, the level at which it saturates (rad/s), or inf. A clipped signal piles up
    on its rail: its largest |reading| recurs in at least `min_repeats` samples, more often than
    all readings just below it (within 2 % of the top, or 5 quantisation steps) — a smooth peak
    of a continuous or quantised signal does not."""
    levels = np.full(3, np.inf)
    with np.errstate(invalid="ignore"):
        a = np.abs(omega_m)
        for k in range(3):
            col = a[:, k][np.isfinite(a[:, k])]
            if col.size == 0:
                continue
            top = col.max()
            at_top = np.count_nonzero(col >= top * (1 - 1e-9))
            below = col[col < top * (1 - 1e-9)]
            step = top - below.max() if below.size else 0.0
            band = max(0.02 * top, 5.0 * step)
            near = np.count_nonzero(below >= top - band)
            if top > 0 and at_top >= min_repeats and at_top > near:
                levels[k] = top * (1 - 1e-6)
    return levels


def kernel_params(config: EkfConfig, dt_median: float, update_rate_hz: float) -> np.ndarray:
    """Settings in the units of the kernel (docs/ekf.md §Noise): densities² in rad²/s, variances in rad²."""
    p = np.empty(kern.N_PARAMS)
    p[kern.P_SAT : kern.P_SAT + 3] = np.inf
    p[kern.P_GYRO_PSD : kern.P_GYRO_PSD + 3] = np.radians(np.asarray(config.gyro_noise_dps_rthz)) ** 2
    on = config.online_calibration
    p[kern.P_BIAS_RW] = np.radians(config.bias_rw_dps_rts) ** 2 if on else 0.0
    p[kern.P_SCALE_RW] = config.scale_rw_rts**2 if on else 0.0
    p[kern.P_NORM_RW] = config.norm_rw_sigma**2
    p[kern.P_NORM_OBS] = config.norm_obs_sigma**2
    p[kern.P_TILT] = np.radians(config.tilt_noise_deg_rthz) ** 2 * update_rate_hz
    p[kern.P_HEADING] = np.radians(config.heading_noise_deg_rthz) ** 2 * update_rate_hz
    p[kern.P_MEAS_NORM] = config.meas_norm_sigma**2
    p[kern.P_MAX_DT] = config.max_dt_factor * dt_median  # a longer step is a gap
    p[kern.P_GAP_RATE] = np.radians(config.gap_rate_dps) ** 2
    p[kern.P_TILT_GATE] = np.radians(config.tilt_gate_deg)
    p[kern.P_HEAD_GATE] = np.radians(config.heading_gate_deg)
    p[kern.P_REACQUIRE] = config.reacquire_s
    p[kern.P_HEAD_REACQUIRE] = config.heading_reacquire_s
    p[kern.P_CALM_RATE] = np.radians(config.reacquire_max_rate_dps)
    p[kern.P_LP_TAU] = config.accel_lowpass_s
    p[kern.P_GATE] = config.accel_gate_mps2
    p[kern.P_LP_CAL_TAU] = FRAME_CALIBRATION_LAG_S
    p[kern.P_LP_QUIET] = min(config.accel_lowpass_quiet_s, config.accel_lowpass_s)
    # an error of k·|‖f̄‖ − g|/g (the acceleration the low-pass left), correlated over about 2τ:
    # a white-noise density² of (k/g)²·2τ·(‖f̄‖ − g)², per update × the update rate
    p[kern.P_TILT_DYN] = (config.tilt_dynamic_factor / config.gravity_mps2) ** 2 * 2.0 * max(
        config.accel_lowpass_s, dt_median) * update_rate_hz
    return p


def rest_mask(imu: ImuSamples, bias: np.ndarray, gravity: float, *, window_s: float = 1.0,
              max_rate_dps: float = 3.0, max_accel_dev: float = 0.2) -> np.ndarray:
    """Samples preceded by `window_s` of rest: every gyro reading (less the bias) under
    max_rate_dps and every specific-force norm within max_accel_dev of g (causal)."""
    with np.errstate(invalid="ignore"):
        calm = (np.linalg.norm(imu.omega_b - bias, axis=1) < np.radians(max_rate_dps)) & (
            np.abs(np.linalg.norm(imu.f_b, axis=1) - gravity) < max_accel_dev)
    bad = np.concatenate([[0], np.cumsum(~calm)])
    start = np.searchsorted(imu.t, imu.t - window_s, side="left")
    stop = np.arange(1, len(imu) + 1)
    long_enough = imu.t - imu.t[start] >= 0.9 * window_s
    return (bad[stop] - bad[start] == 0) & long_enough


def measurement_inputs(t_imu: np.ndarray, meas: AccelMagMeasurements | None, decoupled: bool,
                       rest: np.ndarray | None = None, max_update_hz: float = np.inf, *,
                       next_t_imu: float | None = None,
                       next_t_meas: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-IMU-sample kernel inputs (Wahba quaternion, body field direction, MC_* code); the
    last magnetometer sample wins where several fall in one IMU interval; `rest` marks the IMU
    samples at rest (MC_REST). Decoupled model: every magnetometer sample is a tilt instant (the
    kernel measures the tilt from its low-passed specific force) and, with a usable field, a
    heading one; without a magnetometer every IMU sample is a tilt instant. Paper model: the
    Wahba quaternion, where it could be formed. At most max_update_hz instants are kept
    (measurements.update_instants); for a chunk of a log, next_t_imu and next_t_meas are the
    times of the IMU sample and of the attached magnetometer sample after it (None at the end)."""
    n = t_imu.shape[0]
    q = np.full((n, 4), np.nan)
    m = np.full((n, 3), np.nan)
    code = np.zeros(n, dtype=np.int8)
    if meas is None:
        if decoupled:
            code[:] = np.where(update_instants(t_imu, max_update_hz, next_t_imu), kern.MC_TILT, 0)
        if rest is not None:
            code |= np.where(rest, kern.MC_REST, 0).astype(np.int8)
        return q, m, code
    valid = np.all(np.isfinite(meas.m_dir_b), axis=1) if decoupled else meas.valid
    c = np.full(valid.shape[0], kern.MC_TILT) if decoupled else np.where(valid, kern.MC_TILT, 0)
    c |= np.where(valid & ~meas.mag_disturbed, kern.MC_HEADING, 0)
    c |= np.where(~valid, kern.MC_INVALID, 0)
    c |= np.where(meas.mag_disturbed, kern.MC_MAG_DISTURBED, 0)
    keep = update_instants(meas.t, max_update_hz, next_t_meas)
    k = meas.imu_index[keep]  # fancy assignment keeps the last of repeated indices
    c = c[keep]
    if rest is not None:
        c |= np.where(rest[k], kern.MC_REST, 0)
    code[k] = c
    q[k] = meas.q_nb[keep]
    m[k] = meas.m_dir_b[keep]
    return q, m, code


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


@dataclass(frozen=True)
class KernelSettings:
    """The whole-log part of the compiled loop's inputs, fixed before its first step."""

    params: np.ndarray  # (N_PARAMS,) settings in kernel units
    world_axes: np.ndarray  # (3, 3) rows e1, e2, e3
    m_ref_h: np.ndarray  # (3,) unit horizontal reference field
    update_rate_hz: float  # accel+mag update rate the measurement noise is scaled with
    decoupled: bool
    calibrate: bool  # online calibration of the gyro bias and scale
    use_mag: bool  # the log has magnetometer samples and a reference field: accel+mag measurements


def kernel_settings(config: EkfConfig, init: EkfInit, stats: LogStats) -> KernelSettings:
    """The settings in kernel units from the whole log's statistics (estimation.logstats): the
    nominal step, the update rate (the IMU samples holding a measurement instant per second),
    the saturation levels, and the reference field's dip."""
    decoupled = config.measurement_model == "decoupled"
    use_mag = stats.n_mag >= 1 and init.m_ref is not None
    # the IMU samples holding a measurement instant: those a kept magnetometer sample attaches to,
    # or without one (decoupled) the kept IMU samples themselves
    instants = stats.mag_update_rows if use_mag else (stats.imu_update_instants if decoupled else 0)
    span = stats.span
    rate = instants / span if span > 0 else 1.0
    params = kernel_params(config, stats.nominal_step, max(rate, 1e-9))
    params[kern.P_SAT : kern.P_SAT + 3] = stats.saturation
    # decoupled model: the accelerometer's own reading of g; the paper's gate uses g itself
    params[kern.P_GRAVITY] = init.gravity_norm if decoupled else config.gravity_mps2
    E = init.world_axes
    m_ref_h = np.zeros(3)
    params[kern.P_DIP_REF] = 0.0
    params[kern.P_DIP_TOL] = np.radians(config.dip_tol_deg)
    if init.m_ref is not None:
        h = init.m_ref - np.dot(init.m_ref, E[2]) * E[2]
        m_ref_h = h / np.linalg.norm(h)
        params[kern.P_DIP_REF] = float(np.arcsin(np.clip(np.dot(init.m_ref, E[2]) / np.linalg.norm(init.m_ref), -1, 1)))
    return KernelSettings(params, E, m_ref_h, rate, decoupled, config.online_calibration, use_mag)


@dataclass(frozen=True)
class ChunkInputs:
    """The per-sample part of the compiled loop's inputs, for a log or a chunk of it."""

    measurements: AccelMagMeasurements | None  # imu_index into this chunk
    meas_q: np.ndarray  # (n, 4) Wahba quaternion per IMU sample (NaN where none)
    m_dir: np.ndarray  # (n, 3) body field direction
    code: np.ndarray  # (n,) MC_* bits


def chunk_inputs(chunk: LogChunk, config: EkfConfig, init: EkfInit, settings: KernelSettings,
                 rest: np.ndarray) -> ChunkInputs:
    """The accel+mag measurements of a chunk (pairing, Wahba quaternions, gate, field-norm
    check) and the per-sample kernel inputs; `rest` marks its samples at rest (rest_mask, with
    the second before the chunk)."""
    meas = None
    if settings.use_mag:
        meas = accel_mag_measurements(chunk.imu, chunk.mag_or_empty(), init.g_ref, init.m_ref,
                                      gravity=config.gravity_mps2, gate=config.accel_gate_mps2,
                                      method=config.wahba_method, field_norm=init.field_norm,
                                      field_norm_tol=config.field_norm_tol,
                                      max_carry_s=float(settings.params[kern.P_MAX_DT]))
    meas_q, m_dir, code = measurement_inputs(chunk.imu.t, meas, settings.decoupled, rest, config.max_update_hz,
                                             next_t_imu=chunk.next_t_imu, next_t_meas=chunk.next_t_mag)
    return ChunkInputs(meas, meas_q, m_dir, code)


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


def initial_lowpass_state(x0: np.ndarray) -> np.ndarray:
    """The kernel's accelerometer low-pass state before the first sample (_ekf_kernel.N_LP):
    empty filters, the frame's calibration from the initial state."""
    lp = np.full(kern.N_LP, np.nan)
    lp[10:13] = x0[4:7]
    lp[13:16] = 1.0 / x0[7:10]
    lp[16] = 0.0
    return lp


@dataclass
class KernelState:
    """What the compiled loop carries from one call to the next, updated in place: the state
    x, its covariance P, the clock (time of the last step, starts of the current runs of
    rejected innovations) and the accelerometer low-pass."""

    x: np.ndarray
    P: np.ndarray
    clock: np.ndarray
    lp: np.ndarray


def kernel_state(x0: np.ndarray, P0: np.ndarray) -> KernelState:
    """The compiled loop's state before the first sample."""
    x = np.array(x0, dtype=np.float64)
    return KernelState(x, np.array(P0, dtype=np.float64), np.array([-np.inf, np.inf, np.inf]),
                       initial_lowpass_state(x))


@dataclass(frozen=True)
class KernelOutputs:
    """The compiled loop's per-sample outputs (arrays the kernel fills in place)."""

    x: np.ndarray  # (n, 10) state, unnormalised
    sigma: np.ndarray  # (n, 9) 1σ of [attitude about body x, y, z (rad), b, s]
    flags: np.ndarray  # (n,) uint16 FLAG_* bits
    nis: np.ndarray  # (n,)
    rtilt: np.ndarray  # (n,)
    P: np.ndarray  # (n, 10, 10) with store_covariance, else (0, 10, 10)
    prop: np.ndarray  # (n, 2) with store_covariance, else (0, 2)

    @classmethod
    def allocate(cls, n: int, P: np.ndarray | None = None) -> "KernelOutputs":
        """Outputs for n samples; P, when given ((n, 10, 10), e.g. covariance_storage), keeps
        the covariances for the smoother."""
        store = P is not None
        return cls(np.empty((n, 10)), np.empty((n, 9)), np.empty(n, dtype=np.uint16), np.empty(n), np.empty(n),
                   P if store else np.empty((0, 10, 10)), np.empty((n if store else 0, 2)))

    def rows(self, a: int, b: int) -> "KernelOutputs":
        """Views of rows a..b−1."""
        store = self.prop.shape[0] > 0
        return KernelOutputs(self.x[a:b], self.sigma[a:b], self.flags[a:b], self.nis[a:b], self.rtilt[a:b],
                             self.P[a:b] if store else self.P, self.prop[a:b] if store else self.prop)


def run_kernel(state: KernelState, settings: KernelSettings, t: np.ndarray, omega_m: np.ndarray, f_m: np.ndarray,
               meas_q: np.ndarray, m_dir: np.ndarray, code: np.ndarray, out: KernelOutputs) -> None:
    """The one call of the compiled loop (_ekf_kernel.ekf_loop) over consecutive samples, the
    state carried in `state`: every run of the filter (run_ekf, the streaming pipeline, the
    benchmarks) goes through here, its inputs made the types of _ekf_kernel.EKF_LOOP_ARGS
    (one compilation; the state and outputs are written in place and must have them already)."""
    from ..compiled import wait_for

    wait_for("ekf")  # the kernel compiled by another process on a cold cache: load it once it is done
    f64 = kernel_array
    kern.ekf_loop(f64(t), f64(omega_m), f64(f_m), f64(meas_q), f64(m_dir), kernel_array(code, np.int8),
                  state.x, state.P, state.clock, state.lp, f64(settings.params), bool(settings.calibrate),
                  bool(settings.decoupled), f64(settings.world_axes), f64(settings.m_ref_h),
                  out.x, out.sigma, out.flags, out.nis, out.rtilt, out.P, out.prop)


def result_of_states(t: np.ndarray, x: np.ndarray, sigma: np.ndarray, flags: np.ndarray, x_final: np.ndarray,
                     P_final: np.ndarray) -> EkfResult:
    """The EkfResult of per-sample states x (n, 10, q unnormalised) and 1σ (n, 9): unit q with
    w ≥ 0, the b and s columns, the σ split by block."""
    q = x[:, :4] / np.linalg.norm(x[:, :4], axis=1, keepdims=True)
    return EkfResult(t=t, q_nb=quat_positive(q), bias_b=x[:, 4:7], scale_b=x[:, 7:10],
                     sigma_att=sigma[:, 0:3], sigma_bias=sigma[:, 3:6], sigma_scale=sigma[:, 6:9],
                     flags=flags, x_final=x_final, P_final=P_final)


def ekf_result(t: np.ndarray, out: KernelOutputs, state: KernelState) -> EkfResult:
    """The EkfResult of kernel outputs; x_final, P_final from `state`."""
    return result_of_states(t, out.x, out.sigma, out.flags, state.x.copy(), state.P.copy())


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
    from .stream import EkfStream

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
