"""Timing statistics of a real-time loop: the periods it ran, their spread, its overruns."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

__all__ = ["LoopTiming", "TimingStats"]


@dataclass(frozen=True)
class TimingStats:
    """Loop timing over the last ``count`` periods (at most the ring's size).

    Attributes:
        rate: the loop's nominal rate [Hz].
        count: periods measured (the interval from one period's start to the next).
        mean, p50, p99, max: of those periods [s].
        compute_mean, compute_p99: time spent in the control step of a period [s].
        overruns: periods since the start whose step ended after the next period was due
            (that period started late).
        total: periods run since the start.
    """

    rate: float
    count: int
    mean: float
    p50: float
    p99: float
    max: float
    compute_mean: float
    compute_p99: float
    overruns: int
    total: int

    def as_dict(self) -> dict:
        """The statistics as a plain dict (JSON data)."""
        return dict(self.__dict__)

    def __str__(self) -> str:
        return (f"{self.total} periods at {self.rate:g} Hz: period mean {self.mean * 1e3:.3f} ms, "
                f"p99 {self.p99 * 1e3:.3f} ms, max {self.max * 1e3:.3f} ms; step mean "
                f"{self.compute_mean * 1e6:.1f} us, p99 {self.compute_p99 * 1e6:.1f} us; "
                f"{self.overruns} overruns")


class LoopTiming:
    """A ring of the last ``size`` periods and step durations, written by the loop thread and
    read by anyone (:meth:`stats`)."""

    def __init__(self, rate: float, size: int = 65536):
        self.rate = rate
        self._period = np.zeros(size)
        self._compute = np.zeros(size)
        self._n = 0
        self.overruns = 0
        self._lock = threading.Lock()

    def add(self, period: float, compute: float, overrun: bool) -> None:
        """Record one period: its length ``period`` [s], the time its work took ``compute`` [s]
        and whether it overran."""
        i = self._n % len(self._period)
        self._period[i] = period
        self._compute[i] = compute
        self._n += 1
        self.overruns += overrun

    def reset(self) -> None:
        """Forget the recorded periods."""
        with self._lock:
            self._n = 0
            self.overruns = 0

    def stats(self) -> TimingStats:
        """The statistics of the recorded periods (:class:`TimingStats`)."""
        with self._lock:
            n = min(self._n, len(self._period))
            p = self._period[:n].copy()
            c = self._compute[:n].copy()
            total, over = self._n, self.overruns
        if n == 0:
            return TimingStats(self.rate, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, over, total)
        return TimingStats(self.rate, n, float(p.mean()), float(np.median(p)),
                           float(np.quantile(p, 0.99)), float(p.max()), float(c.mean()),
                           float(np.quantile(c, 0.99)), over, total)
