"""Reaching ROS 1's Python packages (rospy, genpy, the std/sensor/geometry messages).

ROS 1 comes from Debian here (``apt-get install ros-core python3-rospy python3-genpy
python3-sensor-msgs python3-geometry-msgs python3-std-msgs``): its Python packages live in the
system Python's ``/usr/lib/python3/dist-packages``, which a virtual environment does not see.
:func:`import_rospy` imports rospy as it is installed, else adds that folder at the *end* of
``sys.path`` (the environment's own packages keep precedence) and imports it from there; the
packages are pure Python, so any Python 3 of the same minor version runs them.
``RCMARM_ROS_PYTHONPATH`` names other folders to try (a ROS installed elsewhere).

The crtk_msgs types are not packaged by Debian: :func:`crtk_classes` generates them at run
time with genpy from the definitions rcmarm ships (:data:`rcmarm.ros.topics.CRTK_MSGS`); their
MD5 sums are those of crtk_msgs 1.x, so they talk to a dVRK's nodes and clients.
"""

from __future__ import annotations

import importlib
import os
import sys
from types import ModuleType
from typing import Any

from ..exceptions import MissingDependencyError
from .topics import CRTK_MSGS

__all__ = ["import_rospy", "crtk_classes", "ros_available", "write_crtk_msgs", "check_master",
           "INSTALL_HINT", "DEBIAN_PATH"]

DEBIAN_PATH = "/usr/lib/python3/dist-packages"
#: What to install where ROS 1 is missing (one line).
INSTALL_HINT = ("ROS 1 is not installed: apt-get install ros-core python3-rospy python3-genpy "
                "python3-sensor-msgs python3-geometry-msgs python3-std-msgs (Debian) "
                "and start roscore")

_MODULES = ("rospy", "genpy", "std_msgs.msg", "sensor_msgs.msg", "geometry_msgs.msg")


def _try_import() -> bool:
    try:
        for m in _MODULES:
            importlib.import_module(m)
    except ImportError:
        return False
    return True


def import_rospy() -> ModuleType:
    """rospy (with genpy and the message packages importable). Raises
    MissingDependencyError with :data:`INSTALL_HINT` where ROS 1 is not installed."""
    if not _try_import():
        extra = [p for p in os.environ.get("RCMARM_ROS_PYTHONPATH", "").split(os.pathsep) if p]
        for p in [*extra, DEBIAN_PATH]:
            if os.path.isdir(p) and p not in sys.path:
                sys.path.append(p)
        # a failed import leaves partial entries behind: forget them before trying again
        for m in list(sys.modules):
            if m.partition(".")[0] in ("rospy", "genpy", "std_msgs", "sensor_msgs",
                                       "geometry_msgs", "rosgraph", "roslib"):
                sys.modules.pop(m, None)
        if not _try_import():
            raise MissingDependencyError(INSTALL_HINT)
    import rospy

    return rospy


def ros_available() -> bool:
    """Whether :func:`import_rospy` succeeds."""
    try:
        import_rospy()
    except MissingDependencyError:
        return False
    return True


_CRTK: dict[str, Any] = {}


def crtk_classes() -> dict[str, Any]:
    """``{"OperatingState": class, "StringStamped": class}``: genpy message classes of
    crtk_msgs 1.x, generated at run time."""
    if not _CRTK:
        import_rospy()
        import genpy.dynamic
        import std_msgs.msg

        for name, text in CRTK_MSGS.items():
            cat = (text + "\n" + "=" * 80 + "\nMSG: std_msgs/Header\n"
                   + std_msgs.msg.Header._full_text)
            _CRTK[name.split("/")[1]] = genpy.dynamic.generate_dynamic(name, cat)[name]
    return _CRTK


_PKG_MSG = '''"""crtk_msgs 1.x message classes, generated at import with genpy (written by
rcmarm ros --write-msgs; no build step, no rcmarm import). For an unchanged dVRK / crtk script on a
machine without a catkin workspace: PYTHONPATH=THIS_FOLDER'S_PARENT."""

import genpy.dynamic
import std_msgs.msg

_DEFS = {defs!r}
_HDR = "\\n" + "=" * 80 + "\\nMSG: std_msgs/Header\\n" + std_msgs.msg.Header._full_text
for _name, _text in _DEFS.items():
    globals()[_name.split("/")[1]] = genpy.dynamic.generate_dynamic(_name, _text + _HDR)[_name]
'''


def write_crtk_msgs(folder: str | os.PathLike) -> str:
    """Write a Python package ``crtk_msgs`` (``crtk_msgs.msg.OperatingState``,
    ``StringStamped``) into ``folder``: with ``folder`` on PYTHONPATH, a script that does
    ``import crtk_msgs.msg`` runs with Debian's rospy alone. Returns the package's path."""
    from pathlib import Path

    pkg = Path(folder) / "crtk_msgs"
    (pkg / "msg").mkdir(parents=True, exist_ok=True)
    (pkg / "__init__.py").write_text('"""crtk_msgs (messages only), written by rcmarm."""\n')
    (pkg / "msg" / "__init__.py").write_text(_PKG_MSG.format(defs=dict(CRTK_MSGS)))
    return str(pkg)


def check_master(timeout: float = 3.0) -> str:
    """The ROS master's URI (``ROS_MASTER_URI``, default ``http://localhost:11311``) if it
    answers within ``timeout`` [s]; else DriveError saying so (rospy would wait for it
    forever)."""
    import socket
    import xmlrpc.client

    from ..exceptions import DriveError

    uri = os.environ.get("ROS_MASTER_URI") or "http://localhost:11311"
    old = socket.getdefaulttimeout()
    socket.setdefaulttimeout(timeout)
    try:
        reply: Any = xmlrpc.client.ServerProxy(uri).getPid("/rcmarm")
        if reply[0] == 1:
            return uri
    except (OSError, xmlrpc.client.Error, ValueError, TypeError, IndexError):
        pass
    finally:
        socket.setdefaulttimeout(old)
    raise DriveError(f"no ROS master answers at {uri}: start roscore, or set ROS_MASTER_URI")
