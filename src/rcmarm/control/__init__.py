"""Control: the resolved-rates controller, its modes and velocity solvers; the task-priority
controller, its tasks and prioritized solvers."""

from .controller import BACKENDS as BACKENDS
from .controller import STEP_STATUSES as STEP_STATUSES
from .controller import Controller as Controller
from .controller import SlowPathWarning as SlowPathWarning
from .controller import StepResult as StepResult
from .factory import make_controller as make_controller
from .gripper import gripper_step as gripper_step
from .ik import IKResult as IKResult
from .ik import solve_ik as solve_ik
from .modes import MODES as MODES
from .modes import ControlMode as ControlMode
from .params import ResolvedRatesParams as ResolvedRatesParams
from .priority import PRIORITY_SOLVERS as PRIORITY_SOLVERS
from .resolved_rates import ResolvedRates as ResolvedRates
from .solvers import SOLVERS as SOLVERS
from .stack import StackSpec as StackSpec
from .stack import build_stack as build_stack
from .task_priority import TaskPriority as TaskPriority
from .task_priority import TaskReport as TaskReport
from .tasks import TASKS as TASKS
