"""Arm descriptions (TOML beside the URDF) and load_robot."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PSM_TOML, RCM_ARM_COUPLING, RCM_ARM_TOML, bundled_available, rcm_arm_urdf


def _write(tmp_path, toml_text: str, urdf_text: str | None = None):
    (tmp_path / "rcm_arm.urdf").write_text(urdf_text or rcm_arm_urdf())
    p = tmp_path / "arm.toml"
    p.write_text(toml_text)
    return p


GOOD = RCM_ARM_TOML.format(urdf="rcm_arm.urdf", rcm="rcm_link") + RCM_ARM_COUPLING.format()


def test_good_description_loads(tmp_path):
    robot = rcmarm.load_robot(_write(tmp_path, GOOD))
    arm, names = robot.arm, robot.actuated_joint_names
    assert names == ("J1", "J2", "J6", "J7", "J10", "J11", "J12", "J13")
    assert [names[i] for i in arm.spherical] == ["J6", "J7", "J10", "J11", "J12", "J13"]
    assert robot.frame_names[arm.eef_frame] == "L13"
    assert robot.frame_names[arm.car_frame] == "L6"
    assert robot.frame_names[arm.rcm_frame] == "rcm_link"
    assert arm.tip_frame is None


def test_parts_are_inferred_along_the_chain(tmp_path):
    text = GOOD
    for key in ("pitch_joint", "insertion_joint", "instrument_roll_joint", "wrist_joints"):
        text = "\n".join(ln for ln in text.splitlines() if not ln.startswith(key)) + "\n"
    robot = rcmarm.load_robot(_write(tmp_path, text))
    names = robot.actuated_joint_names
    assert [names[i] for i in robot.arm.spherical] == ["J6", "J7", "J10", "J11", "J12", "J13"]


def _replace(key: str, value: str) -> str:
    lines = [ln for ln in GOOD.splitlines() if not ln.startswith(key + " ")]
    return f"{key} = {value}\n" + "\n".join(lines) + "\n" if value else "\n".join(lines) + "\n"


BAD = {
    "malformed TOML": ("urdf = \n", "malformed TOML"),
    "missing eef_frame": (_replace("eef_frame", ""), "missing key 'eef_frame'"),
    "unknown key": (GOOD.replace("[coupling]", 'colour = "red"\n[coupling]'), "unknown keys"),
    "eef not a frame": (_replace("eef_frame", '"L99"'), "not a frame"),
    "rcm not a frame": (_replace("rcm_frame", '"nowhere"'), "not a frame"),
    "roll is coupled": (_replace("roll_joint", '"J8"'), "coupled joint"),
    "roll unknown": (_replace("roll_joint", '"J99"'), "not an actuated joint"),
    "cartesian not a list": (_replace("cartesian_joints", '"J1"'), "list of joint names"),
    "insertion not prismatic": (_replace("insertion_joint", '"J11"'), "prismatic"),
    "pitch before roll": (_replace("pitch_joint", '"J2"'), "after roll_joint"),
    "named twice": (_replace("wrist_joints", '["J12", "J12"]'), "twice"),
    "coupling not a table": (GOOD.replace('J8 = { joint = "J7", multiplier = -1.0 }',
                                          'J8 = "J7"'), "coupling 'J8'"),
    "coupling bad number": (GOOD.replace("multiplier = -1.0", 'multiplier = "minus one"'),
                            "numbers"),
    "coupling NaN": (GOOD.replace("multiplier = -1.0", "multiplier = nan"), "NaN"),
    "coupling unknown key": (GOOD.replace("multiplier = -1.0", "mult = -1.0"), "unknown keys"),
    "coupling unknown joint": (GOOD + 'J77 = { joint = "J7" }\n', "'J77'"),
    "home wrong length": (_replace("home", "[0.0, 0.0]"), "'home' has 2 values"),
    "home outside limits": (_replace("home", "[5.0, 0, 0, 0, 0, 0, 0, 0]"), "outside"),
    "home not numbers": (_replace("home", '["a"]'), "list of numbers"),
    "home NaN": (_replace("home", "[nan, 0, 0, 0, 0, 0, 0, 0]"), "NaN"),
    "urdf missing": (_replace("urdf", '"missing.urdf"'), "not found"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_description(tmp_path, case):
    text, word = BAD[case]
    with pytest.raises(rcmarm.RcmarmError) as info:
        rcmarm.load_robot(_write(tmp_path, text))
    assert word.lower() in str(info.value).lower(), str(info.value)


def test_bad_description_files(tmp_path):
    with pytest.raises(rcmarm.ArmDescriptionError, match="not found"):
        rcmarm.load_robot(tmp_path / "none.toml")
    (tmp_path / "latin1.toml").write_bytes('urdf = "ré.urdf"\n'.encode("latin-1"))
    with pytest.raises(rcmarm.ArmDescriptionError, match="UTF-8"):
        rcmarm.load_robot(tmp_path / "latin1.toml")
    (tmp_path / "folder.toml").mkdir()
    with pytest.raises(rcmarm.ArmDescriptionError, match="folder"):
        rcmarm.load_robot(tmp_path / "folder.toml")
    with pytest.raises(rcmarm.RcmarmError, match="not found"):
        rcmarm.load_robot(tmp_path / "none.urdf")


def test_load_robot_paths(tmp_path):
    """A .toml loads with its arm, a .urdf without; str and Path both work."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        a = rcmarm.load_robot(str(PSM_TOML))
        b = rcmarm.load_robot(PSM_TOML.with_suffix(".urdf"))
    assert a.arm is not None and b.arm is None
    np.testing.assert_array_equal(a.fk(a.home), b.fk(a.home))


@pytest.mark.skipif(not bundled_available(), reason="bundled Arm V1.0 not there yet")
def test_load_robot_default_is_the_bundled_arm():
    robot = rcmarm.load_robot()
    assert robot.name == "arm_v1"
    assert robot.arm is not None and robot.n == 11
    assert rcmarm.model.bundled_model_path().name == "arm_v1.toml"
    with pytest.raises(rcmarm.RcmarmError, match="no bundled model"):
        rcmarm.model.bundled_model_path("arm_v9")



_SKEW_URDF = """<robot name="skew">
  <link name="base"/><link name="roll_link"/><link name="pitch_link"/><link name="shaft"/>
  <link name="tool"/>
  <joint name="roll" type="revolute"><parent link="base"/><child link="roll_link"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="pitch" type="revolute"><parent link="roll_link"/><child link="pitch_link"/>
    <origin xyz="0 {dy} 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="insertion" type="prismatic"><parent link="pitch_link"/><child link="shaft"/>
    <origin xyz="0 0 0" rpy="0 0.5 0"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="0.2" effort="1" velocity="1"/></joint>
  <joint name="iroll" type="revolute"><parent link="shaft"/><child link="tool"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>"""


@pytest.mark.parametrize("dy, warns", [(0.0, False), (0.005, True)])
def test_auto_rcm_warns_when_the_axes_do_not_meet(tmp_path, dy, warns):
    """The instrument line through a common pivot (a true RCM) or 5 mm off the roll axis
    (no common pivot as roll and pitch turn: warned)."""
    import warnings as _w

    (tmp_path / "skew.urdf").write_text(_SKEW_URDF.format(dy=dy))
    toml = tmp_path / "skew.toml"
    toml.write_text('urdf = "skew.urdf"\neef_frame = "tool"\nrcm_frame = "auto"\n'
                    'roll_joint = "roll"\n')
    with _w.catch_warnings(record=True) as caught:
        _w.simplefilter("always")
        robot = rcmarm.load_robot(toml)
    assert any("misses a common pivot" in str(w.message) for w in caught) == warns
    assert robot.check_rcm().ok == (not warns)
