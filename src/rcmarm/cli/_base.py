"""What the ``rcmarm`` subcommands share: the exit codes, the usage error, the parser class,
the common arguments and the choices, which come from the library's registries (a plant, solver,
mode or priority algorithm registered there is a valid choice of every command that takes one).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

EXIT_OK, EXIT_DIFFERS, EXIT_USAGE, EXIT_NOT_REACHED, EXIT_REFUSED = 0, 1, 2, 3, 4
EXIT_INTERRUPTED, EXIT_BROKEN_PIPE, EXIT_TERMINATED = 130, 141, 143
#: The exit codes of ``rcmarm`` and what they mean.
EXIT_CODES = {
    EXIT_OK: "success (simulate: converged, or a trajectory completed)",
    EXIT_DIFFERS: "rerun: the run's log came out different",
    EXIT_USAGE: "bad input or usage (one line on stderr)",
    EXIT_NOT_REACHED: "simulate: the target was not reached (stalled, singular, no_progress, "
                      "blocked_by_region, max_time); --exit-zero keeps 0",
    EXIT_REFUSED: "simulate: the target was refused (nothing moved); --exit-zero keeps 0",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C, SIGINT)",
    EXIT_BROKEN_PIPE: "stdout was closed (e.g. piped into head)",
    EXIT_TERMINATED: "terminated (SIGTERM)",
}
#: The prefix of every error line.
ERROR_PREFIX = "rcmarm: error: "


class UsageError(Exception):
    """A command-line usage error (bad flags)."""


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the command's clean-up runs."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise UsageError(f"{self.prog}: {message}")


# ---------------------------------------------------------------- choices (the registries)
def control_modes() -> tuple[str, ...]:
    """The control modes (:data:`rcmarm.control.modes.MODES`)."""
    from ..control.modes import MODES

    return tuple(MODES)


def tool_modes() -> tuple[str, ...]:
    """The modes that drive the end effector (the modes of a driven arm's Cartesian commands:
    :func:`rcmarm.control.modes.tool_modes`)."""
    from ..control.modes import tool_modes as modes

    return modes()


def solvers() -> tuple[str, ...]:
    """The joint-rate solvers (:data:`rcmarm.control.solvers.SOLVERS`)."""
    from ..control.solvers import SOLVERS

    return tuple(SOLVERS)


def priority_algorithms() -> tuple[str, ...]:
    """The task-priority algorithms (:data:`rcmarm.control.priority.PRIORITY_SOLVERS`)."""
    from ..control.priority import PRIORITY_SOLVERS

    return tuple(PRIORITY_SOLVERS)


def backends() -> tuple[str, ...]:
    """The controllers' backends (:data:`rcmarm.control.controller.BACKENDS`)."""
    from ..control.controller import BACKENDS

    return tuple(BACKENDS)


def plants() -> tuple[str, ...]:
    """The plants that can be named (:func:`rcmarm.sim.plant.plant_names`)."""
    from ..sim.plant import plant_names

    return plant_names()


def arm_jacobians() -> tuple[str, ...]:
    """The document's named arm Jacobians (:data:`rcmarm.model.arm.ARM_JACOBIANS`)."""
    from ..model.arm import ARM_JACOBIANS

    return tuple(ARM_JACOBIANS)


def export_formats() -> tuple[str, ...]:
    """The formats a run's log is exported to (:data:`rcmarm.sim.log.EXPORT_FORMATS`)."""
    from ..sim.log import EXPORT_FORMATS

    return tuple(EXPORT_FORMATS)


def figure_formats() -> tuple[str, ...]:
    """The figures' file formats (:data:`rcmarm.viz.styles.FIGURE_FORMATS`; matplotlib is
    not imported)."""
    from ..viz.styles import FIGURE_FORMATS

    return tuple(dict.fromkeys(FIGURE_FORMATS.values()))


def figure_styles() -> tuple[str, ...]:
    """The figure styles (:data:`rcmarm.viz.styles.STYLES`)."""
    from ..viz.styles import STYLES

    return tuple(STYLES)


def actuators() -> tuple[str, ...]:
    """The servo kinds of the physics (:data:`rcmarm.model.dynamics.ACTUATORS`)."""
    from ..model.dynamics import ACTUATORS

    return tuple(ACTUATORS)


def one_of(names: tuple[str, ...], default: str | None = None) -> str:
    """``"a (default), b, c"``: the choices for a help text."""
    return ", ".join(f"{n} (default)" if n == default else n for n in names)


# ---------------------------------------------------------------- helpers
def _fmt(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.6g}"


def _load(args: argparse.Namespace):
    from ..robot import load_robot

    return load_robot(args.model)


def _q(robot, args) -> np.ndarray:
    if args.q is None:
        return robot.home
    return robot.check_q(args.q)


def _matrix(a: np.ndarray) -> list:
    return [[float(v) for v in row] for row in a]


def _print_matrix(a: np.ndarray, indent: str = "  ") -> None:
    for row in a:
        print(indent + " ".join(f"{v:12.6f}" for v in row))


# ---------------------------------------------------------------- common arguments
#: The largest seed (numpy's generators take any whole number >= 0; a bound keeps the recipe's
#: JSON an exact integer everywhere).
MAX_SEED = (1 << 63) - 1


def seed_type(text: str) -> int:
    """An argparse type: a seed, a whole number from 0 to 2^63 - 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a seed is a whole number >= 0, got {text!r}") \
            from None
    if not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"a seed is a whole number from 0 to 2^63 - 1, got "
                                         f"{text}")
    return v



def _model_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", nargs="?", default=None,
                   help="URDF, dVRK DH json, arm description (.toml) or a bundled model's name "
                        "(rcmarm info --list); default: the bundled Arm V1.0")


def _q_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--q", nargs="+", type=float, metavar="Q",
                   help="actuated joint values [rad, m], one per joint (default: home)")


def _figure_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dpi", type=float, default=None,
                   help="resolution of a PNG [dots per inch] (default: the style's)")
    p.add_argument("--no-title", action="store_true", help="no titles (a paper's caption)")
    p.add_argument("--style", default="screen", choices=tuple(figure_styles()),
                   help="screen (default), column (a journal column, 3.5 in wide) or page "
                        "(a full page width, 7.16 in)")
