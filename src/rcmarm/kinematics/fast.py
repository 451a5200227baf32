"""The fast path: rcmarm's compiled kinematics core (``rcmarm._core``) bound to a robot.

:class:`FastModel` is built from a kinematic tree and its coupling. :class:`rcmarm.Robot` builds
one on first use (:func:`compiled_model` returns it) and its ``fk``, ``pose``,
``jacobian``, ``fk_batch`` and ``jacobian_batch`` run on it; ``robot.reference`` is the readable
numpy path (:mod:`rcmarm.kinematics.fk`, :mod:`rcmarm.kinematics.jacobian`) that the tests hold
the fast path to (1e-12). docs/performance.md explains the design and the measurements.

Single calls (``pose``, ``fk_all``, ``poses``, ``jacobian``) are the C methods themselves: no
Python layer between the caller and the kernel. Batches are split into chunks of rows that a
thread pool runs side by side (the C kernels release the GIL). For more configurations than fit
in memory, :func:`fk_chunks` yields the poses a chunk at a time and :func:`fk_reduce` folds
them, with memory bounded by a few chunks::

    # the largest distance of the tool tip from a point over 1e8 random configurations
    def sample(start, stop):  # configurations [start, stop): reproducible per chunk
        rng = np.random.default_rng([7, start])
        return rng.uniform(robot.lower, robot.upper, size=(stop - start, robot.n))

    far = fk_reduce(robot, sample, "tip",
                    lambda X: float(np.linalg.norm(X[:, :3, 3] - p, axis=1).max()),
                    max, n_configs=10**8)

The extension is required: there is no silent fallback to the reference path.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from ..exceptions import (
    ConfigurationError,
    ControlError,
    FrameNotFoundError,
    InvalidArgumentError,
)
from ..model.coupling import Coupling
from ..model.tree import KinematicTree

if TYPE_CHECKING:
    from concurrent.futures import Future, ThreadPoolExecutor

    from ..robot import Robot

__all__ = ["FastModel", "compiled_model", "model_hash", "CHUNK", "fk_chunks", "jacobian_chunks",
           "fk_reduce", "default_threads"]

_core.set_errors(ConfigurationError, FrameNotFoundError, ControlError)

#: Rows per chunk of a batch (65536 configurations: 4 MB of input, 8 MB of poses).
CHUNK = 65536
#: Below this many rows a batch runs on the calling thread (a pool hand-off costs ~50 µs).
_MIN_SPLIT = 4096

T = TypeVar("T")


def default_threads() -> int:
    """Threads a batch uses by default: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def _pool() -> ThreadPoolExecutor:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            from concurrent.futures import ThreadPoolExecutor  # only batches need it (start-up)

            _POOL = ThreadPoolExecutor(max_workers=max(2, default_threads()),
                                       thread_name_prefix="rcmarm")
        return _POOL


def _windowed_map(fn: Callable[[Any], T], items: Iterable[Any], threads: int) -> Iterator[T]:
    """``map(fn, items)`` in order, at most ``threads`` calls in flight (bounded memory)."""
    if threads <= 1:
        yield from map(fn, items)
        return
    pool = _pool()
    window: deque[Future] = deque()
    for it in items:
        window.append(pool.submit(fn, it))
        if len(window) >= threads:
            yield window.popleft().result()
    while window:
        yield window.popleft().result()


def compiled_model(robot: Robot) -> FastModel:
    """The robot's tree and coupling in C (a :class:`FastModel`), built on first use and
    rebuilt when the robot's tree changes: what the compiled control steps are built on. The
    one public way to reach it (the same object while the robot's tree is the same)."""
    return robot._fast


class FastModel(_core.Model):
    """A kinematic tree and its joint coupling in C (``rcmarm._core.Model``).

    Frames are indices (``robot.frame_id``). Single calls, all ``q`` of shape (n,) (any
    sequence; checked as :meth:`Robot.check_q`), results in the base frame:

    - ``pose(q, frame)`` (4, 4); ``fk_all(q)`` (n_frames, 4, 4); ``poses(q, frames)`` (k, 4, 4)
    - ``jacobian(q, frame, point)`` (6, n), rows ``[v; ω]``, coupling applied; ``point`` None or
      (3,) in the frame's coordinates.

    Batches: :meth:`fk_batch`, :meth:`jacobian_batch` (threads and chunks) over the raw
    single-thread kernels ``fk_rows(Q, frames, out)`` and ``jacobian_rows(Q, frame, out)``.
    """

    __slots__ = ("_args",)

    def __init__(self, tree: KinematicTree, coupling: Coupling):
        t, c = tree, coupling
        args: tuple[Any, ...] = (
            np.asarray(t.parent, dtype=np.int64), np.asarray(t.jtype, dtype=np.int64),
            np.asarray(t.X0, dtype=float), np.asarray(t.axis, dtype=float),
            np.asarray(t.qidx, dtype=np.int64), np.asarray(c.source, dtype=np.int64),
            np.asarray(c.multiplier, dtype=float), np.asarray(c.b, dtype=float),
            tuple(c.actuated_joint_names), tuple(t.frame_names))
        if not c.one_source:  # a URDF joint driven by several actuated joints: its row of A
            args = (*args, np.asarray(c.A, dtype=float))
        super().__init__(*args)
        self._args = args

    def __reduce__(self):  # a Robot that pickles its cached fast model
        return (_rebuild, self._args)

    # ---------------------------------------------------------------- batches
    def _rows(self, Q: ArrayLike) -> NDArray[Any]:
        """Q as an (N, n) ndarray (not yet float64: chunks are converted one at a time)."""
        if isinstance(Q, np.ndarray) and Q.dtype.kind in "fiub":
            a = Q
        else:
            try:
                a = np.asarray(Q, dtype=float)
            except (TypeError, ValueError):
                raise ConfigurationError(f"Q must be an (N, {self.n}) array of numbers") from None
        if a.ndim != 2 or a.shape[1] != self.n:
            raise ConfigurationError(f"expected Q of shape (N, {self.n}); got {a.shape}")
        return a

    def _run(self, kernel: Callable, Q: NDArray[Any], arg, out: NDArray[np.float64],
             threads: int | None, chunk: int) -> None:
        N = Q.shape[0]
        threads = default_threads() if threads is None else max(1, int(threads))
        size = max(1, min(chunk, -(-N // threads)))
        if N < _MIN_SPLIT:
            threads, size = 1, max(N, 1)

        def work(span: tuple[int, int]) -> None:
            s, e = span
            q = Q[s:e]
            if q.dtype != np.float64 or not q.flags.aligned or not q.dtype.isnative:
                q = np.asarray(q, dtype=np.float64)
            kernel(q, arg, out[s:e])

        for _ in _windowed_map(work, ((s, min(s + size, N)) for s in range(0, N, size)),
                               threads):
            pass

    @staticmethod
    def _out(out: NDArray[np.float64] | None, shape: tuple[int, ...]) -> NDArray[np.float64]:
        if out is None:
            return np.empty(shape)
        if (not isinstance(out, np.ndarray) or out.shape != shape or out.dtype != np.float64
                or not out.flags.c_contiguous or not out.flags.writeable):
            got = (f"{out.dtype} array of shape {out.shape}" if isinstance(out, np.ndarray)
                   else type(out).__name__)
            raise InvalidArgumentError(f"out must be a writable C-contiguous float64 array of "
                                       f"shape {shape}, got {got}")
        return out

    def fk_batch(self, Q: ArrayLike, frames: int | Sequence[int] | None = None,
                 out: NDArray[np.float64] | None = None, threads: int | None = None,
                 chunk: int = CHUNK) -> NDArray[np.float64]:
        """Poses for the rows of Q (N, n): (N, 4, 4) for one frame index, (N, k, 4, 4) for a
        sequence, (N, n_frames, 4, 4) for None. ``out`` (e.g. a np.memmap) receives them."""
        Qa = self._rows(Q)
        N = Qa.shape[0]
        shape: tuple[int, ...]  # (N, 4, 4) or (N, k, 4, 4)
        if frames is None:
            sel, shape = list(range(self.n_frames)), (N, self.n_frames, 4, 4)
        elif isinstance(frames, (int, np.integer)):
            sel, shape = [int(frames)], (N, 4, 4)
        else:
            sel = [int(f) for f in frames]
            shape = (N, len(sel), 4, 4)
        out = self._out(out, shape)
        self._run(self.fk_rows, Qa, sel, out, threads, chunk)
        return out

    def jacobian_batch(self, Q: ArrayLike, frame: int, out: NDArray[np.float64] | None = None,
                       threads: int | None = None, chunk: int = CHUNK) -> NDArray[np.float64]:
        """Jacobians (N, 6, n) of the frame's origin for the rows of Q (N, n)."""
        Qa = self._rows(Q)
        out = self._out(out, (Qa.shape[0], 6, self.n))
        self._run(self.jacobian_rows, Qa, int(frame), out, threads, chunk)
        return out


def _rebuild(*args) -> FastModel:
    m = FastModel.__new__(FastModel)
    _core.Model.__init__(m, *args)
    m._args = args
    return m


# ---------------------------------------------------------------- beyond memory
Source = ArrayLike | Callable[[int, int], ArrayLike]


def _chunks(robot: Robot, source: Source, n_configs: int | None, chunk: int
            ) -> Iterator[tuple[int, int, Callable[[], NDArray[Any]]]]:
    """(start, stop, load) per chunk of configurations: rows of an array or a sampler."""
    if chunk < 1:
        raise InvalidArgumentError(f"chunk must be >= 1, got {chunk}")
    fm = compiled_model(robot)
    if callable(source):
        if n_configs is None:
            raise InvalidArgumentError("a sampler source needs n_configs")
        N = int(n_configs)

        def load_fn(s: int, e: int) -> Callable[[], NDArray[Any]]:
            return lambda: fm._rows(source(s, e))
    else:
        Q = fm._rows(source)
        N = Q.shape[0] if n_configs is None else min(int(n_configs), Q.shape[0])

        def load_fn(s: int, e: int) -> Callable[[], NDArray[Any]]:
            return lambda: Q[s:e]
    for s in range(0, N, chunk):
        e = min(s + chunk, N)
        yield s, e, load_fn(s, e)


def _iter(robot: Robot, kind: str, source: Source, frame: str | int, n_configs: int | None,
          chunk: int, threads: int | None, fn: Callable | None = None):
    fm = compiled_model(robot)
    f = robot.frame_id(frame)
    threads = default_threads() if threads is None else max(1, int(threads))

    def work(item):
        s, _, load = item
        Qc = load()
        if kind == "fk":
            X = fm.fk_batch(Qc, f, threads=1)
        else:
            X = fm.jacobian_batch(Qc, f, threads=1)
        return (s, X) if fn is None else fn(X)

    return _windowed_map(work, _chunks(robot, source, n_configs, chunk), threads)


def fk_chunks(robot: Robot, source: Source, frame: str | int, *, n_configs: int | None = None,
              chunk: int = CHUNK, threads: int | None = None
              ) -> Iterator[tuple[int, NDArray[np.float64]]]:
    """Poses of one frame, a chunk of configurations at a time: yields ``(start, X)`` in order,
    X (c, 4, 4) for the configurations ``start .. start + c - 1``.

    ``source``: an (N, n) array (a np.memmap is read a chunk at a time) or a sampler
    ``source(start, stop) -> (stop - start, n)`` with ``n_configs``. Up to ``threads`` chunks are
    computed ahead in parallel; memory stays bounded by a few chunks whatever N is.
    """
    return _iter(robot, "fk", source, frame, n_configs, chunk, threads)


def jacobian_chunks(robot: Robot, source: Source, frame: str | int, *,
                    n_configs: int | None = None, chunk: int = CHUNK, threads: int | None = None
                    ) -> Iterator[tuple[int, NDArray[np.float64]]]:
    """As :func:`fk_chunks` for the Jacobians (c, 6, n) of the frame's origin."""
    return _iter(robot, "jacobian", source, frame, n_configs, chunk, threads)


def fk_reduce(robot: Robot, source: Source, frame: str | int,
              fn: Callable[[NDArray[np.float64]], T], combine: Callable[[T, T], T], *,
              n_configs: int | None = None, chunk: int = CHUNK, threads: int | None = None) -> T:
    """``combine``-fold of ``fn(X)`` over the chunks of poses X (c, 4, 4) of one frame.

    ``fn`` runs in the worker threads (numpy releases the GIL, so it runs in parallel too);
    ``combine`` on the caller's thread, in chunk order. Memory is bounded by a few chunks, so
    1e8 or more configurations run in constant memory (see the module docstring's example).
    """
    parts = _iter(robot, "fk", source, frame, n_configs, chunk, threads, fn)
    return functools.reduce(combine, parts)


def model_hash(robot: Robot) -> str:
    """A content hash (sha256 hex) of the robot's kinematics: the compiled tree and coupling,
    the joint limits and the arm's parts. The same model loaded twice gives the same hash; a
    changed link length, limit or part gives another."""
    fm = compiled_model(robot)
    h = hashlib.sha256()
    h.update(pickle.dumps(fm.__reduce__()[1], protocol=4))
    h.update(np.asarray(robot.lower, dtype=float).tobytes())
    h.update(np.asarray(robot.upper, dtype=float).tobytes())
    if robot.arm is not None:
        a = robot.arm
        h.update(repr((a.eef_frame, a.rcm_frame, a.tip_frame, a.cartesian, a.spherical,
                       a.home.tolist())).encode())
    return h.hexdigest()
