"""simulate under hostile input (issue #9, points 4 and 7): bounded memory and step counts,
decimated logs, extreme parameters and targets, start configurations outside the limits,
malformed targets, and how a run that makes no progress ends (stalled / singular /
no_progress)."""

from __future__ import annotations

import dataclasses
import json
import sys
import tracemalloc

import numpy as np
import pytest

import rcmarm
from helpers import ScriptedController
from rcmarm.cli import main
from rcmarm.control import Controller, ResolvedRates, ResolvedRatesParams, StepResult, TaskPriority
from rcmarm.sim import load_run, save_run, simulate
from rcmarm.sim.simulate import MAX_LOG_ROWS, MAX_STEPS

sim_mod = sys.modules["rcmarm.sim.simulate"]  # the module (rcmarm.sim.simulate is the function)

#: The bound of issue #9 on the memory of a run: bytes per logged step, bundled 11-joint arm.
BYTES_PER_ROW = 1024


def _offset(robot, q, dp, frame="Link13"):
    X = robot.pose(q, frame)
    X[:3, 3] += dp
    return X


def _peak_per_row(run):
    """(result, tracemalloc peak / logged rows) of ``run()``, after one warm-up call (the
    compiled steps and caches are built there, not counted)."""
    run()
    tracemalloc.start()
    try:
        r = run()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return r, peak / len(r.t)


# ---------------------------------------------------------------- bounded memory
@pytest.mark.parametrize("kind", ["spherical", "full", "trajectory"])
def test_memory_per_logged_step_is_bounded(arm_v1, kind):
    """tracemalloc peak of a whole run / its rows <= 1 KB (it was ~2.8 KB for resolved rates,
    ~4.5 KB for task priority). 5000 steps toward a target the arm cannot reach: the log grows
    past its first allocation (4096 rows); 2000 for task priority."""
    X = _offset(arm_v1, arm_v1.home, [0.0, 0.0, -0.5])  # deeper than the instrument reaches
    if kind == "trajectory":
        target, ctrl = (lambda t: X), ResolvedRates("spherical")
    else:
        target = X
        ctrl = ResolvedRates("spherical") if kind == "spherical" else TaskPriority()
    steps = 2000 if kind == "full" else 5000  # (task priority: the numpy step may run)
    r, per_row = _peak_per_row(lambda: simulate(arm_v1, None, target, controller=ctrl,
                                                max_time=steps / 1000, stall_window=100.0))
    assert r.steps == steps and len(r.t) == steps + 1
    assert per_row <= BYTES_PER_ROW, f"{per_row:.0f} bytes per logged step"
    if kind == "full":
        assert set(r.task_errors) >= {"rcm", "pose"}  # still collected
        assert all(v.shape == r.t.shape for v in r.task_errors.values())


def test_one_hour_at_1khz_is_bounded(arm_v1):
    """A 1 h run at 1 kHz (3.6e6 steps) is allowed (below MAX_STEPS and MAX_LOG_ROWS) and
    bounded: it reserves nothing for the hour it may not use (a reach that converges in 1 s
    holds a few MB), and logged whole it stays within 1 KB per step (measured on 5000 steps
    above: 3.6 GB at most); decimated by 1000 it holds a few MB."""
    assert 3_600_000 <= MAX_STEPS and 3_600_000 <= MAX_LOG_ROWS
    X = _offset(arm_v1, arm_v1.home, [0.01, 0.01, -0.01])
    r, per_row = _peak_per_row(lambda: simulate(arm_v1, None, X, mode="spherical",
                                                max_time=3600.0))
    assert r.converged and r.steps < 2000
    assert per_row * len(r.t) < 8e6  # bytes, the whole run
    # decimated: a run of 5000 steps logged every 1000th holds far less than one logged whole
    far = _offset(arm_v1, arm_v1.home, [0.0, 0.0, -0.5])
    full, full_row = _peak_per_row(lambda: simulate(arm_v1, None, far, mode="spherical",
                                                    max_time=5.0, stall_window=100.0))
    dec, dec_row = _peak_per_row(lambda: simulate(arm_v1, None, far, mode="spherical",
                                                  max_time=5.0, stall_window=100.0,
                                                  log_every=1000))
    assert len(dec.t) == 6 and dec.steps == full.steps == 5000
    assert dec_row * len(dec.t) < 0.2 * full_row * len(full.t)


def test_log_every_logs_every_kth_step_and_the_last(arm_v1, tmp_path):
    X = _offset(arm_v1, arm_v1.home, [0.02, -0.01, 0.01])
    full = simulate(arm_v1, None, X, mode="spherical")
    dec = simulate(arm_v1, None, X, mode="spherical", log_every=7)
    assert full.converged and dec.converged
    assert dec.steps == full.steps and dec.summary()["steps"] == full.steps
    assert dec.log_every == 7 and dec.summary()["log_every"] == 7
    k = np.round(dec.t / dec.params["dt"]).astype(int)
    expect = [*range(0, full.steps + 1, 7)]
    if expect[-1] != full.steps:
        expect.append(full.steps)
    assert k.tolist() == expect
    np.testing.assert_array_equal(dec.q, full.q[k])
    np.testing.assert_array_equal(dec.position_error, full.position_error[k])
    assert dec.step_status == tuple(full.step_status[i] for i in k)
    np.testing.assert_array_equal(dec.qd[:-1], full.qd[k[:-1]])
    assert np.all(dec.qd[-1] == 0.0)
    assert dec.final_position_error == full.final_position_error
    s = save_run(dec, tmp_path / "run")  # the log writing takes a decimated run
    _, arrays = load_run(tmp_path / "run")
    np.testing.assert_array_equal(arrays["t"], dec.t)
    assert s["steps"] == full.steps


def test_log_every_keeps_the_waypoints(arm_v1):
    q = arm_v1.home
    wps = [_offset(arm_v1, q, [0.01, 0, 0]), _offset(arm_v1, q, [0.01, 0.01, -0.01])]
    r = simulate(arm_v1, None, wps, mode="spherical", log_every=50)
    assert r.converged and list(np.unique(r.waypoint)) == [0, 1]
    last0 = np.flatnonzero(r.waypoint == 0)[-1]  # the step that reached waypoint 0 is a row
    assert r.position_error[last0] <= r.params["p_eps"]
    assert r.step_status[last0] == "converged"


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, "3"])
def test_bad_log_every(arm_v1, bad):
    X = _offset(arm_v1, arm_v1.home, [0.01, 0, 0])
    with pytest.raises(rcmarm.ControlError, match="log_every"):
        simulate(arm_v1, None, X, log_every=bad)


@pytest.mark.parametrize("kw", [{"max_time": True}, {"max_time": "3"}, {"max_time": 10 ** 400},
                                {"servo_tau": 0.0}, {"stall_window": float("nan")},
                                {"stall_window": True}])
def test_bad_times(arm_v1, kw):
    X = _offset(arm_v1, arm_v1.home, [0.01, 0, 0])
    with pytest.raises(rcmarm.ControlError, match=next(iter(kw))):
        simulate(arm_v1, None, X, **kw)


@pytest.mark.parametrize("max_time, dt, words", [
    (1e6, 1e-3, ["1e+09 steps", "1e+08"]),       # 11.6 days at 1 kHz
    (1e308, 1e-3, ["inf steps", "1e+08"]),       # max_time / dt overflows
    (1.0, 1e-9, ["1e+09 steps", "1e+08"]),
])
def test_too_many_steps_are_refused(arm_v1, max_time, dt, words):
    X = arm_v1.pose(arm_v1.home, "Link13")  # reached at once: nothing long runs if accepted
    ctrl = ResolvedRates("spherical", ResolvedRatesParams(dt=dt))
    with pytest.raises(rcmarm.ControlError) as e:
        simulate(arm_v1, None, X, controller=ctrl, max_time=max_time)
    for w in words:
        assert w in str(e.value)


def test_too_long_a_log_is_refused_and_decimation_fits(arm_v1, monkeypatch):
    # dt = 1e-7 for the default 10 s: 1e8 steps (allowed), 1e8 rows (refused): log_every 25
    X = arm_v1.pose(arm_v1.home, "Link13")
    ctrl = ResolvedRates("spherical", ResolvedRatesParams(dt=1e-7))
    with pytest.raises(rcmarm.ControlError, match=r"every 26th step"):
        simulate(arm_v1, None, X, controller=ctrl, max_time=10.0)
    monkeypatch.setattr(sim_mod, "MAX_LOG_ROWS", 100)  # the suggestion is enough
    with pytest.raises(rcmarm.ControlError, match=r"every 11th step") as e:
        simulate(arm_v1, None, _offset(arm_v1, arm_v1.home, [0, 0, -0.5]), max_time=1.0)
    assert "1e+03 steps" in str(e.value) and "1e+03 rows" in str(e.value)
    r = simulate(arm_v1, None, _offset(arm_v1, arm_v1.home, [0, 0, -0.5]), max_time=1.0,
                 log_every=11, stall_window=10.0)
    assert r.steps == 1000 and len(r.t) <= 100


def test_cli_refuses_too_many_steps_in_one_line(tmp_path, capsys):
    out = str(tmp_path / "r")
    for argv, word in ((["--dt", "1e-7"], "--log-every"), (["--dt", "1e-9", "--max-time", "1000"],
                                                           "1e+12 steps")):
        rc = main(["simulate", "--offset", "0", "0", "0", "--out", out, "--no-plots", *argv])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and word in err[0], err
    rc = main(["simulate", "--offset", "0.01", "0", "0", "--out", out, "--no-plots", "--json",
               "--log-every", "10"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["log_every"] == 10 and s["converged"]


def test_save_run_is_whole_or_nothing(arm_v1, tmp_path):
    """The log is streamed to a temporary file: a failure midway leaves the previous files
    and no temporary one."""
    X = _offset(arm_v1, arm_v1.home, [0.01, 0, 0])
    r = simulate(arm_v1, None, X, mode="spherical")
    save_run(r, tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    r2 = simulate(arm_v1, None, _offset(arm_v1, arm_v1.home, [0, 0.01, 0]), mode="spherical",
                  log_every=3)
    r2.step_status = r2.step_status[:-1]  # broken: one status short, found at the last chunk
    with pytest.raises(rcmarm.RcmarmError, match="step statuses"):
        save_run(r2, tmp_path)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


# ---------------------------------------------------------------- hostile parameters and targets
@pytest.mark.parametrize("name", ["dt", "v_max", "n_t", "sigma_singular"])
@pytest.mark.parametrize("value", [True, False, np.True_])
def test_bool_parameters_are_refused(name, value):
    with pytest.raises(rcmarm.ControlError, match=name):
        ResolvedRatesParams(**{name: value})
    with pytest.raises(rcmarm.ControlError, match=name):
        ResolvedRatesParams.from_dict({name: value})


def test_parameters_are_floats():
    p = ResolvedRatesParams(n_t=np.int64(20), dt=np.float32(0.002), v_max=1)
    assert all(type(v) is float for v in p.as_dict().values())
    assert p.n_t == 20.0 and p.v_max == 1.0
    with pytest.raises(rcmarm.ControlError, match="dt"):
        ResolvedRatesParams(dt=10 ** 400)  # an int beyond the float range


@pytest.mark.parametrize("distance", [1e155, 1e200, 1e300])
@pytest.mark.parametrize("backend", ["auto", "reference"])
def test_a_target_far_away_is_not_converged(arm_v1, distance, backend):
    X = _offset(arm_v1, arm_v1.home, [distance, 0.0, 0.0])
    r = simulate(arm_v1, None, X, controller=ResolvedRates("spherical", backend=backend),
                 max_time=1.0)
    assert r.status != "converged" and not r.converged, r.reason
    assert not r.final_position_error <= r.params["p_eps"]


def test_a_far_target_commands_v_max_toward_it(arm_v1):
    X = _offset(arm_v1, arm_v1.home, [1e200, 0.0, 0.0])
    st = ResolvedRates("spherical", backend="reference").step(arm_v1, arm_v1.home, X)
    assert st.status != "converged"
    np.testing.assert_allclose(st.twist[:3], [0.05, 0.0, 0.0], rtol=1e-12)


@pytest.mark.parametrize("extreme, max_time", [
    ({"dt": 1e308}, 1e308), ({"dt": 1e308}, 1.0), ({"v_max": 1e308}, 2.0),
    ({"n_t": 1e308}, 1.0), ({"dt": 1e308, "n_t": 1e308}, 1e308),
    ({"v_max": 1e308, "w_max": 1e308, "n_t": 1e308, "n_r": 1e308}, 1.0),
])
@pytest.mark.parametrize("mode", ["spherical", "cartesian6"])
def test_extreme_parameters_never_end_converged_off_target(arm_v1, extreme, max_time, mode):
    """A run is converged only within p_eps and theta_eps, whatever the steps say (dt = 1e308
    used to end 'converged' 37 mm from the target)."""
    ctrl = ResolvedRates(mode, ResolvedRatesParams(**extreme))
    X = _offset(arm_v1, arm_v1.home, [0.02, 0.01, -0.03], arm_v1.frame_names[ctrl.frame(arm_v1)])
    r = simulate(arm_v1, None, X, controller=ctrl, max_time=max_time)
    if r.converged:
        assert r.final_position_error <= r.params["p_eps"]
        assert r.final_orientation_error <= r.params["theta_eps"]
    if "dt" in extreme:
        assert not r.converged and r.final_position_error > 0.03, r.reason


class _Stopper(Controller):
    """A controller that claims 'converged' at once, wherever it is."""

    name = "spherical"

    def __init__(self):
        self.params = ResolvedRatesParams()

    def frame(self, robot):
        return robot.arm.eef_frame

    def step(self, robot, q, X_ref):
        q = np.array(q, dtype=float)
        e = float(np.linalg.norm(np.asarray(X_ref)[:3, 3] - robot.pose(q, "Link13")[:3, 3]))
        return StepResult(q, np.zeros(robot.n), np.zeros(6), "converged", e, 0.0, 0.1)


def test_a_step_saying_converged_outside_the_tolerances_does_not_end_the_run(arm_v1):
    X = _offset(arm_v1, arm_v1.home, [0.02, 0.01, -0.03])
    r = simulate(arm_v1, None, X, controller=_Stopper(), max_time=2.0)
    assert r.status == "no_progress" and not r.converged
    assert "stopped 0.0374 m" in r.reason, r.reason
    assert abs(r.final_position_error - 0.0374166) < 1e-6


def test_q0_outside_the_limits_is_refused(arm_v1):
    X = _offset(arm_v1, arm_v1.home, [0.01, 0, 0])
    q0 = arm_v1.home.copy()
    q0[5], q0[7] = 2.0, -0.3  # Joint6 (±π/2), Joint10 (insertion, -0.1..0.15 m)
    with pytest.raises(rcmarm.ConfigurationError) as e:
        simulate(arm_v1, q0, X)
    msg = str(e.value)
    assert "Joint6 = 2 (limits [-1.5708, 1.5708])" in msg
    assert "Joint10 = -0.3 (limits [-0.1, 0.15])" in msg and "Joint7" not in msg
    q0 = arm_v1.home.copy()
    q0[5] = arm_v1.upper[5] + 1e-12  # rounding of a limit: accepted
    assert simulate(arm_v1, q0, X, max_time=0.01).status == "max_time"


def test_cli_simulate_q0_outside_the_limits(tmp_path, capsys):
    q0 = ["0"] * 11
    q0[5] = "2"
    rc = main(["simulate", "--offset", "0.01", "0", "0", "--q0", *q0, "--out",
               str(tmp_path / "r"), "--no-plots"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "--q0 is outside the joint limits" in err[0] and "Joint6 = 2" in err[0]
    assert not (tmp_path / "r").exists()


def test_cli_fk_outside_the_limits_warns_and_computes(capsys):
    q = ["0"] * 11
    q[5] = "2"
    assert main(["fk", "--q", *q, "--json"]) == 0
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and "warning" in err[0] and "Joint6 = 2" in err[0], err
    out = json.loads(cap.out)
    robot = rcmarm.load_robot()
    np.testing.assert_allclose(out["poses"]["Link13"],
                               robot.pose(np.array(q, dtype=float), "Link13"))
    assert main(["fk", "--q", *["0"] * 11]) == 0  # within the limits: no warning
    assert capsys.readouterr().err == ""


def test_a_target_with_a_bad_bottom_row_is_refused(arm_v1):
    X = _offset(arm_v1, arm_v1.home, [0.01, 0, 0])
    bad = X.copy()
    bad[3] = [0.0, 0.0, 0.0, 2.0]
    with pytest.raises(rcmarm.ControlError, match="bottom row"):
        simulate(arm_v1, None, bad)
    with pytest.raises(rcmarm.ControlError, match="bottom row"):  # the second waypoint
        simulate(arm_v1, None, [X, bad])
    with pytest.raises(rcmarm.ControlError, match="bottom row"):  # a trajectory at t = 0
        simulate(arm_v1, None, lambda t: bad)
    with pytest.raises(rcmarm.ControlError, match=r"t = 0\.1 s: the bottom row"):  # later on
        simulate(arm_v1, None, lambda t: X if t < 0.1 else bad, max_time=1.0)


def test_a_refused_trajectory_moves_nothing(arm_v1):
    p = arm_v1.pose(arm_v1.home, "rcm")[:3, 3]
    X = arm_v1.pose(arm_v1.home, "Link13")
    X[:3, 3] = p  # at the RCM point: unsafe
    r = simulate(arm_v1, None, lambda t: X)
    assert r.status == "refused" and "refused" in r.reason and r.steps == 0


# ---------------------------------------------------------------- how a run without progress ends
@pytest.mark.parametrize("ctrl, status, words", [
    # velocity-scaled steps near a singularity: singular, not stalled (it said 'blocked by')
    (ScriptedController("limited", 5e-4), "singular", ["sigma_min 0.0005", "sigma_singular 0.001"]),
    # sigma_min between sigma_singular (1e-3) and sigma_damping (0.02): not singular
    (ScriptedController("limited", 5e-3), "no_progress", []),
    (ScriptedController("moving", 0.1), "no_progress", []),
    # a joint blocked at a limit in one step of the window, near a singularity: singular
    # first (a pseudo-inverse that blows up drives joints into their limits), the joint named
    (ScriptedController("limited", 5e-4, ("Joint7",), 300), "singular",
     ["sigma_min 0.0005", "at a position limit meanwhile: Joint7"]),
    # the same away from a singularity: stalled, named
    (ScriptedController("limited", 5e-3, ("Joint7",), 300), "stalled", ["blocked by Joint7"]),
    (ScriptedController("limited", 0.1, ("Joint7", "Joint10"), -2), "stalled",
     ["blocked by Joint7, Joint10"]),
    # nothing could move at all
    (ScriptedController("stalled", 0.1), "stalled", ["blocked by joints at their position limits"]),
])
def test_no_progress_statuses(arm_v1, ctrl, status, words):
    X = _offset(arm_v1, arm_v1.home, [0.01, 0.0, 0.0])
    r = simulate(arm_v1, None, X, controller=ctrl, max_time=2.0)
    assert r.status == status, r.reason
    assert r.steps == 500  # the stall window, 0.5 s at 1 kHz
    for w in words:
        assert w in r.reason, r.reason


def test_blocked_before_the_last_progress_does_not_count(arm_v1):
    class Progress(ScriptedController):  # blocked while it still makes progress, then stuck
        def step(self, robot, q, X_ref):
            st = super().step(robot, q, X_ref)
            return dataclasses.replace(st, position_error=max(0.002, 0.01 - 1e-4 * (self.k - 1)),
                                       blocked=("Joint7",) if self.k <= 20 else ())

    X = _offset(arm_v1, arm_v1.home, [0.01, 0.0, 0.0])
    r = simulate(arm_v1, None, X, controller=Progress("limited", 0.1), max_time=3.0)
    assert r.status == "no_progress", r.reason


def test_pinv_near_a_singularity_ends_singular_not_stalled(psm):
    """The dVRK PSM 3e-4 rad (pitch) off a singularity of its spherical Jacobian, the
    literal pseudo-inverse: the steps are slowed by the velocity limits (status 'limited'),
    no joint sits at a limit; the run used to end 'stalled ... blocked by joints at their
    limits'."""
    q_sing = np.array([-1.4670705, 0.04597642, 0.0057215, -4.03717881, 0.39966191,
                       0.9815404, 0.0])  # σ_min ≈ 8e-10 (insertion 5.7 mm)
    q0 = q_sing.copy()
    q0[1] += 3e-4
    prm = ResolvedRatesParams(min_insertion_depth=0.0)  # the singularity is that shallow
    X = psm.pose(q0, psm.arm.eef_frame)
    X[:3, 3] += [0.0, 0.0, 0.01]
    r = simulate(psm, q0, X, controller=ResolvedRates("spherical", prm, solver="pinv"),
                 max_time=3.0)
    assert r.status == "singular", r.reason
    assert "limited" in r.step_status and "blocked" not in r.reason
    assert np.all(np.isfinite(r.q))



@pytest.mark.parametrize("d", [1e-4, 1e-3])
def test_pinv_drives_joints_into_limits_near_a_singularity_singular(psm, d):
    """The PSM 1e-4 / 1e-3 m (insertion) off the singular configuration above, the literal
    pseudo-inverse: the blown-up rates drive the pitch and roll into their limits, and the run
    said 'stalled: blocked by pitch, roll' (issue 22.4). Near-singular runs say singular,
    whatever the solver, and name the joints at their limits."""
    q0 = np.array([-1.4670705, 0.04597642, 0.0057215, -4.03717881, 0.39966191, 0.9815404, 0.0])
    q0[2] += d
    prm = ResolvedRatesParams(min_insertion_depth=0.0)
    X = psm.pose(q0, psm.arm.eef_frame)
    X[:3, 3] += [0.0, 0.0, 0.01]
    for solver in ("pinv", "dls"):
        r = simulate(psm, q0, X, controller=ResolvedRates("spherical", prm, solver=solver),
                     max_time=3.0)
        assert r.status in ("singular", "max_time", "converged"), (solver, r.reason)
        assert "blocked by" not in r.reason, (solver, r.reason)
        if r.status == "singular":
            assert float(np.min(r.sigma_min)) < prm.sigma_singular
