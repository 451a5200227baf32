"""The ``rcmarm`` command line.

One module per command group, each with a ``register(subparsers)`` that adds its commands'
parsers, each parser's ``func`` the command's function; :data:`COMMAND_MODULES` lists them, in
the order of ``rcmarm --help``. A new command is a ``register`` in one of them (or a new module
listed there). The choices of the options (plants, solvers, modes, priority algorithms,
backends...) are the library's registries (:mod:`rcmarm.cli._base`): a plant or solver
registered at run time is a choice of every command that takes one.

:func:`main` holds what every subcommand shares: every error a user can cause prints one line
``rcmarm: error: ...`` on stderr and exits with code 2; warnings print as
``rcmarm: warning: ...``; a closed stdout pipe (``rcmarm ... --json | head``) ends quietly;
Ctrl-C and SIGTERM end the command through its clean-up (temporary files and folders removed).

Exit codes (:data:`EXIT_CODES`): 0 success; 1 ``rerun``: the run's log came out different;
2 bad input or usage; 3 ``simulate``: the run did not reach its target (stalled, singular,
no progress, time limit; ``--exit-zero`` keeps 0); 4 ``simulate``: the target was refused
(``--exit-zero`` keeps 0); 130 interrupted (SIGINT); 141 stdout closed (a broken pipe);
143 terminated (SIGTERM).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import warnings
from collections.abc import Sequence

from ..exceptions import RcmarmError
from . import drive, figure, model, physics, plan, reproduce, ros, simulate, study, view
from ._base import ERROR_PREFIX as ERROR_PREFIX
from ._base import EXIT_BROKEN_PIPE as EXIT_BROKEN_PIPE
from ._base import EXIT_CODES as EXIT_CODES
from ._base import EXIT_DIFFERS as EXIT_DIFFERS
from ._base import EXIT_INTERRUPTED as EXIT_INTERRUPTED
from ._base import EXIT_NOT_REACHED as EXIT_NOT_REACHED
from ._base import EXIT_OK as EXIT_OK
from ._base import EXIT_REFUSED as EXIT_REFUSED
from ._base import EXIT_TERMINATED as EXIT_TERMINATED
from ._base import EXIT_USAGE as EXIT_USAGE
from ._base import Terminated as Terminated
from ._base import UsageError as UsageError
from ._base import _Parser

__all__ = ["main", "build_parser", "COMMAND_MODULES", "EXIT_CODES", "UsageError"]

#: The command modules, each with ``register(subparsers)``, in the order of ``rcmarm --help``:
#: info, compare, fk, jacobian; simulate, rerun; figure; reproduce; view; serve, teleop, keys;
#: export; workspace, ports, sweep, design; replay, ros; plan.
COMMAND_MODULES = (model, simulate, figure, reproduce, view, drive, physics, study, ros, plan)


def build_parser() -> argparse.ArgumentParser:
    """The ``rcmarm`` parser: every command of :data:`COMMAND_MODULES`, its choices read from
    the registries now."""
    from .._version import __version__

    parser = _Parser(prog="rcmarm", description="Kinematics, control and simulation of "
                     "surgical robot arms with a remote center of motion.")
    parser.add_argument("--version", action="version", version=f"rcmarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for m in COMMAND_MODULES:
        m.register(sub)
    return parser


_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _origin(w: warnings.WarningMessage) -> str | None:
    """None for a warning of rcmarm's own (its class or its code), else the package that
    raised it (``distributed``, ``zmq``, ...) or ``""`` when that is not known."""
    from ..exceptions import RcmarmWarning

    f = os.path.abspath(w.filename) if w.filename else ""
    if isinstance(w.category, type) and issubclass(w.category, RcmarmWarning) or \
            not f or f.startswith(_PACKAGE_DIR + os.sep):
        return None
    parts = f.split(os.sep)
    if "site-packages" in parts and parts.index("site-packages") + 1 < len(parts):
        return parts[parts.index("site-packages") + 1].removesuffix(".py")
    return ""


def _print_warnings(caught: list[warnings.WarningMessage]) -> None:
    """Each warning once: rcmarm's as ``rcmarm: warning: ...``; another package's named as
    its (a Dask port or an unclosed socket must not read like an rcmarm bug), and other
    packages' resource and deprecation notices, which say nothing to a user, not at all."""
    seen = set()
    for w in caught:
        msg = str(w.message)
        origin = _origin(w)
        if origin is not None and isinstance(w.category, type) and issubclass(
                w.category, (ResourceWarning, DeprecationWarning, PendingDeprecationWarning)):
            continue
        if msg not in seen:
            seen.add(msg)
            where = "" if origin is None else f" (from {origin or 'another package'})"
            print(f"rcmarm: warning{where}: {msg}", file=sys.stderr)


def _error_line(e: BaseException) -> str:
    """The one error line: ``rcmarm: error: <subcommand>: <message>``."""
    msg = str(e)
    if msg.startswith("rcmarm: "):  # the top-level parser's "rcmarm: message"
        msg = msg[len("rcmarm: "):]
    elif msg.startswith("rcmarm "):  # "rcmarm simulate: message"
        msg = msg[len("rcmarm "):]
    return ERROR_PREFIX + msg


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated()


def _quiet_stdout() -> None:
    """After a broken pipe: stdout to /dev/null, so that the flush at exit stays quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # pragma: no cover - no real stdout
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI (see the module's doc for the exit codes). Warnings are printed after a
    command that succeeds; a failed command prints only its one-line error (the viewer, which
    runs until stopped, prints them as they come)."""
    from ..exceptions import SlowPathWarning

    main_thread = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("default")
            # an option chosen on the command line (pinv, hqp) runs in numpy: no notice needed
            warnings.simplefilter("ignore", SlowPathWarning)
            try:
                parser = build_parser()
                args = parser.parse_args(argv)
                if args.command is None:
                    parser.print_help()
                    return EXIT_USAGE
                if args.command == "view":
                    _print_warnings(caught)
                    warnings.showwarning = lambda m, *a, **k: _print_warnings(
                        [warnings.WarningMessage(m, UserWarning, "", 0)])
                rc = args.func(args)
                sys.stdout.flush()  # a closed pipe shows here, inside the handlers
            except BrokenPipeError:
                _quiet_stdout()
                return EXIT_BROKEN_PIPE
            except (UsageError, RcmarmError, OSError) as e:
                print(_error_line(e), file=sys.stderr)
                return EXIT_USAGE
            except KeyboardInterrupt:
                print("rcmarm: interrupted", file=sys.stderr)
                return EXIT_INTERRUPTED
            except Terminated:
                print("rcmarm: terminated", file=sys.stderr)
                return EXIT_TERMINATED
        _print_warnings(caught)
        return rc
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, old_term)

