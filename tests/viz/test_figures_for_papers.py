"""Figures for papers (issue #15.2): the format from the suffix, dpi, no title, styles, SI units
by magnitude, noise floors, the tasks figure's last row and bounds, the arm_3d legend clear of
the axis labels, the joints grouped by arm part."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import rcmarm  # noqa: E402
from helpers import offset_pose  # noqa: E402
from rcmarm.cli import main  # noqa: E402
from rcmarm.control import TaskPriority  # noqa: E402
from rcmarm.sim import simulate  # noqa: E402
from rcmarm.viz import plot_run, run_figures  # noqa: E402
from rcmarm.viz.figures import (  # noqa: E402
    ANGLE_FLOOR,
    finish_figure,
    home_figure,
    inequality_tasks,
    si_scale,
)


@pytest.fixture(scope="module")
def c5(robot):  # a pure translation in cartesian5: orientation error is float noise
    return simulate(robot, None, offset_pose(robot, [0.01, 0.005, -0.01], "cartesian5"),
                    mode="cartesian5")


@pytest.fixture(scope="module")
def full(robot):  # task priority: the RCM drifts by a few hundred nm
    return simulate(robot, None, offset_pose(robot, [0.01, 0.005, -0.01]),
                    controller=TaskPriority())


MAGIC = {".png": b"\x89PNG\r\n\x1a\n", ".pdf": b"%PDF-", ".svg": b"<?xml"}


@pytest.mark.parametrize("suffix", list(MAGIC))
def test_figure_home_format_follows_the_suffix(tmp_path, capsys, suffix):
    out = tmp_path / f"home{suffix}"
    assert main(["figure", "home", "--out", str(out)]) == 0
    data = out.read_bytes()
    assert data.startswith(MAGIC[suffix])
    if suffix == ".svg":
        assert b"<svg" in data[:2000]
    if suffix == ".pdf":
        assert data.rstrip().endswith(b"%%EOF")
    capsys.readouterr()


def test_an_unknown_suffix_is_refused_before_drawing(tmp_path, capsys):
    assert main(["figure", "home", "--out", str(tmp_path / "home.jpg")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rcmarm: error: ") and "unknown figure format '.jpg'" in err
    assert list(tmp_path.iterdir()) == []


def test_dpi_sets_the_resolution_not_the_size(tmp_path, capsys):
    from PIL import Image

    assert main(["figure", "home", "--out", str(tmp_path / "a.png")]) == 0
    assert main(["figure", "home", "--out", str(tmp_path / "b.png"), "--dpi", "240"]) == 0
    capsys.readouterr()
    with Image.open(tmp_path / "a.png") as a, Image.open(tmp_path / "b.png") as b:
        assert a.size == (1000, 800) and b.size == (2000, 1600)
        assert b.info["dpi"][0] == pytest.approx(240, abs=1)


def test_no_title_hides_the_title_and_subtitle(robot):
    fig = home_figure(robot)
    texts = {t.get_text() for t in fig.texts if t.get_visible()} | {fig._suptitle.get_text()}
    assert any("home configuration" in t for t in texts)
    finish_figure(fig, title=False)
    assert not fig._suptitle.get_visible()
    assert all(not t.get_visible() for t in fig.texts if "coordinate systems" in t.get_text())


def test_no_title_for_run_figures(c5, robot, tmp_path):
    figs = run_figures(c5, robot, ("errors", "rcm", "arm_3d"))
    for f in figs.values():
        finish_figure(f, title=False)
    assert figs["errors"].axes[0].title.get_visible() is False
    assert figs["arm_3d"]._suptitle.get_visible() is False
    paths = plot_run(c5, robot, tmp_path, which=("errors",), fmt="pdf", title=False)
    assert paths["errors"].suffix == ".pdf" and paths["errors"].read_bytes()[:5] == b"%PDF-"


def test_column_style_is_a_column_wide_with_readable_fonts(c5, robot):
    from matplotlib.text import Text

    fig = run_figures(c5, robot, ("errors",))["errors"]
    finish_figure(fig, style="column")
    assert fig.get_size_inches()[0] == pytest.approx(3.5)
    sizes = [t.get_fontsize() for t in fig.findobj(Text) if t.get_text()]
    assert min(sizes) >= 6.5
    fig3 = run_figures(c5, robot, ("arm_3d",))["arm_3d"]
    finish_figure(fig3, style="column")  # 3-D: a page's width at least
    assert fig3.get_size_inches()[0] == pytest.approx(7.16)
    with pytest.raises(rcmarm.RcmarmError, match="unknown figure style"):
        finish_figure(fig, style="poster")


def test_si_scale():
    assert si_scale(0.02) == (1e3, "mm")
    assert si_scale(1.5) == (1.0, "m")
    assert si_scale(4.9e-7) == (1e9, "nm")
    assert si_scale(3e-6) == (1e6, "µm")
    assert si_scale(1e-12) == (1e9, "nm")


def test_orientation_noise_of_a_pure_translation_is_zero_not_1e_18(c5, robot):
    assert 0 < c5.orientation_error.max() < ANGLE_FLOOR  # float noise, 1e-18 rad
    ax = run_figures(c5, robot, ("errors",))["errors"].axes[1]
    (ln,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("orientation")]
    np.testing.assert_array_equal(ln.get_ydata(), 0.0)
    assert ax.get_yscale() == "linear" and ax.get_ylim()[1] <= 1.0
    assert any("zero to rounding" in t.get_text() for t in ax.texts)


def test_rcm_drift_in_the_unit_of_its_magnitude(full, robot):
    drift = np.linalg.norm(full.rcm - full.rcm[0], axis=1)
    assert 1e-7 < drift.max() < 1e-6  # a few hundred nm
    ax = run_figures(full, robot, ("rcm",))["rcm"].axes[0]
    assert ax.get_ylabel() == "distance [nm]"
    (ln,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("RCM drift")]
    np.testing.assert_allclose(ln.get_ydata(), np.where(drift < 1e-9, 0, drift) * 1e9)
    assert "nm)" in ax.get_title()


def test_tasks_figure_leaves_out_the_unrun_last_row_and_the_bounds(full, robot):
    assert "joint_limits" in full.task_errors
    assert inequality_tasks(full) == {"joint_limits"}
    # the last row's command did not run (its rates are zero): its residual spikes
    r = full.task_errors["rcm"]
    assert r[-1] > 1e3 * max(np.median(r[:-1]), 1e-15)
    ax = run_figures(full, robot, ("tasks",))["tasks"].axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert labels == ["1: rcm", "2: pose", "3: limit_avoidance"]
    for ln in ax.get_lines():
        assert len(ln.get_xdata()) == len(full.t) - 1
    assert max(ax.get_lines()[0].get_ydata()) < 1e-9


def test_arm_3d_legend_is_clear_of_the_axis_labels(robot):
    for mode in ("cartesian5", "spherical", "full"):
        res = simulate(robot, None, offset_pose(robot, [0.01, 0.005, -0.01], mode), mode=mode,
                       max_time=0.05)
        fig = run_figures(res, robot, ("arm_3d",))["arm_3d"]
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        rend = canvas.get_renderer()
        leg = fig.legends[0].get_window_extent(rend)
        for ax in fig.axes[:2]:
            for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
                lab = axis.label.get_window_extent(rend)
                assert not leg.overlaps(lab), (mode, axis.label.get_text())
                for t in axis.get_ticklabels():
                    if t.get_text():
                        assert not leg.overlaps(t.get_window_extent(rend)), (mode, t)


def test_joints_grouped_by_arm_part_readable(full, robot):
    from matplotlib.text import Text

    fig = run_figures(full, robot, ("joints",))["joints"]
    groups = [t.get_text() for t in fig.texts]
    assert groups[:3] == ["Cartesian stages", "RCM arm", "wrist"]
    ticks = [t.get_fontsize() for ax in fig.axes for t in ax.get_yticklabels()]
    assert min(ticks) >= 8
    titles = [a.get_title() for a in fig.axes if a.get_title()]
    assert len(titles) == robot.n
    assert min(t.get_fontsize() for t in fig.findobj(Text) if t.get_text()) >= 8


def test_simulate_plot_options(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["simulate", "--offset", "0.005", "0", "0", "--out", str(out), "--json",
                 "--plot-format", "svg", "--no-title", "--style", "column"]) == 0
    s = json.loads(capsys.readouterr().out)
    svgs = [f for f in s["files"] if f.endswith(".svg")]
    assert len(svgs) == 5 and all(open(f, "rb").read(5) == b"<?xml" for f in svgs)
