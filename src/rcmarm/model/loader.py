"""Model files: a URDF, a dVRK DH json, an arm description (TOML), or a bundled model.

:func:`read_model` reads them into plain data; :func:`rcmarm.load_robot` builds the
:class:`rcmarm.Robot` from it. The bundled models are ``src/rcmarm/models/<folder>/<name>.toml``
(:func:`bundled_models`); a model argument that is no file but a bundled name loads that one.
"""

from __future__ import annotations

import hashlib
import os
from importlib import resources
from pathlib import Path

from ..exceptions import RcmarmError
from .arm import ArmDescription, read_arm_toml
from .dh import read_dh
from .urdf import UrdfModel, parse_urdf

__all__ = ["read_model", "bundled_model_path", "bundled_models", "bundled_model_summary",
           "model_source"]


def _models_dir() -> Path:
    return Path(str(resources.files("rcmarm") / "models"))


def bundled_models() -> dict[str, Path]:
    """The bundled arm descriptions by name (a TOML's stem), sorted by name."""
    root = _models_dir()
    found = {p.stem: p for p in root.glob("*/*.toml") if p.is_file()}
    return dict(sorted(found.items()))


def bundled_model_summary(name: str) -> str:
    """A bundled model's one-line description: the first comment line of its TOML."""
    for line in bundled_model_path(name).read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            return line.lstrip("#").strip()
    return ""


def bundled_model_path(name: str = "arm_v1") -> Path:
    """Path of a bundled arm description: ``models/<name>/<name>.toml``, or the
    ``<name>.toml`` in another folder of ``models/`` (e.g. ``dvrk_psm_si_dh``)."""
    p = _models_dir() / name / f"{name}.toml"
    if p.is_file():
        return p
    found = bundled_models().get(name)
    if found is None or "/" in name or os.sep in name:
        raise RcmarmError(f"no bundled model {name!r} (bundled: "
                          f"{', '.join(bundled_models())})")
    return found


def _is_name(path: str | os.PathLike) -> bool:
    """A bare word (no folder, no suffix) that is not a file here: a bundled model name."""
    s = os.fspath(path)
    return (isinstance(s, str) and s != "" and "/" not in s and os.sep not in s
            and Path(s).suffix == "" and not Path(s).exists())


def read_model(path: str | os.PathLike | None = None
               ) -> tuple[UrdfModel, ArmDescription | None]:
    """Read a robot's files: the model and, for an arm description, the description.

    Args:
        path: a ``.urdf`` file, a dVRK kinematic ``.json``, an arm description ``.toml``
            (which names its URDF or DH json and the RCM arm's parts), a bundled model's name
            (:func:`bundled_models`), or None for the bundled Arm V1.0.

    Raises:
        URDFError, ArmDescriptionError: the files are malformed (both derive from
            :class:`rcmarm.RcmarmError`); RcmarmError: the file does not exist.
    """
    if path is None:
        p = bundled_model_path()
    elif _is_name(path):
        name = os.fspath(path)
        if name not in bundled_models():
            raise RcmarmError(f"model file not found: {name}, and no bundled model of that "
                              f"name (bundled: {', '.join(bundled_models())})")
        p = bundled_model_path(name)
    else:
        p = Path(path)
    if p.suffix.lower() == ".toml":
        desc, model_path = read_arm_toml(p)
        if desc.model_format == "dh":
            return read_dh(model_path, tool=desc.tool).urdf, desc
        return parse_urdf(model_path, desc.package_dirs), desc
    if not p.exists():
        raise RcmarmError(f"model file not found: {p}")
    if p.suffix.lower() == ".json":
        return read_dh(p).urdf, None
    return parse_urdf(p), None


def _sha256(path: Path) -> str:
    from ..arm_io import MAX_MESH_BYTES, open_regular

    h = hashlib.sha256()
    with open_regular(path, "model file", MAX_MESH_BYTES) as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def model_source(path: str | os.PathLike | None) -> dict:
    """Where a model was loaded from, for a recipe: ``{"model": the argument of load_robot
    (a bundled name, or the absolute path of the file), "files": {path: sha256}}`` over the
    files read (the TOML and the URDF or DH json it names; meshes are not part of the
    kinematics)."""
    if path is None:
        arg, p = "arm_v1", bundled_model_path()
    elif _is_name(path):
        arg = os.fspath(path)
        p = bundled_model_path(arg)
    else:
        p = Path(path).resolve()
        arg = str(p)
    files = [p]
    if p.suffix.lower() == ".toml":
        files.append(Path(read_arm_toml(p)[1]).resolve())
    return {"model": arg, "files": {str(f): _sha256(f) for f in files}}
