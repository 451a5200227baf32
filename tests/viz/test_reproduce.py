"""``reproduce`` (issue 25.2): the design document's figures regenerated into a folder with the
table document figure -> file -> command, the same run as the README's main job on the command
line, and docs/img rebuilt by the same code (every picture there has a maker)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from rcmarm.cli import reproduce as reproduce_cli  # noqa: E402
from rcmarm.exceptions import RcmarmError  # noqa: E402
from rcmarm.viz.reproduce import (  # noqa: E402
    DOC_FIGURES,
    OTHER_DOCS_IMG,
    main_job,
    rebuild_docs_img,
    reproduce,
)

PNG = b"\x89PNG\r\n\x1a\n"
DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("figures")
    return d, reproduce(d)


def test_every_document_figure_is_written_with_the_table(out):
    d, written = out
    assert list(written) == [f.key for f in DOC_FIGURES]
    for f in DOC_FIGURES:
        p = written[f.key]
        assert p == d / f.file and p.read_bytes()[:8] == PNG and p.stat().st_size > 10_000
    table = (d / "FIGURES.md").read_text()
    rows = [r for r in table.splitlines() if r.startswith("| ") and "`" in r]
    assert len(rows) == len(DOC_FIGURES)
    for f, row in zip(DOC_FIGURES, rows, strict=True):
        figure, file, cmd = (c.strip() for c in row.strip("|").split(" | "))
        assert figure == f.figure and file == f"`{f.file}`" and cmd == f"`{f.command}`"
    assert {"home", "reach", "errors", "joints"} <= set(written)


def test_the_main_job_is_the_readmes_command(tmp_path, capsys):
    from rcmarm.cli import main

    assert main(["simulate", "--offset", "0.02", "0.01", "-0.03", "0", "0", "0.3", "--out",
                 str(tmp_path / "reach"), "--no-plots"]) == 0
    capsys.readouterr()
    run = np.load(tmp_path / "reach" / "run.npz")
    res = main_job()
    assert res.status == "converged"
    np.testing.assert_array_equal(run["q"], res.q)
    np.testing.assert_array_equal(run["t"], res.t)


def test_reproduce_styles_and_formats(tmp_path):
    w = reproduce(tmp_path, ["home", "joints"], style="column", fmt="pdf")
    assert [p.name for p in w.values()] == ["home.pdf", "joints.pdf"]
    for p in w.values():
        data = p.read_bytes()
        assert data[:5] == b"%PDF-" and b"/Type3" not in data.replace(b" ", b"")
    with pytest.raises(RcmarmError, match="unknown figure 'fig9'; valid: home, reach"):
        reproduce(tmp_path, ["fig9"])
    with pytest.raises(RcmarmError, match="unknown figure style"):
        reproduce(tmp_path, ["home"], style="poster")


def test_docs_img_is_rebuilt_by_the_same_code(tmp_path):
    made = {f.docs_img for f in DOC_FIGURES if f.docs_img}
    on_disk = {p.name for p in DOCS_IMG.glob("*.png")}
    # every picture of docs/img is made by reproduce or named with its command
    assert on_disk <= made | set(OTHER_DOCS_IMG), on_disk - made - set(OTHER_DOCS_IMG)
    assert made <= on_disk
    w = rebuild_docs_img(tmp_path, ["home", "reach"])
    assert {p.name for p in w.values()} == {"home.png", "reach.png"}
    # the same figure as reproduce's: the same pixels size, the same drawing code
    from PIL import Image

    with Image.open(w["home"]) as a, Image.open(DOCS_IMG / "home.png") as b:
        assert a.size == b.size


def test_reproduce_cli_module(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="rcmarm")
    sub = parser.add_subparsers(dest="command")
    reproduce_cli.register(sub)
    args = parser.parse_args(["reproduce", "--out", str(tmp_path), "--only", "home", "--json"])
    assert reproduce_cli.run(args) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == {"home": str(tmp_path / "home.png")}
    assert (tmp_path / "FIGURES.md").is_file()
    with pytest.raises(SystemExit):
        parser.parse_args(["reproduce", "--style", "poster"])
    capsys.readouterr()
