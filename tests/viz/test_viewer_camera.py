"""The viewer's default camera (issue 25.7): it frames the instrument and the incision, not the
whole 1.3 m arm (where a 6 mm fixture and the RCM were a few pixels); the target gizmo and the
RCM marker are sized to that view; "Focus on instrument" and "Whole arm" move the camera."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import rcmarm

pytest.importorskip("viser", reason="the viewer needs viser (pip install viser)")

from helpers import free_port  # noqa: E402
from rcmarm.viz.viewer import Viewer  # noqa: E402


def _segment_distance(p, a, b) -> float:
    d = b - a
    t = float(np.clip((p - a) @ d / (d @ d), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * d)))


@pytest.fixture(scope="module", params=["arm_v1", "dvrk_psm_classic"])
def viewer(request):
    robot = rcmarm.load_robot(None if request.param == "arm_v1" else request.param)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the PSM's missing meshes: not this test's point
        v = Viewer(robot, port=free_port())
    yield v
    v.close()


def _instrument(v):
    X = v.robot.fk(v.q)
    arm = v.robot.arm
    return X[arm.rcm_frame, :3, 3], X[arm.eef_frame, :3, 3]


def test_the_default_camera_frames_the_instrument(viewer):
    cam = viewer.server.initial_camera
    look, pos = np.asarray(cam.look_at), np.asarray(cam.position)
    p_rcm, p_eef = _instrument(viewer)
    shaft = float(np.linalg.norm(p_eef - p_rcm))
    # looking at the instrument between the RCM and the end effector, from close by: the
    # instrument fills a good part of the view (the whole arm's framing stood ~1.4 m off)
    assert _segment_distance(look, p_rcm, p_eef) < 0.5 * shaft + 0.02
    assert np.linalg.norm(pos - look) < 3.0 * max(shaft, 0.08)
    ext_lo, ext_hi = viewer._extent
    assert np.linalg.norm(pos - look) < 0.5 * float(np.max(ext_hi - ext_lo))


def test_gizmo_and_rcm_marker_are_sized_to_the_view(viewer):
    p_rcm, p_eef = _instrument(viewer)
    shaft = float(np.linalg.norm(p_eef - p_rcm))
    assert 0.02 <= viewer.target_controls.scale <= max(0.6 * shaft, 0.03) < 0.15
    assert viewer.rcm_sphere.radius <= 0.006


def test_focus_controls_move_the_camera(viewer):
    assert viewer.focus_button.label == "Focus on instrument"
    assert viewer.whole_arm_button.label == "Whole arm"
    look_a, pos_a = viewer.focus("arm")
    ext_lo, ext_hi = viewer._extent
    size = float(np.max(ext_hi - ext_lo))
    assert np.linalg.norm(np.subtract(pos_a, look_a)) > 0.9 * size
    assert tuple(viewer.server.initial_camera.position) == pytest.approx(pos_a)
    look_i, pos_i = viewer.focus("instrument")
    assert np.linalg.norm(np.subtract(pos_i, look_i)) < 0.5 * size
    assert tuple(viewer.server.initial_camera.look_at) == pytest.approx(look_i)
    with pytest.raises(rcmarm.RcmarmError, match="unknown focus 'tip'; valid: instrument, arm"):
        viewer.focus("tip")
