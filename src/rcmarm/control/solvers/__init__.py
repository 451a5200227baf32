"""Velocity solvers, registered by name (``SOLVERS``). A new solver is one file here."""

from .base import Solution as Solution
from .base import Solver as Solver
from .dls import DampedLeastSquares as DampedLeastSquares
from .pinv import PseudoInverse as PseudoInverse

SOLVERS: dict[str, type[Solver]] = {c.name: c for c in (PseudoInverse, DampedLeastSquares)}
