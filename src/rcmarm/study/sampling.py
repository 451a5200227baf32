"""What the studies share: reproducible blocks of joint samples, the approach-direction
cells, the per-sample dexterity numbers and the model's content hash.

Samples come in **blocks** of ``block`` configurations (a power of two, default 2**20). Block
``b`` of a study with seed ``s`` is

- ``sobol``: the first ``block`` points of a Sobol sequence scrambled with seed ``[s, b]``
  (``scipy.stats.qmc.Sobol``; independent scrambles are the usual randomized-QMC replicates,
  and a block never needs the O(n) ``fast_forward`` of one long sequence), or
- ``random``: ``numpy.random.default_rng([s, b]).random``,

mapped to the joint limits (an unbounded joint to [−π, π]). A block is drawn ``chunk`` rows
at a time, so memory stays bounded, and it depends on ``(seed, b)`` only: the same seeds give
the same samples on any worker.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator, Sequence

import numpy as np
from numpy.typing import NDArray

from ..exceptions import StudyError
from ..kinematics.fast import CHUNK, compiled_model
from ..kinematics.fast import model_hash as model_hash
from ..robot import Robot

__all__ = ["SAMPLERS", "JOINT_SETS", "BLOCK", "sample_block", "joint_indices", "sample_bounds",
           "direction_cells", "direction_cell", "N_CELLS", "popcount", "model_hash",
           "limit_margin", "sigma_min", "tip_frame", "inward_axis", "default_length_scale",
           "check_length_scale", "jacobian_weights", "half_split", "convergence",
           "sample_block_u", "sample_block_unit", "margin_from_unit"]

SAMPLERS = ("sobol", "random")
#: The named joint sets a study samples (:func:`joint_indices`; else a list of joint names).
JOINT_SETS = ("rcm", "all")
#: Configurations per block (one task of a study): 2**20.
BLOCK = 1 << 20
#: Approach-direction cells: the 54 cells of an equal-angle cube map (6 faces of 3 x 3; the
#: solid angles of the cells differ by at most 1.6x), so that one voxel's set of cells is one
#: uint64 bit mask and a direction's cell costs a few vector operations.
N_CELLS = 54
_K = 3  # cells per face edge


_EDGE = math.tan(math.pi / 12)  # the 3 x 3 cells of a face: edges at atan(u) = -15, +15 deg


def direction_cell(d: NDArray[np.float64]) -> NDArray[np.int64]:
    """The cell (0..53) of each direction ``d`` (c, 3) (any length > 0): the cube face of its
    largest component (+x, -x, +y, -y, +z, -z -> faces 0..5), then the 3 x 3 grid of equal
    angles ``atan(u / |major|)`` (edges at ±15°) over the face's two other axes (in x, y, z
    order). Comparisons only (no trigonometry): it runs on every sample of a study."""
    d = np.asarray(d, dtype=float)
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)
    is_z = ~is_x & ~is_y
    major = np.where(is_x, ax, np.where(is_y, ay, az))
    sign_neg = np.where(is_x, x, np.where(is_y, y, z)) < 0
    face = np.where(is_x, 0, np.where(is_y, 2, 4)) + sign_neg
    u = np.where(is_x, y, x)
    v = np.where(is_z, y, z)
    t = _EDGE * major
    iu = (u > -t).astype(np.int64) + (u > t)
    iv = (v > -t).astype(np.int64) + (v > t)
    return (face * _K + iu) * _K + iv


def direction_cells() -> NDArray[np.float64]:
    """The cells' central directions (54, 3), unit vectors, in cell order."""
    out = np.empty((N_CELLS, 3))
    centres = np.tan((np.arange(_K) + 0.5) / _K * (np.pi / 2) - np.pi / 4)
    for face in range(6):
        axis, neg = divmod(face, 2)
        o = [i for i in range(3) if i != axis]
        for iu in range(_K):
            for iv in range(_K):
                v = np.zeros(3)
                v[axis] = -1.0 if neg else 1.0
                v[o[0]], v[o[1]] = centres[iu], centres[iv]
                out[(face * _K + iu) * _K + iv] = v / np.linalg.norm(v)
    return out


_POP8 = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)


def popcount(bits: NDArray[np.uint64]) -> NDArray[np.int64]:
    """Set bits of each uint64 (the number of direction cells of a voxel)."""
    b = np.ascontiguousarray(bits, dtype=np.uint64)
    return _POP8[b.view(np.uint8).reshape(*b.shape, 8)].sum(axis=-1, dtype=np.int64)


def tip_frame(robot: Robot, frame: str | int | None = None) -> int:
    """The frame a study follows: ``frame``, else the arm's tip, else its end effector."""
    if frame is not None:
        return robot.frame_id(frame)
    arm = _arm(robot)
    return arm.tip_frame if arm.tip_frame is not None else arm.eef_frame


def _arm(robot: Robot):
    if robot.arm is None:
        raise StudyError("a study needs an arm description (load the robot from its arm TOML)")
    return robot.arm


def joint_indices(robot: Robot, joints: str | Sequence[str]) -> tuple[int, ...]:
    """The sampled joints: ``"rcm"`` (the RCM arm: roll, pitch, insertion, instrument roll and
    wrist), ``"all"`` (those and the Cartesian joints) or a list of joint names."""
    arm = _arm(robot)
    if joints == "rcm":
        idx = tuple(arm.spherical)
    elif joints == "all":
        idx = tuple(arm.driven)
    elif isinstance(joints, str):
        raise StudyError(f"joints must be 'rcm', 'all' or a list of joint names, got "
                         f"{joints!r}")
    else:
        idx = tuple(robot.actuated_joint_names.index(j) if j in robot.actuated_joint_names
                    else _unknown(robot, j) for j in joints)
        if len(set(idx)) != len(idx) or not idx:
            raise StudyError("joints must name each joint once, and at least one")
    return idx


def _unknown(robot: Robot, j: str) -> int:
    raise StudyError(f"unknown joint {j!r}; actuated joints: "
                     f"{', '.join(robot.actuated_joint_names)}")


def sample_bounds(robot: Robot, idx: Sequence[int]) -> tuple[NDArray[np.float64],
                                                              NDArray[np.float64]]:
    """Lower and upper bounds of the sampled joints (an unbounded joint: [−π, π])."""
    lo = np.array([robot.lower[i] for i in idx], dtype=float)
    hi = np.array([robot.upper[i] for i in idx], dtype=float)
    lo = np.where(np.isfinite(lo), lo, -math.pi)
    hi = np.where(np.isfinite(hi), hi, math.pi)
    return lo, hi


def sample_block(robot: Robot, idx: Sequence[int], q_fixed: NDArray[np.float64], sampler: str,
                 seed: int, block: int, n: int, chunk: int = CHUNK
                 ) -> Iterator[NDArray[np.float64]]:
    """The first ``n`` configurations (≤ the block size) of block ``block``, ``chunk`` rows
    at a time: (c, robot.n) arrays, the sampled joints ``idx`` within their bounds and the
    others at ``q_fixed``."""
    for Q, _ in sample_block_u(robot, idx, q_fixed, sampler, seed, block, n, chunk):
        yield Q


def sample_block_unit(robot: Robot, idx: Sequence[int], sampler: str, seed: int, block: int,
                      n: int, chunk: int = CHUNK) -> Iterator[NDArray[np.float64]]:
    """The unit-cube samples U (c, len(idx)) of :func:`sample_block_u`, without making Q
    (the compiled workspace fold makes the configurations from U itself)."""
    if sampler not in SAMPLERS:
        raise StudyError(f"unknown sampler {sampler!r}; valid: {', '.join(SAMPLERS)}")
    d = len(idx)
    if sampler == "sobol":
        from scipy.stats import qmc

        gen = qmc.Sobol(d, scramble=True, seed=np.random.default_rng([seed, block]))
    else:
        rng = np.random.default_rng([seed, block])
    for s in range(0, n, chunk):
        c = min(chunk, n - s)
        if sampler == "sobol":
            with warnings.catch_warnings():  # balance of a non-power-of-two tail
                warnings.simplefilter("ignore", UserWarning)
                yield gen.random(c)
        else:
            yield rng.random((c, d))


def sample_block_u(robot: Robot, idx: Sequence[int], q_fixed: NDArray[np.float64],
                   sampler: str, seed: int, block: int, n: int, chunk: int = CHUNK
                   ) -> Iterator[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """As :func:`sample_block`, with the unit-cube sample U (c, len(idx)) each Q is made of
    (``Q[:, idx] = lo + U (hi - lo)``)."""
    lo, hi = sample_bounds(robot, idx)
    span = hi - lo
    cols = list(idx)
    # a contiguous run of joints is assigned as a slice (much cheaper than a fancy index)
    where: slice | list[int] = (slice(cols[0], cols[-1] + 1)
                                if cols == list(range(cols[0], cols[-1] + 1)) else cols)
    for u in sample_block_unit(robot, idx, sampler, seed, block, n, chunk):
        Q = np.empty((u.shape[0], robot.n))
        Q[:] = q_fixed
        Q[:, where] = lo + u * span
        yield Q, u


def margin_from_unit(robot: Robot, U: NDArray[np.float64], idx: Sequence[int]
                     ) -> NDArray[np.float64]:
    """:func:`limit_margin` of sampled configurations from their unit sample U: the same
    numbers (``(q - lo) / (hi - lo)`` is U), without indexing Q."""
    bounded = [k for k, i in enumerate(idx)
               if math.isfinite(robot.lower[i]) and math.isfinite(robot.upper[i])]
    if not bounded:
        return np.full(U.shape[0], 0.5)
    # column by column: a min over a short axis of many rows is slow in numpy
    out = np.minimum(U[:, bounded[0]], 1.0 - U[:, bounded[0]])
    for k in bounded[1:]:
        u = U[:, k]
        np.minimum(out, u, out=out)
        np.minimum(out, 1.0 - u, out=out)
    return out


def limit_margin(robot: Robot, Q: NDArray[np.float64], idx: Sequence[int]
                 ) -> NDArray[np.float64]:
    """The joint-limit margin (c,) of configurations Q over the joints ``idx``: the smallest
    distance to a limit as a fraction of the joint's range, 0 (at a limit) .. 0.5 (every
    joint mid-range). Unbounded joints have no margin to lose and are left out."""
    lo, hi = sample_bounds(robot, idx)
    bounded = np.array([math.isfinite(robot.lower[i]) and math.isfinite(robot.upper[i])
                        for i in idx])
    if not bounded.any():
        return np.full(Q.shape[0], 0.5)
    cols = [i for i, b in zip(idx, bounded, strict=True) if b]
    span = (hi - lo)[bounded]
    x = (Q[:, cols] - lo[bounded]) / span
    return np.minimum(x, 1.0 - x).min(axis=1)


def default_length_scale(robot: Robot) -> float:
    """The default characteristic length L [m] of the studies' dexterity (the unit of
    :func:`sigma_min`'s linear rows): the insertion joint's travel, ``upper - lower``, as the
    studies sample it (:func:`sample_bounds`: [-π, π] for a joint without limits), so defined
    for every RCM arm. It is the largest depth the instrument moves through the RCM, the
    lever arm of the roll and pitch joints' tip velocity (0.25 m on Arm V1.0, 0.24-0.30 m on
    the dVRK PSMs, 0.25 m on the ECM)."""
    arm = _arm(robot)
    lo, hi = sample_bounds(robot, [arm.insertion])
    L = float(hi[0] - lo[0])
    if not (math.isfinite(L) and L > 0):
        raise StudyError(f"the insertion joint has no travel ({lo[0]:g} .. {hi[0]:g}): give "
                         "length_scale (the characteristic length [m] of the dexterity)")
    return L


def check_length_scale(robot: Robot, length_scale: float | None) -> float:
    """``length_scale`` checked (a finite length > 0 [m]), or the default
    (:func:`default_length_scale`) when None."""
    if length_scale is None:
        return default_length_scale(robot)
    if isinstance(length_scale, bool) or not isinstance(length_scale, (int, float, np.floating)) \
            or not (math.isfinite(length_scale) and length_scale > 0):
        raise StudyError(f"length_scale must be a finite length > 0 [m], got {length_scale!r}")
    return float(length_scale)


def jacobian_weights(robot: Robot, idx: Sequence[int], length_scale: float
                     ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The weights that make the Jacobian over the joints ``idx`` dimensionless (the
    normalized Jacobian of Angeles' characteristic length): per column, the factor of its
    linear rows and of its angular rows. The linear rows [m/s] are divided by L and a
    prismatic joint's rate [m/s] is counted in L per second, so a revolute column is
    ``[v / L; ω]`` and a prismatic one ``[v; ω L]`` (ω is 0 there): 1/L and 1 for a revolute
    column, 1 and L for a prismatic one. Each entry is multiplied by one factor (no
    ``(1/L) L``), so a prismatic column's unit direction stays exact."""
    lin, ang = [], []
    for i in idx:
        pris = robot.joint_types[i] == "prismatic"
        lin.append(1.0 if pris else 1.0 / length_scale)
        ang.append(length_scale if pris else 1.0)
    return tuple(lin), tuple(ang)


def sigma_min(robot: Robot, Q: NDArray[np.float64], frame: int, idx: Sequence[int],
              length_scale: float) -> NDArray[np.float64]:
    """The smallest singular value (c,) of the frame's normalized Jacobian at the
    configurations Q: rows [v / L; ω], columns the joints ``idx``, a prismatic joint's column
    times L (:func:`jacobian_weights`; L = ``length_scale`` [m], by default
    :func:`default_length_scale`). Dimensionless, so the same whatever the unit of length (a model
    in mm with L in mm gives the same values, and the same rankings); 0 at a singularity.
    Invariant under a rotation of the base frame (the rows rotate by an orthogonal 6×6)."""
    J = compiled_model(robot).jacobian_batch(Q, frame, threads=1)[:, :, list(idx)]
    lin, ang = jacobian_weights(robot, idx, length_scale)
    J[:, :3, :] *= np.asarray(lin)
    J[:, 3:, :] *= np.asarray(ang)
    if J.shape[2] > 6:
        J = np.swapaxes(J, 1, 2)
    return np.asarray(np.linalg.svd(J, compute_uv=False)[:, -1], dtype=np.float64)


def half_split(n: int) -> int:
    """The samples of a block of ``n`` in its first half: ``n // 2`` (half a: the block's
    first ``n // 2`` samples, half b the rest). For Sobol blocks of 2^m samples each half is
    itself a scrambled (t, m-1, s)-net; for the random sampler both are independent draws."""
    return int(n) // 2


def convergence(value: float, half_a: float, half_b: float) -> dict[str, float]:
    """The convergence estimate of a sample statistic (a study's coverage, volume, mean
    dexterity) from its value over the whole sample and over each half
    (:func:`half_split`): ``gain`` = value - the halves' mean, what the last doubling of
    samples added (near 0 when converged), and ``spread`` = |half a - half b|, the sampling
    noise at half the samples. The port study and the workspace map both report it."""
    return {"gain": float(value) - 0.5 * (float(half_a) + float(half_b)),
            "spread": abs(float(half_a) - float(half_b))}


def inward_axis(robot: Robot) -> NDArray[np.float64]:
    """The instrument line's unit axis in the instrument frame, signed to point from the RCM
    into the body (toward the end effector at full insertion): the URDFs differ in the sign
    of the instrument-roll axis (the dVRK ECM's points out of the body)."""
    arm = _arm(robot)
    q = arm.home.copy()
    i = arm.insertion
    q[i] = robot.upper[i] if math.isfinite(robot.upper[i]) else q[i] + 0.1
    X = robot.fk(q)
    u = X[arm.instrument_frame, :3, :3] @ arm.instrument_axis
    depth = X[arm.eef_frame, :3, 3] - X[arm.rcm_frame, :3, 3]
    a = np.asarray(arm.instrument_axis, dtype=float)
    return -a if float(u @ depth) < 0 else a.copy()
