"""Link geometry as plain triangle soups: mesh reading (STL here; Collada ``.dae``, OBJ, PLY,
glTF through trimesh), URDF primitive triangulation, and capsules along the links of a model
whose meshes are missing.

Every function here returns triangles as a float64 array of shape (F, 3, 3): F triangles, 3
vertices each, xyz [m] (as stored in the file, or in the link frame for :func:`link_geometry`).
Nothing here depends on matplotlib, so a web viewer can use the same geometry, and the capsule
fits of :mod:`rcmarm.geometry.links` read the same meshes (``rcmarm.viz.meshes`` names the
same functions).
"""

from __future__ import annotations

import functools
import os
import re
import stat
import warnings
import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..arm_io import MAX_MESH_BYTES, read_bytes_limited
from ..exceptions import MeshError as MeshError
from ..exceptions import RcmarmWarning
from ..model.urdf import Visual

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["MeshError", "load_stl", "parse_stl", "load_mesh", "link_geometry",
           "visual_triangles", "box_triangles", "cylinder_triangles", "sphere_triangles",
           "capsule_triangles", "stick_geometry", "transform_triangles", "MESH_SUFFIXES"]

#: The mesh files rcmarm reads: STL (its own reader), and through trimesh (the ``viz`` extra,
#: Collada with pycollada) Collada, Wavefront OBJ, PLY, glTF and OFF.
MESH_SUFFIXES = (".stl", ".dae", ".obj", ".ply", ".glb", ".gltf", ".off")

# Binary STL: 80-byte header, uint32 facet count, then 50 bytes per facet.
_STL_FACET = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
_HEADER = 84
_VERTEX_RE = re.compile(rb"^\s*vertex\s+(\S+)\s+(\S+)\s+(\S+)\s*$", re.MULTILINE)


def _parse_binary(data: bytes) -> NDArray[np.float64]:
    n = int(np.frombuffer(data, "<u4", count=1, offset=80)[0])
    facets = np.frombuffer(data, _STL_FACET, count=n, offset=_HEADER)
    return facets["v"].astype(np.float64)  # (n, 3, 3)


def _parse_ascii(data: bytes, name: str) -> NDArray[np.float64]:
    raw = _VERTEX_RE.findall(data)
    n_end = len(re.findall(rb"^\s*endfacet\b", data, re.MULTILINE))
    if len(raw) != 3 * n_end:
        raise MeshError(f"{name}: ASCII STL with {n_end} facets but {len(raw)} vertices "
                        "(expected 3 per facet); the file is truncated or corrupt")
    if n_end == 0 and not re.search(rb"^\s*endsolid\b", data, re.MULTILINE):
        raise MeshError(f"{name}: ASCII STL without facets or 'endsolid'; truncated or corrupt")
    try:
        v = np.array([[float(x) for x in xyz] for xyz in raw], dtype=np.float64)
    except ValueError:
        raise MeshError(f"{name}: ASCII STL holds a vertex that is not three numbers") from None
    return v.reshape(-1, 3, 3)


def parse_stl(data: bytes, name: str = "<bytes>") -> NDArray[np.float64]:
    """Triangles (F, 3, 3) of STL file content, binary or ASCII. Raises :class:`MeshError`."""
    if len(data) >= _HEADER:
        n = int(np.frombuffer(data, "<u4", count=1, offset=80)[0])
        if len(data) == _HEADER + 50 * n:
            # Binary wins even if the header starts with "solid" (many exporters write that).
            tris = _parse_binary(data)
            if not np.all(np.isfinite(tris)):
                raise MeshError(f"{name}: binary STL holds NaN or inf vertices")
            return tris
    head = data[:1024].lstrip()
    if head[:5].lower() == b"solid" and b"\0" not in head:
        tris = _parse_ascii(data, name)
        if not np.all(np.isfinite(tris)):
            raise MeshError(f"{name}: ASCII STL holds NaN or inf vertices")
        return tris
    if len(data) >= _HEADER:
        n = int(np.frombuffer(data, "<u4", count=1, offset=80)[0])
        raise MeshError(f"{name}: not an STL file: a binary STL with {n} facets has "
                        f"{_HEADER + 50 * n} bytes, got {len(data)}, and it does not start "
                        "with 'solid' (ASCII STL)")
    raise MeshError(f"{name}: not an STL file ({len(data)} bytes; expected a binary STL of "
                    f"at least {_HEADER} bytes or ASCII STL starting with 'solid')")


def _mesh_stat(p: Path) -> os.stat_result:
    """``p``'s stat, after the checks made before any read: a regular file, at most
    MAX_MESH_BYTES (else MeshError naming the reason)."""
    try:
        st = p.stat()
    except (OSError, ValueError) as e:
        raise MeshError(f"cannot read mesh {p}: {e}") from None
    if not stat.S_ISREG(st.st_mode) or st.st_size > MAX_MESH_BYTES:
        read_bytes_limited(p, "mesh", MAX_MESH_BYTES, MeshError)  # raises, naming the reason
    return st


@functools.lru_cache(maxsize=256)
def _load_stl_cached(path: str, mtime_ns: int, size: int) -> NDArray[np.float64]:
    # Keyed on mtime and size too, so a regenerated mesh file is read again.
    data = read_bytes_limited(path, "mesh", MAX_MESH_BYTES, MeshError)
    tris = parse_stl(data, path)
    tris.setflags(write=False)
    return tris


def load_stl(path: str | os.PathLike) -> NDArray[np.float64]:
    """Read an STL file (binary or ASCII) as triangles (F, 3, 3) [file units, usually m].

    Raises:
        MeshError: (a :class:`rcmarm.RcmarmError`) the file is missing, truncated or not STL,
            not a regular file (a FIFO, a device) or above :data:`rcmarm.arm_io.MAX_MESH_BYTES`
            (both refused before reading).
    """
    p = Path(path)
    st = _mesh_stat(p)
    return _load_stl_cached(str(p.resolve()), st.st_mtime_ns, st.st_size).copy()


@functools.lru_cache(maxsize=256)
def _load_trimesh_cached(path: str, mtime_ns: int, size: int) -> NDArray[np.float64]:
    from .._optional import require

    with require("viz", f"reading {Path(path).suffix} meshes", needs="trimesh"):
        import trimesh
    if path.lower().endswith(".dae"):
        with require("viz", "reading Collada (.dae) meshes", needs="pycollada"):
            import collada  # noqa: F401  (trimesh's Collada reader)
    try:
        loaded: Any = trimesh.load(path, force="mesh", process=False)
        tris = np.asarray(loaded.triangles, dtype=np.float64).reshape(-1, 3, 3)
    except MeshError:
        raise
    except Exception as e:  # trimesh and its readers raise anything on a broken file
        raise MeshError(f"{path}: unreadable mesh ({type(e).__name__}: {e})") from None
    if not np.all(np.isfinite(tris)):
        raise MeshError(f"{path}: mesh holds NaN or inf vertices")
    tris.setflags(write=False)
    return tris


def load_mesh(path: str | os.PathLike) -> NDArray[np.float64]:
    """Read a mesh file as triangles (F, 3, 3) [file units]: STL with rcmarm's reader, the
    other :data:`MESH_SUFFIXES` through trimesh (Collada in the units its ``<unit>`` says,
    converted by trimesh). The size limit :data:`rcmarm.arm_io.MAX_MESH_BYTES` and the
    regular-file check apply before anything is read.

    Raises:
        MeshError: missing, too large, not a regular file, an unknown suffix, unreadable.
        MissingDependencyError: trimesh (or pycollada for ``.dae``) is not installed.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".stl":
        return load_stl(p)
    if suffix not in MESH_SUFFIXES:
        raise MeshError(f"{p}: unknown mesh format {suffix!r}; readable: "
                        f"{', '.join(MESH_SUFFIXES)}")
    st = _mesh_stat(p)
    return _load_trimesh_cached(str(p.resolve()), st.st_mtime_ns, st.st_size).copy()


# ---------------------------------------------------------------------------------- primitives
def _quads_to_tris(quads: NDArray[np.float64]) -> NDArray[np.float64]:
    """Split quads (Q, 4, 3), corners counter-clockwise, into triangles (2Q, 3, 3)."""
    a = quads[:, [0, 1, 2]]
    b = quads[:, [0, 2, 3]]
    return np.concatenate([a, b])


def box_triangles(size: tuple[float, float, float]) -> NDArray[np.float64]:
    """A box of edge lengths ``size`` (x, y, z) [m] centred at the origin: (12, 3, 3)."""
    h = np.asarray(size, dtype=float) / 2
    quads = []
    for k in range(3):  # the two faces whose normal is ±axis k
        i, j = (k + 1) % 3, (k + 2) % 3
        for sgn in (1.0, -1.0):
            c = np.zeros(3)
            c[k] = sgn * h[k]
            a, b = np.zeros(3), np.zeros(3)
            a[i], b[j] = h[i], h[j]
            q = [c - a - b, c + a - b, c + a + b, c - a + b]
            quads.append(q if sgn > 0 else q[::-1])  # counter-clockwise seen from outside
    return _quads_to_tris(np.array(quads))


def cylinder_triangles(radius: float, length: float, n: int = 24) -> NDArray[np.float64]:
    """A closed cylinder along z, centred at the origin (URDF convention): (4n, 3, 3)."""
    ang = 2 * np.pi * np.arange(n + 1) / n
    ring = np.column_stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(n + 1)])
    lo, hi = ring - [0, 0, length / 2], ring + [0, 0, length / 2]
    side = np.stack([lo[:-1], lo[1:], hi[1:], hi[:-1]], axis=1)  # (n, 4, 3)
    c_lo, c_hi = np.array([0, 0, -length / 2]), np.array([0, 0, length / 2])
    top = np.stack([np.broadcast_to(c_hi, (n, 3)), hi[:-1], hi[1:]], axis=1)
    bottom = np.stack([np.broadcast_to(c_lo, (n, 3)), lo[1:], lo[:-1]], axis=1)
    return np.concatenate([_quads_to_tris(side), top, bottom])


def sphere_triangles(radius: float, n_lat: int = 12, n_lon: int = 24) -> NDArray[np.float64]:
    """A UV sphere centred at the origin: (2 n_lon (n_lat − 1), 3, 3)."""
    th = np.linspace(0.0, np.pi, n_lat + 1)[:, None]  # polar angle
    ph = np.linspace(0.0, 2 * np.pi, n_lon + 1)[None, :]
    P = radius * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph),
                           np.cos(th) * np.ones_like(ph)], axis=-1)  # (n_lat+1, n_lon+1, 3)
    quads = np.stack([P[:-1, :-1], P[1:, :-1], P[1:, 1:], P[:-1, 1:]], axis=2)
    quads = quads.reshape(-1, 4, 3)
    tris = _quads_to_tris(quads)
    # Drop the zero-area triangles at the poles.
    area = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    return tris[area > 1e-12 * max(radius, 1e-12) ** 2]


def transform_triangles(X: NDArray[np.float64], tris: NDArray[np.float64]
                        ) -> NDArray[np.float64]:
    """Triangles (F, 3, 3) given in frame B mapped to frame A by ``X = X_A_B`` (4, 4)."""
    return tris @ X[:3, :3].T + X[:3, 3]


def visual_triangles(visual: Visual) -> NDArray[np.float64] | None:
    """Triangles (F, 3, 3) of one URDF visual in its link frame [m] (origin and scale applied).

    None when the visual cannot be drawn: a mesh file not found, or not of
    :data:`MESH_SUFFIXES`.
    """
    if visual.kind == "mesh":
        if visual.path is None or visual.path.suffix.lower() not in MESH_SUFFIXES:
            return None
        tris = load_mesh(visual.path) * np.asarray(visual.scale, dtype=float)
    elif visual.kind == "box":
        tris = box_triangles(visual.size or (0.0, 0.0, 0.0))
    elif visual.kind == "cylinder":
        tris = cylinder_triangles(visual.radius or 0.0, visual.length or 0.0)
    elif visual.kind == "sphere":
        tris = sphere_triangles(visual.radius or 0.0)
    else:
        return None
    return transform_triangles(visual.origin, tris)


_GEOMETRY: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def link_geometry(robot: Robot) -> dict[int, NDArray[np.float64]]:
    """Triangles of every link's visuals, in that link's frame [m], keyed by frame index.

    Returns ``{frame_index: (F, 3, 3)}`` (frame indices of ``robot.frame_names``) for the links
    with at least one drawable visual; a world pose ``X`` of the frame maps them with
    :func:`transform_triangles`. Meshes that were not found, or are of no readable format
    (:data:`MESH_SUFFIXES`), are skipped (one
    :class:`rcmarm.RcmarmWarning` per robot for formats that cannot be read). Cached per robot;
    the arrays are read-only.
    """
    cached = _GEOMETRY.get(robot)
    if cached is not None:
        return cached
    out: dict[int, NDArray[np.float64]] = {}
    unreadable: list[str] = []
    for link in robot.urdf.links:
        parts = []
        for vis in link.visuals:
            tris = visual_triangles(vis)
            if tris is None:
                if vis.kind == "mesh" and vis.path is not None:
                    unreadable.append(str(vis.path))
                continue
            if len(tris):
                parts.append(tris)
        if parts:
            arr = np.concatenate(parts)
            arr.setflags(write=False)
            out[robot.frame_id(link.name)] = arr
    if unreadable:
        warnings.warn(f"{len(unreadable)} mesh file(s) are not of a readable format "
                      f"({', '.join(MESH_SUFFIXES)}) and are drawn without their mesh; first: "
                      f"{unreadable[0]}", RcmarmWarning, stacklevel=2)
    _GEOMETRY[robot] = out
    return out



def capsule_triangles(p0: NDArray[np.float64], p1: NDArray[np.float64], radius: float,
                      n: int = 12) -> NDArray[np.float64]:
    """A capsule (a cylinder with hemispherical ends) of ``radius`` [m] from ``p0`` to ``p1``
    (3,): triangles (F, 3, 3) in the points' frame."""
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    d = p1 - p0
    length = float(np.linalg.norm(d))
    body = cylinder_triangles(radius, length, n) if length > 0 else np.zeros((0, 3, 3))
    ends = sphere_triangles(radius, max(4, n // 2), n)
    parts = [body + [0.0, 0.0, length / 2], ends, ends + [0.0, 0.0, length]]
    tris = np.concatenate(parts)  # along z from the origin
    z = d / length if length > 0 else np.array([0.0, 0.0, 1.0])
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, p0
    return transform_triangles(X, tris)


def stick_geometry(robot: Robot, radius: float | None = None,
                   skip: set[int] | frozenset[int] = frozenset()
                   ) -> dict[int, NDArray[np.float64]]:
    """Capsules along the links, for a model drawn without its meshes: for each frame (not
    in ``skip``), a capsule in that frame from its origin to each child frame's origin (at the
    home configuration: exact for revolute children, whose origin is fixed in the parent).
    ``radius`` [m]: default 1.5 % of the arm's extent at home, at least 2 mm. Returns
    ``{frame_index: (F, 3, 3)}`` in the frame's coordinates, like :func:`link_geometry`."""
    X = robot.fk(robot.home)
    P = X[:, :3, 3]
    if radius is None:
        radius = max(0.002, 0.015 * float(np.max(np.ptp(P, axis=0))))
    parents = robot.frame_parents
    out: dict[int, NDArray[np.float64]] = {}
    for f in range(robot.n_frames):
        if f in skip:
            continue
        inv = np.linalg.inv(X[f])
        parts = []
        for c in range(robot.n_frames):
            if parents[c] != f:
                continue
            pc = inv[:3, :3] @ P[c] + inv[:3, 3]
            if np.linalg.norm(pc) > 1e-6:
                parts.append(capsule_triangles(np.zeros(3), pc, radius))
        if parts:
            arr = np.concatenate(parts)
            arr.setflags(write=False)
            out[f] = arr
    return out
