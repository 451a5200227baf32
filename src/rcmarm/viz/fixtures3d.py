"""The safety tasks drawn in a viser scene (docs/safety.md): one small function the browser
viewer (or a script holding a ``viser.ViserServer``) calls with a stack, and one that colours
the constraints active at a step. Nothing here edits ``viewer.py``.

>>> handles = draw_fixtures(server.scene, ctrl.tasks, base=world_T_base)   # doctest: +SKIP
>>> show_active(handles, {"forbidden_sphere": True})                       # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

__all__ = ["draw_fixtures", "show_active", "fixture_anchor", "translate_fixture", "FIXTURE_COLOR",
           "ACTIVE_COLOR"]

FIXTURE_COLOR = (230, 120, 60)
ACTIVE_COLOR = (220, 30, 30)
GUIDE_COLOR = (60, 160, 230)
_SIZE = 0.08  # [m] the drawn extent of unbounded sets (planes, lines, cones)

F = NDArray[np.float64]


def _wxyz(R: F) -> tuple[float, float, float, float]:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return float(w), float(x), float(y), float(z)


def _frame_along(n: F) -> F:
    """A rotation whose z axis is the unit ``n``."""
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    x = np.cross(n, a)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(n, x), n])


def _capsule_mesh(a: F, b: F, r: float, k: int = 16) -> tuple[F, NDArray[np.int32]]:
    """A closed mesh of the convex hull of two spheres (a capsule), (V, F)."""
    u, v = np.mgrid[0:2 * np.pi:k * 1j, 0:np.pi:(k // 2) * 1j]
    s = np.c_[(np.cos(u) * np.sin(v)).ravel(), (np.sin(u) * np.sin(v)).ravel(), np.cos(v).ravel()]
    pts = np.vstack([a + r * s, b + r * s]) if r > 0 else np.vstack([a, b])
    hull = ConvexHull(pts)
    return hull.points.astype(np.float32), hull.simplices.astype(np.int32)


def draw_fixtures(scene: Any, tasks: Iterable[Any], base: ArrayLike | None = None,
                  prefix: str = "/fixtures") -> dict[str, list[Any]]:
    """Draw every safety task of ``tasks`` (others are skipped) in the viser ``scene``
    (``server.scene``), in the world frame given the arm's ``base`` = world_T_base (4, 4;
    default identity): forbidden regions in orange (half-transparent), guidance sets and
    workspaces in blue wireframe. Returns the handles by task name (:func:`show_active`)."""
    T = np.eye(4) if base is None else np.asarray(base, dtype=float)
    R0, p0 = T[:3, :3], T[:3, 3]

    def P(x: ArrayLike) -> F:  # a point of the base frame, in the world
        return R0 @ np.asarray(x, dtype=float) + p0

    def D(x: ArrayLike) -> F:  # a direction
        return R0 @ np.asarray(x, dtype=float)

    out: dict[str, list[Any]] = {}
    for t in tasks:
        kind, node = t.type_name, f"{prefix}/{t.name}"
        h: list[Any] = []
        if kind == "forbidden_sphere":
            h.append(scene.add_icosphere(node, radius=float(t.radius), color=FIXTURE_COLOR,
                                         opacity=0.5, position=P(t.center)))
        elif kind == "forbidden_capsule":
            V, Fc = _capsule_mesh(P(t.a), P(t.b), float(t.radius))
            h.append(scene.add_mesh_simple(node, V, Fc, color=FIXTURE_COLOR, opacity=0.5))
        elif kind == "forbidden_convex":
            V = t.vertices @ R0.T + p0
            hull = ConvexHull(V)
            h.append(scene.add_mesh_simple(node, hull.points.astype(np.float32),
                                           hull.simplices.astype(np.int32), color=FIXTURE_COLOR,
                                           opacity=0.5, flat_shading=True))
        elif kind in ("forbidden_mesh", "guidance_mesh"):  # the triangles as given
            V = (t.vertices @ R0.T + p0).astype(np.float32)
            forbidden = kind == "forbidden_mesh"
            h.append(scene.add_mesh_simple(node, V, t.triangles.astype(np.int32),
                                           color=FIXTURE_COLOR if forbidden else GUIDE_COLOR,
                                           opacity=0.5 if forbidden else 0.35,
                                           flat_shading=True, side="double"))
        elif kind in ("forbidden_halfspace", "guidance_plane"):
            n = D(t.normal)
            c = P(t.point if kind == "forbidden_halfspace" else t.origin)
            thick = 0.002 if kind == "forbidden_halfspace" else max(2 * t.tolerance, 0.0005)
            color = FIXTURE_COLOR if kind == "forbidden_halfspace" else GUIDE_COLOR
            # the forbidden side: a slab just below the plane
            off = -0.5 * thick * n if kind == "forbidden_halfspace" else 0.0 * n
            h.append(scene.add_box(node, color=color, dimensions=(2 * _SIZE, 2 * _SIZE, thick),
                                   opacity=0.4, wxyz=_wxyz(_frame_along(n)), position=c + off))
        elif kind == "guidance_line":
            o, u = P(t.origin), D(t.direction)
            seg = np.array([[o - _SIZE * u, o + _SIZE * u]])
            h.append(scene.add_line_segments(node, seg, GUIDE_COLOR,
                                             thickness=max(2 * t.tolerance, 0.001)))
        elif kind == "guidance_cone":
            apex, a = P(t.apex), D(t.axis)
            R = _frame_along(a)
            ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
            rim = apex + _SIZE * a + _SIZE * np.tan(t.half_angle) * (
                np.outer(np.cos(ang), R[:, 0]) + np.outer(np.sin(ang), R[:, 1]))
            seg = np.array([[apex, r] for r in rim] + [[rim[i], rim[(i + 1) % len(rim)]]
                                                       for i in range(len(rim))])
            h.append(scene.add_line_segments(node, seg, GUIDE_COLOR, thickness=0.0008))
        elif kind in ("workspace_box", "workspace_ellipsoid"):
            X = T @ t.center
            if kind == "workspace_box":
                h.append(scene.add_box(node, color=GUIDE_COLOR,
                                       dimensions=tuple(2 * t.half_extents), wireframe=True,
                                       wxyz=_wxyz(X[:3, :3]), position=X[:3, 3]))
            else:
                h.append(scene.add_icosphere(node, radius=1.0, color=GUIDE_COLOR, wireframe=True,
                                             scale=tuple(float(s) for s in t.semi_axes),
                                             wxyz=_wxyz(X[:3, :3]), position=X[:3, 3]))
        else:
            continue
        out[t.name] = h
    return out


def show_active(handles: Mapping[str, list[Any]], active: Mapping[str, bool]) -> None:
    """Colour the constraints active at this step red, the others back to their colour (a
    task's activity: ``TaskReport.rank > 0`` of its report, or ``SceneResult.active``)."""
    for name, hs in handles.items():
        on = bool(active.get(name, False))
        for h in hs:
            base = getattr(h, "_rcmarm_color", None)
            if base is None:
                base = tuple(np.asarray(h.color).tolist()) if hasattr(h, "color") else None
                try:
                    h._rcmarm_color = base
                except AttributeError:  # a handle without attributes of its own
                    pass
            if hasattr(h, "color") and base is not None:
                h.color = ACTIVE_COLOR if on else base


# The constructor parameters that place each safety task (points of the base frame [m]; a 4x4
# pose's translation for the workspaces; every vertex of a convex region).
_PLACE = {"forbidden_sphere": ("center",), "forbidden_halfspace": ("point",),
          "forbidden_capsule": ("a", "b"), "forbidden_convex": ("vertices",),
          "forbidden_mesh": ("vertices",), "guidance_mesh": ("vertices",),
          "guidance_line": ("origin",), "guidance_plane": ("origin",), "guidance_cone": ("apex",),
          "workspace_box": ("center",), "workspace_ellipsoid": ("center",)}


def _points(task: Any, attr: str) -> F:
    v = np.asarray(getattr(task, attr), dtype=float)
    return v[:3, 3] if v.shape == (4, 4) else v


def fixture_anchor(task: Any) -> F | None:
    """The point (3,) [m, base frame] a safety task is moved by (its centre, point, origin,
    apex; the mean of a capsule's ends or of a convex region's vertices); None for a task that
    is not placed in space (arm avoidance, the other tasks)."""
    attrs = _PLACE.get(getattr(task, "type_name", ""))
    if attrs is None:
        return None
    pts = np.vstack([_points(task, a).reshape(-1, 3) for a in attrs])
    return pts.mean(axis=0)


def translate_fixture(task: Any, delta: ArrayLike) -> Any:
    """A copy of the safety task moved by ``delta`` (3,) [m, base frame] (``task.replace``:
    the same checks as a new task)."""
    d = np.asarray(delta, dtype=float)
    changes = {}
    for a in _PLACE[task.type_name]:
        v = np.asarray(getattr(task, a), dtype=float)
        if v.shape == (4, 4):
            v = v.copy()
            v[:3, 3] += d
        else:
            v = v + d
        changes[a] = v
    if getattr(task, "source", None) is not None:  # a mesh read from a file: now its vertices
        changes.update(mesh=None, triangles=task.triangles)
    return task.replace(**changes)
