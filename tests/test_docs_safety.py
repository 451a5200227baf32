"""docs/safety.md runs as written: its Python example, its scene file, its command."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

from rcmarm.cli import main
from rcmarm.scene import load_scene

DOC = Path(__file__).parents[1] / "docs" / "safety.md"
TEXT = DOC.read_text(encoding="utf-8")


def test_python_example_runs(tmp_path):
    code = re.findall(r"```python\n(.*?)```", TEXT, re.S)[0]
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    status, margin = proc.stdout.split()[:2]
    assert status == "converged" and float(margin) >= 0.0


def test_scene_file_is_the_example_and_runs(tmp_path, capsys):
    body = re.findall(r"<!-- file: two_arms_scene.toml -->\n```toml\n(.*?)```", TEXT, re.S)[0]
    p = tmp_path / "two_arms_scene.toml"
    p.write_text(body, encoding="utf-8")
    scene = load_scene(p)
    assert [a.name for a in scene.arms] == ["v1", "psm"]
    cmd = re.findall(r"```bash\n(rcmarm .*?)\n```", TEXT, re.S)[0]
    argv = shlex.split(cmd)[1:]
    argv[argv.index("--scene") + 1] = str(p)
    argv[argv.index("--out") + 1] = str(tmp_path / "out")
    argv[argv.index("--max-time") + 1] = "0.2"
    assert main(argv + ["--no-plots", "--exit-zero"]) == 0
    assert "smallest margin" in capsys.readouterr().out
    assert "docs/safety.md" in (DOC.parents[1] / "README.md").read_text(encoding="utf-8")
