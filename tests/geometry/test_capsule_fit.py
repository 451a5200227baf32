"""Bounding capsules fitted to point sets and to the links' geometry (issue #12, item 1).

- the fit about an axis against closed forms (a cylinder, a box, a sphere) and an independent
  brute-force smallest enclosing circle; nothing smaller about that axis holds the points;
- every vertex inside, on random clouds and on the bundled meshes (the dVRK PSM Classic's
  Collada meshes, Arm V1.0's STL collision meshes), in the link frame and in the base frame at
  random q; the volume above the convex hull's and bounded;
- the links' URDF geometry: primitives with their origins, mesh scales, ``<collision>`` before
  ``<visual>`` and the fallback when a collision mesh is missing;
- the TOML ``[collision]``: ``"mesh"``, ``false``, ``auto``, ``margin``, explicit entries win,
  bad values named; the arm-avoidance task keeps d_safe from the fitted capsules.
"""

from __future__ import annotations

import itertools
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

import rcmarm
from rcmarm.control import TaskPriority
from rcmarm.control.stack import below_rcm, build_stack
from rcmarm.control.tasks import ArmAvoidance
from rcmarm.exceptions import ArmDescriptionError, ConfigurationError
from rcmarm.geometry import (
    arm_capsules,
    capsule_volume,
    fit_capsule,
    fit_capsule_about,
    link_capsules,
)
from rcmarm.geometry.fit import _enclosing_circle
from rcmarm.model.urdf import RcmarmWarning
from rcmarm.sim import simulate
from rcmarm.viz.meshes import (
    box_triangles,
    cylinder_triangles,
    link_geometry,
    sphere_triangles,
)

MODELS = Path(rcmarm.__file__).parent / "models"
PSM = MODELS / "dvrk_psm_classic"
#: the eight links of the PSM Classic whose (Collada) meshes are bundled
PSM_MESH_LINKS = ("PSM1_base_link", "PSM1_yaw_link", "PSM1_pitch_2_link", "PSM1_pitch_3_link",
                  "PSM1_pitch_4_link", "PSM1_pitch_5_link", "PSM1_insertion_link",
                  "PSM1_housing_link")


def _rot(seed):
    return Rotation.random(random_state=seed).as_matrix()


def _inside(P, a, b, r, tol=1e-12):
    """Every point within r of [a, b] (an independent point-segment distance: a dense
    sampling would only bound it from above; here the projection, clipped)."""
    P, a, b = np.asarray(P, float).reshape(-1, 3), np.asarray(a, float), np.asarray(b, float)
    d = b - a
    L2 = d @ d
    s = np.zeros(len(P)) if L2 == 0 else np.clip((P - a) @ d / L2, 0, 1)
    dist = np.linalg.norm(P - a - s[:, None] * d, axis=1)
    scale = max(1.0, float(np.abs(P).max()))
    return bool(np.all(dist <= r + tol * scale)), float(dist.max())


# ------------------------------------------------------------------------- fit: closed forms
@pytest.mark.parametrize("seed", range(4))
def test_cylinder_gives_its_radius_and_length(seed):
    """A capsule covering a cylinder (radius r, length L) about its axis: the rims (at ρ = r,
    t = ±L/2) force the radius r (the smallest circle holding the section) and then, with
    h = √(r² − ρ²) = 0 there, the segment [−L/2, L/2]: radius r, segment length L, the
    rounded ends outside the flat faces. Volume π r² L + 4/3 π r³."""
    rng = np.random.default_rng(seed)
    r, L = rng.uniform(0.005, 0.05), rng.uniform(0.12, 0.4)
    R, c = _rot(seed), rng.normal(size=3)
    V = cylinder_triangles(r, L, 64).reshape(-1, 3) @ R.T + c
    a, b, rad = fit_capsule_about(V, R[:, 2])
    assert rad == pytest.approx(r, rel=1e-12)
    # h = √(r² − ρ²) at ρ = r(1 − ε) is √(2ε) r: the rounding of ρ moves the ends by ~1e-9 r
    assert np.linalg.norm(b - a) == pytest.approx(L, rel=1e-7)
    np.testing.assert_allclose(0.5 * (a + b), c, atol=1e-9)
    a, b, rad = fit_capsule(V)  # the free fit finds the same capsule
    assert rad == pytest.approx(r, rel=1e-5)
    assert np.linalg.norm(b - a) == pytest.approx(L, rel=1e-5)
    assert abs((b - a) @ R[:, 2]) / np.linalg.norm(b - a) == pytest.approx(1.0, abs=1e-8)
    np.testing.assert_allclose(0.5 * (a + b), c, atol=1e-6)
    assert capsule_volume(a, b, rad) == pytest.approx(np.pi * r * r * L + 4 / 3 * np.pi * r ** 3,
                                                      rel=1e-5)
    assert _inside(V, a, b, rad)[0]


@pytest.mark.parametrize("seed", range(4))
def test_box_gives_the_half_diagonal_of_its_section(seed):
    """A box l × w × h about its long edge: the section's smallest circle has the half
    diagonal ½√(w² + h²) as radius; the section's corners lie on it (h = 0), so the segment
    spans the length l."""
    rng = np.random.default_rng(10 + seed)
    size = np.array([rng.uniform(0.2, 0.5), rng.uniform(0.02, 0.06), rng.uniform(0.01, 0.05)])
    R, c = _rot(10 + seed), rng.normal(size=3)
    V = box_triangles(tuple(size)).reshape(-1, 3) @ R.T + c
    expect = 0.5 * np.hypot(size[1], size[2])
    a, b, rad = fit_capsule_about(V, -R[:, 0])
    assert rad == pytest.approx(expect, rel=1e-12)
    assert np.linalg.norm(b - a) == pytest.approx(size[0], rel=1e-7)  # √ of rounding, as above
    assert (b - a) @ -R[:, 0] > 0  # along the axis given
    a, b, rad = fit_capsule(V)
    assert rad == pytest.approx(expect, rel=1e-6)
    assert np.linalg.norm(b - a) == pytest.approx(size[0], rel=1e-6)


def test_sphere_gives_a_point_and_its_radius():
    """A sphere's points satisfy t² + ρ² = R² about any axis through its centre: the section's
    circle is R (the equator) and h = |t|, so hi = max(t − |t|) = 0 = min(t + |t|) = lo: the
    centre, radius R. The UV sphere has its equator normal to z; about another axis its
    polyhedron is not a sphere, and the free fit may find a slightly smaller capsule."""
    for R0, c in [(0.05, [1.0, 2.0, 3.0]), (0.001, [0.0, -0.3, 0.2])]:
        V = sphere_triangles(R0, 24, 48).reshape(-1, 3) + c
        a, b, rad = fit_capsule_about(V, [0.0, 0.0, -1.0])
        np.testing.assert_allclose(a, c, atol=1e-9 * R0)
        np.testing.assert_allclose(b, c, atol=1e-9 * R0)
        assert rad == pytest.approx(R0, rel=1e-12)
        a, b, rad = fit_capsule(V)
        assert _inside(V, a, b, rad)[0]
        vol = capsule_volume(a, b, rad)
        assert 0.98 * 4 / 3 * np.pi * R0 ** 3 <= vol <= 4 / 3 * np.pi * R0 ** 3 * (1 + 1e-12)
        assert rad == pytest.approx(R0, rel=0.01) and np.linalg.norm(b - a) < 0.01 * R0


def test_degenerate_sets():
    p = np.array([0.1, -0.2, 0.3])
    for V in (p[None], np.repeat(p[None], 5, axis=0)):  # one point
        a, b, rad = fit_capsule(V)
        assert np.array_equal(a, p) and np.array_equal(b, p) and rad == 0.0
    u = np.array([1.0, 2.0, -2.0]) / 3.0  # on a line
    V = p + np.linspace(-0.2, 0.5, 7)[:, None] * u
    a, b, rad = fit_capsule(V)
    assert rad < 1e-14 and np.linalg.norm(b - a) == pytest.approx(0.7, rel=1e-12)
    assert {tuple(np.round(x, 12)) for x in (a, b)} == {tuple(np.round(p - 0.2 * u, 12)),
                                                        tuple(np.round(p + 0.5 * u, 12))}
    # flat: a disk of radius 0.1 (its smallest capsule is a sphere of its radius) and a square
    ang = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    R = _rot(3)
    disk = np.column_stack([0.1 * np.cos(ang), 0.1 * np.sin(ang), np.zeros(40)]) @ R.T
    a, b, rad = fit_capsule(disk)
    assert rad == pytest.approx(0.1, rel=1e-9) and np.linalg.norm(b - a) < 1e-6
    sq = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 0]]) @ R.T
    a, b, rad = fit_capsule(sq)
    assert _inside(sq, a, b, rad)[0] and rad <= 0.5 + 1e-9  # about a side: radius ½


@pytest.mark.parametrize("bad, what", [
    (np.zeros((0, 3)), "N >= 1"), (np.zeros((4, 2)), r"\(N, 3\)"), ([[0, 0, np.nan]], "NaN"),
    ([["a", "b", "c"]], "numbers")])
def test_bad_vertices(bad, what):
    with pytest.raises(ConfigurationError, match=what):
        fit_capsule(bad)
    with pytest.raises(ConfigurationError, match="axis"):
        fit_capsule_about([[0, 0, 0], [1, 0, 0]], [0, 0, 0])


# ---------------------------------------------------------------- fit: invariants, optimality
def _clouds():
    rng = np.random.default_rng(7)
    out = []
    for k in range(24):
        n = int(rng.integers(4, 400))
        scale = rng.uniform(0.01, 1.0, size=3)
        kind = k % 3
        if kind == 0:
            P = rng.normal(size=(n, 3)) * scale
        elif kind == 1:
            P = rng.uniform(-1, 1, size=(n, 3)) * scale
        else:  # two blobs: an elongated, non-convex set
            P = np.concatenate([rng.normal(size=(n, 3)) * 0.1 * scale,
                                rng.normal(size=(n, 3)) * 0.1 * scale + [1.0, 0.2, 0.0]])
        out.append(P @ _rot(k).T + rng.normal(size=3))
    return out


@pytest.mark.parametrize("k", range(24))
def test_every_point_inside_on_random_clouds(k):
    P = _clouds()[k]
    a, b, rad = fit_capsule(P)
    ok, worst = _inside(P, a, b, rad)
    assert ok, (worst, rad)
    # tight: some point is on the surface
    assert worst == pytest.approx(rad, rel=1e-12)
    # the capsule holds the hull, so its volume is at least the hull's
    assert capsule_volume(a, b, rad) >= ConvexHull(P).volume
    # the refinement only ever shrinks the best candidate
    a0, b0, r0 = fit_capsule(P, refine=False)
    assert _inside(P, a0, b0, r0)[0]
    assert capsule_volume(a, b, rad) <= capsule_volume(a0, b0, r0) * (1 + 1e-12)


def _brute_circle(W):
    """The smallest circle holding the 2-D points W: the smallest of the circles through two
    (as diameter) or three of them that holds them all."""
    best = (None, np.inf)
    for i, j in itertools.combinations(range(len(W)), 2):
        c = 0.5 * (W[i] + W[j])
        r = np.linalg.norm(W[i] - c)
        if r < best[1] and np.all(np.linalg.norm(W - c, axis=1) <= r * (1 + 1e-12)):
            best = (c, r)
    for i, j, k in itertools.combinations(range(len(W)), 3):
        A = 2 * np.array([W[j] - W[i], W[k] - W[i]])
        if abs(np.linalg.det(A)) < 1e-14:
            continue
        c = np.linalg.solve(A, [W[j] @ W[j] - W[i] @ W[i], W[k] @ W[k] - W[i] @ W[i]])
        r = np.linalg.norm(W[i] - c)
        if r < best[1] and np.all(np.linalg.norm(W - c, axis=1) <= r * (1 + 1e-12)):
            best = (c, r)
    return best


@pytest.mark.parametrize("seed", range(10))
def test_smallest_circle_against_brute_force(seed):
    W = np.random.default_rng(seed).normal(size=(int(3 + 2 * seed), 2)) * [1.0, 0.3]
    c, r = _enclosing_circle(W)
    cb, rb = _brute_circle(W)
    assert r == pytest.approx(rb, rel=1e-10)
    np.testing.assert_allclose(c, cb, atol=1e-9)


@pytest.mark.parametrize("k", range(0, 24, 3))
def test_nothing_smaller_about_the_axis_holds_the_points(k):
    """About a fixed axis: the radius is the smallest circle of the projections (brute force);
    a smaller radius, or either end moved in, leaves a point outside."""
    P = _clouds()[k][:40]
    u = np.array([0.3, -0.4, 0.866])
    u /= np.linalg.norm(u)
    a, b, rad = fit_capsule_about(P, u)
    assert _inside(P, a, b, rad)[0]
    e1 = np.cross(u, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    _, rb = _brute_circle(np.column_stack([P @ e1, P @ e2]))
    assert rad == pytest.approx(rb, rel=1e-10)
    eps = 1e-6 * np.linalg.norm(np.ptp(P, axis=0))
    assert not _inside(P, a, b, rad - eps, tol=0)[0]
    if np.linalg.norm(b - a) > 2 * eps:
        assert not _inside(P, a + eps * u, b, rad, tol=0)[0]
        assert not _inside(P, a, b - eps * u, rad, tol=0)[0]


# ------------------------------------------------------------------- the links' URDF geometry
def _urdf_rpy(text):
    """URDF rpy (fixed axes x, y, z: R = Rz(y) Ry(p) Rx(r))."""
    return Rotation.from_euler("xyz", [float(x) for x in text.split()]).as_matrix()


def _independent_link_vertices(urdf: Path, link: str) -> np.ndarray | None:
    """The link's vertices in its frame, read here without rcmarm: the XML (ElementTree),
    trimesh for every mesh file, the origins and scales applied by hand; its <collision>
    elements if any, else its <visual> ones. None when a mesh file is absent."""
    import xml.etree.ElementTree as ET

    import trimesh

    el = next(e for e in ET.parse(urdf).getroot().findall("link") if e.get("name") == link)
    parts = el.findall("collision") or el.findall("visual")
    out = []
    for part in parts:
        o = part.find("origin")
        R = _urdf_rpy(o.get("rpy", "0 0 0")) if o is not None else np.eye(3)
        t = np.array([float(x) for x in o.get("xyz", "0 0 0").split()]) if o is not None else 0
        g = part.find("geometry")[0]
        assert g.tag == "mesh"
        pkg, _, rest = g.get("filename")[len("package://"):].partition("/")
        cands = [urdf.parent / pkg / rest, urdf.parent / rest]
        f = next((c for c in cands if c.is_file()), None)
        if f is None:
            return None
        V = np.asarray(trimesh.load(f, force="mesh", process=False).vertices, dtype=float)
        V = V * [float(x) for x in g.get("scale", "1 1 1").split()]
        out.append(V @ R.T + t)
    return np.concatenate(out)


def _psm_robot():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RcmarmWarning)  # its five instrument meshes are absent
        return rcmarm.load_robot(PSM / "dvrk_psm_classic.toml")


@pytest.mark.parametrize("model", ["dvrk_psm_classic", "arm_v1"])
def test_bundled_meshes_every_vertex_inside(model):
    """The bundled meshes: the PSM Classic's eight Collada meshes (the RCM marker sphere too)
    and Arm V1.0's fourteen STL collision meshes; every vertex inside its capsule, in the link
    frame and in the base frame at random q; the capsule's volume at least the convex hull's
    (it holds it) and at most 7 times it (docs/safety.md tabulates the ratios)."""
    if model == "arm_v1":
        robot, urdf = rcmarm.load_robot(), MODELS / "arm_v1" / "arm_v1.urdf"
    else:
        robot, urdf = _psm_robot(), PSM / "psm.urdf"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RcmarmWarning)
        caps = {c.name: c for c in link_capsules(robot)}
    if model == "arm_v1":
        assert set(caps) == {lk.name for lk in robot.urdf.links if lk.collisions}
        assert len(caps) == 14
    else:
        assert set(caps) == {*PSM_MESH_LINKS, "PSM1_RCM_link"}
        assert caps["PSM1_RCM_link"].radius == pytest.approx(0.015, rel=1e-6)
    rng = np.random.default_rng(3)
    Xs = [robot.fk(robot.home)] + [robot.fk(rng.uniform(np.maximum(robot.lower, -1.0),
                                                        np.minimum(robot.upper, 1.0)))
                                   for _ in range(2)]
    for name, c in caps.items():
        assert c.frame == robot.frame_id(name)
        V = _independent_link_vertices(urdf, name) if name != "PSM1_RCM_link" else \
            link_geometry(robot)[c.frame].reshape(-1, 3)
        assert V is not None and len(V) >= 24
        ok, worst = _inside(V, c.a, c.b, c.radius, tol=1e-12)
        assert ok, (name, worst, c.radius)
        for X in Xs:  # the capsule moves with its link
            A, B = c.segment(X)
            assert _inside(V @ X[c.frame, :3, :3].T + X[c.frame, :3, 3], A, B, c.radius,
                           tol=1e-9)[0]
        ratio = capsule_volume(c.a, c.b, c.radius) / ConvexHull(V).volume
        assert 1.0 <= ratio <= 7.0, (name, ratio)


def _write_stl(path: Path, tris: np.ndarray) -> None:
    """A binary STL (80-byte header, facet count, 50 bytes per facet)."""
    dt = np.dtype([("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec = np.zeros(len(tris), dt)
    rec["v"] = tris
    path.write_bytes(b"\0" * 80 + np.uint32(len(tris)).tobytes() + rec.tobytes())


_PRIMS = """<robot name="prims">
  <link name="base"/>
  <link name="cyl">
    <visual><geometry><box size="1 1 1"/></geometry></visual>
    <collision><origin xyz="0.1 0 0.05" rpy="0.3 -0.2 0.5"/>
      <geometry><cylinder radius="0.02" length="0.3"/></geometry></collision>
  </link>
  <link name="box">
    <visual><origin xyz="0 0.2 0" rpy="1.0 0.4 -0.7"/>
      <geometry><box size="0.4 0.04 0.03"/></geometry></visual>
  </link>
  <link name="scaled">
    <visual><origin xyz="0 0 0.1" rpy="0 1.5707963267948966 0"/>
      <geometry><mesh filename="cube.stl" scale="0.4 0.04 0.03"/></geometry></visual>
  </link>
  <link name="fallback">
    <visual><geometry><cylinder radius="0.01" length="0.2"/></geometry></visual>
    <collision><geometry><mesh filename="missing.stl"/></geometry></collision>
  </link>
  <link name="escape">
    <visual><geometry><sphere radius="0.02"/></geometry></visual>
    <collision><geometry><mesh filename="../outside.stl"/></geometry></collision>
  </link>
  <link name="lost"><visual><geometry><mesh filename="lost.stl"/></geometry></visual></link>
  <link name="empty"/>
  <link name="zero"><visual><geometry><box size="0 0 0"/></geometry></visual></link>
{joints}</robot>
"""


def _prims_robot(tmp_path):
    names = ["cyl", "box", "scaled", "fallback", "escape", "lost", "empty", "zero"]
    joints = "".join(f'  <joint name="j{i}" type="revolute"><parent link="base"/><child '
                     f'link="{n}"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" '
                     f'velocity="1" effort="1"/></joint>\n' for i, n in enumerate(names))
    # a model folder, and beside it a mesh that the model may not read (outside its folder)
    _write_stl(tmp_path / "outside.stl", box_triangles((5.0, 5.0, 5.0)))
    tmp_path = tmp_path / "model"
    tmp_path.mkdir()
    (tmp_path / "prims.urdf").write_text(_PRIMS.format(joints=joints))
    _write_stl(tmp_path / "cube.stl", box_triangles((1.0, 1.0, 1.0)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RcmarmWarning)  # lost.stl
        return rcmarm.load_robot(tmp_path / "prims.urdf")


def test_primitives_origins_scales_and_sources(tmp_path):
    """Primitives placed by their origins, a mesh scaled: the closed forms in the link frame;
    <collision> before <visual>; a missing collision mesh falls back to the visual (warned);
    a link whose only mesh is missing is skipped (warned), so are links without geometry or
    with a zero-size box; a collision mesh outside the model's folder is never read."""
    robot = _prims_robot(tmp_path)
    with pytest.warns(RcmarmWarning) as rec:
        caps = {c.name: c for c in link_capsules(robot)}
    text = " ".join(str(w.message) for w in rec)
    assert "'fallback'" in text and "missing.stl" in text and "<visual>" in text
    assert "lost" in text
    assert "'escape'" in text
    assert set(caps) == {"cyl", "box", "scaled", "fallback", "escape"}
    assert caps["escape"].radius == pytest.approx(0.02, rel=0.01)  # its visual, not the 5 m box

    def check(c, center, axis, r, L):
        assert c.radius == pytest.approx(r, rel=1e-5)
        d = np.subtract(c.b, c.a)
        assert np.linalg.norm(d) == pytest.approx(L, rel=1e-5)
        assert abs(d @ axis) / np.linalg.norm(d) == pytest.approx(1.0, abs=1e-8)
        np.testing.assert_allclose(0.5 * np.add(c.a, c.b), center, atol=1e-6)

    check(caps["cyl"], [0.1, 0, 0.05], _urdf_rpy("0.3 -0.2 0.5")[:, 2], 0.02, 0.3)  # collision
    half = 0.5 * np.hypot(0.04, 0.03)
    check(caps["box"], [0, 0.2, 0], _urdf_rpy("1.0 0.4 -0.7")[:, 0], half, 0.4)
    check(caps["scaled"], [0, 0, 0.1], [0, 0, 1.0], half, 0.4)  # x scaled by 0.4, turned to z
    check(caps["fallback"], [0, 0, 0], [0, 0, 1.0], 0.01, 0.2)
    # a margin inflates every fitted radius, nothing else
    wide = {c.name: c for c in link_capsules(robot, margin=0.002)}
    for n, c in caps.items():
        assert wide[n].radius == pytest.approx(c.radius + 0.002, abs=1e-15)
        assert wide[n].a == c.a and wide[n].b == c.b
    # named links must have geometry
    assert [c.name for c in link_capsules(robot, ["box", "cyl"])] == ["box", "cyl"]
    for link, what in [("empty", "no <collision> or <visual>"), ("lost", "lost.stl"),
                       ("nope", "no link 'nope'"), ("zero", "zero size")]:
        with pytest.raises(ArmDescriptionError, match=f"(?s)'{link}'.*{what}|{what}"):
            link_capsules(robot, [link])
    with pytest.raises(ArmDescriptionError, match="margin"):
        link_capsules(robot, margin=-0.001)


# ---------------------------------------------------------------------- the TOML [collision]
def _psm_toml(tmp_path, collision: str) -> Path:
    src = (PSM / "dvrk_psm_classic.toml").read_text()
    src = src.replace('urdf = "psm.urdf"', f'urdf = "{PSM / "psm.urdf"}"')
    src = src.replace('package_dirs = ["."]', f'package_dirs = ["{PSM}"]')
    p = tmp_path / "psm.toml"
    p.write_text(src + "\n[collision]\n" + collision + "\n")
    return p


def _load(p):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RcmarmWarning)
        return rcmarm.load_robot(p)


def test_toml_auto_mesh_false_margin_and_explicit_entries(tmp_path):
    robot = _load(_psm_toml(tmp_path, "auto = true"))
    with pytest.warns(RcmarmWarning, match="PSM1_roll_link"):  # its mesh is not bundled
        caps = arm_capsules(robot)
    names = [c.name for c in caps]
    assert names[:2] == ["shaft", "tip"]
    assert set(names[2:]) == set(PSM_MESH_LINKS)  # not the RCM marker: a point, not a body
    fitted = {c.name: c for c in link_capsules(robot)}
    for c in caps[2:]:
        assert c == fitted[c.name]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once per robot: the controllers reset often
        assert arm_capsules(robot) == caps

    robot = _load(_psm_toml(tmp_path, 'auto = true\nmargin = 0.002\nPSM1_yaw_link = false\n'
                            'PSM1_base_link = { a = [0, 0, 0], b = [0, 0, 0.1], radius = 0.05 }\n'
                            'PSM1_RCM_link = "mesh"\ntip = false'))
    with pytest.warns(RcmarmWarning):
        caps = {c.name: c for c in arm_capsules(robot)}
    assert "PSM1_yaw_link" not in caps and "tip" not in caps
    assert caps["PSM1_base_link"].radius == 0.05  # explicit wins, no margin
    assert caps["PSM1_RCM_link"].radius == pytest.approx(0.017, rel=1e-6)  # named: fitted
    assert caps["PSM1_insertion_link"].radius == pytest.approx(
        fitted["PSM1_insertion_link"].radius + 0.002, abs=1e-15)
    assert caps["shaft"].radius == 0.004  # the defaults keep their radius

    robot = _load(_psm_toml(tmp_path, 'PSM1_pitch_4_link = "mesh"'))  # no auto: only that one
    assert [c.name for c in arm_capsules(robot)] == ["shaft", "tip", "PSM1_pitch_4_link"]


@pytest.mark.parametrize("entry, what", [
    ('PSM1_yaw_link = "meshes"', 'PSM1_yaw_link must be .*"mesh"'),
    ("PSM1_yaw_link = true", "PSM1_yaw_link must be"),
    ("auto = 1", "auto must be true or false"),
    ("margin = -0.001", "margin must be >= 0"),
    ('margin = "2 mm"', "margin must be numbers"),
    ("shaft = \"mesh\"", "shaft must be"),
])
def test_toml_bad_values_are_named_at_load(tmp_path, entry, what):
    with pytest.raises(ArmDescriptionError, match=what):
        _load(_psm_toml(tmp_path, entry))


@pytest.mark.parametrize("entry, what", [
    ('PSM1_roll_link = "mesh"', "PSM1_roll_link.*roll_4670.obj.*not found"),
    ('PSM1_pitch_link = "mesh"', "PSM1_pitch_link.*no geometry"),
    ('NoSuchLink = "mesh"', "NoSuchLink.*no link"),
])
def test_toml_mesh_links_without_geometry_are_named(tmp_path, entry, what):
    robot = _load(_psm_toml(tmp_path, entry))
    with pytest.raises(ArmDescriptionError, match=what):
        arm_capsules(robot)


# ------------------------------------------------------------- the safety tasks use them
class _Fixed:
    """Obstacles: a fixed sphere (a stand-in for another arm's capsule, real geometry)."""

    def __init__(self, p, r):
        self.A, self.R = np.atleast_2d(p), np.atleast_1d(r)

    def segments(self):
        return self.A, self.A.copy(), self.R


def _point_segment(p, a, b):
    d = b - a
    s = np.clip((p - a) @ d / (d @ d), 0, 1) if d @ d > 0 else 0.0
    return float(np.linalg.norm(p - a - s * d))


def test_arm_avoidance_keeps_d_safe_from_the_fitted_capsules(tmp_path):
    """The PSM Classic with ``auto = true`` reaches 3 cm along x; its instrument housing
    (a fitted capsule) swings through a sphere placed on its way. With ``arm_avoidance`` below
    the RCM task every capsule keeps d_safe = 1 cm from it (recomputed here from the logged q);
    without, the housing goes through it."""
    robot = _load(_psm_toml(tmp_path, "auto = true"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RcmarmWarning)
        caps = arm_capsules(robot)
    q0 = robot.home
    target = robot.pose(q0, robot.arm.eef_frame)
    target[:3, 3] += [0.03, 0.0, 0.0]
    free = simulate(robot, q0, target, controller=TaskPriority(build_stack().tasks))
    assert free.status == "converged"
    housing = next(c for c in caps if c.name == "PSM1_housing_link")
    B0, B1 = housing.segment(robot.fk(q0))[1], housing.segment(robot.fk(free.q[-1]))[1]
    center, radius = B0 + 0.9 * (B1 - B0), 0.005

    def distance(q):
        X = robot.fk(q)
        return min(_point_segment(center, *c.segment(X)) - c.radius - radius for c in caps)

    assert distance(q0) > 0.02
    assert min(distance(q) for q in free.q[::10]) < -0.02  # without the task: through it
    task = ArmAvoidance(_Fixed(center, radius), d_safe=0.01)
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [task]))
    res = simulate(robot, q0, target, controller=ctrl, max_time=1.0)
    d = np.array([distance(q) for q in res.q])
    assert d.min() >= 0.01 - 1e-6, d.min()
    assert d.min() < 0.0105  # it was the binding constraint (approaching d_safe at 1/k)
    X = robot.fk(res.q[int(np.argmin(d))])
    closest = min(caps, key=lambda c: _point_segment(center, *c.segment(X)) - c.radius)
    assert closest.name in PSM_MESH_LINKS  # a fitted capsule was the one held off
    assert res.rcm_drift < 1e-5


def test_the_docs_example_table_works(tmp_path):
    """docs/safety.md's [collision] example, appended to the PSM Classic's TOML, loads and
    gives what its comments say."""
    doc = (Path(__file__).parents[2] / "docs" / "safety.md").read_text(encoding="utf-8")
    section = doc.split("### Capsules fitted to the links' geometry", 1)[1]
    body = section.split("```toml\n", 1)[1].split("```", 1)[0]
    assert body.startswith("[collision]\n")
    robot = _load(_psm_toml(tmp_path, body.split("\n", 1)[1]))
    with pytest.warns(RcmarmWarning):
        caps = {c.name: c for c in arm_capsules(robot)}
    fitted = {c.name: c for c in link_capsules(robot, ["PSM1_RCM_link", "PSM1_insertion_link"])}
    assert set(caps) == {"shaft", "tip", *PSM_MESH_LINKS} - {"PSM1_yaw_link"} | {"PSM1_RCM_link"}
    assert caps["PSM1_base_link"].radius == 0.15
    assert caps["PSM1_RCM_link"].radius == pytest.approx(fitted["PSM1_RCM_link"].radius + 0.002)
    assert caps["PSM1_insertion_link"].radius == pytest.approx(
        fitted["PSM1_insertion_link"].radius + 0.002)


@pytest.mark.parametrize("model, toml, missing", [
    ("dvrk_psm_si", "dvrk_psm_si.toml", "PSM1_base_link"),
    ("dvrk_ecm_classic", "dvrk_ecm_classic.toml", "ECM_base_link"),
    ("dvrk_psm_si", "dvrk_psm_si_dh.toml", None),
    ("dvrk_ecm_classic", "dvrk_ecm_classic_dh.toml", None),
    ("arm_v1", "arm_v1.toml", None),
])
def test_auto_on_the_other_bundled_arms(tmp_path, model, toml, missing):
    """The family: the dVRK Si PSM and the Classic ECM ship their URDFs without meshes (every
    link skipped, one warning naming them; the RCM marker is not fitted), their DH models have no
    geometry (nothing fitted, no warning), Arm V1.0 fits its fourteen collision meshes; the
    shaft and tip stay."""
    import shutil

    shutil.copytree(MODELS / model, tmp_path / model)
    p = tmp_path / model / toml
    p.write_text(p.read_text() + "\n[collision]\nauto = true\n")
    robot = _load(p)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        names = [c.name for c in arm_capsules(robot)]
    texts = [str(w.message) for w in rec if issubclass(w.category, RcmarmWarning)]
    assert names[:2] == ["shaft", "tip"]
    if model == "arm_v1":
        assert len(names) == 2 + 14 and not texts
    else:
        assert names == ["shaft", "tip"]
        if missing is None:
            assert not texts
        else:
            assert len(texts) == 1 and missing in texts[0]
