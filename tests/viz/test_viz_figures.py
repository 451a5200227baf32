"""Matplotlib figures: the home figure (document Figure 1) and the figures of a run."""

from __future__ import annotations

import math
import warnings

import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.figure import Figure

import rcmarm
from rcmarm.sim import simulate
from rcmarm.viz import draw_arm, figure_home, link_geometry, plot_run, run_figures
from rcmarm.viz.figures import (
    POSITION_FLOOR,
    RUN_FIGURES,
    _clip_segments,
    _clip_triangles,
    home_figure,
    instrument_axis_distance,
    skeleton_segments,
)


def _short_run(robot: rcmarm.Robot, max_time: float = 0.25):
    """A spherical-mode run towards a nearby target (document eqs. 21–22), stopped early."""
    q = robot.home.copy()
    for i, d in zip(robot.arm.spherical, [0.1, 0.08, 0.02, 0.2, 0.1, -0.1],
                    strict=True):
        q[i] += d
    X = robot.pose(q, robot.arm.eef_frame)
    return simulate(robot, None, X, mode="spherical", max_time=max_time)


@pytest.fixture(scope="module")
def robot() -> rcmarm.Robot:
    return rcmarm.load_robot()


@pytest.fixture(scope="module")
def run(robot):
    return _short_run(robot)


@pytest.fixture(scope="module")
def figs(run, robot) -> dict[str, Figure]:
    return run_figures(run, robot)


def _line(ax, label: str):
    found = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(found) == 1, (label, [ln.get_label() for ln in ax.get_lines()])
    return found[0]


def _axes(fig: Figure, label: str):
    found = [a for a in fig.axes if a.get_label() == label]
    assert len(found) == 1, label
    return found[0]


# ------------------------------------------------------------------------------ home figure
def test_figure_home_png_size_and_content(tmp_path, robot):
    p = figure_home(robot, tmp_path / "sub" / "home.png")  # folder created
    img = mpimg.imread(p)
    assert img.shape[:2] == (800, 1000)  # (H, W) from size_px=(1000, 800)
    assert img[..., :3].std() > 0.08  # not blank
    # Not only white: the dark gantry and the coloured triads are there.
    rgb = img[..., :3]
    assert (rgb.max(axis=2) < 0.3).mean() > 0.005
    red = (rgb[..., 0] > 0.7) & (rgb[..., 1] < 0.35) & (rgb[..., 2] < 0.35)
    assert red.sum() > 50
    assert [f.name for f in tmp_path.joinpath("sub").iterdir()] == ["home.png"]  # no temp left


def test_figure_home_custom_size(tmp_path, psm):
    # The PSM has no meshes: drawn as a skeleton with its RCM sphere.
    p = figure_home(psm, tmp_path / "psm.png", size_px=(600, 480), dpi=80)
    img = mpimg.imread(p)
    assert img.shape[:2] == (480, 600)
    assert img[..., :3].std() > 0.05


@pytest.mark.parametrize("model, parts", [
    ("arm_v1", {"Cartesian stages", "spherical arm", "instrument"}),
    ("psm", {"spherical arm", "instrument"}),  # the PSM has no Cartesian stages
])
def test_home_figure_names_frames_and_parts(model, parts, arm_v1, psm):
    robot = {"arm_v1": arm_v1, "psm": psm}[model]
    fig = home_figure(robot)
    (ax,) = fig.axes
    texts = {t.get_text().strip() for t in ax.texts}
    assert texts == {"base", "$p_{car}$", "RCM", "end effector"} | parts
    assert ax.get_xlabel() == "x [m]" and ax.get_zlabel() == "z [m]"
    assert robot.name in fig.get_suptitle()


def test_figure_home_bad_q(tmp_path, robot):
    with pytest.raises(rcmarm.ConfigurationError):
        figure_home(robot, tmp_path / "x.png", q=np.zeros(3))
    assert not (tmp_path / "x.png").exists()


# ------------------------------------------------------------------------------ draw_arm
def test_draw_arm_artists(robot):
    fig = Figure()
    ax = fig.add_subplot(projection="3d")
    q = robot.home
    arts = draw_arm(ax, robot, q)
    n_tris = sum(len(t) for t in link_geometry(robot).values())
    (pc,) = arts["meshes"]
    assert len(pc.get_facecolors()) == n_tris
    texts = sorted(t.get_text() for t in arts["frames"] if hasattr(t, "get_text"))
    assert texts == sorted(["base", "$p_{car}$", "RCM", "end effector"])
    # RCM marker at the RCM point; the instrument axis passes through it.
    p_rcm = robot.pose(q, robot.arm.rcm_frame)[:3, 3]
    (mark,) = arts["rcm"]
    np.testing.assert_allclose(np.ravel(mark._offsets3d), p_rcm, atol=1e-12)
    (axis_line,) = arts["instrument"]
    a, b = np.array(axis_line.get_data_3d()).T
    d = (b - a) / np.linalg.norm(b - a)
    r = p_rcm - a
    assert np.linalg.norm(r - (r @ d) * d) < 1e-9
    # Skeleton: one segment per frame with a parent at a different place.
    X = robot.fk(q)
    par = robot.tree.parent
    n_seg = sum(1 for i in range(1, len(par))
                if np.linalg.norm(X[i, :3, 3] - X[par[i], :3, 3]) > 1e-9)
    segs = skeleton_segments(robot, X)
    assert len(segs) == n_seg == 15
    np.testing.assert_allclose(segs[:, 1], X[[i for i in range(1, len(par)) if np.linalg.norm(
        X[i, :3, 3] - X[par[i], :3, 3]) > 1e-9], :3, 3])
    fig.draw_without_rendering()  # projects the 3D artists
    assert len(arts["skeleton"][0].get_segments()) == n_seg
    # Equal scale on x, y and z.
    lims = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()])
    ranges = lims[:, 1] - lims[:, 0]
    aspect = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(aspect / aspect.max(), ranges / ranges.max(), rtol=1e-9)


def test_draw_arm_clip_box(robot):
    fig = Figure()
    ax = fig.add_subplot(projection="3d")
    p = robot.pose(robot.home, robot.arm.rcm_frame)[:3, 3]
    lo, hi = p - 0.05, p + 0.05
    arts = draw_arm(ax, robot, robot.home, clip=(lo, hi))
    # The shaft crosses the box: it was split and kept, not dropped.
    assert len(arts["meshes"][0].get_facecolors()) > 0
    texts = [t.get_text() for t in arts["frames"] if hasattr(t, "get_text")]
    assert texts == ["RCM"]  # base, p_car and the end effector are outside the box
    np.testing.assert_allclose(ax.get_xlim(), (lo[0], hi[0]))
    np.testing.assert_allclose(ax.get_zlim(), (lo[2], hi[2]))


def test_clip_segments():
    lo, hi = np.zeros(3), np.ones(3)
    P0 = np.array([[-1.0, 0.5, 0.5], [0.2, 0.2, 0.2], [2.0, 2.0, 2.0], [0.5, -1.0, 0.5]])
    P1 = np.array([[2.0, 0.5, 0.5], [0.8, 0.8, 0.8], [3.0, 3.0, 3.0], [0.5, 0.5, 0.5]])
    segs = _clip_segments(P0, P1, lo, hi)
    np.testing.assert_allclose(segs, [[[0, 0.5, 0.5], [1, 0.5, 0.5]],  # crosses: cut at faces
                                      [[0.2, 0.2, 0.2], [0.8, 0.8, 0.8]],  # inside: kept
                                      [[0.5, 0.0, 0.5], [0.5, 0.5, 0.5]]])  # enters: cut once


def test_clip_triangles_keeps_the_inside_part():
    # A 1 m × 2 mm strip along x through the box [-0.1, 0.1]³: about 0.2 m of it is kept.
    a, b, c, d = [-0.5, 0, 0], [0.5, 0, 0], [0.5, 0.002, 0], [-0.5, 0.002, 0]
    tris = np.array([[a, b, c], [a, c, d]], dtype=float)
    lo, hi = np.full(3, -0.1), np.full(3, 0.1)
    kept, extra = _clip_triangles(tris, lo, hi, max_edge=0.01, extra=np.array([[1.0], [2.0]]))
    assert np.all(kept >= lo) and np.all(kept <= hi)
    area = 0.5 * np.linalg.norm(np.cross(kept[:, 1] - kept[:, 0], kept[:, 2] - kept[:, 0]),
                                axis=1).sum()
    assert 0.002 * (0.2 - 2 * 0.01) <= area <= 0.002 * 0.2 + 1e-12
    assert set(extra[:, 0]) == {1.0, 2.0}  # per-triangle data (colours) follow the pieces
    # A triangle entirely inside is kept as it is; one entirely outside is dropped.
    inside = np.array([[[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0]]], dtype=float)
    np.testing.assert_array_equal(_clip_triangles(inside, lo, hi, 0.01)[0], inside)
    assert len(_clip_triangles(inside + 1.0, lo, hi, 0.01)[0]) == 0


def test_draw_arm_without_arm_description(robot):
    bare = rcmarm.Robot(robot.urdf)  # no TOML: no RCM, no p_car
    fig = Figure()
    ax = fig.add_subplot(projection="3d")
    arts = draw_arm(ax, bare, np.zeros(bare.n))
    assert arts["rcm"] == [] and arts["instrument"] == []
    assert [t.get_text() for t in arts["frames"] if hasattr(t, "get_text")] == ["base"]


# ------------------------------------------------------------------------------ run figures
def test_run_figures_keys(figs):
    assert tuple(figs) == RUN_FIGURES
    assert all(isinstance(f, Figure) for f in figs.values())


def test_errors_figure_data(figs, run):
    ax1, ax2 = figs["errors"].axes
    np.testing.assert_array_equal(_line(ax1, "position error |p_e|").get_xdata(), run.t)
    np.testing.assert_allclose(_line(ax1, "position error |p_e|").get_ydata(),
                               run.position_error * 1e3)
    np.testing.assert_allclose(_line(ax2, r"orientation error $\theta_e$").get_ydata(),
                               np.degrees(run.orientation_error))
    eps = [ln for ln in ax1.get_lines() if ln.get_linestyle() == "--"]
    assert len(eps) == 1 and np.allclose(eps[0].get_ydata(), run.params["p_eps"] * 1e3)
    eps = [ln for ln in ax2.get_lines() if ln.get_linestyle() == "--"]
    assert len(eps) == 1 and np.allclose(eps[0].get_ydata(),
                                         math.degrees(run.params["theta_eps"]))
    assert ax1.get_yscale() == "log" and ax2.get_yscale() == "log"


def test_joints_figure_data_and_limits(figs, run, robot):
    fig = figs["joints"]
    for j, name in enumerate(robot.actuated_joint_names):
        ax_q, ax_v = _axes(fig, f"q:{name}"), _axes(fig, f"qd:{name}")
        np.testing.assert_array_equal(_line(ax_q, "q").get_ydata(), run.q[:, j])
        np.testing.assert_array_equal(_line(ax_v, "qd").get_ydata(), run.qd[:, j])
        assert np.allclose(_line(ax_q, "lower").get_ydata(), robot.lower[j])
        assert np.allclose(_line(ax_q, "upper").get_ydata(), robot.upper[j])
        assert np.allclose(_line(ax_v, "+velocity limit").get_ydata(), robot.velocity_limit[j])
        assert np.allclose(_line(ax_v, "-velocity limit").get_ydata(), -robot.velocity_limit[j])
        unit = "m" if robot.joint_types[j] == "prismatic" else "rad"
        assert ax_q.get_ylabel() == f"q [{unit}]"


def test_joints_figure_skips_infinite_limits(run):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        r = rcmarm.load_robot()  # a private copy: its limits are changed below
    j = r.arm.instrument_roll
    lo, hi, vel = r.lower.copy(), r.upper.copy(), r.velocity_limit.copy()
    lo[j], hi[j], vel[j] = -np.inf, np.inf, np.inf
    r.lower, r.upper, r.velocity_limit = lo, hi, vel
    fig = run_figures(run, r, ("joints",))["joints"]
    name = r.actuated_joint_names[j]
    labels_q = [ln.get_label() for ln in _axes(fig, f"q:{name}").get_lines()]
    labels_v = [ln.get_label() for ln in _axes(fig, f"qd:{name}").get_lines()]
    assert labels_q == ["q"] and labels_v == ["qd"]


def test_sigma_and_rcm_figure_data(figs, run, robot):
    (ax,) = figs["sigma"].axes
    np.testing.assert_array_equal(_line(ax, r"$\sigma_{min}$").get_ydata(), run.sigma_min)
    (ax,) = figs["rcm"].axes
    drift = _line(ax, r"RCM drift $|p_{rcm}(t) - p_{rcm}(0)|$").get_ydata()
    # The spherical mode keeps the RCM to rounding (~1e-15 m): below the 1 nm noise floor,
    # plotted as zero (in mm, the unit of a zero drift), not as 1e-12 mm of float noise.
    raw = np.linalg.norm(run.rcm - run.rcm[0], axis=1)
    assert raw.max() < POSITION_FLOOR
    np.testing.assert_array_equal(drift, np.zeros_like(raw))
    dist = _line(ax, r"instrument line from the incision $p_{rcm}(0)$").get_ydata()
    assert 0 < run.incision_distance.max() < POSITION_FLOOR
    np.testing.assert_array_equal(dist, np.zeros_like(raw))
    np.testing.assert_allclose(run.incision_distance,
                               instrument_axis_distance(robot, run.q, run.rcm[0]), atol=1e-15)
    assert ax.get_ylim()[0] == 0.0 and ax.get_ylabel() == "distance [mm]"
    assert any("zero to rounding" in t.get_text() for t in ax.texts)


def test_instrument_axis_distance_detects_a_moved_pivot(robot, run):
    d = instrument_axis_distance(robot, run.q, run.rcm[0] + [0.0, 0.01, 0.0])
    # The pivot moved 10 mm sideways (base y): the instrument is ~10 mm from it at home.
    assert d[0] == pytest.approx(0.01, abs=1e-9)


def test_arm_3d_figure_data(figs, run):
    for ax in figs["arm_3d"].axes[:2]:
        path = _line(ax, "end-effector path")
        np.testing.assert_allclose(np.array(path.get_data_3d()).T, run.eef[:, :3, 3])
        labels = [t.get_text() for t in ax.texts]
        assert "target" in labels and "RCM" in labels and "end effector" in labels


def test_plot_run_writes_pngs(tmp_path, run, robot):
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    out = plot_run(run, robot, tmp_path / "figs")
    assert set(out) == set(RUN_FIGURES)
    assert plt.get_fignums() == before  # no pyplot figures left behind
    sizes = {"arm_3d": (720, 1400), "errors": (672, 960), "sigma": (432, 960),
             "rcm": (432, 960)}
    for key, p in out.items():
        assert p == tmp_path / "figs" / f"{key}.png" and p.is_file()
        img = mpimg.imread(p)
        if key in sizes:
            assert img.shape[:2] == sizes[key], key
        assert img[..., :3].std() > 0.03, key
    assert sorted(f.name for f in (tmp_path / "figs").iterdir()) == sorted(
        f"{k}.png" for k in RUN_FIGURES)


def test_run_figures_reject_a_foreign_result(run, psm):
    with pytest.raises(rcmarm.RcmarmError, match="expected"):
        run_figures(run, psm)
    with pytest.raises(rcmarm.RcmarmError, match="unknown run figure"):
        run_figures(run, rcmarm.load_robot(), ("nope",))
