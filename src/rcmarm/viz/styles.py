"""The figures' file formats and styles: plain data (no matplotlib), which the CLI's
``--plot-format`` and ``--style`` choices read (:mod:`rcmarm.viz.figures` draws with them)."""

from __future__ import annotations

__all__ = ["FIGURE_FORMATS", "STYLES", "ARM_FIGURES"]

#: The file formats of the figures, by suffix (matplotlib's backends: Agg, PDF, SVG).
FIGURE_FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}
#: Figure styles: the width [in] a figure is laid out for (None: its own size, for a screen).
#: ``column``: one journal column (3.5 in, IEEE); ``page``: a full text width (7.16 in).
STYLES: dict[str, float | None] = {"screen": None, "column": 3.5, "page": 7.16}
#: The figures of an arm (``rcmarm figure KIND``): kind -> (the function of
#: :mod:`rcmarm.viz.figures` that draws it, what it shows).
ARM_FIGURES: dict[str, tuple[str, str]] = {
    "home": ("figure_home", "the home configuration with the base, p_car, RCM and end-effector "
                            "frames"),
}
