"""Progress bars for long work (simulations, animations, sweeps): tqdm on stderr when stderr
is a terminal, silent otherwise (a log file, a pipe, a notebook cell's captured output).

>>> with progress_bar("simulating") as update:   # doctest: +SKIP
...     simulate(robot, q0, X, progress=update)  # update(fraction done, 0..1)
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["progress_bar", "progress_enabled"]


def progress_enabled() -> bool:
    """True when stderr is a terminal (the bars are drawn there)."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # closed or replaced stderr
        return False


@contextmanager
def progress_bar(desc: str, total: int = 100, unit: str = "%",
                 enabled: bool | None = None) -> Iterator[Callable[[float], None]]:
    """A bar of ``total`` units; the block gets ``update(fraction)`` (0..1, the fraction
    done, as :func:`rcmarm.sim.simulate`'s ``progress`` takes). ``enabled``: None for
    :func:`progress_enabled`. A disabled bar writes nothing."""
    on = progress_enabled() if enabled is None else enabled
    if not on:
        yield lambda frac: None
        return
    from tqdm import tqdm

    try:  # a terminal that reports no size (0 columns) would get an empty bar
        cols = os.get_terminal_size(sys.stderr.fileno()).columns
    except (OSError, ValueError, AttributeError):
        cols = 0
    bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
               dynamic_ncols=cols > 0, ncols=None if cols > 0 else 80,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                          "[{elapsed}<{remaining}]")
    done = [0]

    def update(frac: float) -> None:
        n = int(round(min(max(frac, 0.0), 1.0) * total))
        if n > done[0]:
            bar.update(n - done[0])
            done[0] = n
            if n == total:
                bar.refresh()  # the end is always shown

    try:
        yield update
    finally:
        bar.close()
