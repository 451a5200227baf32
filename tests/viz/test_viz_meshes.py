"""STL reading, primitive triangulation and link geometry (rcmarm.viz.meshes)."""

from __future__ import annotations

import struct
from collections import Counter

import numpy as np
import pytest

import rcmarm
from rcmarm.model.urdf import Visual
from rcmarm.viz import MeshError, link_geometry, load_stl
from rcmarm.viz.meshes import (
    box_triangles,
    cylinder_triangles,
    sphere_triangles,
    transform_triangles,
    visual_triangles,
)

# A tetrahedron with vertices exactly representable in float32 (binary STL stores float32).
TETRA = np.array([
    [[0.0, 0.0, 0.0], [0.0, 0.5, 0.0], [0.25, 0.0, 0.0]],
    [[0.0, 0.0, 0.0], [0.25, 0.0, 0.0], [0.0, 0.0, 0.75]],
    [[0.0, 0.0, 0.0], [0.0, 0.0, 0.75], [0.0, 0.5, 0.0]],
    [[0.25, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.75]],
])


def _binary_stl(tris: np.ndarray, header: bytes = b"binary tetra") -> bytes:
    out = header.ljust(80, b" ") + struct.pack("<I", len(tris))
    for t in tris:
        n = np.cross(t[1] - t[0], t[2] - t[0])
        out += struct.pack("<12fH", *n, *t.ravel(), 0)
    return out


def _ascii_stl(tris: np.ndarray) -> str:
    lines = ["solid tetra"]
    for t in tris:
        lines += ["  facet normal 0 0 0", "    outer loop"]
        lines += [f"      vertex {x:.9e} {y:.9e} {z:.9e}" for x, y, z in t]
        lines += ["    endloop", "  endfacet"]
    return "\n".join(lines + ["endsolid tetra", ""])


def _signed_volume(tris: np.ndarray) -> float:
    return float(np.einsum("ij,ij->i", tris[:, 0], np.cross(tris[:, 1], tris[:, 2])).sum() / 6)


def _is_closed(tris: np.ndarray) -> bool:
    """Every undirected edge is shared by exactly two triangles (a watertight surface)."""
    v = np.round(tris.reshape(-1, 3), 9)
    keys = {tuple(p): i for i, p in enumerate(map(tuple, v))}
    ids = np.array([keys[tuple(p)] for p in v]).reshape(-1, 3)
    edges = Counter(tuple(sorted((a, b))) for t in ids for a, b in ((t[0], t[1]), (t[1], t[2]),
                                                                     (t[2], t[0])))
    return all(c == 2 for c in edges.values())


@pytest.mark.parametrize("header", [b"binary tetra", b"solid tetra written by a CAD exporter"])
def test_binary_stl_round_trip(tmp_path, header):
    # A binary file whose header starts with "solid" must still be read as binary.
    p = tmp_path / "tetra.stl"
    p.write_bytes(_binary_stl(TETRA, header))
    tris = load_stl(p)
    assert tris.dtype == np.float64 and tris.shape == (4, 3, 3)
    np.testing.assert_array_equal(tris, TETRA)


def test_ascii_stl_round_trip(tmp_path):
    p = tmp_path / "tetra_ascii.STL"
    p.write_text(_ascii_stl(TETRA))
    tris = load_stl(p)
    assert tris.shape == (4, 3, 3)
    np.testing.assert_allclose(tris, TETRA, rtol=0, atol=1e-12)


def test_loaded_tetrahedron_is_closed_with_known_volume(tmp_path):
    p = tmp_path / "t.stl"
    p.write_bytes(_binary_stl(TETRA))
    tris = load_stl(p)
    assert _is_closed(tris)
    assert abs(_signed_volume(tris)) == pytest.approx(0.25 * 0.5 * 0.75 / 6)


def test_load_stl_returns_a_private_copy(tmp_path):
    p = tmp_path / "t.stl"
    p.write_bytes(_binary_stl(TETRA))
    a = load_stl(p)
    a[:] = 7.0  # must not corrupt the cache
    np.testing.assert_array_equal(load_stl(p), TETRA)


def test_rewritten_file_is_read_again(tmp_path):
    p = tmp_path / "t.stl"
    p.write_bytes(_binary_stl(TETRA))
    load_stl(p)
    p.write_bytes(_binary_stl(TETRA[:2] * 2.0))
    np.testing.assert_array_equal(load_stl(p), TETRA[:2] * 2.0)


@pytest.mark.parametrize("corrupt", [
    lambda: _binary_stl(TETRA)[:-7],  # truncated binary
    lambda: _binary_stl(TETRA) + b"\0" * 3,  # trailing bytes: count and size disagree
    lambda: b"",  # empty file
    lambda: b"\x89PNG\r\n\x1a\n" + bytes(200),  # not an STL at all
    lambda: _ascii_stl(TETRA).rsplit("vertex", 1)[0].encode(),  # truncated ASCII
    lambda: _ascii_stl(TETRA).replace("vertex 2.5", "vertex x.5", 1).encode(),  # bad number
    lambda: _ascii_stl(TETRA).replace("7.5", "nan", 1).encode(),  # NaN vertex
])
def test_corrupt_stl_raises_mesh_error(tmp_path, corrupt):
    p = tmp_path / "bad.stl"
    p.write_bytes(corrupt())
    with pytest.raises(MeshError) as e:
        load_stl(p)
    assert isinstance(e.value, rcmarm.RcmarmError)
    assert "bad.stl" in str(e.value)


def test_missing_stl_raises_mesh_error(tmp_path):
    with pytest.raises(rcmarm.RcmarmError, match="cannot read mesh"):
        load_stl(tmp_path / "nope.stl")


@pytest.mark.parametrize("tris, volume", [
    (box_triangles((0.1, 0.2, 0.3)), 0.1 * 0.2 * 0.3),
    # A regular 24-gon prism: (n/2) r² sin(2π/n) L.
    (cylinder_triangles(0.05, 0.4, n=24), 12 * 0.05 ** 2 * np.sin(2 * np.pi / 24) * 0.4),
])
def test_primitives_closed_outward_exact_volume(tris, volume):
    assert _is_closed(tris)
    assert _signed_volume(tris) == pytest.approx(volume, rel=1e-12)  # > 0: normals outward


def test_sphere_primitive():
    tris = sphere_triangles(0.02, n_lat=16, n_lon=32)
    assert _is_closed(tris)
    np.testing.assert_allclose(np.linalg.norm(tris.reshape(-1, 3), axis=1), 0.02, atol=1e-15)
    assert _signed_volume(tris) == pytest.approx(4 / 3 * np.pi * 0.02 ** 3, rel=0.03)


def test_visual_origin_and_scale_applied(tmp_path):
    p = tmp_path / "t.stl"
    p.write_bytes(_binary_stl(TETRA))
    X = np.eye(4)
    X[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90° about z
    X[:3, 3] = [1.0, 2.0, 3.0]
    vis = Visual("mesh", X, "t.stl", p, scale=(2.0, 3.0, 4.0))
    expect = (TETRA * [2.0, 3.0, 4.0]) @ X[:3, :3].T + X[:3, 3]
    np.testing.assert_allclose(visual_triangles(vis), expect, atol=1e-15)
    box = visual_triangles(Visual("box", X, size=(0.2, 0.4, 0.6)))
    lo, hi = box.reshape(-1, 3).min(0), box.reshape(-1, 3).max(0)
    np.testing.assert_allclose(lo, [0.8, 1.9, 2.7], atol=1e-15)  # x/y extents swap under Rz
    np.testing.assert_allclose(hi, [1.2, 2.1, 3.3], atol=1e-15)
    assert visual_triangles(Visual("mesh", X, "gone.dae", None)) is None


def test_bundled_arm_every_link_has_triangles(arm_v1):
    geom = link_geometry(arm_v1)
    with_visuals = {arm_v1.frame_id(lk.name) for lk in arm_v1.urdf.links if lk.visuals}
    assert set(geom) == with_visuals
    assert len(with_visuals) == 14  # base_link, Link1..Link13
    for f, tris in geom.items():
        assert tris.ndim == 3 and tris.shape[1:] == (3, 3) and len(tris) >= 12, f
        assert np.all(np.isfinite(tris))
        assert _is_closed(tris), arm_v1.frame_names[f]
        assert not tris.flags.writeable
    assert link_geometry(arm_v1) is geom  # cached per robot


def _shaft_axis_distance(robot, q, point):
    """Distance of ``point`` from the principal axis of the instrument shaft mesh (Link11)."""
    f = robot.frame_id("Link11")
    X = robot.fk(q)
    v = transform_triangles(X[f], link_geometry(robot)[f]).reshape(-1, 3)
    c = v.mean(axis=0)
    d = np.linalg.svd(v - c)[2][0]
    r = point - c
    return float(np.linalg.norm(r - (r @ d) * d)), v


@pytest.mark.parametrize("offsets", [None, {"Joint6": 0.5, "Joint7": -0.3, "Joint10": 0.08,
                                            "Joint1": 0.1, "Joint4": 0.7}])
def test_shaft_mesh_passes_through_the_rcm(arm_v1, offsets):
    # Meshes are in their link frames: placed by FK they must follow the kinematics.
    q = arm_v1.home.copy()
    for name, dq in (offsets or {}).items():
        q[arm_v1.joint_id(name)] += dq
    p_rcm = arm_v1.pose(q, arm_v1.arm.rcm_frame)[:3, 3]
    dist, v = _shaft_axis_distance(arm_v1, q, p_rcm)
    assert dist < 1e-3  # [m]
    lo, hi = v.min(axis=0), v.max(axis=0)
    assert np.all(p_rcm >= lo - 1e-6) and np.all(p_rcm <= hi + 1e-6)  # along the shaft


def test_link_meshes_sit_at_their_frames(arm_v1):
    X = arm_v1.fk(arm_v1.home)
    geom = link_geometry(arm_v1)
    # p_car is on the roll housing's axis at its end face; the jaws carry the end effector.
    for link, point in (("Link6", X[arm_v1.arm.car_frame, :3, 3]),
                        ("Link13", X[arm_v1.arm.eef_frame, :3, 3])):
        f = arm_v1.frame_id(link)
        v = transform_triangles(X[f], geom[f]).reshape(-1, 3)
        assert np.all(point >= v.min(axis=0) - 1e-9) and np.all(point <= v.max(axis=0) + 1e-9)


def test_psm_primitives_drawn_missing_meshes_skipped(psm):
    geom = link_geometry(psm)
    names = {psm.frame_names[f] for f in geom}
    assert names == {"PSM1_RCM_link", "PSM1_jaw_link"}  # the sphere and the box; no .dae files
    f = psm.frame_id("PSM1_RCM_link")
    np.testing.assert_allclose(np.linalg.norm(geom[f].reshape(-1, 3), axis=1), 0.015,
                               atol=1e-12)
