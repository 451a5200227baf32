"""URDF import: SolidWorks exporter files, mesh paths, and every kind of bad input."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PinRef, random_q
from rcmarm import Robot
from rcmarm.geometry.meshes import link_geometry
from rcmarm.model import parse_urdf, parse_urdf_string

SW_HEADER = """<?xml version="1.0" encoding="utf-8"?>
<!-- This URDF was automatically created by SolidWorks to URDF Exporter! Originally created by Stephen Brawner (brawner@gmail.com)
     Commit Version: 1.6.0-4-g7f85cfe  Build Version: 1.6.7995.38578
     For more information, please see http://wiki.ros.org/sw_urdf_exporter -->
<!-- Baugruppe „Arm“ — Maße in mm → m, © Ärzte-Team, 45°, µm-Toleranz -->
"""


def _sw_link(name: str) -> str:
    return f"""  <link
    name="{name}">
    <inertial>
      <origin
        xyz="0.0441176470588235 1E-17 0.0529411764705882"
        rpy="0 0 0" />
      <mass
        value="1.2" />
      <inertia
        ixx="0.0139" ixy="0" ixz="0" iyy="0.0123" iyz="0" izz="0.0112" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://sw_arm/meshes/{name}.STL" />
      </geometry>
      <material
        name="">
        <color
          rgba="0.792156862745098 0.819607843137255 0.933333333333333 1" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="package://sw_arm/meshes/{name}.STL" />
      </geometry>
    </collision>
  </link>
"""


def _sw_joint(name, jtype, parent, child, xyz, rpy, axis, limit) -> str:
    return f"""  <joint
    name="{name}"
    type="{jtype}">
    <origin
      xyz="{xyz}"
      rpy="{rpy}" />
    <parent
      link="{parent}" />
    <child
      link="{child}" />
    <axis
      xyz="{axis}" />
    {limit}
  </joint>
"""


def solidworks_urdf() -> str:
    links = ["base_link", "Link1", "Link2", "Link3", "Link4"]
    body = "".join(_sw_link(n) for n in links) + '  <link\n    name="tip" />\n'

    body += _sw_joint("Joint1", "revolute", "base_link", "Link1", "0.15 -2.7756E-17 -0.0825",
                      "1.5707963267949 0 0", "0 0 -1",
                      '<limit\n      lower="0"\n      upper="0"\n      effort="0"\n      velocity="0" />')
    body += _sw_joint("Joint2", "prismatic", "Link1", "Link2", "1E-17 -0.125 4.4409E-16",
                      "-1.5707963267949 1.2246E-16 3.14159265358979", "0 0 1",
                      '<limit lower="-0.1" upper="0.2" effort="100" velocity="0.5" />')
    body += _sw_joint("Joint3", "revolute", "Link2", "Link3", "0.0925 0 0.15",
                      "0 -0.785398163397448 1.5707963267949", "-1 -2.4e-06 4.1e-06",
                      '<limit lower="-2.0944" upper="2.0944" effort="30" velocity="1" />')
    body += _sw_joint("Joint4", "continuous", "Link3", "Link4", "0 0.0091 -1.3878E-17",
                      "3.14159265358979 0 -1.5707963267949", "0 0 -1",
                      '<limit effort="0" velocity="0" />')
    # the exporter writes fixed joints with a zero axis: it must be ignored, not refused
    body += _sw_joint("tip_joint", "fixed", "Link4", "tip", "0.0102 2.7756E-17 0",
                      "0 1.5707963267949 0", "0 0 0", "")
    return SW_HEADER + '<robot\n  name="sw_arm">\n' + body + "</robot>\n"


def _load(xml: str, **kw) -> Robot:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        return Robot(parse_urdf_string(xml, **kw))


# ---------------------------------------------------------------- SolidWorks exporter style
def test_solidworks_file_loads(tmp_path, rng):
    path = tmp_path / "sw_arm.urdf"
    path.write_bytes(solidworks_urdf().encode("utf-8"))
    with pytest.warns(rcmarm.RcmarmWarning) as record:
        robot = rcmarm.load_robot(path)
    messages = [str(w.message) for w in record]
    assert any("Joint1" in m and "lower = upper = 0" in m for m in messages), messages
    # the missing meshes: noted at load, said where they are drawn (issue 25.6)
    assert not any("mesh" in m for m in messages), messages
    assert any("mesh" in m and "not found" in m for m in robot.urdf.warnings)
    with pytest.warns(rcmarm.RcmarmWarning, match="mesh file\\(s\\) not found"):
        link_geometry(robot)
    assert robot.actuated_joint_names == ("Joint1", "Joint2", "Joint3", "Joint4")
    assert robot.frame_names == ("base_link", "Link1", "Link2", "Link3", "Link4", "tip")
    # lower = upper = 0 is the exporter's "no limit entered": unlimited, not locked at 0.
    assert robot.lower[0] == -math.inf and robot.upper[0] == math.inf
    assert (robot.lower[1], robot.upper[1]) == (-0.1, 0.2)
    # velocity = 0 means no velocity limit was entered.
    assert robot.velocity_limit[0] == math.inf and robot.velocity_limit[1] == 0.5
    # float noise is read as written
    j2 = robot.urdf.joints[1]
    assert j2.origin[0, 3] == 1e-17
    # FK of the rotated frames and negative / noisy axes agrees with Pinocchio
    ref = PinRef(robot)
    for q in random_q(robot, rng, 20):
        P = ref.poses(robot.q_urdf(q), robot.frame_names)
        for i, n in enumerate(robot.frame_names):
            np.testing.assert_allclose(robot.fk(q)[i], P[n], rtol=0, atol=1e-12)


def test_solidworks_file_with_bom_and_str_input():
    text = solidworks_urdf()
    a = _load(text)
    b = _load(b"\xef\xbb\xbf" + text.encode("utf-8"))
    q = np.array([0.3, 0.05, -0.4, 2.0])
    np.testing.assert_array_equal(a.fk(q), b.fk(q))
    assert a.frame_names[-1] == "tip"


def test_negative_axis_turns_the_other_way():
    robot = _load(solidworks_urdf())
    j1 = robot.urdf.joints[0]
    np.testing.assert_array_equal(j1.axis, [0.0, 0.0, -1.0])
    q = np.zeros(4)
    q[0] = 0.5
    R = robot.urdf.joints[0].origin[:3, :3].T @ robot.pose(q, "Link1")[:3, :3]
    np.testing.assert_allclose(R, [[np.cos(0.5), np.sin(0.5), 0], [-np.sin(0.5), np.cos(0.5), 0],
                                   [0, 0, 1]], atol=1e-15)


def test_cad_noise_axis_is_accepted_and_normalized():
    robot = _load(solidworks_urdf())
    written = np.array([-1.0, -2.4e-06, 4.1e-06])
    axis = robot.urdf.joints[2].axis
    assert abs(np.linalg.norm(axis) - 1.0) <= 1e-15
    np.testing.assert_allclose(axis, written / np.linalg.norm(written), rtol=0, atol=1e-16)
    assert axis[1] != 0.0  # kept as written (not snapped to -x)


def test_unnormalized_axis_is_normalized():
    xml = ('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="prismatic">'
           '<parent link="a"/><child link="b"/><axis xyz="0 3 4"/>'
           '<limit lower="-1" upper="1"/></joint></robot>')
    robot = _load(xml)
    np.testing.assert_allclose(robot.urdf.joints[0].axis, [0, 0.6, 0.8], atol=1e-16)
    np.testing.assert_allclose(robot.pose([0.5], "b")[:3, 3], [0, 0.3, 0.4], atol=1e-16)


def test_defaults_axis_x_and_identity_origin():
    xml = ('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="continuous">'
           '<parent link="a"/><child link="b"/></joint></robot>')
    robot = _load(xml)
    np.testing.assert_array_equal(robot.urdf.joints[0].axis, [1, 0, 0])
    np.testing.assert_array_equal(robot.urdf.joints[0].origin, np.eye(4))


def test_revolute_without_limit_warns():
    xml = ('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
           '<parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint></robot>')
    with pytest.warns(rcmarm.RcmarmWarning, match="without <limit>"):
        robot = Robot(parse_urdf_string(xml))
    assert robot.lower[0] == -math.inf


# ---------------------------------------------------------------- mesh paths
def _mesh_urdf(filenames) -> str:
    vis = "".join(f'<visual><geometry><mesh filename="{f}" scale="0.1 0.1 0.1"/></geometry>'
                  "</visual>" for f in filenames)
    return (f'<robot name="m"><link name="a">{vis}</link><link name="b">'
            '<visual><origin xyz="0 0 0.1"/><geometry><box size="0.1 0.2 0.3"/></geometry>'
            '<material name="red"/></visual>'
            '<visual><geometry><cylinder radius="0.05" length="0.2"/></geometry></visual>'
            '<visual><geometry><sphere radius="0.02"/></geometry></visual></link>'
            '<material name="red"><color rgba="1 0 0 1"/></material>'
            '<joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint></robot>')


def test_mesh_paths_are_resolved(tmp_path):
    pkg = tmp_path / "my_pkg"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    (pkg / "abs").mkdir()  # absolute paths are read inside the model's package only
    files = {
        "package://my_pkg/meshes/a.STL": pkg / "meshes" / "a.STL",
        f"file://{pkg / 'abs' / 'b.dae'}": pkg / "abs" / "b.dae",
        "../meshes/c.obj": pkg / "meshes" / "c.obj",
        "d.stl": pkg / "urdf" / "d.stl",
        str(pkg / "abs" / "e.stl"): pkg / "abs" / "e.stl",
    }
    for p in files.values():
        p.write_bytes(b"solid x\nendsolid x\n")
    urdf = pkg / "urdf" / "robot.urdf"
    urdf.write_text(_mesh_urdf(files))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing is missing: no warning at all
        model = parse_urdf(urdf)
    vis = model.links[0].visuals
    assert [v.filename for v in vis] == list(files)
    for v, expected in zip(vis, files.values(), strict=True):
        assert v.kind == "mesh"
        assert v.path is not None and v.path.resolve() == expected.resolve()
        assert v.scale == (0.1, 0.1, 0.1)
    box, cyl, sph = model.links[1].visuals
    assert (box.kind, box.size, box.rgba) == ("box", (0.1, 0.2, 0.3), (1.0, 0.0, 0.0, 1.0))
    assert box.origin[2, 3] == 0.1
    assert (cyl.kind, cyl.radius, cyl.length) == ("cylinder", 0.05, 0.2)
    assert (sph.kind, sph.radius) == ("sphere", 0.02)


def test_package_path_beside_the_urdf(tmp_path):
    """package://pkg/meshes/x with the URDF in a folder not named pkg: found at urdf_dir/rest."""
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "x.stl").write_bytes(b"")
    (tmp_path / "r.urdf").write_text(_mesh_urdf(["package://other_pkg/meshes/x.stl"]))
    model = parse_urdf(tmp_path / "r.urdf")
    assert model.links[0].visuals[0].path == tmp_path / "meshes" / "x.stl"


def test_missing_mesh_is_a_warning_not_an_error(tmp_path):
    (tmp_path / "r.urdf").write_text(_mesh_urdf(["package://my_pkg/meshes/gone.STL",
                                                 "gone_too.stl"]))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        robot = rcmarm.load_robot(tmp_path / "r.urdf")
    assert not record  # noted at load (robot.urdf.warnings), said where they are drawn
    with pytest.warns(rcmarm.RcmarmWarning, match="not found") as record:
        link_geometry(robot)
    assert len([w for w in record if issubclass(w.category, rcmarm.RcmarmWarning)]) == 1
    assert "2 mesh file(s)" in str(record[0].message)
    assert all(v.path is None for v in robot.urdf.links[0].visuals)
    assert len(robot.urdf.warnings) == 2
    assert robot.fk([]).shape == (2, 4, 4)


def test_psm_loads_with_mesh_warning():
    from helpers import PSM_URDF

    robot = rcmarm.load_robot(PSM_URDF)
    with pytest.warns(rcmarm.RcmarmWarning, match="mesh"):  # where the meshes are drawn
        link_geometry(robot)
    assert robot.n == 7 and len(robot.joint_names) == 14 and len(robot.frame_names) == 19


# ---------------------------------------------------------------- bad input
def _robot(links: str, joints: str, header: str = "") -> str:
    return f'{header}<robot name="bad">{links}{joints}</robot>'


L2 = '<link name="a"/><link name="b"/>'
L3 = L2 + '<link name="c"/>'


def _j(name, parent, child, jtype="revolute", extra="", axis="0 0 1", origin=""):
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/>'
            f'<child link="{child}"/>{origin}<axis xyz="{axis}"/>'
            f'<limit lower="-1" upper="1" effort="1" velocity="1"/>{extra}</joint>')


BOMB = ('<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa">'
        '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;"><!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">'
        '<!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">]><robot name="&d;"><link name="a"/></robot>')
EXTERNAL = ('<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
            '<robot name="x"><link name="&x;"/></robot>')

BAD_URDFS = {
    "malformed XML": ('<robot name="x"><link name="a"></robot>', rcmarm.URDFError, "malformed"),
    "empty": ("", rcmarm.URDFError, "malformed"),
    "not a robot": ('<sdf version="1.6"/>', rcmarm.URDFError, "<robot>"),
    "no links": ('<robot name="x"/>', rcmarm.URDFError, "no <link>"),
    "missing parent link": (_robot(L2, _j("j", "nope", "b")), rcmarm.URDFError,
                            "'nope' does not exist"),
    "missing child link": (_robot(L2, _j("j", "a", "nope")), rcmarm.URDFError,
                           "'nope' does not exist"),
    "no parent element": (_robot(L2, '<joint name="j" type="fixed"><child link="b"/></joint>'),
                          rcmarm.URDFError, "missing <parent"),
    "no child element": (_robot(L2, '<joint name="j" type="fixed"><parent link="a"/></joint>'),
                         rcmarm.URDFError, "missing <child"),
    "two roots": (_robot(L3, _j("j", "a", "b")), rcmarm.URDFError, "root links"),
    "cycle, no root": (_robot(L2, _j("j1", "a", "b") + _j("j2", "b", "a")), rcmarm.URDFError,
                       "cycle"),
    "cycle beside a root": (_robot(L3, _j("j1", "b", "c") + _j("j2", "c", "b")),
                            rcmarm.URDFError, "cycle"),
    "two parents": (_robot(L3, _j("j1", "a", "c") + _j("j2", "b", "c")), rcmarm.URDFError,
                    "two parent joints"),
    "self loop": (_robot(L2, _j("j", "a", "a")), rcmarm.URDFError, "same link"),
    "duplicate link": (_robot(L2 + '<link name="b"/>', _j("j", "a", "b")), rcmarm.URDFError,
                       "duplicate link name 'b'"),
    "duplicate joint": (_robot(L3, _j("j", "a", "b") + _j("j", "b", "c")), rcmarm.URDFError,
                        "duplicate joint name 'j'"),
    "unnamed joint": (_robot(L2, '<joint type="fixed"><parent link="a"/><child link="b"/>'
                                 "</joint>"), rcmarm.URDFError, "no name"),
    "unknown joint type": (_robot(L2, _j("j", "a", "b", jtype="hinge")), rcmarm.URDFError,
                           "unknown joint type 'hinge'"),
    "floating": (_robot(L2, _j("j", "a", "b", jtype="floating")), rcmarm.UnsupportedJointError,
                 "floating"),
    "planar": (_robot(L2, _j("j", "a", "b", jtype="planar")), rcmarm.UnsupportedJointError,
               "planar"),
    "mimic of a missing joint": (_robot(L2, _j("j", "a", "b", extra='<mimic joint="ghost"/>')),
                                 rcmarm.CouplingError, "'ghost'"),
    "mimic of itself": (_robot(L2, _j("j", "a", "b", extra='<mimic joint="j"/>')),
                        rcmarm.CouplingError, "itself"),
    "mimic cycle": (_robot(L3, _j("j1", "a", "b", extra='<mimic joint="j2"/>')
                           + _j("j2", "b", "c", extra='<mimic joint="j1"/>')),
                    rcmarm.CouplingError, "cycle"),
    "mimic of a fixed joint": (_robot(L3, _j("j1", "a", "b", jtype="fixed")
                                      + _j("j2", "b", "c", extra='<mimic joint="j1"/>')),
                               rcmarm.CouplingError, "fixed"),
    "fixed joint mimics": (_robot(L3, _j("j1", "a", "b")
                                  + _j("j2", "b", "c", jtype="fixed",
                                       extra='<mimic joint="j1"/>')),
                           rcmarm.URDFError, "cannot mimic"),
    "mimic NaN multiplier": (_robot(L3, _j("j1", "a", "b") + _j(
        "j2", "b", "c", extra='<mimic joint="j1" multiplier="nan"/>')), rcmarm.URDFError, "NaN"),
    "NaN in origin": (_robot(L2, _j("j", "a", "b", origin='<origin xyz="0 nan 0"/>')),
                      rcmarm.URDFError, "NaN"),
    "inf in rpy": (_robot(L2, _j("j", "a", "b", origin='<origin rpy="0 0 inf"/>')),
                   rcmarm.URDFError, "NaN or inf"),
    "NaN in axis": (_robot(L2, _j("j", "a", "b", axis="0 NaN 1")), rcmarm.URDFError, "NaN"),
    "-inf in limit": (_robot(L2, '<joint name="j" type="revolute"><parent link="a"/>'
                                 '<child link="b"/><limit lower="-inf" upper="1"/></joint>'),
                      rcmarm.URDFError, "NaN or inf"),
    "zero axis": (_robot(L2, _j("j", "a", "b", axis="0 0 0")), rcmarm.URDFError, "zero axis"),
    "not a number": (_robot(L2, _j("j", "a", "b", axis="0 0 one")), rcmarm.URDFError,
                     "not a number"),
    "two numbers for xyz": (_robot(L2, _j("j", "a", "b", origin='<origin xyz="0 1"/>')),
                            rcmarm.URDFError, "expected 3 numbers"),
    "lower above upper": (_robot(L2, '<joint name="j" type="prismatic"><parent link="a"/>'
                                     '<child link="b"/><limit lower="1" upper="-1"/></joint>'),
                          rcmarm.URDFError, "lower"),
    "negative velocity": (_robot(L2, '<joint name="j" type="prismatic"><parent link="a"/>'
                                     '<child link="b"/><limit lower="-1" upper="1" '
                                     'velocity="-2"/></joint>'), rcmarm.URDFError, "velocity"),
    "mesh without filename": ('<robot name="x"><link name="a"><visual><geometry><mesh/>'
                              '</geometry></visual></link></robot>', rcmarm.URDFError,
                              "filename"),
    "entity bomb": (BOMB, rcmarm.URDFError, "entities"),
    "external entity": (EXTERNAL, rcmarm.URDFError, "entities"),
}


@pytest.mark.parametrize("case", list(BAD_URDFS))
def test_bad_urdf_raises_a_named_rcmarm_error(case):
    xml, exc, word = BAD_URDFS[case]
    assert issubclass(exc, rcmarm.RcmarmError)
    with pytest.raises(exc) as info:
        Robot(parse_urdf_string(xml))
    assert word.lower() in str(info.value).lower(), str(info.value)


def test_entities_are_refused_not_expanded(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOPSECRET")
    xml = EXTERNAL.replace("file:///etc/passwd", secret.as_uri())
    with pytest.raises(rcmarm.URDFError, match="unsafe XML") as info:
        parse_urdf_string(xml)
    assert "TOPSECRET" not in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(rcmarm.URDFError, match="not found"):
        parse_urdf(tmp_path / "nope.urdf")
    with pytest.raises(rcmarm.URDFError, match="cannot read"):
        parse_urdf(tmp_path)


def test_urdf_errors_are_value_errors():
    """Subclasses also inherit the matching builtin."""
    assert issubclass(rcmarm.URDFError, ValueError)
    assert issubclass(rcmarm.FrameNotFoundError, KeyError)
    assert issubclass(rcmarm.ConfigurationError, ValueError)
