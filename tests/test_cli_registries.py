"""The CLI's choices are the library's registries (issue #22.6): a plant and a solver registered
at run time are accepted by ``rcmarm simulate`` and ``rcmarm serve`` (and listed in their help),
and a run names them; the CLI is one package with one way to add a command."""

from __future__ import annotations

import argparse
import json

import pytest

from rcmarm import cli
from rcmarm.cli import _base
from rcmarm.control import modes as modes_mod
from rcmarm.control import priority as priority_mod
from rcmarm.control import solvers as solvers_mod
from rcmarm.control.solvers import PseudoInverse
from rcmarm.exceptions import InvalidArgumentError
from rcmarm.sim import plant as plant_mod
from rcmarm.sim.plant import KinematicPlant, make_plant, register_plant

BUILT = {}


class ToyPlant(KinematicPlant):
    """The kinematic plant under another name, counting its starts."""

    name = "toy"

    def __init__(self, servo_tau: float | None = None):
        super().__init__(servo_tau)
        BUILT["plant"] = BUILT.get("plant", 0) + 1


class ToySolver(PseudoInverse):
    """The pseudo-inverse under another name, counting its solves."""

    name = "toy_pinv"

    def solve(self, J, t):
        BUILT["solves"] = BUILT.get("solves", 0) + 1
        return super().solve(J, t)


@pytest.fixture
def registered(monkeypatch):
    """``toy`` registered as a plant and ``toy_pinv`` as a solver, for this test only."""
    monkeypatch.setattr(plant_mod, "PLANT_REGISTRY", dict(plant_mod.PLANT_REGISTRY))
    monkeypatch.setitem(solvers_mod.SOLVERS, "toy_pinv", ToySolver)
    register_plant("toy", ToyPlant)
    BUILT.clear()
    yield
    BUILT.clear()


def _choices(parser: argparse.ArgumentParser, command: str, dest: str) -> tuple:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    action = next(a for a in sub.choices[command]._actions if a.dest == dest)
    return tuple(action.choices)


def _help(parser: argparse.ArgumentParser, command: str) -> str:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[command].format_help()


def test_a_registered_plant_and_solver_are_choices_of_simulate_and_serve(registered):
    parser = cli.build_parser()
    for command in ("simulate", "serve", "teleop"):
        assert "toy" in _choices(parser, command, "plant")
        assert "{kinematic,mujoco,ros,toy}" in _help(parser, command)
    assert "toy_pinv" in _choices(parser, "simulate", "solver")
    assert "toy_pinv" in _help(parser, "simulate")
    args = parser.parse_args(["simulate", "--offset", "0", "0", "0", "--plant", "toy",
                              "--solver", "toy_pinv"])
    assert (args.plant, args.solver) == ("toy", "toy_pinv")
    args = parser.parse_args(["serve", "--plant", "toy"])
    assert args.plant == "toy" and args.func.__name__ == "run_serve"


def test_without_registration_the_name_is_refused(capsys):
    """The same names before registration: a one-line usage error, exit 2."""
    assert "toy" not in plant_mod.PLANT_REGISTRY
    for argv in (["simulate", "--offset", "0", "0", "0", "--plant", "toy"],
                 ["serve", "--plant", "toy"],
                 ["simulate", "--offset", "0", "0", "0", "--solver", "toy_pinv"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "invalid choice: 'toy" in err[0], err


def test_simulate_runs_the_registered_plant_and_solver(registered, tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli.main(["simulate", "--offset", "0.01", "0", "-0.01", "--plant", "toy", "--solver",
                   "toy_pinv", "--no-plots", "--json", "--out", str(out)])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0 and summary["status"] == "converged"
    assert BUILT["plant"] == 1 and BUILT["solves"] > 0  # they ran, not the built-ins
    assert summary["plant"] == "toy"
    saved = json.loads((out / "summary.json").read_text())
    assert saved["recipe"]["plant"] == "toy"
    assert saved["recipe"]["controller"]["solver"]["name"] == "toy_pinv"


def test_serve_builds_the_registered_plant(registered):
    """``rcmarm serve --plant toy`` hands the name to rcmarm.Arm, which builds the plant."""
    from rcmarm.drive import Arm

    args = cli.build_parser().parse_args(["serve", "--plant", "toy"])
    arm = Arm(args.model, mode=args.mode, rate=args.rate, plant=args.plant)
    try:
        assert isinstance(arm.plant, ToyPlant) and BUILT["plant"] == 1
    finally:
        arm.stop()


def test_the_other_choices_are_the_registries(monkeypatch):
    """Modes, tool modes, priority algorithms and backends are read when the parser is built."""
    parser = cli.build_parser()
    assert _choices(parser, "simulate", "mode") == tuple(modes_mod.MODES)
    assert _choices(parser, "view", "mode") == tuple(modes_mod.MODES)
    assert _choices(parser, "serve", "mode") == modes_mod.tool_modes() == ("spherical", "full")
    assert _choices(parser, "simulate", "algorithm") == tuple(priority_mod.PRIORITY_SOLVERS)
    assert set(_choices(parser, "simulate", "backend")) == {"auto", "fast", "reference"}
    assert _choices(parser, "jacobian", "which") == ("car5", "car6", "rcm", "all")

    class Tool(modes_mod.Spherical):
        name = "tool_too"

    monkeypatch.setitem(modes_mod.MODES, "tool_too", Tool)
    monkeypatch.setitem(priority_mod.PRIORITY_SOLVERS, "mine", priority_mod.NullSpace)
    parser = cli.build_parser()
    assert "tool_too" in _choices(parser, "simulate", "mode")
    assert "tool_too" in _choices(parser, "serve", "mode")  # an end-effector mode
    assert "mine" in _choices(parser, "simulate", "algorithm")
    assert "mine" in _help(parser, "simulate")


def test_one_registration_mechanism():
    """Every command comes from one module of COMMAND_MODULES, through its ``register``, and
    names the function that runs it."""
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    seen: dict[str, str] = {}
    for m in cli.COMMAND_MODULES:
        before = set(sub.choices)
        m.register(sub)
        for name in set(sub.choices) - before:
            seen[name] = m.__name__
            assert callable(sub.choices[name].get_default("func")), name
    assert set(seen) == {"info", "compare", "fk", "jacobian", "simulate", "rerun", "figure",
                         "reproduce",
                         "view", "serve", "teleop", "keys", "export", "workspace", "ports",
                         "sweep", "design", "replay", "ros", "plan"}
    assert all(v.startswith("rcmarm.cli.") for v in seen.values())


def test_register_plant_checks_its_arguments(monkeypatch):
    monkeypatch.setattr(plant_mod, "PLANT_REGISTRY", dict(plant_mod.PLANT_REGISTRY))
    for name, plant in (("", ToyPlant), ("x", object), ("x", "no_colon"), (3, ToyPlant),
                        ("x", ":Cls")):
        with pytest.raises(InvalidArgumentError):
            register_plant(name, plant)  # type: ignore[arg-type]
    register_plant("by_path", "tests_cli_nowhere:Nothing")
    assert "by_path" in plant_mod.plant_names() and "by_path" in _base.plants()
    with pytest.raises(ModuleNotFoundError):
        make_plant("by_path")
    assert type(make_plant("kinematic")) is KinematicPlant
    register_plant("toy", ToyPlant)
    assert type(make_plant("toy")) is ToyPlant
