"""Chunked, deterministic tasks on ``dask.distributed`` (or in this process): the one executor
of the studies (:mod:`rcmarm.study.workspace`, :mod:`rcmarm.study.ports`,
:mod:`rcmarm.study.design`) and of :func:`rcmarm.sim.sweep`. It sits below both (above the
kinematics, whose thread count it uses); ``rcmarm.study.cluster`` names the same objects.

A study is a list of small task descriptions (a block of seeds, a range of ports, a range of
runs); :func:`run_tasks` runs ``fn(shared, task)`` for each on the workers and hands each
result to ``on_result(index, result)`` on the caller's side as it arrives. The reductions the
studies use are exact (integer sums, max, min, bitwise or) or order the results by index, so a
study gives the same numbers whatever the number of workers and the order they finish in.

``scheduler``:

- ``None`` (default): a ``dask.distributed.LocalCluster`` of ``workers`` processes (default:
  the CPUs this process may use), one thread each, started for the study and closed after it.
- ``"tcp://HOST:PORT"``: an existing scheduler (``dask scheduler`` + ``dask worker``).
- ``"process"``: no Dask; the tasks run one after another in this process (the reference the
  tests compare the clusters with, and the quickest for small studies).

At most a few tasks per worker are in flight (``client.submit`` windowed by
``distributed.as_completed``), so a study of 1e9 samples never holds them: memory is bounded
by the in-flight tasks and the reduced result.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from ._optional import require
from .exceptions import StudyError as StudyError
from .kinematics.fast import default_threads
from .progress import progress_bar

__all__ = ["run_tasks", "StudyError", "Progress", "connect"]

T = TypeVar("T")
S = TypeVar("S")

#: Tasks in flight per worker (the rest wait on the caller's side as task descriptions).
IN_FLIGHT_PER_WORKER = 3


class Progress:
    """A progress bar of tasks on stderr (:func:`rcmarm.progress.progress_bar`, tqdm) when
    stderr is a terminal; silent otherwise or when ``enabled`` is False. ``advance(k)`` after
    each finished task."""

    def __init__(self, total: int, description: str, enabled: bool | None = None):
        self.total = total
        self._done = 0
        self._bar: Any = None
        if total > 0 and enabled is not False:
            self._bar = progress_bar(description, total=total, unit="task", enabled=enabled)
            self._update = self._bar.__enter__()

    def advance(self, k: int = 1) -> None:
        if self._bar is not None:
            self._done += k
            self._update(self._done / self.total)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.__exit__(None, None, None)
            self._bar = None


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int | None = None,
            timeout: float = 60.0) -> Iterator[Any]:
    """A ``distributed.Client``: on a new LocalCluster of ``workers`` processes (one thread
    each) when ``scheduler`` is None, else on the scheduler at ``scheduler``
    (``tcp://HOST:PORT``). Closed (and the local cluster shut down) on exit."""
    with require("study", "running a study on Dask", needs="dask and distributed"):
        import distributed
    if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
        raise StudyError(f"workers must be >= 1, got {workers!r}")
    if scheduler is None:
        n = default_threads() if workers is None else int(workers)
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.CRITICAL)
        try:
            client = distributed.Client(cluster, timeout=timeout)
        except BaseException:
            cluster.close()
            raise
        try:
            yield client
        finally:
            client.close()
            cluster.close()
        return
    if not isinstance(scheduler, str) or "://" not in scheduler:
        raise StudyError(f"scheduler must be an address like tcp://127.0.0.1:8786, got "
                         f"{scheduler!r}")
    try:
        client = distributed.Client(scheduler, timeout=timeout)
    except OSError as e:
        raise StudyError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
    try:
        if workers is not None:
            client.wait_for_workers(int(workers), timeout=timeout)
        yield client
    finally:
        client.close()


def run_tasks(fn: Callable[[S, T], Any], shared: S, tasks: Sequence[T],
              on_result: Callable[[int, Any], None], *, scheduler: str | None = None,
              workers: int | None = None, progress: bool | None = None,
              description: str = "study", timeout: float = 60.0) -> None:
    """Run ``fn(shared, tasks[i])`` for every i and call ``on_result(i, result)`` on this side
    as each finishes (in the order they finish; the callers' reductions do not depend on it).

    ``fn`` must be a module-level function (pickled by reference); ``shared`` (e.g. the robot)
    is sent once to every worker (``client.scatter(broadcast=True)``). ``scheduler``,
    ``workers``: see the module docstring. A task that raises ends the study with its error
    (the remaining tasks are cancelled).
    """
    if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
        raise StudyError(f"workers must be >= 1, got {workers!r}")
    if scheduler not in (None, "process") and (not isinstance(scheduler, str)
                                               or "://" not in scheduler):
        raise StudyError(f"scheduler must be 'process' or an address like "
                         f"tcp://127.0.0.1:8786, got {scheduler!r}")
    bar = Progress(len(tasks), description, progress)
    try:
        if scheduler == "process":
            for i, t in enumerate(tasks):
                on_result(i, fn(shared, t))
                bar.advance()
            return
        with require("study", "running a study on Dask", needs="dask and distributed"):
            from distributed import as_completed
        with connect(scheduler, workers, timeout) as client:
            n_workers = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))
            shared_f = client.scatter(shared, broadcast=True, hash=False)
            window = IN_FLIGHT_PER_WORKER * n_workers
            todo = iter(enumerate(tasks))
            index: dict[Any, int] = {}

            def submit_next(ac) -> None:
                nxt = next(todo, None)
                if nxt is not None:
                    i, t = nxt
                    fut = client.submit(fn, shared_f, t, pure=False)
                    index[fut.key] = i
                    ac.add(fut)

            first = []
            for _ in range(window):
                nxt = next(todo, None)
                if nxt is None:
                    break
                i, t = nxt
                fut = client.submit(fn, shared_f, t, pure=False)
                index[fut.key] = i
                first.append(fut)
            ac = as_completed(first)
            try:
                for fut in ac:
                    i = index.pop(fut.key)
                    if fut.status == "error":
                        fut.result()  # raises the task's exception here
                    result = fut.result()
                    fut.release()
                    on_result(i, result)
                    bar.advance()
                    submit_next(ac)
            except BaseException:
                for f in list(ac.futures):
                    f.cancel()
                raise
    finally:
        bar.close()
