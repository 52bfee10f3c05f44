"""A magnet near the sensor for 20 s: the decoupled measurement keeps the tilt
and, by its field checks, the heading; the paper's measurement, with no checks, follows the
magnet in heading."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from attlog.estimation.config import EkfConfig
from attlog.estimation.presets import preset_config
from attlog.geometry.quaternion import quat_slerp
from attlog.metrics import attitude_errors_deg
from attlog.pipeline import estimate
from attlog.simulation import DEFAULT_DECLINATION_DEG
from attlog.types import MagSamples


@pytest.fixture(scope="module")
def flights(simulated):
    clean = simulated("paper-flight", duration=300.0, seed=9)
    m = clean.log.mag.m_b.copy()
    t = clean.log.mag.t
    near = (t > 60.0) & (t < 80.0)  # during manoeuvres
    # a magnet fixed in the world near the flight path: a 15 µT field along a fixed world
    # direction, seen in the body through the true attitude (it bends field norm and dip)
    from attlog.geometry.quaternion import quat_conj, quat_rotate

    q_true = quat_slerp(t, clean.truth.t, clean.truth.q_nb)
    extra_n = np.array([10.0, -8.0, 8.0])
    m[near] += quat_rotate(quat_conj(q_true[near]), np.broadcast_to(extra_n, (int(near.sum()), 3)))
    disturbed = replace(clean.log, mag=MagSamples(t, m))
    return clean, disturbed, near


def _tilt(est, truth):
    r = est.ekf.result
    _, head, incl = attitude_errors_deg(r.q_nb, quat_slerp(r.t, truth.t, truth.q_nb))
    return r.t, incl, head


def test_decoupled_tilt_stays_within_1deg_of_the_undisturbed_run(flights):
    clean, disturbed, near = flights
    cfg = EkfConfig(declination_deg=DEFAULT_DECLINATION_DEG)
    t, tilt_clean, _ = _tilt(estimate(clean.log, cfg), clean.truth)
    _, tilt_dist, head_dist = _tilt(estimate(disturbed, cfg), clean.truth)
    assert np.max(np.abs(tilt_dist - tilt_clean)) < 1.0
    # and the disturbance was detected: the heading stayed usable
    window = (t > 60) & (t < 100)
    assert np.sqrt(np.mean(head_dist[window] ** 2)) < 3.0


def test_paper_model_heading_follows_the_magnet(flights):
    clean, disturbed, near = flights
    cfg = preset_config("paper").updated(declination_deg=DEFAULT_DECLINATION_DEG)
    t, _, _ = _tilt(estimate(clean.log, cfg), clean.truth)
    _, _, head_paper = _tilt(estimate(disturbed, cfg), clean.truth)
    _, _, head_default = _tilt(estimate(disturbed, EkfConfig(declination_deg=DEFAULT_DECLINATION_DEG)), clean.truth)
    window = (t > 60) & (t < 100)
    rms = lambda e: float(np.sqrt(np.mean(e[window] ** 2)))  # noqa: E731
    assert rms(head_paper) > 2.0 * rms(head_default)
