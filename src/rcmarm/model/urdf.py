"""URDF parsing into plain, validated data (no kinematics here).

Handles files written by the SolidWorks URDF exporter: rotated link frames, axes such as
``0 0 -1``, float noise such as ``1E-17``, non-ASCII comments, ``package://`` mesh paths.
XML is parsed with :mod:`defusedxml`: no external entities, no entity-expansion bombs.

Hostile files are refused with a :class:`URDFError`: non-regular files (FIFO, device) and
files above :data:`rcmarm.arm_io.MAX_MODEL_BYTES` before they are read, origins too large for
finite kinematics, axes whose norm is 0 or not finite. Mesh files are only looked up inside the
model's folder and its own package (see :func:`resolve_mesh_path`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import stat
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, overload
from urllib.parse import unquote, urlparse
from xml.etree.ElementTree import Element

import defusedxml
import defusedxml.ElementTree as SafeET
import numpy as np
from numpy.typing import NDArray

from ..arm_io import MAX_MODEL_BYTES, read_bytes_limited
from ..exceptions import ArmDescriptionError, UnsupportedJointError, URDFError
from ..exceptions import RcmarmWarning as RcmarmWarning

__all__ = ["RcmarmWarning", "Inertial", "UrdfJoint", "UrdfLink", "UrdfModel", "Visual", "Mimic",
           "parse_urdf", "parse_urdf_string", "resolve_mesh_path", "limit_table",
           "override_limits", "warn_default_limits", "MAX_ORIGIN", "LIMIT_KEYS"]

SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
#: Largest |coordinate| of an ``<origin xyz>`` [m]: far beyond any arm, far below the numbers
#: whose sums along a chain (and products in a Jacobian) overflow to inf.
MAX_ORIGIN = 1e6
UNSUPPORTED_JOINT_TYPES = ("floating", "planar")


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
class Inertial:
    """One ``<inertial>``: ``mass`` [kg], the centre of mass frame ``origin`` (4, 4) in the
    link frame and the inertia ``inertia`` (3, 3) [kg m²] about the centre of mass, in that
    frame (symmetric, as written by ixx..izz)."""

    mass: float
    origin: NDArray[np.float64]
    inertia: NDArray[np.float64]


@dataclass(frozen=True)
class UrdfLink:
    name: str
    visuals: tuple[Visual, ...] = ()
    inertial: Inertial | None = None
    #: the ``<collision>`` elements, read as the visuals are (their mesh files are not
    #: warned about when missing: :func:`rcmarm.geometry.link_capsules` does, if it needs them)
    collisions: tuple[Visual, ...] = ()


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
    #: ``<dynamics damping friction>`` [N·m·s/rad or N·s/m; N·m or N] (None: not given)
    damping: float | None = None
    friction: float | None = None


@dataclass(frozen=True)
class UrdfModel:
    """A parsed URDF: links and joints in file order, validated as a tree with one root."""

    name: str
    links: tuple[UrdfLink, ...]
    joints: tuple[UrdfJoint, ...]
    root: str
    path: Path | None = None
    warnings: tuple[str, ...] = field(default=())
    #: ``(joint, "position" | "velocity")``: limits the file leaves at an exporter's "nothing
    #: entered" (``lower = upper = 0``, ``velocity = 0``), read as no limit. The
    #: :class:`rcmarm.Robot` warns once naming them (:func:`warn_default_limits`), less those an
    #: arm description's ``[limits]`` sets.
    default_limits: tuple[tuple[str, str], ...] = field(default=())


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
    if any(abs(v) > MAX_ORIGIN for v in xyz):
        raise URDFError(f"{what} origin xyz {el.get('xyz')!r} is too large (a coordinate above "
                        f"{MAX_ORIGIN:g} m): the poses would not be finite")
    X = _xyz_rpy_transform(xyz, rpy)
    if not np.all(np.isfinite(X)):
        raise URDFError(f"{what} origin: the transform of xyz {el.get('xyz')!r} rpy "
                        f"{el.get('rpy')!r} is not finite")
    return X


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


@dataclass(frozen=True)
class _MeshScope:
    """Where a model's mesh files may be read: its folder and its own package (resolved)."""

    base: Path
    roots: tuple[Path, ...]
    packages: Mapping[str, Path]  # package name -> the folder it is


def _package_xml_name(folder: Path) -> str | None:
    """The ``<name>`` in ``folder/package.xml`` (None without one)."""
    try:
        data = read_bytes_limited(folder / "package.xml", "package.xml", 1 << 20, URDFError)
    except URDFError:
        return None
    m = re.search(rb"<name>\s*([^<\s]+)\s*</name>", data)
    return m.group(1).decode("utf-8", "replace") if m else None


def ros_package_path() -> tuple[Path, ...]:
    """The folders of the ``ROS_PACKAGE_PATH`` environment variable (``:``-separated)."""
    raw = os.environ.get("ROS_PACKAGE_PATH", "")
    return tuple(Path(x) for x in raw.split(os.pathsep) if x.strip())


def _find_package(pkg: str, dirs: tuple[Path, ...]) -> Path | None:
    """The folder of package ``pkg`` in search folders (an arm description's
    ``package_dirs``, then ``ROS_PACKAGE_PATH``): a folder that is the package (named ``pkg``
    or its package.xml names it), or holds it one or two levels down (``D/pkg``,
    ``D/*/pkg``, as a ROS workspace's ``src``)."""
    for d in dirs:
        try:
            if not d.is_dir():
                continue
            if d.name == pkg or _package_xml_name(d) == pkg:
                return Path(os.path.realpath(d))
            if (d / pkg).is_dir():
                return Path(os.path.realpath(d / pkg))
            for sub in sorted(d.iterdir())[:1000]:
                if sub.is_dir() and (sub / pkg).is_dir():
                    return Path(os.path.realpath(sub / pkg))
        except OSError:
            continue
    return None


def _mesh_scope(base_dir: Path | None, package_names: set[str],
                package_dirs: tuple[Path, ...] = ()) -> _MeshScope:
    """The model's folder, the nearest enclosing package (a folder with a package.xml), and for
    each ``package://pkg`` the model names, the nearest enclosing folder named ``pkg`` or
    whose package.xml names ``pkg``; else the package found in ``package_dirs`` and then in
    ``ROS_PACKAGE_PATH`` (folders the user named: meshes are read there too)."""
    base = Path(os.path.realpath(base_dir if base_dir is not None else Path.cwd()))
    roots = [base]
    packages: dict[str, Path] = {}
    own: tuple[Path, str | None] | None = None
    for d in (base, *base.parents):
        if own is None and (d / "package.xml").is_file():
            own = (d, _package_xml_name(d))
            roots.append(d)
        for pkg in package_names:
            if pkg not in packages and (d.name == pkg or (own is not None and own[0] == d
                                                          and own[1] == pkg)):
                packages[pkg] = d
    search = (*package_dirs, *ros_package_path())
    for pkg in sorted(package_names - set(packages)):
        found = _find_package(pkg, search)
        if found is not None:
            packages[pkg] = found
    roots += packages.values()
    return _MeshScope(base, tuple(dict.fromkeys(roots)), packages)


def _regular_file(p: Path) -> bool:
    try:
        return stat.S_ISREG(os.stat(p).st_mode)
    except (OSError, ValueError):
        return False


def _confined(p: Path, scope: _MeshScope) -> Path | None:
    """``p`` with symlinks resolved if it lies inside one of the scope's roots, else None."""
    try:
        r = Path(os.path.realpath(p))
    except (OSError, ValueError):
        return None
    return r if any(r.is_relative_to(root) for root in scope.roots) else None


def _resolve_mesh(filename: str, scope: _MeshScope) -> tuple[Path | None, Path | None]:
    """``(found, refused)``: the mesh file inside the scope, or the path outside it that the
    reference leads to (never opened), or neither (not found)."""
    base = scope.base
    if filename.startswith("package://"):
        pkg, _, sub = filename[len("package://"):].partition("/")
        inside = ([scope.packages[pkg] / sub] if pkg in scope.packages else []) + [
            base / sub, base / pkg / sub]
        for c in inside:
            r = _confined(c, scope)
            if r is not None and _regular_file(r):
                return r, None
            if r is None and _regular_file(c):  # a symlink out of the scope
                return None, c
        # Where a package of another name was looked for before (ancestors): never read.
        for c in [*(d / pkg / sub for d in base.parents), base.parent / sub]:
            if _confined(c, scope) is None and _regular_file(c):
                return None, c
        return None, None
    if filename.startswith("file://"):
        p = Path(unquote(urlparse(filename).path))
    else:
        p = Path(filename)
    c = p if p.is_absolute() else base / p
    r = _confined(c, scope)
    if r is None:
        return None, c
    return (r if _regular_file(r) else None), None


def resolve_mesh_path(filename: str, base_dir: Path | None) -> Path | None:
    """Resolve a mesh reference: ``package://pkg/rest``, ``file://...`` or a path (relative
    to ``base_dir``, the URDF's folder; None: the current folder).

    Only files inside the model's folder and its own package are found: the nearest folder
    above it with a ``package.xml``, and for ``package://pkg/rest`` the nearest folder above it
    named ``pkg`` or whose package.xml names ``pkg`` (``D/rest``); a ``package://`` path is
    also looked up at ``urdf_dir/rest`` and ``urdf_dir/pkg/rest``. Symlinks are followed and
    must stay inside. Returns None if no such file exists or the path leads outside
    (:func:`parse_urdf` warns naming those).
    """
    names = {filename[len("package://"):].partition("/")[0]} if filename.startswith(
        "package://") else set()
    return _resolve_mesh(filename, _mesh_scope(base_dir, names))[0]


def _inertial(link_el: Element, link: str) -> Inertial | None:
    """The link's ``<inertial>`` (None without one): a mass >= 0 and finite inertia terms."""
    el = link_el.find("inertial")
    if el is None:
        return None
    what = f"link {link!r} inertial"
    m_el = el.find("mass")
    mass = _float(None if m_el is None else m_el.get("value"), f"{what} mass", 0.0)
    if mass < 0:
        raise URDFError(f"{what}: mass must be >= 0 kg, got {mass!r}")
    i_el = el.find("inertia")
    terms = {k: _float(None if i_el is None else i_el.get(k), f"{what} {k}", 0.0)
             for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    inertia = np.array([[terms["ixx"], terms["ixy"], terms["ixz"]],
                        [terms["ixy"], terms["iyy"], terms["iyz"]],
                        [terms["ixz"], terms["iyz"], terms["izz"]]])
    return Inertial(mass, _origin(el.find("origin"), what), inertia)


def _visuals(link_el: Element, scope: _MeshScope, materials: dict[str, _Rgba],
             missing: list[str], refused: list[str], tag: str = "visual"
             ) -> tuple[Visual, ...]:
    """The link's ``<visual>`` (or, ``tag="collision"``, ``<collision>``) elements."""
    out: list[Visual] = []
    lname = link_el.get("name")
    for v in link_el.findall(tag):
        origin = _origin(v.find("origin"), f"link {lname!r} {tag}")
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
            path, outside = _resolve_mesh(fn, scope)
            if outside is not None:
                refused.append(f"link {lname!r}: mesh {fn!r}" + (
                    f" -> {str(outside)!r}" if str(outside) != fn else ""))
            elif path is None:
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


def _joint(el: Element, notes: list[str], defaults: list[tuple[str, str]]) -> UrdfJoint:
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
        with np.errstate(over="ignore"):
            n = float(np.linalg.norm(axis))
        if not math.isfinite(n):
            raise URDFError(f"joint {name!r}: axis {axis.tolist()} is too large: its norm is "
                            "not finite")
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
                notes.append(f"joint {name!r}: limit lower = upper = 0 (exporter default); "
                             "treated as no position limit")
                defaults.append((name, "position"))
                lower, upper = -math.inf, math.inf
            elif lower > upper:
                raise URDFError(f"joint {name!r}: limit lower {lower} > upper {upper}")
    if lim is not None and jtype != "fixed":
        velocity = _float(lim.get("velocity"), f"joint {name!r} limit velocity", math.inf)
        effort = _float(lim.get("effort"), f"joint {name!r} limit effort", math.inf)
        if velocity < 0:
            raise URDFError(f"joint {name!r}: negative velocity limit {velocity}")
        if velocity == 0.0:  # exporter default: no velocity limit entered
            notes.append(f"joint {name!r}: limit velocity = 0 (exporter default); treated as "
                         "no velocity limit")
            defaults.append((name, "velocity"))
            velocity = math.inf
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
    damping = friction = None
    dyn = el.find("dynamics")
    if dyn is not None:
        damping = _float(dyn.get("damping"), f"joint {name!r} dynamics damping", 0.0)
        friction = _float(dyn.get("friction"), f"joint {name!r} dynamics friction", 0.0)
        if damping < 0 or friction < 0:
            raise URDFError(f"joint {name!r}: <dynamics> damping and friction must be >= 0, "
                            f"got {damping!r}, {friction!r}")
    return UrdfJoint(name, jtype, parent, child, origin, axis, lower, upper, velocity, effort,
                     mimic, damping, friction)


_XML_WS = re.compile(rb"[ \t\r\n]*")
_XML_ENCODING = re.compile(rb"""encoding\s*=\s*["']([A-Za-z0-9._-]+)["']""")
_ASCII_ENCODINGS = {"utf-8", "utf8", "us-ascii", "ascii", "iso-8859-1", "latin-1", "latin1"}


def _needs_defused_parser(text: str | bytes) -> bool:
    """False when the XML prolog (the XML declaration, comments, processing instructions
    before the root element) holds no ``<!DOCTYPE``, so that the document can declare no
    entity; True when it has one, or when this scan cannot tell (an encoding that is not
    ASCII-compatible, not XML). Linear: one pass with ``find``."""
    is_str = isinstance(text, str)
    t = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text
    i = 3 if t.startswith(b"\xef\xbb\xbf") else 0
    while True:
        m = _XML_WS.match(t, i)
        i = m.end() if m else i
        head = t[i:i + 4]
        if head.startswith(b"<?"):
            j = t.find(b"?>", i + 2)
            if j < 0:
                return True
            enc = _XML_ENCODING.search(t, i, j) if head == b"<?xm" else None
            # (text given as str is parsed as such: its declared encoding does not apply)
            if enc and not is_str and enc.group(1).decode().lower() not in _ASCII_ENCODINGS:
                return True  # a codec this scan cannot read: defusedxml decides
            i = j + 2
        elif head == b"<!--":
            j = t.find(b"-->", i + 4)
            if j < 0:
                return True
            i = j + 3
        else:  # the root element, or a DOCTYPE, or not XML
            return not (head[:1] == b"<" and head[1:2] not in (b"!", b""))


def _parse_xml(text: str | bytes) -> Element:
    """The root element. A document that can declare entities (a DOCTYPE) is parsed by
    :mod:`defusedxml`, which refuses them; one that cannot is parsed by the C parser in one
    piece: linear in the size (the pure-Python parser that defusedxml wraps feeds expat 1 MiB
    at a time, and expat 2.5 re-scans an unfinished token at each feed, so a 160 MB comment
    took 30 s)."""
    try:
        if _needs_defused_parser(text):
            return SafeET.fromstring(text)
        parser = ET.XMLParser()
        parser.feed(text)
        return parser.close()
    except defusedxml.DefusedXmlException as e:
        raise URDFError(f"unsafe XML refused ({type(e).__name__}): entities are not allowed") from e
    except ET.ParseError as e:
        raise URDFError(f"malformed XML: {e}") from e
    except LookupError as e:  # an encoding declaration naming no known codec
        raise URDFError(f"malformed XML: {e}") from e
    except (ValueError, RecursionError, MemoryError) as e:  # e.g. text that cannot be encoded
        raise URDFError(f"malformed XML: {type(e).__name__}: {e}") from e


def parse_urdf_string(text: str | bytes, base_dir: str | os.PathLike | None = None,
                      path: Path | None = None,
                      package_dirs: tuple[Path, ...] = ()) -> UrdfModel:
    """Parse URDF text. ``base_dir`` (default: the current folder) resolves relative and
    ``package://`` mesh paths, and bounds where mesh files are read (:func:`resolve_mesh_path`);
    a ``package://pkg`` not found there is looked for in ``package_dirs`` (an arm
    description's) and then in ``ROS_PACKAGE_PATH``.

    Raises:
        URDFError: malformed XML, entities, not a URDF, above :data:`MAX_MODEL_BYTES`, bad
            numbers (NaN, inf, origins above :data:`MAX_ORIGIN`), a zero or overflowing axis,
            not a tree.
    """
    if len(text) > MAX_MODEL_BYTES:
        raise URDFError(f"the URDF text has {len(text)} characters, above the limit of "
                        f"{MAX_MODEL_BYTES >> 20} MiB; refused")
    root = _parse_xml(text)
    if root.tag != "robot":
        raise URDFError(f"not a URDF: root element is <{root.tag}>, expected <robot>")
    notes: list[str] = []
    missing: list[str] = []
    refused: list[str] = []
    names = {fn[len("package://"):].partition("/")[0]
             for tag in ("visual", "collision")
             for m in root.findall(f"link/{tag}/geometry/mesh")
             if (fn := m.get("filename") or "").startswith("package://")}
    scope = _mesh_scope(Path(base_dir) if base_dir is not None else None, names,
                        tuple(package_dirs))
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
        links.append(UrdfLink(name, _visuals(le, scope, materials, missing, refused),
                              _inertial(le, name),
                              _visuals(le, scope, materials, [], [], tag="collision")))
    if not links:
        raise URDFError("the URDF has no <link>")
    if refused:
        # Never read: a model may only read files of its own folder and package.
        notes.extend(f"{r}: outside the model's folder and package; refused" for r in refused)
        shown = "; ".join(refused[:10]) + (" ..." if len(refused) > 10 else "")
        warnings.warn(f"{len(refused)} mesh path(s) lead outside the model's folder "
                      f"{str(scope.base)!r} and its package: refused, not read (drawn "
                      f"without them): {shown}", RcmarmWarning, stacklevel=3)
    if missing:
        # One warning for the file: a model without its meshes still has its kinematics.
        notes.extend(missing)
        warnings.warn(f"{len(missing)} mesh file(s) not found (drawn without them); first: "
                      f"{missing[0]}", RcmarmWarning, stacklevel=3)

    joints: list[UrdfJoint] = []
    seen_joints: set[str] = set()
    child_of: dict[str, str] = {}
    defaults: list[tuple[str, str]] = []
    for je in root.findall("joint"):
        j = _joint(je, notes, defaults)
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
                     tuple(notes), tuple(defaults))


def parse_urdf(path: str | os.PathLike,
               package_dirs: tuple[str | os.PathLike, ...] = ()) -> UrdfModel:
    """Parse a URDF file (UTF-8 assumed when the declaration names no encoding).
    ``package_dirs``: folders where ``package://`` meshes are looked for (after the model's
    own package, before ``ROS_PACKAGE_PATH``).

    A folder, a FIFO, a device or a file above :data:`MAX_MODEL_BYTES` is refused
    (:class:`URDFError`) before it is read.
    """
    p = Path(path)
    data = read_bytes_limited(p, "URDF file", MAX_MODEL_BYTES, URDFError)
    return parse_urdf_string(data, base_dir=p.resolve().parent, path=p.resolve(),
                             package_dirs=tuple(Path(d) for d in package_dirs))


# ---------------------------------------------------------------------------------- limits
#: The keys of an arm description's ``[limits]`` entry, ``Joint = { lower = ..., upper = ...,
#: velocity = ... }`` (any subset; [rad] or [m], [rad/s] or [m/s]).
LIMIT_KEYS = ("lower", "upper", "velocity")


def limit_table(raw: object, where: str = "[limits]") -> dict[str, dict[str, float]]:
    """An arm description's ``[limits]`` table, checked: per joint a table of
    :data:`LIMIT_KEYS` (at least one) holding numbers, not bools or strings; lower and upper
    not NaN (±inf: no bound), velocity > 0 (inf: none), lower <= upper. Whether the joints
    exist is checked against the URDF by :func:`override_limits`.

    Raises:
        ArmDescriptionError: naming ``where`` and the entry.
    """
    if not isinstance(raw, dict):
        raise ArmDescriptionError(f"{where}: [limits] must be a table of "
                                  "Joint = { lower = ..., upper = ..., velocity = ... }")
    out: dict[str, dict[str, float]] = {}
    for name, spec in raw.items():
        what = f"{where}: limits {name!r}"
        if not isinstance(spec, dict) or not spec:
            raise ArmDescriptionError(f"{what} must be a table {{ lower = ..., upper = ..., "
                                      f"velocity = ... }} with at least one of them, got "
                                      f"{spec!r}")
        extra = set(spec) - set(LIMIT_KEYS)
        if extra:
            raise ArmDescriptionError(f"{what}: unknown keys {sorted(extra)} (valid: "
                                      f"{', '.join(LIMIT_KEYS)})")
        vals: dict[str, float] = {}
        for k, v in spec.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ArmDescriptionError(f"{what}: {k} must be a number, got {v!r}"
                                          + (" (a bool)" if isinstance(v, bool) else ""))
            if math.isnan(v):
                raise ArmDescriptionError(f"{what}: {k} is NaN")
            vals[k] = float(v)
        if "velocity" in vals and not vals["velocity"] > 0:
            raise ArmDescriptionError(f"{what}: velocity must be > 0 (inf for no limit), got "
                                      f"{vals['velocity']:g}")
        if vals.get("lower", -math.inf) == math.inf or vals.get("upper", math.inf) == -math.inf:
            raise ArmDescriptionError(f"{what}: lower = inf or upper = -inf leaves no range")
        if vals.get("lower", -math.inf) > vals.get("upper", math.inf):
            raise ArmDescriptionError(f"{what}: lower {vals['lower']:g} > upper "
                                      f"{vals['upper']:g}")
        out[name] = vals
    return out


def override_limits(urdf: UrdfModel, overrides: Mapping[str, Mapping[str, float]]
                    ) -> UrdfModel:
    """The model with the limits of some joints replaced (an arm description's ``[limits]``,
    checked by :func:`limit_table`), before they map to the actuated joints: a coupled
    joint's limits bound its source through the coupling. The limits an entry sets are no
    longer :attr:`UrdfModel.default_limits`.

    Raises:
        ArmDescriptionError: a name that is no moving joint of the URDF (the message lists
            them), lower or upper for a continuous joint, or lower > upper once merged with
            the URDF's other bound.
    """
    if not overrides:
        return urdf
    checked = limit_table(dict(overrides), "the limits")
    by_name = {j.name: j for j in urdf.joints}
    moving = [j.name for j in urdf.joints if j.type != "fixed"]
    for name, spec in checked.items():
        j = by_name.get(name)
        if j is None or j.type == "fixed":
            what = "is a fixed joint" if j is not None else "is not a joint of the model"
            raise ArmDescriptionError(f"[limits] {name!r} {what}; joints with limits: "
                                      f"{', '.join(moving) or '(none)'}")
        if j.type == "continuous" and ("lower" in spec or "upper" in spec):
            raise ArmDescriptionError(f"[limits] {name!r} is a continuous joint: it has no "
                                      "position limits (velocity only; or make it revolute)")
        lo, hi = spec.get("lower", j.lower), spec.get("upper", j.upper)
        if lo > hi:
            raise ArmDescriptionError(f"[limits] {name!r}: lower {lo:g} > upper {hi:g} (with "
                                      "the URDF's other bound)")
        by_name[name] = dataclasses.replace(j, lower=lo, upper=hi,
                                            velocity=spec.get("velocity", j.velocity))
    kept = tuple((n, k) for n, k in urdf.default_limits
                 if not (n in checked and (k == "velocity" and "velocity" in checked[n]
                                           or k == "position" and ("lower" in checked[n]
                                                                   or "upper" in checked[n]))))
    return dataclasses.replace(urdf, joints=tuple(by_name[j.name] for j in urdf.joints),
                               default_limits=kept)


def warn_default_limits(urdf: UrdfModel, stacklevel: int = 2) -> None:
    """One :class:`RcmarmWarning` (attributed ``stacklevel`` frames up) naming every joint
    whose limits the file leaves at an exporter's default, read as no limit
    (:attr:`UrdfModel.default_limits`); nothing when there are none."""
    pos = [n for n, k in urdf.default_limits if k == "position"]
    vel = [n for n, k in urdf.default_limits if k == "velocity"]
    if not pos and not vel:
        return
    parts = ([f"lower = upper = 0 for {', '.join(pos)}: no position limit"] if pos else []) + (
        [f"velocity = 0 for {', '.join(vel)}: no velocity limit"] if vel else [])
    warnings.warn(f"limits left at the exporter's default (nothing entered) are read as "
                  f"unlimited: {'; '.join(parts)} (set them in the arm description's "
                  "[limits])", RcmarmWarning, stacklevel=stacklevel + 1)
