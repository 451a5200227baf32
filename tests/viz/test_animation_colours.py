"""The animation keeps its colours (issue #15.6): a GIF frame holds the figures' named colours
exactly (the x axis's red was moved by ~38 levels toward crimson by a median-cut palette), and
the rest of the frame within a fraction of a level on average."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")
from PIL import Image  # noqa: E402

import rcmarm  # noqa: E402
from rcmarm.sim import simulate  # noqa: E402
from rcmarm.viz.animation import (  # noqa: E402
    _render_frames,
    animate_run,
    frame_indices,
    key_colors,
    palette_frame,
)


@pytest.fixture(scope="module")
def run_and_frames():
    robot = rcmarm.load_robot()
    X = robot.pose(robot.home, robot.arm.eef_frame).copy()
    X[:3, 3] += [0.01, 0.0, -0.01]
    res = simulate(robot, None, X)
    idx = frame_indices(len(res.t), 3)
    frames = list(_render_frames(res, robot, idx, (640, 320), 64, True))
    return robot, res, frames


def test_key_colours_are_the_figures():
    keys = key_colors()
    assert keys[:3] == [(214, 39, 40), (44, 160, 44), (31, 119, 180)]  # x red, y green, z blue
    assert len(set(keys)) == len(keys)


def test_a_gif_keeps_the_named_colours_exactly(run_and_frames, tmp_path):
    robot, res, frames = run_and_frames
    p = animate_run(res, robot, tmp_path / "a.gif", max_frames=3, size_px=(640, 320), dpi=64)
    with Image.open(p) as im:
        assert im.n_frames == len(frames)
        for k, f in enumerate(frames):
            im.seek(k)
            g = np.asarray(im.convert("RGB")).astype(int)
            fi = f.astype(int)
            seen = 0
            for c in key_colors():
                m = np.all(fi == c, axis=-1)
                seen += int(m.sum())
                if m.any():
                    assert np.abs(g[m] - fi[m]).max() == 0, c
            assert seen > 100  # the axes, the path, the RCM ring are in the frame
            assert np.abs(g - fi).mean() < 0.5


def test_palette_frame_on_a_synthetic_image():
    rgb = np.zeros((40, 300, 3), dtype=np.uint8)
    rgb[:, :] = np.linspace(0, 255, 300).astype(np.uint8)[None, :, None]  # a grey ramp
    rgb[10:20, 10:50] = (214, 39, 40)
    q = np.asarray(palette_frame(rgb).convert("RGB")).astype(int)
    assert np.all(q[10:20, 10:50] == (214, 39, 40))
    assert np.abs(q - rgb.astype(int)).max() <= 2
