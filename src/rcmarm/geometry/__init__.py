"""Safety geometry: capsules per link, and distances with their witness points (issue #12).

- :mod:`rcmarm.geometry.capsules`: :class:`Capsule`, :func:`arm_capsules` (the TOML
  ``[collision]`` table and the default instrument shaft and tip);
- :mod:`rcmarm.geometry.fit`: :func:`fit_capsule`, the bounding capsule of a point set, and
  :mod:`rcmarm.geometry.links`: :func:`link_capsules`, those of the links' meshes and
  primitives (the TOML's ``"mesh"`` and ``auto``);
- :mod:`rcmarm.geometry.distance`: closest points and signed distances between segments and
  the fixture primitives (half-space, sphere, capsule, convex polytope), numpy.

The safety tasks that use them are in :mod:`rcmarm.control.tasks` (docs/safety.md).
"""

from .capsules import Capsule as Capsule
from .capsules import arm_capsules as arm_capsules
from .capsules import capsule_segments as capsule_segments
from .distance import closest_point_segment as closest_point_segment
from .distance import closest_segment_segment as closest_segment_segment
from .fit import capsule_volume as capsule_volume
from .fit import fit_capsule as fit_capsule
from .fit import fit_capsule_about as fit_capsule_about
from .links import link_capsules as link_capsules
