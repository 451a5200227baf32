"""``load_robot``: a URDF, an arm description (TOML), or the bundled Arm V1.0."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from ..exceptions import RcmarmError
from .arm import read_arm_toml
from .robot import Robot
from .urdf import parse_urdf

__all__ = ["load_robot", "bundled_model_path"]


def bundled_model_path(name: str = "arm_v1") -> Path:
    """Path of a bundled arm description (``src/rcmarm/models/<name>/<name>.toml``)."""
    p = Path(str(resources.files("rcmarm") / "models" / name / f"{name}.toml"))
    if not p.is_file():
        raise RcmarmError(f"no bundled model {name!r}")
    return p


def load_robot(path: str | os.PathLike | None = None) -> Robot:
    """Load a robot.

    Args:
        path: a ``.urdf`` file, an arm description ``.toml`` (which names its URDF and the RCM
            arm's parts), or None for the bundled Arm V1.0.

    Raises:
        URDFError, CouplingError, ArmDescriptionError: the files are malformed (all derive from
            :class:`rcmarm.RcmarmError`).
    """
    p = bundled_model_path() if path is None else Path(path)
    if p.suffix.lower() == ".toml":
        desc, urdf_path = read_arm_toml(p)
        return Robot(parse_urdf(urdf_path), arm=desc)
    if not p.exists():
        raise RcmarmError(f"model file not found: {p}")
    return Robot(parse_urdf(p))
