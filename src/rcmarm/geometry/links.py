"""Capsules fitted to the links' geometry: :func:`link_capsules` (issue #12).

A link's geometry, in its frame [m], is that of its URDF ``<collision>`` elements when it has
any, else of its ``<visual>`` elements: meshes (STL, and through trimesh Collada, OBJ, PLY,
glTF: the ``viz`` extra) and the primitives box, cylinder and sphere, with their origins and
scales (read and placed by :func:`rcmarm.geometry.meshes.visual_triangles`, imported on first use:
plain numpy, no drawing). When a ``<collision>`` mesh file is missing the link falls back to
its ``<visual>`` geometry, with a warning; when neither is complete the link is not fitted (a
capsule of part of a link would not bound it). :func:`rcmarm.geometry.fit.fit_capsule` fits
the capsule; the fits are cached per robot.
"""

from __future__ import annotations

import warnings
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ArmDescriptionError
from ..model.urdf import RcmarmWarning, Visual
from .fit import fit_capsule
from .primitives import Capsule, _tuple3

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["link_capsules", "LinkFit", "fit_link"]


@dataclass(frozen=True)
class LinkFit:
    """The fit of one link: its ``capsule`` (radius without margin; None when the link has no
    usable geometry), the ``source`` (``"collision"`` or ``"visual"``, None without geometry),
    the ``vertices`` fitted ((N, 3) in the link frame [m], None without a capsule) and
    ``problem``: why there is no capsule, or what was worked around (a missing collision
    mesh), "" when nothing; ``missing`` the mesh files that could not be read."""

    capsule: Capsule | None
    source: str | None
    vertices: NDArray[np.float64] | None
    problem: str = ""
    missing: tuple[str, ...] = ()


_FITS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
#: why a mesh file is reported missing
_WHY = "not found, outside the model's folder and package, or of no readable format"


def _triangles(parts: Sequence[Visual]) -> tuple[NDArray[np.float64] | None, list[str]]:
    """All the elements' triangles in the link frame, or None with the unreadable files."""
    from .meshes import visual_triangles  # the mesh readers (numpy; trimesh for .dae...)

    tris, bad = [], []
    for v in parts:
        t = visual_triangles(v)
        if t is None:
            bad.append(str(v.path if v.path is not None else v.filename))
        elif len(t):
            tris.append(t)
    if bad:
        return None, bad
    return (np.concatenate(tris).reshape(-1, 3) if tris else np.zeros((0, 3))), []


def fit_link(robot: Robot, name: str) -> LinkFit:
    """The capsule of link ``name`` (a frame of ``robot`` with a URDF link), fitted to its
    geometry in its own frame (module docstring). Cached per robot."""
    cache = _FITS.setdefault(robot, {})
    if name in cache:
        return cache[name]
    links = {lk.name: lk for lk in robot.urdf.links}
    link = links.get(name)
    fit = LinkFit(None, None, None, "no geometry (no <collision> or <visual>)")
    if link is not None:
        notes: list[str] = []
        missing: list[str] = []
        for source, parts in (("collision", link.collisions), ("visual", link.visuals)):
            if not parts:
                continue
            V, bad = _triangles(parts)
            if V is None:
                notes.append(f"{source} mesh {bad[0]!r} missing ({_WHY})")
                missing += [m for m in bad if m not in missing]
                continue
            if len(V) == 0 or float(np.max(np.ptp(V, axis=0))) == 0.0:
                notes.append(f"{source} geometry of zero size")
                continue
            a, b, r = fit_capsule(V)
            cap = Capsule(name, robot.frame_id(name), _tuple3(a), _tuple3(b), float(r))
            fit = LinkFit(cap, source, V, "; ".join(notes), tuple(missing))
            break
        else:
            if notes:
                fit = LinkFit(None, None, None, "; ".join(notes), tuple(missing))
    cache[name] = fit
    return fit


def _inflate(c: Capsule, margin: float) -> Capsule:
    return Capsule(c.name, c.frame, c.a, c.b, c.radius + margin)


def link_capsules(robot: Robot, links: Sequence[str] | None = None,
                  margin: float = 0.0, *, context: str = "") -> tuple[Capsule, ...]:
    """Capsules fitted to the links' geometry, in each link's frame [m]
    (:func:`rcmarm.geometry.fit.fit_capsule` of the link's ``<collision>`` geometry, else its
    ``<visual>`` geometry; named after the link).

    Args:
        robot: the robot (its URDF's links).
        links: the link names to fit, each must have geometry (ArmDescriptionError naming the
            link and the problem: no geometry, a missing mesh file); None: every link with
            geometry, in the URDF's order, skipping the others (a :class:`RcmarmWarning`
            names the links skipped for a missing or unreadable mesh file).
        margin: [m] ≥ 0 added to every fitted radius.
        context: a prefix for the error messages, ``{link}`` standing for the link's name
            (:func:`arm_capsules` names the TOML entry).

    Raises:
        ArmDescriptionError: as above, or a link ``robot`` does not have, or a bad margin.
        MissingDependencyError: a Collada/OBJ/... mesh without the ``viz`` extra (trimesh).
    """
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not (
            np.isfinite(margin) and margin >= 0):
        raise ArmDescriptionError(f"capsule margin must be a number >= 0 [m], got {margin!r}")
    names = [lk.name for lk in robot.urdf.links]
    out: list[Capsule] = []
    if links is not None:
        for n in links:
            where = context.format(link=n)
            if n not in names:
                raise ArmDescriptionError(f"{where}the robot has no link {n!r} (links: "
                                          f"{', '.join(names)})")
            f = fit_link(robot, n)
            if f.capsule is None:
                raise ArmDescriptionError(f"{where}link {n!r} has no complete geometry to fit a "
                                          f"capsule to: {f.problem}")
            _warn_fallback(robot, [f])
            out.append(_inflate(f.capsule, margin))
        return tuple(out)
    fits = [fit_link(robot, n) for n in names]
    _warn_fallback(robot, fits)
    skipped = [f"{n} ({', '.join(map(repr, f.missing))})"
               for n, f in zip(names, fits, strict=True) if f.capsule is None and f.missing]
    if skipped:
        _warn_once(robot, "skipped", f"no capsule fitted for {len(skipped)} link(s) whose mesh "
                   f"files are missing ({_WHY}): {'; '.join(skipped)}")
    return tuple(_inflate(f.capsule, margin) for f in fits if f.capsule is not None)


def _warn_fallback(robot: Robot, fits: Sequence[LinkFit]) -> None:
    for f in fits:
        if f.capsule is not None and f.problem:
            _warn_once(robot, f"fallback {f.capsule.name}", f"link {f.capsule.name!r}: "
                       f"{f.problem}; its capsule is fitted to its <{f.source}> geometry")


_WARNED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _warn_once(robot: Robot, key: str, message: str) -> None:
    """One warning per robot and kind (the capsules are built again at every controller
    reset)."""
    done = _WARNED.setdefault(robot, set())
    if key not in done:
        done.add(key)
        warnings.warn(message, RcmarmWarning, stacklevel=4)
