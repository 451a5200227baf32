"""Resolved-rates parameters (the design document's section 3)."""

from __future__ import annotations

import math
import numbers
import sys
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..exceptions import ControlError

__all__ = ["ResolvedRatesParams"]


@dataclass(frozen=True)
class ResolvedRatesParams:
    """Parameters of the resolved-rates controller, SI units.

    Attributes:
        dt: control period Δt [s] (1 ms: a 1 kHz loop).
        v_max: largest end-effector linear speed v_max [m/s] (eq. 17).
        w_max: largest end-effector angular speed ω_max [rad/s] (eq. 19).
        p_eps: position convergence radius p_eps [m]; inside it the arm does not move (eq. 17).
        theta_eps: orientation convergence angle θ_eps [rad] (eq. 19).
        n_t: cycles of the linear slow-down zone n_t (eq. 17): inside
            ``n_t·v_max·Δt`` the speed is ``|p_e| / (n_t Δt)``.
        n_r: cycles of the angular slow-down zone n_r (eq. 19).
        sigma_damping: σ_min below which the damped least-squares solver adds damping.
        lambda_max: largest damping λ_max of the damped least-squares solver.
        sigma_singular: σ_min below which a step is reported as near a singularity.
        rcm_clearance: a tip target closer than this to the RCM point is refused [m].
        min_insertion_depth: the wrist must stay at least this far past the RCM point along
            the instrument axis [m] (an effective lower limit on the insertion joint).
    """

    dt: float = 1e-3
    v_max: float = 0.05
    w_max: float = 1.0
    p_eps: float = 1e-4
    theta_eps: float = 1e-3
    n_t: float = 50.0
    n_r: float = 50.0
    sigma_damping: float = 0.02
    lambda_max: float = 0.02
    sigma_singular: float = 1e-3
    rcm_clearance: float = 1e-3
    min_insertion_depth: float = 0.01

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            # A bool is an int to Python, not a number of seconds or metres: refused.
            x = finite_float(v)
            if x is None:
                raise ControlError(f"controller parameter {f.name} must be a finite number"
                                   f"{' (not a bool)' if isinstance(v, (bool, np.bool_)) else ''}"
                                   f", got {_show(v)}")
            object.__setattr__(self, f.name, x)  # one type: float (numpy scalars, ints)
        for name in ("dt", "v_max", "w_max", "p_eps", "theta_eps", "n_t", "n_r",
                     "sigma_damping"):
            if getattr(self, name) <= 0:
                raise ControlError(f"controller parameter {name} must be > 0, got "
                                   f"{getattr(self, name)}")
        for name in ("lambda_max", "sigma_singular", "rcm_clearance", "min_insertion_depth"):
            if getattr(self, name) < 0:
                raise ControlError(f"controller parameter {name} must be >= 0, got "
                                   f"{getattr(self, name)}")
        if self.n_t < 1 or self.n_r < 1:
            raise ControlError("n_t and n_r must be >= 1 (cycles)")

    def as_dict(self) -> dict[str, float]:
        """The parameters by name (the inverse of :meth:`from_dict`)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ResolvedRatesParams:
        """Build from a mapping (e.g. a TOML table); names the unknown keys."""
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ControlError(f"unknown controller parameters {sorted(unknown)}; valid: "
                               f"{', '.join(sorted(known))}")
        return cls(**d)  # __post_init__ checks every value (numbers only, no bools)


def _show(v) -> str:
    """A short repr for an error message (a 4000-digit int is not printed whole)."""
    try:
        r = repr(v)
    except ValueError:  # an int beyond Python's str-conversion limit
        return f"an int of more than {sys.get_int_max_str_digits()} digits"
    return r if len(r) <= 40 else r[:37] + "..."


def finite_float(v) -> float | None:
    """``v`` as a finite float if it is a real number other than a bool, else None."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
        return None
    try:
        x = float(v)
    except (OverflowError, TypeError, ValueError):  # e.g. an int beyond the float range
        return None
    return x if math.isfinite(x) else None
