"""Hostile models (issue #10, point 8): every bad model file ends in a named RcmarmError.

``rcmarm.load_robot`` raises an :class:`rcmarm.RcmarmError` subclass and ``rcmarm info`` exits
with code 2 and one line on stderr (no traceback), in bounded time and memory: huge, sparse,
non-regular (FIFO, ``/dev/zero``) and deeply nested files, absurd numbers, bools for numbers,
mesh paths that leave the model's folder. The corpus runs in a subprocess with a timeout and an
address-space limit, so that a hang or a memory blow-up fails the test instead of the machine.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import rcmarm
import rcmarm.cli
from helpers import RCM_ARM_COUPLING, RCM_ARM_TOML, rcm_arm_urdf
from rcmarm.arm_io import MAX_MESH_BYTES, MAX_MODEL_BYTES
from rcmarm.model import parse_urdf, parse_urdf_string

HAS_FIFO = hasattr(os, "mkfifo")
HAS_DEV_ZERO = Path("/dev/zero").exists()

L2 = '<link name="a"/><link name="b"/>'
L3 = L2 + '<link name="c"/>'
LIM = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'


def _j(name="j", parent="a", child="b", jtype="revolute", origin="", axis="0 0 1", limit=LIM,
       extra=""):
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/>'
            f'<child link="{child}"/>{origin}<axis xyz="{axis}"/>{limit}{extra}</joint>')


def _robot(body: str) -> str:
    return f'<?xml version="1.0"?>\n<robot name="bad">{body}</robot>\n'


GOOD_URDF = _robot(L2 + _j())
GOOD_TOML = RCM_ARM_TOML.format(urdf="arm.urdf", rcm="rcm_link") + RCM_ARM_COUPLING.format()


def _toml(extra_top: str = "", replace: tuple[str, str] | None = None, extra_end: str = "") -> str:
    text = GOOD_TOML
    if replace is not None:
        assert replace[0] in text, replace
        text = text.replace(*replace)
    return extra_top + text + extra_end


# name -> URDF text (a .urdf file) ----------------------------------------------------------
URDF_TEXT: dict[str, str | bytes] = {
    "truncated XML": GOOD_URDF[: len(GOOD_URDF) // 2],
    "wrong root": '<?xml version="1.0"?><sdf version="1.6"><model name="m"/></sdf>',
    "empty file": "",
    "only whitespace": "  \n\t\n",
    "binary garbage": bytes(range(256)) * 8,
    "no links": '<robot name="x"/>',
    "unnamed link": _robot('<link/><link name="b"/>'),
    "missing parent link": _robot(L2 + _j(parent="nope")),
    "missing child link": _robot(L2 + _j(child="nope")),
    "no parent element": _robot(L2 + '<joint name="j" type="fixed"><child link="b"/></joint>'),
    "cycle": _robot(L2 + _j("j1", "a", "b") + _j("j2", "b", "a")),
    "cycle beside the root": _robot(L3 + _j("j1", "b", "c") + _j("j2", "c", "b")),
    "two roots": _robot(L3 + _j()),
    "self loop": _robot(L2 + _j(child="a")),
    "duplicate link": _robot(L2 + '<link name="b"/>' + _j()),
    "duplicate joint": _robot(L3 + _j("j", "a", "b") + _j("j", "b", "c")),
    "unknown joint type": _robot(L2 + _j(jtype="hinge")),
    "floating joint": _robot(L2 + _j(jtype="floating")),
    "mimic of a missing joint": _robot(L2 + _j(extra='<mimic joint="ghost"/>')),
    "mimic cycle": _robot(L3 + _j("j1", "a", "b", extra='<mimic joint="j2"/>')
                          + _j("j2", "b", "c", extra='<mimic joint="j1"/>')),
    "mimic multiplier not a number": _robot(L3 + _j("j1", "a", "b") + _j(
        "j2", "b", "c", extra='<mimic joint="j1" multiplier="two"/>')),
    "origin not a number": _robot(L2 + _j(origin='<origin xyz="0 zero 0"/>')),
    "origin NaN": _robot(L2 + _j(origin='<origin xyz="0 nan 0"/>')),
    "origin 1e308": _robot(L2 + _j(origin='<origin xyz="1e308 0 0"/>')),
    "origins 1e308 along a chain": _robot(
        L3 + _j(origin='<origin xyz="1e308 0 0"/>')
        + '<joint name="k" type="fixed"><parent link="b"/><child link="c"/>'
          '<origin xyz="1e308 0 0"/></joint>'),
    "origin 1e400 (overflows to inf)": _robot(L2 + _j(origin='<origin xyz="1e400 0 0"/>')),
    "axis 1e308": _robot(L2 + _j(axis="1e308 1e308 0")),
    "axis zero": _robot(L2 + _j(axis="0 0 0")),
    "axis subnormal": _robot(L2 + _j(axis="1e-320 0 0")),
    "lower above upper": _robot(L2 + _j(limit='<limit lower="1" upper="-1" velocity="1"/>')),
    "negative velocity": _robot(L2 + _j(limit='<limit lower="-1" upper="1" velocity="-1"/>')),
    "limit not a number": _robot(L2 + _j(limit='<limit lower="low" upper="1"/>')),
    "mesh without filename": _robot('<link name="a"><visual><geometry><mesh/></geometry>'
                                    "</visual></link>"),
    "non-UTF-8 bytes": _robot('<link name="Gelenk_\xe4"/>').encode("latin-1"),
    "unknown encoding": '<?xml version="1.0" encoding="klingon"?><robot name="x"/>',
    "entity bomb": ('<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa">'
                    '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">'
                    '<!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">]>'
                    '<robot name="&c;"><link name="a"/></robot>'),
    "external entity": ('<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY x SYSTEM '
                        '"file:///etc/passwd">]><robot name="x"><link name="&x;"/></robot>'),
    "undefined entity": '<robot name="&x;"><link name="a"/></robot>',
    "100000-deep XML": '<robot name="x">' + "<g>" * 100_000 + "</g>" * 100_000 + "</robot>",
    "8 MB comment, no links": "<!--" + "x" * (8 << 20) + '--><robot name="x"/>',
    "long mesh filename": _robot('<link name="a"><visual><geometry><mesh filename="'
                                 + "d/" * 3000 + 'x.stl"/></geometry></visual></link>'
                                 + '<link name="b"/>' + _j(axis="0 0 0")),
}

# name -> (TOML text, URDF text or None for the good URDF) -----------------------------------
TOML_TEXT: dict[str, str | bytes] = {
    "TOML malformed": "urdf = \n",
    "TOML not UTF-8": 'urdf = "r\xe9.urdf"\n'.encode("latin-1"),
    "TOML missing urdf key": _toml(replace=('urdf = "arm.urdf"\n', "")),
    "TOML urdf not a string": _toml(replace=('urdf = "arm.urdf"', "urdf = 3")),
    "TOML names a missing URDF": _toml(replace=('urdf = "arm.urdf"', 'urdf = "gone.urdf"')),
    "TOML names a folder as URDF": _toml(replace=('urdf = "arm.urdf"', 'urdf = "sub"')),
    "TOML unknown key": _toml(extra_top='colour = "red"\n'),
    "TOML multiplier = true": _toml(replace=("multiplier = -1.0", "multiplier = true")),
    "TOML offset = false": _toml(replace=("offset = 0.0", "offset = false")),
    "TOML multiplier a string": _toml(replace=("multiplier = -1.0", 'multiplier = "-1"')),
    "TOML home of bools": _toml(extra_top="home = [true, false, 0, 0, 0, 0, 0, 0]\n"),
    "TOML home too short": _toml(extra_top="home = [0.0]\n"),
    "TOML coupling not a table": _toml(extra_top="coupling = 3\n",
                                       replace=(RCM_ARM_COUPLING.format(), "")),
    "TOML eef not a frame": _toml(replace=('eef_frame = "L13"', 'eef_frame = "L99"')),
    "TOML 100000-deep array": "x = " + "[" * 100_000 + "]" * 100_000 + "\n",
    "TOML 100000-deep inline table": "x = " + "{a = " * 100_000 + "1" + "}" * 100_000 + "\n",
    "TOML limits not a table": _toml(extra_top="limits = 3\n"),
    "TOML limits of an unknown joint": _toml(extra_end="[limits]\nJ99 = { lower = -1.0 }\n"),
    "TOML limits bool": _toml(extra_end="[limits]\nJ1 = { upper = true }\n"),
    "TOML limits lower above upper": _toml(extra_end="[limits]\nJ1 = { lower = 1, upper = 0 }\n"),
    "TOML limits unknown key": _toml(extra_end="[limits]\nJ1 = { effort = 3.0 }\n"),
    "TOML limits NaN": _toml(extra_end="[limits]\nJ1 = { velocity = nan }\n"),
}


def build_corpus(d: Path) -> dict[str, str]:
    """Write every bad model under ``d``; returns name -> the path to load."""
    out: dict[str, str] = {}
    for i, (name, text) in enumerate(URDF_TEXT.items()):
        p = d / f"u{i:02d}.urdf"
        p.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
        out[name] = str(p)
    (d / "arm.urdf").write_text(rcm_arm_urdf())
    (d / "sub").mkdir()
    for i, (name, text) in enumerate(TOML_TEXT.items()):
        p = d / f"t{i:02d}.toml"
        p.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
        out[name] = str(p)
    # files that are not what they claim: too big (sparse: no disk), a folder, a FIFO, a device
    for name, fname, size in (("50 GB sparse URDF", "huge.urdf", 50 << 30),
                              ("URDF just above the size limit", "big.urdf",
                               MAX_MODEL_BYTES + 1),
                              ("50 GB sparse TOML", "huge.toml", 50 << 30)):
        with open(d / fname, "wb") as f:
            f.truncate(size)
        out[name] = str(d / fname)
    (d / "folder.urdf").mkdir()
    out["a folder as URDF"] = str(d / "folder.urdf")
    out["a missing file"] = str(d / "none.urdf")
    if HAS_FIFO:
        os.mkfifo(d / "fifo.urdf")
        os.mkfifo(d / "fifo.toml")
        out["FIFO as URDF"] = str(d / "fifo.urdf")
        out["FIFO as TOML"] = str(d / "fifo.toml")
        p = d / "fifo_urdf.toml"
        p.write_text(_toml(replace=('urdf = "arm.urdf"', 'urdf = "fifo.urdf"')))
        out["TOML names a FIFO as URDF"] = str(p)
    if HAS_DEV_ZERO:
        out["/dev/zero as URDF"] = "/dev/zero"
        (d / "zero.toml").symlink_to("/dev/zero")
        out["/dev/zero as TOML (symlink)"] = str(d / "zero.toml")
    return out


# The corpus runner: in a child process with an address-space limit (a memory blow-up is a
# MemoryError there, not an exhausted machine) and a per-case alarm (a hang raises Hung).
_RUNNER = r"""
import contextlib, io, json, resource, signal, sys, warnings
resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
import rcmarm, rcmarm.cli

class Hung(BaseException):  # not an OSError (as TimeoutError is): nothing may catch it
    pass

def _alarm(*_):
    raise Hung("the case did not finish in 60 s")

signal.signal(signal.SIGALRM, _alarm)
for name, path in json.loads(sys.stdin.read()).items():
    res = {}
    try:
        signal.alarm(60)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rcmarm.load_robot(path)
        res["load"] = "loaded"
    except BaseException as e:
        res["load"] = type(e).__name__
        res["load_is_rcmarm"] = isinstance(e, rcmarm.RcmarmError)
        res["message"] = str(e)[:300]
    finally:
        signal.alarm(0)
    out, err = io.StringIO(), io.StringIO()
    try:
        signal.alarm(60)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            res["rc"] = rcmarm.cli.main(["info", path])
    except BaseException as e:
        res["rc"] = "raised " + type(e).__name__
    finally:
        signal.alarm(0)
    res["stderr"] = err.getvalue()[:2000]
    print(json.dumps({"name": name, **res}), flush=True)
"""


def run_corpus(d: Path) -> dict[str, dict]:
    cases = build_corpus(d)
    p = subprocess.run([sys.executable, "-c", _RUNNER], input=json.dumps(cases),
                       capture_output=True, text=True, timeout=900)
    results = {}
    for line in p.stdout.splitlines():
        r = json.loads(line)
        results[r.pop("name")] = r
    assert len(results) == len(cases), (p.returncode, p.stderr[-3000:])
    return results


def test_every_bad_model_ends_in_an_rcmarm_error(tmp_path):
    results = run_corpus(tmp_path)
    assert len(results) >= 40
    bad = {n: r for n, r in results.items() if not r.get("load_is_rcmarm")}
    assert not bad, json.dumps(bad, indent=1)
    for name, r in results.items():
        lines = r["stderr"].splitlines()
        assert r["rc"] == 2, (name, r)
        assert "Traceback" not in r["stderr"], (name, r)
        assert len(lines) == 1 and lines[0].startswith("rcmarm: error: "), (name, r)


# ---------------------------------------------------------------- the real CLI, in a process
def _cli(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rcmarm.cli", *argv], capture_output=True,
                          text=True, timeout=timeout)


def _one_error_line(p: subprocess.CompletedProcess, word: str) -> None:
    assert p.returncode == 2, p
    assert "Traceback" not in p.stderr and p.stdout == ""
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rcmarm: error: "), p.stderr
    assert word.lower() in lines[0].lower(), lines[0]


@pytest.mark.skipif(not HAS_FIFO, reason="no FIFOs on this system")
def test_cli_refuses_a_fifo_without_opening_it(tmp_path):
    os.mkfifo(tmp_path / "model.urdf")
    _one_error_line(_cli("info", str(tmp_path / "model.urdf"), timeout=60), "not a regular file")


@pytest.mark.skipif(not HAS_DEV_ZERO, reason="no /dev/zero")
def test_cli_refuses_dev_zero():
    _one_error_line(_cli("info", "/dev/zero", timeout=60), "not a regular file")


def test_cli_refuses_a_50_gb_sparse_model(tmp_path):
    with open(tmp_path / "huge.urdf", "wb") as f:
        f.truncate(50 << 30)
    _one_error_line(_cli("info", str(tmp_path / "huge.urdf"), timeout=60), "above the limit of")


def test_cli_refuses_a_deep_toml(tmp_path):
    (tmp_path / "deep.toml").write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    _one_error_line(_cli("info", str(tmp_path / "deep.toml"), timeout=60), "nested")


def test_cli_refuses_a_huge_origin(tmp_path):
    (tmp_path / "far.urdf").write_text(URDF_TEXT["origin 1e308"])  # type: ignore[arg-type]
    _one_error_line(_cli("info", str(tmp_path / "far.urdf")), "origin xyz")


# ---------------------------------------------------------------- numbers
@pytest.mark.parametrize("case, word", [
    ("origin 1e308", "too large"), ("origins 1e308 along a chain", "too large"),
    ("origin 1e400 (overflows to inf)", "NaN or inf"), ("axis 1e308", "axis"),
    ("axis zero", "zero axis"), ("axis subnormal", "zero axis")])
def test_absurd_numbers_are_refused(case, word):
    with pytest.raises(rcmarm.URDFError, match=word):
        rcmarm.Robot(parse_urdf_string(URDF_TEXT[case]))


def test_large_but_sane_values_still_load():
    """A 1 km origin and a CAD-noise axis are accepted; the axis is normalised."""
    robot = rcmarm.Robot(parse_urdf_string(_robot(
        L2 + _j(origin='<origin xyz="1000 0 -2.5e-17" rpy="1e3 0 0"/>', axis="0 0 -3"))))
    assert robot.pose([0.3], "b")[0, 3] == 1000.0
    np.testing.assert_array_equal(robot.joint_axis("j"), [0.0, 0.0, -1.0])
    assert np.all(np.isfinite(robot.jacobian([0.3], "b")))


@pytest.mark.parametrize("key, value", [("multiplier", "true"), ("offset", "false")])
def test_toml_bools_are_not_numbers(tmp_path, key, value):
    (tmp_path / "arm.urdf").write_text(rcm_arm_urdf())
    old = "multiplier = -1.0" if key == "multiplier" else "offset = 0.0"
    (tmp_path / "a.toml").write_text(_toml(replace=(old, f"{key} = {value}")))
    with pytest.raises(rcmarm.ArmDescriptionError, match="multiplier/offset must be numbers"):
        rcmarm.load_robot(tmp_path / "a.toml")


def test_toml_home_of_bools_is_refused(tmp_path):
    (tmp_path / "arm.urdf").write_text(rcm_arm_urdf())
    (tmp_path / "a.toml").write_text(_toml(extra_top="home = [true, 0, 0, 0, 0, 0, 0, 0]\n"))
    with pytest.raises(rcmarm.ArmDescriptionError, match="'home' must be a list of numbers"):
        rcmarm.load_robot(tmp_path / "a.toml")


# ---------------------------------------------------------------- files: size, kind, nesting
def test_model_size_limit_is_checked_before_reading(tmp_path):
    p = tmp_path / "big.urdf"
    with open(p, "wb") as f:
        f.truncate(MAX_MODEL_BYTES + 1)
    with pytest.raises(rcmarm.URDFError, match="above the limit of"):
        parse_urdf(p)
    with pytest.raises(rcmarm.URDFError, match="above the limit of"):
        parse_urdf_string(" " * (MAX_MODEL_BYTES + 1))


def test_a_long_comment_parses(tmp_path):
    """A model whose first 8 MB are a comment loads (the parse is linear in the size: the
    XML goes to expat in one piece, not in 1 MiB pieces that expat re-scans)."""
    p = tmp_path / "c.urdf"
    p.write_text("<!--" + "x" * (8 << 20) + "-->" + GOOD_URDF.split("?>", 1)[1])
    assert rcmarm.load_robot(p).n == 1


def test_deep_toml_is_an_arm_description_error(tmp_path):
    for text in (TOML_TEXT["TOML 100000-deep array"], TOML_TEXT["TOML 100000-deep inline table"]):
        (tmp_path / "d.toml").write_text(text)  # type: ignore[arg-type]
        with pytest.raises(rcmarm.ArmDescriptionError, match="nested too deeply"):
            rcmarm.load_robot(tmp_path / "d.toml")


@pytest.mark.skipif(not HAS_FIFO, reason="no FIFOs on this system")
def test_fifo_toml_is_refused(tmp_path):
    os.mkfifo(tmp_path / "a.toml")
    with pytest.raises(rcmarm.ArmDescriptionError, match="not a regular file"):
        rcmarm.load_robot(tmp_path / "a.toml")


# ---------------------------------------------------------------- mesh paths and mesh files
def _mesh_robot(names: list[str]) -> str:
    vis = "".join(f'<visual><geometry><mesh filename="{n}"/></geometry></visual>' for n in names)
    return f'<robot name="m"><link name="a">{vis}</link></robot>'


def test_mesh_paths_outside_the_model_folder_are_refused(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "x.stl").write_bytes(b"solid x\nendsolid x\n")
    model_dir = tmp_path / "models" / "m"
    (model_dir / "meshes").mkdir(parents=True)
    (model_dir / "meshes" / "ok.stl").write_bytes(b"solid x\nendsolid x\n")
    (model_dir / "link.stl").symlink_to(outside / "x.stl")  # a symlink that leaves the folder
    (tmp_path / "models" / "other" / "meshes").mkdir(parents=True)
    (tmp_path / "models" / "other" / "meshes" / "x.stl").write_bytes(b"solid x\nendsolid x\n")
    refused = ["../../outside/x.stl", str(outside / "x.stl"), (outside / "x.stl").as_uri(),
               "package://other/meshes/x.stl", "link.stl"]
    (model_dir / "r.urdf").write_text(_mesh_robot(["meshes/ok.stl", *refused]))
    with pytest.warns(rcmarm.RcmarmWarning) as record:
        model = parse_urdf(model_dir / "r.urdf")
    msgs = [str(w.message) for w in record if issubclass(w.category, rcmarm.RcmarmWarning)]
    outside_msgs = [m for m in msgs if "outside" in m]
    assert len(outside_msgs) == 1, msgs
    for fn in refused:
        assert repr(fn) in outside_msgs[0], (fn, outside_msgs[0])
    vis = model.links[0].visuals
    assert vis[0].path == model_dir / "meshes" / "ok.stl"
    assert all(v.path is None for v in vis[1:])  # treated as missing
    assert sum("outside" in n for n in model.warnings) == len(refused)


def test_mesh_paths_inside_the_models_own_package_are_read(tmp_path):
    """``package://<pkg>/`` of an enclosing folder named ``pkg`` (or whose package.xml names
    it), and relative paths within that package, resolve as before."""
    pkg = tmp_path / "ws" / "my_pkg"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    for n in ("a.stl", "b.stl"):
        (pkg / "meshes" / n).write_bytes(b"solid x\nendsolid x\n")
    (pkg / "urdf" / "r.urdf").write_text(_mesh_robot(["package://my_pkg/meshes/a.stl",
                                                      "../meshes/b.stl"]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = parse_urdf(pkg / "urdf" / "r.urdf")
    assert [v.path for v in model.links[0].visuals] == [pkg / "meshes" / "a.stl",
                                                       pkg / "meshes" / "b.stl"]
    # a clone in a folder of another name: the package.xml names the package
    clone = tmp_path / "my_pkg-main"
    pkg.rename(clone)
    (clone / "package.xml").write_text("<package><name>my_pkg</name></package>")
    model = parse_urdf(clone / "urdf" / "r.urdf")
    assert [v.path for v in model.links[0].visuals] == [clone / "meshes" / "a.stl",
                                                       clone / "meshes" / "b.stl"]


def test_mesh_file_size_and_kind_are_checked_before_reading(tmp_path):
    from rcmarm.viz import MeshError, load_stl

    big = tmp_path / "big.stl"
    with open(big, "wb") as f:
        f.truncate(50 << 30)  # sparse: takes no disk
    with pytest.raises(MeshError, match="above the limit of"):
        load_stl(big)
    with open(big, "wb") as f:
        f.truncate(MAX_MESH_BYTES + 1)
    with pytest.raises(MeshError, match="above the limit of"):
        load_stl(big)
    if HAS_FIFO:
        os.mkfifo(tmp_path / "fifo.stl")
        with pytest.raises(MeshError, match="not a regular file"):
            load_stl(tmp_path / "fifo.stl")
    if HAS_DEV_ZERO:
        with pytest.raises(MeshError, match="not a regular file"):
            load_stl("/dev/zero")


def test_a_huge_mesh_in_a_model_is_a_mesh_error(tmp_path):
    from rcmarm.viz import MeshError, link_geometry

    with open(tmp_path / "big.stl", "wb") as f:
        f.truncate(50 << 30)
    (tmp_path / "r.urdf").write_text(_mesh_robot(["big.stl"]))
    robot = rcmarm.load_robot(tmp_path / "r.urdf")
    with pytest.raises(MeshError, match="above the limit of"):
        link_geometry(robot)


def test_sizes_are_positive():
    assert MAX_MODEL_BYTES > 1 << 20 and MAX_MESH_BYTES >= MAX_MODEL_BYTES
    assert math.isfinite(MAX_MODEL_BYTES)


# ---------------------------------------------------------------- CLI friction (point 7)
def test_jacobian_car5_of_an_arm_without_cartesian_joints(capsys):
    from helpers import PSM_TOML

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = rcmarm.cli.main(["jacobian", str(PSM_TOML), "--which", "car5"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert err.strip() == "rcmarm: error: jacobian: this arm has no Cartesian joints: car5 is empty"
    rc = rcmarm.cli.main(["jacobian", str(PSM_TOML), "--which", "car6", "--json"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["columns"] == ["yaw"]


def test_info_table_keeps_long_names_and_numbers_apart(tmp_path, capsys):
    long = "ECM_remote_center_alias_fixed_joint_name"
    (tmp_path / "r.urdf").write_text(_robot(
        L3 + _j(limit='<limit lower="-1.23456789e-05" upper="1.23456789e-05" '
                                    'velocity="1.23456789e-07"/>')
        + f'<joint name="{long}" type="fixed"><parent link="b"/><child link="c"/></joint>'))
    assert rcmarm.cli.main(["info", str(tmp_path / "r.urdf")]) == 0
    rows = {ln.split()[0]: ln.split() for ln in capsys.readouterr().out.splitlines()
            if ln.startswith(("j ", long))}
    assert rows[long][:2] == [long, "fixed"]
    assert rows["j"][2:8] == ["a", "->", "b", "-1.23457e-05", "1.23457e-05", "1.23457e-07"]
