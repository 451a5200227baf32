"""``rcmarm figure``: figures of the arm."""

from __future__ import annotations

import argparse

from ._base import _figure_args, _load, _model_arg, _q, _q_arg

__all__ = ["register"]


def cmd_figure(args: argparse.Namespace) -> int:
    from ..viz import figures
    from ..viz.styles import ARM_FIGURES

    draw = getattr(figures, ARM_FIGURES[args.kind][0])

    robot = _load(args)
    q = _q(robot, args)
    # --dpi is the resolution: the figure keeps its size in inches (1000 x 800 px at 120).
    k = 1.0 if args.dpi is None else args.dpi / 120.0
    path = draw(robot, args.out, q=q, dpi=args.dpi, title=False if args.no_title else None,
                style=args.style, size_px=(round(1000 * k), round(800 * k)))
    print(f"wrote {path}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``figure``."""
    p = sub.add_parser("figure", help="figures of the arm")
    from ..viz.styles import ARM_FIGURES

    p.add_argument("kind", choices=tuple(ARM_FIGURES),
                   help="; ".join(f"{k}: {what}" for k, (_, what) in ARM_FIGURES.items()))
    _model_arg(p)
    _q_arg(p)
    p.add_argument("--out", default="home.png",
                   help="file to write; its suffix gives the format: .png, .pdf, .svg "
                        "(default: home.png)")
    _figure_args(p)
    p.set_defaults(func=cmd_figure)
