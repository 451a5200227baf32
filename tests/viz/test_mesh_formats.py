"""Meshes beyond STL and where they are found (issue #15.6): Collada and OBJ through trimesh,
``package_dirs`` in the arm description and ``ROS_PACKAGE_PATH`` for ``package://`` meshes,
capsules along the links where meshes are missing."""

from __future__ import annotations

import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from helpers import PSM_DIR
from rcmarm.viz.meshes import (
    MeshError,
    capsule_triangles,
    link_geometry,
    load_mesh,
    stick_geometry,
)

trimesh = pytest.importorskip("trimesh")


def _box(extents=(0.02, 0.03, 0.05), at=(0.01, 0.0, 0.0)):
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(at)
    return m


def _area_volume(tris: np.ndarray) -> tuple[float, float]:
    """Surface area and (signed, divergence theorem) volume of a triangle soup, computed here
    independently of trimesh."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    return float(area), float(abs(vol))


@pytest.mark.parametrize("suffix", [".dae", ".obj", ".ply", ".stl"])
def test_a_box_mesh_reads_back_in_every_format(tmp_path, suffix):
    pytest.importorskip("collada") if suffix == ".dae" else None
    m = _box()
    p = tmp_path / f"box{suffix}"
    m.export(p)
    tris = load_mesh(p)
    assert tris.shape == (12, 3, 3)
    area, vol = _area_volume(tris)
    w, d, h = 0.02, 0.03, 0.05
    assert area == pytest.approx(2 * (w * d + w * h + d * h), rel=1e-6)
    assert vol == pytest.approx(w * d * h, rel=1e-6)
    np.testing.assert_allclose(tris.reshape(-1, 3).min(axis=0), [0.0, -0.015, -0.025],
                               atol=1e-7)


def test_broken_and_unknown_meshes_are_mesh_errors(tmp_path):
    (tmp_path / "bad.dae").write_text("<COLLADA>not really</COLLADA>")
    with pytest.raises(MeshError, match="unreadable mesh"):
        load_mesh(tmp_path / "bad.dae")
    (tmp_path / "x.fbx").write_bytes(b"\0" * 10)
    with pytest.raises(MeshError, match="unknown mesh format"):
        load_mesh(tmp_path / "x.fbx")
    with pytest.raises(MeshError, match="cannot read mesh"):
        load_mesh(tmp_path / "none.obj")


def _psm_copy(tmp_path, package_dirs: str | None):
    """The PSM test model in a folder of its own (its meshes are not there)."""
    d = tmp_path / "model"
    d.mkdir(parents=True)
    shutil.copy(PSM_DIR / "psm.urdf", d / "psm.urdf")
    toml = (PSM_DIR / "psm.toml").read_text()
    if package_dirs is not None:
        toml = f"package_dirs = [{package_dirs!r}]\n" + toml
    (d / "psm.toml").write_text(toml.replace("'", '"'))
    return d / "psm.toml"


def _fake_dvrk_model(root) -> list[str]:
    """A package ``dvrk_model`` holding a small box for every mesh the PSM names."""
    names = re.findall(r'filename="package://dvrk_model/([^"]+)"',
                       (PSM_DIR / "psm.urdf").read_text())
    pkg = root / "dvrk_model"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "package.xml").write_text("<package><name>dvrk_model</name></package>")
    for k, rel in enumerate(sorted(set(names))):
        p = pkg / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        _box(extents=(0.01, 0.01, 0.01 + 0.001 * k), at=(0, 0, 0)).export(p)
    return sorted(set(names))


def _load(toml):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        robot = rcmarm.load_robot(toml)
    return robot, [str(x.message) for x in w]


def test_package_dirs_point_at_the_meshes(tmp_path):
    pytest.importorskip("collada")
    meshes = _fake_dvrk_model(tmp_path / "ws" / "src")
    robot, msgs = _load(_psm_copy(tmp_path, "../ws/src"))
    assert not any("not found" in m for m in msgs), msgs
    geom = link_geometry(robot)
    with_mesh = [v for link in robot.urdf.links for v in link.visuals if v.kind == "mesh"]
    assert {v.filename for v in with_mesh} == {f"package://dvrk_model/{m}" for m in meshes}
    assert all(v.path is not None for v in with_mesh)
    assert all(v.path.is_relative_to((tmp_path / "ws").resolve()) for v in with_mesh)
    mesh_links = {robot.frame_id(link.name) for link in robot.urdf.links
                  if any(v.kind == "mesh" for v in link.visuals)}
    assert mesh_links <= set(geom)  # every link with a mesh has its (box) geometry
    # without package_dirs the same model misses them, and says so
    robot2, msgs2 = _load(_psm_copy(tmp_path / "b", None))
    assert not any("mesh file(s) not found" in m for m in msgs2)  # said where drawn, not here
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        link_geometry(robot2)
        link_geometry(robot2)  # once per robot
    assert sum("mesh file(s) not found" in str(x.message) for x in w) == 1
    assert all(v.path is None for link in robot2.urdf.links for v in link.visuals
               if v.kind == "mesh")


def test_ros_package_path_is_searched(tmp_path, monkeypatch):
    pytest.importorskip("collada")
    _fake_dvrk_model(tmp_path / "catkin" / "src" / "dvrk")  # src/<repo>/<package>
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"/nonexistent:{tmp_path / 'catkin' / 'src'}")
    robot, msgs = _load(_psm_copy(tmp_path, None))
    assert not any("not found" in m for m in msgs), msgs
    assert len(link_geometry(robot)) >= 10


def test_bad_package_dirs_is_an_arm_description_error(tmp_path):
    toml = _psm_copy(tmp_path, None)
    toml.write_text("package_dirs = 3\n" + toml.read_text())
    with pytest.raises(rcmarm.ArmDescriptionError, match="package_dirs"):
        rcmarm.load_robot(toml)


def test_capsule_triangles_span_the_segment():
    p0, p1, r = np.array([0.1, 0.0, 0.0]), np.array([0.1, 0.2, 0.3]), 0.01
    tris = capsule_triangles(p0, p1, r)
    v = tris.reshape(-1, 3)
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    s = (v - p0) @ u
    assert s.min() == pytest.approx(-r, abs=1e-9) and s.max() == pytest.approx(
        np.linalg.norm(p1 - p0) + r, abs=1e-9)
    radial = np.linalg.norm((v - p0) - np.outer(s, u), axis=1)
    assert radial.max() == pytest.approx(r, abs=1e-9)


@pytest.mark.parametrize("name", ["dvrk_psm_classic", "dvrk_psm_si", "dvrk_ecm_classic"])
def test_sticks_join_each_frame_to_its_children(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = rcmarm.load_robot(name)
    sticks = stick_geometry(robot)
    X = robot.fk(robot.home)
    parents = robot.frame_parents
    assert sticks
    for f, tris in sticks.items():
        world = tris.reshape(-1, 3) @ X[f, :3, :3].T + X[f, :3, 3]
        for c in np.flatnonzero(parents == f):
            d = np.linalg.norm(X[c, :3, 3] - X[f, :3, 3])
            if d > 1e-6:  # the capsule reaches the child's origin
                assert np.min(np.linalg.norm(world - X[c, :3, 3], axis=1)) <= 0.011


def test_the_viewer_draws_capsules_and_warns_once():
    pytest.importorskip("viser")
    import socket

    from rcmarm.viz.viewer import Viewer

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        v = Viewer(Path(__file__).parents[1] / "data" / "dvrk_psm" / "psm.toml", port=port)
    try:
        msgs = [str(x.message) for x in w if "mesh" in str(x.message)]
        assert len(msgs) == 1 and "drawn as capsules" in msgs[0] and "package_dirs" in msgs[0]
        assert len(v.stick_frames) >= 5
        assert set(v.stick_frames) <= set(v.link_meshes)
    finally:
        v.close()


def test_the_bundled_psm_classic_carries_its_arm_meshes():
    """The bundled dVRK PSM Classic finds its Collada meshes through package_dirs: the seven
    arm links and the instrument housing, at the size of the real arm (about half a metre)."""
    from rcmarm.viz.meshes import link_geometry, transform_triangles

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        robot = rcmarm.load_robot("dvrk_psm_classic")
    assert not [str(x.message) for x in w if "mesh" in str(x.message)]  # loading: no word
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        geo = link_geometry(robot)
    missing = [str(x.message) for x in w if "mesh" in str(x.message)]
    assert len(missing) == 1 and missing[0].startswith("5 mesh file(s) not found")
    names = {robot.frame_names[f] for f in geo}
    assert {"PSM1_base_link", "PSM1_yaw_link", "PSM1_pitch_2_link", "PSM1_pitch_3_link",
            "PSM1_pitch_4_link", "PSM1_pitch_5_link", "PSM1_insertion_link",
            "PSM1_housing_link"} <= names, sorted(names)
    X = robot.fk(robot.home)
    pts = np.concatenate([transform_triangles(X[f], t).reshape(-1, 3) for f, t in geo.items()])
    assert len(pts) > 10_000
    extent = pts.max(axis=0) - pts.min(axis=0)
    assert 0.2 < extent.max() < 1.0, extent
    # the RCM (the URDF's origin) lies outside the arm's body, in front of it
    rcm = X[robot.frame_id(robot.arm.rcm_frame), :3, 3]
    assert np.min(np.linalg.norm(pts - rcm, axis=1)) > 0.01


def test_info_of_a_model_without_some_meshes_says_nothing_about_them():
    """`rcmarm info dvrk_psm_classic` warned "5 mesh file(s) not found" though it draws nothing
    (issue 25.6): the meshes are mentioned where they are drawn, not on every load."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "rcmarm.cli", "info", "dvrk_psm_classic"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "mesh" not in r.stderr, r.stderr
