"""Honest study scores (issue #23.8): the port's entry direction enters feasibility, coverage
and rank (a flipped normal is infeasible, a port tilted 80 degrees from its targets covers
nothing and ranks below the good port; the hand-checked case still ranks the port above the
region first: tests/study/test_ports.py); the design sweep's ``best`` is only among designs
whose RCM holds and that have a feasible port."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rcmarm.study import Ellipsoid, StudyError, ports
from rcmarm.study.design import DesignStudy


def _scene(robot):
    c = robot.pose(robot.home, robot.arm.rcm_frame)[:3, 3] + [0.0, 0.0, -0.12]
    return c, Ellipsoid(tuple(c), (0.025, 0.025, 0.015))


def test_a_flipped_or_tilted_normal_is_infeasible_and_ranked_last(arm_v1):
    c, region = _scene(arm_v1)
    top = c + [0, 0, 0.10]
    t80 = math.radians(80)
    N = np.array([[0, 0, 1.0], [0, 0, -1.0], [math.sin(t80), 0, math.cos(t80)]])
    P = np.array([top, top, top])
    st = ports(arm_v1, region, P, N, n_targets=300, n_samples=1 << 15, scheduler="process",
               progress=False)
    t = st.table
    assert st.best == 0 and t["feasible"][0] == 1 and t["coverage"][0] > 0.5
    assert t["inward"][0] == 1.0 and t["entry_angle"][0] < math.radians(20)
    # every target lies behind the flipped port's skin: infeasible, nothing covered
    assert t["feasible"][1] == 0 and t["inward"][1] == 0 and t["coverage"][1] == 0
    assert t["reach"][1] == 0
    # 80 degrees from the inward normal: outside the 60-degree entry cone
    assert t["feasible"][2] == 0 and t["coverage"][2] == 0
    assert list(t["rank"]) == [0, 1, 2]
    # a wider cone lets the tilted port in (the limit is the one stated)
    wide = ports(arm_v1, region, P[2:], N[2:], n_targets=300, n_samples=1 << 15,
                 max_entry_angle=math.radians(90), scheduler="process", progress=False).table
    assert wide["inward"][0] > 0.5


@pytest.mark.parametrize("bad", [0.0, -0.1, math.pi, float("nan")])
def test_max_entry_angle_is_checked(arm_v1, bad):
    c, region = _scene(arm_v1)
    with pytest.raises(StudyError, match="max_entry_angle"):
        ports(arm_v1, region, [c + [0, 0, 0.1]], [[0, 0, 1.0]], max_entry_angle=bad,
              scheduler="process")


def _designs(rcm_ok, feasible, cov):
    n = len(cov)
    cols = {"design": list(range(n)), "rcm_ok": rcm_ok, "feasible_ports": feasible,
            "best_coverage": cov}
    return DesignStudy(cols, np.zeros((n, 1)))


def test_best_design_is_only_among_feasible_ones():
    # design 0 covers most but its instrument misses the pivot; design 1 has no feasible port
    st = _designs([False, True, True, True], [3, 0, 2, 1], [0.95, 0.9, 0.6, 0.7])
    assert st.best == 3
    assert list(st.feasible) == [False, False, True, True]
    assert _designs([False, True], [1, 0], [0.9, 0.8]).best is None


def test_every_port_carries_a_convergence_estimate(arm_v1):
    """coverage_gain (what the second half of the sample added to the halves' mean) and
    coverage_spread (|half a - half b|): the first half is the study of n/2 samples, its
    coverage the same to the last bit."""
    c, region = _scene(arm_v1)
    P, N = np.array([c + [0, 0, 0.1]]), np.array([[0, 0, 1.0]])
    kw = dict(n_targets=300, scheduler="process", progress=False)
    half = ports(arm_v1, region, P, N, n_samples=1 << 13, **kw).table
    full = ports(arm_v1, region, P, N, n_samples=1 << 14, **kw).table
    cov, gain, spread = full["coverage"][0], full["coverage_gain"][0], full["coverage_spread"][0]
    mean = cov - gain
    assert min(abs(mean - spread / 2 - half["coverage"][0]),
               abs(mean + spread / 2 - half["coverage"][0])) < 1e-12
    assert 0 <= spread <= 1 and -1 <= gain <= 1
