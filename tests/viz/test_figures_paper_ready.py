"""Paper-ready figures (issue 25.1): in the column and page styles without titles no text of a
figure overlaps another (every text a draw renders: tick labels, axis labels, titles, group
headings, legend entries, notes), the 3-D tick labels stay clear of their tick marks (a minus
ran into the mark and "−0.25" read "0.25"), PDFs embed TrueType fonts, not Type 3 (which IEEE
PDF eXpress rejects), and eleven joints are drawn in eleven colours.

The texts are collected by recording every ``Text.draw`` call of one canvas draw, so the test
does not depend on how the library finds its tick labels."""

from __future__ import annotations

import itertools
import re
import shutil
import subprocess

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.colors import to_rgb  # noqa: E402
from matplotlib.text import Text  # noqa: E402

import rcmarm  # noqa: E402
from helpers import offset_pose  # noqa: E402
from rcmarm.control import TaskPriority  # noqa: E402
from rcmarm.sim import simulate  # noqa: E402
from rcmarm.viz import plot_run, run_figures  # noqa: E402
from rcmarm.viz.figures import (  # noqa: E402
    distinct_colors,
    figure_home,
    finish_figure,
    home_figure,
)


def drawn_texts(fig) -> list[tuple[Text, object]]:
    """(text, its window extent) of every non-empty visible text one draw of ``fig`` renders."""
    FigureCanvasAgg(fig)
    seen: list[tuple[Text, object]] = []
    orig = Text.draw

    def draw(self, renderer):
        orig(self, renderer)
        if self.get_visible() and self.get_text().strip():
            bb = self.get_window_extent(renderer)
            if bb.width > 0 and bb.height > 0:
                seen.append((self, bb))

    Text.draw = draw
    try:
        fig.canvas.draw()
    finally:
        Text.draw = orig
    return seen


def overlapping(fig) -> list[tuple[str, str]]:
    ts = drawn_texts(fig)
    assert len(ts) > 10  # the figure was drawn, with its labels
    return [(a.get_text(), b.get_text()) for (a, A), (b, B) in itertools.combinations(ts, 2)
            if A.overlaps(B)]


@pytest.fixture(scope="module")
def runs(robot):
    dp = [0.01, 0.005, -0.01]
    return {"cartesian5": simulate(robot, None, offset_pose(robot, dp, "cartesian5"),
                                   mode="cartesian5"),
            "task_priority": simulate(robot, None, offset_pose(robot, dp, "spherical"),
                                      controller=TaskPriority())}


@pytest.mark.parametrize("style", ["column", "page"])
@pytest.mark.parametrize("run", ["cartesian5", "task_priority"])
def test_no_text_overlaps_another_in_any_run_figure(runs, robot, style, run):
    res = runs[run]
    for key, fig in run_figures(res, robot).items():
        finish_figure(fig, title=False, style=style)
        assert overlapping(fig) == [], (key, style, run)


@pytest.mark.parametrize("style", ["column", "page"])
@pytest.mark.parametrize("title", [False, True])
def test_no_text_overlaps_another_in_the_home_figure(robot, style, title):
    fig = home_figure(robot)
    finish_figure(fig, title=title, style=style)
    assert overlapping(fig) == []


def test_joints_figure_fills_the_page_width_readably(runs, robot):
    fig = run_figures(runs["task_priority"], robot, ("joints",))["joints"]
    finish_figure(fig, title=False, style="column")
    w, h = fig.get_size_inches()
    assert w == pytest.approx(7.16) and h < 9.0  # on one page
    texts = drawn_texts(fig)
    assert min(t.get_fontsize() for t, _ in texts) >= 6.5
    heads = [t.get_text() for t, _ in texts if t in fig.texts]
    assert heads == ["Cartesian stages", "RCM arm", "wrist"]
    # every joint keeps its two panels inside the figure
    for ax in fig.axes:
        p = ax.get_position()
        assert 0 <= p.x0 < p.x1 <= 1 and 0 <= p.y0 < p.y1 <= 1


@pytest.mark.parametrize("style", ["screen", "column", "page"])
def test_3d_tick_labels_are_clear_of_their_tick_marks(robot, style):
    fig = home_figure(robot)
    finish_figure(fig, title=False, style=style)
    drawn = {id(t) for t, _ in drawn_texts(fig)}
    renderer = fig.canvas.get_renderer()
    checked = 0
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            for tick in axis.majorTicks:
                if id(tick.label1) not in drawn:
                    continue
                lab = tick.label1.get_window_extent(renderer)
                mark = tick.tick1line.get_window_extent(renderer)
                assert not lab.overlaps(mark), (style, axis.axis_name, tick.label1.get_text())
                checked += 1
    assert checked >= 8


def _fonts(pdf: bytes) -> list[bytes]:
    return re.findall(rb"/Subtype\s*/(\w+)", pdf)


def test_pdfs_embed_truetype_not_type3_fonts(runs, robot, tmp_path):
    import matplotlib

    before = matplotlib.rcParams["pdf.fonttype"]
    paths = list(plot_run(runs["task_priority"], robot, tmp_path / "run", fmt="pdf",
                          style="column", title=False).values())
    paths.append(figure_home(robot, tmp_path / "home.pdf", style="page"))
    paths.append(figure_home(robot, tmp_path / "home_screen.pdf"))
    from rcmarm.viz.safety import plot_safety

    t = np.linspace(0, 1, 20)
    paths.append(plot_safety(t, {"wall": 0.01 - t * 0.02}, tmp_path / "safety.pdf"))
    assert len(paths) == 9
    for p in paths:
        data = p.read_bytes()
        subtypes = _fonts(data)
        assert b"Type3" not in subtypes, p.name
        assert b"TrueType" in subtypes or b"CIDFontType2" in subtypes, (p.name, subtypes)
        if shutil.which("pdffonts"):
            out = subprocess.run(["pdffonts", str(p)], capture_output=True, text=True,
                                 check=True).stdout
            assert "Type 3" not in out and "TrueType" in out, (p.name, out)
    # set at save time, not for the whole process
    assert matplotlib.rcParams["pdf.fonttype"] == before


def test_the_3d_pdf_keeps_its_minus_signs(robot, tmp_path):
    if not shutil.which("pdftotext"):
        pytest.skip("pdftotext (poppler-utils) is not installed")
    p = figure_home(robot, tmp_path / "home.pdf", style="column", title=False)
    text = subprocess.run(["pdftotext", str(p), "-"], capture_output=True, text=True,
                          check=True).stdout
    assert re.search("\u22120\\.\\d", text), text  # U+2212 MINUS SIGN before a number


def test_eleven_joints_in_eleven_colours():
    cols = distinct_colors(11)
    assert len({tuple(np.round(c, 6)) for c in cols}) == 11
    # up to ten: matplotlib's default colours, in their order
    np.testing.assert_allclose(distinct_colors(10), [to_rgb(f"C{k}") for k in range(10)])
    many = distinct_colors(40)
    assert len({tuple(np.round(c, 6)) for c in many}) == 40


def test_plant_figure_draws_every_joint_in_its_own_colour():
    pytest.importorskip("mujoco")
    from rcmarm.sim.mujoco_plant import MujocoPlant
    from rcmarm.viz.physics import plant_figure

    robot = rcmarm.load_robot()
    X = robot.pose(robot.home, "Link13")
    X[:3, 3] += [0.005, 0.0, 0.0]
    res = simulate(robot, None, X, plant=MujocoPlant(), max_time=0.05)
    lines = plant_figure(res).axes[0].get_lines()
    assert len(lines) == robot.n == 11
    assert len({to_rgb(ln.get_color()) for ln in lines}) == 11


def test_study_figures_embed_truetype_fonts(tmp_path):
    pytest.importorskip("dask")
    from rcmarm.study.figures import ports_figure
    from rcmarm.study.ports import COLUMNS, PortStudy

    rng = np.random.default_rng(0)
    k = 6
    table = {c: rng.uniform(0.1, 1.0, k) for c in COLUMNS}
    ports = np.column_stack([rng.uniform(0.6, 0.8, k), rng.uniform(-0.1, 0.1, k),
                             np.full(k, -1.0)])
    normals = np.tile([0.0, 0.0, -1.0], (k, 1))
    targets = ports[:3] + [0.0, 0.0, -0.1]
    p = ports_figure(PortStudy(table, targets, ports, normals), tmp_path / "ports.pdf")
    subtypes = _fonts(p.read_bytes())
    assert subtypes and b"Type3" not in subtypes, subtypes
