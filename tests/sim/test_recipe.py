"""A run records its recipe and runs again bit for bit (issue #15.1): ``rerun``,
``rcmarm rerun DIR``, the summary's fields, the controller written as data, a changed model
refused."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

import rcmarm
from rcmarm.cli import main
from rcmarm.control import ResolvedRates, ResolvedRatesParams, TaskPriority, make_controller
from rcmarm.control.tasks import Posture
from rcmarm.sim import simulate
from rcmarm.sim.recipe import (
    RerunError,
    build_controller,
    compare_results,
    controller_spec,
    rerun,
)

CLI = [sys.executable, "-m", "rcmarm.cli"]


def _offset(robot, dp, drot=None):
    X = robot.pose(robot.home, robot.arm.eef_frame).copy()
    X[:3, 3] += dp
    if drot is not None:
        from rcmarm.kinematics.so3 import rpy_to_matrix

        X[:3, :3] = rpy_to_matrix(drot) @ X[:3, :3]
    return X


CASES = {
    "arm_v1 spherical": ("arm_v1", "spherical", {}, dict(log_every=1)),
    "arm_v1 cartesian5 servo": ("arm_v1", "cartesian5", {"v_max": 0.03},
                                dict(servo_tau=0.01, log_every=3)),
    "psm classic full sns": ("dvrk_psm_classic", "full", {}, dict(max_time=2.0)),
    "psm classic jaw": ("dvrk_psm_classic", "spherical", {}, dict(max_time=1.0, jaw=0.3)),
    "psm si spherical pinv": ("dvrk_psm_si", "spherical", {"solver": "pinv"},
                               dict(max_time=1.0)),
    "ecm spherical": ("dvrk_ecm_classic", "spherical", {}, dict(max_time=2.0)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_rerun_reproduces_a_saved_run_bit_for_bit(case, tmp_path):
    import warnings

    name, mode, opts, kw = CASES[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = rcmarm.load_robot(name)
        solver = opts.pop("solver", "dls")
        ctrl = make_controller(mode, ResolvedRatesParams(**opts), solver=solver, robot=robot)
        res = simulate(robot, None, _offset(robot, [0.004, -0.003, 0.002], [0.05, 0.0, 0.0]),
                       controller=ctrl, **kw)
        res.save(tmp_path / "run")
        again = rerun(tmp_path / "run")
    assert compare_results(res, again) == {}
    assert again.status == res.status and again.steps == res.steps
    # what the summary records
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    rec = s["recipe"]
    assert rec["model"]["model"] == name and all(len(h) == 64 for h in
                                                 rec["model"]["files"].values())
    assert rec["controller"]["params"] == ctrl.params.as_dict()
    assert rec["q0"] == list(robot.home)
    np.testing.assert_array_equal(rec["target"][0], res.target[0])
    assert rec["servo_tau"] == kw.get("servo_tau") and rec["log_every"] == kw.get("log_every",
                                                                                    1)
    assert rec["jaw"] == kw.get("jaw")
    assert set(rec["versions"]) >= {"rcmarm", "numpy", "python"}
    assert rec["versions"]["rcmarm"] == rcmarm.__version__


def test_every_controller_part_round_trips_as_data():
    robot = rcmarm.load_robot()
    ctrls = [ResolvedRates("cartesian5", ResolvedRatesParams(p_eps=3e-5, n_t=20)),
             TaskPriority.from_spec("rcm:gain=20,pose,posture:gain=2", algorithm="robust"),
             TaskPriority.from_spec({"algorithm": "hqp", "options": {"regularization": 1e-8},
                                     "tasks": [{"type": "rcm"}, {"type": "pose"}]}),
             TaskPriority([*TaskPriority().tasks[:2], Posture(q_ref=robot.home * 0.5,
                                                              name="half")])]
    for c in ctrls:
        spec = controller_spec(c)
        assert spec is not None, c
        json.dumps(spec)  # plain JSON
        b = build_controller(json.loads(json.dumps(spec)))
        assert repr(b) == repr(c) and controller_spec(b) == spec


def test_a_user_defined_part_is_not_recorded_and_rerun_says_so(tmp_path):
    from rcmarm.control.solvers import PseudoInverse

    class MySolver(PseudoInverse):
        name = "mine"

    robot = rcmarm.load_robot()
    ctrl = ResolvedRates("spherical", solver=MySolver(), backend="reference")
    assert controller_spec(ctrl) is None
    res = simulate(robot, None, _offset(robot, [0.003, 0, 0]), controller=ctrl)
    res.save(tmp_path / "run")
    with pytest.raises(RerunError, match="controller was not recorded"):
        rerun(tmp_path / "run")


def test_cli_rerun_identical_and_a_changed_model_refused(tmp_path, capsys):
    src = rcmarm.model.bundled_model_path("arm_v1").parent
    model = tmp_path / "model"
    shutil.copytree(src, model)
    toml = model / "arm_v1.toml"
    out = tmp_path / "run"
    assert main(["simulate", str(toml), "--offset", "0.005", "0", "-0.005", "--out", str(out),
                 "--no-plots", "--mode", "full", "--servo-tau", "0.005"]) == 0
    capsys.readouterr()
    assert main(["rerun", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["identical"] and d["differences"] == {}
    assert main(["rerun", str(out), "--out", str(tmp_path / "again")]) == 0
    assert "identical bit for bit" in capsys.readouterr().out
    np.testing.assert_array_equal(np.load(out / "run.npz")["q"],
                                  np.load(tmp_path / "again" / "run.npz")["q"])
    # the model is edited after the run: refused, naming the file
    urdf = model / "arm_v1.urdf"
    urdf.write_text(urdf.read_text().replace("<robot", "<!-- edited -->\n<robot", 1))
    assert main(["rerun", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rcmarm: error: ") and "changed since the run" in err
    assert "arm_v1.urdf" in err


def test_cli_rerun_of_a_run_without_recipe(tmp_path, capsys):
    robot = rcmarm.load_robot()
    res = simulate(robot, None, _offset(robot, [0.003, 0, 0]))
    res.save(tmp_path / "run")
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    del s["recipe"]
    (tmp_path / "run" / "summary.json").write_text(json.dumps(s))
    assert main(["rerun", str(tmp_path / "run")]) == 2
    assert "no recipe" in capsys.readouterr().err


def test_cli_rerun_subprocess_exit_codes(tmp_path):
    out = tmp_path / "run"
    subprocess.run([*CLI, "simulate", "--offset", "0.004", "0", "0", "--out", str(out),
                    "--no-plots"], check=True, capture_output=True, timeout=120)
    p = subprocess.run([*CLI, "rerun", str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.startswith("reproduced:"), p.stderr
    # a saved log that was altered is reported as different (exit 1)
    z = dict(np.load(out / "run.npz"))
    z["q"][-1, 0] += 1e-12
    np.savez_compressed(out / "run.npz", **z)
    p = subprocess.run([*CLI, "rerun", str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and "differs: q" in p.stdout, p.stdout + p.stderr


@pytest.mark.parametrize("plant", [None, "mujoco"])
def test_rerun_of_a_run_with_sensor_noise_and_latency(tmp_path, plant):
    if plant == "mujoco":
        pytest.importorskip("mujoco")
    robot = rcmarm.load_robot()
    X = _offset(robot, [0.004, 0.0, -0.002])
    res = simulate(robot, None, X, mode="spherical", plant=plant, noise=2e-5, latency=2,
                   seed=7, max_time=0.3)
    assert res.plant_series  # q_des, q_true, true_position_error (and MuJoCo's own)
    res.save(tmp_path / "run")
    rec = json.loads((tmp_path / "run" / "summary.json").read_text())["recipe"]
    assert (rec["plant"], rec["noise"], rec["latency"], rec["seed"]) == (plant, 2e-5, 2, 7)
    back = rcmarm.sim.SimResult.load(tmp_path / "run")
    assert compare_results(res, back) == {} and back.plant == res.plant
    assert compare_results(res, rerun(tmp_path / "run")) == {}
    other = simulate(robot, None, X, mode="spherical", plant=plant, noise=2e-5, latency=2,
                     seed=8, max_time=0.3)
    assert compare_results(res, other)  # another seed: another run (the check can fail)


def test_a_plant_given_as_an_object_is_not_rerun(tmp_path):
    from rcmarm.sim.plant import KinematicPlant

    robot = rcmarm.load_robot()
    res = simulate(robot, None, _offset(robot, [0.003, 0, 0]), plant=KinematicPlant(),
                   max_time=0.2)
    res.save(tmp_path / "run")
    with pytest.raises(RerunError, match="plant was an object"):
        rerun(tmp_path / "run")
