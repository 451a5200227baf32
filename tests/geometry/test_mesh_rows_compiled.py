"""The compiled segment queries of the mesh regions (``_core.MeshTree``,
:meth:`TriangleMesh.segment_rows`) against their reference, coal's closest points with numpy's
band rows (:meth:`TriangleMesh.distance` and :meth:`TriangleMesh.rows`), and against brute
force over every triangle with the winding number's sign: the same signed distances, the same
directions, the same rows, on concave closed meshes (an L, a U, a 10k-triangle torus) and an
open surface."""

from __future__ import annotations

import numpy as np
import pytest
from tests.helpers import brute_signed_segment_mesh, torus_mesh, voxel_mesh

from rcmarm import _core

pytest.importorskip("coal")
from rcmarm.geometry.mesh_distance import TriangleMesh, rotation_to  # noqa: E402


def _voxels(cells):
    m = np.zeros((3, 3, 2), bool)
    for c in cells:
        m[c] = True
    return voxel_mesh(m, 0.01)


MESHES = {
    "L": lambda: _voxels([(0, slice(None), slice(None)), (slice(None), 0, slice(None))]),
    "U": lambda: _voxels([(0, slice(None), 0), (2, slice(None), 0), (slice(None), 0, 0)]),
    "torus 10k": lambda: torus_mesh(0.02, 0.006, 100, 50, axis_R=np.array(
        [[1, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]])),
}


def _reference(mesh, a, b, cutoff, band, max_rows):
    """TriangleMesh's coal path, as the tasks used it before the compiled queries."""
    u = b - a
    L = float(np.linalg.norm(u))
    shape, R, c = mesh.segment_shape(L), rotation_to(u / L), (a + b) / 2
    d0, w0, g0 = mesh.distance(shape, R, c)
    return [(d0, w0, g0)] if d0 >= cutoff else mesh.rows(shape, R, c, band, max_rows)


@pytest.mark.parametrize("name", MESHES)
def test_rows_equal_the_coal_path_and_brute_force(name):
    V, T = MESHES[name]()
    mesh = TriangleMesh(V, T, closed=True)
    lo, hi = V.min(axis=0), V.max(axis=0)
    size = float(np.max(hi - lo))
    rng = np.random.default_rng(7)
    seen = {"inside": 0, "outside": 0, "several rows": 0}
    for k in range(400):
        # short (a tip) and long (a shaft) segments, in and around the mesh's box
        a = rng.uniform(lo - 0.2 * size, hi + 0.2 * size)
        b = a + rng.normal(size=3) * size * (0.05 if k % 2 else 0.5)
        if k % 4 == 0:  # a short segment 1 mm inside, below a triangle (outward: mesh's)
            P = V[mesh.triangles[rng.integers(len(T))]]
            n = np.cross(P[1] - P[0], P[2] - P[0])
            a = P.mean(axis=0) - 0.001 * n / np.linalg.norm(n)
            b = a + rng.normal(size=3) * 2e-4
        cutoff = np.inf if k % 3 else 0.002
        got = mesh.segment_rows(a, b, cutoff, 0.001, 4)
        ref = _reference(mesh, a, b, cutoff, 0.001, 4)
        assert len(got) == len(ref), (k, got[:, 0], [r[0] for r in ref])
        for r, (d, w, g) in zip(got, ref, strict=True):
            assert r[0] == pytest.approx(d, abs=1e-12)
            if d != 0.0:  # (on the surface: coal's witness is another point of the segment)
                np.testing.assert_allclose(r[4:], g, atol=1e-9)
                np.testing.assert_allclose(r[1:4], w, atol=1e-9)
        brute = brute_signed_segment_mesh(V, T, a, b)
        assert got[0, 0] == pytest.approx(brute, abs=1e-12)
        assert np.linalg.norm(got[0, 4:]) == pytest.approx(1.0, abs=1e-12)
        seen["inside"] += brute < 0
        seen["outside"] += brute > 0
        seen["several rows"] += len(got) > 1
    assert min(seen.values()) >= 10, seen  # every case was met


def test_an_open_surface_keeps_its_side():
    """A wavy open sheet (its allowed side up): the signed distance is + above, − below."""
    n = 20
    x, y = np.meshgrid(np.linspace(0, 0.1, n), np.linspace(0, 0.1, n), indexing="ij")
    V = np.stack([x, y, 0.005 * np.sin(60 * x) * np.cos(40 * y)], axis=-1).reshape(-1, 3)
    i, j = np.arange(n - 1)[:, None], np.arange(n - 1)[None, :]
    a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
    T = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, d], -1).reshape(-1, 3)])
    mesh = TriangleMesh(V, T, closed=False)
    rng = np.random.default_rng(3)
    for _ in range(100):
        p = np.r_[rng.uniform(0.02, 0.08, 2), 0.0]
        for up in (0.01, -0.01):
            s = p + [0.0, 0.0, up]
            e = s + rng.normal(size=3) * 0.001
            r = mesh.segment_rows(s, e, np.inf, 0.001, 1)
            (d, _, g), = _reference(mesh, s, e, np.inf, 0.001, 1)
            assert r[0, 0] == pytest.approx(d, abs=1e-12)
            np.testing.assert_allclose(r[0, 4:], g, atol=1e-9)
            assert np.sign(r[0, 0]) == np.sign(up), (p, up, r)


def test_the_tree_bounds_every_triangle():
    """Every triangle's corners lie in the sphere, the box and the slab of each node above its
    leaf; every triangle is in one leaf; a leaf's slab is thin (its triangles nearly one
    plane on a smooth torus)."""
    V, T = MESHES["torus 10k"]()
    mesh = TriangleMesh(V, T, closed=True)
    P = V[mesh.triangles]
    tree = mesh.triangle_tree
    nodes, kids, order = tree.nodes, tree.kids, tree.order
    assert sorted(order.tolist()) == list(range(len(T)))
    seen = np.zeros(len(T), int)
    depth = [0]

    def walk(k, path):
        depth[0] = max(depth[0], len(path))
        left, right, start, count = kids[k]
        if count:
            for t in order[start:start + count]:
                seen[t] += 1
                for n in (*path, k):
                    dist = np.linalg.norm(P[t] - nodes[n, :3], axis=1)
                    assert (dist <= nodes[n, 3]).all()
                    assert (P[t] >= nodes[n, 4:7]).all() and (P[t] <= nodes[n, 7:10]).all()
                    # the slab: within its half thickness along its unit normal, within its
                    # radius of the axis through the centre
                    nrm, e = nodes[n, 10:13], P[t] - nodes[n, :3]
                    h = e @ nrm
                    assert np.linalg.norm(nrm) == pytest.approx(1.0, abs=1e-12)
                    assert (np.abs(h) <= nodes[n, 13]).all()
                    lat = np.linalg.norm(e - h[:, None] * nrm, axis=1)
                    assert (lat <= nodes[n, 14]).all()
            return
        walk(left, (*path, k))
        walk(right, (*path, k))

    walk(0, ())
    assert (seen == 1).all()
    leaves = kids[:, 3] > 0
    assert np.median(nodes[leaves, 13]) < 0.1 * np.median(nodes[leaves, 14])
    assert tree.height == depth[0] <= 14  # 10k triangles, 4 a leaf: a median split's log2


@pytest.mark.parametrize("name", MESHES)
def test_the_rows_do_not_depend_on_where_the_search_starts(name):
    """The compiled step starts each capsule's search at its last nearest triangle (a hint):
    from any triangle, the rows are those of a search from the root, bit for bit."""
    V, T = MESHES[name]()
    mesh = TriangleMesh(V, T, closed=True)
    lo, hi = V.min(axis=0), V.max(axis=0)
    size = float(np.max(hi - lo))
    rng = np.random.default_rng(5)
    several = 0
    for k in range(150):
        a = rng.uniform(lo - 0.2 * size, hi + 0.2 * size)
        b = a + rng.normal(size=3) * size * (0.05 if k % 2 else 0.5)
        fresh = mesh.segment_rows(a, b, np.inf, 0.001, 4)
        several += len(fresh) > 1
        for hint in (*rng.integers(len(T), size=4), 0, len(T) - 1):
            got = mesh.triangle_tree.rows(a, b, np.inf, 0.001, 4, int(hint))
            np.testing.assert_array_equal(got, fresh)
    assert several >= 10


def test_far_from_a_closed_mesh_one_bound_is_enough():
    """Beyond ``far`` (the step's: the damper's influence) a closed mesh's bounding box or
    sphere gives the row, a lower bound of the distance, outside; a segment deep inside a
    large closed mesh, or near an open surface, is searched as before."""
    V, T = MESHES["torus 10k"]()
    mesh = TriangleMesh(V, T, closed=True)
    rng = np.random.default_rng(2)
    seen = {"bound": 0, "searched": 0}
    for _ in range(50):
        a = rng.normal(size=3)
        a *= rng.uniform(0.01, 0.3) / np.linalg.norm(a)
        b = a + rng.normal(size=3) * 0.05
        exact = mesh.segment_rows(a, b, np.inf, 0.001, 4)
        got = mesh.segment_rows(a, b, np.inf, 0.001, 4, far=0.03)
        if exact[0, 0] > 0.03 + 0.03 * np.sqrt(3):  # beyond the torus's box by far
            assert len(got) == 1 and 0.03 < got[0, 0] <= exact[0, 0] + 1e-15
            assert np.linalg.norm(got[0, 4:]) == pytest.approx(1.0)
            seen["bound"] += got[0, 0] < exact[0, 0]
        if got[0, 0] <= 0.03:
            np.testing.assert_array_equal(got, exact)
            seen["searched"] += 1
    assert min(seen.values()) >= 5, seen
    # a 1 m box: a segment 0.3 m inside is 0.2 m from its faces, inside
    box = TriangleMesh(*_box(1.0), closed=True)
    r = box.segment_rows(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.1]), np.inf, 0.001, 4,
                         far=0.03)
    assert r[0, 0] == pytest.approx(-0.4) and len(r) == 1
    sheet = TriangleMesh(*_box(1.0), closed=False)
    assert not sheet.triangle_tree.closed and box.triangle_tree.closed
    z = np.array([0.0, 0.0, 2.0])
    np.testing.assert_array_equal(sheet.segment_rows(z, z, np.inf, 0.001, 4, far=0.03),
                                  sheet.segment_rows(z, z, np.inf, 0.001, 4))


def _box(size):
    """A closed cube of edge ``size`` about the origin: vertices, outward triangles."""
    V = (np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) - 0.5) * size
    T = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return V, T


def test_bad_input_is_refused():
    V, T = MESHES["L"]()
    mesh = TriangleMesh(V, T, closed=True)
    z = np.zeros(3)
    P = V[mesh.triangles]
    normals = np.zeros((len(P), 21))
    with pytest.raises(ValueError, match="MeshTree"):
        _core.MeshTree(P, normals[:, :9])
    with pytest.raises(ValueError, match="MeshTree"):
        _core.MeshTree(np.zeros((0, 3, 3)), np.zeros((0, 21)))
    bad = P.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        _core.MeshTree(bad, normals)
    for a, why in ((np.array([np.nan, 0, 0]), "finite"), (np.zeros(2), "3 finite")):
        with pytest.raises(ValueError, match=why):
            mesh.triangle_tree.rows(a, z, 1.0, 0.001, 4)
    for rows, band in ((0, 0.001), (33, 0.001), (4, -1.0), (4, np.nan)):
        with pytest.raises(ValueError, match="max_rows"):
            mesh.triangle_tree.rows(z, z, 1.0, band, rows)
    with pytest.raises(ValueError, match="hint"):
        mesh.triangle_tree.rows(z, z, 1.0, 0.001, 4, len(P))
    with pytest.raises(ValueError, match="not built"):
        _core.MeshTree.__new__(_core.MeshTree).rows(z, z, 1.0, 0.001, 4)
