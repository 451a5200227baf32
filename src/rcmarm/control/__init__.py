"""Control: the resolved-rates controller, its modes and velocity solvers."""

from .modes import MODES as MODES
from .modes import ControlMode as ControlMode
from .params import ResolvedRatesParams as ResolvedRatesParams
from .resolved_rates import ResolvedRates as ResolvedRates
from .resolved_rates import StepResult as StepResult
from .solvers import SOLVERS as SOLVERS
