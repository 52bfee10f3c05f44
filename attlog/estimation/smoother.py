"""Rauch–Tung–Striebel smoothing of a forward EKF run (docs/ekf.md §Smoother): every sample gets
the benefit of the whole log. Offline only: the forward run must have stored its covariances,
in memory (`smooth`, from run_ekf(..., store_covariance=True)) or on disk chunk by chunk
(`SmootherStore`, for logs larger than memory). Both run the same compiled backward pass over
the same numbers and give the same bits."""
from __future__ import annotations

import tempfile
from typing import IO

import numpy as np

from ..compiled import wait_for
from ..types import EkfResult, ImuSamples
from ._rts_kernel import rts_loop
from .config import EkfConfig
from .ekf import EkfRun
from .ekf_model import N_STATE, kernel_array
from .stream import KernelOutputs, result_of_states

_IU = np.triu_indices(N_STATE)
#: One forward row on disk: x⁺ (10), the upper triangle of P⁺ (55), [Δt, gap variance] (2), ω_m (3).
FORWARD_ROW = N_STATE + _IU[0].shape[0] + 2 + 3
#: One smoothed row on disk: x_s (10), 1σ of [attitude, b, s] (9).
SMOOTHED_ROW = N_STATE + 9
#: Bytes per sample of the disk store (forward and smoothed rows, float64).
STORE_BYTES_PER_SAMPLE = 8 * (FORWARD_ROW + SMOOTHED_ROW)


def run_rts(omega_m: np.ndarray, x_post: np.ndarray, P_post: np.ndarray, prop: np.ndarray, params: np.ndarray,
            calibrate: bool, world_axes: np.ndarray, x_s: np.ndarray, P_s: np.ndarray, out_x: np.ndarray,
            out_sigma: np.ndarray) -> None:
    """The one call of the compiled backward pass (_rts_kernel.rts_loop): its inputs made the
    types of _rts_kernel.RTS_LOOP_ARGS (one compilation); x_s, P_s, out_x and out_sigma
    are written in place and must have them already."""

    wait_for("rts")  # the kernel compiled by another process on a cold cache: load it once it is done
    f64 = kernel_array
    rts_loop(f64(omega_m), f64(x_post), f64(P_post), f64(prop), f64(params), bool(calibrate), f64(world_axes),
             x_s, P_s, out_x, out_sigma)


def smoothed_result(forward: EkfResult, x: np.ndarray, sigma: np.ndarray) -> EkfResult:
    """The smoothed EkfResult of the smoother's states x (n, 10) and 1σ (n, 9) on the forward
    rows' samples; flags and P_final as the forward rows', x_final the last row's state."""
    return result_of_states(forward.t, x, sigma, forward.flags, x[-1].copy() if len(x) else forward.x_final,
                            forward.P_final)


def smooth(imu: ImuSamples, run: EkfRun, config: EkfConfig) -> EkfResult:
    """Smoothed attitude, biases and scale factors with smoothed 1σ; flags as the forward run's."""
    if run.P_post is None or run.x_post is None or run.prop is None:
        raise ValueError("the forward run did not store its covariances (run_ekf(..., store_covariance=True))")
    n = len(imu)
    if run.x_post.shape[0] != n:
        raise ValueError(f"the forward run has {run.x_post.shape[0]} samples, the IMU log {n}")
    out_x = np.empty((n, N_STATE))
    out_sigma = np.empty((n, 9))
    run_rts(imu.omega_b, run.x_post, run.P_post, run.prop, run.params, config.online_calibration,
            run.init.world_axes, np.empty(N_STATE), np.empty((N_STATE, N_STATE)), out_x, out_sigma)
    return smoothed_result(run.result, out_x, out_sigma)


class SmootherStore:
    """A forward run kept on disk for the backward pass (STORE_BYTES_PER_SAMPLE = 712 bytes per
    sample in two temporary files, in `directory` or the system's temporary directory (TMPDIR),
    unlinked from the start and gone when the store is closed): the forward pass adds its
    chunks in order (add), `backward` runs the RTS pass over them from the end in chunks of
    chunk_samples (then drops the forward file), `rows` reads the smoothed rows back. Memory
    holds one chunk."""

    def __init__(self, n: int, params: np.ndarray, calibrate: bool, world_axes: np.ndarray, *,
                 directory: str | None = None) -> None:
        self.n = int(n)
        self.params = np.asarray(params, dtype=np.float64)
        self.calibrate = bool(calibrate)
        self.world_axes = np.asarray(world_axes, dtype=np.float64)
        self.added = 0
        self.directory = directory or tempfile.gettempdir()
        self._forward: IO[bytes] = tempfile.TemporaryFile(dir=directory, prefix="attlog-smoother-")
        try:
            self._smoothed: IO[bytes] = tempfile.TemporaryFile(dir=directory, prefix="attlog-smoother-")
        except BaseException:
            self._forward.close()
            raise
        self.done = False

    def close(self) -> None:
        self._forward.close()
        self._smoothed.close()

    def add(self, omega_m: np.ndarray, out: KernelOutputs) -> None:
        """The next chunk of the forward pass: its gyro readings and the kernel's outputs, which
        must hold the covariances (KernelOutputs.allocate(m, P))."""
        m = out.x.shape[0]
        if out.prop.shape[0] != m:
            raise ValueError("the forward pass did not keep its covariances")
        rec = np.empty((m, FORWARD_ROW))
        rec[:, :N_STATE] = out.x
        rec[:, N_STATE:N_STATE + _IU[0].shape[0]] = out.P[:, _IU[0], _IU[1]]
        rec[:, FORWARD_ROW - 5:FORWARD_ROW - 3] = out.prop
        rec[:, FORWARD_ROW - 3:] = omega_m
        self._forward.seek(8 * FORWARD_ROW * self.added)
        self._write(rec, self._forward)
        self.added += m

    def _write(self, rows: np.ndarray, fh: IO[bytes]) -> None:
        try:
            rows.tofile(fh)
        except OSError as exc:  # a full disk, most likely: say which file and how to move it
            why = exc.strerror or "could not write all of it (disk full?)"
            msg = (f"the smoother's temporary file in {self.directory}: {why} (it needs "
                   f"{STORE_BYTES_PER_SAMPLE} bytes per sample; TMPDIR sets where it goes)")
            raise (OSError(exc.errno, msg) if exc.errno else OSError(msg)) from None

    def _read(self, fh: IO[bytes], width: int, a: int, b: int) -> np.ndarray:
        fh.seek(8 * width * a)
        return np.fromfile(fh, dtype=np.float64, count=(b - a) * width).reshape(b - a, width)

    def backward(self, chunk_samples: int = 1 << 16) -> None:
        """The RTS pass over the whole stored run, from its last sample to its first."""
        if self.added != self.n:
            raise ValueError(f"the store holds {self.added} of {self.n} samples")
        x_s = np.empty(N_STATE)
        P_s = np.empty((N_STATE, N_STATE))
        size = max(1, int(chunk_samples))
        for a in range(((self.n - 1) // size) * size, -1, -size):
            b = min(self.n, a + size)
            rec = self._read(self._forward, FORWARD_ROW, a, min(self.n, b + 1))  # and the row after
            m = b - a
            P = np.empty((m, N_STATE, N_STATE))
            P[:, _IU[0], _IU[1]] = rec[:m, N_STATE:N_STATE + _IU[0].shape[0]]
            out = np.empty((m, SMOOTHED_ROW))
            out_x, out_sigma = np.empty((m, N_STATE)), np.empty((m, 9))
            run_rts(rec[:, FORWARD_ROW - 3:], rec[:m, :N_STATE], P, rec[:, FORWARD_ROW - 5:FORWARD_ROW - 3],
                    self.params, self.calibrate, self.world_axes, x_s, P_s, out_x, out_sigma)
            out[:, :N_STATE] = out_x
            out[:, N_STATE:] = out_sigma
            self._smoothed.seek(8 * SMOOTHED_ROW * a)
            self._write(out, self._smoothed)
        self._forward.close()  # its 560 bytes per sample are not needed any more
        self.done = True

    def rows(self, a: int, forward: EkfResult) -> EkfResult:
        """The smoothed rows a … a + len(forward) − 1, on the forward rows' samples (after backward)."""
        if not self.done:
            raise ValueError("the backward pass has not run")
        rec = self._read(self._smoothed, SMOOTHED_ROW, a, a + len(forward))
        return smoothed_result(forward, rec[:, :N_STATE], rec[:, N_STATE:])
