"""attlog compare: hand-computed cases and the BROAD metric definition."""
from __future__ import annotations

import numpy as np
import pytest

from attlog.compare import compare_tracks, to_ned
from attlog.conventions import Q_ENU_NED
from attlog.geometry.euler import euler_to_quat
from attlog.geometry.quaternion import quat_multiply
from attlog.types import AttitudeTrack


def _track(t, euler_deg, world="ned", source="x"):
    return AttitudeTrack(t, euler_to_quat(np.radians(euler_deg)), source, world)


def test_hand_case_constant_yaw_and_roll_offsets():
    t = np.linspace(0, 10, 101)
    ref_e = np.column_stack([np.zeros_like(t), np.zeros_like(t), 10 * t])
    est_e = ref_e + [0.0, 0.0, 3.0]  # 3° heading error everywhere
    c = compare_tracks(_track(t, est_e), _track(t, ref_e))
    assert c.stats["total"].rmse == pytest.approx(3.0, abs=1e-9)
    assert c.stats["heading"].rmse == pytest.approx(3.0, abs=1e-9)
    assert c.stats["inclination"].max == pytest.approx(0.0, abs=1e-6)
    # a roll error on a level vehicle is pure inclination
    c = compare_tracks(_track(t, ref_e + [4.0, 0, 0]), _track(t, ref_e))
    assert c.stats["inclination"].rmse == pytest.approx(4.0, abs=1e-9)
    assert c.stats["heading"].max == pytest.approx(0.0, abs=1e-6)


def test_heading_alignment_removes_a_constant_yaw():
    t = np.linspace(0, 10, 101)
    ref_e = np.column_stack([5 * np.sin(t), 3 * np.cos(t), 20 * t])
    est = _track(t, ref_e)
    ref = AttitudeTrack(t, quat_multiply(euler_to_quat(np.radians([0, 0, 37.0])), est.q_nb), "ref")
    c = compare_tracks(est, ref, align_heading=True)
    assert c.heading_offset_deg == pytest.approx(-37.0, abs=1e-6)
    assert c.stats["total"].max < 1e-6


def test_time_offset_search_finds_the_lag():
    t = np.arange(0, 20, 0.01)
    yaw = 30 * np.sin(0.7 * t)
    est = _track(t, np.column_stack([0 * t, 0 * t, yaw]))
    ref_t = t + 0.25  # the reference clock runs 0.25 s ahead
    ref = _track(ref_t, np.column_stack([0 * t, 0 * t, yaw]))
    c = compare_tracks(est, ref, max_time_offset_s=1.0)
    assert c.time_offset_s == pytest.approx(0.25, abs=0.005)
    assert c.stats["total"].rmse < 0.05


def test_enu_reference_is_converted_and_matches_broad_metric():
    # BROAD: q_err = q_est ⊗ q_ref*, both sensor→ENU; attlog brings both to NED first, which
    # leaves the total error unchanged and keeps heading/inclination split about the vertical
    t = np.linspace(0, 5, 51)
    e = np.column_stack([10 * t, 2 * t, -30 + 5 * t])
    est_ned = _track(t, e)
    ref_enu = AttitudeTrack(t, quat_multiply(Q_ENU_NED, est_ned.q_nb), "ref", "enu")
    c = compare_tracks(est_ned, ref_enu)
    assert c.stats["total"].max < 1e-6
    back = to_ned(ref_enu)
    np.testing.assert_allclose(np.abs(np.sum(back.q_nb * est_ned.q_nb, axis=1)), 1.0, atol=1e-12)


def test_mask_selects_rows():
    t = np.linspace(0, 10, 101)
    ref_e = np.zeros((101, 3))
    est_e = ref_e.copy()
    est_e[50:, 2] = 10.0
    mask = t < 4.99
    c = compare_tracks(_track(t, est_e), _track(t, ref_e), mask=mask)
    assert c.stats["total"].max == pytest.approx(0.0, abs=1e-6)
    assert int(c.scored.sum()) == int(mask.sum())


def test_cli_compare_on_a_simulated_run(tmp_path):
    import json

    from typer.testing import CliRunner

    from attlog.cli import app

    runner = CliRunner()
    log, truth, out = tmp_path / "f.csv", tmp_path / "t.csv", tmp_path / "o.csv"
    assert runner.invoke(app, ["simulate", "-o", str(log), "--truth", str(truth), "--duration", "60"]).exit_code == 0
    assert runner.invoke(app, ["run", str(log), "-o", str(out), "--no-plots"]).exit_code == 0
    res = runner.invoke(app, ["compare", str(out), str(truth), "--json", "--mask", "25:60", "--plots", str(tmp_path)])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert 0 < d["total"]["rmse"] < 2.0
    assert d["rows_scored"] == 3501
    assert (tmp_path / "o_errors.png").read_bytes()[:4] == b"\x89PNG"
    bad = runner.invoke(app, ["compare", str(out), str(truth), "--mask", "5-9"])
    assert bad.exit_code == 2
