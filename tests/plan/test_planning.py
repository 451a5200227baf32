"""Procedure planning (issue #24): the hand-built box "abdomen" with a known answer, the
constraints recomputed independently from the capsules, the patient's bad input refused."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import rcmarm
from rcmarm.exceptions import PlanError, RcmarmWarning
from rcmarm.geometry.capsules import arm_capsules
from rcmarm.geometry.distance import closest_segment_segment
from rcmarm.geometry.links import link_capsules
from rcmarm.plan.patient import body_from_mesh, check_ports, load_body, sample_ports, targets_in
from rcmarm.plan.search import PlanArm, PlanParams, load_plan, plan_procedure
from rcmarm.plan.suj import dvrk_suj, suj_setup
from rcmarm.study.ports import Box
from rcmarm.study.sampling import inward_axis
from rcmarm.study.setup import neutral_q

trimesh = pytest.importorskip("trimesh")

TOP = 0.15  # the box's top face [m]: the target at the centre is 15 cm deep


def box_body():
    m = trimesh.creation.box(extents=[0.3, 0.3, 0.3])
    return body_from_mesh(m.vertices, m.faces)


def grid_ports(body, half=3, step=0.03):
    g = np.arange(-half, half + 1) * step
    X, Y = np.meshgrid(g, g, indexing="ij")
    P = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, TOP)])
    return check_ports(body, P, np.tile([0.0, 0.0, -1.0], (len(P), 1)))


def sphere_targets(body, c):
    return targets_in(body, np.asarray(c) + 0.01 * np.array(
        [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], dtype=float))


@pytest.fixture(scope="module")
def robots():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RcmarmWarning)
        return rcmarm.load_robot("dvrk_ecm_classic"), rcmarm.load_robot("dvrk_psm_classic")


def the_arms(robots):
    ecm, psm = robots
    return [PlanArm("ecm", ecm, camera=True, side=(1.0, 0.0, 0.0)),
            PlanArm("psm1", psm, side=(0.0, -1.0, 0.0)),
            PlanArm("psm2", psm, side=(0.0, 1.0, 0.0))]


PARAMS = PlanParams(n_samples=2048, top=20)


@pytest.fixture(scope="module")
def box_plan(robots):
    body = box_body()
    ports = grid_ports(body)
    return body, ports, plan_procedure(body, ports, sphere_targets(body, [0, 0, 0]),
                                       the_arms(robots), PARAMS)


def test_the_first_plan_is_the_known_answer(box_plan):
    body, ports, res = box_plan
    assert len(res) > 0
    best = res.plan(0)
    P = ports.points
    cam, i1, i2 = P[best["ecm"]], P[best["psm1"]], P[best["psm2"]]
    np.testing.assert_allclose(cam[:2], [0.0, 0.0], atol=1e-12)  # above the target
    np.testing.assert_allclose(i1 + i2, 2 * cam, atol=1e-12)  # symmetric about it
    sp = min(np.linalg.norm(i1 - cam), np.linalg.norm(i2 - cam), np.linalg.norm(i1 - i2))
    assert sp >= PARAMS.min_spacing
    # triangulation at the target (0, 0, 0), closed form for ports symmetric about the one
    # above it: 2 atan(offset / depth)
    u, v = i1 - 0.0, i2 - 0.0
    tri = math.acos(u @ v / np.linalg.norm(u) / np.linalg.norm(v))
    assert PARAMS.triangulation[0] <= tri <= PARAMS.triangulation[1]
    assert tri == pytest.approx(2 * math.atan(np.linalg.norm(i1[:2]) / TOP), abs=1e-9)
    row = res.rows()[0]
    assert row["camera_entry"] == pytest.approx(0.0, abs=1e-9)
    assert row["balance"] == pytest.approx(0.0, abs=1e-12)


def _world_caps(arm, base, q):
    """Every capsule of the arm at q, in the patient frame, recomputed from the capsule
    definitions (arm_capsules + link_capsules but the RCM frame)."""
    r = arm.robot
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RcmarmWarning)
        caps = list(arm_capsules(r)) + [c for c in link_capsules(r)
                                        if c.name != r.frame_names[r.arm.rcm_frame]]
    X = r.fk(q)
    out = []
    for c in caps:
        a, b = c.segment(X)
        out.append((base[:3, :3] @ a + base[:3, 3], base[:3, :3] @ b + base[:3, 3], c.radius))
    return out


def _pair_clearance(ca, cb):
    best = math.inf
    for a0, a1, ra in ca:
        for b0, b1, rb in cb:
            p, q, _, _ = closest_segment_segment(a0, a1, b0, b1)
            best = min(best, float(np.linalg.norm(p - q)) - ra - rb)
    return best


def _recomputed(res, arms, i, steps):
    """(spacing, arm-arm clearance) of plan i, recomputed from the ports and the capsules."""
    plan = res.plan(i)
    P = res.ports
    idx = [plan[a.name] for a in arms]
    spacing = min(np.linalg.norm(P[a] - P[b]) for k, a in enumerate(idx) for b in idx[k + 1:])
    clear = math.inf
    n_t = len(res.targets)
    for t in range(n_t):
        for s in range(1, steps + 1):
            caps = []
            for a, k in zip(arms, idx, strict=True):
                qg = res.motions[a.name][k][0 if a.camera else t]
                q0 = res.port_table[a.name]["q_start"][k]
                caps.append(_world_caps(a, res.bases[a.name][k], q0 + s / steps * (qg - q0)))
            for x in range(len(caps)):
                for y in range(x + 1, len(caps)):
                    clear = min(clear, _pair_clearance(caps[x], caps[y]))
    return spacing, clear


def test_feasible_plans_keep_spacing_and_clearance_recomputed(box_plan, robots):
    _, _, res = box_plan
    arms = the_arms(robots)
    for i in range(min(len(res), 4)):
        spacing, clear = _recomputed(res, arms, i, PARAMS.steps)
        assert spacing >= PARAMS.min_spacing
        assert clear >= PARAMS.clearance
        assert res.table["clearance"][i] == pytest.approx(clear, abs=1e-9)
        assert res.table["spacing"][i] == pytest.approx(spacing, abs=1e-12)


def test_a_larger_clearance_rejects_the_plans_that_come_closer(robots, box_plan):
    body, ports, base = box_plan
    cut = float(np.median(base.table["clearance"]))
    params = PlanParams(n_samples=2048, top=20, clearance=cut)
    res = plan_procedure(body, ports, sphere_targets(body, [0, 0, 0]), the_arms(robots),
                         params)
    assert res.meta["n_feasible"] < base.meta["n_feasible"]
    arms = the_arms(robots)
    for i in range(min(len(res), 2)):
        _, clear = _recomputed(res, arms, i, params.steps)
        assert clear >= cut


def test_moving_the_target_moves_the_plan(robots):
    body = box_body()
    ports = grid_ports(body)
    res = plan_procedure(body, ports, sphere_targets(body, [0.03, 0.0, -0.02]),
                         the_arms(robots), PARAMS)
    cam = ports.points[res.plan(0)["ecm"]]
    np.testing.assert_allclose(cam[:2], [0.03, 0.0], atol=1e-12)


def test_the_result_is_the_same_on_two_workers_and_resumes(box_plan, robots, tmp_path):
    body, ports, res = box_plan
    T = sphere_targets(body, [0, 0, 0])
    part = tmp_path / "resume"
    a = plan_procedure(body, ports, T, the_arms(robots), PARAMS, scheduler=None, workers=2,
                       progress=False, resume=part, store=tmp_path / "plan.zarr")
    assert a.equal(res)
    assert len(list(part.iterdir())) == res.meta["survivors"]["ecm"]
    b = plan_procedure(body, ports, T, the_arms(robots), PARAMS, resume=part)
    assert b.equal(res)
    c = load_plan(tmp_path / "plan.zarr")
    assert c.equal(res)


# ---------------------------------------------------------------- the patient's input
def test_open_and_inverted_meshes_are_refused():
    m = trimesh.creation.box(extents=[0.3, 0.3, 0.3])
    with pytest.raises(PlanError, match="open"):
        body_from_mesh(m.vertices, m.faces[:-1])
    with pytest.raises(PlanError, match="inverted"):
        body_from_mesh(m.vertices, m.faces[:, ::-1])
    f = m.faces.copy()
    f[0] = f[0][::-1]
    with pytest.raises(PlanError, match="wound"):
        body_from_mesh(m.vertices, f)


def test_bad_ports_and_targets_are_refused():
    body = box_body()
    with pytest.raises(PlanError, match="flipped"):
        check_ports(body, [[0.0, 0.0, TOP]], [[0.0, 0.0, 1.0]])
    with pytest.raises(PlanError, match="off the body surface"):
        check_ports(body, [[0.0, 0.0, TOP + 0.01]], [[0.0, 0.0, -1.0]])
    with pytest.raises(PlanError, match="deg from"):
        check_ports(body, [[0.0, 0.0, TOP]], [[0.0, math.sin(1.0), -math.cos(1.0)]])
    with pytest.raises(PlanError, match="outside the body"):
        targets_in(body, [[0.0, 0.0, 0.2]])


def test_sampled_ports_keep_their_spacing_and_inward_normals():
    body = box_body()
    ports = sample_ports(body, 0.02, Box((-0.15, -0.15, TOP - 1e-3), (0.15, 0.15, TOP + 1e-3)),
                         up=(0.0, 0.0, 1.0))
    P = ports.points
    d = np.linalg.norm(P[:, None] - P[None], axis=2) + np.eye(len(P))
    assert d.min() >= 0.02 * (1 - 1e-9)
    np.testing.assert_allclose(ports.inward, np.tile([0, 0, -1.0], (len(P), 1)), atol=1e-12)
    np.testing.assert_allclose(P[:, 2], TOP, atol=1e-12)
    assert len(P) > 100  # the face is 30 cm square: ~15 x 15 ports at 2 cm
    check_ports(body, P, ports.inward)  # on the surface, inward


def test_the_example_body_mesh_is_closed(tmp_path):
    from pathlib import Path

    p = Path(__file__).resolve().parents[2] / "examples" / "torso.stl"
    body = load_body(p)
    assert body.volume > 0
    assert body.inside([[0.0, 0.0, 0.0]])[0]


# ---------------------------------------------------------------- set-up joints
def test_the_suj_solve_finds_a_port_it_reached(robots):
    _, psm = robots
    suj = dvrk_suj("PSM1")
    q = np.array([0.1, -0.5, -0.8, -0.6, -0.3, -0.4])
    B = suj.base(q)
    X = psm.fk(neutral_q(psm))
    port = B[:3, :3] @ X[psm.arm.rcm_frame, :3, 3] + B[:3, 3]
    n = B[:3, :3] @ X[psm.arm.instrument_frame, :3, :3] @ inward_axis(psm)
    s = suj_setup(suj, psm, port, n)
    assert s.feasible
    Bs = s.base
    np.testing.assert_allclose(Bs[:3, :3] @ X[psm.arm.rcm_frame, :3, 3] + Bs[:3, 3], port,
                               atol=1e-6)
    assert np.all(s.q >= suj.lower) and np.all(s.q <= suj.upper)
    far = suj_setup(suj, psm, port + [3.0, 0.0, 0.0], n)
    assert not far.feasible and far.rcm_error > 0.5
    narrow = dvrk_suj("PSM1", lower=q - 0.01, upper=q + 0.01)
    assert not suj_setup(narrow, psm, port + [0.0, 0.1, 0.0], n).feasible
    with pytest.raises(PlanError, match="no dVRK SUJ"):
        dvrk_suj("PSM9")


def test_the_broad_phase_gives_the_brute_force_clearance():
    from rcmarm.plan.search import capsule_clearance, min_clearance

    rng = np.random.default_rng(3)
    A1 = rng.normal(size=(2, 3, 5, 3)) * 0.1
    B1 = A1 + rng.normal(size=A1.shape) * 0.05
    A2 = rng.normal(size=(40, 2, 3, 4, 3)) * 0.1
    B2 = A2 + rng.normal(size=A2.shape) * 0.05
    R1, R2 = rng.uniform(0.001, 0.03, 5), rng.uniform(0.001, 0.03, 4)
    ref = capsule_clearance(A1[None], B1[None], R1, A2, B2, R2).reshape(40, -1).min(axis=1)
    got = min_clearance(A1, B1, R1, A2, B2, R2)
    assert np.any(ref < 0) and np.any(ref > 0)  # some intersect, some do not
    np.testing.assert_array_equal(got, ref)
    # and the brute force against one pair by hand: two parallel capsules 5 cm apart
    a = np.array([[[0.0, 0, 0]]])
    b = np.array([[[0.0, 0, 1]]])
    c = capsule_clearance(a, b, np.array([0.01]), a + [0.05, 0, 0], b + [0.05, 0, 0],
                          np.array([0.02]))
    assert float(c.min()) == pytest.approx(0.02, abs=1e-15)


def test_a_plan_on_set_up_joints_puts_each_rcm_on_its_port(robots):
    ecm, psm = robots
    body = box_body()
    g = np.arange(-3, 4) * 0.03
    P = np.array([[x, 0.0, TOP] for x in g] + [[0.0, y, TOP] for y in g if y != 0])
    ports = check_ports(body, P, np.tile([0.0, 0.0, -1.0], (len(P), 1)))
    arms = [PlanArm("ecm", ecm, camera=True, side=(1.0, 0.0, 0.0)),
            PlanArm("psm1", psm, suj=dvrk_suj("PSM1")),
            PlanArm("psm2", psm, suj=dvrk_suj("PSM2"))]
    res = plan_procedure(body, ports, targets_in(body, [[0.0, 0.0, 0.0]]), arms,
                         PlanParams(n_samples=1024, top=5))
    assert len(res) > 0
    plan = res.plan(0)
    X = psm.fk(neutral_q(psm))
    for name, suj in (("psm1", arms[1].suj), ("psm2", arms[2].suj)):
        k = plan[name]
        q = res.suj_q[name][k]
        assert np.all(q >= suj.lower) and np.all(q <= suj.upper)
        B = suj.base(q)  # the cart is the patient frame here
        np.testing.assert_allclose(B, res.bases[name][k], atol=1e-12)
        np.testing.assert_allclose(B[:3, :3] @ X[psm.arm.rcm_frame, :3, 3] + B[:3, 3],
                                   ports.points[k], atol=1e-4)


def test_the_planner_refuses_bad_input(robots):
    from rcmarm.plan.patient import Ports

    body = box_body()
    ports = grid_ports(body, half=1)
    T = sphere_targets(body, [0, 0, 0])
    arms = the_arms(robots)
    flipped = Ports(ports.points, -ports.inward)
    with pytest.raises(PlanError, match="flipped"):
        plan_procedure(body, flipped, T, arms, PARAMS)
    with pytest.raises(PlanError, match="outside the body"):
        plan_procedure(body, ports, [[0.0, 0.0, 0.3]], arms, PARAMS)
    with pytest.raises(PlanError, match="min_spacing"):
        plan_procedure(body, ports, T, arms, PlanParams(min_spacing=-0.01))
    with pytest.raises(PlanError, match="triangulation band"):
        plan_procedure(body, ports, T, arms, PlanParams(triangulation=(1.0, 0.5)))
    with pytest.raises(PlanError, match="exactly one camera"):
        plan_procedure(body, ports, T, [arms[1], arms[2]], PARAMS)
