"""rcmarm.model.compare_models and ``rcmarm compare``: a known answer, the Classic ECM's URDF
against its DH table, the bundled dVRK arms, bad input."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import rcmarm
from helpers import PSM_TOML, PSM_URDF
from rcmarm.cli import main
from rcmarm.model import bundled_model_path, bundled_models, compare_models
from rcmarm.model.compare import ModelMismatchError

DVRK = ("dvrk_psm_classic", "dvrk_ecm_classic", "dvrk_ecm_classic_dh", "dvrk_psm_si",
        "dvrk_psm_si_dh")


def _quiet(path) -> rcmarm.Robot:
    """Load a model; the only warning allowed is the one about missing meshes."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = rcmarm.load_robot(path)
    other = [str(w.message) for w in caught if "mesh file(s) not found" not in str(w.message)]
    assert other == []
    return robot


def _rz(deg: float) -> np.ndarray:
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


# ---------------------------------------------------------------- a known answer
def test_recovers_a_mirrored_joint_an_offset_and_a_base_transform(tmp_path):
    """B is the PSM URDF with its world turned and moved, the roll joint's zero turned by 0.25
    rad and the wrist pitch axis reversed: compare finds exactly that."""
    text = PSM_URDF.read_text(encoding="utf-8")
    edits = [
        ('<child link="PSM1_RCM_link"/>\n    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.0"/>',
         '<child link="PSM1_RCM_link"/>\n    <origin rpy="0.3 -0.2 0.5" xyz="0.1 0.2 0.3"/>'),
        ('<origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.4162"/>',
         '<origin rpy="0.0 0.0 0.25" xyz="0.0 0.0 0.4162"/>'),
        ('<child link="PSM1_wrist_pitch_link"/>\n    <axis xyz="0.0 0.0 1"/>',
         '<child link="PSM1_wrist_pitch_link"/>\n    <axis xyz="0.0 0.0 -1"/>'),
    ]
    for old, new in edits:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    (tmp_path / "b.urdf").write_text(text, encoding="utf-8")
    a, b = _quiet(PSM_TOML), _quiet(tmp_path / "b.urdf")
    c = compare_models(a, b)
    assert (c.frame_a, c.frame_b) == ("PSM1_tool_tip_link", "PSM1_tool_tip_link")  # not a jaw
    assert [j.joint_a for j in c.joints] == ["yaw", "pitch", "insertion", "roll",
                                             "wrist_pitch", "wrist_yaw"]
    assert [j.sign for j in c.joints] == [1, 1, 1, 1, -1, 1]
    np.testing.assert_allclose([j.offset for j in c.joints], [0, 0, 0, -0.25, 0, 0], atol=1e-7)
    M = np.eye(4)
    M[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.2, 0.5]).as_matrix()
    M[:3, 3] = [0.1, 0.2, 0.3]
    np.testing.assert_allclose(c.X_base, np.linalg.inv(M), atol=1e-7)
    np.testing.assert_allclose(c.X_tool, np.eye(4), atol=1e-7)
    assert c.max_position < 1e-9 and c.max_angle < 1e-9
    # the PSM's symmetry (base turned by pi about z, four joints mirrored) fits as well
    assert any([j.sign for j in alt.joints] == [-1, -1, 1, 1, 1, -1] for alt in c.alternatives)


def test_a_model_against_itself():
    a = _quiet("dvrk_psm_si_dh")
    c = compare_models(a, a)
    assert all(j.sign == 1 and abs(j.offset) < 1e-9 for j in c.joints)
    np.testing.assert_allclose(c.X_base, np.eye(4), atol=1e-9)
    np.testing.assert_allclose(c.X_tool, np.eye(4), atol=1e-9)
    assert c.max_position < 1e-12


# ---------------------------------------------------------------- the dVRK arms
def test_classic_ecm_urdf_against_its_dh_table():
    """The Classic ECM's URDF and ECM.dh.json agree to 0.12 mm once two joints are mirrored and
    the base is turned 90 degrees about z. Four such fits are equally good (the arm's
    symmetries); the joint ranges choose yaw and roll mirrored (base -90 deg); the dvrk_model
    README's pitch and roll mirrored (base +90 deg) is among the equivalent fits."""
    urdf, dh = _quiet("dvrk_ecm_classic"), _quiet("dvrk_ecm_classic_dh")
    c = compare_models(urdf, dh)
    assert (c.frame_a, c.frame_b) == ("ECM_tip_link", "roll_link")
    assert c.max_position < 0.2e-3, c.max_position
    assert c.max_angle < math.radians(0.05)
    assert [j.sign for j in c.joints] == [-1, 1, 1, -1]
    assert all(abs(j.offset) < 1e-3 for j in c.joints)
    np.testing.assert_allclose(c.X_base[:3, :3], _rz(-90), atol=2e-4)
    assert np.linalg.norm(c.X_base[:3, 3]) < 1e-4
    readme = [a for a in c.alternatives if [j.sign for j in a.joints] == [1, -1, 1, -1]]
    assert len(readme) == 1
    np.testing.assert_allclose(readme[0].X_base[:3, :3], _rz(90), atol=2e-4)
    assert readme[0].max_position < 0.2e-3
    assert len(c.alternatives) == 3


def test_si_urdf_against_the_dvrk_kinematics():
    """No joint mirrored; the Si URDF's pitch zero is ~9 degrees from the dVRK's; a few mm
    remain (the URDF is not an exact RCM arm)."""
    c = compare_models(_quiet("dvrk_psm_si"), _quiet("dvrk_psm_si_dh"))
    assert [j.sign for j in c.joints] == [1] * 6
    pitch = c.joints[1]
    assert pitch.joint_a == "pitch" and 0.14 < pitch.offset < 0.18
    assert 1e-3 < c.max_position < 6e-3


def test_classic_psm_urdf_against_the_si_dh_geometry():
    """The Classic PSM URDF's frames are the modified-DH frames; the Si table has the same
    geometry up to the shaft length (absorbed by the insertion offset): an exact fit, the tip
    10.2 mm along the jaw."""
    c = compare_models(_quiet("dvrk_psm_classic"), _quiet("dvrk_psm_si_dh"))
    assert [j.sign for j in c.joints] == [1] * 6
    assert c.max_position < 1e-6
    np.testing.assert_allclose(c.X_tool[:3, 3], [0, 0, 0.0102], atol=1e-6)


def test_mismatched_chains_are_refused():
    with pytest.raises(ModelMismatchError, match="different joint counts: 4 .* 6"):
        compare_models(_quiet("dvrk_ecm_classic"), _quiet("dvrk_psm_si_dh"))
    ecm = _quiet("dvrk_ecm_classic_dh")
    with pytest.raises(ModelMismatchError, match="signs must be 4 values"):
        compare_models(ecm, ecm, signs=[1, 1, 2, 1])
    with pytest.raises(ModelMismatchError, match="at least 4"):
        compare_models(ecm, ecm, n_samples=2)
    with pytest.raises(rcmarm.FrameNotFoundError):
        compare_models(ecm, ecm, frame_a="nope")


def test_joint_types_must_match(tmp_path):
    rows = [{"name": f"j{i}", "alpha": 0.5, "A": 0.1, "theta": 0, "D": 0.1, "type": t}
            for i, t in enumerate(["revolute", "prismatic"])]
    (tmp_path / "a.json").write_text(json.dumps({"DH": {"convention": "modified",
                                                        "joints": rows}}))
    rows[1]["type"] = "revolute"
    (tmp_path / "b.json").write_text(json.dumps({"DH": {"convention": "modified",
                                                        "joints": rows}}))
    with pytest.raises(ModelMismatchError, match="joint 2 along the chains: A's 'j1' is "
                                                 "prismatic, B's 'j1' is revolute"):
        compare_models(_quiet(tmp_path / "a.json"), _quiet(tmp_path / "b.json"))


# ---------------------------------------------------------------- bundled models
@pytest.mark.parametrize("name", DVRK)
def test_bundled_dvrk_arms_load_by_name(name):
    robot = _quiet(name)
    assert robot.arm is not None
    assert bundled_model_path(name).name == f"{name}.toml"
    assert bundled_models()[name] == bundled_model_path(name)
    c = robot.check_rcm()
    if name == "dvrk_psm_si":  # the Si URDF is not an exact RCM arm (README)
        assert not c.ok and 3e-3 < c.max_axis_distance < 6e-3
    else:
        assert c.ok
    if "psm" in name:
        assert [robot.actuated_joint_names[i] for i in robot.arm.gripper] == ["jaw"]
        assert robot.arm.tip_frame is not None


def test_bundled_names_and_list(capsys):
    assert set(DVRK) | {"arm_v1"} <= set(bundled_models())
    with pytest.raises(rcmarm.RcmarmError, match="no bundled model of that name"):
        rcmarm.load_robot("dvrk_psm_nope")
    rc = main(["info", "--list"])
    out, err = capsys.readouterr()
    assert rc == 0 and err == ""
    for name in DVRK:
        assert f"  {name} " in out


# ---------------------------------------------------------------- the CLI
def test_cli_compare_table_and_json(capsys):
    with warnings.catch_warnings():
        rc = main(["compare", "dvrk_ecm_classic", "dvrk_ecm_classic_dh"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "mirrored joints: yaw, roll" in out
    assert "X_base (B's base in A's): turned 90 deg about (0.000 -0.000 -1.000)" in out
    assert "fits as well (a symmetry): mirrored pitch, roll" in out
    assert "residual over 60 fresh configurations" in out
    rc = main(["compare", "dvrk_ecm_classic_dh", "dvrk_ecm_classic_dh", "--json",
               "--samples", "10"])
    out, err = capsys.readouterr()
    d = json.loads(out)
    assert rc == 0
    assert [j["sign"] for j in d["joints"]] == [1, 1, 1, 1]
    assert d["residual"]["max_position"] < 1e-12 and d["residual"]["n_samples"] == 10
    assert set(d) >= {"model_a", "model_b", "frame_a", "frame_b", "joints", "base", "tool",
                      "residual", "alternatives"}


@pytest.mark.parametrize("argv, message", [
    (["dvrk_ecm_classic", "dvrk_psm_si_dh"], "different joint counts"),
    (["dvrk_ecm_classic_dh", "nope.urdf"], "model file not found"),
    (["dvrk_ecm_classic_dh", "dvrk_ecm_classic_dh", "--frame-a", "nope"], "unknown frame"),
    (["dvrk_ecm_classic_dh", "dvrk_ecm_classic_dh", "--samples", "1"], "at least 4"),
    (["dvrk_ecm_classic_dh"], "the following arguments are required"),
])
def test_cli_compare_bad_input(capsys, argv, message):
    rc = main(["compare", *argv])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and message in err, err
