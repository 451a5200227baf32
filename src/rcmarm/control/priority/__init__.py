"""Task-priority velocity solvers, registered by name (``PRIORITY_SOLVERS``). A new solver
is one file here.

``nullspace`` (recursive null space, Siciliano & Slotine 1991), ``robust`` (damped,
Chiaverini 1997), ``sns`` (saturation in the null space, Flacco, De Luca & Khatib),
``hqp`` (lexicographic QPs with qpsolvers), ``gradient`` (the design document's
redundancy resolution ``q̇ = J⁺t + (I − J⁺J) q̇₀``).
"""

from .base import Level as Level
from .base import LevelResult as LevelResult
from .base import PrioritySolution as PrioritySolution
from .base import PrioritySolver as PrioritySolver
from .gradient_projection import GradientProjection as GradientProjection
from .gradient_projection import redundancy_resolution as redundancy_resolution
from .hqp import HierarchicalQP as HierarchicalQP
from .nullspace import NullSpace as NullSpace
from .robust import SingularityRobust as SingularityRobust
from .sns import SaturationInNullSpace as SaturationInNullSpace

PRIORITY_SOLVERS: dict[str, type[PrioritySolver]] = {c.name: c for c in (
    NullSpace, SingularityRobust, SaturationInNullSpace, HierarchicalQP, GradientProjection)}
