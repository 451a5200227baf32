"""Model files: a URDF, an arm description (TOML), or the bundled Arm V1.0.

:func:`read_model` reads them into plain data; :func:`rcmarm.load_robot` builds the
:class:`rcmarm.Robot` from it.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from ..exceptions import RcmarmError
from .arm import ArmDescription, read_arm_toml
from .urdf import UrdfModel, parse_urdf

__all__ = ["read_model", "bundled_model_path"]


def bundled_model_path(name: str = "arm_v1") -> Path:
    """Path of a bundled arm description (``src/rcmarm/models/<name>/<name>.toml``)."""
    p = Path(str(resources.files("rcmarm") / "models" / name / f"{name}.toml"))
    if not p.is_file():
        raise RcmarmError(f"no bundled model {name!r}")
    return p


def read_model(path: str | os.PathLike | None = None
               ) -> tuple[UrdfModel, ArmDescription | None]:
    """Read a robot's files: the parsed URDF and, for an arm description, the description.

    Args:
        path: a ``.urdf`` file, an arm description ``.toml`` (which names its URDF and the RCM
            arm's parts), or None for the bundled Arm V1.0.

    Raises:
        URDFError, ArmDescriptionError: the files are malformed (both derive from
            :class:`rcmarm.RcmarmError`); RcmarmError: the file does not exist.
    """
    p = bundled_model_path() if path is None else Path(path)
    if p.suffix.lower() == ".toml":
        desc, urdf_path = read_arm_toml(p)
        return parse_urdf(urdf_path), desc
    if not p.exists():
        raise RcmarmError(f"model file not found: {p}")
    return parse_urdf(p), None
