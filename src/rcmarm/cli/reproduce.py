"""``rcmarm reproduce``: the design document's figures in one command (issue 25.2).

:func:`register` adds the command (listed in ``rcmarm.cli.COMMAND_MODULES``), :func:`run` runs
it; errors are :class:`rcmarm.RcmarmError` (the CLI prints one line and exits 2).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

__all__ = ["register", "run"]


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``reproduce`` to the CLI's subparsers (``run`` runs it); returns its parser."""
    from ..viz.reproduce import DOC_FIGURES
    from ..viz.styles import FIGURE_FORMATS, STYLES

    keys = [f.key for f in DOC_FIGURES]
    p = subparsers.add_parser(
        "reproduce", help="regenerate the design document's figures (and docs/img)",
        description="Write the design document's figures into --out, with FIGURES.md: the "
                    "table document figure -> file -> command.")
    p.add_argument("--out", default="rcmarm_figures",
                   help="output folder (default: rcmarm_figures)")
    p.add_argument("--only", nargs="+", metavar="KEY", default=None,
                   help=f"these figures only: {', '.join(keys)}")
    p.add_argument("--style", default="screen", choices=list(STYLES),
                   help="figure style (default: screen)")
    p.add_argument("--format", dest="fmt", default="png",
                   choices=[f.lstrip(".") for f in FIGURE_FORMATS],
                   help="file format of the document's figures (default: png)")
    p.add_argument("--docs-img", action="store_true",
                   help="rewrite the pictures of docs/img instead (the same code), in the "
                        "source tree, or in --out when given")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``rcmarm reproduce`` from parsed arguments; returns the exit code (0)."""
    from ..viz.reproduce import rebuild_docs_img, reproduce

    if args.docs_img:
        out = None if args.out == "rcmarm_figures" else args.out
        written = rebuild_docs_img(out, args.only)
    else:
        written = reproduce(args.out, args.only, style=args.style, fmt=args.fmt)
    if args.json:
        print(json.dumps({k: str(p) for k, p in written.items()}))
        return 0
    for p in written.values():
        print(f"wrote {p}")
    if not args.docs_img:
        print(f"wrote {args.out}/FIGURES.md")
    return 0
