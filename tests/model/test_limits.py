"""Joint limits from the arm description (issue #10, point 6): ``[limits]`` overrides the URDF
joints' limits before they map to the actuated joints; limits left at an exporter's default
(``lower = upper = 0``, ``velocity = 0``) are read as unlimited with one warning naming them."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from helpers import RCM_ARM_COUPLING, RCM_ARM_TOML, rcm_arm_urdf
from rcmarm.cli import main
from rcmarm.model import parse_urdf_string
from rcmarm.model.urdf import limit_table, override_limits

GOOD = RCM_ARM_TOML.format(urdf="arm.urdf", rcm="rcm_link") + RCM_ARM_COUPLING.format()
SI = Path(rcmarm.__file__).parent / "models" / "dvrk_psm_si"


def _arm(tmp_path: Path, limits: str, home: list[float] | None = None) -> Path:
    (tmp_path / "arm.urdf").write_text(rcm_arm_urdf())
    p = tmp_path / "arm.toml"
    p.write_text(("" if home is None else f"home = {home}\n") + GOOD + "\n[limits]\n" + limits)
    return p


def _load(path) -> tuple[rcmarm.Robot, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = rcmarm.load_robot(path)
    return robot, [str(w.message) for w in caught if issubclass(w.category, rcmarm.RcmarmWarning)]


# ---------------------------------------------------------------- overrides
def test_limits_override_the_urdf(tmp_path):
    robot, _ = _load(_arm(tmp_path, "J1 = { lower = -0.5, upper = 0.25, velocity = 2.0 }\n"
                                    "J10 = { upper = 0.15 }\n"
                                    "J2 = { velocity = 0.3 }\n"))
    i1, i2, i10 = (robot.joint_id(n) for n in ("J1", "J2", "J10"))
    assert (robot.lower[i1], robot.upper[i1], robot.velocity_limit[i1]) == (-0.5, 0.25, 2.0)
    assert (robot.lower[i2], robot.upper[i2], robot.velocity_limit[i2]) == (-1.0, 1.0, 0.3)
    # a subset: the URDF's other values stay
    assert (robot.lower[i10], robot.upper[i10], robot.velocity_limit[i10]) == (-0.1, 0.15, 1.0)
    # the URDF joints carry them (rcmarm info prints those)
    j1 = next(j for j in robot.urdf.joints if j.name == "J1")
    assert (j1.lower, j1.upper, j1.velocity) == (-0.5, 0.25, 2.0)
    assert robot.within_limits(robot.home)


def test_limits_of_a_coupled_joint_bound_its_source(tmp_path):
    """J8 = -J7: J8 in [-0.2, 0.6] bounds J7 to [-0.6, 0.2]; its velocity through |m| = 1."""
    robot, _ = _load(_arm(tmp_path, "J8 = { lower = -0.2, upper = 0.6, velocity = 0.5 }\n"))
    i7 = robot.joint_id("J7")
    assert robot.lower[i7] == pytest.approx(-0.6) and robot.upper[i7] == pytest.approx(0.2)
    assert robot.velocity_limit[i7] == pytest.approx(0.5)


def test_inf_lifts_a_bound(tmp_path):
    robot, _ = _load(_arm(tmp_path, "J1 = { lower = -inf, upper = inf, velocity = inf }\n"))
    i1 = robot.joint_id("J1")
    assert robot.lower[i1] == -math.inf and robot.upper[i1] == math.inf
    assert robot.velocity_limit[i1] == math.inf


def test_home_is_checked_against_the_overridden_limits(tmp_path):
    with pytest.raises(rcmarm.ArmDescriptionError, match="outside"):
        rcmarm.load_robot(_arm(tmp_path, "J1 = { lower = 0.1 }\n", home=[0.0] * 8))


BAD = {
    "unknown joint": ("J99 = { lower = -1.0 }\n", "'J99' is not a joint of the model; "
                                                  "joints with limits: J1, J2, J6"),
    "fixed joint": ("rcm_fixed = { lower = -1.0 }\n", "fixed joint"),
    "bool": ("J1 = { upper = true }\n", "a bool"),
    "string": ('J1 = { upper = "1.0" }\n', "must be a number"),
    "NaN": ("J1 = { lower = nan }\n", "NaN"),
    "lower above upper": ("J1 = { lower = 0.5, upper = 0.4 }\n", "lower 0.5 > upper 0.4"),
    "lower above the URDF's upper": ("J1 = { lower = 2.0 }\n", "lower 2 > upper 1"),
    "zero velocity": ("J1 = { velocity = 0.0 }\n", "velocity must be > 0"),
    "negative velocity": ("J1 = { velocity = -1 }\n", "velocity must be > 0"),
    "lower = inf": ("J1 = { lower = inf }\n", "no range"),
    "unknown key": ("J1 = { effort = 3.0 }\n", "unknown keys ['effort']"),
    "empty entry": ("J1 = {}\n", "at least one"),
    "not a table": ("J1 = 0.5\n", "must be a table"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_limits_are_refused(tmp_path, case):
    text, word = BAD[case]
    with pytest.raises(rcmarm.ArmDescriptionError) as info:
        rcmarm.load_robot(_arm(tmp_path, text))
    assert word in str(info.value), str(info.value)


def test_limits_table_must_be_a_table(tmp_path):
    (tmp_path / "arm.urdf").write_text(rcm_arm_urdf())
    (tmp_path / "arm.toml").write_text("limits = [1, 2]\n" + GOOD)
    with pytest.raises(rcmarm.ArmDescriptionError, match=r"\[limits\] must be a table"):
        rcmarm.load_robot(tmp_path / "arm.toml")


def test_continuous_joints_take_a_velocity_limit_only():
    model = parse_urdf_string('<robot name="c"><link name="a"/><link name="b"/>'
                              '<joint name="c" type="continuous"><parent link="a"/>'
                              '<child link="b"/><limit effort="1" velocity="3"/></joint>'
                              "</robot>")
    assert override_limits(model, {"c": {"velocity": 1.5}}).joints[0].velocity == 1.5
    with pytest.raises(rcmarm.ArmDescriptionError, match="continuous"):
        override_limits(model, {"c": {"lower": -1.0}})


def test_limit_table_api():
    assert limit_table({"a": {"lower": -1, "upper": 2}}) == {"a": {"lower": -1.0, "upper": 2.0}}
    with pytest.raises(rcmarm.ArmDescriptionError, match="a bool"):
        limit_table({"a": {"velocity": True}})
    assert limit_table({}) == {}


# ---------------------------------------------------------------- exporter defaults
def _defaults_urdf() -> str:
    def j(name, parent, child, limit, jtype="revolute"):
        return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/>'
                f'<child link="{child}"/><axis xyz="0 0 1"/>{limit}</joint>')
    return ('<robot name="d"><link name="a"/><link name="b"/><link name="c"/><link name="d"/>'
            '<link name="e"/>'
            + j("j1", "a", "b", '<limit lower="0" upper="0" effort="0" velocity="0"/>')
            + j("j2", "b", "c", '<limit lower="0" upper="0" effort="1" velocity="1"/>')
            + j("j3", "c", "d", '<limit lower="-1" upper="1" effort="1" velocity="0"/>')
            + j("j4", "d", "e", '<limit effort="0" velocity="0"/>', "continuous")
            + "</robot>")


def test_exporter_defaults_warn_once_naming_every_joint():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = parse_urdf_string(_defaults_urdf())
        assert caught == []  # the parse records them; the robot warns
        robot = rcmarm.Robot(model)
    msgs = [str(w.message) for w in caught]
    assert len(msgs) == 1, msgs
    assert "lower = upper = 0 for j1, j2" in msgs[0]
    assert "velocity = 0 for j1, j3, j4" in msgs[0]
    assert model.default_limits == (("j1", "position"), ("j1", "velocity"), ("j2", "position"),
                                    ("j3", "velocity"), ("j4", "velocity"))
    assert np.all(np.isinf(robot.lower[:2])) and np.all(np.isinf(robot.upper[:2]))
    assert robot.velocity_limit.tolist() == [math.inf, 1.0, math.inf, math.inf]
    assert sum("exporter default" in n for n in model.warnings) == 5


def test_overridden_defaults_no_longer_warn():
    model = parse_urdf_string(_defaults_urdf())
    partial = override_limits(model, {"j1": {"velocity": 2.0}, "j2": {"lower": -1, "upper": 1}})
    assert partial.default_limits == (("j1", "position"), ("j3", "velocity"),
                                      ("j4", "velocity"))
    full = override_limits(partial, {"j1": {"lower": -1.0}, "j3": {"velocity": math.inf},
                                     "j4": {"velocity": 1.0}})
    assert full.default_limits == ()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        robot = rcmarm.Robot(full)
    assert robot.lower[0] == -1.0 and robot.upper[0] == math.inf  # upper stays unlimited


def test_the_si_psm_urdf_warns_once_and_its_toml_sets_the_limits():
    """The dVRK Si URDF: velocity="0" on yaw, pitch and the pitch mimics, ±3.14 pitch; the
    bundled description carries the dVRK's limits (pitch in the URDF's zero) and inf."""
    _, msgs = _load(SI / "psm_si.urdf")
    limit_msgs = [m for m in msgs if "exporter's default" in m]
    assert len(limit_msgs) == 1
    assert "velocity = 0 for yaw, pitch, pitch_2, pitch_3" in limit_msgs[0]
    robot, msgs = _load(SI / "dvrk_psm_si.toml")
    assert not [m for m in msgs if "exporter's default" in m]
    pitch, yaw = robot.joint_id("pitch"), robot.joint_id("yaw")
    assert (robot.lower[yaw], robot.upper[yaw]) == (-2.964, 2.964)
    assert (robot.lower[pitch], robot.upper[pitch]) == (-1.4266, 1.1394)
    assert robot.velocity_limit[pitch] == math.inf


def test_cli_info_prints_the_overridden_limits(tmp_path, capsys):
    p = _arm(tmp_path, "J1 = { lower = -0.125, upper = 0.375, velocity = 0.0625 }\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(["info", str(p)])
    out = capsys.readouterr().out
    assert rc == 0
    row = next(ln for ln in out.splitlines() if ln.startswith("J1 "))
    assert row.split()[5:8] == ["-0.125", "0.375", "0.0625"], row
