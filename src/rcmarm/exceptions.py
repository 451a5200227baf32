"""One exception tree for rcmarm.

Every error rcmarm raises derives from :class:`RcmarmError`; the subclasses also inherit the
matching builtin (``ValueError``, ``KeyError``, ``RuntimeError``...) so that generic handlers
keep working. Every class is defined here (and exported by :mod:`rcmarm`); the modules that
raise them import them from here (the older import paths, e.g.
``rcmarm.viz.meshes.MeshError``, name the same classes). The warnings rcmarm issues come first
(:class:`RcmarmWarning`), then the errors.

This module is the lowest layer: it imports nothing of rcmarm (docs/architecture.md, "Layers").
"""

from __future__ import annotations

import math
from collections.abc import Iterable


class RcmarmError(Exception):
    """Base class of every rcmarm error."""


def error_classes() -> tuple[type[RcmarmError], ...]:
    """Every error class of rcmarm (each derives from :class:`RcmarmError`), in the order
    they are defined here."""
    return tuple(v for v in globals().values()
                 if isinstance(v, type) and issubclass(v, RcmarmError))


# ---------------------------------------------------------------- warnings
class RcmarmWarning(UserWarning):
    """Something rcmarm accepted but that the user should know about (a missing mesh...)."""


class SlowPathWarning(RcmarmWarning):
    """``backend="auto"`` runs the numpy step: the controller holds a part with no compiled
    form (a speed notice; ``backend="reference"`` asks for numpy without it)."""


# ---------------------------------------------------------------- errors
class URDFError(RcmarmError, ValueError):
    """A URDF file is malformed or describes something rcmarm cannot model."""


class UnsupportedJointError(URDFError):
    """A joint type that rcmarm does not model (floating, planar)."""


class CouplingError(RcmarmError, ValueError):
    """A joint coupling (mimic) is inconsistent: unknown source joint, cycle, bad numbers."""


class ArmDescriptionError(RcmarmError, ValueError):
    """An arm description (TOML) is malformed or names parts the robot lacks."""


class SceneError(RcmarmError, ValueError):
    """A scene (several arms, fixtures; ``rcmarm.Scene``) is malformed: its TOML, an arm's
    model or pose, a fixture."""


class ConfigurationError(RcmarmError, ValueError):
    """A joint vector q has the wrong shape or holds NaN/inf."""


class FrameNotFoundError(RcmarmError, KeyError):
    """A frame (link) name that the robot does not have; lists the valid names."""

    def __init__(self, name: str, valid: Iterable[str]):
        self.name = name
        self.valid = list(valid)
        super().__init__(name)

    def __str__(self) -> str:
        shown = ", ".join(self.valid[:40]) + (" ..." if len(self.valid) > 40 else "")
        return f"unknown frame {self.name!r}; valid frames: {shown}"


class JointNotFoundError(RcmarmError, KeyError):
    """A joint name that the robot does not have; lists the valid names."""

    def __init__(self, name: str, valid: Iterable[str]):
        self.name = name
        self.valid = list(valid)
        super().__init__(name)

    def __str__(self) -> str:
        return f"unknown joint {self.name!r}; valid joints: {', '.join(self.valid)}"


class InvalidArgumentError(RcmarmError, ValueError):
    """An argument of an rcmarm function is outside its domain (an output buffer of the wrong
    shape, a count below 1, a matrix of the wrong shape); the message names the argument and
    what it must be."""


class UnknownChoiceError(InvalidArgumentError):
    """A name that is none of the valid choices (an arm Jacobian, a Jacobian method, a plant,
    a solver...); ``what`` says what was asked for, ``name`` the name given and ``valid`` the
    choices, which the message lists."""

    def __init__(self, what: str, name: object, valid: Iterable[str]):
        self.what = what
        self.name = name
        self.valid = list(valid)
        super().__init__(f"unknown {what} {name!r}; valid: {', '.join(self.valid)}")


class ModelMismatchError(RcmarmError, ValueError):
    """The two models cannot be matched (different joint counts or types along the chains)."""


class MeshError(RcmarmError, ValueError):
    """A mesh file is missing, truncated, not an STL file, not a regular file, or larger than
    :data:`rcmarm.arm_io.MAX_MESH_BYTES`."""


class ControlError(RcmarmError, ValueError):
    """Bad controller parameters or a bad target (NaN, target at the RCM...)."""


class TargetRefused(ControlError):
    """A target that is well formed but unsafe to drive to (e.g. within the clearance of the
    RCM point). ``reason`` is a short code (``rcm_clearance``), ``distance`` the measured
    distance [m] where one applies."""

    def __init__(self, message: str, reason: str = "", distance: float | None = None):
        super().__init__(message)
        self.reason = reason
        self.distance = distance


class RerunError(RcmarmError, ValueError):
    """A saved run that cannot be run again: no recipe, a controller not written as data, a
    model file changed since (its hash differs) or missing."""


class PlantDiverged(RcmarmError, RuntimeError):
    """The physics blew up (MuJoCo's accelerations went bad or the state is not finite): the
    gains are too high for the timestep, or the model is ill-conditioned."""


class StudyError(RcmarmError, ValueError):
    """A study's parameters are wrong, its store does not match, or its cluster failed."""


class PlanError(RcmarmError, ValueError):
    """A procedure plan's input is wrong (an open or inverted body mesh, a target outside the
    body, a port off the surface or with a flipped normal, a bad parameter) or its store does
    not match (``rcmarm.plan``)."""


class ViewerError(RcmarmError, RuntimeError):
    """The viewer cannot start or was given bad input (port in use, bad run)."""


class MissingDependencyError(RcmarmError, ImportError):
    """A feature needs an optional package that is not installed; the message names the
    ``rcmarm`` extra that installs it (``pip install 'rcmarm[viz]'``)."""


class NotCompilable(ControlError):
    """A controller asked for the compiled core (``backend="fast"``) holds a part that has no
    compiled form (a user-defined task, mode or solver); the message names it."""


class DriveError(RcmarmError, RuntimeError):
    """Driving an arm failed: a command the arm cannot take now (not started, disabled), a
    move that cannot be planned, a lost connection to a server."""


class TeleopRefused(DriveError):
    """Teleoperation cannot engage: master and tool orientations differ by ``angle`` [rad],
    more than the alignment tolerance."""

    def __init__(self, message: str, angle: float = math.nan):
        super().__init__(message)
        self.angle = angle


class ProtocolError(DriveError, ValueError):
    """A message that is not a well-formed message of this protocol (an unknown arm or
    command, wrong arguments, not msgpack)."""


class RemoteError(DriveError):
    """An error raised on an rcmarm server, of a type the client does not know; ``kind`` is
    its type name there."""

    def __init__(self, message: str, kind: str = ""):
        super().__init__(message)
        self.kind = kind


class ArmNotReady(DriveError):
    """A motion command sent to an arm outside the CRTK ``ENABLED`` state (or not homed);
    ``state`` is the arm's operating state (``DISABLED``, ``PAUSED``, ``FAULT``)."""

    def __init__(self, message: str, state: str = ""):
        super().__init__(message)
        self.state = state


class ArmFault(ArmNotReady):
    """The arm is in ``FAULT``: it stopped where it was. ``fault`` names the kind
    (``tracking_error``, ``plant``, ``rcm_drift``, ``joint_limit``); the message says what was
    measured. ``disable()`` acknowledges it, ``enable()`` then resumes."""

    def __init__(self, message: str, fault: str = ""):
        super().__init__(message, "FAULT")
        self.fault = fault


class ArmDisabled(ArmNotReady):
    """A motion command sent to a disabled arm (:meth:`rcmarm.Arm.enable` it first)."""

    def __init__(self, message: str, state: str = "DISABLED"):
        super().__init__(message, state)


class ArmOwned(DriveError):
    """A command that moves or configures a served arm, from a client that does not own it
    (another client holds the arm's lease: it reads only)."""


class BagError(RcmarmError, ValueError):
    """A ROS bag that cannot be read or written: not a bag, truncated, a declared size past the
    file's end, a topic of the wrong or an unknown message type (the message names it)."""


class OutputFolderError(RcmarmError, ValueError):
    """An output folder rcmarm may not write or replace: a folder of another kind (a
    workspace study given to ``simulate --out``), or one it did not write (not empty, no
    ``rcmarm.json`` marker); nothing there is touched (:mod:`rcmarm.outdir`)."""


class StoreIntegrityError(StudyError):
    """A study store whose content does not match what was recorded when it was written: a
    chunk missing, substituted or truncated (its checksum or sample count differs), a forged
    ``blocks`` attribute, counts that do not add up to ``n_samples``. ``block`` names the
    chunk or block (``count[1,0,2]``, ``block 3``)."""

    def __init__(self, message: str, block: str = ""):
        super().__init__(message)
        self.block = block
