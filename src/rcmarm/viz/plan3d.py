"""A procedure plan drawn in the viewer (:mod:`rcmarm.plan`, docs/planning.md): the body mesh
(half-transparent), the candidate ports (grey), the plan's ports (one colour per arm), the
RCMs' insertion axes to the target, the targets and the endoscope's view cone. Plain arrays
in (the viewer layer does not import the planner): every point in the patient frame [m],
placed in the world by ``frame`` (world_T_patient)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .fixtures3d import _frame_along

__all__ = ["draw_plan", "ARM_COLORS"]

F = NDArray[np.float64]

#: The plan's arms' colours, in order (the endoscope first).
ARM_COLORS = ((40, 120, 220), (220, 70, 50), (40, 170, 80), (200, 150, 30))


def draw_plan(scene: Any, vertices: ArrayLike, faces: ArrayLike, ports: ArrayLike,
              plan: Mapping[str, int], targets: ArrayLike, *, frame: ArrayLike | None = None,
              camera: str | None = None, half_angle: float = np.radians(30.0),
              prefix: str = "/plan") -> dict[str, Any]:
    """Draw one plan in the viser ``scene`` (``server.scene``): ``vertices`` (V, 3),
    ``faces`` (F, 3) the body; ``ports`` (K, 3) the candidates; ``plan`` arm name -> port
    index; ``targets`` (M, 3); ``camera`` the endoscope arm's name (its view cone of
    ``half_angle`` [rad], along port -> targets' centroid). Returns the handles by name."""
    T = np.eye(4) if frame is None else np.asarray(frame, dtype=float)

    def W(p: ArrayLike) -> F:
        return np.asarray(p, dtype=float) @ T[:3, :3].T + T[:3, 3]

    V, Fc = W(vertices), np.asarray(faces, dtype=np.int32)
    P, Tg = W(ports), W(targets)
    out: dict[str, Any] = {}
    out["body"] = scene.add_mesh_simple(f"{prefix}/body", V.astype(np.float32), Fc,
                                        color=(230, 190, 170), opacity=0.35)
    out["candidates"] = scene.add_point_cloud(f"{prefix}/candidates", P.astype(np.float32),
                                              colors=(150, 150, 150), point_size=0.003)
    out["targets"] = scene.add_point_cloud(f"{prefix}/targets", Tg.astype(np.float32),
                                           colors=(200, 0, 200), point_size=0.006)
    c = Tg.mean(axis=0)
    for j, (name, k) in enumerate(plan.items()):
        col = ARM_COLORS[j % len(ARM_COLORS)]
        p = P[int(k)]
        out[f"port/{name}"] = scene.add_icosphere(f"{prefix}/ports/{name}", radius=0.006,
                                                  color=col, position=tuple(p))
        out[f"axis/{name}"] = scene.add_line_segments(
            f"{prefix}/axes/{name}", np.array([[p, c]], dtype=np.float32), col,
            thickness=0.002)
        if name == camera:
            a = (c - p) / max(np.linalg.norm(c - p), 1e-12)
            R = _frame_along(a)
            length = float(np.linalg.norm(c - p)) * 1.2
            ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
            rim = p + length * a + length * np.tan(half_angle) * (
                np.outer(np.cos(ang), R[:, 0]) + np.outer(np.sin(ang), R[:, 1]))
            seg = np.array([[p, r] for r in rim[::3]] + [[rim[i], rim[(i + 1) % len(rim)]]
                                                         for i in range(len(rim))])
            out["view_cone"] = scene.add_line_segments(f"{prefix}/view_cone",
                                                       seg.astype(np.float32), col,
                                                       thickness=0.001)
    return out
