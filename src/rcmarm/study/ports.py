"""Port placement: which incision (port) and Cartesian set-up serve a target region best.

For each candidate port (a point on the body surface and its outward normal, patient frame)
:func:`ports` solves the set-up that puts the RCM at the port, instrument inward
(:func:`~rcmarm.study.setup.port_setup`), and scores it over the target region's points:

- ``coverage``: the fraction of target points reached with at least ``min_dexterity`` of the
  sphere of approach directions (a point is reached where some sampled configuration puts the
  tip within ``radius`` of it; its dexterity is the share of the 54 direction cells
  (:func:`~rcmarm.study.sampling.direction_cell`) of those configurations' approach axes);
- ``reach``: the fraction reached at all;
- ``worst_sigma_min``: over the covered points, the smallest of each point's best σ_min
  (the tip's normalized Jacobian over the RCM arm's joints, rows [v / L; ω] with the
  characteristic length L, ``length_scale``: dimensionless);
- ``margin``: over the covered points, the smallest of each point's best joint-limit margin
  (the RCM arm's joints, and the Cartesian set-up's own margin);
- ``depth``: the largest insertion depth used, the distance from the port to a covered point.

Ports rank by coverage (to 1 %), then the joint-limit margin, then the worst σ_min
(infeasible set-ups last).

The RCM arm's configurations are one reproducible sample (``n_samples`` of the roll, pitch,
insertion, instrument roll and wrist joints), its tip poses computed once per worker in the
frame that carries the RCM arm (the roll joint's parent): the Cartesian set-up moves that
frame rigidly, so a port costs one rigid transform of the targets and a k-d tree query
(``scipy.spatial.cKDTree``). Ports are split into chunks (tasks) on Dask; the results are
put in port order, the same whatever the number of workers.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._version import __version__
from ..cluster import StudyError, run_tasks
from ..kinematics.fast import CHUNK, compiled_model
from ..robot import Robot
from .sampling import (
    N_CELLS,
    SAMPLERS,
    check_length_scale,
    convergence,
    direction_cell,
    half_split,
    limit_margin,
    model_hash,
    sample_block,
    sigma_min,
    tip_frame,
)
from .setup import neutral_q, port_setup
from .store import read_store, write_store
from .workspace import _approach_axis

__all__ = ["ports", "PortStudy", "Box", "Ellipsoid", "region_points", "load_ports",
           "sphere_ports", "ports_from_file"]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box of target points, ``lo`` .. ``hi`` (3,) [m], patient frame."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass(frozen=True)
class Ellipsoid:
    """An axis-aligned ellipsoid of target points: ``center`` (3,) and ``radii`` (3,) [m]."""

    center: tuple[float, float, float]
    radii: tuple[float, float, float]


def region_points(region: Box | Ellipsoid | ArrayLike, n: int = 1000, seed: int = 0
                  ) -> NDArray[np.float64]:
    """The target points (M, 3) [m] of a region: the points themselves, or ``n`` points of a
    box or an ellipsoid (a scrambled Sobol sample with ``seed``; an ellipsoid keeps the
    points of a box sample that fall inside it, drawn until there are ``n``)."""
    if isinstance(region, (Box, Ellipsoid)):
        from scipy.stats import qmc

        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) \
                or not 1 <= n <= MAX_TARGETS:
            raise StudyError(f"a region needs a whole number of points from 1 to "
                             f"{MAX_TARGETS}, got {n!r}")
        gen = qmc.Sobol(3, scramble=True, seed=np.random.default_rng([seed, 7]))
        if isinstance(region, Box):
            lo, hi = np.asarray(region.lo, float), np.asarray(region.hi, float)
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi >= lo)):
                raise StudyError("a box needs finite lo <= hi")
            import warnings
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                return lo + gen.random(int(n)) * (hi - lo)
        c, r = np.asarray(region.center, float), np.asarray(region.radii, float)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r)) and np.all(r > 0)):
            raise StudyError("an ellipsoid needs a finite centre and radii > 0")
        out: list[NDArray[np.float64]] = []
        got = 0
        import warnings
        while got < n:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                u = 2.0 * gen.random(max(64, 2 * int(n))) - 1.0
            u = u[np.sum(u * u, axis=1) <= 1.0]
            out.append(c + u * r)
            got += len(u)
        return np.concatenate(out)[: int(n)]
    p = np.asarray(region, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 1 or not np.all(np.isfinite(p)):
        raise StudyError("target points must be a finite (M, 3) array [m]")
    return p


def sphere_ports(center: ArrayLike, radius: float, max_angle: float, n_ring: int = 6,
                 n_rings: int = 4, up: ArrayLike = (0.0, 0.0, 1.0)
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Candidate ports on a spherical cap of the body surface: ``center`` (3,) the sphere's
    centre [m], ``radius`` [m], from the top (``up``) out to ``max_angle`` [rad] from it, on
    ``n_rings`` rings of ``n_ring`` ports (plus the top). Returns points (K, 3) and outward
    normals (K, 3)."""
    c = np.asarray(center, dtype=float)
    z = np.asarray(up, dtype=float) / np.linalg.norm(up)
    x = np.cross(z, [0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    normals = [z]
    for k in range(1, n_rings + 1):
        a = max_angle * k / n_rings
        for j in range(n_ring):
            phi = 2 * math.pi * j / n_ring
            normals.append(math.cos(a) * z + math.sin(a) * (math.cos(phi) * x
                                                            + math.sin(phi) * y))
    nrm = np.array(normals)
    return c + radius * nrm, nrm


# ---------------------------------------------------------------- per-worker sample set
@dataclass(frozen=True)
class _Spec:
    token: str
    frame: int
    n_samples: int
    sampler: str
    seed: int
    chunk: int
    radius: float
    min_dexterity: float
    sigma: bool
    max_entry: float = math.radians(60.0)  # the largest entry angle [rad]
    length_scale: float = 1.0  # L [m] of σ_min's normalized Jacobian


_CACHE: dict[str, Any] = {}


def _sample_set(robot: Robot, spec: _Spec):
    """The RCM arm's sampled tip positions, approach axes, σ_min, margins (in the frame L
    that carries the RCM arm), each sample's half (True: half b, :func:`half_split` of its
    block) and a k-d tree of the positions: built once per worker."""
    hit = _CACHE.get(spec.token)
    if hit is not None:
        return hit
    from scipy.spatial import cKDTree

    arm = robot.arm
    assert arm is not None
    idx = tuple(arm.spherical)
    q0 = neutral_q(robot)
    L = robot.parent_frame(arm.car_frame)
    fm = compiled_model(robot)
    X_L = robot.pose(q0, L)  # the Cartesian set-up does not change the RCM arm in L
    Li = np.linalg.inv(X_L)
    approach = _approach_axis(robot, spec.frame)
    pos, app, sig, mar, half = [], [], [], [], []
    for b in range(-(-spec.n_samples // (1 << 20))):
        nb = min(1 << 20, spec.n_samples - b * (1 << 20))
        half.append(np.arange(nb) >= half_split(nb))
        for Q in sample_block(robot, idx, q0, spec.sampler, spec.seed, b, nb, spec.chunk):
            X = fm.fk_batch(Q, spec.frame, threads=1)
            pos.append(X[:, :3, 3] @ Li[:3, :3].T + Li[:3, 3])
            app.append((X[:, :3, :3] @ approach) @ Li[:3, :3].T)
            mar.append(limit_margin(robot, Q, idx))
            sig.append(sigma_min(robot, Q, spec.frame, idx, spec.length_scale) if spec.sigma
                       else np.zeros(len(Q)))
    P = np.concatenate(pos)
    out = (X_L, P, np.concatenate(app), np.concatenate(sig), np.concatenate(mar),
           np.concatenate(half), cKDTree(P))
    _CACHE.clear()  # one study at a time per worker
    _CACHE[spec.token] = out
    return out


def _score_port(robot: Robot, spec: _Spec, targets: NDArray[np.float64], port, normal, base
                ) -> dict[str, float]:
    s = port_setup(robot, port, normal, base=base)
    row: dict[str, float] = {"feasible": float(s.feasible), "rcm_error": s.rcm_error,
                             "direction_error": s.direction_error, "setup_margin": s.margin}
    X_L0, P, A, S, M, H, tree = _sample_set(robot, spec)
    L = robot.parent_frame(robot.arm.car_frame)  # type: ignore[union-attr]
    X_PL = s.base @ robot.pose(s.q, L)  # the RCM arm's frame in the patient frame
    Ri, ti = X_PL[:3, :3].T, -X_PL[:3, :3].T @ X_PL[:3, 3]
    tL = targets @ Ri.T + ti
    nb = tree.query_ball_point(tL, spec.radius, return_sorted=False)
    lens = np.fromiter((len(v) for v in nb), dtype=np.int64, count=len(nb))
    m = len(targets)
    reached = lens > 0
    dex = np.zeros(m)
    best_sig = np.zeros(m)
    best_mar = np.zeros(m)
    if reached.any():
        who = np.repeat(np.arange(m), lens)
        ids = np.concatenate([np.asarray(v, dtype=np.int64) for v in nb if len(v)])
        d = A[ids] @ X_PL[:3, :3].T  # approach axes in the patient frame
        cell = direction_cell(d)
        key = np.unique(who * N_CELLS + cell)
        dex = np.bincount(key // N_CELLS, minlength=m) / N_CELLS
        best_sig = np.full(m, -np.inf)
        np.maximum.at(best_sig, who, S[ids])
        best_mar = np.full(m, -np.inf)
        np.maximum.at(best_mar, who, M[ids])
        best_sig[~reached] = 0.0
        best_mar[~reached] = 0.0
        best_mar = np.minimum(best_mar, s.margin)
    # the entry direction: a target counts through this port only if it lies on the inward
    # side, within max_entry of the inward normal (the angle between the insertion axis,
    # port -> target, and -normal); a port with none is infeasible (a flipped normal, an
    # entry along the skin)
    v = targets - np.asarray(port, dtype=float)
    dist = np.linalg.norm(v, axis=1)
    n_out = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_in = np.where(dist > 0, -(v @ n_out) / np.where(dist > 0, dist, 1.0), 1.0)
    entry = np.arccos(np.clip(cos_in, -1.0, 1.0))
    inward = entry <= spec.max_entry
    feasible = bool(s.feasible) and bool(inward.any())
    row["feasible"] = float(feasible)
    covered = reached & (dex >= spec.min_dexterity - 1e-12) & feasible & inward
    ok = reached & feasible & inward
    # a convergence estimate: the coverage of each half of the sample (each block's first
    # half and the rest: independent draws of the same sampler; sampling.convergence)
    halves = []
    for h in range(2):
        cov_h = 0.0
        if reached.any() and feasible:
            sel = H[ids] if h else ~H[ids]
            key_h = np.unique(who[sel] * N_CELLS + cell[sel])
            dex_h = np.bincount(key_h // N_CELLS, minlength=m) / N_CELLS
            reach_h = np.bincount(who[sel], minlength=m) > 0
            cov_h = float((reach_h & (dex_h >= spec.min_dexterity - 1e-12) & inward).mean())
        halves.append(cov_h)
    est = convergence(float(covered.mean()), halves[0], halves[1])
    row.update({
        "coverage_gain": est["gain"],
        "coverage_spread": est["spread"],
        "inward": float(inward.mean()),
        "entry_angle": float(entry[covered].max()) if covered.any() else math.pi,
        "coverage": float(covered.mean()),
        "reach": float(ok.mean()),
        "mean_dexterity": float(dex[ok].mean()) if ok.any() else 0.0,
        "worst_sigma_min": float(best_sig[covered].min()) if covered.any() else 0.0,
        "margin": float(best_mar[covered].min()) if covered.any() else 0.0,
        "depth": float(dist[covered].max()) if covered.any() else 0.0,
    })
    return row


def _ports_chunk(shared, task: tuple[int, int]) -> list[dict[str, float]]:
    robot, spec, targets, P, N, B = shared
    a, b = task
    return [_score_port(robot, spec, targets, P[k], N[k], B) for k in range(a, b)]


# ---------------------------------------------------------------- the study
COLUMNS = ("port", "x", "y", "z", "nx", "ny", "nz", "feasible", "rcm_error",
           "direction_error", "setup_margin", "inward", "entry_angle", "coverage", "reach",
           "coverage_gain", "coverage_spread", "mean_dexterity", "worst_sigma_min", "margin",
           "depth", "length_scale", "rank")


@dataclass
class PortStudy:
    """The scores of the candidate ports: ``table`` maps each of :data:`COLUMNS` to an array
    (K,) in port order (``rank`` 0 is the best port); ``targets`` (M, 3) and ``ports``,
    ``normals`` (K, 3) [m], patient frame; ``meta`` the study's parameters."""

    table: dict[str, NDArray[np.float64]]
    targets: NDArray[np.float64]
    ports: NDArray[np.float64]
    normals: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def order(self) -> NDArray[np.int64]:
        """Port indices, best first."""
        return np.argsort(self.table["rank"], kind="stable")

    @property
    def best(self) -> int:
        return int(self.order[0])

    def rows(self) -> list[dict[str, float]]:
        """The table as rows, best port first."""
        return [{k: float(self.table[k][i]) for k in COLUMNS} for i in self.order]

    def equal(self, other: PortStudy) -> bool:
        """The same table, bit for bit, in every column."""
        return all(np.array_equal(self.table[k], other.table[k]) for k in COLUMNS)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the study as a Zarr store (a folder), whole or not at all."""
        arrays = {k: np.asarray(v, dtype=float) for k, v in self.table.items()}
        arrays.update({"targets": self.targets, "ports": self.ports, "normals": self.normals})
        return write_store(path, arrays, self.meta)

    def __repr__(self) -> str:
        b = self.best
        return (f"PortStudy(ports={len(self.ports)}, targets={len(self.targets)}, best=port "
                f"{b}, coverage={self.table['coverage'][b]:.3f})")


def load_ports(path: str | os.PathLike) -> PortStudy:
    """A study saved by :meth:`PortStudy.save` (or ``rcmarm ports --out``)."""
    arrays, attrs = read_store(path)
    if attrs.get("kind") != "ports":
        raise StudyError(f"{path} is not a port-study store (kind {attrs.get('kind')!r})")
    try:
        table = {k: arrays[k] for k in COLUMNS}
        return PortStudy(table, arrays["targets"], arrays["ports"], arrays["normals"], attrs)
    except KeyError as e:
        raise StudyError(f"{path}: the port-study store lacks the array {e}") from None


def _rank(t: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
    """Feasible first (a set-up, and targets within the entry cone), then coverage (to 1 %:
    finer differences are sampling noise), then the worst entry angle (to 1 degree: the more
    nearly along the normal, the better), then the joint-limit margin, then the worst σ_min,
    then the port index."""
    cov = np.round(t["coverage"] * 100.0)
    ent = np.round(np.degrees(t["entry_angle"]))
    order = np.lexsort((t["port"], -t["worst_sigma_min"], -t["margin"], ent, -cov,
                        -t["feasible"]))
    rank = np.empty(len(order))
    rank[order] = np.arange(len(order))
    return rank


def ports(robot: Robot, target_region: Box | Ellipsoid | ArrayLike, candidate_ports: ArrayLike,
          normals: ArrayLike, *, base: ArrayLike | None = None, n_targets: int = 1000,
          radius: float = 0.005, min_dexterity: float = 2 / N_CELLS, n_samples: int = 1 << 19,
          sampler: str = "sobol", seed: int = 0, sigma: bool = True, frame: str | int | None = None,
          max_entry_angle: float = math.radians(60.0), length_scale: float | None = None,
          ports_per_task: int = 8, scheduler: str | None = None, workers: int | None = None,
          progress: bool | None = None, timeout: float = 60.0,
          store: str | os.PathLike | None = None, chunk: int = CHUNK) -> PortStudy:
    """Score and rank candidate ports for a target region.

    Args:
        robot: an arm with an arm description (with or without Cartesian joints).
        target_region: target points (M, 3) [m], or a :class:`Box` / :class:`Ellipsoid`
            (``n_targets`` points of it), patient frame.
        candidate_ports: (K, 3) incision points [m]; normals: (K, 3) the body surface's
            outward normals there (any length); patient frame.
        base: the robot base's pose (4, 4) in the patient frame (default: the same frame).
        radius: a target is reached where a sampled tip falls within this distance [m].
        min_dexterity: the share of the sphere of approach directions (of 54 cells) a point
            needs to count as covered.
        n_samples, sampler, seed: the RCM arm's sample (the dexterity estimate grows with it).
        sigma: compute σ_min (else ``worst_sigma_min`` is 0), of the normalized Jacobian
            (rows [v / L; ω], a prismatic column times L: dimensionless).
        length_scale: L [m] (default: the insertion joint's travel,
            :func:`~rcmarm.study.sampling.default_length_scale`); recorded in ``meta``.
        max_entry_angle: the largest angle [rad] between the insertion axis (port -> target)
            and the inward normal for a target to count through a port (default 60°); a
            port with no target within it is infeasible (a flipped normal: every target
            behind it).
        ports_per_task: ports per Dask task. scheduler, workers, progress, timeout: see
            :func:`rcmarm.cluster.run_tasks`. store: a Zarr folder to write.
    """
    if robot.arm is None:
        raise StudyError("a port study needs an arm description")
    if sampler not in SAMPLERS:
        raise StudyError(f"unknown sampler {sampler!r}; valid: {', '.join(SAMPLERS)}")
    targets = region_points(target_region, n_targets, seed)
    P = np.asarray(candidate_ports, dtype=float)
    N = np.asarray(normals, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 1 or not np.all(np.isfinite(P)):
        raise StudyError("candidate ports must be a finite (K, 3) array [m]")
    if N.shape != P.shape or not np.all(np.isfinite(N)) or \
            np.any(np.linalg.norm(N, axis=1) < 1e-12):
        raise StudyError("normals must be a finite (K, 3) array of non-zero vectors, one per "
                         "port")
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    for name, v in (("radius", radius), ("min_dexterity", min_dexterity)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise StudyError(f"{name} must be a finite number >= 0, got {v!r}")
    if radius <= 0:
        raise StudyError("radius must be > 0 [m]")
    if isinstance(max_entry_angle, bool) or not isinstance(max_entry_angle, (int, float)) \
            or not 0 < max_entry_angle <= math.pi / 2:
        raise StudyError(f"max_entry_angle must be in (0, pi/2] [rad], got {max_entry_angle!r}")
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) \
            or not 1 <= n_samples <= MAX_PORT_SAMPLES:
        raise StudyError(f"n_samples must be a whole number from 1 to 2^26, got "
                         f"{n_samples!r}")
    if len(P) > MAX_PORTS:
        raise StudyError(f"{len(P)} candidate ports, above {MAX_PORTS}")
    if int(ports_per_task) < 1:
        raise StudyError("ports_per_task must be >= 1")
    if store is not None:
        from ..outdir import check_folder

        check_folder(store, "ports-store", "study store")  # before any work
    f = tip_frame(robot, frame)
    L = check_length_scale(robot, length_scale)
    B = np.eye(4) if base is None else np.asarray(base, dtype=float)
    mh = model_hash(robot)
    token = (f"{mh}:{f}:{int(n_samples)}:{sampler}:{int(seed)}:{int(chunk)}:{bool(sigma)}:"
             f"{L!r}")
    spec = _Spec(token, f, int(n_samples), sampler, int(seed), int(chunk), float(radius),
                 float(min_dexterity), bool(sigma), float(max_entry_angle), L)
    K = len(P)
    k = int(ports_per_task)
    tasks = [(a, min(a + k, K)) for a in range(0, K, k)]
    rows: list[dict[str, float] | None] = [None] * K

    def on_result(i: int, r: list[dict[str, float]]) -> None:
        a, _ = tasks[i]
        for j, row in enumerate(r):
            rows[a + j] = row

    run_tasks(_ports_chunk, (robot, spec, targets, P, N, B), tasks, on_result,
              scheduler=scheduler, workers=workers, progress=progress, description="ports",
              timeout=timeout)
    table: dict[str, NDArray[np.float64]] = {}
    table["port"] = np.arange(K, dtype=float)
    for j, c in enumerate("xyz"):
        table[c] = P[:, j]
        table["n" + c] = N[:, j]
    for c in COLUMNS[7:-2]:
        table[c] = np.array([r[c] for r in rows if r is not None])
    table["length_scale"] = np.full(K, L)  # σ_min's L [m], in every row of every export
    table["rank"] = _rank(table)
    meta = {"kind": "ports", "model_hash": mh, "robot": robot.name,
            "frame": robot.frame_names[f], "n_samples": int(n_samples), "sampler": sampler,
            "seed": int(seed), "radius": float(radius), "min_dexterity": float(min_dexterity),
            "sigma": bool(sigma), "base": B.tolist(), "n_targets": len(targets),
            "max_entry_angle": float(max_entry_angle), "length_scale": L,
            "length_scale_rule": "insertion joint travel" if length_scale is None else "given",
            "dexterity": "sigma_min of the tip Jacobian [v / L; w], prismatic columns times L",
            "rcmarm_version": __version__, "units": "m, rad; sigma_min dimensionless",
            "frame_of_points": "patient"}
    study = PortStudy(table, targets, P, N, meta)
    if store is not None:
        study.save(store)
    return study


#: The most configurations sampled per port study (each port's set of samples is held in
#: memory: 2^26 of the bundled arm are ~5 GB).
MAX_PORT_SAMPLES = 1 << 26
#: The most candidate ports, and target points, of a study.
MAX_PORTS = 100_000
MAX_TARGETS = 1_000_000

#: The largest text file of rows (targets, ports, offsets) read [bytes].
MAX_ROWS_BYTES = 64 << 20


def read_rows(path: str | os.PathLike, width: int, what: str) -> NDArray[np.float64]:
    """Rows of ``width`` finite numbers from a text file (commas or blanks between them, ``#``
    comments, blank lines skipped): (N, width). A bad line is a :class:`StudyError` naming
    the file, the line and ``what`` a row is."""
    from ..arm_io import read_text_limited

    rows: list[list[float]] = []
    text = read_text_limited(path, "rows file", MAX_ROWS_BYTES, StudyError)
    for k, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        try:
            v = [float(x) for x in line.split()]
        except ValueError:
            raise StudyError(f"{path}:{k}: {what}") from None
        if len(v) != width or not all(math.isfinite(x) for x in v):
            raise StudyError(f"{path}:{k}: {what}, got {len(v)} value(s)"
                             if len(v) != width else f"{path}:{k}: {what} (finite)")
        rows.append(v)
    if not rows:
        raise StudyError(f"{path}: no rows")
    return np.array(rows)


def ports_from_file(path: str | os.PathLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Candidate ports from a text file: one port a line, ``x y z nx ny nz`` (commas or
    blanks; ``#`` comments)."""
    a = read_rows(path, 6, "a port is six numbers x y z nx ny nz")
    return a[:, :3], a[:, 3:]

