"""The ``rcmarm`` command line: info, fk, jacobian; happy paths and bad input."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PSM_TOML, bundled_available, erd_path, load_model
from rcmarm.cli import main

needs_bundled = pytest.mark.skipif(not bundled_available(), reason="bundled Arm V1.0 missing")
UR5 = erd_path("ur_description/urdf/ur5_robot.urdf")


def run(capsys, *argv: str) -> tuple[int, str, str]:
    with warnings.catch_warnings():
        rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def run_json(capsys, *argv: str) -> dict:
    rc, out, err = run(capsys, *argv, "--json")
    assert rc == 0, err
    return json.loads(out)


# ---------------------------------------------------------------- happy paths
@needs_bundled
def test_info_subprocess():
    p = subprocess.run([sys.executable, "-m", "rcmarm.cli", "info"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "robot 'arm_v1': 11 actuated joints, 13 moving URDF joints" in p.stdout
    assert "Joint8" in p.stdout and "= -1·Joint7" in p.stdout
    assert "coupling A: 13x11" in p.stdout
    assert ": ok" in p.stdout
    assert p.stderr == ""


@needs_bundled
def test_info_json(capsys):
    robot = load_model("arm_v1")
    d = run_json(capsys, "info")
    assert d["name"] == "arm_v1" and d["n_actuated"] == 11
    assert d["actuated_joint_names"] == list(robot.actuated_joint_names)
    assert d["frames"] == list(robot.frame_names)
    np.testing.assert_array_equal(d["coupling_matrix"], robot.coupling.A)
    j8 = next(j for j in d["joints"] if j["name"] == "Joint8")
    assert j8["coupling"] == {"joint": "Joint7", "multiplier": -1.0, "offset": 0.0}
    assert d["arm"]["eef_frame"] == "Link13" and d["arm"]["rcm_frame"] == "rcm"
    assert d["arm"]["rcm_check"]["max_axis_distance"] <= 1e-9


def test_info_psm_and_plain_urdf(capsys):
    rc, out, err = run(capsys, "info", PSM_TOML)
    assert rc == 0
    assert "pitch_4" in out and "= -1·pitch" in out
    assert "RCM frame          : PSM1_RCM_link" in out
    assert "mesh" not in err  # the PSM's meshes are absent: said where they are drawn (25.6)
    d = run_json(capsys, "info", UR5)
    assert d["n_actuated"] == 6 and "arm" not in d


@needs_bundled
def test_fk_json_default_q_is_home(capsys):
    robot = load_model("arm_v1")
    d = run_json(capsys, "fk")
    assert d["joint_names"] == list(robot.actuated_joint_names)
    assert d["q"] == list(robot.home)
    assert list(d["poses"]) == ["Link6", "rcm", "Link13", "tip"]  # p_car, RCM, eef, tip
    for frame, X in d["poses"].items():
        assert np.shape(X) == (4, 4)
        np.testing.assert_array_equal(X, robot.pose(robot.home, frame))


@needs_bundled
def test_fk_json_q_frame_all(capsys):
    robot = load_model("arm_v1")
    q = np.linspace(-0.1, 0.1, 11)
    d = run_json(capsys, "fk", "--q", *(repr(float(v)) for v in q), "--frame", "Link9")
    np.testing.assert_array_equal(d["q"], q)
    assert list(d["poses"]) == ["Link9"]
    np.testing.assert_array_equal(d["poses"]["Link9"], robot.pose(q, "Link9"))
    d = run_json(capsys, "fk", "--all")
    assert list(d["poses"]) == list(robot.frame_names)


def test_fk_text(capsys):
    rc, out, _ = run(capsys, "fk", PSM_TOML, "--q", "0.1", "0.2", "0.05", "0", "0", "0", "0")
    assert rc == 0
    assert out.startswith("q = 0.1 0.2 0.05")
    assert "PSM1_tool_tip_link:" in out and "PSM1_RCM_link:" in out
    robot = load_model("psm")
    X = robot.pose([0.1, 0.2, 0.05, 0, 0, 0, 0], "PSM1_tool_tip_link")
    block = out.split("PSM1_tool_tip_link:\n")[1].splitlines()[:4]
    np.testing.assert_allclose([[float(v) for v in ln.split()] for ln in block], X, atol=1e-6)


@needs_bundled
@pytest.mark.parametrize("which", ["car5", "car6", "rcm", "all"])
def test_jacobian_which_json(capsys, which):
    robot = load_model("arm_v1")
    d = run_json(capsys, "jacobian", "--which", which)
    J = robot.arm_jacobian(robot.home, which)
    assert np.shape(d["jacobian"]) == J.shape
    np.testing.assert_array_equal(d["jacobian"], J)
    assert d["which"] == which
    assert d["columns"] == [robot.actuated_joint_names[i] for i in robot.arm.indices(which)]


def test_jacobian_rcm_json_psm_at_q(capsys):
    robot = load_model("psm")
    q = [0.2, -0.3, 0.12, 0.4, 0.1, -0.2, 0.3]
    d = run_json(capsys, "jacobian", PSM_TOML, "--which", "rcm", "--q", *map(str, q))
    assert np.shape(d["jacobian"]) == (6, 6)
    np.testing.assert_array_equal(d["jacobian"], robot.arm_jacobian(q, "rcm"))


@needs_bundled
def test_jacobian_default_and_frame(capsys):
    robot = load_model("arm_v1")
    d = run_json(capsys, "jacobian")
    assert d["which"] == "all"
    np.testing.assert_array_equal(d["jacobian"], robot.arm_jacobian(robot.home, "all"))
    d = run_json(capsys, "jacobian", "--frame", "tip")
    assert d["frame"] == "tip" and d["columns"] == list(robot.actuated_joint_names)
    np.testing.assert_array_equal(d["jacobian"], robot.jacobian(robot.home, "tip"))
    rc, out, _ = run(capsys, "jacobian", "--which", "rcm")
    assert rc == 0 and out.startswith("Jacobian (which rcm), 6x6, rows [vx vy vz wx wy wz]")


def test_jacobian_plain_urdf_defaults_to_a_distal_frame(capsys):
    d = run_json(capsys, "jacobian", UR5)
    assert d["frame"] == "tool0"
    robot = load_model("ur5")
    np.testing.assert_array_equal(d["jacobian"], robot.jacobian(robot.home, "tool0"))
    assert np.abs(d["jacobian"]).max() > 0.1


# ---------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def bad_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    files = {
        "malformed.urdf": '<robot name="x"><link name="a"></robot>',
        "cycle.urdf": ('<robot name="x"><link name="a"/><link name="b"/>'
                       '<joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint>'
                       '<joint name="j2" type="fixed"><parent link="b"/><child link="a"/></joint>'
                       "</robot>"),
        "floating.urdf": ('<robot name="x"><link name="a"/><link name="b"/>'
                          '<joint name="j" type="floating"><parent link="a"/><child link="b"/>'
                          "</joint></robot>"),
        "bomb.urdf": ('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaa">'
                      '<!ENTITY b "&a;&a;&a;&a;">]><robot name="&b;"><link name="a"/></robot>'),
        "nan.urdf": ('<robot name="x"><link name="a"/><link name="b"/><joint name="j" '
                     'type="continuous"><parent link="a"/><child link="b"/>'
                     '<origin xyz="0 nan 0"/></joint></robot>'),
        "bad.toml": "urdf = [\n",
        "missing_urdf.toml": 'urdf = "nope.urdf"\neef_frame = "a"\nroll_joint = "j"\n',
    }
    for name, text in files.items():
        (d / name).write_text(text)
    (d / "latin1.toml").write_bytes('urdf = "ré"\n'.encode("latin-1"))
    return d


BAD_ARGV = {
    "malformed XML": (["info", "{d}/malformed.urdf"], "malformed"),
    "cycle": (["fk", "{d}/cycle.urdf"], "cycle"),
    "floating joint": (["jacobian", "{d}/floating.urdf"], "floating"),
    "entity bomb": (["info", "{d}/bomb.urdf"], "entities"),
    "NaN in the file": (["fk", "{d}/nan.urdf"], "NaN"),
    "malformed TOML": (["info", "{d}/bad.toml"], "TOML"),
    "TOML not UTF-8": (["fk", "{d}/latin1.toml"], "UTF-8"),
    "TOML names a missing URDF": (["info", "{d}/missing_urdf.toml"], "not found"),
    "missing file": (["fk", "{d}/none.urdf"], "not found"),
    "a folder": (["info", "{d}"], "cannot read"),
    "q wrong length": (["fk", "--q", "1", "2"], "shape"),
    "q NaN": (["jacobian", "--q", "nan", *["0"] * 10], "NaN"),
    "q not a number": (["fk", "--q", "abc"], "invalid float"),
    "unknown frame": (["fk", "--frame", "nope"], "valid frames"),
    "unknown frame (jacobian)": (["jacobian", "--frame", "nope"], "valid frames"),
    "frame and which": (["jacobian", "--frame", "Link13", "--which", "rcm"], "not both"),
    "which without arm": (["jacobian", str(UR5), "--which", "rcm"], "arm description"),
    "unknown which": (["jacobian", "--which", "car9"], "invalid choice"),
    "unknown flag": (["fk", "--bogus"], "unrecognized"),
    "unknown command": (["frobnicate"], "invalid choice"),
}


@pytest.mark.parametrize("case", list(BAD_ARGV))
def test_bad_input_exits_2_with_one_line(capsys, bad_files, case):
    argv, word = BAD_ARGV[case]
    if not bundled_available() and not any("{d}" in a or a == str(UR5) for a in argv):
        pytest.skip("uses the bundled model")
    rc, out, err = run(capsys, *(a.format(d=bad_files) for a in argv))
    assert rc == 2
    assert out == ""
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("rcmarm: error: ")  # one prefix for every error
    assert word.lower() in lines[0].lower(), lines[0]


@pytest.mark.parametrize("argv, word", [
    (["info", "{d}/malformed.urdf"], "malformed"),
    (["jacobian", "{d}/bomb.urdf", "--which", "rcm"], "entities"),
    (["fk", str(PSM_TOML), "--q", "1", "2"], "shape"),
])
def test_bad_input_subprocess(bad_files, argv, word):
    p = subprocess.run([sys.executable, "-m", "rcmarm.cli", *(a.format(d=bad_files) for a in argv)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert p.stdout == ""
    lines = p.stderr.splitlines()
    # The PSM's missing meshes add warning lines before the one error line.
    assert all(ln.startswith("rcmarm: warning:") for ln in lines[:-1]), p.stderr
    assert lines[-1].startswith("rcmarm: error:") and word in lines[-1]


def test_no_command_prints_help(capsys):
    rc, out, err = run(capsys)
    assert rc == 2 and "usage: rcmarm" in out


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert rcmarm.__version__ in capsys.readouterr().out


def test_simulate_says_every_file_it_wrote_and_warns_of_degrees(tmp_path):
    """Issue 25.6: the "wrote" line named log.csv and summary.json, not run.npz; an --offset
    of 90 (degrees meant) converged to 90 rad without a word."""
    out = tmp_path / "r"
    r = subprocess.run([sys.executable, "-m", "rcmarm.cli", "simulate", "--offset", "0", "0",
                        "0", "0", "0", "90", "--out", str(out), "--no-plots", "--max-time",
                        "0.05", "--exit-zero"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    wrote = [ln for ln in r.stdout.splitlines() if "wrote" in ln][0]
    assert all(str(out / n) in wrote for n in ("log.csv", "run.npz", "summary.json"))
    assert "rcmarm: warning: --offset: the angles are in radians and 90 is beyond 2 pi" \
        in r.stderr
    assert "1.571 rad" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "rcmarm.cli", "simulate", "--offset", "0", "0",
                        "0", "0", "0", "0.3", "--out", str(out), "--no-plots", "--max-time",
                        "0.05", "--exit-zero"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "radians" not in r.stderr, r.stderr


def test_other_packages_warnings_are_not_rcmarm_warnings(capsys):
    """Issue 25.6: Dask's "Port 8787 is already in use" and unclosed-socket notices printed as
    ``rcmarm: warning:``, reading like rcmarm bugs. Another package's warning is named as its;
    its resource and deprecation notices are not shown."""
    import os

    import rcmarm.cli as cli
    from rcmarm.exceptions import RcmarmWarning

    site = os.path.join(os.sep, "venv", "lib", "python3.11", "site-packages")
    own = os.path.join(os.path.dirname(rcmarm.__file__), "sim", "simulate.py")

    def w(msg, cat, filename):
        return warnings.WarningMessage(cat(msg), cat, filename, 1)

    cli._print_warnings([
        w("kept at the limit", RcmarmWarning, os.path.join(site, "distributed", "x.py")),
        w("an rcmarm UserWarning", UserWarning, own),
        w("Port 8787 is already in use", UserWarning, os.path.join(site, "distributed", "node.py")),
        w("unclosed <socket>", ResourceWarning, os.path.join(site, "zmq", "sugar", "socket.py")),
        w("old API", DeprecationWarning, os.path.join(site, "dask", "base.py")),
        w("kept at the limit", RcmarmWarning, own),  # the same message once
    ])
    err = capsys.readouterr().err.splitlines()
    assert err == ["rcmarm: warning: kept at the limit", "rcmarm: warning: an rcmarm UserWarning",
                   "rcmarm: warning (from distributed): Port 8787 is already in use"]
