"""The collision geometry of an arm: one capsule (a segment and a radius) per link.

A :class:`Capsule` is fixed to a frame of the robot: its segment ``[a, b]`` is given in that
frame's coordinates [m]. :func:`arm_capsules` gives an arm's capsules: those of the arm
TOML's ``[collision]`` table (``Link9 = { a = [...], b = [...], radius = ... }``) and, by
default, two for the instrument:

- ``shaft``: on the instrument-roll frame, along the instrument line, from the wrist (the
  first wrist joint's origin, or the end effector's) back ``length`` (default 0.3 m) toward
  and past the RCM point; radius 4 mm (an 8 mm instrument);
- ``tip``: on the end-effector frame, from its origin to the tip frame's origin (a sphere at
  the end effector when the arm names no rigid tip frame); radius 4 mm.

``shaft = { radius = ..., length = ... }`` / ``tip = { radius = ... }`` in ``[collision]``
change them and ``shaft = false`` leaves one out.

Capsules fitted to the links' geometry (:func:`rcmarm.geometry.link_capsules`): ``Link7 =
"mesh"`` fits that link, ``auto = true`` every link with geometry that has no entry of its own
(``Link8 = false``: no capsule) except the RCM frame (a point in space, not a body); ``margin =
0.002`` [m] inflates the fitted radii.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ArmDescriptionError
from ..model.arm import COLLISION_OPTIONS
from .links import link_capsules
from .primitives import Capsule as Capsule
from .primitives import _tuple3

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["Capsule", "arm_capsules", "capsule_segments", "DEFAULT_SHAFT_RADIUS",
           "DEFAULT_SHAFT_LENGTH", "DEFAULT_TIP_RADIUS"]

DEFAULT_SHAFT_RADIUS = 0.004
DEFAULT_SHAFT_LENGTH = 0.3
DEFAULT_TIP_RADIUS = 0.004


def _point(X: NDArray[np.float64], frame: int, p: ArrayLike) -> NDArray[np.float64]:
    """Base-frame point ``p`` (3,) expressed in ``frame``'s coordinates."""
    T = X[frame]
    return T[:3, :3].T @ (np.asarray(p, dtype=float) - T[:3, 3])


def arm_capsules(robot: Robot) -> tuple[Capsule, ...]:
    """The arm's capsules: the instrument's ``shaft`` and ``tip`` (unless left out), those
    given in the arm TOML's ``[collision]`` table, those it asks fitted (``Link7 = "mesh"``,
    in its order), then with ``auto = true`` those fitted to every other link with geometry
    (the URDF's order; :func:`rcmarm.geometry.link_capsules`, cached per robot).
    ArmDescriptionError names a frame that the robot does not have, or a ``"mesh"`` link
    without geometry (or whose mesh file is missing); with ``auto`` the links whose mesh is
    missing are skipped with a warning."""
    arm = robot.arm
    if arm is None:
        raise ArmDescriptionError("capsules need an arm description (load the arm from its TOML)")
    table = arm.description.collision
    X = robot.fk(robot.home)
    out: list[Capsule] = []
    shaft = table.get("shaft", {})
    if shaft is not False:
        assert isinstance(shaft, dict)
        f = arm.instrument_frame
        wrist = X[arm.depth_frame, :3, 3]
        u = X[f, :3, :3] @ arm.instrument_axis
        toward = 1.0 if float(u @ (X[arm.rcm_frame, :3, 3] - wrist)) >= 0 else -1.0
        length = float(shaft.get("length", DEFAULT_SHAFT_LENGTH))  # type: ignore[arg-type]
        a = _point(X, f, wrist)
        b = a + toward * length * np.asarray(arm.instrument_axis, dtype=float)
        out.append(Capsule("shaft", f, _tuple3(a), _tuple3(b),
                           float(shaft.get("radius", DEFAULT_SHAFT_RADIUS))))  # type: ignore[arg-type]
    tip = table.get("tip", {})
    if tip is not False:
        assert isinstance(tip, dict)
        e = arm.eef_frame
        b = np.zeros(3)
        if arm.tip_frame is not None and _rigid(robot, e, arm.tip_frame):
            b = _point(X, e, X[arm.tip_frame, :3, 3])
        out.append(Capsule("tip", e, (0.0, 0.0, 0.0), _tuple3(b),
                           float(tip.get("radius", DEFAULT_TIP_RADIUS))))  # type: ignore[arg-type]
    margin = float(table.get("margin", 0.0))  # type: ignore[arg-type]
    fitted: list[str] = []
    for name, spec in table.items():
        if name in ("shaft", "tip", *COLLISION_OPTIONS) or spec is False:
            continue
        if spec == "mesh":
            fitted.append(name)
            continue
        assert isinstance(spec, dict)
        try:
            f = robot.frame_id(name)
        except KeyError:
            raise ArmDescriptionError(f"[collision] {name}: the robot has no frame {name!r} "
                                      f"(frames: {', '.join(robot.frame_names)})") from None
        out.append(Capsule(name, f, spec["a"], spec["b"], float(spec["radius"])))  # type: ignore[arg-type]
    out.extend(link_capsules(robot, fitted, margin, context='[collision] {link} = "mesh": '))
    if table.get("auto") is True:
        named = set(table) | {robot.frame_names[arm.rcm_frame]}
        out.extend(c for c in link_capsules(robot, None, margin)
                   if c.name not in named)
    return tuple(out)


def _rigid(robot: Robot, frame: int, child: int) -> bool:
    """Is ``child`` rigidly attached to ``frame`` (no moving joint between them)?"""
    chain = [int(i) for i in robot.frame_chain(child)]
    if frame not in chain:
        return False
    moving = set(int(i) for i in robot.moving_frames)
    return not any(i in moving for i in chain[chain.index(frame) + 1:])


def capsule_segments(capsules: tuple[Capsule, ...], X: NDArray[np.float64]
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """All capsules' segments at the poses ``X``: ``(A (k, 3), B (k, 3), radii (k,))`` in the
    base frame."""
    if not capsules:
        z = np.zeros((0, 3))
        return z, z.copy(), np.zeros(0)
    A = np.array([c.segment(X)[0] for c in capsules])
    B = np.array([c.segment(X)[1] for c in capsules])
    return A, B, np.array([c.radius for c in capsules])
