"""docs/physics.md runs as written: its Python example and its ``rcmarm`` commands."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from rcmarm.cli import main

DOC = Path(__file__).parents[1] / "docs" / "physics.md"
TEXT = DOC.read_text(encoding="utf-8")


def _commands() -> list[str]:
    out = []
    for block in re.findall(r"```bash\n(.*?)```", TEXT, re.S):
        joined = re.sub(r"\\\n\s*", " ", block)
        out += [ln.split("#")[0].strip() for ln in joined.splitlines()
                if ln.strip().startswith("rcmarm ")]
    return out


def test_python_example_runs(tmp_path):
    code = re.search(r"```python\n(.*?)```", TEXT, re.S).group(1)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    status, err, force = proc.stdout.split()
    assert status == "converged" and float(err) <= 1e-4 and float(force) > 0


@pytest.mark.parametrize("command", _commands())
def test_command_runs(command, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    examples = str(DOC.parents[1] / "examples") + "/"  # the repository's, from any folder
    argv = [a.replace("examples/", examples, 1) if a.startswith("examples/") else a
            for a in shlex.split(command)[1:]]
    assert main(argv) == 0
    assert capsys.readouterr().out.strip()


def test_the_doc_is_linked():
    assert len(_commands()) == 4
    assert "docs/physics.md" in (DOC.parents[1] / "README.md").read_text(encoding="utf-8")


def test_the_tissue_table_is_the_examples():
    """The [[tissue]] of section 4 is examples/tissue_scene.toml's (which the doc's command
    runs)."""
    import tomllib

    body = re.findall(r"<!-- file: tissue_scene.toml -->\n```toml\n(.*?)```", TEXT, re.S)[0]
    example = DOC.parents[1] / "examples" / "tissue_scene.toml"
    assert tomllib.loads(body)["tissue"] == tomllib.loads(
        example.read_text(encoding="utf-8"))["tissue"]
