"""Animation of a run (GIF; MP4 through ffmpeg)."""

from __future__ import annotations

import os
import stat
import sys

import numpy as np
import pytest
from PIL import Image

import rcmarm
from rcmarm.sim import simulate
from rcmarm.viz import animate_run
from rcmarm.viz.animation import frame_indices

SMALL = dict(size_px=(320, 200), dpi=50)  # small frames keep the test fast


@pytest.fixture(scope="module")
def robot() -> rcmarm.Robot:
    return rcmarm.load_robot()


@pytest.fixture(scope="module")
def run(robot):
    q = robot.home.copy()
    q[robot.arm.roll] += 0.1
    q[robot.arm.pitch] += 0.05
    X = robot.pose(q, robot.arm.eef_frame)
    return simulate(robot, None, X, mode="spherical", max_time=0.05)  # 51 samples


@pytest.mark.parametrize("n, m", [(51, 4), (51, 51), (5, 100), (1, 3), (1000, 100)])
def test_frame_indices(n, m):
    idx = frame_indices(n, m)
    assert len(idx) == min(n, m)
    assert idx[0] == 0 and idx[-1] == n - 1
    assert np.all(np.diff(idx) > 0)


def test_gif_has_the_expected_frames(tmp_path, run, robot):
    p = animate_run(run, robot, tmp_path / "run.gif", fps=10, max_frames=4, **SMALL)
    assert p == tmp_path / "run.gif"
    with Image.open(p) as im:
        assert im.format == "GIF"
        assert im.n_frames == 4
        assert im.size == (320, 200)
        assert im.info["duration"] == 100  # [ms] at 10 fps
        im.seek(3)
        last = np.asarray(im.convert("RGB"), dtype=float)
    assert last.std() > 10  # not blank
    assert sorted(os.listdir(tmp_path)) == ["run.gif"]  # no temporary file left


def test_gif_frames_capped_by_samples(tmp_path, robot):
    # A run that starts on its target has one sample: one frame.
    X = robot.pose(robot.home, robot.arm.eef_frame)
    res = simulate(robot, None, X, mode="spherical", max_time=0.01)
    p = animate_run(res, robot, tmp_path / "one.gif", max_frames=10, closeup=False, **SMALL)
    with Image.open(p) as im:
        assert getattr(im, "n_frames", 1) == len(res.t) == 1


def test_unknown_format_and_bad_arguments(tmp_path, run, robot):
    with pytest.raises(rcmarm.RcmarmError, match=r"\.gif or \.mp4"):
        animate_run(run, robot, tmp_path / "run.avi")
    with pytest.raises(rcmarm.RcmarmError, match="fps"):
        animate_run(run, robot, tmp_path / "run.gif", fps=0)
    with pytest.raises(rcmarm.RcmarmError, match="max_frames"):
        animate_run(run, robot, tmp_path / "run.gif", max_frames=0)
    assert os.listdir(tmp_path) == []


def test_mp4_without_ffmpeg_is_a_clear_error(tmp_path, run, robot, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    with pytest.raises(rcmarm.RcmarmError, match="ffmpeg"):
        animate_run(run, robot, tmp_path / "run.mp4", max_frames=2, **SMALL)
    assert not (tmp_path / "run.mp4").exists()


def _fake_ffmpeg(bin_dir, exit_code: int = 0):
    """An 'ffmpeg' that stores its stdin and arguments in the output file (the last arg)."""
    bin_dir.mkdir()
    exe = bin_dir / "ffmpeg"
    exe.write_text(f"#!{sys.executable}\n"
                   "import sys\n"
                   "data = sys.stdin.buffer.read()\n"
                   f"if {exit_code}:\n"
                   "    sys.stderr.write('encoder exploded'); sys.exit(3)\n"
                   "open(sys.argv[-1], 'wb').write(' '.join(sys.argv[1:]).encode() + b'\\n' + "
                   "str(len(data)).encode())\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)


def test_mp4_through_ffmpeg(tmp_path, run, robot, monkeypatch):
    _fake_ffmpeg(tmp_path / "bin")
    monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    out = tmp_path / "out"
    p = animate_run(run, robot, out / "run.mp4", fps=25, max_frames=3, **SMALL)
    args, n_bytes = p.read_bytes().decode().split("\n")
    assert "-s 320x200" in args and "-r 25" in args and "-pix_fmt rgb24" in args
    assert int(n_bytes) == 3 * 320 * 200 * 3  # three RGB frames piped
    assert os.listdir(out) == ["run.mp4"]  # written to a temporary file, then renamed


def test_mp4_ffmpeg_failure_leaves_nothing(tmp_path, run, robot, monkeypatch):
    _fake_ffmpeg(tmp_path / "bin", exit_code=3)
    monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(rcmarm.RcmarmError, match="encoder exploded"):
        animate_run(run, robot, out / "run.mp4", max_frames=2, **SMALL)
    assert os.listdir(out) == []
