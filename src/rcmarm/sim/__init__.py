"""Simulation: the arm reaching a target under resolved-rates control, and its logs."""

from .log import load_run as load_run
from .log import save_run as save_run
from .plant import KinematicPlant as KinematicPlant
from .plant import Plant as Plant
from .plant import PlantState as PlantState
from .plant import make_plant as make_plant
from .result import SimResult as SimResult
from .simulate import simulate as simulate
from .sweep import SweepResult as SweepResult
from .sweep import load_sweep as load_sweep
from .sweep import sweep as sweep
from .targets import Target as Target
