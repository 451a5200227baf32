"""A real ROS 1 master for the ROS tests: the one at ROS_MASTER_URI when it answers (CI starts
one), else a ``roscore`` on a free loopback port, started here and stopped at the end.

Without ROS 1 the tests that need it skip with one line saying what to install; in CI
(``CI=true``) they fail instead, so that CI always runs them.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
from ros_helpers import online

from helpers import free_port

SYSTEM_PY = "/usr/bin/python3"
INSTALL = ("ROS 1 is not installed: apt-get install ros-core python3-rospy python3-genpy "
           "python3-sensor-msgs python3-geometry-msgs python3-std-msgs")


def _ros_installed() -> bool:
    if not (shutil.which("roscore") and os.path.exists(SYSTEM_PY)):
        return False
    return subprocess.run([SYSTEM_PY, "-c", "import rospy, genpy, sensor_msgs.msg, "
                           "geometry_msgs.msg"], capture_output=True).returncode == 0


def need_ros() -> None:
    if not _ros_installed():
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the ROS tests: {INSTALL}")
        pytest.skip(INSTALL)


@pytest.fixture(scope="session")
def ros_env(tmp_path_factory):
    """The environment of a process on the test's ROS graph (ROS_MASTER_URI, ROS_IP)."""
    need_ros()
    env = dict(os.environ)
    env["ROS_IP"] = "127.0.0.1"
    env.pop("ROS_HOSTNAME", None)
    env.setdefault("ROS_LOG_DIR", str(tmp_path_factory.mktemp("roslog")))
    uri = env.get("ROS_MASTER_URI")
    proc = None
    if not (uri and online(uri)):
        port = free_port()
        uri = f"http://127.0.0.1:{port}"
        env["ROS_MASTER_URI"] = uri
        log = open(Path(env["ROS_LOG_DIR"]) / "roscore.out", "w")  # noqa: SIM115
        proc = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
        end = time.monotonic() + 30
        while not online(uri):
            if proc.poll() is not None or time.monotonic() > end:
                proc.kill()
                pytest.fail(f"roscore did not start at {uri} (see {log.name})")
            time.sleep(0.2)
    yield env
    if proc is not None:  # roscore and its children (rosmaster, rosout): their own group
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
