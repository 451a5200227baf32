"""Every Python snippet of README.md and docs/*.md runs as a user runs it (issue 25.4): saved as
a script file and run with ``python snippet.py`` in a fresh process, from a folder that looks
like a checkout (``examples``, ``src`` and ``tests`` linked in), so that a missing import, a
name defined only in another snippet or Dask's local cluster outside ``if __name__ ==
"__main__":`` fails here.

A snippet that cannot run alone says so in an HTML comment on the line before its fence, with
the reason:

- ``<!-- snippet: serves until Ctrl-C (why) -->``: it is run, and interrupted with SIGINT once it
  has printed its address (a viewer's ``serve_forever``);
- ``<!-- snippet: needs the server above: COMMAND -->``: COMMAND is started first, on a free
  port that replaces the snippet's port;
- ``<!-- snippet: needs a ROS graph: COMMAND -->``: COMMAND (``rcmarm ros ...``) is started
  first on the roscore at ``ROS_MASTER_URI`` (CI starts one; elsewhere the snippet is skipped
  when no master answers, saying so).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_FENCE = re.compile(r"^(?P<indent> *)```python\n(?P<code>.*?)^(?P=indent)```", re.M | re.S)
_MARK = re.compile(r"<!-- snippet: (?P<kind>serves until Ctrl-C|needs the server above"
                   r"|needs a ROS graph)"
                   r"(?P<rest>[^>]*)-->\s*$")
#: Extras a snippet needs, by a module it imports (skipped where one is not installed).
_NEEDS = {"mujoco": "mujoco", "rcmarm.study": "dask", "sweep": "dask", "rcmarm.Arm": "ruckig",
          "Viewer": "viser", "SceneViewer": "viser", "connect(": "zmq"}
TIMEOUT = 300
_CLI = "import sys; from rcmarm.cli import main; sys.exit(main())"


def snippets() -> list[tuple[str, str, str | None, str]]:
    """(id "doc:line", code, marker kind or None, marker text) of every python block."""
    out = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        for m in _FENCE.finditer(text):
            line = text[:m.start()].count("\n") + 1
            before = text[:m.start()].rstrip("\n").rsplit("\n", 1)[-1]
            mark = _MARK.search(before)
            code = textwrap.dedent(m.group("code"))
            out.append((f"{doc.relative_to(ROOT)}:{line}", code,
                        mark.group("kind") if mark else None,
                        mark.group("rest").strip(" :") if mark else ""))
    return out


SNIPPETS = snippets()


def _workdir(tmp_path: Path) -> Path:
    for name in ("examples", "src", "tests"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(ROOT / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["MPLBACKEND"] = "Agg"
    return env


def _skip_missing(code: str) -> None:
    import importlib.util

    for needle, module in _NEEDS.items():
        if needle in code and importlib.util.find_spec(module) is None:
            pytest.skip(f"needs {module}")


def _start_ros(rest: str, cwd: Path) -> subprocess.Popen:
    """Start ``rcmarm ros ...`` (the marker's COMMAND) on the master at ROS_MASTER_URI, once it
    serves; skip when no master answers (outside CI, where .ci/run starts one)."""
    import xmlrpc.client

    uri = os.environ.get("ROS_MASTER_URI", "http://127.0.0.1:11311")
    try:
        xmlrpc.client.ServerProxy(uri).getPid("/rcmarm_docs")
    except OSError:
        if os.environ.get("CI"):
            raise
        pytest.skip(f"no ROS master at {uri} (roscore; docs/ros.md)")
    cmd = rest.split("`")[1] if "`" in rest else rest
    argv = [a for a in cmd.split() if a]
    assert argv[:2] == ["rcmarm", "ros"], cmd
    server = subprocess.Popen([sys.executable, "-c", _CLI, *argv[1:]], cwd=cwd, env=_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert server.stdout is not None
    for line in server.stdout:
        if "Ctrl-C" in line:
            return server
    server.kill()
    raise AssertionError(f"{cmd} did not start: {server.stderr and server.stderr.read()}")


def test_every_doc_has_its_snippets_collected():
    assert len(SNIPPETS) >= 17
    for sid, code, kind, rest in SNIPPETS:
        assert code.strip(), sid
        if kind is not None:
            assert rest, f"{sid}: a marked snippet says why ({kind})"


@pytest.mark.parametrize("sid, code, kind, rest", SNIPPETS, ids=[s[0] for s in SNIPPETS])
def test_snippet_runs_as_a_script(tmp_path, sid, code, kind, rest):
    _skip_missing(code)
    cwd = _workdir(tmp_path)
    server = None
    try:
        if kind == "needs the server above":
            cmd = rest.split("`")[1] if "`" in rest else rest
            m = re.search(r"tcp://127\.0\.0\.1:(\d+)", code)
            assert m, f"{sid}: no address to replace"
            argv = [a for a in cmd.split() if a]
            assert argv[0] == "rcmarm" and "--port" in argv, cmd
            argv[argv.index("--port") + 1] = "0"
            server = subprocess.Popen([sys.executable, "-c", _CLI, *argv[1:]], cwd=cwd,
                                      env=_env(), stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True)
            address = None
            assert server.stdout is not None
            for line in server.stdout:
                if "Ctrl-C" in line:
                    break
                if (a := re.search(r"tcp://[\d.]+:\d+", line)) is not None:
                    address = a.group(0)
            assert address, "the server printed no address"
            code = code.replace(m.group(0), address)
        if kind == "needs a ROS graph":
            server = _start_ros(rest, cwd)
        script = cwd / "snippet.py"
        script.write_text(code, encoding="utf-8")
        if kind == "serves until Ctrl-C":
            p = subprocess.Popen([sys.executable, str(script)], cwd=cwd, env=_env(),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            lines: list[str] = []
            reader = threading.Thread(target=lambda: lines.extend(p.stdout or ()), daemon=True)
            reader.start()
            # it serves once it has printed every line it prints; then Ctrl-C, as a user would
            n_prints = code.count("print(")
            deadline = time.monotonic() + TIMEOUT
            while len(lines) < n_prints and p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.2)
            assert p.poll() is None, f"{sid} stopped before Ctrl-C: {p.stderr and p.stderr.read()}"
            assert len(lines) == n_prints, lines
            assert lines[0].startswith("http://127.0.0.1:"), lines
            time.sleep(1.0)
            p.send_signal(signal.SIGINT)
            _, err = p.communicate(timeout=60)
            reader.join(10)
            # Ctrl-C ends serve_forever with Python's KeyboardInterrupt, nothing else
            assert p.returncode in (0, 1, 130, -signal.SIGINT), (p.returncode, err)
            if p.returncode != 0:
                assert err.strip().splitlines()[-1] == "KeyboardInterrupt", err
            return
        r = subprocess.run([sys.executable, str(script)], cwd=cwd, env=_env(),
                           capture_output=True, text=True, timeout=TIMEOUT)
        assert r.returncode == 0, f"{sid} failed:\n{r.stdout}\n{r.stderr}"
        assert "Traceback" not in r.stderr, r.stderr
    finally:
        if server is not None:
            server.send_signal(signal.SIGINT)
            try:
                server.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                server.kill()
                server.communicate()
