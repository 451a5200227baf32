"""Crossing reaches past concave mesh regions (issue #26's "done when"): 200 reaches on Arm V1.0
whose straight tip path passes through a closed concave mesh (an L of voxels, or a torus),
the tip and the shaft protected (the default body): no logged configuration has any of them
inside the mesh, recomputed independently (Pinocchio's FK of the logged q, the capsules'
segments, the brute-force distance over every triangle, the sign by the winding number)."""

from __future__ import annotations

import numpy as np
import pytest
from tests.control.test_safety_reaches import _reach
from tests.helpers import (
    PinRef,
    brute_segments_mesh,
    brute_signed_segments_mesh,
    reference_q_urdf,
    torus_mesh,
    voxel_mesh,
)

import rcmarm
from rcmarm.control import TaskPriority
from rcmarm.control.stack import below_rcm, build_stack
from rcmarm.control.tasks import ForbiddenMesh
from rcmarm.geometry import arm_capsules
from rcmarm.kinematics.so3 import exp_so3
from rcmarm.sim import simulate

pytest.importorskip("coal")
pytest.importorskip("pinocchio")

COUNT = int(__import__("os").environ.get("MESH_REACHES", 200))
STACK = "rcm:gain=100,pose,limit_avoidance,joint_limits"
#: the most below d_safe [m]: the damper's discrete steps where the nearest part of the mesh
#: changes (a concave corner). Measured: 3 µm in 200 reaches with a level's rows solved
#: together (107 µm in 59 reaches when they were activated one at a time; docs/safety.md)
DIP = 5e-5
EVERY = 10  # brute force at every 10th logged q, the motion bound in between


def _capsule_segments(robot, ref, Q):
    """(A, B (len(Q), k, 3), radii (k,)): the tip and shaft capsules' segments at each q by
    Pinocchio's FK."""
    caps = [c for c in arm_capsules(robot) if c.name in ("tip", "shaft")]
    names = [robot.frame_names[c.frame] for c in caps]
    A = np.empty((len(Q), len(caps), 3))
    B = np.empty_like(A)
    for i, q in enumerate(Q):
        P = ref.poses(reference_q_urdf(robot, q), names)
        for j, (c, nm) in enumerate(zip(caps, names, strict=True)):
            X = P[nm]
            A[i, j] = X[:3, :3] @ np.asarray(c.a) + X[:3, 3]
            B[i, j] = X[:3, :3] @ np.asarray(c.b) + X[:3, 3]
    return A, B, np.array([c.radius for c in caps])


def _mesh(kind, center, size, rng):
    R = exp_so3(rng.normal(size=3))
    if kind == "L":
        m = np.zeros((3, 3, 1), bool)
        m[0, :, 0] = m[:, 0, 0] = True
        V, T = voxel_mesh(m, size / 3)
        return (V - V.mean(axis=0)) @ R.T + center, T
    return torus_mesh(0.35 * size, 0.15 * size, 24, 12, center=center, axis_R=R)


def test_crossing_reaches_past_concave_meshes_never_enter():
    robot = rcmarm.load_robot()
    ref = PinRef(robot)
    rng = np.random.default_rng(26)
    done = converged = 0
    closest = np.inf
    statuses: dict[str, int] = {}
    while done < COUNT:
        kind = ("L", "torus")[done % 2]
        _, q1, _, p0, p1 = _reach(robot, rng)  # the tip path's ends, as for spheres
        size = 0.5 * np.linalg.norm(p1 - p0)
        V, T = _mesh(kind, 0.5 * (p0 + p1) + rng.normal(size=3) * 1e-3, size, rng)
        if brute_segments_mesh(V, T, p0[None], p1[None])[0] > 0.0:
            continue  # the straight tip path must cross the mesh
        A, B, r = _capsule_segments(robot, ref, [robot.home, q1])
        d0 = brute_signed_segments_mesh(V, T, A.reshape(-1, 3), B.reshape(-1, 3)) - np.tile(r, 2)
        if d0.min() < 0.004:
            continue  # start and target clear of the region
        done += 1
        task = ForbiddenMesh(V, T)  # the default body: tip and shaft
        ctrl = TaskPriority(below_rcm(build_stack(STACK).tasks, [task]), backend="fast")
        res = simulate(robot, robot.home, robot.pose(q1, robot.arm.eef_frame), controller=ctrl,
                       max_time=3.0)
        A, B, r = _capsule_segments(robot, ref, res.q)
        idx = np.arange(0, len(res.q), EVERY)
        S = len(r)
        d = (brute_signed_segments_mesh(V, T, A[idx].reshape(-1, 3), B[idx].reshape(-1, 3))
             .reshape(len(idx), S) - r)
        assert d.min() > 0.0, (done, kind, d.min())  # never inside
        # and below d_safe by at most what a step's change of the nearest part allows
        assert d.min() >= task.d_safe - DIP, (done, kind, d.min())
        # between two checked q: a point of a rigid segment moves at most as far as its end
        # points, so d(q_j) >= d(q_i) - (the end points' path length from i to j)
        step = np.maximum(np.linalg.norm(np.diff(A, axis=0), axis=-1),
                          np.linalg.norm(np.diff(B, axis=0), axis=-1))  # (N-1, S)
        path = np.vstack([np.zeros((1, S)), np.cumsum(step, axis=0)])
        lower = d[np.arange(len(res.q)) // EVERY] - (path - path[idx][np.arange(len(res.q))
                                                                       // EVERY])
        assert lower.min() > 0.0, (done, kind, lower.min())
        closest = min(closest, float(d.min()))
        converged += res.status == "converged"
        statuses[res.status] = statuses.get(res.status, 0) + 1
    assert closest < task.d_safe + 1e-3  # the regions were met, not avoided by luck
    # (how many reach their target, and the rest's status: docs/safety.md)
    print(f"closest {closest:.6f} m, statuses {statuses}")
    assert converged >= 0.3 * COUNT, converged
