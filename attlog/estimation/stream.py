"""The compiled EKF loop's door and the EKF over a log given chunk by chunk (docs/ekf.md §Logs
larger than memory).

The door: settings → kernel arrays → result. `kernel_settings` turns an EkfConfig, the initial
state and the whole log's statistics (estimation.logstats.LogStats) into the kernel's units
(`KernelSettings`); `chunk_inputs` prepares a chunk's accel+mag measurements
(measurements.py) and, through its measurement model (measurement_models.py), the
per-sample kernel inputs; `run_kernel` is the one call of the compiled loop
(_ekf_kernel.ekf_loop), its state carried in `KernelState`, its outputs in `KernelOutputs`;
`ekf_result` makes them an EkfResult.

Everything a sample's result depends on is either carried from the chunk before (the kernel's
state x, P, clock and low-pass: KernelState; the second of samples before the chunk that the
rest detection looks back over: RestTracker) or fixed for the whole log before the first step
(kernel_settings from LogStats, the initial state from initialisation.initialise_chunks). So a
log filtered in chunks gives bit for bit the result of one pass (tests/test_streaming.py), and
memory holds one chunk. ekf.run_ekf is EkfStream with one chunk (or chunk_size samples at a
time) over arrays in memory; attlog.pipeline runs it over a log read chunk by chunk.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.quaternion import quat_positive
from ..types import EkfResult, ImuSamples, LogChunk
from . import _ekf_kernel as kern
from .config import RAIL_FRACTION, EkfConfig
from .ekf_model import kernel_array
from .initialisation import EkfInit
from .logstats import LogStats
from .measurement_models import MeasurementModel, measurement_model
from .measurements import AccelMagMeasurements, accel_mag_measurements

#: The non-turning frame of the accelerometer low-pass is propagated with the filter's gyro bias
#: and its scale factors followed with this lag (s): fast enough to learn a 2–4 % scale error,
#: slow enough that the tilt measured while turning does not feed back at once on the scale.
FRAME_CALIBRATION_LAG_S = 30.0
#: The rest detection (rest_mask) looks back this long (s).
REST_WINDOW_S = 1.0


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
    p[kern.P_SCALE_BOUND] = config.scale_bound
    p[kern.P_NORM_TOL] = config.field_norm_tol
    p[kern.P_NEW_FIELD] = config.new_field_s
    p[kern.P_HEAD_REACQUIRE] = config.heading_reacquire_s
    p[kern.P_LP_TAU] = config.accel_lowpass_s
    p[kern.P_GATE] = config.accel_gate_mps2
    p[kern.P_LP_CAL_TAU] = FRAME_CALIBRATION_LAG_S
    p[kern.P_LP_QUIET] = min(config.accel_lowpass_quiet_s, config.accel_lowpass_s)
    # an error of k·|‖f̄‖ − g|/g (the acceleration the low-pass left), correlated over about 2τ:
    # a white-noise density² of (k/g)²·2τ·(‖f̄‖ − g)², per update × the update rate
    p[kern.P_TILT_DYN] = (config.tilt_dynamic_factor / config.gravity_mps2) ** 2 * 2.0 * max(
        config.accel_lowpass_s, dt_median) * update_rate_hz
    return p


@dataclass(frozen=True)
class KernelSettings:
    """The whole-log part of the compiled loop's inputs, fixed before its first step."""

    params: np.ndarray  # (N_PARAMS,) settings in kernel units
    world_axes: np.ndarray  # (3, 3) rows e1, e2, e3
    m_ref_h: np.ndarray  # (3,) unit horizontal reference field
    update_rate_hz: float  # accel+mag update rate the measurement noise is scaled with
    model: MeasurementModel  # the accel+mag measurement model (measurement_models.MODELS)
    calibrate: bool  # online calibration of the gyro bias and scale
    use_mag: bool  # the log has magnetometer samples and a reference field: accel+mag measurements


def kernel_settings(config: EkfConfig, init: EkfInit, stats: LogStats) -> KernelSettings:
    """The settings in kernel units from the whole log's statistics (estimation.logstats): the
    nominal step, the update rate (the IMU samples holding a measurement instant per second),
    the saturation levels, and the reference field's dip."""
    model = measurement_model(config.measurement_model)
    use_mag = stats.n_mag >= 1 and init.m_ref is not None
    # the IMU samples holding a measurement instant: those a kept magnetometer sample attaches to,
    # or without one (a model that measures the tilt alone) the kept IMU samples themselves
    instants = stats.mag_update_rows if use_mag else (stats.imu_update_instants if model.tilt_without_mag else 0)
    span = stats.span
    rate = instants / span if span > 0 else 1.0
    params = kernel_params(config, stats.nominal_step, max(rate, 1e-9))
    params[kern.P_SAT : kern.P_SAT + 3] = stats.saturation
    if config.gyro_range_dps is not None:  # the sensor's range, where its rail is not in the log
        params[kern.P_SAT : kern.P_SAT + 3] = np.minimum(stats.saturation,
                                                        RAIL_FRACTION * np.radians(config.gyro_range_dps))
    # the accelerometer's own reading of g (decoupled model), or g itself (the paper's gate)
    params[kern.P_GRAVITY] = init.gravity_norm if model.own_gravity else config.gravity_mps2
    E = init.world_axes
    m_ref_h = np.zeros(3)
    params[kern.P_DIP_REF] = 0.0
    params[kern.P_DIP_TOL] = np.radians(config.dip_tol_deg)
    if init.m_ref is not None:
        h = init.m_ref - np.dot(init.m_ref, E[2]) * E[2]
        m_ref_h = h / np.linalg.norm(h)
        params[kern.P_DIP_REF] = float(np.arcsin(np.clip(np.dot(init.m_ref, E[2]) / np.linalg.norm(init.m_ref), -1, 1)))
    return KernelSettings(params, E, m_ref_h, rate, model, config.online_calibration, use_mag)


def rest_mask(imu: ImuSamples, bias: np.ndarray, gravity: float, *, window_s: float = REST_WINDOW_S,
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


class RestTracker:
    """rest_mask chunk by chunk: the samples of the last REST_WINDOW_S are carried over."""

    def __init__(self, bias: np.ndarray, gravity: float, window_s: float = REST_WINDOW_S) -> None:
        self.bias = np.asarray(bias, dtype=np.float64)
        self.gravity = gravity
        self.window_s = window_s
        self.tail: ImuSamples | None = None

    def mask(self, imu: ImuSamples) -> np.ndarray:
        n = len(imu)
        both = imu
        if self.tail is not None and len(self.tail):
            both = ImuSamples(np.concatenate([self.tail.t, imu.t]), np.concatenate([self.tail.omega_b, imu.omega_b]),
                              np.concatenate([self.tail.f_b, imu.f_b]))
        rest = rest_mask(both, self.bias, self.gravity, window_s=self.window_s)[len(both) - n:]
        if len(both):
            a = int(np.searchsorted(both.t, both.t[-1] - self.window_s, side="left"))
            self.tail = ImuSamples(both.t[a:].copy(), both.omega_b[a:].copy(), both.f_b[a:].copy())
        return rest


@dataclass(frozen=True)
class ChunkInputs:
    """The per-sample part of the compiled loop's inputs, for a log or a chunk of it."""

    measurements: AccelMagMeasurements | None  # imu_index into this chunk
    meas_q: np.ndarray  # (n, 4) Wahba quaternion per IMU sample (NaN where none)
    m_dir: np.ndarray  # (n, 4) unit body field direction, norm ratio to the start-up norm
    code: np.ndarray  # (n,) MC_* bits


def chunk_inputs(chunk: LogChunk, config: EkfConfig, init: EkfInit, settings: KernelSettings,
                 rest: np.ndarray) -> ChunkInputs:
    """The accel+mag measurements of a chunk (pairing, Wahba quaternions, gate, field-norm
    ratio) and the per-sample kernel inputs of the settings' measurement model; `rest` marks
    its samples at rest (rest_mask, with the second before the chunk)."""
    meas = None
    if settings.use_mag:
        meas = accel_mag_measurements(chunk.imu, chunk.mag_or_empty(), init.g_ref, init.m_ref,
                                      gravity=config.gravity_mps2, gate=config.accel_gate_mps2,
                                      method=config.wahba_method, field_norm=init.field_norm,
                                      max_carry_s=float(settings.params[kern.P_MAX_DT]))
    meas_q, m_dir, code = settings.model.prepare(chunk.imu.t, meas, rest, config.max_update_hz,
                                                 chunk.next_t_imu, chunk.next_t_mag)
    return ChunkInputs(meas, meas_q, m_dir, code)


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
    x, its covariance P, the clock (time of the last step, the current stretches of steady
    rejected innovations, lengths of the current runs at a gyro's rail: _ekf_kernel.N_CLOCK) and
    the accelerometer low-pass."""

    x: np.ndarray
    P: np.ndarray
    clock: np.ndarray
    lp: np.ndarray


def kernel_state(x0: np.ndarray, P0: np.ndarray) -> KernelState:
    """The compiled loop's state before the first sample."""
    x = np.array(x0, dtype=np.float64)
    clock = np.zeros(kern.N_CLOCK)
    clock[0] = -np.inf
    clock[kern.CLOCK_TILT] = clock[kern.CLOCK_HEAD] = clock[kern.CLOCK_CAND] = np.inf
    clock[kern.CLOCK_FIELD:kern.CLOCK_FIELD + 5] = np.nan  # the settings' reference field
    return KernelState(x, np.array(P0, dtype=np.float64), clock, initial_lowpass_state(x))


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
        """Outputs for n samples; P, when given ((n, 10, 10), e.g. ekf.covariance_storage), keeps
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
                  int(settings.model.code), f64(settings.world_axes), f64(settings.m_ref_h),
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


@dataclass(frozen=True)
class EkfStep:
    """The EKF's result for one chunk."""

    result: EkfResult  # rows of the chunk; x_final, P_final after its last sample
    measurements: AccelMagMeasurements | None  # imu_index into the chunk
    out: KernelOutputs  # the kernel's raw outputs (nis, rtilt, and for the smoother x, P, prop)


class EkfStream:
    """The EKF fed a log's chunks in order (step), its whole state carried from one to the next."""

    def __init__(self, config: EkfConfig, init: EkfInit, stats: LogStats) -> None:
        self.config = config
        self.init = init
        self.settings = kernel_settings(config, init, stats)
        self.state = kernel_state(init.x0, init.P0)
        self.rest = RestTracker(init.x0[4:7], config.gravity_mps2)

    def step(self, chunk: LogChunk, out: KernelOutputs | None = None) -> EkfStep:
        """Filter the next chunk; `out` (KernelOutputs of its length, e.g. rows of whole-log
        arrays) receives the kernel's outputs, else new arrays are made."""
        imu = chunk.imu
        inputs = chunk_inputs(chunk, self.config, self.init, self.settings, self.rest.mask(imu))
        if out is None:
            out = KernelOutputs.allocate(len(imu))
        run_kernel(self.state, self.settings, imu.t, imu.omega_b, imu.f_b, inputs.meas_q, inputs.m_dir,
                   inputs.code, out)
        return EkfStep(ekf_result(imu.t, out, self.state), inputs.measurements, out)
