"""The accel+mag measurement models of the EKF, by name (docs/ekf.md §Two measurement models).

Each model (`MeasurementModel`, in `MODELS`) has the integer code the compiled loop dispatches
on (`_ekf_kernel.ekf_loop`: one branch per code) and the function that prepares its
per-IMU-sample kernel inputs from the accel+mag measurement stream (measurements.py): the
Wahba quaternion, the body field direction and the MC_* code of each IMU sample. A new model
is an entry here and its branch in the kernel.

The MC_* bits are the interface between that preparation and the kernel.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from ..errors import ConfigError
from .measurements import AccelMagMeasurements, update_instants

# Bits of the per-IMU-sample measurement code handed to the kernel.
MC_TILT = 1  # a measurement instant for the tilt (the kernel gates the accelerometer itself)
MC_HEADING = 2  # a magnetometer direction (the kernel checks its norm and dip against its reference)
MC_INVALID = 8  # a magnetometer sample arrived but no valid accel+mag attitude could be formed
MC_REST = 32  # the body has been at rest for a while: the accelerometer sees gravity alone

# The kernel's code of each model.
QUATERNION = 0  # the paper's: the Wahba quaternion as a whole
DECOUPLED = 1  # tilt from the accelerometer, heading about the vertical from the magnetometer

#: (q, m, code): per IMU sample the Wahba quaternion (n, 4), the unit body field direction and
#: its norm over the start-up norm (n, 4) (NaN where none) and the MC_* bits (n,) int8.
KernelMeasurements = tuple[np.ndarray, np.ndarray, np.ndarray]
#: prepare(t_imu, meas, rest, max_update_hz, next_t_imu, next_t_meas) -> KernelMeasurements
Prepare = Callable[[np.ndarray, Optional[AccelMagMeasurements], Optional[np.ndarray], float,
                    Optional[float], Optional[float]], KernelMeasurements]
#: applied_rows(tilt, heading, tilt_rejected, heading_rejected, disturbed) -> (n, 4) bool
AppliedRows = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class MeasurementModel:
    """One accel+mag measurement model: its kernel code and what the Python side does for it."""

    name: str
    code: int  # the branch of _ekf_kernel.ekf_loop
    prepare: Prepare  # the per-IMU-sample kernel inputs (measurement_inputs)
    applied_rows: AppliedRows  # the rows u0..u3 the kernel applied, from codes and flags (tuning)
    tilt_without_mag: bool  # the tilt is measured at IMU instants when there is no magnetometer
    own_gravity: bool  # the accelerometer gate uses its own start-up reading of g, else gravity_mps2
    raw_accel_only: str | None = None  # why the model needs accel_lowpass_s = 0 (None: it does not)


def _no_magnetometer(n: int, tilt_instants: np.ndarray | None, rest: np.ndarray | None) -> KernelMeasurements:
    """Kernel inputs without accel+mag measurements: the tilt instants (None: none), rest bits."""
    code = np.zeros(n, dtype=np.int8)
    if tilt_instants is not None:
        code[:] = np.where(tilt_instants, MC_TILT, 0)
    if rest is not None:
        code |= np.where(rest, MC_REST, 0).astype(np.int8)
    return np.full((n, 4), np.nan), np.full((n, 4), np.nan), code


def _at_imu_samples(n: int, meas: AccelMagMeasurements, tilt: np.ndarray, valid: np.ndarray,
                    rest: np.ndarray | None, max_update_hz: float, next_t_meas: float | None) -> KernelMeasurements:
    """Kernel inputs from the magnetometer samples: `tilt` (MC_TILT bits) and `valid` per sample;
    at most max_update_hz instants are kept, and the last one wins where several fall in one
    IMU interval."""
    q = np.full((n, 4), np.nan)
    m = np.full((n, 4), np.nan)
    code = np.zeros(n, dtype=np.int8)
    c = tilt | np.where(valid, MC_HEADING, 0)
    c |= np.where(~valid, MC_INVALID, 0)
    keep = update_instants(meas.t, max_update_hz, next_t_meas)
    k = meas.imu_index[keep]  # fancy assignment keeps the last of repeated indices
    c = c[keep]
    if rest is not None:
        c |= np.where(rest[k], MC_REST, 0)
    code[k] = c
    q[k] = meas.q_nb[keep]
    m[k, :3] = meas.m_dir_b[keep]
    m[k, 3] = meas.field_ratio[keep]
    return q, m, code


def quaternion_inputs(t_imu: np.ndarray, meas: AccelMagMeasurements | None, rest: np.ndarray | None,
                      max_update_hz: float, next_t_imu: float | None,
                      next_t_meas: float | None) -> KernelMeasurements:
    """The paper's model: the Wahba quaternion, at the magnetometer samples where it could be
    formed; nothing without a magnetometer."""
    n = t_imu.shape[0]
    if meas is None:
        return _no_magnetometer(n, None, rest)
    return _at_imu_samples(n, meas, np.where(meas.valid, MC_TILT, 0), meas.valid, rest, max_update_hz, next_t_meas)


def decoupled_inputs(t_imu: np.ndarray, meas: AccelMagMeasurements | None, rest: np.ndarray | None,
                     max_update_hz: float, next_t_imu: float | None,
                     next_t_meas: float | None) -> KernelMeasurements:
    """The decoupled model: every magnetometer sample is a tilt instant (the kernel measures the
    tilt from its low-passed specific force) and, with a usable field, a heading one; without a
    magnetometer every IMU sample (thinned to max_update_hz) is a tilt instant."""
    n = t_imu.shape[0]
    if meas is None:
        return _no_magnetometer(n, update_instants(t_imu, max_update_hz, next_t_imu), rest)
    valid = np.all(np.isfinite(meas.m_dir_b), axis=1)
    return _at_imu_samples(n, meas, np.full(valid.shape[0], MC_TILT), valid, rest, max_update_hz, next_t_meas)


def quaternion_rows(tilt: np.ndarray, heading: np.ndarray, tilt_rejected: np.ndarray, heading_rejected: np.ndarray,
                    disturbed: np.ndarray) -> np.ndarray:
    """The paper's model applies all four rows or none."""
    return np.repeat((tilt & heading & ~tilt_rejected & ~heading_rejected)[:, None], 4, axis=1)


def decoupled_rows(tilt: np.ndarray, heading: np.ndarray, tilt_rejected: np.ndarray, heading_rejected: np.ndarray,
                   disturbed: np.ndarray) -> np.ndarray:
    """u0, u1 for the tilt, u2 for the heading (the kernel's dip check sets the disturbed flag
    and drops it), never u3."""
    rows = np.zeros((tilt.shape[0], 4), dtype=bool)
    rows[:, 0] = rows[:, 1] = tilt & ~tilt_rejected
    rows[:, 2] = heading & ~heading_rejected & ~disturbed
    return rows


#: The models by name (EkfConfig.measurement_model).
MODELS: dict[str, MeasurementModel] = {
    "quaternion": MeasurementModel("quaternion", QUATERNION, quaternion_inputs, quaternion_rows,
                                   tilt_without_mag=False, own_gravity=False,
                                   raw_accel_only="the paper's quaternion model measures from the raw sample"),
    "decoupled": MeasurementModel("decoupled", DECOUPLED, decoupled_inputs, decoupled_rows,
                                  tilt_without_mag=True, own_gravity=True),
}


def measurement_model(name: str) -> MeasurementModel:
    """The model called `name` (ConfigError naming the models otherwise, as EkfConfig's)."""
    try:
        return MODELS[name]
    except KeyError:
        raise ConfigError(f"measurement_model must be one of {', '.join(MODELS)}, got {name!r}") from None


def measurement_inputs(t_imu: np.ndarray, meas: AccelMagMeasurements | None, model: str | MeasurementModel,
                       rest: np.ndarray | None = None, max_update_hz: float = np.inf, *,
                       next_t_imu: float | None = None, next_t_meas: float | None = None) -> KernelMeasurements:
    """Per-IMU-sample kernel inputs of a model (its `prepare`): the Wahba quaternion, the body
    field direction and the MC_* code; `rest` marks the IMU samples at rest (MC_REST). At most
    max_update_hz instants are kept (measurements.update_instants); for a chunk of a log,
    next_t_imu and next_t_meas are the times of the IMU sample and of the attached
    magnetometer sample after it (None at the end)."""
    m = model if isinstance(model, MeasurementModel) else measurement_model(model)
    return m.prepare(t_imu, meas, rest, max_update_hz, next_t_imu, next_t_meas)
