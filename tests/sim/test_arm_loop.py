"""The one arm loop (issue #20, point 7): ``simulate``, the scene run, the viewer and
``Arm`` run on :class:`rcmarm.sim.loop.ArmLoop`, end a reach by one rule
(:class:`~rcmarm.sim.loop.ReachRule`), and only the plant moves q; a scene run's folder is
written and read by the run writer and reader of single-arm runs."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from helpers import ScriptedController, manual_arm, run_move, wait_for
from rcmarm.control import ResolvedRatesParams
from rcmarm.scene import Scene, load_scene_run, save_scene_run, simulate_scene
from rcmarm.sim import KinematicPlant, load_run, simulate
from rcmarm.sim.loop import REACH_STATUSES, ArmLoop, ReachRule, advance_all, reach_done
from rcmarm.sim.plant import Plant

SRC = Path(rcmarm.__file__).resolve().parent


def _goal(robot, dp=(0.004, -0.003, 0.002)):
    X = robot.pose(robot.home, robot.arm.eef_frame)
    X[:3, 3] += dp
    return X


def _scene_of(robot, controller=None):
    scene = Scene.from_arms([("a", robot, np.eye(4))])
    if controller is not None:
        scene.arms[0].controller = controller
    return scene


def _viewer_status(robot, controller, X):
    pytest.importorskip("viser")
    from rcmarm.viz.viewer import Viewer

    with Viewer(robot, port=0, controller=controller, control_rate=20000.0) as v:
        v.set_target(X)
        assert wait_for(lambda: not v.tracking, timeout=60.0)
        return v.readout().status, v.readout().message


# ---------------------------------------------------------------- one done rule
def test_the_entry_points_share_one_done_rule_for_a_blocked_reach(arm_v1):
    """A reach blocked by a joint at its limit (a controller whose steps never move, Joint7
    blocked): every entry point says ``stalled``, naming the joint, after the stall window.
    Before: the scene ran to max_time, the arm's move failed 2 s later without a cause, the
    viewer stopped at the first blocked step."""
    X = _goal(arm_v1)
    blocked = {"status": "limited", "sigma": 0.1, "blocked": ("Joint7",), "blocked_at": -2}
    r = simulate(arm_v1, None, X, controller=ScriptedController(**blocked), max_time=3.0)
    assert (r.status, r.steps) == ("stalled", 500) and "blocked by Joint7" in r.reason
    sr = simulate_scene(_scene_of(arm_v1, ScriptedController(**blocked)), {"a": X},
                        max_time=3.0)
    assert sr.status == {"a": "stalled"} and sr.steps == 500 + 1  # (its first step is 1)
    arm = manual_arm(arm_v1, controller=ScriptedController(**blocked), settle_time=5.0)
    try:
        h = arm.move_cp(X)
        run_move(arm, h)
        assert h.status == "failed" and "stalled" in h.reason and "Joint7" in h.reason, h
        # it failed after the stall window of the settling, not at the end of settle_time
        assert (arm._tick - h.duration * arm.rate) < 0.6 * arm.rate
    finally:
        arm.stop()
    status, message = _viewer_status(arm_v1, ScriptedController(**blocked), X)
    assert status == "stalled" and "blocked by Joint7" in message


def test_the_entry_points_share_one_done_rule_for_a_reach_that_converges(arm_v1):
    """A reach the default controllers make: converged everywhere, within p_eps and
    theta_eps (the rule's converged test); the scene's trajectory is simulate's."""
    X = _goal(arm_v1)
    scene = _scene_of(arm_v1)
    ctrl = scene.arms[0].controller  # the scene arm's task-priority stack
    r = simulate(arm_v1, None, X, controller=ctrl, max_time=3.0)
    assert r.status == "converged"
    prm = ctrl.params
    assert r.final_position_error <= prm.p_eps and r.final_orientation_error <= prm.theta_eps
    sr = simulate_scene(scene, {"a": X}, max_time=3.0)
    assert sr.status == {"a": "converged"}
    # the scene applies the converged step (one row more): the same trajectory up to it
    assert sr.steps == r.steps + 1
    np.testing.assert_array_equal(sr.q["a"][:len(r.q)], r.q)
    arm = manual_arm(arm_v1)
    try:
        h = arm.move_cp(X)
        run_move(arm, h)
        assert h.status == "done"
        e = np.linalg.norm(arm.measured_cp()[:3, 3] - X[:3, 3])
        assert e <= prm.p_eps
    finally:
        arm.stop()
    status, _ = _viewer_status(arm_v1, rcmarm.control.make_controller("spherical",
                                                                      robot=arm_v1), X)
    assert status == "converged"


@pytest.mark.parametrize("status, sigma, blocked, expect", [
    ("limited", 0.1, ("Joint7",), "stalled"),
    ("limited", 5e-4, (), "singular"),
    ("moving", 0.1, (), "no_progress"),
])
def test_reach_done_is_simulates_rule(arm_v1, status, sigma, blocked, expect):
    """reach_done over a run's steps gives the status simulate reports, at its last step."""
    ctrl = ScriptedController(status, sigma, blocked, -2)
    r = simulate(arm_v1, None, _goal(arm_v1), controller=ctrl, max_time=2.0)
    ctrl.reset(arm_v1)
    steps = [ctrl.step(arm_v1, arm_v1.home, None) for _ in range(r.steps + 1)]
    got = reach_done(steps, ctrl.params, stall_window=0.5)
    assert got is not None and got[:2] == (r.status, r.reason) and got[0] == expect
    assert got[2] == r.steps
    assert expect in REACH_STATUSES


def test_the_rule_converges_only_within_the_tolerances(arm_v1):
    """A step that says converged 2 p_eps from the target is no verdict; within, it is."""
    prm = ResolvedRatesParams()
    far = ScriptedController("converged", 0.1)
    st = far.step(arm_v1, arm_v1.home, None)
    rule = ReachRule(prm, rcmarm.control.controller.Controls())
    assert rule.check(0, st) is None  # 1 cm from the target
    near = dataclasses.replace(st, position_error=0.5 * prm.p_eps)
    assert rule.check(1, near) == "converged"
    late = ReachRule(prm, rcmarm.control.controller.Controls(), steps_max=3)
    assert [late.check(k, st) for k in range(4)] == [None, None, None, "max_time"]


# ---------------------------------------------------------------- the plant moves q
class _Counting(KinematicPlant):
    """The kinematic plant, counting its periods."""

    def __init__(self):
        super().__init__()
        self.periods = 0

    def advance(self, dt):
        self.periods += 1
        super().advance(dt)

    def servo(self, q_des, qd_des, dt):
        self.periods += 1
        return super().servo(q_des, qd_des, dt)


class _Frozen(KinematicPlant):
    """A plant whose joints never move: the loop must report the arm where it is."""

    name = "frozen"
    exact = False

    def servo(self, q_des, qd_des, dt):
        self.write(q_des, qd_des)
        return self.read().q

    def advance(self, dt):
        pass


def test_only_the_plant_moves_q(arm_v1):
    """A plant that never moves: simulate reports the arm at q0 (its log, every row), the
    scene and the loop likewise; with the counting plant every period is the plant's. Before,
    simulate and the scene moved q themselves (q = step.q), whatever the plant."""
    X = _goal(arm_v1)
    r = simulate(arm_v1, None, X, plant=_Frozen(), max_time=1.0)
    assert r.status == "no_progress", r.reason
    np.testing.assert_array_equal(r.q, np.broadcast_to(arm_v1.home, r.q.shape))
    assert np.abs(r.plant_series["q_des"] - arm_v1.home).max() > 1e-4  # it was commanded
    sr = simulate_scene(_scene_of(arm_v1), {"a": X}, max_time=0.05,
                        plants={"a": _Frozen()})
    np.testing.assert_array_equal(sr.q["a"], np.broadcast_to(arm_v1.home, sr.q["a"].shape))
    counting = _Counting()
    r = simulate(arm_v1, None, X, plant=counting, max_time=3.0)
    assert r.status == "converged" and counting.periods == r.steps


def _step_names(tree: ast.AST) -> set[str]:
    """Names bound to a controller step's result: ``st = ctrl.step(...)`` / ``step(...)``,
    or ``for st in steps`` / ``enumerate(steps)``."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            f = node.value.func
            if (isinstance(f, ast.Attribute) and f.attr == "step") or \
                    (isinstance(f, ast.Name) and f.id == "step"):
                out |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        if isinstance(node, ast.For) and "steps" in ast.unparse(node.iter):
            out |= {n.id for n in ast.walk(node.target) if isinstance(n, ast.Name)}
    return out


@pytest.mark.parametrize("path", ["sim/simulate.py", "scene/run.py", "viz/viewer.py",
                                  "drive/arm.py"])
def test_no_loop_writes_q_from_a_step(path):
    """The loops' source: no ``q = st.q`` / ``self._q = step.q`` / ``Q[i] = st.q`` with
    ``st`` a controller step's result (a loop moving q itself, beside the plant: simulate,
    the scene run and the viewer did) and no servo integrator (``math.exp``: simulate's)."""
    tree = ast.parse((SRC / path).read_text(encoding="utf-8"))
    steps = _step_names(tree)
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Attribute) \
                and node.value.attr == "q" and isinstance(node.value.value, ast.Name) \
                and node.value.value.id in steps:
            bad.append(f"line {node.lineno}: {ast.unparse(node)}")
        if isinstance(node, ast.Call) and ast.unparse(node.func) in ("math.exp", "np.exp"):
            bad.append(f"line {node.lineno}: {ast.unparse(node)}")
    assert not bad, f"{path}: " + "; ".join(bad)


def test_a_shared_plant_advances_once_per_period(arm_v1):
    """Two arms' views of one plant (the ``group`` a multi-arm physics plant gives): every
    set-point is written, then the group advances once, then each arm is read."""

    class Group:
        def __init__(self):
            self.periods = 0
            self.views = []

        def advance(self, dt):
            self.periods += 1
            for v in self.views:
                v.advance(dt)

    group = Group()

    class View(KinematicPlant):
        def __init__(self):
            super().__init__()
            self.group = group
            group.views.append(self)

    a, b = View(), View()
    T_b = np.eye(4)
    T_b[0, 3] = 1.0
    scene = Scene.from_arms([("a", arm_v1, np.eye(4)), ("b", arm_v1, T_b)])
    X = _goal(arm_v1)
    sr = simulate_scene(scene, {"a": X, "b": T_b @ X}, max_time=0.02, plants={"a": a, "b": b})
    assert sr.status == {"a": "max_time", "b": "max_time"}
    assert group.periods == sr.steps == 20
    loops = [ArmLoop(arm_v1, rcmarm.control.make_controller("spherical", robot=arm_v1),
                     KinematicPlant()) for _ in range(2)]
    for lp in loops:
        lp.start(arm_v1.home)
        st = lp.control(_goal(arm_v1))
        lp.write(lp.setpoint(st.q), st.qd)
    advance_all(loops)
    for lp in loops:
        assert lp.k == 1 and np.array_equal(lp.q, lp.q_des)
    assert isinstance(loops[0].plant, Plant)


# ---------------------------------------------------------------- one run writer
def test_a_scene_run_is_read_by_the_run_reader(arm_v1, tmp_path):
    """save_scene_run writes through the run writer (a folder as a unit, its marker) and
    load_run, the reader of single-arm runs, reads it back (kind="scene-run"); before, the
    scene had its own writer (a claimed folder, files written in place)."""
    scene = _scene_of(arm_v1)
    sr = simulate_scene(scene, {"a": _goal(arm_v1)}, max_time=0.05)
    save_scene_run(scene, sr, tmp_path / "scene", plots=False)
    summary, arrays = load_run(tmp_path / "scene", kind="scene-run")
    assert summary["status"] == sr.status and summary["steps"] == sr.steps
    np.testing.assert_array_equal(arrays["q_a"], sr.q["a"])
    np.testing.assert_array_equal(arrays["t"], sr.t)
    assert (tmp_path / "scene" / "rcmarm.json").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no stage left
    back = load_scene_run(tmp_path / "scene")
    np.testing.assert_array_equal(back.q["a"], sr.q["a"])
    # a single-arm run and a scene run are of different kinds: neither replaces the other
    r = simulate(arm_v1, None, _goal(arm_v1), max_time=0.05)
    with pytest.raises(rcmarm.OutputFolderError):
        r.save(tmp_path / "scene")
    r.save(tmp_path / "run")
    with pytest.raises(rcmarm.RcmarmError, match="scene_run.npz missing"):
        load_run(tmp_path / "run", kind="scene-run")


def test_the_sim_modules_import_no_cycle():
    """log (the files) < result (SimResult, its recorder, its reader) < simulate < recipe:
    log.py imports neither result nor simulate at run time (it knows SimResult as a type
    only), result neither simulate nor recipe, simulate not recipe (the cycle sim/log ↔
    recipe ↔ simulate)."""
    from test_layering import _runtime_imports

    def imports(name):
        return {m for _, m, _ in _runtime_imports(SRC / "sim" / f"{name}.py")}

    assert not {"rcmarm.sim.result", "rcmarm.sim.simulate", "rcmarm.sim.recipe"} & imports("log")
    assert not {"rcmarm.sim.simulate", "rcmarm.sim.recipe", "rcmarm.sim.loop"} & imports("result")
    assert "rcmarm.sim.recipe" not in imports("simulate")
    assert not {"rcmarm.sim.simulate", "rcmarm.sim.result"} & imports("loop")
