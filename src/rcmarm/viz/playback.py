"""The replay controls of the viewers: a time slider, Play/Pause and a speed factor over the
sample times of a run, and the clock that plays it (one shared by the one-arm viewer's
``--log`` replay and the scene viewer's playback).

The clock is advanced by the viewer's scene thread (:meth:`Playback.advance`, at the scene
rate); every value from the browser is checked (NaN or text keeps the sample shown).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["Playback", "browser_float"]


def browser_float(value: Any) -> float | None:
    """A value that came from the browser as a finite float, or None (NaN, inf, text, None,
    a bool: a hostile or broken client)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        return None
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        return None
    return x if math.isfinite(x) else None


class Playback:
    """A "Replay" GUI folder over the sample times ``t`` (N,) [s, increasing]: ``on_sample(k)``
    is called with the sample to show whenever it changes (slider, play, :meth:`show`).

    Attributes:
        t: the sample times. k: the sample shown. clock: the playing time [s].
        playing: True while playing. time_slider, play_button, speed_number: the GUI handles
            (assigning ``.value`` acts as a user does).
    """

    def __init__(self, gui: Any, t: ArrayLike, on_sample: Callable[[int], None],
                 description: str = "", order: float = 0.0):
        self.t = np.asarray(t, dtype=float)
        self._on_sample = on_sample
        self._tls = threading.local()
        self.k = 0
        self.clock = 0.0
        self.wall = time.monotonic()
        self.playing = False
        t_arr = self.t
        dt = float(np.median(np.diff(t_arr))) if len(t_arr) > 1 else 1e-3
        t_end = float(t_arr[-1]) if t_arr[-1] > 0 else dt
        self.folder = gui.add_folder("Replay", order=order)
        with self.folder:
            if description:
                gui.add_markdown(description)
            self.time_slider = gui.add_slider("Time [s]", 0.0, t_end, max(dt, t_end / 2000), 0.0)
            self.play_button = gui.add_button("Play", icon=None)
            self.speed_number = gui.add_number("Speed ×", 1.0, min=0.01, max=100.0, step=0.1)
        self.time_slider.on_update(self._on_slider)
        self.play_button.on_click(self._on_play)

    def remove(self) -> None:
        """Remove the controls from the page (the clock stops)."""
        self.playing = False
        self.folder.remove()

    def index(self, t: float) -> int:
        """The last sample at or before time t."""
        return int(np.clip(np.searchsorted(self.t, t + 1e-12, side="right") - 1, 0,
                           len(self.t) - 1))

    def show(self, k: int) -> None:
        """Show sample ``k`` (the slider is not moved; see :meth:`set_time`)."""
        self.k = int(k)
        self._on_sample(self.k)

    def set_time(self, t: float) -> None:
        """Show the run at time ``t`` [s] (clamped to the run), as a slider drag does."""
        self.time_slider.value = float(np.clip(t, 0.0, self.t[-1]))

    def _set_slider(self, value: float) -> None:
        self._tls.syncing = True
        try:
            self.time_slider.value = float(value)
        finally:
            self._tls.syncing = False

    def _on_slider(self, _event: Any) -> None:
        if getattr(self._tls, "syncing", False):
            return
        t = browser_float(self.time_slider.value)
        if t is None:  # NaN or text from the browser: show the current sample again
            self._set_slider(float(self.t[self.k]))
            return
        self.show(self.index(t))
        self.clock = float(self.t[self.k])

    def _on_play(self, _event: Any) -> None:
        self.wall = time.monotonic()  # before playing turns on: the scene thread reads both
        if not self.playing and self.k >= len(self.t) - 1:
            self.clock = 0.0
            self.show(0)
        self.playing = not self.playing
        self.play_button.label = "Pause" if self.playing else "Play"

    def advance(self) -> None:
        """Move the clock on by the wall time since the last call × the speed factor (the
        scene thread calls it); stops at the end, once the last sample is shown."""
        if not self.playing:
            return
        now = time.monotonic()
        speed = browser_float(self.speed_number.value)
        speed = 1.0 if speed is None else min(max(speed, 0.0), 100.0)
        self.clock += (now - self.wall) * speed
        self.wall = now
        end = self.clock >= self.t[-1]
        if end:
            self.clock = float(self.t[-1])
        self.show(self.index(self.clock))
        self._set_slider(float(self.t[self.k]))
        if end:  # stopped only once the last sample is shown (a reader of `playing` sees it)
            self.playing = False
            self.play_button.label = "Play"
