"""docs/arms.md runs as written: the files it shows (a fenced block after ``<!-- file: NAME -->``)
are written to a temporary folder, and every ``rcmarm ...`` line of its ```bash blocks runs
there and exits with 0."""

from __future__ import annotations

import re
import shlex
import warnings
from pathlib import Path

import pytest

from rcmarm.cli import main

DOC = Path(__file__).parents[1] / "docs" / "arms.md"
TEXT = DOC.read_text(encoding="utf-8")
FILES = dict(re.findall(r"<!-- file: (\S+) -->\n```\w*\n(.*?)```", TEXT, re.S))
COMMANDS = [line.strip() for block in re.findall(r"```bash\n(.*?)```", TEXT, re.S)
            for line in block.splitlines() if line.strip().startswith("rcmarm ")]


def test_the_doc_has_files_and_commands():
    assert {"toy_rcm.urdf", "toy_rcm.toml", "toy_rcm.json", "toy_rcm_dh.toml"} <= set(FILES)
    assert len(COMMANDS) >= 10
    assert "docs/arms.md" in (DOC.parents[1] / "README.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("command", COMMANDS)
def test_command_runs(command, tmp_path, monkeypatch, capsys):
    for name, body in FILES.items():
        (tmp_path / name).write_text(body, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    argv = shlex.split(command)[1:]
    with warnings.catch_warnings():
        rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 0, f"{command}: {err}"
    assert out.strip()
