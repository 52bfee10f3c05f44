"""The world frame of a log's reference attitude, told by gravity: never guessed silently.

A reference quaternion rotates body vectors into its world. At rest the accelerometer's
−f/‖f‖ is the body's "down", which the reference must rotate to +z in NED and to −z in ENU:
the samples say which world the reference is in. A reader's guess (the BROAD preset for the
bare schema header) gives way to what the data show; a frame the file declares (a mapping,
a `# reference_world:` line) is kept, with a warning when the data contradict it.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..geometry.quaternion import quat_rotate
from ..types import AttitudeTrack, ImuLog

#: Mean world z of the rotated body "down" beyond which the frame is told (+1 NED, −1 ENU).
TELL_Z = 0.9
#: Samples within this share of g count as at rest for the test.
CALM_TOL = 0.05
MIN_CALM = 20


def down_in_reference_world(log: ImuLog) -> float | None:
    """Mean z of the body's down direction (−f/‖f‖ at rest) rotated by the reference into its
    world, over the IMU samples nearest each reference sample; None when too few are at rest."""
    ref = log.reference
    if ref is None or len(ref) < MIN_CALM:
        return None
    imu = log.imu
    i = np.clip(np.searchsorted(imu.t, ref.t), 0, len(imu) - 1)
    f = imu.f_b[i]
    n = np.linalg.norm(f, axis=1)
    ok = np.isfinite(n) & np.all(np.isfinite(ref.q_nb), axis=1) & (np.abs(ref.t - imu.t[i]) < 0.05)
    if np.count_nonzero(ok) < MIN_CALM:
        return None
    g = float(np.median(n[ok]))
    calm = ok & (np.abs(n - g) < CALM_TOL * g)
    if np.count_nonzero(calm) < MIN_CALM:
        return None
    down_b = -f[calm] / n[calm, None]
    return float(np.mean(quat_rotate(ref.q_nb[calm], down_b)[:, 2]))


def told_world(z: float | None) -> str | None:
    """"ned" when the rotated down is +z, "enu" when it is −z, None when the data cannot tell."""
    if z is None:
        return None
    return "ned" if z > TELL_Z else "enu" if z < -TELL_Z else None


def check_reference_world(log: ImuLog) -> ImuLog:
    """The log with its reference in the world its samples show (module docstring); a note in
    meta.extra["warnings"] when the reader's guess was changed or a declared frame is contradicted."""
    ref = log.reference
    if ref is None:
        return log
    world = told_world(down_in_reference_world(log))
    if world is None or world == ref.world:
        return log
    comments = log.meta.extra.get("comments") or {}
    declared = "mapping" in comments or "reference_world" in comments or log.meta.extra.get("mapping") == "given"
    extra = dict(log.meta.extra)
    if declared:
        note = (f"the reference quaternions are declared body→{ref.world.upper()}, but at rest they turn the "
                f"accelerometer's down to {'+z (NED)' if world == 'ned' else '−z (ENU)'}: check the file's "
                "reference_world")
        extra["warnings"] = [*extra.get("warnings", []), note]
        extra["assumptions"] = [*extra.get("assumptions", []), note]  # printed even under -q
        return replace(log, meta=replace(log.meta, extra=extra))
    extra["reference_world"] = world
    note = (f"reference quaternions read as body→{world.upper()} (at rest they turn the accelerometer's "
            f"down to {'+z' if world == 'ned' else '−z'}); a '# reference_world:' line in the file says it instead")
    extra["warnings"] = [*extra.get("warnings", []), note]
    extra["assumptions"] = [*extra.get("assumptions", []), note]
    return replace(log, reference=AttitudeTrack(ref.t, ref.q_nb, ref.source, world),
                   meta=replace(log.meta, extra=extra))
