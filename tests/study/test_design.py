"""Design sweeps (issue #14.4): a changed URDF origin moves the FK as the transform says
(checked against Pinocchio on the rewritten URDF), the zero design reproduces the plain port
study, the same table from one process and two Dask workers, the RCM check flags a design
that breaks the remote center, the sweep file and the CLI."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PinRef
from rcmarm.cli import main
from rcmarm.model.loader import read_model
from rcmarm.study import Ellipsoid, StudyError, ports, sphere_ports
from rcmarm.study.design import (
    DesignParam,
    apply_design,
    design_sweep,
    load_designs,
    read_sweep_file,
)

pytest.importorskip("pyarrow")


def _scene(robot):
    c = robot.pose(robot.home, robot.arm.rcm_frame)[:3, 3] + [0.0, 0.0, -0.12]
    P, N = sphere_ports(c, 0.10, math.radians(60), n_ring=3, n_rings=1)
    return Ellipsoid(tuple(c), (0.025, 0.025, 0.015)), P, N


def test_apply_design_moves_the_fk(arm_v1, rng):
    urdf, desc = read_model(None)
    changed = apply_design(urdf, {("Joint6", "xyz", 0): 0.05, ("Joint7", "rpy", 2): 0.1})
    with pytest.warns(rcmarm.RcmarmWarning, match="instrument line"):  # the RCM is broken
        robot = rcmarm.Robot(changed, arm=desc)
    q = rng.uniform(arm_v1.lower, arm_v1.upper)
    # the child of Joint6 (Link6) moves by 5 cm along its parent's (Link5's) x axis
    X5 = arm_v1.pose(q, "Link5")
    np.testing.assert_allclose(robot.pose(q, "Link6")[:3, 3],
                               arm_v1.pose(q, "Link6")[:3, 3] + 0.05 * X5[:3, 0], atol=1e-12)
    # Pinocchio on the same URDF with the origins rewritten by hand
    text = urdf.path.read_text()
    j6 = next(j for j in urdf.joints if j.name == "Joint6")
    j7 = next(j for j in urdf.joints if j.name == "Joint7")
    from scipy.spatial.transform import Rotation

    def origin_xml(X):
        rpy = Rotation.from_matrix(X[:3, :3]).as_euler("xyz")
        return (f'<origin xyz="{X[0, 3]:.17g} {X[1, 3]:.17g} {X[2, 3]:.17g}" '
                f'rpy="{rpy[0]:.17g} {rpy[1]:.17g} {rpy[2]:.17g}"/>')

    import re

    def rewrite(text, name, X):
        pat = re.compile(r'(<joint\s+name="' + name + r'"[^>]*>.*?)<origin[^>]*/>', re.S)
        new, n = pat.subn(lambda m: m.group(1) + origin_xml(X), text, count=1)
        assert n == 1
        return new

    X6 = j6.origin.copy()
    X6[0, 3] += 0.05
    X7 = j7.origin.copy()
    rpy = Rotation.from_matrix(X7[:3, :3]).as_euler("xyz")
    rpy[2] += 0.1
    X7[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    xml = rewrite(rewrite(text, "Joint6", X6), "Joint7", X7)
    pin = PinRef(robot, xml=xml)
    got = pin.poses(robot.q_urdf(q), ["Link13"])["Link13"]
    np.testing.assert_allclose(robot.pose(q, "Link13"), got, atol=1e-10)
    with pytest.raises(StudyError, match="unknown URDF joint"):
        apply_design(urdf, {("JointX", "xyz", 0): 0.1})


def test_zero_design_is_the_port_study_and_workers_agree(arm_v1):
    region, P, N = _scene(arm_v1)
    params = [DesignParam("Joint10", "xyz", 2, (0.0, 0.02)),
              DesignParam("Joint6", "xyz", 2, (0.0, -0.03))]
    kw = dict(n_targets=150, n_samples=1 << 13, progress=False)
    a = design_sweep(None, params, region, P, N, scheduler="process", **kw)
    b = design_sweep(None, params, region, P, N, workers=2, **kw)
    assert a.columns == b.columns and np.array_equal(a.coverage, b.coverage)
    assert a.columns["Joint10.xyz[2]"] == [0.0, 0.0, 0.02, 0.02]
    assert a.columns["Joint6.xyz[2]"] == [0.0, -0.03, 0.0, -0.03]
    plain = ports(arm_v1, region, P, N, scheduler="process", **kw)
    np.testing.assert_array_equal(a.coverage[0], plain.table["coverage"])
    assert a.columns["best_coverage"][0] == plain.table["coverage"][plain.best]
    # moving the insertion joint off the roll/pitch axes' meeting point breaks the RCM;
    # moving the whole RCM arm (Joint6, ahead of it) does not
    assert a.columns["rcm_ok"] == [True, True, False, False]
    assert a.columns["rcm_error"][2] == pytest.approx(0.02, rel=1e-6)
    assert len(set(a.columns["model_hash"])) == 4


def test_sweep_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[[origin]]\njoint = "Joint10"\nxyz = 2\nvalues = [0.0, 0.01]\n'
                 '[[origin]]\njoint = "Joint5"\nrpy = 0\nvalues = [0.1]\n')
    p = read_sweep_file(f)
    assert p == [DesignParam("Joint10", "xyz", 2, (0.0, 0.01)),
                 DesignParam("Joint5", "rpy", 0, (0.1,))]
    for text, msg in (("", "needs \\[\\[origin\\]\\]"),
                      ('[[origin]]\nxyz = 1\nvalues = [0.1]\n', "joint"),
                      ('[[origin]]\njoint = "J"\nvalues = [0.1]\n', "one of xyz"),
                      ('[[origin]]\njoint = "J"\nxyz = 3\nvalues = [0.1]\n', "0, 1 or 2"),
                      ('[[origin]]\njoint = "J"\nxyz = 1\nvalues = []\n', "non-empty"),
                      ('[[origin]]\njoint = "J"\nxyz = 1\nvalues = [nan]\n', "finite"),
                      ("[[origin]\n", "malformed")):
        f.write_text(text)
        with pytest.raises(StudyError, match=msg):
            read_sweep_file(f)


def test_cli_design(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[[origin]]\njoint = "Joint6"\nxyz = 2\nvalues = [0.0, 0.05]\n')
    out = tmp_path / "d.parquet"
    rc = main(["design", "--sweep", str(f), "--ellipsoid", "0.7136", "0", "-0.994", "0.025",
               "0.025", "0.015", "--cap", "0.7136", "0", "-0.994", "0.10", "45", "--rings",
               "1", "--ring-size", "3", "--n-targets", "100", "--samples", "8192", "--out",
               str(out), "--single-process", "--json"])
    o, e = capsys.readouterr()
    assert rc == 0, e
    s = json.loads(o)
    assert s["designs"] == 2 and s["params"] == ["Joint6.xyz[2]"]
    back = load_designs(out)
    assert back.columns["Joint6.xyz[2]"] == [0.0, 0.05] and back.coverage.shape == (2, 4)
    assert back.meta["params"] == ["Joint6.xyz[2]"]
    f.write_text('[[origin]]\njoint = "Nope"\nxyz = 2\nvalues = [0.0]\n')
    rc = main(["design", "--sweep", str(f), "--box", "0", "0", "0", "1", "1", "1", "--cap",
               "0", "0", "0", "0.1", "30", "--out", str(out), "--single-process"])
    e = capsys.readouterr().err
    assert rc == 2 and "unknown URDF joint" in e and len(e.strip().splitlines()) == 1


def test_needs_an_arm_description():
    from helpers import PSM_URDF

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        urdf, _ = read_model(PSM_URDF)
    with pytest.raises(StudyError, match="arm description"):
        design_sweep((urdf, None), [DesignParam("yaw", "xyz", 0, (0.0,))],
                     [[0, 0, 0]], [[0, 0, 0.1]], [[0, 0, 1]], scheduler="process")
