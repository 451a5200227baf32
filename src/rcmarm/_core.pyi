"""Type stub of ``rcmarm._core``, the compiled kinematics and control steps
(src/rcmarm/_core/, one C unit per concern: docs/architecture.md; the Python side is
rcmarm/kinematics/fast.py).

Typed here: ``Model``, ``StackStep`` and the module functions of ``module_methods``. Any other
name of the extension (types being added to the C units) types as ``Any`` through the module
``__getattr__`` below.
"""

from collections.abc import Sequence
from typing import Any, Literal, SupportsIndex

import numpy as np
from numpy.typing import ArrayLike, NDArray

class Model:
    """The kinematic model in C: KinematicTree arrays and the joint coupling.

    Frames are indices (``read_frame``: anything with ``__index__`` in ``[0, n_frames)``,
    else FrameNotFoundError). ``q`` is any sequence of ``n`` numbers.
    """

    def __init__(
        self,
        parent: ArrayLike,
        jtype: ArrayLike,
        X0: ArrayLike,
        axis: ArrayLike,
        qidx: ArrayLike,
        source: ArrayLike,
        multiplier: ArrayLike,
        offset: ArrayLike,
        joint_names: tuple[str, ...],
        frame_names: tuple[str, ...],
        A: ArrayLike | None = None,
    ) -> None:
        """``source`` −1 marks a URDF joint driven by several actuated joints: its row of
        ``A`` (n_urdf, n), then required, gives the terms."""
    @property
    def n(self) -> int:
        """Number of actuated joints."""
    @property
    def n_frames(self) -> int:
        """Number of frames."""
    def pose(self, q: ArrayLike, frame: SupportsIndex, /) -> NDArray[np.float64]:
        """(4, 4) pose of the frame in the base frame."""
    def fk_all(self, q: ArrayLike, /) -> NDArray[np.float64]:
        """(n_frames, 4, 4) poses of every frame."""
    def poses(self, q: ArrayLike, frames: Sequence[SupportsIndex], /) -> NDArray[np.float64]:
        """(len(frames), 4, 4)."""
    def jacobian(
        self, q: ArrayLike, frame: SupportsIndex, point: ArrayLike | None, /
    ) -> NDArray[np.float64]:
        """(6, n) coupled geometric Jacobian, rows [v; w]; point None or 3 coordinates in the
        frame."""
    def fk_rows(
        self, Q: NDArray[np.float64], frames: Sequence[SupportsIndex], out: NDArray[np.float64], /
    ) -> None:
        """Poses (N, len(frames), 4, 4) of the rows of Q (aligned float64, any strides) into
        out (writable, C-contiguous float64); one thread, releases the GIL."""
    def jacobian_rows(
        self, Q: NDArray[np.float64], frame: SupportsIndex, out: NDArray[np.float64], /
    ) -> None:
        """Jacobians (N, 6, n) of the frame's origin into out; one thread, releases the GIL."""
    def fold_rows(
        self,
        Q: NDArray[np.float64] | None,
        U: NDArray[np.float64],
        frame: SupportsIndex,
        origin: tuple[float, float, float],
        inv_res: float,
        shape: tuple[int, int, int],
        approach: tuple[float, float, float],
        edge: float,
        bounded: Sequence[int],
        grid: NDArray[np.int64],
        sigma: NDArray[np.float64]
        | tuple[Sequence[int], Sequence[float], Sequence[float]]
        | None,
        sampled: tuple[Sequence[int], Sequence[float], Sequence[float], Sequence[float]]
        | None = None,
        /,
    ) -> int:
        """The workspace study's fold (rcmarm/study/workspace.py): the FK of ``frame`` for the
        rows of Q (or, Q None, of ``q_fixed`` with ``Q[:, cols] = lo + U span``, ``sampled =
        (cols, lo, span, q_fixed)``) folded into ``grid`` (nvox, 4) int64 records [count,
        cells bit mask, margin, sigma_min (float64 bits)]: voxel ``floor((p - origin) *
        inv_res)`` of the grid ``shape``, direction cell of ``R approach`` (cube map, edges at
        ``edge``), margin ``min(u, 1 - u)`` over the ``bounded`` columns of U; ``sigma``: the
        per-sample σ_min (N,), or ``(cols, w_lin, w_ang)``: the Jacobian columns (joint
        indices) whose σ_min the kernel computes (one-sided Jacobi), column k's linear rows
        times ``w_lin[k]`` and angular rows times ``w_ang[k]`` (the normalized Jacobian of
        ``rcmarm.study.sampling.jacobian_weights``), or None. Returns the samples outside the
        grid; one thread, releases the GIL."""

#: Thresholds the numpy reference shares: so3_small_angle, so3_near_pi, tiny, parallel.
CONSTANTS: dict[str, float]
LIMIT_TOL: float
RATE_TOL: float
STEP_STATUSES: tuple[str, str, str, str]

#: The compiled task types: name (``Task.compile``'s first item) -> type code.
TASK_TYPES: dict[str, int]

class StackStep:
    """A control step over a table of levels of built-in task types, with one of two solver
    rows: ``sns`` (task priority: rcmarm.control.compiled.compile_stack builds it) or ``dls``
    (resolved rates: one ``rates`` task, the mode's Jacobian columns and twist, solved by damped
    least squares as ResolvedRates._step_reference; ResolvedRates._build_stepper builds it)."""

    def __init__(self, model: Model, spec: dict[str, Any], /) -> None:
        """``spec`` (rcmarm.control.compiled.step_spec), a dict of plain values; a missing or
        an unknown key is a ValueError naming it:

        - ``lower``, ``upper``, ``velocity``: (n,) the joint limits [rad, m, rad/s, m/s];
        - ``dt``, ``v_max``, ``w_max``, ``p_eps``, ``theta_eps``, ``n_t``, ``n_r``,
          ``scale_tol``: the controller's parameters (ResolvedRatesParams; SCALE_TOL);
        - ``min_depth`` [m], ``insertion`` (the joint, -1: no depth bound),
          ``insertion_frame``, ``depth_frame``, ``insertion_axis`` (3,): the depth bound;
        - ``eef``, ``rcm``: frame indices; ``has_rcm``: the stack holds an rcm task;
          ``sigma_rcond``: sigma_min's rank threshold;
        - ``solver``: ``{"algorithm": "sns", "sigma0", "lambda_max", "rcond", "rcond_sat",
          "bound_tol", "move_tol", "s_gap"}`` (SaturationInNullSpace.compile) or
          ``{"algorithm": "dls", "sigma0", "lambda_max"}``;
        - ``tasks``: a tuple of ``{"type": TASK_TYPES code, "floats", "ints"
          (Task.compile), "name", "type_name", "tracks" (follows the target), "kind" (0
          equality, 1 bound, 2 prioritized inequality)}`` in stack order (the dls row: exactly
          one ``rates`` task, floats the Cartesian frame's roll axis (3), ints (0: a 6-D pose,
          1: cartesian5; the mode's frame; the Cartesian frame; the mode's joints...));
        - ``hard``: None or ``{"type", "floats", "ints"}`` of JointLimits(), intersected with
          the stack's bounds.
        """
    @property
    def restarts(self) -> int:
        """New runs started by the external-change watch."""
    def step(self, q: ArrayLike, X_ref: ArrayLike, feedforward: ArrayLike | None = None, /
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int,
                        float, float, float, float, float, tuple[str, ...],
                        tuple[tuple[str, str, float, float, int, float, float], ...]]:
        """One control step, as plain values: ``(q_next, qd, twist, status, position_error,
        orientation_error, sigma_min, damping, scale, blocked, reports)``, status an index of
        STEP_STATUSES, blocked the joint names, a report ``(name, type, residual, scale, rank,
        sigma_min, damping)`` (TaskReport's fields; none with the dls row, whose twist and
        errors are the mode's). rcmarm.control.compiled.step_result wraps them.
        ``feedforward`` the target's twist (6,) [v; w] added to the tasks that follow it."""
    def set_state(self, k: int, state: ArrayLike | None, /) -> None:
        """Task k's run state (the rcm task's incision point (3,); None: taken at the next
        step)."""
    def get_state(self, k: int, /) -> NDArray[np.float64] | None:
        """Task k's state now, or None."""
    def set_obstacles(self, k: int, A: ArrayLike, B: ArrayLike, radii: ArrayLike, /) -> None:
        """The other arms' capsules arm_avoidance task k avoids from the next step on: their
        segments A, B (p, 3) and radii (p,) [m], in this arm's base frame."""
    def set_mesh(self, k: int, tree: MeshTree, /) -> None:
        """The mesh (base frame) of mesh_rows task k: the step computes its rows for each body
        capsule (as MeshTree.rows)."""
    def watch(self, periods: float, slack: float, tasks: Sequence[int], /) -> None:
        """The external-change watch: a joint that moved more than periods * dt * its velocity
        limit + slack since the last step starts a new run (tasks take their state again)."""
    def begin(self, q0: ArrayLike, /) -> None:
        """A run starts at q0."""
    def hold(self, joints: Sequence[int], /) -> None:
        """Actuated joints never driven (rate exactly 0)."""

class MeshTree:
    """A tree of bounding spheres, boxes and slabs over triangles, for the signed rows of segments
    (rcmarm.geometry.mesh_distance.TriangleMesh.segment_rows)."""

    def __init__(self, P: ArrayLike, normals: ArrayLike, closed: bool = False) -> None:
        """P (T, 3, 3) the triangles [m]; normals (T, 21): each one's face normal, its edges'
        pseudo-normals (edge k opposite corner k) and its corners' pseudo-normals; closed:
        they bound a region."""
    def rows(self, a: ArrayLike, b: ArrayLike, cutoff: float, band: float, max_rows: int,
             hint: int = -1, far: float = ..., /) -> NDArray[np.float64]:
        """(m, 7): the rows (d [m], witness (3,), direction (3,)) of segment [a, b]: the signed
        nearest first; outside and below cutoff [m], the other parts within band [m] of it,
        at most max_rows (1..32) in all. hint: a position in the tree's order where the
        search starts (the compiled step's: the last nearest); the rows do not depend on it.
        far [m] (default inf): a closed mesh whose bounding box or sphere is farther gives
        one row, that bound (outside), without a search."""
    @property
    def nodes(self) -> NDArray[np.float64]:
        """(N, 15): each node's sphere (centre, radius), box (lo, hi) and slab (unit normal,
        half thickness along it, radius about the centre across it); a copy."""
    @property
    def kids(self) -> NDArray[np.int32]:
        """(N, 4): left, right, start, count (a leaf: count > 0); a copy."""
    @property
    def order(self) -> NDArray[np.int32]:
        """(T,): the triangles' indices in the tree's order."""
    @property
    def height(self) -> int:
        """The tree's height (the root: 0)."""
    @property
    def closed(self) -> bool:
        """The triangles bound a region."""

def set_errors(
    configuration_error: type[BaseException],
    frame_not_found_error: type[BaseException],
    control_error: type[BaseException],
    /,
) -> None:
    """The exception classes the kernels raise."""

def _set_simd(use_avx2: object, /) -> bool:
    """Choose the batch kernels; returns the resulting choice (AVX2 only where the CPU has
    it and the environment variable RCMARM_SIMD is not ``baseline``)."""

def simd() -> Literal["avx2+fma", "baseline"]:
    """The batch kernels in use (capped by the environment variable RCMARM_SIMD=baseline)."""

def _sincos(x: ArrayLike, /) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(sin x, cos x) with the FK's kernel, x 1-D (tests)."""

def _dls(
    J: ArrayLike, t: ArrayLike, sigma0: float, lambda_max: float, /
) -> tuple[NDArray[np.float64], float, float]:
    """(qd, sigma_min, lambda): the step's DLS solve (tests)."""

def _ineq(
    A: ArrayLike, lo: ArrayLike, N: ArrayLike, qd_prev: ArrayLike, qd_des: ArrayLike,
    lb: ArrayLike, ub: ArrayLike, /
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(qd, bind): a level of prioritized inequalities A qd >= lo solved together below levels
    with rates qd_prev and null-space basis N (n, c), within lb <= qd <= ub: the rates closest
    to qd_des, and the rows that bind (priority/inequality.py inequality_level; tests)."""

def _svd_full(
    B: ArrayLike, /
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(sig, Ut, W): the task-priority step's SVD, B = Ut.T diag(sig) W[:, :p].T (tests)."""

def __getattr__(name: str) -> Any: ...
