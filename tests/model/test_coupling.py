"""Joint coupling q_urdf = A q + b (eq. 2): mimic tags, TOML coupling, limits through it."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PinRef, fd_jacobian, random_q, reference_q_urdf, write_rcm_arm
from rcmarm import Robot
from rcmarm.model import Mimic, parse_urdf_string
from rcmarm.model.coupling import build_coupling


def _chain(joints: list[tuple[str, str, str]]) -> str:
    """A serial chain; each joint (name, type, extra XML), origins offset so FK is not trivial."""
    links = "".join(f'<link name="L{i}"/>' for i in range(len(joints) + 1))
    body = ""
    for i, (name, jtype, extra) in enumerate(joints):
        body += (f'<joint name="{name}" type="{jtype}"><parent link="L{i}"/>'
                 f'<child link="L{i + 1}"/><origin xyz="0.1 {0.05 * i} 0.2" rpy="0.3 -0.2 0.1"/>'
                 f'<axis xyz="{1 + i % 2} 0.5 1"/>{extra}</joint>')
    return f'<robot name="c">{links}{body}</robot>'


LIM = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'


def test_eq2_coupling_matrix_of_arm_v1(arm_v1):
    """A for the bundled arm is exactly the document's 13×11 matrix, b = 0."""
    A = np.zeros((13, 11))
    A[:6, :6] = np.eye(6)
    A[6:9, 6] = [1.0, -1.0, 1.0]
    A[9:, 7:] = np.eye(4)
    assert arm_v1.coupling.A.shape == (13, 11)
    np.testing.assert_array_equal(arm_v1.coupling.A, A)
    np.testing.assert_array_equal(arm_v1.coupling.b, np.zeros(13))
    assert arm_v1.joint_names == tuple(f"Joint{i}" for i in range(1, 14))
    assert arm_v1.actuated_joint_names == (*(f"Joint{i}" for i in range(1, 8)), "Joint10",
                                           "Joint11", "Joint12", "Joint13")


def test_arm_v1_coupling_comes_from_the_toml(arm_v1):
    assert all(j.mimic is None for j in arm_v1.urdf.joints)
    assert arm_v1.coupling.mimics() == {"Joint8": Mimic("Joint7", -1.0, 0.0),
                                        "Joint9": Mimic("Joint7", 1.0, 0.0)}


def test_psm_coupling(psm):
    """pitch_2, pitch_3, pitch_6 = +pitch; pitch_4, pitch_5 = −pitch (the pitch_4 and pitch_6
    mimics are written on a chain, but each copies `pitch` directly); jaw_1/2 = ±0.5 jaw."""
    m = psm.coupling.mimics()
    assert {k: (v.joint, v.multiplier) for k, v in m.items()} == {
        "pitch_2": ("pitch", 1.0), "pitch_3": ("pitch", 1.0), "pitch_4": ("pitch", -1.0),
        "pitch_5": ("pitch", -1.0), "pitch_6": ("pitch", 1.0), "jaw_1": ("jaw", 0.5),
        "jaw_2": ("jaw", -0.5)}


def test_mimic_of_a_mimic_resolves(rng):
    xml = _chain([("j1", "revolute", LIM),
                  ("j2", "prismatic", '<mimic joint="j1" multiplier="2" offset="0.1"/>'
                   '<limit lower="-9" upper="9" effort="1" velocity="1"/>'),
                  ("j3", "revolute", '<mimic joint="j2" multiplier="-0.5" offset="0.3"/>'
                   '<limit lower="-9" upper="9" effort="1" velocity="1"/>'),
                  ("j4", "continuous", '<mimic joint="j3" multiplier="3"/>')])
    robot = Robot(parse_urdf_string(xml))
    c = robot.coupling
    assert c.actuated_joint_names == ("j1",)
    # q2 = 2 q1 + 0.1; q3 = −0.5 q2 + 0.3 = −q1 + 0.25; q4 = 3 q3 = −3 q1 + 0.75
    np.testing.assert_allclose(c.A[:, 0], [1.0, 2.0, -1.0, -3.0], atol=1e-15)
    np.testing.assert_allclose(c.b, [0.0, 0.1, 0.25, 0.75], atol=1e-15)
    ref = PinRef(robot, xml=xml)
    for q in random_q(robot, rng, 20):
        qu = reference_q_urdf(robot, q, xml=xml)
        np.testing.assert_allclose(robot.q_urdf(q), [qu[n] for n in robot.joint_names],
                                   atol=1e-15)
        P = ref.poses(qu, robot.frame_names)
        for i, n in enumerate(robot.frame_names):
            np.testing.assert_allclose(robot.fk(q)[i], P[n], rtol=0, atol=1e-12)
        J = robot.jacobian(q, "L4")
        np.testing.assert_allclose(J, fd_jacobian(lambda qq: robot.pose(qq, "L4"), q), atol=1e-6)
        np.testing.assert_allclose(J, ref.jacobian(qu, "L4") @ c.A, atol=1e-12)


def test_continuous_mimic_of_a_revolute_source(rng):
    """Pinocchio's mimic=True refuses this (the PSM's pitch_2..6); rcmarm treats both as one
    angle. Compared with Pinocchio loaded with mimic=False, (cos, sin) filled by hand."""
    xml = _chain([("src", "revolute", LIM),
                  ("cont", "continuous", '<mimic joint="src" multiplier="-1.5" offset="0.2"/>'),
                  ("tail", "revolute", LIM)])
    robot = Robot(parse_urdf_string(xml))
    assert robot.actuated_joint_names == ("src", "tail")
    ref = PinRef(robot, xml=xml)
    assert ref.model.joints[ref.model.getJointId("cont")].nq == 2
    for q in random_q(robot, rng, 20):
        qu = reference_q_urdf(robot, q, xml=xml)
        assert qu["cont"] == pytest.approx(-1.5 * q[0] + 0.2)
        np.testing.assert_allclose(robot.pose(q, "L3"), ref.poses(qu, ["L3"])["L3"], atol=1e-12)
        np.testing.assert_allclose(robot.jacobian(q, "L3"),
                                   fd_jacobian(lambda qq: robot.pose(qq, "L3"), q), atol=1e-6)


def test_toml_coupling_without_mimic_tags(tmp_path, rng):
    """The same arm coupled by its TOML [coupling] table (no <mimic> in the URDF) and by mimic
    tags written as a mimic of a mimic (J9 mimics J8 mimics J7): same A, same FK."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    by_toml = write_rcm_arm(tmp_path / "a", mimic_tags=False)
    by_tags = write_rcm_arm(tmp_path / "b", mimic_tags=True)
    assert all(j.mimic is None for j in by_toml.urdf.joints)
    assert by_toml.actuated_joint_names == by_tags.actuated_joint_names
    np.testing.assert_array_equal(by_toml.coupling.A, by_tags.coupling.A)
    names = by_toml.joint_names
    assert by_toml.coupling.A[names.index("J8"), by_toml.joint_id("J7")] == -1.0
    assert by_toml.coupling.A[names.index("J9"), by_toml.joint_id("J7")] == 1.0
    for q in random_q(by_toml, rng, 10):
        np.testing.assert_allclose(by_toml.fk(q), by_tags.fk(q), atol=0)


def test_toml_coupling_replaces_a_mimic_tag_with_a_warning():
    xml = _chain([("j1", "revolute", LIM), ("j2", "revolute", LIM + '<mimic joint="j1"/>')])
    with pytest.warns(rcmarm.RcmarmWarning, match="replaces"):
        robot = Robot(parse_urdf_string(xml), coupling={"j2": Mimic("j1", 2.0)})
    assert robot.coupling.A[1, 0] == 2.0


def test_coupling_of_an_unknown_joint():
    xml = _chain([("j1", "revolute", LIM)])
    with pytest.raises(rcmarm.CouplingError, match="'ghost'"):
        Robot(parse_urdf_string(xml), coupling={"ghost": Mimic("j1")})


def test_limits_are_mapped_through_the_coupling():
    """lower ≤ m q + b ≤ upper for every coupled joint narrows the source's range; a negative
    multiplier swaps the bounds; velocity limits divide by |m|."""
    xml = _chain([("j1", "revolute", LIM),
                  ("j2", "revolute", '<mimic joint="j1" multiplier="-2" offset="0.5"/>'
                   '<limit lower="-1" upper="1" effort="1" velocity="1"/>'),
                  ("j3", "prismatic", '<mimic joint="j1" multiplier="0.5"/>'
                   '<limit lower="-0.4" upper="9" effort="1" velocity="0.2"/>')])
    robot = Robot(parse_urdf_string(xml))
    # j2: −1 ≤ −2q + 0.5 ≤ 1 → −0.25 ≤ q ≤ 0.75; j3: −0.4 ≤ 0.5 q → q ≥ −0.8
    assert robot.lower[0] == pytest.approx(-0.25)
    assert robot.upper[0] == pytest.approx(0.75)
    # velocity: min(1, 1/2, 0.2/0.5)
    assert robot.velocity_limit[0] == pytest.approx(0.4)


def test_limits_leaving_no_range():
    xml = _chain([("j1", "revolute", '<limit lower="0" upper="1"/>'),
                  ("j2", "revolute", '<mimic joint="j1" offset="5"/><limit lower="-1" upper="1"/>')])
    with pytest.raises(rcmarm.CouplingError, match="no range"):
        Robot(parse_urdf_string(xml))


def test_mapped_limits_hold_for_every_model(model):
    """At the actuated bounds every URDF joint is within its own URDF limits, and each finite
    actuated bound is attained by some URDF joint (the range is the largest allowed)."""
    joints = {j.name: j for j in model.urdf.joints}
    lo_u = np.array([joints[n].lower for n in model.joint_names])
    hi_u = np.array([joints[n].upper for n in model.joint_names])
    A, b = model.coupling.A, model.coupling.b
    for a in range(model.n):
        for bound in (model.lower[a], model.upper[a]):
            if not math.isfinite(bound):
                continue
            q = np.clip(model.home, model.lower, model.upper)
            q[a] = bound
            qu = A @ q + b
            assert np.all(qu >= lo_u - 1e-12) and np.all(qu <= hi_u + 1e-12)
            rows = np.flatnonzero(A[:, a])
            assert np.any(np.isclose(qu[rows], lo_u[rows]) | np.isclose(qu[rows], hi_u[rows]))


def test_build_coupling_directly():
    c = build_coupling(["a", "b", "c"], {"c": Mimic("b", 2.0, 1.0), "b": Mimic("a", -1.0)})
    assert c.actuated_joint_names == ("a",)
    np.testing.assert_array_equal(c.A[:, 0], [1.0, -1.0, -2.0])
    np.testing.assert_array_equal(c.b, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(c.to_urdf(np.array([0.5])), c.A @ [0.5] + c.b)
    np.testing.assert_array_equal(c.to_urdf(np.array([[0.5], [1.0]])),
                                  (c.A @ [[0.5, 1.0]]).T + c.b)
    assert not c.is_identity
    assert build_coupling(["a", "b"], {}).is_identity
    with pytest.raises(rcmarm.CouplingError, match="cycle"):
        build_coupling(["a", "b", "c"], {"b": Mimic("c"), "c": Mimic("b")})
    with pytest.raises(rcmarm.CouplingError, match="finite"):
        build_coupling(["a", "b"], {"b": Mimic("a", math.nan)})
    with pytest.raises(rcmarm.CouplingError, match="not a moving joint"):
        build_coupling(["a"], {"z": Mimic("a")})


def test_coupling_arrays_are_read_only(psm):
    with pytest.raises(ValueError):
        psm.coupling.A[0, 0] = 2.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert psm.lower.flags.writeable is False
