"""An arm drawn in a viser scene: its link meshes (capsule sticks where meshes are missing),
the stage (camera, floor, lights), shared by the one-arm viewer (``viewer.py``) and the scene
viewer (``scene_viewer.py``).

Every link is one mesh node ``{prefix}/{link}`` whose pose is the link frame's, in the
coordinates of the node's parent (the base frame for ``/robot`` of the one-arm viewer, the
arm's own base node in a scene).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..geometry.meshes import MESH_SUFFIXES, link_geometry, stick_geometry
from ..robot import Robot

__all__ = ["ArmGeometry", "arm_geometry", "add_link_meshes", "set_link_poses", "add_stage",
           "instrument_box", "camera_pose", "gizmo_scale",
           "geometry_points", "node_name", "wxyz"]

F = NDArray[np.float64]

DEFAULT_COLOR = (200, 200, 210)
STICK_COLOR = (120, 130, 150)


def node_name(name: str) -> str:
    """A scene-node path component from a frame (or arm) name."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "_"


def wxyz(R: F) -> F:
    """Quaternions (w, x, y, z) of rotation matrices (..., 3, 3) → (..., 4)."""
    from scipy.spatial.transform import Rotation  # lazy: keeps `rcmarm` start-up quick
    xyzw = Rotation.from_matrix(R).as_quat()
    return np.roll(xyzw, 1, axis=-1)


def _rgb(rgba: tuple[float, float, float, float] | None) -> tuple[int, int, int]:
    if rgba is None:
        return DEFAULT_COLOR
    return tuple(int(round(255 * min(max(c, 0.0), 1.0))) for c in rgba[:3])  # type: ignore


@dataclass(frozen=True)
class ArmGeometry:
    """What is drawn of an arm.

    Attributes:
        tris: per frame index, its triangles (T, 3, 3) [m] in that frame's coordinates.
        stick_frames: the frames drawn as capsule sticks (their meshes are missing).
        missing: a one-line note on the missing meshes, or "" when none is missing.
    """

    tris: dict[int, F]
    stick_frames: tuple[int, ...]
    missing: str


def arm_geometry(robot: Robot) -> ArmGeometry:
    """The link meshes of ``robot``; links whose mesh file is not found (or a model without any
    geometry) get capsules along the links: a stick figure, not frames floating in space."""
    geom = dict(link_geometry(robot))
    missing = [v for link in robot.urdf.links for v in link.visuals
               if v.kind == "mesh" and (v.path is None
                                        or v.path.suffix.lower() not in MESH_SUFFIXES)]
    sticks: tuple[int, ...] = ()
    note = ""
    if missing or not geom:
        extra = stick_geometry(robot, skip=set(geom))
        geom.update(extra)
        sticks = tuple(sorted(extra))
        if missing:
            note = (f"{len(missing)} mesh file(s) of {robot.name!r} not found or unreadable "
                    f"(first: {missing[0].filename!r}): the links without a mesh are drawn as "
                    "capsules; point the arm description's package_dirs (or ROS_PACKAGE_PATH) "
                    "at the meshes' package")
    return ArmGeometry(geom, sticks, note)


def geometry_points(geometry: ArmGeometry, X: F, base: F | None = None) -> F:
    """Every frame origin and mesh vertex at the link poses ``X`` (F, 4, 4), in the world
    (``base`` = world_T_base, default identity): (P, 3) [m], for a bounding box."""
    pts = [X[:, :3, 3]]
    for f, tris in geometry.tris.items():
        pts.append(tris.reshape(-1, 3) @ X[f, :3, :3].T + X[f, :3, 3])
    p = np.concatenate(pts)
    if base is not None:
        p = p @ base[:3, :3].T + base[:3, 3]
    return p


def add_link_meshes(scene: Any, robot: Robot, geometry: ArmGeometry, prefix: str
                    ) -> dict[int, Any]:
    """One mesh node per drawn frame, ``{prefix}/{link}``, in the URDF's colours (sticks
    grey). Returns the handles by frame index (place them with :func:`set_link_poses`)."""
    colors = {}
    for link in robot.urdf.links:
        rgba = next((v.rgba for v in link.visuals if v.rgba is not None), None)
        colors[link.name] = _rgb(rgba)
    out: dict[int, Any] = {}
    for f, tris in geometry.tris.items():
        name = robot.frame_names[f]
        verts = np.ascontiguousarray(tris.reshape(-1, 3), dtype=np.float32)
        faces = np.arange(len(verts), dtype=np.uint32).reshape(-1, 3)
        color = STICK_COLOR if f in geometry.stick_frames else colors.get(name, DEFAULT_COLOR)
        out[f] = scene.add_mesh_simple(
            f"{prefix}/{node_name(name)}", verts, faces, color=color,
            flat_shading=True, side="double", cast_shadow=False, receive_shadow=False)
    return out


def set_link_poses(handles: dict[int, Any], X: F) -> None:
    """Place each frame's handle at its pose ``X[f]`` (X: (F, 4, 4) in the parent node's
    coordinates)."""
    Q = wxyz(X[:, :3, :3])
    for f, h in handles.items():
        h.wxyz, h.position = Q[f], X[f, :3, 3]


def instrument_box(robot: Robot, q: ArrayLike, base: ArrayLike | None = None
                   ) -> tuple[F, F] | None:
    """The box (lo (3,), hi (3,)) [m, world] around the instrument and the incision at ``q``:
    the RCM point, the end effector (and the tip), and 40 % of the shaft above the RCM, at
    least 8 cm wide; ``base`` (4, 4) places the robot in the world. None without an arm."""
    arm = robot.arm
    if arm is None:
        return None
    X = robot.fk(robot.check_q(q))
    if base is not None:
        X = np.asarray(base, dtype=float) @ X
    p_rcm, p_eef = X[arm.rcm_frame, :3, 3], X[arm.eef_frame, :3, 3]
    pts = [p_rcm, p_eef, p_rcm + 0.4 * (p_rcm - p_eef)]
    if arm.tip_frame is not None:
        pts.append(X[arm.tip_frame, :3, 3])
    P = np.array(pts)
    c = (P.min(axis=0) + P.max(axis=0)) / 2
    half = max(float(np.max(P.max(axis=0) - P.min(axis=0))) / 2 * 1.2, 0.04)
    return c - half, c + half


Point3 = tuple[float, float, float]


def camera_pose(lo: ArrayLike, hi: ArrayLike, min_size: float = 0.2) -> tuple[Point3, Point3]:
    """(look_at, position) [m, world] of a camera that frames the box ``lo``..``hi``: from the
    front-right, a little above, the look-at point right of the box's centre so that the GUI
    panel (on the right of the page) does not cover it. ``min_size`` [m]: the closest framing."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    center = (lo + hi) / 2
    size = float(max(np.max(hi - lo), min_size))
    look = center + size * np.array([0.12, 0.0, 0.0])
    pos = look + size * np.array([0.55, -0.95, 0.16])
    return ((float(look[0]), float(look[1]), float(look[2])),
            (float(pos[0]), float(pos[1]), float(pos[2])))


def gizmo_scale(lo: ArrayLike, hi: ArrayLike) -> float:
    """The size [m] of a target gizmo for a view of the box ``lo``..``hi``: a quarter of it,
    between 2 and 15 cm (a 15 cm gizmo hid a 6 mm fixture near the instrument)."""
    size = float(np.max(np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float)))
    return float(np.clip(0.25 * size, 0.02, 0.15))


def add_stage(server: Any, lo: ArrayLike, hi: ArrayLike,
              focus: tuple[ArrayLike, ArrayLike] | None = None) -> None:
    """Camera, floor and lights for a scene whose drawn points span the box ``lo``..``hi``
    (3,) [m, world]. The camera frames ``focus`` (a box, e.g. :func:`instrument_box`) when
    given, else the whole scene."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    s = server
    center = (lo + hi) / 2
    size = float(max(np.max(hi - lo), 0.2))
    cam = s.initial_camera
    if focus is None:
        cam.look_at, cam.position = camera_pose(lo, hi)
    else:
        cam.look_at, cam.position = camera_pose(*focus, min_size=0.08)
    cam.up = (0.0, 0.0, 1.0)
    s.scene.add_grid("/floor", width=2 * size, height=2 * size, cell_size=0.1,
                     section_size=0.5, position=(center[0], center[1], lo[2] - 0.02))
    # Plain lights instead of an HDRI environment map: a software-rendered browser (no GPU)
    # spends seconds pre-filtering the map before it draws the first frame.
    s.scene.configure_environment_map(None)
    s.scene.configure_default_lights(False)
    s.scene.add_light_ambient("/lights/ambient", intensity=0.5)
    s.scene.add_light_directional("/lights/key", intensity=2.5,
                                  position=tuple(center + size * np.array([1.0, -2.0, 1.5])))
    s.scene.add_light_directional("/lights/fill", intensity=0.8,
                                  position=tuple(center + size * np.array([-1.5, 1.0, 0.5])))
