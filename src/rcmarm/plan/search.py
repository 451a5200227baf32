"""Plan a procedure: an endoscope port and instrument ports together, scored and searched
(docs/planning.md defines every score and constraint with its units).

The search runs in four stages, each on :func:`rcmarm.cluster.run_tasks` (the studies'
``dask.distributed`` machinery, or ``scheduler="process"``), each deterministic:

1. **the port study per arm** (:func:`rcmarm.study.ports.ports`): reach, dexterity and entry
   angle of every candidate port over the targets;
2. **per port and arm** (:func:`_port_chunk`): the set-up (the port placement of
   :func:`rcmarm.study.setup.port_setup`, turned about the insertion axis so the arm's body
   lies toward its ``side``; or the dVRK set-up joints, :func:`rcmarm.plan.suj.suj_setup`), the
   configuration that brings the tip to each target (an instrument: ``tip_standoff`` short of
   it along the insertion axis; the endoscope: its lens ``camera_standoff`` short of the
   targets' centroid), the capsules (:func:`rcmarm.geometry.capsules.arm_capsules`, and with
   ``links`` the fitted link capsules) at ``steps`` points of the joint-space motion from the
   neutral pose to each, and their clearance from the body. A port is *pruned* here when it
   fails any per-port constraint;
3. **per pair of arms** (:func:`_pair_chunk`): the arm-arm clearance of the capsules of two
   arms at two ports over the motions to every target (both arms move together), and the
   instruments' tips in the endoscope's view cone;
4. **combinations** (:func:`_combo_chunk`, one task per endoscope port): every assignment of
   distinct surviving ports to the arms whose pairs pass, scored; the best ``top`` of each
   task kept. A finished task's plans are written to ``resume`` as a verified store and read
   back on a rerun instead of computed.

Every result is placed by its index and the plans ordered by (cost rounded to 1e-9, then the
ports' indices), so the table is the same bit for bit for any number of workers.
"""

from __future__ import annotations

import hashlib
import math
import os
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._version import __version__
from ..cluster import run_tasks
from ..exceptions import PlanError, RcmarmWarning
from ..geometry.capsules import Capsule, arm_capsules, capsule_segments
from ..geometry.distance import closest_segment_segment
from ..geometry.links import link_capsules
from ..kinematics.fast import model_hash
from ..robot import Robot
from ..study.ports import ports as port_study
from ..study.setup import neutral_q, port_setup
from ..study.store import read_store, write_store
from .patient import Body, Ports, check_ports
from .suj import Suj, suj_setup

__all__ = ["PlanArm", "PlanParams", "dvrk_plan_arms", "min_clearance", "PlanResult",
           "plan_procedure", "load_plan", "PLAN_COLUMNS", "capsule_clearance",
           "INTUITIVE_SPACING", "TRIANGULATION_BAND"]

F = NDArray[np.float64]

#: The default minimum port spacing [m]: 8 cm, the distance between da Vinci ports given in
#: Intuitive Surgical's port placement guides for the Si (docs/planning.md cites them).
INTUITIVE_SPACING = 0.08
#: The default triangulation band [rad] and its ideal: 45..75 deg, ideal 60 deg (the optimal
#: manipulation angle, Hanna, Shimi & Cuschieri, Surg. Endosc. 1997).
TRIANGULATION_BAND = (math.radians(45.0), math.radians(75.0))
TRIANGULATION_IDEAL = math.radians(60.0)


@dataclass(frozen=True)
class PlanArm:
    """One arm of the plan: ``name``; ``robot`` (with an arm description); ``camera`` (the
    endoscope: exactly one arm of a plan); placed at a port by the port placement turned so
    its body lies toward ``side`` (3,) (patient frame; None: no turn), or by ``base`` (4, 4)
    (an arm with Cartesian joints solves them for the port), or by the set-up joints ``suj``
    (with ``cart``: the patient frame in the cart's world frame); ``length`` [m] the largest
    RCM-to-target depth (default: the RCM-to-tip distance at full insertion); ``links``:
    also the capsules fitted to the links' meshes."""

    name: str
    robot: Robot
    camera: bool = False
    side: tuple[float, float, float] | None = None
    base: Any = None
    suj: Suj | None = None
    cart: Any = None
    length: float | None = None
    links: bool = True


@dataclass(frozen=True)
class PlanParams:
    """The constraints and the search's parameters (units in brackets; docs/planning.md)."""

    min_spacing: float = INTUITIVE_SPACING  # [m] between any two ports
    triangulation: tuple[float, float] = TRIANGULATION_BAND  # [rad] at every target
    triangulation_ideal: float = TRIANGULATION_IDEAL  # [rad]
    view_half_angle: float = math.radians(30.0)  # [rad] of the endoscope's view cone
    camera_standoff: float = 0.05  # [m] lens short of the targets' centroid
    tip_standoff: float = 0.015  # [m] instrument tip short of a target
    clearance: float = 0.0  # [m] least arm-arm capsule clearance
    body_clearance: float = 0.0  # [m] least arm-body clearance (shaft and tip excepted)
    max_entry: float = math.radians(60.0)  # [rad] insertion axis vs inward normal
    min_reach: float = 0.0  # share of the targets the port study must find reached
    steps: int = 4  # points of each motion checked
    n_samples: int = 1 << 14  # configurations of the port study per arm
    radius: float = 0.01  # [m] the port study's reach radius
    top: int = 50  # plans kept
    weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 0.5)

    def check(self) -> None:
        for k in ("min_spacing", "camera_standoff", "tip_standoff", "radius"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < math.inf:
                raise PlanError(f"{k} must be a length > 0 [m], got {v!r}")
        for k in ("clearance", "body_clearance"):
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or not 0 <= v < math.inf:
                raise PlanError(f"{k} must be a length >= 0 [m], got {v!r}")
        lo, hi = self.triangulation
        if not 0 <= lo < hi <= math.pi:
            raise PlanError(f"the triangulation band must be 0 <= lo < hi <= pi [rad], got "
                            f"{self.triangulation!r}")
        if not 0 < self.view_half_angle < math.pi / 2:
            raise PlanError("view_half_angle must be in (0, pi/2) [rad]")
        if not 0 < self.max_entry <= math.pi / 2:
            raise PlanError("max_entry must be in (0, pi/2] [rad]")
        if not 0 <= self.min_reach <= 1:
            raise PlanError("min_reach must be in [0, 1]")
        for k in ("steps", "n_samples", "top"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise PlanError(f"{k} must be a whole number >= 1, got {v!r}")
        if len(self.weights) != 4 or any(not (math.isfinite(w) and w >= 0)
                                         for w in self.weights):
            raise PlanError("weights must be four finite numbers >= 0")


#: The sides the instruments' bodies lie toward in :func:`dvrk_plan_arms` (patient frame).
INSTRUMENT_SIDES = ((0.0, -1.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))


def dvrk_plan_arms(instruments: int = 2, camera_model: str = "dvrk_ecm_classic",
                   instrument_model: str = "dvrk_psm_classic") -> list[PlanArm]:
    """The usual arms of a plan: the endoscope ``ecm`` (its body toward +x) and
    ``instruments`` (1..3) ``psm1``, ``psm2``, ``psm3`` (toward -y, +y, -x), placed at their
    ports by the port placement; the models' missing-mesh warnings are not repeated."""
    from ..robot import load_robot

    if isinstance(instruments, bool) or instruments not in (1, 2, 3):
        raise PlanError(f"instruments must be 1, 2 or 3, got {instruments!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RcmarmWarning)
        ecm, psm = load_robot(camera_model), load_robot(instrument_model)
    return [PlanArm("ecm", ecm, camera=True, side=(1.0, 0.0, 0.0))] + [
        PlanArm(f"psm{k + 1}", psm, side=INSTRUMENT_SIDES[k]) for k in range(instruments)]


# ---------------------------------------------------------------- capsules and distances
def capsule_clearance(A1: F, B1: F, R1: F, A2: F, B2: F, R2: F) -> F:
    """The clearance [m] of two sets of capsules: segments ``A1, B1`` (..., k1, 3) with radii
    ``R1`` (k1,) and ``A2, B2`` (..., k2, 3), ``R2`` (k2,): the least over the pairs of the
    segment distance less both radii, (...,) (< 0: they intersect)."""
    c1, c2, _, _ = closest_segment_segment(A1[..., :, None, :], B1[..., :, None, :],
                                           A2[..., None, :, :], B2[..., None, :, :])
    d = np.linalg.norm(c1 - c2, axis=-1) - R1[:, None] - R2[None, :]
    return d.reshape(*d.shape[:-2], -1).min(axis=-1)


def min_clearance(A1: F, B1: F, R1: F, A2: F, B2: F, R2: F) -> F:
    """:func:`capsule_clearance` reduced over everything but the first axis: ``A1, B1``
    (..., k1, 3) against ``A2, B2`` (n, ..., k2, 3) -> (n,) [m], the same numbers with a broad
    phase: each capsule bounded by the sphere about its segment's midpoint, a pair's clearance
    lies between ``|m1 - m2| - h1 - h2 - r1 - r2`` and ``|m1 - m2| - r1 - r2``; the exact
    distance is computed only for the pairs whose lower bound is below the least upper bound
    of their row (the others cannot be the least)."""
    n = len(A2)
    M1, H1 = 0.5 * (A1 + B1), 0.5 * np.linalg.norm(B1 - A1, axis=-1)
    M2, H2 = 0.5 * (A2 + B2), 0.5 * np.linalg.norm(B2 - A2, axis=-1)
    d = np.linalg.norm(M1[None, ..., :, None, :] - M2[..., None, :, :], axis=-1)
    rr = R1[:, None] + R2[None, :]
    ub = (d - rr).reshape(n, -1)
    lb = (d - H1[None, ..., :, None] - H2[..., None, :] - rr).reshape(n, -1)
    cand = np.nonzero(lb <= ub.min(axis=1)[:, None])
    shape = d.shape[1:]  # (..., k1, k2)
    idx = np.unravel_index(cand[1], shape)
    lead, k1, k2 = idx[:-2], idx[-2], idx[-1]
    i1 = tuple(lead) + (k1,)
    i2 = (cand[0],) + tuple(lead) + (k2,)
    a1, b1, a2, b2 = A1[i1], B1[i1], A2[i2], B2[i2]
    c1, c2, _, _ = closest_segment_segment(a1, b1, a2, b2)
    exact = np.linalg.norm(c1 - c2, axis=-1) - R1[k1] - R2[k2]
    out = np.full(n, np.inf)
    np.minimum.at(out, cand[0], exact)
    return out


def _capsules(arm: PlanArm) -> tuple[Capsule, ...]:
    caps = list(arm_capsules(arm.robot))
    if arm.links:
        rcm = arm.robot.frame_names[arm.robot.arm.rcm_frame]  # type: ignore[union-attr]
        have = {c.name for c in caps}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RcmarmWarning)  # missing meshes: said by links
            caps += [c for c in link_capsules(arm.robot) if c.name != rcm
                     and c.name not in have]
    return tuple(caps)


def _length(arm: PlanArm) -> float:
    if arm.length is not None:
        return float(arm.length)
    r = arm.robot
    a = r.arm
    assert a is not None
    q = neutral_q(r)
    q[a.insertion] = r.upper[a.insertion]
    X = r.fk(q)
    tip = a.tip_frame if a.tip_frame is not None else a.eef_frame
    return float(np.linalg.norm(X[tip, :3, 3] - X[a.rcm_frame, :3, 3]))


# ---------------------------------------------------------------- stage 2: per port
def _turn(B: F, port: F, inward: F, robot: Robot, caps: tuple[Capsule, ...],
          side: F | None) -> F:
    """The placement ``B`` turned about the insertion axis (through the port) so the arm's
    capsules' centroid at the neutral pose lies toward ``side``."""
    if side is None:
        return B
    X = robot.fk(neutral_q(robot))
    A, Bs, _ = capsule_segments(caps, X)
    c = B[:3, :3] @ (0.5 * (A + Bs).mean(axis=0)) + B[:3, 3] - port
    c -= (c @ inward) * inward
    s = side - (side @ inward) * inward
    if np.linalg.norm(c) < 1e-9 or np.linalg.norm(s) < 1e-9:
        return B
    ang = math.atan2(float(np.cross(c, s) @ inward), float(c @ s))
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(inward * ang).as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, port - R @ port
    return T @ B


def _reach(robot: Robot, q0: F, goal_b: F, frame: int) -> tuple[F, float]:
    """The RCM arm's roll, pitch and insertion that put ``frame`` at ``goal_b`` (base frame),
    the other joints at q0: (q, error [m])."""
    from scipy.optimize import least_squares

    a = robot.arm
    assert a is not None
    cols = [a.roll, a.pitch, a.insertion]
    lo, hi = np.asarray(robot.lower)[cols], np.asarray(robot.upper)[cols]

    def full(x: F) -> F:
        q = q0.copy()
        q[cols] = x
        return q

    def fun(x: F) -> F:
        return robot.pose(full(x), frame)[:3, 3] - goal_b

    def jac(x: F) -> F:
        return robot.jacobian(full(x), frame)[:3, cols]

    x0 = np.clip(q0[cols], lo, hi)
    x0[2] = 0.5 * (lo[2] + hi[2])
    r = least_squares(fun, x0, jac=jac, bounds=(lo, hi), xtol=1e-12, ftol=1e-12, gtol=1e-12,
                      max_nfev=100)
    return full(r.x), float(np.linalg.norm(fun(r.x)))


#: Why a port is pruned (bit flags in the ``pruned`` column).
PRUNE = {"setup": 1, "reach": 2, "entry": 4, "depth": 8, "ik": 16, "body": 32}


def _port_chunk(shared: tuple, task: tuple[int, int, int]) -> list[dict[str, Any]]:
    arms, caps_all, body, targets, P, N, params, study_rows = shared
    r, a, b = task
    arm: PlanArm = arms[r]
    caps = caps_all[r]
    robot = arm.robot
    ra = robot.arm
    assert ra is not None
    frame = ra.tip_frame if ra.tip_frame is not None else ra.eef_frame
    q0 = neutral_q(robot)
    length = _length(arm)
    rad = np.array([c.radius for c in caps])
    body_caps = np.array([c.name not in ("shaft", "tip") for c in caps])
    centroid = targets.mean(axis=0)
    out = []
    for k in range(a, b):
        port, inward = P[k], N[k]
        flags = 0
        st = study_rows[k]
        if st["feasible"] < 0.5:
            flags |= PRUNE["setup"]
        if arm.suj is not None:
            # the RCM on the port exactly; the neutral direction as near the normal as the
            # SUJ allows, within the entry cone (the motions below use the base found)
            s = suj_setup(arm.suj, robot, port, inward, arm.cart, angle_tol=params.max_entry)
            B, q_suj = s.base, s.q
            if not s.feasible:
                flags |= PRUNE["setup"]
        else:
            s2 = port_setup(robot, port, -inward, base=arm.base)
            if not s2.feasible:
                flags |= PRUNE["setup"]
            if s2.mode == "joints":  # the arm's own Cartesian joints put the RCM there
                q0, B = s2.q.copy(), s2.base
            else:
                B = _turn(s2.base, port, inward, robot, caps,
                          None if arm.side is None else np.asarray(arm.side, dtype=float))
            q_suj = np.zeros(0)
        goals = (centroid[None, :] if arm.camera else targets)
        u = goals - port
        dist = np.linalg.norm(u, axis=1)
        u = u / np.where(dist > 0, dist, 1.0)[:, None]
        entry = np.arccos(np.clip(u @ inward, -1.0, 1.0))
        standoff = params.camera_standoff if arm.camera else params.tip_standoff
        g = goals - standoff * u
        depth = np.linalg.norm(g - port, axis=1)
        if np.any(entry > params.max_entry + 1e-12):
            flags |= PRUNE["entry"]
        if np.any(depth > length + 1e-12):
            flags |= PRUNE["depth"]
        if not arm.camera and st["reach"] < params.min_reach - 1e-12:
            flags |= PRUNE["reach"]
        Bi = np.linalg.inv(B)
        T = len(targets)
        S = params.steps
        segA = np.zeros((T, S, len(caps), 3))
        segB = np.zeros((T, S, len(caps), 3))
        ik_err = 0.0
        q_goal = []
        for j, gj in enumerate(g):
            qg, err = _reach(robot, q0, Bi[:3, :3] @ gj + Bi[:3, 3], frame)
            ik_err = max(ik_err, err)
            q_goal.append(qg)
            for si in range(S):
                qs = q0 + (si + 1) / S * (qg - q0)
                A_, B_, _ = capsule_segments(caps, robot.fk(qs))
                segA[j, si] = A_ @ B[:3, :3].T + B[:3, 3]
                segB[j, si] = B_ @ B[:3, :3].T + B[:3, 3]
        if arm.camera:  # one view for every target
            segA[1:], segB[1:] = segA[:1], segB[:1]
        if ik_err > 1e-4:
            flags |= PRUNE["ik"]
        body_min = math.inf
        if body_caps.any():
            w = np.linspace(0.0, 1.0, 5)[:, None]
            pts = (segA[..., body_caps, None, :] * (1 - w)
                   + segB[..., body_caps, None, :] * w)
            cl = body.clearance(pts) - rad[body_caps][:, None]
            body_min = float(cl.min())
            if body_min < params.body_clearance:
                flags |= PRUNE["body"]
        tips = g if not arm.camera else np.zeros((0, 3))
        out.append({"flags": flags, "segA": segA, "segB": segB, "base": B, "q_suj": q_suj,
                    "q_goal": np.array(q_goal), "entry": float(entry.max()),
                    "depth": float(depth.max()), "body_clearance": body_min, "tips": tips,
                    "axis": u[0], "lens": g[0], "ik_error": ik_err, "q_start": q0})
    return out


# ---------------------------------------------------------------- stage 3: pairs of arms
def _pair_chunk(shared: tuple, task: tuple[int, int, int, int]) -> tuple[F, F]:
    """Arms (r, s), ports ``a..b`` of arm r's survivors against all of arm s's: the clearance
    (n, m) [m] (NaN where the ports are closer than the spacing: not computed) and, when r is
    the camera, the largest off-axis angle of s's tips (n, m) [rad]."""
    surv, segs, P, params, cams = shared
    r, s, a, b = task
    ir, js = surv[r][a:b], surv[s]
    cl = np.full((len(ir), len(js)), np.nan)
    view = np.full((len(ir), len(js)), np.nan)
    for x, i in enumerate(ir):
        far = np.linalg.norm(P[js] - P[i], axis=1) >= params.min_spacing
        sel = np.flatnonzero(far & (js != i))
        if not len(sel):
            continue
        A1, B1, R1 = segs[r][0][x + a], segs[r][1][x + a], segs[r][2]
        for y0 in range(0, len(sel), 64):  # bounded memory: 64 partner ports at a time
            ys = sel[y0:y0 + 64]
            cl[x, ys] = min_clearance(A1, B1, R1, segs[s][0][ys], segs[s][1][ys],
                                      segs[s][2])
        if cams is not None and r == cams[0]:
            lens, axis = cams[1][x + a], cams[2][x + a]
            for y in sel:
                v = cams[3][s][y] - lens
                nv = np.linalg.norm(v, axis=1)
                c = np.clip((v @ axis) / np.where(nv > 0, nv, 1.0), -1.0, 1.0)
                view[x, y] = float(np.arccos(c).max())
    return cl, view


# ---------------------------------------------------------------- stage 4: combinations
def _angle(u: F, v: F) -> F:
    nu, nv = np.linalg.norm(u, axis=-1), np.linalg.norm(v, axis=-1)
    c = np.einsum("...i,...i->...", u, v) / (nu * nv)
    return np.arccos(np.clip(c, -1.0, 1.0))


def _combo_chunk(shared: tuple, c_pos: int) -> dict[str, F]:
    """All plans with the camera at its survivor ``c_pos``: feasible ones scored, the best
    ``top`` kept (columns of :data:`PLAN_COLUMNS` but ``rank``)."""
    order, surv, P, N, targets, clear, view, cam_view_t, cam_entry, dex, params = shared
    cam = order[0]
    inst = order[1:]
    c = surv[cam][c_pos]
    # candidate tuples: one column per instrument, in survivor positions
    combos = np.zeros((1, 0), dtype=np.int64)
    ok_cam = [np.flatnonzero(np.isfinite(clear[(cam, s)][c_pos])
                             & (clear[(cam, s)][c_pos] >= params.clearance)
                             & (view[(cam, s)][c_pos] <= params.view_half_angle + 1e-12))
              for s in inst]
    for j, s in enumerate(inst):
        new = []
        for row in combos:
            cand = ok_cam[j]
            for jj in range(j):
                m = clear[(inst[jj], s)][row[jj]]
                cand = cand[np.isfinite(m[cand]) & (m[cand] >= params.clearance)]
            if len(cand):
                new.append(np.column_stack([np.repeat(row[None, :], len(cand), axis=0),
                                            cand]))
        combos = np.concatenate(new) if new else np.zeros((0, j + 1), dtype=np.int64)
        if not len(combos):
            break
    n = len(combos)
    empty = {k: np.zeros(0) for k in PLAN_COLUMNS if k != "rank"}
    if n == 0 or cam_view_t[c_pos] > params.view_half_angle + 1e-12:
        return {**empty, "n_feasible": np.zeros(1)}
    ports = np.column_stack([np.full(n, c)] + [surv[s][combos[:, j]]
                                               for j, s in enumerate(inst)])
    pts = P[ports]  # (n, 1 + m, 3)
    d = np.linalg.norm(pts[:, :, None] - pts[:, None, :], axis=-1)
    iu = np.triu_indices(pts.shape[1], 1)
    spacing = d[:, iu[0], iu[1]].min(axis=1)
    clr = np.full(n, np.inf)
    for j, s in enumerate(inst):
        clr = np.minimum(clr, clear[(cam, s)][c_pos][combos[:, j]])
        for jj in range(j):
            clr = np.minimum(clr, clear[(inst[jj], s)][combos[:, jj], combos[:, j]])
    vmax = np.full(n, cam_view_t[c_pos])
    for j, s in enumerate(inst):
        vmax = np.maximum(vmax, view[(cam, s)][c_pos][combos[:, j]])
    if len(inst) >= 2:
        tri = _angle(pts[:, None, 1] - targets[None], pts[:, None, 2] - targets[None])
        tri_min, tri_max = tri.min(axis=1), tri.max(axis=1)
        tri_err = np.abs(tri - params.triangulation_ideal).mean(axis=1)
    else:
        tri_min = tri_max = tri_err = np.zeros(n)
    balance = np.linalg.norm(pts[:, 1:].mean(axis=1) - pts[:, 0], axis=1)
    dexterity = np.mean([dex[s][surv[s][combos[:, j]]] for j, s in enumerate(inst)], axis=0)
    lo, hi = params.triangulation
    ok = (spacing >= params.min_spacing) & (clr >= params.clearance)
    if len(inst) >= 2:
        ok &= (tri_min >= lo - 1e-12) & (tri_max <= hi + 1e-12)
    w = params.weights
    cost = (w[0] * tri_err / (math.pi / 6) + w[1] * cam_entry[c_pos] / (math.pi / 6)
            + w[2] * balance / params.min_spacing - w[3] * dexterity)
    cost = np.round(cost, 9)
    sel = np.flatnonzero(ok)
    key = np.lexsort(tuple(ports[sel, j] for j in range(ports.shape[1] - 1, -1, -1))
                     + (cost[sel],))
    keep = sel[key[: params.top]]
    res = {"cost": cost[keep], "spacing": spacing[keep], "clearance": clr[keep],
           "triangulation_min": tri_min[keep], "triangulation_max": tri_max[keep],
           "triangulation_error": tri_err[keep], "view_angle": vmax[keep],
           "camera_entry": np.full(len(keep), cam_entry[c_pos]), "balance": balance[keep],
           "dexterity": dexterity[keep], "n_feasible": np.array([float(len(sel))])}
    for j in range(ports.shape[1]):
        res[f"port_{j}"] = ports[keep, j].astype(float)
    return res


PLAN_COLUMNS = ("cost", "spacing", "clearance", "triangulation_min", "triangulation_max",
                "triangulation_error", "view_angle", "camera_entry", "balance", "dexterity",
                "rank")


# ---------------------------------------------------------------- the result
@dataclass
class PlanResult:
    """The ranked plans: ``table`` maps each of :data:`PLAN_COLUMNS` and ``port_<j>`` (the
    port index of arm j, in :attr:`arm_names` order: the camera first) to an array (n,),
    best plan first; ``ports`` (K, 3), ``inward`` (K, 3), ``targets`` (M, 3) [m] patient
    frame; ``port_table`` per arm the per-port scores (K,) and ``pruned`` flags (:data:`PRUNE`);
    ``bases`` per arm the base pose (K, 4, 4) at each port (patient frame), ``suj_q`` the SUJ
    joints (K, 6) when on SUJs; ``meta`` the parameters; ``motions`` per arm the joint
    configurations (K, M, n) that reach each target from each port (the endoscope's: (K, 1,
    n), its view), each motion a straight line in joint space from the neutral pose
    (:func:`rcmarm.study.setup.neutral_q`, or the solved Cartesian joints) to it."""

    table: dict[str, F]
    ports: F
    inward: F
    targets: F
    arm_names: tuple[str, ...]
    port_table: dict[str, dict[str, F]]
    bases: dict[str, F]
    suj_q: dict[str, F] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    motions: dict[str, F] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.table["cost"])

    def plan(self, i: int = 0) -> dict[str, int]:
        """Plan ``i`` (0: the best) as arm name -> port index."""
        if not 0 <= i < len(self):
            raise PlanError(f"no plan {i}: {len(self)} feasible plan(s)")
        return {a: int(self.table[f"port_{j}"][i]) for j, a in enumerate(self.arm_names)}

    def rows(self) -> list[dict[str, float]]:
        cols = list(PLAN_COLUMNS) + [f"port_{j}" for j in range(len(self.arm_names))]
        return [{k: float(self.table[k][i]) for k in cols} for i in range(len(self))]

    def equal(self, other: PlanResult) -> bool:
        """The same plans and scores, bit for bit."""
        return set(self.table) == set(other.table) and all(
            np.array_equal(self.table[k], other.table[k]) for k in self.table)

    def save(self, path: str | os.PathLike) -> Path:
        """A verified Zarr store (:func:`rcmarm.study.store.write_store`), kind ``plan``."""
        arrays: dict[str, F] = {f"plan/{k}": v for k, v in self.table.items()}
        arrays = {k.replace("/", "__"): v for k, v in arrays.items()}
        arrays.update({"ports": self.ports, "inward": self.inward, "targets": self.targets})
        for a, t in self.port_table.items():
            for k, v in t.items():
                arrays[f"arm__{a}__{k}"] = v
            arrays[f"base__{a}"] = self.bases[a]
        for a, v in self.suj_q.items():
            arrays[f"suj__{a}"] = v
        for a, v in self.motions.items():
            arrays[f"motion__{a}"] = v
        return write_store(path, arrays, {**self.meta, "kind": "plan",
                                          "arm_names": list(self.arm_names)})


def load_plan(path: str | os.PathLike) -> PlanResult:
    """A plan store written by :meth:`PlanResult.save`, every chunk verified."""
    arrays, attrs = read_store(path)
    if attrs.get("kind") != "plan":
        raise PlanError(f"{path} is not a plan store (kind {attrs.get('kind')!r})")
    names = tuple(attrs["arm_names"])
    table = {k[len("plan__"):]: v for k, v in arrays.items() if k.startswith("plan__")}
    pt: dict[str, dict[str, F]] = {a: {} for a in names}
    for k, v in arrays.items():
        if k.startswith("arm__"):
            _, a, c = k.split("__", 2)
            pt[a][c] = v
    return PlanResult(table, arrays["ports"], arrays["inward"], arrays["targets"], names, pt,
                      {a: arrays[f"base__{a}"] for a in names},
                      {a: arrays[f"suj__{a}"] for a in names if f"suj__{a}" in arrays},
                      dict(attrs), {a: arrays[f"motion__{a}"] for a in names})


# ---------------------------------------------------------------- the search
def _token(arms: Sequence[PlanArm], ports: Ports, targets: F, params: PlanParams) -> str:
    h = hashlib.blake2b(digest_size=16)
    for a in arms:
        h.update(repr((a.name, model_hash(a.robot), a.camera, a.side, a.length, a.links,
                       None if a.suj is None else (a.suj.name, a.suj.lower.tobytes(),
                                                   a.suj.upper.tobytes()))).encode())
        for v in (a.base, a.cart):
            h.update(np.asarray(np.eye(4) if v is None else v, dtype=float).tobytes())
    for v in (ports.points, ports.inward, targets):
        h.update(np.ascontiguousarray(v).tobytes())
    h.update(repr(params).encode())
    return h.hexdigest()


def plan_procedure(body: Body, ports: Ports, targets: ArrayLike, arms: Sequence[PlanArm],
                   params: PlanParams | None = None, *, scheduler: str | None = "process",
                   workers: int | None = None, progress: bool | None = None,
                   timeout: float = 60.0, ports_per_task: int = 8,
                   resume: str | os.PathLike | None = None,
                   store: str | os.PathLike | None = None) -> PlanResult:
    """Search the plans for a procedure (module docstring; docs/planning.md).

    Args:
        body: the patient (:func:`rcmarm.plan.patient.load_body`).
        ports: the candidate ports (:func:`~rcmarm.plan.patient.sample_ports` or
            :func:`~rcmarm.plan.patient.check_ports`), patient frame.
        targets: (M, 3) [m] inside the body (:func:`~rcmarm.plan.patient.targets_in`).
        arms: the arms, exactly one of them ``camera=True``; instruments in the order given
            (the first two are the pair whose triangulation is scored).
        params: :class:`PlanParams`.
        scheduler, workers, progress, timeout: :func:`rcmarm.cluster.run_tasks`.
        resume: a folder for the finished combination tasks (rerun with the same folder to
            skip them); store: a Zarr folder for the result.
    """
    params = PlanParams() if params is None else params
    params.check()
    T = np.asarray(targets, dtype=float)
    if T.ndim != 2 or T.shape[1] != 3 or len(T) < 1 or not np.all(np.isfinite(T)):
        raise PlanError("targets must be a finite (M, 3) array [m]")
    outside = np.flatnonzero(~body.inside(T))
    if len(outside):
        raise PlanError(f"target {int(outside[0])} is outside the body")
    if not isinstance(ports, Ports) or len(ports) < len(arms):
        raise PlanError("ports must be a Ports (sample_ports or check_ports) with at least one "
                        "port per arm")
    ports = check_ports(body, ports.points, ports.inward)  # on the surface, normals inward
    cams = [i for i, a in enumerate(arms) if a.camera]
    if len(cams) != 1 or len(arms) < 2:
        raise PlanError(f"a plan needs exactly one camera arm and at least one instrument, "
                        f"got {len(cams)} camera arm(s) of {len(arms)}")
    names = [a.name for a in arms]
    if len(set(names)) != len(names):
        raise PlanError(f"arm names must differ: {names}")
    for a in arms:
        if a.robot.arm is None:
            raise PlanError(f"arm {a.name!r}: the robot has no arm description")
    if store is not None:
        from ..outdir import check_folder

        check_folder(store, "plan-store", "plan store")
    if scheduler is None:  # one local cluster for every stage (each would start its own)
        from ..cluster import connect

        with connect(None, workers, timeout) as client:
            return plan_procedure(body, ports, T, arms, params,
                                  scheduler=client.scheduler.address, workers=None,
                                  progress=progress, timeout=timeout,
                                  ports_per_task=ports_per_task, resume=resume, store=store)
    order = [cams[0]] + [i for i in range(len(arms)) if i != cams[0]]
    arms = [arms[i] for i in order]
    P, N = ports.points, ports.inward
    K = len(P)
    where: dict[str, Any] = {"scheduler": scheduler, "workers": workers, "progress": progress,
             "timeout": timeout}
    clock = [time.perf_counter()]
    seconds: dict[str, float] = {}

    def lap(name: str) -> None:
        clock.append(time.perf_counter())
        seconds[name] = clock[-1] - clock[-2]

    # 1. the port study of each arm (reach, dexterity, entry angle over the targets)
    studies = []
    for a in arms:
        st = port_study(a.robot, T, P, -N, base=a.base, n_samples=params.n_samples,
                        radius=params.radius, max_entry_angle=params.max_entry,
                        sigma=False, ports_per_task=ports_per_task, **where)
        studies.append(st)
    lap("port_study")
    caps = [_capsules(a) for a in arms]
    lap("capsules")
    # 2. per port and arm
    study_rows = [[{k: float(st.table[k][i]) for k in ("feasible", "reach")}
                   for i in range(K)] for st in studies]
    tasks = [(r, s, min(s + ports_per_task, K)) for r in range(len(arms))
             for s in range(0, K, ports_per_task)]
    per: list[list[dict[str, Any] | None]] = [[None] * K for _ in arms]

    def got_port(i: int, res: list[dict[str, Any]]) -> None:
        r, s, _ = tasks[i]
        for j, row in enumerate(res):
            per[r][s + j] = row

    body._cache.clear()
    shared2 = (arms, caps, body, T, P, N, params, None)
    for r in range(len(arms)):  # the study rows differ per arm: one run per arm
        sub = [t for t in tasks if t[0] == r]
        off = tasks.index(sub[0])
        def got_sub(i: int, res: list[dict[str, Any]], off: int = off) -> None:
            got_port(off + i, res)

        run_tasks(_port_chunk, shared2[:7] + (study_rows[r],), sub, got_sub,
                  description=f"plan ports ({arms[r].name})", **where)
    lap("ports")
    rows = [[x for x in p if x is not None] for p in per]
    flags = [np.array([x["flags"] for x in rw], dtype=np.int64) for rw in rows]
    surv = [np.flatnonzero(f == 0) for f in flags]
    port_table: dict[str, dict[str, F]] = {}
    for a, st, rw, fl in zip(arms, studies, rows, flags, strict=True):
        port_table[a.name] = {
            "pruned": fl.astype(float), "reach": st.table["reach"],
            "coverage": st.table["coverage"], "mean_dexterity": st.table["mean_dexterity"],
            "entry_angle": np.array([x["entry"] for x in rw]),
            "depth": np.array([x["depth"] for x in rw]),
            "body_clearance": np.array([x["body_clearance"] for x in rw]),
            "ik_error": np.array([x["ik_error"] for x in rw])}
        port_table[a.name]["q_start"] = np.array([x["q_start"] for x in rw])
    # 3. pairs
    segs = [(np.array([rows[r][i]["segA"] for i in surv[r]]).reshape(-1, *rows[r][0]["segA"]
                                                                       .shape),
             np.array([rows[r][i]["segB"] for i in surv[r]]).reshape(-1, *rows[r][0]["segB"]
                                                                      .shape),
             np.array([c.radius for c in caps[r]])) for r in range(len(arms))]
    lens = np.array([rows[0][i]["lens"] for i in surv[0]]).reshape(-1, 3)
    axis = np.array([rows[0][i]["axis"] for i in surv[0]]).reshape(-1, 3)
    tips = [np.array([rows[s][i]["tips"] for i in surv[s]]) for s in range(len(arms))]
    pair_tasks = [(r, s, a0, min(a0 + ports_per_task, len(surv[r])))
                  for r in range(len(arms)) for s in range(r + 1, len(arms))
                  for a0 in range(0, len(surv[r]), ports_per_task)]
    clear = {(r, s): np.full((len(surv[r]), len(surv[s])), np.nan)
             for r in range(len(arms)) for s in range(r + 1, len(arms))}
    view = {(0, s): np.full((len(surv[0]), len(surv[s])), np.nan) for s in range(1, len(arms))}

    def got_pair(i: int, res: tuple[F, F]) -> None:
        r, s, a0, b0 = pair_tasks[i]
        clear[(r, s)][a0:b0] = res[0]
        if r == 0:
            view[(0, s)][a0:b0] = res[1]

    if pair_tasks and all(len(s) for s in surv):
        run_tasks(_pair_chunk, (surv, segs, P, params, (0, lens, axis, tips)), pair_tasks,
                  got_pair, description="plan pairs", **where)
    lap("pairs")
    # the targets in the camera's view, its entry angle
    v = T[None, :, :] - lens[:, None, :]
    nv = np.linalg.norm(v, axis=2)
    cam_view_t = (np.arccos(np.clip(np.einsum("kmi,ki->km", v, axis) / nv, -1, 1)).max(axis=1)
                  if len(lens) else np.zeros(0))
    cam_entry = np.arccos(np.clip(np.einsum("ki,ki->k", axis, N[surv[0]]), -1, 1)) \
        if len(lens) else np.zeros(0)
    dex = [studies[r].table["mean_dexterity"] for r in range(len(arms))]
    # 4. combinations, one task per camera survivor, resumable
    token = _token(arms, ports, T, params)
    res_dir = None if resume is None else Path(resume)
    results: list[dict[str, F] | None] = [None] * len(surv[0])
    todo = []
    for c in range(len(surv[0])):
        part = None if res_dir is None else res_dir / f"task-{c:06d}"
        if part is not None and part.is_dir():
            arrs, attrs = read_store(part)
            if attrs.get("token") == token:
                results[c] = arrs
                continue
        todo.append(c)

    def got_combo(i: int, res: dict[str, F]) -> None:
        c = todo[i]
        results[c] = res
        if res_dir is not None:
            res_dir.mkdir(parents=True, exist_ok=True)
            write_store(res_dir / f"task-{c:06d}", res, {"kind": "plan-part", "token": token})

    if todo:
        run_tasks(_combo_chunk, (list(range(len(arms))), surv, P, N, T, clear, view,
                                 cam_view_t, cam_entry, dex, params), todo, got_combo,
                  description="plan combinations", **where)
    lap("combinations")
    cols = [k for k in PLAN_COLUMNS if k != "rank"] + [f"port_{j}" for j in range(len(arms))]
    table = {k: np.concatenate([r[k] for r in results if r is not None and k in r]
                               or [np.zeros(0)]) for k in cols}
    n_feasible = int(sum(float(r["n_feasible"].sum()) for r in results if r is not None))
    key = np.lexsort(tuple(table[f"port_{j}"] for j in range(len(arms) - 1, -1, -1))
                     + (table["cost"],))[: params.top]
    table = {k: v[key] for k, v in table.items()}
    table["rank"] = np.arange(len(key), dtype=float)
    meta = {"kind": "plan", "token": token, "rcmarm_version": __version__,
            "n_ports": K, "n_targets": len(T), "n_feasible": n_feasible,
            "survivors": {a.name: int(len(s)) for a, s in zip(arms, surv, strict=True)},
            "params": {k: (list(v) if isinstance(v, tuple) else v)
                       for k, v in params.__dict__.items()},
            "arms": [{"name": a.name, "robot": a.robot.name, "camera": a.camera,
                      "suj": None if a.suj is None else a.suj.name,
                      "suj_source": None if a.suj is None else a.suj.source}
                     for a in arms],
            "units": "m, rad", "frame": "patient", "body": body.source, "seconds": seconds,
            "patient_frame": body.frame.tolist()}
    bases = {a.name: np.array([x["base"] for x in rw]) for a, rw in zip(arms, rows, strict=True)}
    suj_q = {a.name: np.array([x["q_suj"] for x in rw])
             for a, rw in zip(arms, rows, strict=True) if a.suj is not None}
    motions = {a.name: np.array([x["q_goal"] for x in rw])
               for a, rw in zip(arms, rows, strict=True)}
    out = PlanResult(table, P, N, T, tuple(a.name for a in arms), port_table, bases, suj_q,
                     meta, motions)
    if store is not None:
        out.save(store)
    return out
