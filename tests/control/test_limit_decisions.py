"""Decisions at a joint limit do not hinge on the last bits of a float (issue 22.1).

A joint within ``_core.LIMIT_TOL`` of a position limit is at it; a rate within ``_core.RATE_TOL``
of a bound is at it (``priority/base.py`` ``BOUND_TOL`` is the same number). Both backends read
these two constants, so they decide alike whichever CPU, libm or SIMD build computed the rates:
this was not so with a 1e-12 rate tolerance, which a plain pseudo-inverse's rounding noise near a
singularity (~3e-11 rad/s) crossed (on an AMD EPYC: Joint4 at −2.0944 blocked in the compiled step,
not in the numpy reference).

For every joint of the bundled arm and the PSM, at each of its two limits, the joint is put exactly
at the limit, a hair inside and a hair outside it (1e-14: within LIMIT_TOL) and well inside it
(1e-6: not at it), the others at random, with targets that push it out and in:
- the compiled step and the numpy reference make the same decisions (status, blocked joints,
  ranks) for resolved rates in its four modes, with and without damping, and for task priority with and
  without damping (the case that failed);
- the three positions within LIMIT_TOL of the limit give the same decisions (being "at the limit"
  is one state, not three), and q_next never leaves the limits further than q was;
- a joint at a limit never moves out of it (no outward rate beyond RATE_TOL), and the joints
  that the targets push against their limit are reported blocked.
tests/test_simd_builds.py runs this file with every SIMD build forced.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from helpers import random_q
from rcmarm import _core
from rcmarm.control import ResolvedRates, ResolvedRatesParams, TaskPriority
from rcmarm.control.compiled import compile_stack
from rcmarm.control.priority.base import BOUND_TOL
from rcmarm.control.tasks import RcmStationary
from rcmarm.kinematics.so3 import exp_so3

HAIR = 1e-14  # within LIMIT_TOL (1e-12): at the limit
INSIDE = 1e-6  # beyond it: not at the limit
N_PER_SIDE = 6  # random configurations and targets per joint and limit


def test_one_stated_tolerance():
    """The tolerances both backends read: one source, above rounding noise."""
    assert _core.LIMIT_TOL == 1e-12 and _core.RATE_TOL == 1e-9
    assert BOUND_TOL == _core.RATE_TOL


def _decisions(st) -> tuple:
    return st.status, st.blocked, tuple((r.name, r.type, r.rank) for r in st.tasks)


def _tp_pair(robot, ctrl):
    """(compiled step, reference step) of a TaskPriority controller, the incision point at
    the RCM point of the q given."""
    kern = compile_stack(robot, ctrl.tasks, ctrl.params, ctrl.solver)

    def steps(q, X):
        ctrl.reset(robot, q)
        for k, t in enumerate(ctrl.tasks):
            kern.set_state(k, ctrl.incision_point if isinstance(t, RcmStationary) else None)
        return kern.step(q, X), ctrl._step_reference(robot, q, X)
    return steps


def _rr_pair(robot, ctrl):
    def steps(q, X):
        return ctrl.step(robot, q, X), ctrl._step_reference(robot, q, X)
    return steps


CONTROLLERS = {
    "tp-sns": lambda: TaskPriority(backend="fast"),
    "tp-sns-no-damping": lambda: TaskPriority(options={"damping": False}, backend="fast"),
    "rr-spherical": lambda: ResolvedRates("spherical", backend="fast"),
    "rr-full": lambda: ResolvedRates("full", backend="fast"),
    "rr-full-no-damping": lambda: ResolvedRates("full", ResolvedRatesParams(lambda_max=0.0),
                                                backend="fast"),
    "rr-cartesian6": lambda: ResolvedRates("cartesian6", backend="fast"),
    "rr-cartesian5": lambda: ResolvedRates("cartesian5", backend="fast"),
}


def _frame(robot, ctrl) -> str:
    return ctrl.mode.frame(robot) if isinstance(ctrl, ResolvedRates) else robot.arm.eef_frame


def _targets(robot, frame, q, rng):
    """A target far away (saturated speeds) and a near one (the slow-down zones)."""
    X = robot.pose(q, frame)
    out = []
    for size, angle in ((0.05, 0.8), (1e-3, 0.02)):
        Xr = X.copy()
        Xr[:3, 3] += rng.normal(size=3) * size
        Xr[:3, :3] = exp_so3(rng.normal(size=3) * angle) @ X[:3, :3]
        out.append(Xr)
    return out


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_decisions_at_every_limit(arm_model, name):
    robot = arm_model
    ctrl = CONTROLLERS[name]()
    if isinstance(ctrl, ResolvedRates) and ctrl.mode.name.startswith("cartesian") \
            and not robot.arm.cartesian:
        pytest.skip("the PSM has no Cartesian joints")
    steps = (_rr_pair if isinstance(ctrl, ResolvedRates) else _tp_pair)(robot, ctrl)
    frame = _frame(robot, ctrl)
    rng = np.random.default_rng(zlib.crc32(f"{robot.name}/{name}".encode()))
    names = robot.actuated_joint_names
    pushed_out = inside_free = 0
    for j in range(robot.n):
        for side, limit, sign in (("lower", robot.lower[j], 1.0), ("upper", robot.upper[j], -1.0)):
            for _ in range(N_PER_SIDE):
                q = random_q(robot, rng)
                for X in _targets(robot, frame, q, rng):
                    seen = []
                    for off in (0.0, sign * HAIR, -sign * HAIR, sign * INSIDE):
                        qq = q.copy()
                        qq[j] = limit + off
                        a, b = steps(qq, X)
                        where = (names[j], side, off, qq.tolist(), X.tolist())
                        assert _decisions(a) == _decisions(b), (where, a, b)
                        lo = np.minimum(robot.lower, qq) - 1e-15
                        hi = np.maximum(robot.upper, qq) + 1e-15
                        assert np.all(a.q >= lo) and np.all(a.q <= hi), where
                        assert np.all(b.q >= lo) and np.all(b.q <= hi), where
                        seen.append(_decisions(b))
                        outward = b.qd[j] * sign < -_core.RATE_TOL
                        if off != sign * INSIDE:
                            # at the limit: a rate outward is clipped away, so it is blocked
                            assert not outward, where
                            pushed_out += names[j] in b.blocked
                        else:
                            inside_free += names[j] not in b.blocked
                    # at, a hair inside and a hair outside: one state, the same decisions
                    assert seen[0] == seen[1] == seen[2], (names[j], side, seen)
    assert pushed_out > robot.n and inside_free > 0, (pushed_out, inside_free)
