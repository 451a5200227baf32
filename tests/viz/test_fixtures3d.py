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
from rcmarm.viz.fixtures3d import ACTIVE_COLOR, FIXTURE_COLOR, draw_fixtures, show_active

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
