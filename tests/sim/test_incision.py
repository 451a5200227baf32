"""The RCM drift a run reports is the instrument line's distance from the incision point (the
RCM point at the start), not the motion of the named rcm_frame."""

from __future__ import annotations

import warnings

import numpy as np

import rcmarm
from rcmarm.sim import load_run, save_run, simulate


def test_a_true_rcm_run_keeps_the_line_on_the_incision(arm_v1):
    X = arm_v1.pose(arm_v1.home, "Link13")
    X[:3, 3] += [0.02, 0.01, -0.02]
    r = simulate(arm_v1, None, X, mode="full")
    assert r.converged
    assert r.incision_distance.shape == r.t.shape
    assert r.rcm_drift < 1e-5 and r.rcm_frame_drift < 1e-5
    np.testing.assert_allclose(r.incision_distance,
                               arm_v1.incision_distance(r.q, r.rcm[0]), atol=1e-15)


def test_a_mislabelled_rcm_frame_shows_in_the_drift(tmp_path):
    """rcm_frame named on the Cartesian arm (a frame the RCM task holds still although it is not
    the incision): the frame does not move, the instrument line sweeps away from it."""
    src = rcmarm.model.bundled_model_path()
    p = tmp_path / "arm.toml"
    p.write_text(src.read_text().replace('rcm_frame = "rcm"', 'rcm_frame = "Link5"').replace(
        'urdf = "', f'urdf = "{src.parent}/'))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = rcmarm.load_robot(p)
    assert any("from the instrument line" in str(w.message) for w in caught)
    X = robot.pose(robot.home, "Link13")
    X[:3, 3] += [0.03, 0.02, -0.02]
    r = simulate(robot, None, X, mode="full", max_time=3.0)
    assert r.rcm_frame_drift < 1e-5  # what the named frame says
    assert r.rcm_drift > 1e-3  # what the port sees


def test_the_log_keeps_the_incision_distance(arm_v1, tmp_path):
    X = arm_v1.pose(arm_v1.home, "Link13")
    X[:3, 3] += [0.01, 0.0, 0.0]
    r = simulate(arm_v1, None, X, mode="spherical")
    save_run(r, tmp_path)
    _, arrays = load_run(tmp_path)
    np.testing.assert_array_equal(arrays["incision_distance"], r.incision_distance)
    header = (tmp_path / "log.csv").read_text().splitlines()[0].split(",")
    assert "incision_distance" in header
