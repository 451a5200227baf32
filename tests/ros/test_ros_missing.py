"""Without ROS 1 or rosbags, the ROS commands fail in one line naming what to install (the
packages are made missing for real: a meta-path finder in front of every other raises
ModuleNotFoundError for them, also after Debian's dist-packages is added to sys.path)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import rcmarm

SITE = '''
import importlib.abc, os, sys
_B = frozenset(os.environ["RCMARM_TEST_BLOCK"].split(","))
class _Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in _B:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, _Blocker())
'''


def _run(tmp_path, block, args):
    (tmp_path / "sitecustomize.py").write_text(SITE)
    env = dict(os.environ, RCMARM_TEST_BLOCK=",".join(block),
               PYTHONPATH=os.pathsep.join([str(tmp_path), str(Path(rcmarm.__file__).parents[1])]))
    return subprocess.run([sys.executable, "-m", "rcmarm.cli", *args], env=env,
                          capture_output=True, text=True, timeout=120)


def test_ros_without_rospy_says_what_to_install(tmp_path):
    p = _run(tmp_path, ("rospy",), ["ros", "dvrk_psm_classic"])
    assert p.returncode == 2
    err = [ln for ln in p.stderr.splitlines() if ln.startswith("rcmarm: error:")]
    assert err == ["rcmarm: error: ROS 1 is not installed: apt-get install ros-core "
                   "python3-rospy python3-genpy python3-sensor-msgs python3-geometry-msgs "
                   "python3-std-msgs (Debian) and start roscore"]


def test_bags_without_rosbags_name_the_extra(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"")
    p = _run(tmp_path, ("rosbags",), ["simulate", "dvrk_psm_classic", "--offset", "0.01", "0",
                                      "0", "--no-plots", "--out", str(tmp_path / "r"),
                                      "--bag", str(tmp_path / "r.mcap")])
    assert p.returncode == 2
    assert "rcmarm: error: the ROS bag support needs rosbags: pip install 'rcmarm[ros]'" in p.stderr
    assert not (tmp_path / "r").exists()  # refused before the simulation


def test_ros_without_a_master_says_so(ros_env, tmp_path):
    """No roscore at ROS_MASTER_URI: one line, exit 2 (rospy alone would wait forever)."""
    from helpers import free_port

    uri = f"http://127.0.0.1:{free_port()}"
    env = dict(ros_env, ROS_MASTER_URI=uri,
               PYTHONPATH=str(Path(rcmarm.__file__).parents[1]))
    p = subprocess.run([sys.executable, "-m", "rcmarm.cli", "ros", "dvrk_psm_classic"],
                       env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    err = [ln for ln in p.stderr.splitlines() if ln.startswith("rcmarm: error:")]
    assert err == [f"rcmarm: error: no ROS master answers at {uri}: start roscore, or set "
                   "ROS_MASTER_URI"]
