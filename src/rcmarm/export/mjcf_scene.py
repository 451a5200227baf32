"""Several arms and tissue bodies in one MuJoCo model (:func:`scene_mjcf`).

Every arm is its :func:`rcmarm.export.to_mjcf` export (its own servo gains, coupling and
collision capsules), its world body wrapped in a fixed body at the arm's base pose
(world_T_base) and every name prefixed ``<arm>/`` (bodies, joints, sites, geoms, actuators,
tendons, equalities, meshes): arm ``left``'s tip site is ``left/tip``, its actuators are a
block of ``ctrl`` in the arms' order. The contact bits keep an arm's own capsules apart (they
overlap at every joint) and let every two arms touch: arm i has ``contype = 2^(i+1)`` and
``conaffinity = 1 | (the other arms' bits)``.

A :class:`Tissue` is a box, sphere or mesh fixed in the world, named ``tissue/<name>``, with a
contact stiffness [N/m] and damping [N s/m]. Its geom has no solver contact (``contype =
conaffinity = 0``): MuJoCo's soft contacts are mass-normalized (a ``solref`` stiffness is an
acceleration per metre, the force it makes depends on the arm's inertia at the contact), so
the plant (:mod:`rcmarm.sim.mujoco_scene`) applies the tissue's force itself, from MuJoCo's
signed distance (``mj_geomDistance``) of each arm capsule to the tissue: ``F = max(0, k δ + c
δ̇)`` along the tissue's outward normal, δ the penetration [m]. A mesh tissue collides as its
convex hull (MuJoCo's mesh collisions).
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._optional import require
from ..exceptions import ConfigurationError, RcmarmError
from ..kinematics.so3 import is_rotation
from .mjcf import MESH_FORMATS, MjcfModel, _f, _file_name, _place, _v, write_model

__all__ = ["Tissue", "SceneMjcf", "scene_mjcf", "TISSUE_SHAPES", "MAX_ARMS"]

#: The shapes of a tissue body.
TISSUE_SHAPES = ("box", "sphere", "mesh")
#: The most arms one model holds (one contact bit each, beside the tissues' bit).
MAX_ARMS = 30
#: Bounds of a tissue's numbers (a typo of a few orders of magnitude is refused).
MAX_SIZE = 10.0  # [m]
MAX_COORDINATE = 100.0  # [m]
MAX_STIFFNESS = 1e7  # [N/m]
MAX_DAMPING = 1e5  # [N s/m]

# The attributes that name something of the arm's model (prefixed with the arm's name).
_NAMED = ("name", "joint", "joint1", "joint2", "tendon", "tendon1", "tendon2", "mesh", "site",
          "body", "body1", "body2")


def _bounded(v: Any, what: str, lo: float, hi: float, *, open_lo: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not (
            (lo < v if open_lo else lo <= v) and v <= hi):
        raise ConfigurationError(f"{what} must be a number in {'(' if open_lo else '['}{lo:g}, "
                                 f"{hi:g}], got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Tissue:
    """A tissue body fixed in the world.

    Attributes:
        name: its name (the body is ``tissue/<name>``).
        shape: ``box``, ``sphere`` or ``mesh``.
        pose: (4, 4) world_T_tissue; the shape is centred at its origin.
        size: box: (3,) the edge lengths [m] along the tissue frame's axes.
        radius: sphere: [m].
        mesh: mesh: the STL or OBJ file (its vertices in the tissue frame [m] times ``scale``).
        scale: (3,) of the mesh.
        stiffness: [N/m] the normal force per metre of penetration (> 0).
        damping: [N s/m] the normal force per m/s of penetration rate (≥ 0).
    """

    name: str
    shape: str
    pose: NDArray[np.float64]
    stiffness: float
    damping: float = 0.0
    size: tuple[float, float, float] | None = None
    radius: float | None = None
    mesh: Path | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    rgba: tuple[float, float, float, float] = field(default=(0.85, 0.45, 0.45, 0.6))

    def __post_init__(self) -> None:
        what = f"tissue {self.name!r}"
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ConfigurationError(f"a tissue needs a non-empty name without '/', got "
                                     f"{self.name!r}")
        if self.shape not in TISSUE_SHAPES:
            raise ConfigurationError(f"{what}: shape must be one of {', '.join(TISSUE_SHAPES)}, "
                                     f"got {self.shape!r}")
        X = np.asarray(self.pose, dtype=float)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)) or \
                float(np.abs(X[:3, 3]).max()) > MAX_COORDINATE or \
                not is_rotation(X[:3, :3]) or np.any(X[3] != [0, 0, 0, 1]):
            raise ConfigurationError(f"{what}: pose must be a rigid 4x4 transform within "
                                     f"{MAX_COORDINATE:g} m of the origin")
        _bounded(self.stiffness, f"{what}: stiffness [N/m]", 0.0, MAX_STIFFNESS, open_lo=True)
        _bounded(self.damping, f"{what}: damping [N s/m]", 0.0, MAX_DAMPING)
        if self.shape == "box":
            if self.size is None or len(self.size) != 3:
                raise ConfigurationError(f"{what}: a box needs size = [x, y, z] (edge lengths, m)")
            for s in self.size:
                _bounded(s, f"{what}: size [m]", 0.0, MAX_SIZE, open_lo=True)
        elif self.shape == "sphere":
            _bounded(self.radius, f"{what}: radius [m]", 0.0, MAX_SIZE, open_lo=True)
        else:
            if self.mesh is None or Path(self.mesh).suffix.lower() not in MESH_FORMATS:
                raise ConfigurationError(f"{what}: a mesh tissue needs mesh = an "
                                         f"{' or '.join(MESH_FORMATS)} file, got {self.mesh!r}")
            if not Path(self.mesh).is_file():
                raise ConfigurationError(f"{what}: mesh file not found: {self.mesh}")
            for s in self.scale:
                _bounded(s, f"{what}: scale", 0.0, 1e3, open_lo=True)

    @classmethod
    def from_table(cls, table: Mapping[str, Any], pose: ArrayLike, base_dir: Path | None = None,
                   default_name: str = "tissue") -> Tissue:
        """A tissue from a scene's ``[[tissue]]`` table (``pose`` already read from it); a
        relative ``mesh`` is relative to ``base_dir``. ConfigurationError naming the key."""
        bad = sorted(set(table) - {"name", "shape", "pose", "size", "radius", "mesh", "scale",
                                   "stiffness", "damping"})
        if bad:
            raise ConfigurationError(f"tissue {table.get('name', default_name)!r}: unknown keys "
                                     f"{bad}")
        name = table.get("name", default_name)
        if "stiffness" not in table:
            raise ConfigurationError(f"tissue {name!r}: stiffness [N/m] is required")
        mesh = table.get("mesh")
        if mesh is not None:
            if not isinstance(mesh, str):
                raise ConfigurationError(f"tissue {name!r}: mesh must be a file name")
            mp = Path(mesh)
            mesh = mp if mp.is_absolute() or base_dir is None else base_dir / mp
        size = table.get("size")
        if size is not None and (not isinstance(size, list) or len(size) != 3):
            raise ConfigurationError(f"tissue {name!r}: size must be [x, y, z] [m]")
        scale = table.get("scale", [1.0, 1.0, 1.0])
        if not isinstance(scale, list) or len(scale) != 3:
            raise ConfigurationError(f"tissue {name!r}: scale must be [x, y, z]")
        return cls(name, table.get("shape", "box"), np.asarray(pose, dtype=float),
                   table["stiffness"], table.get("damping", 0.0),
                   None if size is None else tuple(size),
                   table.get("radius"), mesh, tuple(scale))

    def geom(self, parent: ET.Element, asset: ET.Element, meshes: dict[str, Path]) -> None:
        """The tissue as a body of ``parent`` (the world body), its mesh asset in ``asset``."""
        body = ET.SubElement(parent, "body", name=f"tissue/{self.name}")
        _place(body, np.asarray(self.pose, dtype=float))
        attrs = {"name": f"tissue/{self.name}", "contype": "0", "conaffinity": "0",
                 "group": "1", "rgba": _v(self.rgba)}
        if self.shape == "box":
            assert self.size is not None
            ET.SubElement(body, "geom", attrs, type="box", size=_v(np.asarray(self.size) / 2))
        elif self.shape == "sphere":
            assert self.radius is not None
            ET.SubElement(body, "geom", attrs, type="sphere", size=_f(self.radius))
        else:
            assert self.mesh is not None
            p = Path(self.mesh)
            fname = f"tissue_{_file_name(self.name)}{p.suffix.lower()}"
            meshes[fname] = p
            ET.SubElement(asset, "mesh", name=f"tissue/{self.name}", file=f"meshes/{fname}",
                          scale=_v(self.scale))
            ET.SubElement(body, "geom", attrs, type="mesh", mesh=f"tissue/{self.name}")


@dataclass(frozen=True)
class SceneMjcf:
    """A multi-arm MuJoCo model (:func:`scene_mjcf`).

    Attributes:
        xml: the MJCF text (meshes as ``meshes/<file>``, see ``meshes``).
        meshes: asset file name -> the file it copies.
        arms: arm name -> its single-arm export (gains, joint names).
        bases: arm name -> (4, 4) world_T_base.
        tissues: the tissue bodies.
    """

    xml: str
    meshes: dict[str, Path]
    arms: dict[str, MjcfModel]
    bases: dict[str, NDArray[np.float64]]
    tissues: tuple[Tissue, ...] = ()

    def compile(self) -> Any:
        """The model compiled by MuJoCo (``mujoco.MjModel``)."""
        with require("physics", "the MuJoCo export", needs="mujoco"):
            import mujoco
        try:
            return mujoco.MjModel.from_xml_string(
                self.xml, {f"meshes/{k}": p.read_bytes() for k, p in self.meshes.items()})
        except ValueError as e:
            raise RcmarmError(f"MuJoCo refused the scene model: {e}") from e

    def write(self, out_dir: str | os.PathLike, name: str = "scene") -> Path:
        """Write ``out_dir/<name>.xml`` and ``out_dir/meshes/*`` (each file whole); the XML's
        path."""
        return write_model(out_dir, name, self.xml, self.meshes)


def scene_mjcf(arms: Sequence[tuple[str, MjcfModel, ArrayLike]], tissues: Sequence[Tissue] = (),
               name: str = "scene") -> SceneMjcf:
    """One MuJoCo model of ``arms`` — ``(name, export, world_T_base (4, 4))``, each export a
    :func:`~rcmarm.export.to_mjcf` of the arm (with ``collision=`` for contacts) — and the
    ``tissues`` (module docstring). The compiler settings and options (timestep, gravity,
    integrator) are the first arm's; every arm must have the same.

    Raises:
        ConfigurationError: no arm, more than :data:`MAX_ARMS`, names not unique or with a
            '/', options that differ between the arms, a base that is no rigid transform.
    """
    if not arms:
        raise ConfigurationError("a scene model needs at least one arm")
    if len(arms) > MAX_ARMS:
        raise ConfigurationError(f"a scene model holds at most {MAX_ARMS} arms, got {len(arms)}")
    names = [a[0] for a in arms]
    if len(set(names)) != len(names) or not all(isinstance(n, str) and n and "/" not in n
                                                 for n in names):
        raise ConfigurationError(f"arm names must be unique non-empty strings without '/', got "
                                 f"{names}")
    if "tissue" in names:
        raise ConfigurationError("an arm may not be named 'tissue' (the tissue bodies' prefix)")
    tnames = [t.name for t in tissues]
    if len(set(tnames)) != len(tnames):
        raise ConfigurationError(f"tissue names must be unique, got {tnames}")
    root = ET.Element("mujoco", model=name)
    asset = ET.Element("asset")
    world = ET.Element("worldbody")
    sections: dict[str, ET.Element] = {k: ET.Element(k) for k in ("tendon", "equality",
                                                                   "actuator")}
    meshes: dict[str, Path] = {}
    bases: dict[str, NDArray[np.float64]] = {}
    all_bits = sum(1 << (i + 1) for i in range(len(arms)))
    first_option: str | None = None
    for i, (arm, mj, base) in enumerate(arms):
        X = np.asarray(base, dtype=float)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)) or not is_rotation(X[:3, :3]):
            raise ConfigurationError(f"arm {arm!r}: the base must be a rigid 4x4 transform")
        bases[arm] = X
        src = ET.fromstring(mj.xml)
        option = src.find("option")
        opt = ET.tostring(option, encoding="unicode").strip() if option is not None else ""
        if i == 0:
            first_option = opt
            for k in ("compiler", "option"):
                el = src.find(k)
                if el is not None:
                    root.append(el)
        elif opt != first_option:
            raise ConfigurationError(f"arm {arm!r}: its [dynamics] options ({opt}) differ from "
                                     f"arm {names[0]!r}'s ({first_option}): one model has one "
                                     f"timestep, gravity and integrator")
        pre = f"{arm}/"
        files = {}
        for el in src.iter():
            for key in _NAMED:
                if key in el.attrib:
                    el.set(key, pre + el.attrib[key])
            if el.tag == "mesh" and "file" in el.attrib:
                old = el.attrib["file"].removeprefix("meshes/")
                new = f"{_file_name(arm)}__{old}"
                files[old] = new
                el.set("file", f"meshes/{new}")
            if el.tag == "geom" and el.get("contype", "1") != "0":
                el.set("contype", str(1 << (i + 1)))
                el.set("conaffinity", str(1 | (all_bits & ~(1 << (i + 1)))))
        for old, new in files.items():
            meshes[new] = mj.meshes[old]
        for el in src.findall("asset/*"):
            asset.append(el)
        holder = ET.SubElement(world, "body", name=arm)  # the arm's base: fixed, no joint
        _place(holder, X)
        wb = src.find("worldbody")
        for el in list(wb) if wb is not None else []:
            holder.append(el)
        for k, sec in sections.items():
            part = src.find(k)
            if part is not None:
                sec.extend(list(part))
    for t in tissues:
        t.geom(world, asset, meshes)
    root.append(asset)
    root.append(world)
    for sec in sections.values():
        if len(sec):
            root.append(sec)
    ET.indent(root)
    return SceneMjcf(ET.tostring(root, encoding="unicode") + "\n", meshes,
                     {a[0]: a[1] for a in arms}, bases, tuple(tissues))
