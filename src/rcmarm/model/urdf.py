"""URDF parsing into plain, validated data (no kinematics here).

Handles files written by the SolidWorks URDF exporter: rotated link frames, axes such as
``0 0 -1``, float noise such as ``1E-17``, non-ASCII comments, ``package://`` mesh paths.
XML is parsed with :mod:`defusedxml`: no external entities, no entity-expansion bombs.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, overload
from urllib.parse import unquote, urlparse
from xml.etree.ElementTree import Element

import defusedxml
import defusedxml.ElementTree as SafeET
import numpy as np
from numpy.typing import NDArray

from ..exceptions import UnsupportedJointError, URDFError

__all__ = ["RcmarmWarning", "UrdfJoint", "UrdfLink", "UrdfModel", "Visual", "Mimic",
           "parse_urdf", "parse_urdf_string"]

SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
UNSUPPORTED_JOINT_TYPES = ("floating", "planar")


class RcmarmWarning(UserWarning):
    """Something rcmarm accepted but that the user should know about (a missing mesh...)."""


@dataclass(frozen=True)
class Mimic:
    """``<mimic joint multiplier offset>``: q_this = multiplier · q_joint + offset."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Visual:
    """One ``<visual>``: geometry kind ``mesh|box|cylinder|sphere`` with its pose in the link."""

    kind: str
    origin: NDArray[np.float64]  # (4, 4) X_link_visual
    filename: str | None = None  # as written in the URDF
    path: Path | None = None  # resolved mesh file, None when not found
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    size: tuple[float, float, float] | None = None  # box [m]
    radius: float | None = None  # cylinder / sphere [m]
    length: float | None = None  # cylinder [m]
    rgba: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class UrdfLink:
    name: str
    visuals: tuple[Visual, ...] = ()


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>``. ``axis`` is a unit vector in the joint (child link) frame."""

    name: str
    type: str
    parent: str
    child: str
    origin: NDArray[np.float64]  # (4, 4) X_parent_joint at q = 0
    axis: NDArray[np.float64]  # (3,)
    lower: float = -math.inf  # [rad] or [m]
    upper: float = math.inf
    velocity: float = math.inf  # [rad/s] or [m/s]
    effort: float = math.inf
    mimic: Mimic | None = None


@dataclass(frozen=True)
class UrdfModel:
    """A parsed URDF: links and joints in file order, validated as a tree with one root."""

    name: str
    links: tuple[UrdfLink, ...]
    joints: tuple[UrdfJoint, ...]
    root: str
    path: Path | None = None
    warnings: tuple[str, ...] = field(default=())


_Rgba = tuple[float, float, float, float]


@overload
def _floats(text: str | None, n: Literal[3], what: str,
            default: tuple[float, float, float]) -> tuple[float, float, float]: ...
@overload
def _floats(text: str | None, n: Literal[4], what: str, default: _Rgba) -> _Rgba: ...
def _floats(text: str | None, n: int, what: str, default: tuple[float, ...]) -> tuple[float, ...]:
    """``n`` finite numbers from ``text`` (``default`` when the attribute is absent)."""
    if text is None:
        return default
    parts = text.split()
    if len(parts) != n:
        raise URDFError(f"{what}: expected {n} numbers, got {text!r}")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise URDFError(f"{what}: not a number in {text!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise URDFError(f"{what}: NaN or inf in {text!r}")
    return vals


def _float(text: str | None, what: str, default: float) -> float:
    if text is None or text.strip() == "":
        return default
    try:
        v = float(text)
    except ValueError:
        raise URDFError(f"{what}: not a number: {text!r}") from None
    if not math.isfinite(v):
        raise URDFError(f"{what}: NaN or inf: {text!r}")
    return v


def _origin(el: Element | None, what: str) -> NDArray[np.float64]:
    if el is None:
        return np.eye(4)
    xyz = _floats(el.get("xyz"), 3, f"{what} origin xyz", (0.0, 0.0, 0.0))
    rpy = _floats(el.get("rpy"), 3, f"{what} origin rpy", (0.0, 0.0, 0.0))
    return _xyz_rpy_transform(xyz, rpy)


def _xyz_rpy_transform(xyz: tuple[float, ...], rpy: tuple[float, ...]) -> NDArray[np.float64]:
    """``[Rz(y) Ry(p) Rx(r), xyz; 0, 1]`` (eq. 3): the same product as
    :func:`rcmarm.kinematics.se3.transform_from_xyz_rpy`, kept here so that the model layer
    does not import the kinematics layer."""
    (cr, sr), (cp, sp), (cy, sy) = ((np.cos(a), np.sin(a)) for a in rpy)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    X = np.eye(4)
    X[:3, :3] = Rz @ Ry @ Rx
    X[:3, 3] = xyz
    return X


def resolve_mesh_path(filename: str, base_dir: Path | None) -> Path | None:
    """Resolve a mesh reference: ``package://pkg/rest``, ``file://...`` or a relative path.

    ``package://pkg/rest`` is looked up, in order, at ``D/rest`` for an ancestor ``D`` of the
    URDF's folder named ``pkg``, at ``D/pkg/rest`` for any ancestor ``D``, and at
    ``urdf_dir/rest`` and ``urdf_dir/../rest``. Returns None if no file exists.
    """
    base = base_dir if base_dir is not None else Path.cwd()
    candidates: list[Path] = []
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg, _, sub = rest.partition("/")
        for d in (base, *base.parents):
            if d.name == pkg:
                candidates.append(d / sub)
            candidates.append(d / pkg / sub)
        candidates += [base / sub, base.parent / sub]
    elif filename.startswith("file://"):
        p = Path(unquote(urlparse(filename).path))
        candidates.append(p if p.is_absolute() else base / p)
    else:
        p = Path(filename)
        candidates.append(p if p.is_absolute() else base / p)
    for c in candidates:
        if c.is_file():
            return c
    return None


def _visuals(link_el: Element, base_dir: Path | None, materials: dict[str, _Rgba],
             missing: list[str]) -> tuple[Visual, ...]:
    out: list[Visual] = []
    lname = link_el.get("name")
    for v in link_el.findall("visual"):
        origin = _origin(v.find("origin"), f"link {lname!r} visual")
        geom = v.find("geometry")
        if geom is None or len(geom) == 0:
            continue
        g = geom[0]
        rgba: _Rgba | None = None
        mat = v.find("material")
        if mat is not None:
            c = mat.find("color")
            mname = mat.get("name")
            if c is not None:
                rgba = _floats(c.get("rgba"), 4, f"link {lname!r} material", (0.7,) * 4)
            elif mname is not None and mname in materials:
                rgba = materials[mname]
        if g.tag == "mesh":
            fn = g.get("filename")
            if not fn:
                raise URDFError(f"link {lname!r}: <mesh> without filename")
            path = resolve_mesh_path(fn, base_dir)
            if path is None:
                missing.append(f"link {lname!r}: mesh {fn!r} not found")
            scale = _floats(g.get("scale"), 3, f"link {lname!r} mesh scale", (1.0, 1.0, 1.0))
            out.append(Visual("mesh", origin, fn, path, scale=scale, rgba=rgba))
        elif g.tag == "box":
            size = _floats(g.get("size"), 3, f"link {lname!r} box size", (0.0, 0.0, 0.0))
            out.append(Visual("box", origin, size=size, rgba=rgba))
        elif g.tag == "cylinder":
            out.append(Visual("cylinder", origin,
                              radius=_float(g.get("radius"), f"link {lname!r} radius", 0.0),
                              length=_float(g.get("length"), f"link {lname!r} length", 0.0),
                              rgba=rgba))
        elif g.tag == "sphere":
            out.append(Visual("sphere", origin,
                              radius=_float(g.get("radius"), f"link {lname!r} radius", 0.0),
                              rgba=rgba))
    return tuple(out)


def _joint(el: Element, notes: list[str]) -> UrdfJoint:
    name = el.get("name")
    if not name:
        raise URDFError("a <joint> has no name")
    jtype = el.get("type")
    if jtype in UNSUPPORTED_JOINT_TYPES:
        raise UnsupportedJointError(
            f"joint {name!r}: unsupported joint type {jtype!r} "
            f"(supported: {', '.join(SUPPORTED_JOINT_TYPES)})")
    if jtype not in SUPPORTED_JOINT_TYPES:
        raise URDFError(f"joint {name!r}: unknown joint type {jtype!r} "
                        f"(supported: {', '.join(SUPPORTED_JOINT_TYPES)})")
    parent_el, child_el = el.find("parent"), el.find("child")
    parent = parent_el.get("link") if parent_el is not None else None
    if not parent:
        raise URDFError(f"joint {name!r}: missing <parent link=...>")
    child = child_el.get("link") if child_el is not None else None
    if not child:
        raise URDFError(f"joint {name!r}: missing <child link=...>")
    origin = _origin(el.find("origin"), f"joint {name!r}")
    axis = np.array([1.0, 0.0, 0.0])
    if jtype != "fixed":
        ax_el = el.find("axis")
        if ax_el is not None:
            axis = np.array(_floats(ax_el.get("xyz"), 3, f"joint {name!r} axis", (1.0, 0.0, 0.0)))
        n = float(np.linalg.norm(axis))
        if n < 1e-9:
            raise URDFError(f"joint {name!r}: zero axis {axis.tolist()}")
        axis = axis / n  # axes with CAD noise (e.g. "-1 -2.4e-06 4.1e-06") are kept as written
    lower, upper = -math.inf, math.inf
    velocity, effort = math.inf, math.inf
    lim = el.find("limit")
    if jtype in ("revolute", "prismatic"):
        if lim is None:
            msg = f"joint {name!r}: {jtype} joint without <limit>; treated as unlimited"
            notes.append(msg)
            warnings.warn(msg, RcmarmWarning, stacklevel=3)
        else:
            lower = _float(lim.get("lower"), f"joint {name!r} limit lower", 0.0)
            upper = _float(lim.get("upper"), f"joint {name!r} limit upper", 0.0)
            if lower == 0.0 and upper == 0.0:
                # The SolidWorks exporter writes lower = upper = 0 when no limit was entered.
                msg = (f"joint {name!r}: limit lower = upper = 0 (exporter default); "
                       "treated as no position limit")
                notes.append(msg)
                warnings.warn(msg, RcmarmWarning, stacklevel=3)
                lower, upper = -math.inf, math.inf
            elif lower > upper:
                raise URDFError(f"joint {name!r}: limit lower {lower} > upper {upper}")
    if lim is not None and jtype != "fixed":
        velocity = _float(lim.get("velocity"), f"joint {name!r} limit velocity", math.inf)
        effort = _float(lim.get("effort"), f"joint {name!r} limit effort", math.inf)
        if velocity < 0:
            raise URDFError(f"joint {name!r}: negative velocity limit {velocity}")
        if velocity == 0.0:
            velocity = math.inf  # exporter default: no velocity limit entered
    mimic = None
    m = el.find("mimic")
    if m is not None:
        src = m.get("joint")
        if not src:
            raise URDFError(f"joint {name!r}: <mimic> without joint attribute")
        if jtype == "fixed":
            raise URDFError(f"joint {name!r}: a fixed joint cannot mimic {src!r}")
        mimic = Mimic(src, _float(m.get("multiplier"), f"joint {name!r} mimic multiplier", 1.0),
                      _float(m.get("offset"), f"joint {name!r} mimic offset", 0.0))
    return UrdfJoint(name, jtype, parent, child, origin, axis, lower, upper, velocity, effort,
                     mimic)


def parse_urdf_string(text: str | bytes, base_dir: str | os.PathLike | None = None,
                      path: Path | None = None) -> UrdfModel:
    """Parse URDF text. ``base_dir`` resolves relative and ``package://`` mesh paths."""
    try:
        root = SafeET.fromstring(text)
    except defusedxml.DefusedXmlException as e:
        raise URDFError(f"unsafe XML refused ({type(e).__name__}): entities are not allowed") from e
    except SafeET.ParseError as e:
        raise URDFError(f"malformed XML: {e}") from e
    if root.tag != "robot":
        raise URDFError(f"not a URDF: root element is <{root.tag}>, expected <robot>")
    notes: list[str] = []
    missing: list[str] = []
    base = Path(base_dir) if base_dir is not None else None
    materials: dict[str, _Rgba] = {}
    for mat in root.findall("material"):
        c = mat.find("color")
        mname = mat.get("name")
        if mname and c is not None:
            materials[mname] = _floats(c.get("rgba"), 4, "material", (0.7,) * 4)

    links: list[UrdfLink] = []
    seen_links: set[str] = set()
    for le in root.findall("link"):
        name = le.get("name")
        if not name:
            raise URDFError("a <link> has no name")
        if name in seen_links:
            raise URDFError(f"duplicate link name {name!r}")
        seen_links.add(name)
        links.append(UrdfLink(name, _visuals(le, base, materials, missing)))
    if not links:
        raise URDFError("the URDF has no <link>")
    if missing:
        # One warning for the file: a model without its meshes still has its kinematics.
        notes.extend(missing)
        warnings.warn(f"{len(missing)} mesh file(s) not found (drawn without them); first: "
                      f"{missing[0]}", RcmarmWarning, stacklevel=3)

    joints: list[UrdfJoint] = []
    seen_joints: set[str] = set()
    child_of: dict[str, str] = {}
    for je in root.findall("joint"):
        j = _joint(je, notes)
        if j.name in seen_joints:
            raise URDFError(f"duplicate joint name {j.name!r}")
        seen_joints.add(j.name)
        for end in (j.parent, j.child):
            if end not in seen_links:
                raise URDFError(f"joint {j.name!r}: link {end!r} does not exist")
        if j.child in child_of:
            raise URDFError(f"link {j.child!r} has two parent joints: "
                            f"{child_of[j.child]!r} and {j.name!r}")
        if j.parent == j.child:
            raise URDFError(f"joint {j.name!r}: parent and child are the same link {j.child!r}")
        child_of[j.child] = j.name
        joints.append(j)

    roots = [lk.name for lk in links if lk.name not in child_of]
    if not roots:
        raise URDFError("the joints form a cycle: no root link")
    if len(roots) > 1:
        raise URDFError(f"the URDF has {len(roots)} root links {roots}; a URDF is a tree "
                        "with one root")
    # Every link must be reachable from the root (otherwise there is a cycle elsewhere).
    children: dict[str, list[str]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j.child)
    reached, stack = {roots[0]}, [roots[0]]
    while stack:
        for ch in children.get(stack.pop(), []):
            reached.add(ch)
            stack.append(ch)
    if len(reached) != len(links):
        lost = sorted(set(seen_links) - reached)
        raise URDFError(f"the joints form a cycle: links {lost} are not reachable from the "
                        f"root {roots[0]!r}")
    return UrdfModel(root.get("name", ""), tuple(links), tuple(joints), roots[0], path,
                     tuple(notes))


def parse_urdf(path: str | os.PathLike) -> UrdfModel:
    """Parse a URDF file (UTF-8 assumed when the declaration names no encoding)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise URDFError(f"URDF file not found: {p}") from None
    except OSError as e:
        raise URDFError(f"cannot read URDF {p}: {e}") from None
    return parse_urdf_string(data, base_dir=p.resolve().parent, path=p.resolve())
