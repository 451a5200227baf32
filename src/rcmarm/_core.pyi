"""Type stub of ``rcmarm._core``, the compiled kinematics and resolved-rates kernels
(src/rcmarm/_core/, one C unit per concern: docs/architecture.md; the Python side is
rcmarm/kinematics/fast.py).

Typed here: ``Model``, ``Stepper`` and the module functions of ``module_methods``. Any other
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
        sigma: NDArray[np.float64] | None,
        sampled: tuple[Sequence[int], Sequence[float], Sequence[float], Sequence[float]]
        | None = None,
        /,
    ) -> int:
        """The workspace study's fold (rcmarm/study/workspace.py): the FK of ``frame`` for the
        rows of Q (or, Q None, of ``q_fixed`` with ``Q[:, cols] = lo + U span``, ``sampled =
        (cols, lo, span, q_fixed)``) folded into ``grid`` (nvox, 4) int64 records [count,
        cells bit mask, margin, sigma_min (float64 bits)]: voxel ``floor((p - origin) *
        inv_res)`` of the grid ``shape``, direction cell of ``R approach`` (cube map, edges at
        ``edge``), margin ``min(u, 1 - u)`` over the ``bounded`` columns of U, ``sigma`` (N,)
        or None. Returns the samples outside the grid; one thread, releases the GIL."""

class Stepper:
    """A resolved-rates step with the DLS solver, for one robot, mode and parameters."""

    def __init__(
        self,
        model: Model,
        kind: int,
        frame: int,
        joints: ArrayLike,
        lower: ArrayLike,
        upper: ArrayLike,
        velocity: ArrayLike,
        params: tuple[float, float, float, float, float, float, float, float, float, float],
        ins: int,
        ins_frame: int,
        wrist_frame: int,
        rcm_frame: int,
        car_frame: int,
        ins_axis: ArrayLike,
        car_axis: ArrayLike,
        /,
    ) -> None:
        """``params``: (dt, v_max, w_max, p_eps, theta_eps, n_t, n_r, sigma0, lambda_max,
        min_depth); ``ins`` -1 for no depth bound."""
    def step(
        self,
        q: ArrayLike,
        X_ref: ArrayLike,
        q_next: NDArray[np.float64] | None = None,
        qd: NDArray[np.float64] | None = None,
        twist: NDArray[np.float64] | None = None,
        feedforward: ArrayLike | None = None,
        /,
    ) -> tuple[
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.float64],
        int,
        float,
        float,
        float,
        float,
        float,
        tuple[str, ...],
    ]:
        """(q_next, qd, twist, status, position_error, orientation_error, sigma_min, damping,
        scale, blocked): status indexes STEP_STATUSES, blocked the joint names."""

#: Thresholds the numpy reference shares: so3_small_angle, so3_near_pi, tiny, parallel.
CONSTANTS: dict[str, float]
LIMIT_TOL: float
RATE_TOL: float
STEP_STATUSES: tuple[str, str, str, str]

#: The compiled task types: name (``Task.compile``'s first item) -> type code.
TASK_TYPES: dict[str, int]

class StackStep:
    """A task-priority step (sns) over a table of levels of built-in task types
    (rcmarm.control.compiled.compile_stack builds it)."""

    def __init__(
        self,
        model: Model,
        limits: tuple[ArrayLike, ArrayLike, ArrayLike],
        params: tuple[float, float, float, float, float, float, float, float],
        depth: tuple[float, int, int, int, ArrayLike],
        frames: tuple[int, int, bool, float],
        solver: tuple[float, ...],
        tasks: tuple[tuple[Any, ...], ...],
        hard: tuple[int, tuple[float, ...], tuple[int, ...]] | None,
        records: tuple[Any, ...],
        /,
    ) -> None: ...
    @property
    def restarts(self) -> int:
        """New runs started by the external-change watch."""
    def step(self, q: ArrayLike, X_ref: ArrayLike, feedforward: ArrayLike | None = None, /
             ) -> Any:
        """One control step: a StepResult (the records' class); ``feedforward`` the target's
        twist (6,) [v; w] added to the tasks that follow the target."""
    def set_state(self, k: int, state: ArrayLike | None, /) -> None:
        """Task k's run state (the rcm task's incision point (3,); None: taken at the next
        step)."""
    def get_state(self, k: int, /) -> NDArray[np.float64] | None:
        """Task k's state now, or None."""
    def set_obstacles(self, k: int, A: ArrayLike, B: ArrayLike, radii: ArrayLike, /) -> None:
        """The other arms' capsules arm_avoidance task k avoids from the next step on: their
        segments A, B (p, 3) and radii (p,) [m], in this arm's base frame."""
    def watch(self, periods: float, slack: float, tasks: Sequence[int], /) -> None:
        """The external-change watch: a joint that moved more than periods * dt * its velocity
        limit + slack since the last step starts a new run (tasks take their state again)."""
    def begin(self, q0: ArrayLike, /) -> None:
        """A run starts at q0."""
    def hold(self, joints: Sequence[int], /) -> None:
        """Actuated joints never driven (rate exactly 0)."""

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

def _svd_full(
    B: ArrayLike, /
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(sig, Ut, W): the task-priority step's SVD, B = Ut.T diag(sig) W[:, :p].T (tests)."""

def __getattr__(name: str) -> Any: ...
