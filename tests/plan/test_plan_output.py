"""The plan's outputs: the scene TOML runs, the figure, the viewer drawing, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rcmarm.plan.export import plan_scene
from rcmarm.plan.figures import plan_figure
from rcmarm.plan.patient import body_from_mesh, check_ports, targets_in
from rcmarm.plan.search import PlanParams, dvrk_plan_arms, plan_procedure
from rcmarm.scene import load_scene, simulate_scene

trimesh = pytest.importorskip("trimesh")


@pytest.fixture(scope="module")
def small():
    m = trimesh.creation.box(extents=[0.3, 0.3, 0.3])
    body = body_from_mesh(m.vertices, m.faces)
    g = np.arange(-3, 4) * 0.03
    P = np.array([[x, 0.0, 0.15] for x in g] + [[0.0, y, 0.15] for y in g if y != 0])
    ports = check_ports(body, P, np.tile([0, 0, -1.0], (len(P), 1)))
    tg = targets_in(body, [[0.0, 0.0, 0.0]])
    arms = dvrk_plan_arms()
    res = plan_procedure(body, ports, tg, arms, PlanParams(n_samples=1024, top=5))
    return body, ports, tg, arms, res


def test_the_scene_puts_each_rcm_on_its_port_and_runs(small, tmp_path):
    body, ports, tg, arms, res = small
    p = plan_scene(res, arms, body, tmp_path / "scene.toml")
    scene = load_scene(p)
    plan = res.plan(0)
    for a in scene.arms:
        X = a.base @ a.robot.fk(a.q0)[a.robot.arm.rcm_frame]
        np.testing.assert_allclose(X[:3, 3], ports.points[plan[a.name]], atol=1e-9)
    out = simulate_scene(scene, max_time=0.2)
    assert len(out.t) > 1


def test_the_figure_and_the_viewer_drawing(small, tmp_path):
    body, ports, tg, arms, res = small
    f = plan_figure(res, tmp_path / "plan.png")
    assert f.stat().st_size > 1000

    class Recorder:  # the viser scene API, recorded
        def __init__(self):
            self.calls = []

        def __getattr__(self, name):
            def add(node, *a, **k):
                self.calls.append((name, node))
                return node
            return add

    from rcmarm.viz.plan3d import draw_plan

    rec = Recorder()
    h = draw_plan(rec, body.vertices, body.faces, ports.points, res.plan(0), tg, camera="ecm")
    assert {"body", "candidates", "targets", "view_cone", "port/psm1"} <= set(h)
    assert ("add_mesh_simple", "/plan/body") in rec.calls


def test_the_cli_writes_the_plan(tmp_path):
    from helpers import cli_run, one_error_line

    m = trimesh.creation.box(extents=[0.3, 0.3, 0.3])
    mesh = tmp_path / "box.stl"
    m.export(str(mesh))
    out = tmp_path / "plan"
    r = cli_run("plan", str(mesh), "--target", "0", "0", "0", "0", "--n-targets", "1",
                "--region", "-0.1", "-0.1", "0.149", "0.1", "0.1", "0.151", "--spacing", "0.045",
                "--samples", "512", "--out", str(out))
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["plans"] > 0 and (out / "scene.toml").is_file() and (out / "plan.png").is_file()
    bad = cli_run("plan", str(mesh), "--target", "0", "0", "0.3", "0", "--out",
                  str(tmp_path / "bad"))
    one_error_line(bad, "outside the body")
    assert not (tmp_path / "bad").exists()
