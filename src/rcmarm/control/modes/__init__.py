"""Control modes, registered by name (``MODES``). A new mode is one file here."""

from .base import ControlMode as ControlMode
from .base import EndEffectorMode as EndEffectorMode
from .base import ModeTask as ModeTask
from .cartesian5 import Cartesian5 as Cartesian5
from .cartesian6 import Cartesian6 as Cartesian6
from .full import Full as Full
from .spherical import Spherical as Spherical

MODES: dict[str, type[ControlMode]] = {c.name: c for c in (Spherical, Cartesian5, Cartesian6,
                                                           Full)}


def tool_modes() -> tuple[str, ...]:
    """The registered modes that drive the end effector (an :class:`EndEffectorMode`): those
    of a driven arm's Cartesian commands (``rcmarm.Arm``, ``rcmarm serve --mode``)."""
    return tuple(n for n, m in MODES.items() if issubclass(m, EndEffectorMode))
