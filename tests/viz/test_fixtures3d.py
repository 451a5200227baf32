"""The safety tasks drawn in a real viser scene, and the active colour."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from rcmarm.control.tasks import (
    ForbiddenCapsule,
    ForbiddenConvex,
    ForbiddenHalfspace,
    ForbiddenSphere,
    GuidanceCone,
    GuidanceLine,
    GuidancePlane,
    Posture,
    WorkspaceBox,
    WorkspaceEllipsoid,
)
from rcmarm.viz.fixtures3d import (
    ACTIVE_COLOR,
    FIXTURE_COLOR,
    draw_fixtures,
    fixture_anchor,
    show_active,
    translate_fixture,
)

viser = pytest.importorskip("viser")


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_every_safety_task_is_drawn_in_the_world_and_colours_when_active():
    server = viser.ViserServer(host="127.0.0.1", port=_port(), verbose=False)
    try:
        tasks = [ForbiddenSphere([0.1, 0, 0], 0.01), ForbiddenCapsule([0, 0, 0], [0, 0, 0.1], 0.01),
                 ForbiddenConvex(np.random.default_rng(0).normal(size=(10, 3)) * 0.02),
                 ForbiddenHalfspace([0, 0, -0.1], [0, 0, 1]), GuidanceLine([0, 0, 0], [1, 0, 0]),
                 GuidancePlane([0, 0, 0], [0, 1, 0], tolerance=0.002),
                 GuidanceCone([0, 0, 0], [0, 0, -1], 0.3), WorkspaceBox([0, 0, 0], [0.1, 0.1, 0.1]),
                 WorkspaceEllipsoid([0, 0, 0], [0.1, 0.05, 0.02]), Posture()]
        base = np.eye(4)
        base[:3, 3] = [1.0, 2.0, 3.0]
        h = draw_fixtures(server.scene, tasks, base=base)
        assert set(h) == {t.name for t in tasks} - {"posture"}  # only the safety tasks
        sphere = h["forbidden_sphere"][0]
        np.testing.assert_allclose(sphere.position, [1.1, 2.0, 3.0])  # in the world frame
        show_active(h, {"forbidden_sphere": True})
        assert tuple(np.asarray(sphere.color).tolist()) == ACTIVE_COLOR
        show_active(h, {"forbidden_sphere": False})
        assert tuple(np.asarray(sphere.color).tolist()) == FIXTURE_COLOR
    finally:
        server.stop()


def test_the_viewer_draws_its_controllers_fixtures_and_colours_the_active_one():
    """A viewer whose controller holds a forbidden sphere in the tip's way draws it; while the
    arm drives past it (the gizmo's target beyond), the sphere turns red; a mode switch to a
    controller without fixtures removes it."""
    import time

    import rcmarm
    from rcmarm.control import TaskPriority
    from rcmarm.control.stack import below_rcm, build_stack
    from rcmarm.viz.viewer import Viewer

    robot = rcmarm.load_robot()
    tip = robot.pose(robot.home, "tip")[:3, 3]
    sphere = ForbiddenSphere(tip + [0.02, 0.004, -0.0025], radius=0.006)
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [sphere]))
    with Viewer(robot, port=_port(), controller=ctrl) as v:
        assert list(v.fixture_handles) == ["forbidden_sphere"]
        (h,) = v.fixture_handles["forbidden_sphere"]
        np.testing.assert_allclose(h.position, sphere.center)
        assert tuple(np.asarray(h.color).tolist()) == FIXTURE_COLOR
        X = robot.pose(robot.home, "Link13")
        X[:3, 3] += [0.04, 0.01, -0.005]
        v.set_target(X)
        seen = False
        end = time.monotonic() + 20.0
        while time.monotonic() < end and not seen:
            seen = tuple(np.asarray(h.color).tolist()) == ACTIVE_COLOR
            time.sleep(0.02)
        assert seen, "the sphere never showed as active"
        # its gizmo sits on it; moving it moves the drawing, the gizmo and the controller's task
        g = v.fixture_gizmos["forbidden_sphere"]
        np.testing.assert_allclose(g.position, sphere.center)
        new = sphere.center + [0.0, 0.0, 0.05]
        v.move_fixture("forbidden_sphere", new)
        (moved,) = [t for t in v._ctrl.tasks if t.name == "forbidden_sphere"]
        np.testing.assert_allclose(moved.center, new)
        assert moved.radius == sphere.radius
        np.testing.assert_allclose(v.fixture_handles["forbidden_sphere"][0].position, new)
        np.testing.assert_allclose(g.position, new)
        with pytest.raises(rcmarm.RcmarmError, match="3 finite numbers"):
            v.move_fixture("forbidden_sphere", [np.nan, 0.0, 0.0])
        with pytest.raises(rcmarm.RcmarmError, match="no fixture"):
            v.move_fixture("nothing", new)
        with pytest.raises(rcmarm.RcmarmError, match="not placed in space"):
            v.move_fixture("rcm", new)
        v.set_mode("spherical")  # resolved rates: no fixtures
        assert v.fixture_handles == {} and v.fixture_gizmos == {}


def test_a_translated_fixture_moves_every_placing_point_and_keeps_its_shape():
    rng = np.random.default_rng(4)
    verts = rng.normal(size=(10, 3)) * 0.02
    tasks = [ForbiddenSphere([0.1, 0, 0], 0.01), ForbiddenCapsule([0, 0, 0], [0, 0, 0.1], 0.01),
             ForbiddenConvex(verts), ForbiddenHalfspace([0, 0, -0.1], [0, 0, 1]),
             GuidanceLine([0, 0, 0], [1, 0, 0]), GuidancePlane([0, 0, 0], [0, 1, 0]),
             GuidanceCone([0, 0, 0], [0, 0, -1], 0.3), WorkspaceBox([0, 0, 0], [0.1, 0.1, 0.1]),
             WorkspaceEllipsoid([0, 0, 0], [0.1, 0.05, 0.02])]
    d = np.array([0.01, -0.02, 0.03])
    for t in tasks:
        m = translate_fixture(t, d)
        assert type(m) is type(t) and m.name == t.name
        np.testing.assert_allclose(fixture_anchor(m) - fixture_anchor(t), d, atol=1e-15)
        for attr in ("radius", "normal", "direction", "axis", "half_angle", "half_extents",
                     "semi_axes"):
            if hasattr(t, attr):
                np.testing.assert_array_equal(getattr(m, attr), getattr(t, attr))
    np.testing.assert_allclose(translate_fixture(tasks[2], d).vertices, verts + d)
    np.testing.assert_allclose(translate_fixture(tasks[7], d).center[:3, :3], np.eye(3))
    assert fixture_anchor(Posture()) is None


def test_mesh_regions_are_drawn_in_the_world_and_move():
    """forbidden_mesh and guidance_mesh: their triangles in the world frame; a moved mesh
    fixture keeps its triangles."""
    from tests.helpers import torus_mesh

    from rcmarm.control.tasks import ForbiddenMesh, GuidanceMesh

    V, T = torus_mesh(0.02, 0.005, 12, 6)
    sheet = GuidanceMesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0, 1, 2]])
    tasks = [ForbiddenMesh(V, T), sheet]
    server = viser.ViserServer(host="127.0.0.1", port=_port(), verbose=False)
    try:
        base = np.eye(4)
        base[:3, 3] = [1.0, 2.0, 3.0]
        h = draw_fixtures(server.scene, tasks, base=base)
        assert set(h) == {"forbidden_mesh", "guidance_mesh"}
        m = h["forbidden_mesh"][0]
        np.testing.assert_allclose(np.asarray(m.vertices), V + [1.0, 2.0, 3.0], atol=1e-6)
        assert len(np.asarray(m.faces)) == len(T)
    finally:
        server.stop()
    moved = translate_fixture(tasks[0], [0.0, 0.0, 0.01])
    np.testing.assert_allclose(moved.vertices, V + [0.0, 0.0, 0.01])
    np.testing.assert_array_equal(moved.triangles, tasks[0].triangles)
    np.testing.assert_allclose(fixture_anchor(moved), V.mean(axis=0) + [0, 0, 0.01])
