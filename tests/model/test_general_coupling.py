"""General coupling q_urdf = A q + b (issue #10, point 5): URDF joints driven by several
actuated joints (a differential wrist, a jaw), from the arm TOML's ``terms`` form.

The test arm is the synthetic RCM arm of ``helpers.rcm_arm_urdf`` with a cable-coupled wrist:
three actuated "motor" joints M1, M2, JAW (leaf joints on the instrument link) drive

    wrist pitch J12 = M1 + M2,      wrist yaw J13 = M1 − M2 + 0.1,
    jaw fingers F1  = M1 − M2 + 0.5 JAW + 0.1,   F2 = M1 − M2 − 0.5 JAW + 0.1

(the fingers turn about the yaw axis, each at the yaw angle ± half the jaw opening), beside the
one-source parallelogram J8 = −J7, J9 = J7. The oracles: q_urdf and A written here by hand,
Pinocchio's FK and Jacobian at that q_urdf, finite differences of FK.
"""

from __future__ import annotations

import math
import pickle
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PinRef, fd_jacobian, fd_point_jacobian, rcm_arm_urdf
from rcmarm import Robot, _core
from rcmarm.control import ResolvedRates, TaskPriority
from rcmarm.control.compiled import compile_stack
from rcmarm.exceptions import ArmDescriptionError, CouplingError
from rcmarm.kinematics.jacobian import jacobian_derivative
from rcmarm.model import LinearCoupling, Mimic, parse_urdf_string
from rcmarm.model.coupling import build_coupling
from rcmarm.sim import simulate

TOL = 1e-12

_YAW_ORIGIN = " ".join(repr(float(v)) for v in
                       0.0091 * np.array([-0.1, 0.0, -0.3]) / np.linalg.norm([0.1, 0.0, 0.3]))
_LIM = '<limit lower="{lo}" upper="{hi}" effort="1" velocity="1"/>'


def wrist_arm_urdf() -> str:
    """The synthetic RCM arm plus the motor joints M1, M2, JAW and the jaw fingers F1, F2."""
    extra = []
    for name, link in (("M1", "m1_link"), ("M2", "m2_link"), ("JAW", "jaw_link")):
        lo, hi = (-1, 1) if name == "JAW" else (-2, 2)
        extra.append(f'<link name="{link}"/><joint name="{name}" type="revolute">'
                     f'<parent link="L11"/><child link="{link}"/><origin xyz="0 0.01 0" '
                     f'rpy="0 0 0"/><axis xyz="1 0 0"/>{_LIM.format(lo=lo, hi=hi)}</joint>')
    for name, link in (("F1", "jaw1"), ("F2", "jaw2")):
        extra.append(f'<link name="{link}"/><joint name="{name}" type="revolute">'
                     f'<parent link="L12"/><child link="{link}"/><origin xyz="{_YAW_ORIGIN}" '
                     f'rpy="0 0 0"/><axis xyz="0.3 0 -0.1"/>{_LIM.format(lo=-1.5, hi=1.5)}'
                     '</joint>'
                     f'<link name="{link}_tip"/><joint name="{name}_tip" type="fixed">'
                     f'<parent link="{link}"/><child link="{link}_tip"/>'
                     '<origin xyz="0 0.01 -0.012" rpy="0.1 0.2 0.3"/></joint>')
    return rcm_arm_urdf().replace("</robot>", "".join(extra) + "</robot>")


TOML = """urdf = "wrist_arm.urdf"
eef_frame = "L13"
rcm_frame = "rcm_link"
cartesian_joints = ["J1", "J2"]
roll_joint = "J6"
gripper_joints = ["JAW"]
[coupling]
J8 = { joint = "J7", multiplier = -1.0 }
J9 = { joint = "J7", multiplier = 1.0 }
J12 = { terms = [{ joint = "M1", multiplier = 1.0 }, { joint = "M2", multiplier = 1.0 }] }
J13 = { terms = [{ joint = "M1" }, { joint = "M2", multiplier = -1 }], offset = 0.1 }
F1 = { terms = [{ joint = "M1", multiplier = 1.0 }, { joint = "M2", multiplier = -1.0 },
                { joint = "JAW", multiplier = 0.5 }], offset = 0.1 }
F2 = { terms = [{ joint = "M1", multiplier = 1.0 }, { joint = "M2", multiplier = -1.0 },
                { joint = "JAW", multiplier = -0.5 }], offset = 0.1 }
"""

ACTUATED = ("J1", "J2", "J6", "J7", "J10", "J11", "M1", "M2", "JAW")


def q_urdf_by_hand(q) -> dict[str, float]:
    """Every moving URDF joint's value from the formulas in the module docstring."""
    v = dict(zip(ACTUATED, map(float, q), strict=True))
    m1, m2, jaw = v["M1"], v["M2"], v["JAW"]
    return {**v, "J8": -v["J7"], "J9": v["J7"], "J12": m1 + m2, "J13": m1 - m2 + 0.1,
            "F1": m1 - m2 + 0.5 * jaw + 0.1, "F2": m1 - m2 - 0.5 * jaw + 0.1}


def A_by_hand(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """A and b in the robot's joint orders, from the formulas (not from rcmarm's coupling)."""
    a = {n: i for i, n in enumerate(robot.actuated_joint_names)}
    rows = {n: ({n: 1.0}, 0.0) for n in ACTUATED}
    rows.update({"J8": ({"J7": -1.0}, 0.0), "J9": ({"J7": 1.0}, 0.0),
                 "J12": ({"M1": 1.0, "M2": 1.0}, 0.0), "J13": ({"M1": 1.0, "M2": -1.0}, 0.1),
                 "F1": ({"M1": 1.0, "M2": -1.0, "JAW": 0.5}, 0.1),
                 "F2": ({"M1": 1.0, "M2": -1.0, "JAW": -0.5}, 0.1)})
    A = np.zeros((len(robot.joint_names), robot.n))
    b = np.zeros(len(robot.joint_names))
    for k, name in enumerate(robot.joint_names):
        terms, b[k] = rows[name]
        for j, m in terms.items():
            A[k, a[j]] = m
    return A, b


def write_arm(tmp_path, toml: str = TOML, urdf: str | None = None):
    (tmp_path / "wrist_arm.urdf").write_text(wrist_arm_urdf() if urdf is None else urdf)
    path = tmp_path / "wrist_arm.toml"
    path.write_text(toml)
    return path


def load_arm(tmp_path, toml: str = TOML) -> Robot:
    """The arm; the one expected warning (the multi-source joints' limits) is checked."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = rcmarm.load_robot(write_arm(tmp_path, toml))
    msgs = [str(w.message) for w in caught]
    assert len(msgs) == 1 and "mapped conservatively" in msgs[0], msgs
    return robot


@pytest.fixture(scope="module")
def wrist(tmp_path_factory) -> Robot:
    return load_arm(tmp_path_factory.mktemp("wrist"))


def sample(robot: Robot, rng, n: int | None = None):
    return rng.uniform(robot.lower, robot.upper, size=None if n is None else (n, robot.n))


# ---------------------------------------------------------------- the coupling
def test_the_toml_builds_A_and_b(wrist):
    r = wrist
    assert r.actuated_joint_names == ACTUATED
    A, b = A_by_hand(r)
    np.testing.assert_array_equal(r.coupling.A, A)
    np.testing.assert_array_equal(r.coupling.b, b)
    c, k = r.coupling, r.joint_names.index
    assert not c.one_source
    # one-source joints keep source and multiplier; multi-source joints say -1 and NaN
    assert (c.source[k("J8")], c.multiplier[k("J8")]) == (ACTUATED.index("J7"), -1.0)
    assert c.source[k("J12")] == -1 and math.isnan(c.multiplier[k("J12")])
    assert c.sources(k("F1")) == tuple(ACTUATED.index(n) for n in ("M1", "M2", "JAW"))
    assert c.terms[k("F2")] == ((6, 1.0), (7, -1.0), (8, -0.5))
    m = c.mimics()
    assert m["J8"] == Mimic("J7", -1.0, 0.0)
    assert m["J13"] == LinearCoupling((("M1", 1.0), ("M2", -1.0)), 0.1)
    assert str(m["F2"]) == "1·M1 - 1·M2 - 0.5·JAW + 0.1"


def test_the_arm_is_inferred_through_multi_source_joints(wrist):
    arm, names = wrist.arm, wrist.actuated_joint_names
    assert [names[i] for i in (arm.roll, arm.pitch, arm.insertion, arm.instrument_roll)] == [
        "J6", "J7", "J10", "J11"]
    assert [names[i] for i in arm.wrist] == ["M1", "M2"]  # the sources of J12 and J13
    assert [names[i] for i in arm.gripper] == ["JAW"]
    assert wrist.check_rcm().ok


def test_q_urdf_is_A_q_plus_b(wrist, rng):
    for q in sample(wrist, rng, 20):
        by_hand = q_urdf_by_hand(q)
        np.testing.assert_allclose(wrist.q_urdf(q), [by_hand[n] for n in wrist.joint_names],
                                   rtol=0, atol=1e-15)
    Q = sample(wrist, rng, 7)
    np.testing.assert_allclose(wrist.coupling.to_urdf(Q), Q @ wrist.coupling.A.T
                               + wrist.coupling.b, rtol=0, atol=1e-15)


def test_a_mimic_of_a_multi_source_joint_composes():
    c = build_coupling(["a", "b", "c", "d"],
                       {"c": LinearCoupling((("a", 1.0), ("b", 2.0)), 0.5),
                        "d": Mimic("c", -2.0, 0.1)})
    np.testing.assert_array_equal(c.A, [[1, 0], [0, 1], [1, 2], [-2, -4]])
    np.testing.assert_allclose(c.b, [0, 0, 0.5, -0.9], rtol=0, atol=1e-15)
    assert list(c.source) == [0, 1, -1, -1]
    # a one-term combination is a one-source joint
    c = build_coupling(["a", "b"], {"b": LinearCoupling((("a", 3.0),), 1.0)})
    assert (c.source[1], c.multiplier[1], c.b[1]) == (0, 3.0, 1.0)


# ---------------------------------------------------------------- against Pinocchio and FD
def test_fk_equals_pinocchio(wrist, rng):
    pytest.importorskip("pinocchio")
    ref = PinRef(wrist)
    frames = [n for n in wrist.frame_names if ref.has_frame(n)]
    assert {"L13", "jaw1_tip", "jaw2_tip", "m1_link"} <= set(frames)
    for q in sample(wrist, rng, 20):
        P = ref.poses(q_urdf_by_hand(q), frames)
        X = wrist.fk(q)
        for name in frames:
            np.testing.assert_allclose(X[wrist.frame_id(name)], P[name], rtol=0, atol=TOL)
            np.testing.assert_allclose(wrist.reference.pose(q, name), P[name], rtol=0, atol=TOL)


def test_coupled_jacobian_equals_pinocchio_J_urdf_A_and_fd(wrist, rng):
    pytest.importorskip("pinocchio")
    ref = PinRef(wrist)
    A, _ = A_by_hand(wrist)
    for q in sample(wrist, rng, 10):
        qu = q_urdf_by_hand(q)
        for name in ("L13", "jaw1_tip", "jaw2", "L11"):
            J = wrist.jacobian(q, name)
            np.testing.assert_allclose(J, ref.jacobian(qu, name) @ A, rtol=0, atol=TOL)
            np.testing.assert_allclose(wrist.reference.jacobian(q, name), J, rtol=0, atol=TOL)
            np.testing.assert_allclose(J, fd_point_jacobian(wrist, name, q), rtol=0, atol=1e-6)
        pt = rng.uniform(-0.05, 0.05, 3)
        np.testing.assert_allclose(wrist.jacobian(q, "jaw1", pt),
                                   ref.jacobian(qu, "jaw1", pt) @ A, rtol=0, atol=TOL)


def test_the_arm_jacobians_sum_over_the_wrist_joints(wrist, rng):
    """J_rcm and J_all (geometric): the matching columns of the frame Jacobian, though M1 and
    M2 each turn two wrist joints at different origins."""
    arm = wrist.arm
    for q in sample(wrist, rng, 10):
        J = wrist.jacobian(q, arm.eef_frame)
        for which in ("rcm", "all"):
            np.testing.assert_allclose(wrist.arm_jacobian(q, which),
                                       J[:, list(arm.indices(which))], rtol=0, atol=TOL)


def test_jacobian_derivative_equals_fd(wrist, rng):
    h = 1e-6
    for q in sample(wrist, rng, 4):
        X = wrist.reference.fk(q)
        dJ = jacobian_derivative(wrist.tree, wrist.coupling, X, wrist.arm.eef_frame)
        for a in range(wrist.n):
            dq = np.zeros(wrist.n)
            dq[a] = h
            fd = (wrist.jacobian(q + dq, "L13") - wrist.jacobian(q - dq, "L13")) / (2 * h)
            np.testing.assert_allclose(dJ[a], fd, rtol=0, atol=1e-6)


# ---------------------------------------------------------------- the compiled core
def test_compiled_equals_reference_single_and_batch(wrist, rng):
    r = wrist
    for q in sample(r, rng, 20):
        X = r.fk(q)
        np.testing.assert_allclose(X, r.reference.fk(q), rtol=0, atol=TOL)
        for f in range(r.n_frames):
            np.testing.assert_array_equal(r.pose(q, f), X[f])
            np.testing.assert_allclose(r.jacobian(q, f), r.reference.jacobian(q, f),
                                       rtol=0, atol=TOL)
        pt = rng.uniform(-0.1, 0.1, 3)
        np.testing.assert_allclose(r.jacobian(q, "jaw2_tip", pt),
                                   r.reference.jacobian(q, "jaw2_tip", pt), rtol=0, atol=TOL)
    Q = sample(r, rng, 37)  # not a multiple of the 8 lanes
    kernels = [False, True] if _core.simd() != "baseline" else [False]
    try:
        for simd in kernels:
            _core._set_simd(simd)
            np.testing.assert_allclose(r.fk_batch(Q), r.reference.fk_batch(Q), rtol=0, atol=TOL)
            for f in ("L13", "jaw1_tip", "m2_link"):
                np.testing.assert_allclose(r.fk_batch(Q, f), r.reference.fk_batch(Q, f),
                                           rtol=0, atol=TOL)
                np.testing.assert_allclose(r.jacobian_batch(Q, f),
                                           r.reference.jacobian_batch(Q, f), rtol=0, atol=TOL)
    finally:
        _core._set_simd(True)
    fm = pickle.loads(pickle.dumps(r._fast))  # the A argument travels with the model
    np.testing.assert_array_equal(fm.fk_all(Q[0]), r.fk(Q[0]))


def _random_chain(rng, n_joints: int) -> str:
    links = "".join(f'<link name="L{i}"/>' for i in range(n_joints + 1))
    body = ""
    for i in range(n_joints):
        t = "prismatic" if rng.random() < 0.25 else "revolute"
        axis = (["1 0 0", "0 -1 0", "0 0 1"][i % 3] if rng.random() < 0.6
                else " ".join(f"{v:.3f}" for v in rng.normal(size=3)))
        xyz = " ".join(f"{v:.3f}" for v in rng.uniform(-0.2, 0.2, 3))
        rpy = " ".join(f"{v:.3f}" for v in rng.uniform(-1, 1, 3))
        parent = rng.integers(0, i + 1) if rng.random() < 0.3 else i  # a few branches
        body += (f'<joint name="j{i}" type="{t}"><parent link="L{parent}"/>'
                 f'<child link="L{i + 1}"/><origin xyz="{xyz}" rpy="{rpy}"/>'
                 f'<axis xyz="{axis}"/></joint>')
    return f'<robot name="chain">{links}{body}</robot>'


@pytest.mark.filterwarnings("ignore::rcmarm.RcmarmWarning")  # unlimited joints, shared limits
@pytest.mark.parametrize("seed", range(6))
def test_random_trees_with_multi_source_joints(seed):
    """Random trees, half their joints coupled (several sources, one source with ±1 beside
    them, so that the shared sin/cos path and the general path meet), compiled vs numpy."""
    rng = np.random.default_rng(seed)
    nj = int(rng.integers(6, 16))
    names = [f"j{i}" for i in range(nj)]
    coupled = set(rng.choice(nj, size=nj // 2, replace=False).tolist()) - {0}
    act = [n for i, n in enumerate(names) if i not in coupled]
    table: dict[str, Mimic | LinearCoupling] = {}
    for i in sorted(coupled):
        if rng.random() < 0.25:
            table[names[i]] = Mimic(str(rng.choice(act)), float(rng.choice([1.0, -1.0])))
        else:
            k = int(rng.integers(2, min(4, len(act)) + 1))
            srcs = rng.choice(act, size=k, replace=False)
            table[names[i]] = LinearCoupling(
                tuple((str(s), float(rng.normal())) for s in srcs), float(rng.normal()) * 0.1)
    r = Robot(parse_urdf_string(_random_chain(rng, nj)), coupling=table)
    assert r.n == len(act)
    Q = rng.uniform(-2, 2, size=(19, r.n))
    np.testing.assert_allclose(r.coupling.to_urdf(Q), Q @ r.coupling.A.T + r.coupling.b,
                               rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.fk_batch(Q), r.reference.fk_batch(Q), rtol=0, atol=TOL)
    for f in range(r.n_frames):
        np.testing.assert_allclose(r.jacobian_batch(Q, f), r.reference.jacobian_batch(Q, f),
                                   rtol=0, atol=TOL)
    for q in Q[:3]:
        np.testing.assert_allclose(r.jacobian(q, r.n_frames - 1),
                                   fd_jacobian(lambda x: r.pose(x, r.n_frames - 1), q),
                                   rtol=0, atol=1e-6)


@pytest.mark.filterwarnings("ignore::rcmarm.RcmarmWarning")
def test_zero_multipliers_in_a_combination(rng):
    """A combination with a zero term (one source left in A) and one with only zero terms (a
    constant joint): compiled vs numpy, and the limits of the first map exactly."""
    xml = _random_chain(np.random.default_rng(3), 6).replace(
        "</joint>", '<limit lower="-1" upper="1" effort="1" velocity="2"/></joint>')
    table = {"j2": LinearCoupling((("j0", 0.5), ("j1", 0.0)), 0.1),
             "j4": LinearCoupling((("j0", 0.0), ("j3", 0.0)), 0.3)}
    r = Robot(parse_urdf_string(xml), coupling=table)
    c = r.coupling
    assert c.source[2] == -1 and c.sources(2) == (0, 1) and c.sources(4) == (0, 2)
    np.testing.assert_array_equal(c.A[[2, 4]], [[0.5, 0, 0, 0], [0, 0, 0, 0]])
    # j0 in [-1, 1] and 0.5 j0 + 0.1 in [-1, 1]: j0 in [-1, 1]; its velocity min(2, 2 / 0.5)
    assert (r.lower[0], r.upper[0], r.velocity_limit[0]) == (-1.0, 1.0, 2.0)
    Q = rng.uniform(-1, 1, size=(11, r.n))
    np.testing.assert_allclose(r.q_urdf(Q[0])[[2, 4]], [0.5 * Q[0, 0] + 0.1, 0.3], atol=1e-15)
    np.testing.assert_allclose(r.fk_batch(Q), r.reference.fk_batch(Q), rtol=0, atol=TOL)
    for f in range(r.n_frames):
        np.testing.assert_allclose(r.jacobian_batch(Q, f), r.reference.jacobian_batch(Q, f),
                                   rtol=0, atol=TOL)
        np.testing.assert_allclose(r.jacobian(Q[1], f), r.reference.jacobian(Q[1], f),
                                   rtol=0, atol=TOL)


# ---------------------------------------------------------------- limits
def test_limits_of_multi_source_joints_are_mapped_conservatively(wrist, rng):
    r, i = wrist, wrist.actuated_joint_names.index
    # one-source joints keep the exact mapping: J7, J8 = −J7, J9 = J7 all in [−1, 1]
    assert (r.lower[i("J7")], r.upper[i("J7")]) == (-1.0, 1.0)
    # J12 = M1 + M2 in [-1, 1] and J13 = M1 − M2 + 0.1: each source gets half the room about
    # q = 0; F1, F2 (three sources, room 1.6 below and 1.4 above) a third
    np.testing.assert_allclose([r.lower[i("M1")], r.upper[i("M1")]], [-0.5, 0.45], atol=1e-15)
    np.testing.assert_allclose([r.lower[i("M2")], r.upper[i("M2")]], [-0.45, 0.5], atol=1e-15)
    np.testing.assert_allclose([r.lower[i("JAW")], r.upper[i("JAW")]], [-1.4 / 1.5, 1.4 / 1.5],
                               atol=1e-15)
    np.testing.assert_allclose(r.velocity_limit[[i("M1"), i("M2")]], [1 / 3, 1 / 3])
    np.testing.assert_allclose(r.velocity_limit[i("JAW")], 1 / 1.5)
    # every corner of the box keeps every URDF joint within its limits
    lim = {j.name: (j.lower, j.upper) for j in r.urdf.joints if j.type != "fixed"}
    lo_u = np.array([lim[n][0] for n in r.joint_names])
    hi_u = np.array([lim[n][1] for n in r.joint_names])
    idx = [i("M1"), i("M2"), i("JAW")]
    for corner in np.array(np.meshgrid(*[[0, 1]] * 3)).reshape(3, -1).T:
        q = r.home.copy()
        q[idx] = np.where(corner, r.upper[idx], r.lower[idx])
        qu = r.q_urdf(q)
        assert np.all(qu >= lo_u - 1e-12) and np.all(qu <= hi_u + 1e-12), (corner, qu)
    # and the limits hold along a run
    for q in sample(r, rng, 200):
        qu = r.q_urdf(q)
        assert np.all(qu >= lo_u - 1e-12) and np.all(qu <= hi_u + 1e-12)


def test_a_joint_outside_its_range_at_zero_is_not_mapped(tmp_path):
    toml = TOML.replace("{ joint = \"JAW\", multiplier = 0.5 }], offset = 0.1",
                        "{ joint = \"JAW\", multiplier = 0.5 }], offset = 1.7")
    with pytest.warns(rcmarm.RcmarmWarning) as rec:
        r = rcmarm.load_robot(write_arm(tmp_path, toml))
    msg = " ".join(str(w.message) for w in rec)
    assert "'F1' (M1, M2, JAW) are not mapped" in msg and "'J12' (M1, M2)" in msg
    i = r.actuated_joint_names.index
    # F1's range is not applied, only its velocity: the rest is as before
    np.testing.assert_allclose([r.lower[i("M1")], r.upper[i("M1")]], [-0.5, 0.45], atol=1e-15)
    np.testing.assert_allclose(r.velocity_limit[i("M1")], 1 / 3)


# ---------------------------------------------------------------- control
def test_compiled_steps_equal_the_reference(wrist, rng):
    arm = wrist.arm
    X0 = wrist.pose(wrist.home, arm.eef_frame)
    for mode in ("spherical", "full"):
        fast, ref = ResolvedRates(mode, backend="fast"), ResolvedRates(mode, backend="reference")
        for _ in range(10):
            q = np.clip(wrist.home + rng.uniform(-0.2, 0.2, wrist.n), wrist.lower, wrist.upper)
            X = X0.copy()
            X[:3, 3] += rng.normal(size=3) * 0.01
            a, b = fast.step(wrist, q, X), ref.step(wrist, q, X)
            assert a.status == b.status
            np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-9)
            np.testing.assert_allclose(a.qd, b.qd, rtol=0, atol=1e-9)
    # a stack with the manipulability gradient (the compiled task sums over the terms)
    ref_tp = TaskPriority.from_spec("rcm,pose,manipulability", backend="reference")
    kern = compile_stack(wrist, ref_tp.tasks, ref_tp.params, ref_tp.solver)
    for _ in range(10):
        q = np.clip(wrist.home + rng.uniform(-0.3, 0.3, wrist.n), wrist.lower, wrist.upper)
        X = wrist.pose(q, arm.eef_frame).copy()
        X[:3, 3] += rng.normal(size=3) * 0.005
        ref_tp.reset(wrist, q)
        for k, t in enumerate(ref_tp.tasks):
            kern.set_state(k, ref_tp.incision_point if t.type_name == "rcm" else None)
        a, b = kern.step(q, X), ref_tp._step_reference(wrist, q, X)
        assert a.status == b.status
        np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.qd, b.qd, rtol=0, atol=1e-9)


@pytest.mark.parametrize("mode", ["spherical", "full"])
def test_a_simulated_reach_converges(wrist, mode):
    q0 = wrist.home
    X = wrist.pose(q0, wrist.arm.eef_frame).copy()
    X[:3, 3] += [0.01, 0.005, -0.01]
    Rz = np.array([[math.cos(0.1), -math.sin(0.1), 0], [math.sin(0.1), math.cos(0.1), 0],
                   [0, 0, 1]])
    X[:3, :3] = Rz @ X[:3, :3]
    res = simulate(wrist, q0, X, mode=mode, max_time=5.0)
    assert res.converged, res.reason
    assert res.rcm_drift < 1e-6
    assert all(wrist.within_limits(q, tol=1e-9) for q in res.q)
    i = wrist.actuated_joint_names.index("JAW")
    assert np.all(res.q[:, i] == q0[i])  # the gripper is never driven


# ---------------------------------------------------------------- bad tables
_T12 = 'J12 = { terms = [{ joint = "M1", multiplier = 1.0 }, { joint = "M2", multiplier = 1.0 }] }'

BAD_TOML = {
    "multiplier a bool": (_T12.replace("multiplier = 1.0 }]", "multiplier = true }]"),
                          ArmDescriptionError, "must be numbers"),
    "multiplier a string": (_T12.replace("multiplier = 1.0 }]", 'multiplier = "one" }]'),
                            ArmDescriptionError, "must be numbers"),
    "multiplier NaN": (_T12.replace("multiplier = 1.0 }]", "multiplier = nan }]"),
                       ArmDescriptionError, "NaN or inf"),
    "offset inf": (_T12.replace("}] }", "}], offset = inf }"), ArmDescriptionError,
                   "NaN or inf"),
    "offset a bool": (_T12.replace("}] }", "}], offset = false }"), ArmDescriptionError,
                      "must be numbers"),
    "no terms": ("J12 = { terms = [] }", ArmDescriptionError, "non-empty list"),
    "terms not a list": ('J12 = { terms = "M1" }', ArmDescriptionError, "non-empty list"),
    "joint and terms": (_T12.replace("{ terms", '{ joint = "M1", terms'), ArmDescriptionError,
                        "must be { joint"),
    "neither": ("J12 = { offset = 1.0 }", ArmDescriptionError, "must be { joint"),
    "term without joint": ("J12 = { terms = [{ multiplier = 1.0 }] }", ArmDescriptionError,
                           "term 0 must be"),
    "term unknown key": (_T12.replace('"M2", multiplier', '"M2", mult'), ArmDescriptionError,
                         "term 1: unknown keys ['mult']"),
    "terms unknown key": (_T12.replace("}] }", "}], scale = 2 }"), ArmDescriptionError,
                          "unknown keys ['scale']"),
    "a joint twice": (_T12.replace('"M2"', '"M1"'), ArmDescriptionError, "named in two terms"),
    "unknown joint": (_T12.replace('"M2"', '"M9"'), CouplingError,
                      "the term 'M9' is not a moving joint"),
    "a coupled joint": (_T12.replace('"M2"', '"J8"'), CouplingError,
                        "the term 'J8' is a coupled joint (it follows -1·J7)"),
    "itself": (_T12.replace('"M2"', '"J12"'), CouplingError, "names the joint itself"),
    "a fixed joint": (_T12.replace('"M2"', '"rcm_fixed"'), CouplingError,
                      "mimics the fixed joint 'rcm_fixed'"),
    "a cycle": (_T12.replace('"M2"', '"J13"').replace("J12 = ", "J12 = ")
                + '\nJ13 = { terms = [{ joint = "J12" }] }', CouplingError,
                "is a coupled joint"),
}


@pytest.mark.parametrize("key", BAD_TOML)
def test_bad_coupling_tables_give_clear_errors(tmp_path, key):
    line, exc, words = BAD_TOML[key]
    base = TOML.split("[coupling]")[0] + "[coupling]\n"
    toml = base + 'J8 = { joint = "J7", multiplier = -1.0 }\n' + line + "\n"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        with pytest.raises(exc) as e:
            rcmarm.load_robot(write_arm(tmp_path, toml))
    assert words in str(e.value), str(e.value)


def test_an_arm_part_naming_a_multi_source_joint_is_refused(tmp_path):
    toml = TOML.replace('gripper_joints = ["JAW"]', 'gripper_joints = ["JAW"]\n'
                        'wrist_joints = ["J12", "M2"]')
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        with pytest.raises(ArmDescriptionError, match=r"wrist joint 'J12' is a coupled joint "
                           r"\(J12 = 1·M1 \+ 1·M2\); name one of its sources 'M1', 'M2'"):
            rcmarm.load_robot(write_arm(tmp_path, toml))


def test_cli_info_shows_the_terms(tmp_path, capsys):
    from rcmarm.cli import main

    path = write_arm(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        assert main(["info", str(path)]) == 0
        out = capsys.readouterr().out
        assert "= 1·M1 - 1·M2 + 0.1" in out and "= -1·J7" in out
        assert main(["info", str(path), "--json"]) == 0
    import json

    d = json.loads(capsys.readouterr().out)
    j = {x["name"]: x for x in d["joints"]}
    assert j["F1"]["coupling"] == {"terms": [{"joint": "M1", "multiplier": 1.0},
                                             {"joint": "M2", "multiplier": -1.0},
                                             {"joint": "JAW", "multiplier": 0.5}],
                                   "offset": 0.1}
    assert j["J8"]["coupling"] == {"joint": "J7", "multiplier": -1.0, "offset": 0.0}
