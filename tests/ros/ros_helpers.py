"""Shared code of the ROS tests: start and stop ``rcmarm ros`` as a subprocess."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import pytest

import rcmarm

SRC = str(Path(rcmarm.__file__).parents[1])


def online(uri: str) -> bool:
    """Whether a ROS master answers at ``uri``."""
    try:
        code, _, _ = xmlrpc.client.ServerProxy(uri).getPid("/rcmarm_test")
        return code == 1
    except (OSError, xmlrpc.client.Error):
        return False


def serve(env, *args):
    env = dict(env, PYTHONPATH=os.pathsep.join(p for p in (SRC, env.get("PYTHONPATH")) if p))
    p = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", "ros", *args], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    end = time.monotonic() + 60
    while time.monotonic() < end:
        line = p.stdout.readline()
        if not line:
            break
        lines.append(line)
        if "Ctrl-C to stop" in line:
            return p, lines
    p.kill()
    pytest.fail("rcmarm ros did not start:\n" + "".join(lines))


def stop(p, lines):
    p.send_signal(signal.SIGINT)
    try:
        out, _ = p.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        p.kill()
        out, _ = p.communicate()
        pytest.fail("rcmarm ros did not stop on SIGINT:\n" + "".join(lines) + out)
    return p.returncode, "".join(lines) + out
