"""Notebook and terminal manners (issue #15.5): compact reprs, HTML tables, progress bars on a
terminal only."""

from __future__ import annotations

import os
import pty
import subprocess
import sys

import numpy as np
import pytest

import rcmarm
from rcmarm.control import ResolvedRates, TaskPriority
from rcmarm.progress import progress_bar
from rcmarm.sim import simulate


@pytest.fixture(scope="module")
def robot():
    return rcmarm.load_robot()


def _target(robot, dp):
    X = robot.pose(robot.home, robot.arm.eef_frame).copy()
    X[:3, 3] += dp
    return X


def test_reprs_are_one_short_line(robot):
    res = simulate(robot, None, _target(robot, [0.03, 0.0, -0.02]), max_time=3.0)
    assert len(res.t) > 500
    r = repr(res)
    assert len(r) < 300 and "\n" not in r and "status='converged'" in r
    assert print_len(res) < 300
    st = TaskPriority().step(robot, robot.home, _target(robot, [0.01, 0, 0]))
    r = repr(st)
    assert len(r) < 300 and "tasks=[rcm, pose, limit_avoidance, joint_limits]" in r
    assert "array(" not in repr(ResolvedRates().step(robot, robot.home, _target(robot, [0.01,
                                                                                       0, 0])))
    assert repr(robot) == "Robot(name='arm_v1', n=11, frames=16, arm=yes)"


def print_len(obj) -> int:
    import io

    buf = io.StringIO()
    print(obj, file=buf)
    return len(buf.getvalue())


def test_html_tables(robot):
    res = simulate(robot, None, _target(robot, [0.01, 0.0, 0.0]))
    h = res._repr_html_()
    assert h.startswith("<table>") and "converged" in h and "<caption>SimResult" in h
    h = robot._repr_html_()
    assert h.count("<tr>") == robot.n + 1
    assert all(name in h for name in robot.actuated_joint_names) and "cartesian" in h
    st = ResolvedRates().step(robot, robot.home, _target(robot, [0.01, 0, 0]))
    assert "<caption>StepResult" in st._repr_html_()


def test_progress_bar_draws_only_when_enabled(capsys):
    with progress_bar("working", enabled=True) as update:
        for k in range(11):
            update(k / 10)
    err = capsys.readouterr().err
    assert "working" in err and "100%" in err
    with progress_bar("working", enabled=False) as update:
        update(0.5)
    assert capsys.readouterr().err == ""
    with progress_bar("working") as update:  # stderr captured: not a terminal
        update(1.0)
    assert capsys.readouterr().err == ""


def _run_on_a_terminal(argv: list[str]) -> str:
    """Run the CLI with stderr on a pseudo-terminal; return what it drew there."""
    import fcntl
    import struct
    import termios

    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    p = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", *argv], stdout=subprocess.PIPE,
                         stderr=follower, stdin=subprocess.DEVNULL)
    os.close(follower)
    chunks = []
    while True:
        try:
            b = os.read(leader, 4096)
        except OSError:
            break
        if not b:
            break
        chunks.append(b)
    p.wait(timeout=120)
    os.close(leader)
    assert p.returncode == 0
    return b"".join(chunks).decode(errors="replace")


def test_cli_simulation_progress_on_a_terminal_only(tmp_path):
    argv = ["simulate", "--offset", "0.02", "0", "0", "--out", str(tmp_path / "r"),
            "--no-plots", "--max-time", "5"]
    drawn = _run_on_a_terminal(argv)
    assert "simulating" in drawn and "%" in drawn
    p = subprocess.run([sys.executable, "-m", "rcmarm.cli", *argv], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0 and p.stderr == ""


def test_animation_reports_its_frames(robot, tmp_path):
    pytest.importorskip("matplotlib")
    from rcmarm.viz import animate_run

    res = simulate(robot, None, _target(robot, [0.01, 0.0, 0.0]))
    seen: list[float] = []
    animate_run(res, robot, tmp_path / "a.gif", max_frames=3, size_px=(320, 160),
                progress=seen.append)
    np.testing.assert_allclose(seen, [1 / 3, 2 / 3, 1.0])
