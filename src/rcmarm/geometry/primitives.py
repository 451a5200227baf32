"""The capsule: a segment and a radius fixed to a frame of the robot (the one shape of the
collision geometry; :mod:`rcmarm.geometry.capsules` gives an arm's, :mod:`rcmarm.geometry.links`
fits them to the links)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError

__all__ = ["Capsule"]


#: The largest coordinate or radius of a capsule [m] (its frame's coordinates).
MAX_CAPSULE_SIZE = 1e3


@dataclass(frozen=True)
class Capsule:
    """A capsule fixed to frame ``frame`` (index into ``robot.frame_names``): the points
    within ``radius`` [m] of the segment ``[a, b]`` ((3,) each, in the frame's coordinates
    [m]). A sphere has ``a == b``; a point, radius 0 as well."""

    name: str
    frame: int
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float

    def __post_init__(self) -> None:
        for v in (*self.a, *self.b, self.radius):
            if not np.isfinite(v):
                raise ConfigurationError(f"capsule {self.name!r}: NaN or inf")
            if abs(v) > MAX_CAPSULE_SIZE:  # a typo (1e308) would make every distance NaN
                raise ConfigurationError(f"capsule {self.name!r}: its end points and radius "
                                         f"must be within ±{MAX_CAPSULE_SIZE:g} m, got {v!r}")
        if self.radius < 0:
            raise ConfigurationError(f"capsule {self.name!r}: radius must be >= 0")

    def segment(self, X: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The segment's end points in the base frame ((3,), (3,)) at the poses ``X``
        (n_frames, 4, 4)."""
        T = X[self.frame]
        return T[:3, :3] @ np.asarray(self.a) + T[:3, 3], T[:3, :3] @ np.asarray(self.b) + T[:3, 3]


def _tuple3(v: ArrayLike) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float)
    return float(a[0]), float(a[1]), float(a[2])
