"""The EKF over a log given chunk by chunk (docs/ekf.md §Logs larger than memory).

Everything a sample's result depends on is either carried from the chunk before (the kernel's
state x, P, clock and low-pass: ekf.KernelState; the second of samples before the chunk that the
rest detection looks back over) or fixed for the whole log before the first step
(ekf.kernel_settings from estimation.logstats.LogStats, the initial state from
initialisation.initialise_chunks). So a log filtered in chunks gives bit for bit the result of
one pass (tests/test_streaming.py), and memory holds one chunk. run_ekf is this with one chunk
(or chunk_size samples at a time) over arrays in memory; attlog.pipeline runs it over a log
read chunk by chunk.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import EkfResult, ImuSamples, LogChunk
from .config import EkfConfig
from .ekf import (
    KernelOutputs,
    chunk_inputs,
    ekf_result,
    kernel_settings,
    kernel_state,
    rest_mask,
    run_kernel,
)
from .initialisation import EkfInit
from .logstats import LogStats
from .measurements import AccelMagMeasurements

#: The rest detection (ekf.rest_mask) looks back this long (s).
REST_WINDOW_S = 1.0


class RestTracker:
    """ekf.rest_mask chunk by chunk: the samples of the last REST_WINDOW_S are carried over."""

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
