"""The dVRK DH json as a model source (rcmarm.model.dh): FK against an independent DH product,
the PSM Si tool tip, the json dialect, malformed files, arm TOMLs with dh/tool, the CLI."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from rcmarm.cli import main
from rcmarm.model.dh import loads_json_with_comments, read_dh

MODELS = Path(rcmarm.__file__).parent / "models"
SI = MODELS / "dvrk_psm_si"
ECM = MODELS / "dvrk_ecm_classic"


# ---------------------------------------------------------------- an independent DH FK
def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]], dtype=float)


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def _trans(x=0.0, z=0.0):
    T = np.eye(4)
    T[0, 3], T[2, 3] = x, z
    return T


def _cisst(angle: float) -> float:
    """cisst's fixUpAngle: ±1.5708, ±3.1415, ±0.7854 are read as ±π/2, ±π, ±π/4."""
    full = {1.5708: math.pi / 2, 3.1415: math.pi, 0.7854: math.pi / 4}
    return math.copysign(full[abs(angle)], angle) if abs(angle) in full else angle


def dh_frames(rows, q, convention="modified"):
    """Frames 1..n of a DH table: rows (alpha, a, theta, d, type, offset), cisst's rule."""
    X = np.eye(4)
    out = []
    for (alpha, a, theta, d, kind, off), qi in zip(rows, q, strict=True):
        alpha, theta = _cisst(alpha), _cisst(theta)
        th, dd = (theta + off + qi, d) if kind == "revolute" else (theta, d + off + qi)
        if convention == "modified":  # Craig: Rx(alpha) Tx(a) Rz(theta) Tz(d)
            X = X @ _rx(alpha) @ _trans(x=a) @ _rz(th) @ _trans(z=dd)
        else:  # standard: Rz(theta) Tz(d) Tx(a) Rx(alpha)
            X = X @ _rz(th) @ _trans(z=dd) @ _trans(x=a) @ _rx(alpha)
        out.append(X)
    return out


def _json_rows(rows, convention, names=None, limits=True):
    links = []
    for i, (alpha, a, theta, d, kind, off) in enumerate(rows):
        r = {"name": names[i] if names else f"j{i + 1}", "alpha": alpha, "A": a,
             "theta": theta, "D": d, "type": kind, "mode": "active", "offset": off}
        if limits:
            r.update(qmin=-1.0 - i, qmax=1.0 + i)
        links.append(r)
    return {"DH": {"convention": convention, "joints": links}}


def _random_rows(rng, n):
    rows = []
    for _ in range(n):
        kind = "prismatic" if rng.random() < 0.3 else "revolute"
        alpha = float(rng.choice([1.5708, -1.5708, 0.0, rng.uniform(-3, 3)]))
        rows.append((alpha, float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-3, 3)),
                     float(rng.uniform(-0.3, 0.3)), kind, float(rng.uniform(-1, 1))))
    return rows


def _load(path) -> rcmarm.Robot:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a DH model has no meshes to miss: no warning at all
        return rcmarm.load_robot(path)


@pytest.mark.parametrize("convention", ["modified", "standard"])
def test_fk_equals_an_independent_dh_product(tmp_path, rng, convention):
    worst = 0.0
    for trial in range(5):
        rows = _random_rows(rng, int(rng.integers(1, 9)))
        path = tmp_path / f"arm{trial}.json"
        path.write_text(json.dumps(_json_rows(rows, convention)))
        robot = _load(path)
        assert robot.actuated_joint_names == tuple(f"j{i + 1}" for i in range(len(rows)))
        np.testing.assert_array_equal(robot.lower, [-1.0 - i for i in range(len(rows))])
        np.testing.assert_array_equal(robot.upper, [1.0 + i for i in range(len(rows))])
        for q in rng.uniform(-2, 2, (40, len(rows))):
            X = robot.fk(q)
            for i, T in enumerate(dh_frames(rows, q, convention)):
                worst = max(worst, float(np.abs(X[robot.frame_id(f"j{i + 1}_link")] - T).max()))
            assert robot.frame_names[0] == "base"
            np.testing.assert_array_equal(X[0], np.eye(4))  # DH frame 0 is the base frame
    assert worst <= 1e-12, worst


def test_mixed_conventions_per_link(tmp_path, rng):
    """cisst's older files name the convention per link; each row uses its own."""
    rows = _random_rows(rng, 4)
    d = _json_rows(rows, "modified")
    d["DH"]["joints"][1]["convention"] = "standard"
    d["DH"]["joints"][3]["convention"] = "standard"
    (tmp_path / "mixed.json").write_text(json.dumps(d))
    robot = _load(tmp_path / "mixed.json")
    for q in rng.uniform(-2, 2, (20, 4)):
        X = np.eye(4)
        for i, (alpha, a, theta, dd, kind, off) in enumerate(rows):
            X = X @ dh_frames([(alpha, a, theta, dd, kind, off)], [q[i]],
                              "standard" if i in (1, 3) else "modified")[0]
        np.testing.assert_allclose(robot.pose(q, "j4_link"), X, atol=1e-12)


# ---------------------------------------------------------------- the dVRK files
#: PSM_Si.dh.json, then LARGE_NEEDLE_DRIVER_420006.tool.json: (alpha, A, theta, D, type, offset)
SI_ROWS = [
    (1.5708, 0.0, 0.0, 0.0, "revolute", 1.5708),
    (-1.5708, 0.0, 0.0, 0.0, "revolute", -1.5708),
    (1.5708, 0.0, 0.0, 0.0, "prismatic", -0.4826),
    (0.0, 0.0, 0.0, 0.4670, "revolute", 0.0),
    (-1.5708, 0.0, 0.0, 0.0, "revolute", -1.5708),
    (-1.5708, 0.0091, 0.0, 0.0, "revolute", -1.5708),
]
LND_TOOLTIP = np.array([[0, -1, 0, 0], [0, 0, 1, 0], [-1, 0, 0, 0], [0, 0, 0, 1]], dtype=float)
SI_LOWER = [-2.964, -1.265, 0.0, -4.53786, -1.39626, -1.39626, -0.349066]
SI_UPPER = [2.964, 1.301, 0.29, 4.53786, 1.39626, 1.39626, 1.39626]


def test_psm_si_with_the_lnd_tool_tip(rng):
    """The tool tip of PSM_Si + LND 420006 is T_6 · tooltip_offset (independent DH FK)."""
    robot = _load(MODELS / "dvrk_psm_si" / "dvrk_psm_si_dh.toml")
    assert robot.actuated_joint_names == ("yaw", "pitch", "insertion", "roll", "wrist_pitch",
                                          "wrist_yaw", "jaw")
    np.testing.assert_array_equal(robot.lower, SI_LOWER)
    np.testing.assert_array_equal(robot.upper, SI_UPPER)
    assert robot.arm.gripper == (6,) and robot.arm.role(6) == "gripper"
    worst = 0.0
    for q in rng.uniform(robot.lower, robot.upper, (200, 7)):
        T6 = dh_frames(SI_ROWS, q[:6])[-1]
        worst = max(worst, float(np.abs(robot.pose(q, "tool_tip") - T6 @ LND_TOOLTIP).max()))
        # the jaw turns about the wrist-yaw axis and moves no other frame
        np.testing.assert_allclose(robot.pose(q, "jaw_link"), T6 @ _rz(q[6]), atol=1e-12)
    assert worst <= 1e-9, worst
    c = robot.check_rcm()
    assert c.ok and c.max_axis_distance <= 1e-12  # DH frame 0 is the remote center
    np.testing.assert_array_equal(robot.pose(robot.home, "rcm"), np.eye(4))


def test_dh_model_keeps_the_tool_data():
    m = read_dh(SI / "PSM_Si.dh.json", SI / "LARGE_NEEDLE_DRIVER_420006.tool.json")
    assert [r.name for r in m.rows] == ["yaw", "pitch", "insertion", "roll", "wrist_pitch",
                                        "wrist_yaw"]
    assert m.rows[0].alpha == math.pi / 2 and m.rows[1].alpha == -math.pi / 2  # cisst's rule
    assert m.rows[0].offset == 1.5708  # offsets as written
    np.testing.assert_array_equal(m.tooltip_offset, LND_TOOLTIP)
    assert m.jaw == (-0.349066, 1.39626) and m.rcm
    assert np.array(m.coupling["ActuatorToJointPosition"]).shape == (4, 4)  # kept, not used
    assert m.urdf.name == "PSM_Si + LARGE_NEEDLE_DRIVER_420006"


def test_ecm_json_uses_links_and_gets_an_rcm_frame(rng):
    robot = _load(ECM / "ECM.dh.json")  # a json straight to load_robot
    assert robot.arm is None
    assert robot.actuated_joint_names == ("yaw", "pitch", "insertion", "roll")
    assert robot.frame_names == ("base", "rcm", "yaw_link", "pitch_link", "insertion_link",
                                 "roll_link")
    for q in rng.uniform(robot.lower, robot.upper, (50, 4)):
        rows = [(1.5708, 0, 0, 0, "revolute", 1.5708), (-1.5708, 0, 0, 0, "revolute", -1.5708),
                (1.5708, 0, 0, 0, "prismatic", -0.3822), (0, 0, 0, 0.3829, "revolute", 0.0)]
        np.testing.assert_allclose(robot.pose(q, "roll_link"), dh_frames(rows, q)[-1],
                                   atol=1e-12)


def test_no_rcm_frame_on_a_non_rcm_arm(tmp_path):
    rows = [(0.0, 0.1, 0.0, 0.2, "revolute", 0.0), (1.5708, 0.3, 0.0, 0.0, "revolute", 0.0),
            (0.0, 0.0, 0.0, 0.0, "prismatic", 0.0)]
    (tmp_path / "arm.json").write_text(json.dumps(_json_rows(rows, "modified")))
    assert "rcm" not in _load(tmp_path / "arm.json").frame_names


# ---------------------------------------------------------------- the json dialect
def test_comments_and_trailing_commas():
    text = """/* a header
    over lines */ {
        // a line comment, "quotes" inside
        "DH": {"convention": "modified", /* inline */ "joints": [
            {"name": "a//b /* not a comment */", "alpha": 0, "A": 0.1, "theta": 0, "D": 0,
             "type": "revolute", "qmin": -1, "qmax": 1,},   // trailing comma in an object
            {"name": "esc\\"aped", "alpha": 1.5708, "A": 0, "theta": 0, "D": 0.2,
             "type": "PRISMATIC",},
        ],},
    }
    """
    d = loads_json_with_comments(text)
    rows = d["DH"]["joints"]
    assert rows[0]["name"] == "a//b /* not a comment */" and rows[1]["name"] == 'esc"aped'
    assert rows[0]["A"] == 0.1 and len(rows) == 2


def test_json_errors_keep_the_file_position():
    with pytest.raises(rcmarm.URDFError, match=r"line 3, column"):
        loads_json_with_comments('{\n // c\n "a": [1 2]}', "f.json")
    with pytest.raises(rcmarm.URDFError, match="unterminated /\\* comment starting on line 2"):
        loads_json_with_comments('{"a": 1}\n/* open', "f.json")


def _base():
    return {"DH": {"convention": "modified", "joints": [
        {"name": "yaw", "alpha": 1.5708, "A": 0.0, "theta": 0.0, "D": 0.0, "type": "revolute",
         "mode": "active", "offset": 0.0, "qmin": -1.0, "qmax": 1.0}]}}


def _set(path: str, value):
    d = _base()
    obj = d
    keys = path.split(".")
    for k in keys[:-1]:
        obj = obj[int(k)] if k.isdigit() else obj[k]
    last = int(keys[-1]) if keys[-1].isdigit() else keys[-1]
    if value is KeyError:
        del obj[last]
    else:
        obj[last] = value
    return json.dumps(d)


@pytest.mark.parametrize("text, message", [
    (_set("DH.convention", "craig"), r"unknown DH convention 'craig' \(valid: modified, standard"),
    (_set("DH.convention", KeyError), "no \"convention\""),
    (_set("DH.joints.0.alpha", KeyError), "DH joint 1 \\('yaw'\\): missing 'alpha'"),
    (_set("DH.joints.0.D", KeyError), "missing 'D'"),
    (_set("DH.joints.0.type", KeyError), "missing 'type'"),
    (_set("DH.joints.0.A", "0.1"), "\"A\" must be a number, got '0.1'"),
    (_set("DH.joints.0.theta", True), "\"theta\" must be a number, got True"),
    (_set("DH.joints.0.offset", None), "\"offset\" must be a number, got None"),
    (_set("DH.joints.0.type", "twisty"), "unknown joint type 'twisty'"),
    (_set("DH.joints.0.type", 3), "\"type\" must be a string"),
    (_set("DH.joints.0.mode", "sleepy"), "\"mode\" must be \"active\" or \"passive\""),
    (_set("DH.joints.0.name", ""), "\"name\" must be a non-empty string"),
    (_set("DH.joints.0.qmin", 2.0), "qmin 2.0 > qmax 1.0"),
    (_set("DH.joints", []), "must be a non-empty array"),
    (_set("DH.joints", {"a": 1}), "must be a non-empty array"),
    (_set("DH.joints.0", [1, 2]), "DH joint 1 must be an object"),
    (_set("DH", [1]), "\"DH\" must be an object"),
    ('{"kinematics": {}}', "no \"DH\" object"),
    ("[1, 2]", "the top level must be an object"),
    (_set("DH.joints.0.alpha", 1.5708).replace("1.5708", "NaN", 1), "NaN is not a number"),
    (_set("DH.joints.0.D", 0.5).replace("0.5", "-Infinity", 1), "-Infinity is not a number"),
    (_set("DH.joints.0.D", 0.5).replace("0.5", "1e999", 1), "\"D\" is not finite"),
    (_set("DH.joints.0.D", 0.5).replace('"D": 0.5', '"D": 0.5, "D": 0.6', 1),
     "duplicate key 'D'"),
    ('{"DH": {"convention": "modified", "joints": [}', "malformed json"),
])
def test_malformed_arm_json_is_refused_naming_the_problem(tmp_path, text, message):
    p = tmp_path / "bad.json"
    p.write_text(text)
    with pytest.raises(rcmarm.URDFError, match=message) as e:
        rcmarm.load_robot(p)
    assert str(p) in str(e.value)


def test_unsupported_and_duplicate_joints(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text(_set("DH.joints.0.type", "universal"))
    with pytest.raises(rcmarm.UnsupportedJointError, match="unsupported joint type"):
        rcmarm.load_robot(p)
    d = _base()
    d["DH"]["joints"].append(dict(d["DH"]["joints"][0]))
    p.write_text(json.dumps(d))
    with pytest.raises(rcmarm.URDFError, match="DH joint names used twice: yaw"):
        rcmarm.load_robot(p)
    with pytest.raises(rcmarm.URDFError, match="DH kinematics file not found"):
        read_dh(tmp_path / "missing.json")


@pytest.mark.parametrize("tool, message", [
    ({"jaw": {"qmin": 0}}, "neither \"DH\" nor \"tooltip_offset\""),
    ({"tooltip_offset": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "4x4 array of numbers"),
    ({"tooltip_offset": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]},
     "not a rigid transform"),
    ({"tooltip_offset": np.eye(4).tolist(), "jaw": {"qmin": 1, "qmax": 0}}, "jaw qmin 1"),
    ({"tooltip_offset": np.eye(4).tolist(), "jaw": [0, 1]}, "\"jaw\" must be an object"),
    ({"DH": {"joints": [{"name": "yaw", "alpha": 0, "A": 0, "theta": 0, "D": 0.4,
                         "type": "revolute"}]}}, "DH joint names used twice: yaw"),
])
def test_malformed_tool_json(tmp_path, tool, message):
    arm = tmp_path / "arm.json"
    arm.write_text(json.dumps(_base()))
    p = tmp_path / "tool.json"
    p.write_text(json.dumps(tool))
    with pytest.raises(rcmarm.URDFError, match=message):
        read_dh(arm, p)


def test_a_tool_inherits_the_arms_convention(tmp_path):
    arm = tmp_path / "arm.json"
    arm.write_text(json.dumps(_base()))
    tool = tmp_path / "tool.json"
    tool.write_text(json.dumps({"DH": {"joints": [
        {"name": "roll", "alpha": 0, "A": 0, "theta": 0, "D": 0.4, "type": "revolute"}]}}))
    m = read_dh(arm, tool)
    assert [r.convention for r in m.rows] == ["modified", "modified"]
    assert m.rows[1].qmin == -math.inf and m.rows[1].qmax == math.inf  # no limits written


# ---------------------------------------------------------------- arm TOMLs with dh/tool
def test_arm_toml_with_dh_and_tool_paths_relative_to_it(tmp_path):
    (tmp_path / "sub").mkdir()
    for f in ("PSM_Si.dh.json", "LARGE_NEEDLE_DRIVER_420006.tool.json"):
        (tmp_path / "sub" / f).write_text((SI / f).read_text())
    toml = tmp_path / "si.toml"
    toml.write_text('dh = "sub/PSM_Si.dh.json"\ntool = "sub/LARGE_NEEDLE_DRIVER_420006.tool.json"\n'
                    'eef_frame = "wrist_yaw_link"\nrcm_frame = "rcm"\nroll_joint = "yaw"\n'
                    'gripper_joints = ["jaw"]\n')
    robot = _load(toml)
    assert robot.arm.description.model_format == "dh"
    assert robot.actuated_joint_names[robot.arm.instrument_roll] == "roll"
    assert [robot.actuated_joint_names[i] for i in robot.arm.wrist] == ["wrist_pitch",
                                                                       "wrist_yaw"]


@pytest.mark.parametrize("body, message", [
    ('urdf = "a.urdf"\ndh = "a.json"\n', "exactly one of them"),
    ('eef_frame = "x"\n', "give the model as 'urdf' or as 'dh'"),
    ('urdf = "a.urdf"\ntool = "t.json"\n', "'tool' \\(a dVRK tool json\\) goes with 'dh'"),
    ('dh = ""\n', "'dh' must be a non-empty string"),
])
def test_arm_toml_model_keys(tmp_path, body, message):
    toml = tmp_path / "arm.toml"
    toml.write_text(body + 'eef_frame = "x"\nroll_joint = "yaw"\n'
                    if "eef_frame" not in body else body + 'roll_joint = "yaw"\n')
    with pytest.raises(rcmarm.ArmDescriptionError, match=message):
        rcmarm.load_robot(toml)


def test_arm_toml_with_a_missing_dh_file(tmp_path):
    toml = tmp_path / "arm.toml"
    toml.write_text('dh = "nope.json"\neef_frame = "x"\nroll_joint = "yaw"\n')
    with pytest.raises(rcmarm.URDFError, match="nope.json"):
        rcmarm.load_robot(toml)


# ---------------------------------------------------------------- the CLI
def test_cli_info_on_a_dh_json(capsys):
    rc = main(["info", str(ECM / "ECM.dh.json")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "robot 'ECM': 4 actuated joints, 4 moving URDF joints, 6 frames (root 'base')" in out
    assert "insertion" in out and "prismatic" in out and err == ""
    rc = main(["info", "dvrk_psm_si_dh", "--json"])
    out, err = capsys.readouterr()
    d = json.loads(out)
    assert rc == 0 and d["arm"]["rcm_frame"] == "rcm" and d["arm"]["rcm_check"]["ok"]
    assert err == ""


def test_cli_info_on_a_bad_json(tmp_path, capsys):
    p = tmp_path / "bad.json"
    p.write_text(_set("DH.convention", "craig"))
    rc = main(["info", str(p)])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "unknown DH convention 'craig'" in err


def test_a_fifo_as_a_dh_file_is_refused_without_hanging(tmp_path):
    import os

    fifo = tmp_path / "arm.json"
    os.mkfifo(fifo)
    with pytest.raises(rcmarm.URDFError, match="not a regular file"):
        rcmarm.load_robot(fifo)
