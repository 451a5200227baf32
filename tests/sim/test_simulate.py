"""The simulation loop: targets (pose, waypoints, trajectory), servo lag, logs, CLI."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

import rcmarm
from rcmarm.cli import main
from rcmarm.kinematics.so3 import exp_so3
from rcmarm.sim import load_run, save_run, simulate


def _offset(robot, q, dp, frame="Link13"):
    X = robot.pose(q, frame)
    X[:3, 3] += dp
    return X


def test_waypoints_are_reached_in_turn(arm_v1):
    q = arm_v1.home
    wps = [_offset(arm_v1, q, [0.01, 0, 0]), _offset(arm_v1, q, [0.01, 0.01, -0.01]),
           _offset(arm_v1, q, [0, 0, 0])]
    r = simulate(arm_v1, None, wps, mode="spherical")
    assert r.converged
    assert list(np.unique(r.waypoint)) == [0, 1, 2]
    for k in range(3):  # the last sample of each waypoint is within p_eps of it
        last = np.flatnonzero(r.waypoint == k)[-1]
        X_eef = arm_v1.pose(r.q[last], "Link13")
        if k < 2:
            assert np.linalg.norm(X_eef[:3, 3] - wps[k][:3, 3]) < r.params["p_eps"] * 1.01


def test_trajectory_is_tracked(arm_v1):
    X0 = arm_v1.pose(arm_v1.home, "Link13")

    def circle(t):  # 10 mm radius, 4 s period: 16 mm/s, within v_max
        X = X0.copy()
        a = 2 * np.pi * t / 4.0
        X[:3, 3] += 0.01 * np.array([np.cos(a) - 1.0, np.sin(a), 0.0])
        return X

    r = simulate(arm_v1, None, circle, mode="spherical", max_time=4.0)
    assert r.status == "completed"
    s = r.summary()
    # lag of a first-order tracker at rate 1/(n_t dt) = 20/s: ~ v / 20 = 0.8 mm
    assert s["max_tracking_position_error"] < 1.5e-3
    assert np.all(np.isfinite(r.q))
    np.testing.assert_allclose(r.target[100], circle(r.t[100]))


def test_servo_lag_slows_the_arm(arm_v1):
    X = _offset(arm_v1, arm_v1.home, [0.01, -0.01, 0.0])
    fast = simulate(arm_v1, None, X, mode="spherical")
    slow = simulate(arm_v1, None, X, mode="spherical", servo_tau=0.05)
    assert fast.converged and slow.converged
    assert slow.steps > fast.steps


def test_log_files_hold_the_run(arm_v1, tmp_path):
    X = _offset(arm_v1, arm_v1.home, [0.0, 0.01, 0.01])
    r = simulate(arm_v1, None, X, mode="spherical")
    summary = save_run(r, tmp_path / "run")
    assert summary["status"] == "converged" and summary["converged"] is True
    for key in ("steps", "final_position_error", "final_orientation_error", "params", "log"):
        assert key in summary
    with open(summary["log"]) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(r.t)
    assert set(arm_v1.actuated_joint_names) <= set(rows[0])
    np.testing.assert_allclose([float(x["t"]) for x in rows], r.t, rtol=0, atol=0)
    np.testing.assert_allclose([float(x["Joint10"]) for x in rows], r.q[:, 7], rtol=0, atol=0)
    np.testing.assert_allclose([float(x["position_error"]) for x in rows], r.position_error)
    s2, arrays = load_run(tmp_path / "run")
    assert s2 == json.loads((tmp_path / "run" / "summary.json").read_text())
    np.testing.assert_array_equal(arrays["q"], r.q)
    assert not list((tmp_path / "run").glob(".*tmp"))  # no partial files left


def test_load_run_rejects_a_bad_folder(tmp_path):
    with pytest.raises(rcmarm.RcmarmError, match="not found"):
        load_run(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(rcmarm.RcmarmError, match="summary.json"):
        load_run(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "summary.json").write_text("{not json")
    with pytest.raises(rcmarm.RcmarmError, match="malformed"):
        load_run(tmp_path / "bad")


def test_orientation_target(arm_v1):
    X = arm_v1.pose(arm_v1.home, "Link13")
    X[:3, :3] = exp_so3([0.2, -0.1, 0.3]) @ X[:3, :3]
    r = simulate(arm_v1, None, X, mode="spherical")
    assert r.converged and r.final_orientation_error < 1e-3


def test_cli_simulate_json(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "--offset", "0.01", "0", "-0.01", "--mode", "spherical",
               "--out", str(out), "--json", "--no-plots"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["status"] == "converged" and s["converged"] is True
    assert s["final_position_error"] < s["params"]["p_eps"]
    assert set(s["params"]) >= {"dt", "v_max", "w_max", "p_eps", "theta_eps", "n_t", "n_r"}
    with open(s["log"]) as f:
        header = next(csv.reader(f))
    assert header[0] == "t" and "Joint1" in header and "Joint13" in header


def test_cli_simulate_params_flags_and_file(tmp_path, capsys):
    pfile = tmp_path / "p.toml"
    pfile.write_text("v_max = 0.02\nn_t = 20\n")
    rc = main(["simulate", "--offset", "0.01", "0", "0", "--params", str(pfile), "--p-eps",
               "5e-5", "--out", str(tmp_path / "r"), "--json", "--no-plots"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["params"]["v_max"] == 0.02 and s["params"]["n_t"] == 20
    assert s["params"]["p_eps"] == 5e-5 and s["final_position_error"] < 5e-5


@pytest.mark.parametrize("argv, word", [
    (["simulate", "--offset", "0.01", "--out", "X"], "3 numbers"),
    (["simulate", "--target", "nan", "0", "0", "--out", "X"], "NaN"),
    (["simulate", "--out", "X"], "--target or --offset"),
    (["simulate", "--offset", "0", "0", "0", "--mode", "nope"], "invalid choice"),
    (["simulate", "--offset", "0", "0", "0", "--v-max", "-1", "--out", "X"], "v_max"),
    (["simulate", "--offset", "0", "0", "0", "--q0", "1", "2", "--out", "X"], "shape"),
    (["simulate", "--offset", "0", "0", "0", "--params", "/nonexistent.toml"], "not found"),
])
def test_cli_simulate_bad_input(argv, word, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and word in err[0], err


def test_cli_target_at_rcm_is_refused(tmp_path):
    robot = rcmarm.load_robot()
    p = robot.pose(robot.home, "rcm")[:3, 3]
    proc = subprocess.run([sys.executable, "-m", "rcmarm.cli", "simulate", "--target",
                           *map(str, p), "--out", str(tmp_path / "r"), "--no-plots"],
                          capture_output=True, text=True)
    assert proc.returncode == 4  # refused: the documented code (cli.EXIT_REFUSED)
    assert "refused" in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "rcmarm: error: target refused: 0 mm from the RCM point (the clearance is 1 mm)"]
    # the refused run is on disk (one row, nothing moved), and --exit-zero keeps 0
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["status"] == "refused"
    proc = subprocess.run([sys.executable, "-m", "rcmarm.cli", "simulate", "--target",
                           *map(str, p), "--out", str(tmp_path / "r"), "--no-plots",
                           "--exit-zero"], capture_output=True, text=True)
    assert proc.returncode == 0 and "refused" in proc.stderr
