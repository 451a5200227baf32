"""The mesh readers and triangulations the viewer and the figures draw: they live in
:mod:`rcmarm.geometry.meshes` (the geometry layer, which the capsule fits use too); this module
names the same functions."""

from ..geometry.meshes import MESH_SUFFIXES as MESH_SUFFIXES
from ..geometry.meshes import MeshError as MeshError
from ..geometry.meshes import box_triangles as box_triangles
from ..geometry.meshes import capsule_triangles as capsule_triangles
from ..geometry.meshes import cylinder_triangles as cylinder_triangles
from ..geometry.meshes import link_geometry as link_geometry
from ..geometry.meshes import load_mesh as load_mesh
from ..geometry.meshes import load_stl as load_stl
from ..geometry.meshes import parse_stl as parse_stl
from ..geometry.meshes import sphere_triangles as sphere_triangles
from ..geometry.meshes import stick_geometry as stick_geometry
from ..geometry.meshes import transform_triangles as transform_triangles
from ..geometry.meshes import visual_triangles as visual_triangles

__all__ = ["MeshError", "load_stl", "parse_stl", "load_mesh", "link_geometry",
           "visual_triangles", "box_triangles", "cylinder_triangles", "sphere_triangles",
           "capsule_triangles", "stick_geometry", "transform_triangles", "MESH_SUFFIXES"]
