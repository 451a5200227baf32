"""Port placement (issue #14.2): the Cartesian set-up that puts the RCM at a port (checked by
FK and Pinocchio), the placement of an arm without Cartesian joints, the scores against
closed-form cases, the hand-checked ranking (a port straight above the target region beats one
60 degrees to the side), the store and bad input (one process against two Dask workers:
test_study_cli.py, on the bundled arm and the PSM)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PinRef
from rcmarm.study import (
    Box,
    Ellipsoid,
    StudyError,
    load_ports,
    port_setup,
    ports,
    sphere_ports,
)
from rcmarm.study.ports import region_points
from rcmarm.study.setup import neutral_q, rotation_between


def _rcm(robot):
    return robot.pose(robot.home, robot.arm.rcm_frame)[:3, 3]


def _instr(robot, q):
    """The instrument's direction into the body: from the RCM toward the tip."""
    a = robot.arm
    u = robot.pose(q, a.instrument_frame)[:3, :3] @ a.instrument_axis
    qq = np.array(q, dtype=float)
    qq[a.insertion] = robot.upper[a.insertion]
    depth = robot.pose(qq, a.eef_frame)[:3, 3] - robot.pose(qq, a.rcm_frame)[:3, 3]
    return u if u @ depth > 0 else -u


@pytest.mark.parametrize("tilt_deg, azimuth", [(0, 0), (20, 0.3), (15, -0.6), (20, 3.0), (25, -0.4), (60, 0.0)])
def test_setup_puts_the_rcm_on_the_port(arm_v1, tilt_deg, azimuth):
    port = _rcm(arm_v1) + [0.04, -0.03, 0.02]
    t = math.radians(tilt_deg)
    n = np.array([math.sin(t) * math.cos(azimuth), math.sin(t) * math.sin(azimuth), math.cos(t)])
    s = port_setup(arm_v1, port, n)
    assert s.feasible and s.mode == "joints"
    assert arm_v1.within_limits(s.q)
    # the RCM on the port, by the FK and by Pinocchio
    a = arm_v1.arm
    np.testing.assert_allclose(arm_v1.pose(s.q, a.rcm_frame)[:3, 3], port, atol=1e-9)
    pin = PinRef(arm_v1)
    name = arm_v1.frame_names[a.rcm_frame]
    np.testing.assert_allclose(pin.poses(arm_v1.q_urdf(s.q), [name])[name][:3, 3], port,
                               atol=1e-9)
    # the RCM arm's joints stay neutral; the direction error is the angle to the inward normal
    np.testing.assert_array_equal(s.q[list(a.spherical)], neutral_q(arm_v1)[list(a.spherical)])
    u = _instr(arm_v1, s.q)
    assert s.direction_error == pytest.approx(math.acos(np.clip(u @ -n, -1, 1)), abs=1e-9)
    if tilt_deg <= 25:  # (Joint5 +-30 deg, less the pitch's mid-range 5.7 deg)  # within the tilt of the Cartesian revolute joints: exact
        assert s.direction_error < 1e-6
    else:  # 60 degrees: beyond Joint5's 30 degrees, the best the joints allow
        assert s.direction_error > math.radians(20)
        assert min(abs(s.q[4] - arm_v1.lower[4]), abs(s.q[4] - arm_v1.upper[4])) < 1e-9


def test_setup_out_of_reach_is_infeasible(arm_v1):
    s = port_setup(arm_v1, _rcm(arm_v1) + [1.0, 0.0, 0.0], [0, 0, 1])
    assert not s.feasible and s.rcm_error > 0.3 and arm_v1.within_limits(s.q)


def test_setup_with_a_base_pose(arm_v1):
    """The patient frame differs from the base frame: the port is given in the patient frame."""
    B = np.eye(4)
    c, s_ = math.cos(0.4), math.sin(0.4)
    B[:3, :3] = [[c, -s_, 0], [s_, c, 0], [0, 0, 1]]
    B[:3, 3] = [0.1, -0.2, 0.05]
    port_b = _rcm(arm_v1) + [0.02, 0.01, -0.01]
    port_p = B[:3, :3] @ port_b + B[:3, 3]
    s = port_setup(arm_v1, port_p, B[:3, :3] @ [0, 0, 1], base=B)
    assert s.feasible
    np.testing.assert_allclose(arm_v1.pose(s.q, arm_v1.arm.rcm_frame)[:3, 3], port_b, atol=1e-9)
    assert s.direction_error < 1e-6


@pytest.mark.parametrize("normal", [[0, 0, 1], [0.3, -0.2, 0.9], [0, 0, -1], [1, 0, 0]])
def test_placement_without_cartesian_joints(psm, normal):
    port = np.array([0.1, -0.05, 0.3])
    s = port_setup(psm, port, normal)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    assert s.mode == "placed" and s.feasible
    R = s.base[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    a = psm.arm
    X = psm.fk(s.q)
    np.testing.assert_allclose(s.base[:3, :3] @ X[a.rcm_frame, :3, 3] + s.base[:3, 3], port,
                               atol=1e-12)
    np.testing.assert_allclose(R @ _instr(psm, s.q), -n, atol=1e-12)


def test_rotation_between(rng):
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        R = rotation_between(a, b)
        np.testing.assert_allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b),
                                   atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    R = rotation_between([0, 0, 1], [0, 0, -1])
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 0, -1], atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def _scene(robot):
    """A target region 12 cm below the home RCM; ports on a sphere of 10 cm around it."""
    c = _rcm(robot) + [0.0, 0.0, -0.12]
    return c, Ellipsoid(tuple(c), (0.025, 0.025, 0.015))


def test_port_above_beats_port_60_deg_to_the_side(arm_v1):
    c, region = _scene(arm_v1)
    P, N = sphere_ports(c, 0.10, math.radians(60), n_ring=4, n_rings=1)  # top + 4 at 60 deg
    st = ports(arm_v1, region, P, N, n_targets=400, n_samples=1 << 16, scheduler="process",
               progress=False)
    t = st.table
    assert st.best == 0  # the port straight above
    for k in range(1, 5):
        assert t["coverage"][0] > t["coverage"][k]
        assert t["direction_error"][k] > math.radians(20)  # the set-up cannot point inward
    assert t["direction_error"][0] < 1e-6 and t["feasible"].all()
    assert t["coverage"][0] > 0.9
    # the insertion depth used: the farthest covered target from the port
    d = np.linalg.norm(st.targets - P[0], axis=1)
    assert t["depth"][0] <= d.max() + 1e-12 and t["depth"][0] > 0.9 * d.max()
    assert list(np.sort(t["rank"])) == list(range(5))


def test_scores_in_closed_form_cases(arm_v1):
    c, _ = _scene(arm_v1)
    top = c + [0, 0, 0.10]
    # targets beyond any insertion: nothing reached; at the port itself: the RCM clearance
    far = np.array([top + [0, 0, -0.6], top + [0.5, 0, -0.3]])
    st = ports(arm_v1, far, top[None], [[0, 0, 1]], n_samples=1 << 14, scheduler="process",
               progress=False)
    row = st.rows()[0]
    assert row["reach"] == 0 and row["coverage"] == 0 and row["depth"] == 0
    # an infeasible port (out of the Cartesian joints' reach) covers nothing
    st = ports(arm_v1, c[None], [top + [1.0, 0, 0]], [[0, 0, 1]], n_samples=1 << 14,
               scheduler="process", progress=False)
    assert st.table["feasible"][0] == 0 and st.table["coverage"][0] == 0
    # min_dexterity 0: covered = reached; above one cell's share: fewer
    pts = region_points(Box(tuple(c - 0.02), tuple(c + 0.02)), 200)
    lo = ports(arm_v1, pts, top[None], [[0, 0, 1]], n_samples=1 << 15, min_dexterity=0,
               scheduler="process", progress=False).table
    hi = ports(arm_v1, pts, top[None], [[0, 0, 1]], n_samples=1 << 15, min_dexterity=0.2,
               scheduler="process", progress=False).table
    assert lo["coverage"][0] == lo["reach"][0] > 0.8
    assert hi["coverage"][0] < lo["coverage"][0]
    assert 0 < lo["worst_sigma_min"][0] <= hi["worst_sigma_min"][0] + 1e-12 or \
        hi["coverage"][0] == 0


def test_store_round_trip(arm_v1, tmp_path):
    c, region = _scene(arm_v1)
    P, N = sphere_ports(c, 0.10, math.radians(30), n_ring=3, n_rings=1)
    st = ports(arm_v1, region, P, N, n_targets=100, n_samples=1 << 13, scheduler="process",
               progress=False, store=tmp_path / "p.zarr")
    back = load_ports(tmp_path / "p.zarr")
    assert back.equal(st) and back.meta["model_hash"] == st.meta["model_hash"]
    np.testing.assert_array_equal(back.targets, st.targets)
    with pytest.raises(StudyError, match="not a port-study"):
        from rcmarm.study import workspace

        workspace(arm_v1, n=1024, block=1024, scheduler="process", progress=False,
                  store=tmp_path / "w.zarr")
        load_ports(tmp_path / "w.zarr")


def test_regions():
    b = region_points(Box((0, 0, 0), (1, 2, 3)), 500, seed=1)
    assert b.shape == (500, 3) and np.all(b >= 0) and np.all(b <= [1, 2, 3])
    e = region_points(Ellipsoid((1, 1, 1), (0.1, 0.2, 0.3)), 300)
    assert e.shape == (300, 3)
    assert np.all(np.sum(((e - 1) / [0.1, 0.2, 0.3]) ** 2, axis=1) <= 1 + 1e-12)
    np.testing.assert_array_equal(region_points(Box((0, 0, 0), (1, 1, 1)), 64, seed=2),
                                  region_points(Box((0, 0, 0), (1, 1, 1)), 64, seed=2))


@pytest.mark.parametrize("args, msg", [
    (dict(target_region=np.zeros((3, 2))), "target points"),
    (dict(target_region=[[np.nan, 0, 0]]), "target points"),
    (dict(candidate_ports=np.zeros((0, 3)), normals=np.zeros((0, 3))), "candidate ports"),
    (dict(normals=[[0, 0, 0]]), "normals"),
    (dict(radius=0), "radius"), (dict(radius=math.inf), "radius"),
    (dict(min_dexterity=-1), "min_dexterity"), (dict(sampler="x"), "sampler"),
    (dict(base=np.ones((4, 4))), "base must be"),
    (dict(target_region=Ellipsoid((0, 0, 0), (0, 1, 1))), "ellipsoid"),
])
def test_bad_input(arm_v1, args, msg):
    kw = dict(target_region=[[0.7, 0, -1.0]], candidate_ports=[[0.7, 0, -0.9]],
              normals=[[0, 0, 1]], n_samples=256, scheduler="process", progress=False)
    kw.update(args)
    with pytest.raises(StudyError, match=msg):
        ports(arm_v1, **kw)


def test_ecm_ports():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        ecm = rcmarm.load_robot("dvrk_ecm_classic")
    c, region = _scene(ecm)
    P, N = sphere_ports(c, 0.10, math.radians(60), n_ring=4, n_rings=1)
    st = ports(ecm, region, P, N, n_targets=200, n_samples=1 << 16, scheduler="process",
               progress=False, min_dexterity=0)
    # placed arms point every port inward: the same coverage up to the sampling
    assert st.table["feasible"].all() and st.table["reach"].min() > 0.5
