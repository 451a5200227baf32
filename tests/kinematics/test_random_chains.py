"""Generic FK and Jacobians on random URDF trees (hypothesis), against Pinocchio and FD.

Each example is URDF text with 1..12 joints of random types (revolute, continuous, prismatic,
fixed), random origins and rpy, random non-normalized axes, side branches, mimic joints
(including mimics of mimics), written in a shuffled file order.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import PinRef, fd_jacobian, random_q, reference_q_urdf
from rcmarm import Robot
from rcmarm.model import parse_urdf_string

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
SETTINGS = settings(max_examples=120, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _fl(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _vec(lo: float, hi: float):
    return st.tuples(_fl(lo, hi), _fl(lo, hi), _fl(lo, hi))


@st.composite
def urdf_trees(draw) -> str:
    n = draw(st.integers(1, 12))
    links = ["L0"]
    joints: list[str] = []
    moving: list[str] = []
    for i in range(1, n + 1):
        jtype = draw(st.sampled_from(JOINT_TYPES))
        parent = draw(st.sampled_from(links)) if draw(st.integers(0, 3)) == 0 else links[-1]
        child = f"L{i}"
        xyz = draw(_vec(-1.0, 1.0))
        rpy = draw(_vec(-math.pi, math.pi))
        axis = draw(_vec(-2.0, 2.0).filter(lambda a: math.hypot(*a) > 0.1))
        # Pinocchio's URDF parser snaps an axis within ~1e-12 of a coordinate axis to it
        # (rcmarm keeps the component); keep clear of that band so the oracle is exact.
        axis = tuple(0.0 if abs(c) < 1e-6 else c for c in axis)
        parts = [f'<joint name="J{i}" type="{jtype}">', f'<parent link="{parent}"/>',
                 f'<child link="{child}"/>',
                 f'<origin xyz="{xyz[0]!r} {xyz[1]!r} {xyz[2]!r}" '
                 f'rpy="{rpy[0]!r} {rpy[1]!r} {rpy[2]!r}"/>']
        if jtype != "fixed":
            parts.append(f'<axis xyz="{axis[0]!r} {axis[1]!r} {axis[2]!r}"/>')
            mimic = moving and draw(st.integers(0, 3)) == 0
            if mimic:
                src = draw(st.sampled_from(moving))
                mult, off = draw(_fl(-2.0, 2.0)), draw(_fl(-1.0, 1.0))
                parts.append(f'<mimic joint="{src}" multiplier="{mult!r}" offset="{off!r}"/>')
            if jtype in ("revolute", "prismatic"):
                if mimic:  # wide, so that the limits mapped to the source leave a range
                    lo, hi = -1e3, 1e3
                else:
                    lo, hi = draw(_fl(-3.0, -0.01)), draw(_fl(0.01, 3.0))
                parts.append(f'<limit lower="{lo!r}" upper="{hi!r}" effort="1" velocity="1"/>')
            moving.append(f"J{i}")
        parts.append("</joint>")
        joints.append("".join(parts))
        links.append(child)
    order = draw(st.permutations(range(len(joints))))
    link_order = draw(st.permutations(links))
    body = "".join(f'<link name="{n}"/>' for n in link_order)
    body += "".join(joints[k] for k in order)
    return f'<?xml version="1.0"?>\n<robot name="random">{body}</robot>'


def _load(xml: str) -> Robot:
    return Robot(parse_urdf_string(xml))


@SETTINGS
@given(xml=urdf_trees(), seed=st.integers(0, 2**32 - 1))
def test_fk_matches_pinocchio(xml, seed):
    robot = _load(xml)
    ref = PinRef(robot, xml=xml)
    rng = np.random.default_rng(seed)
    links = list(robot.frame_names)
    for q in random_q(robot, rng, 3):
        X = robot.fk(q)
        P = ref.poses(reference_q_urdf(robot, q, xml=xml), links)
        for i, name in enumerate(links):
            np.testing.assert_allclose(X[i], P[name], rtol=0, atol=1e-12)


@SETTINGS
@given(xml=urdf_trees(), seed=st.integers(0, 2**32 - 1))
def test_jacobian_matches_fd_and_pinocchio(xml, seed):
    robot = _load(xml)
    ref = PinRef(robot, xml=xml)
    rng = np.random.default_rng(seed)
    q = random_q(robot, rng)
    qu = reference_q_urdf(robot, q, xml=xml)
    for name in robot.frame_names:
        J = robot.jacobian(q, name)
        Jfd = fd_jacobian(lambda qq, name=name: robot.pose(qq, name), q)
        np.testing.assert_allclose(J, Jfd, rtol=0, atol=1e-6)
        np.testing.assert_allclose(J, ref.jacobian(qu, name) @ robot.coupling.A, rtol=0,
                                   atol=1e-12)


@SETTINGS
@given(xml=urdf_trees(), seed=st.integers(0, 2**32 - 1))
def test_fk_batch_equals_looping_fk(xml, seed):
    robot = _load(xml)
    Q = random_q(robot, np.random.default_rng(seed), 4)
    Xb = robot.fk_batch(Q)
    for k in range(4):
        np.testing.assert_allclose(Xb[k], robot.fk(Q[k]), rtol=0, atol=1e-13)
    f = robot.frame_names[-1]
    np.testing.assert_allclose(robot.fk_batch(Q, f), Xb[:, -1], rtol=0, atol=0)


@SETTINGS
@given(xml=urdf_trees())
def test_coupling_is_consistent(xml):
    """q_urdf = A q + b matches the mimic tags resolved by hand; frames are in a tree order
    where every parent precedes its children."""
    robot = _load(xml)
    rng = np.random.default_rng(0)
    q = random_q(robot, rng)
    qu = reference_q_urdf(robot, q, xml=xml)
    np.testing.assert_allclose(robot.q_urdf(q), [qu[n] for n in robot.joint_names],
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(robot.coupling.A @ q + robot.coupling.b, robot.q_urdf(q),
                               atol=1e-12)
    parent = robot.tree.parent
    assert parent[0] == -1
    assert all(0 <= parent[i] < i for i in range(1, len(parent)))
