"""``guidance_mesh``: the body stays on the allowed side of an open triangle surface (an organ
wall; velocity damper), with exact distances from coal's BVH."""

from __future__ import annotations

from .forbidden_mesh import MeshBodyTask

__all__ = ["GuidanceMesh"]


class GuidanceMesh(MeshBodyTask):
    """An open triangle surface with an allowed side: each body capsule keeps its signed
    distance from the surface minus its radius ``≥ d_safe`` (one row per capsule). The allowed
    side is the one the triangles' normals point to (vertices counter-clockwise seen from it);
    the surface must be manifold and consistently oriented (it may be closed: then its
    orientation as given says which side is allowed, e.g. the inside of a cavity).

    A point whose closest surface point is on the surface's rim is on the allowed side when it
    is in front of the rim triangles' planes: make the surface reach beyond where the
    instrument can go (docs/safety.md).
    """

    type_name = "guidance_mesh"
    closed = False
    # the same compiled form (its rows come from mesh_rows, which reads the mesh as checked)
    compile = MeshBodyTask.compile
