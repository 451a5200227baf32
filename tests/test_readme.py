"""The README's Python example runs as written and prints what it promises."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).parents[1] / "README.md"


def test_readme_python_example_runs(tmp_path):
    m = re.search(r"## Python\n\n```python\n(.*?)```", README.read_text(), re.S)
    assert m, "the README has a Python example"
    script = tmp_path / "readme_example.py"
    script.write_text(m.group(1))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.split("\n")
    assert lines[0] == "(13, 11)"  # the coupling matrix A of eq. 2
    status, steps, err, drift = lines[1].split()
    assert status == "converged" and int(steps) > 0
    assert float(err) < 1e-4 and float(drift) < 1e-12  # the instrument line on the incision


def test_readme_commands_match_ci():
    """The README's two set-up commands are the ones .ci/run runs."""
    text = README.read_text()
    ci = (README.parent / ".ci" / "run").read_text()
    block = re.search(r"## Set-up.*?```bash\n(.*?)```", text, re.S).group(1)
    cmds = [ln for ln in block.splitlines() if ln and not ln.startswith("#")]
    assert len(cmds) == 2
    for c in cmds:
        assert c in ci, c
