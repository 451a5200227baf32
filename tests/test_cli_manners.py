"""What every subcommand of the CLI shares (issue #15.5): one error prefix, documented exit
codes for runs that do not converge, a closed pipe that ends quietly, SIGTERM through the
clean-up."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rcmarm import cli
from rcmarm.cli import EXIT_CODES, main

CLI = [sys.executable, "-m", "rcmarm.cli"]


@pytest.mark.parametrize("argv, line", [
    (["simulate", "--no-plots"], "rcmarm: error: simulate: give exactly one of --target or "
                                 "--offset"),
    (["frobnicate"], "rcmarm: error: argument COMMAND: invalid choice: 'frobnicate'"),
    (["fk", "--bogus"], "rcmarm: error: unrecognized arguments: --bogus"),
    (["compare", "arm_v1", "arm_v1", "--samples", "2"],
     "rcmarm: error: compare: --samples must be at least 4, got 2"),
    (["fk", "nope_model"], "rcmarm: error: model file not found: nope_model"),
])
def test_one_error_prefix(capsys, argv, line):
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith(line), err
    assert len(err.splitlines()) == 1


def test_a_run_that_does_not_converge_exits_3_unless_exit_zero(tmp_path, capsys):
    argv = ["simulate", "--offset", "0.02", "0", "0", "--max-time", "0.05", "--no-plots",
            "--out", str(tmp_path / "r"), "--json"]
    assert main(argv) == cli.EXIT_NOT_REACHED == 3
    assert json.loads(capsys.readouterr().out)["status"] == "max_time"
    assert main([*argv, "--exit-zero"]) == 0
    capsys.readouterr()
    assert set(EXIT_CODES) == {0, 1, 2, 3, 4, 130, 141, 143}


def test_a_stalled_run_exits_3(tmp_path, capsys):
    # Far beyond the reach of the Cartesian stages: the joints stop at their limits.
    rc = main(["simulate", "--offset", "0", "0", "-0.5", "--mode", "cartesian5",
               "--no-plots", "--out", str(tmp_path / "r"), "--json", "--max-time", "30"])
    s = json.loads(capsys.readouterr().out)
    assert s["status"] in ("stalled", "singular", "no_progress") and rc == 3


def test_broken_pipe_ends_quietly():
    # the reader is gone before the command writes: no traceback, no error line, code 141
    p = subprocess.Popen([*CLI, "fk", "--all", "--json"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read().decode()
    p.wait(timeout=120)
    assert err == "" and p.returncode == cli.EXIT_BROKEN_PIPE


def test_broken_pipe_in_a_shell_pipeline():
    p = subprocess.run(f"{sys.executable} -m rcmarm.cli info --json | head -c 20",
                       shell=True, capture_output=True, text=True, timeout=120)
    assert len(p.stdout) == 20 and p.stderr == ""


def test_fk_outside_the_limits_warns_once(capsys):
    assert main(["fk", "--q", "2", *["0"] * 10]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("rcmarm: warning: q is outside the joint "
                                               "limits (computed anyway): Joint1 = 2")
