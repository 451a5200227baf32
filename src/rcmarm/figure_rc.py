"""The matplotlib settings every rcmarm figure file is written with (plain data, no matplotlib):
one place for the figures of :mod:`rcmarm.viz` and of :mod:`rcmarm.study.figures`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

__all__ = ["SAVE_RC"]

#: matplotlib settings in force while a figure is written (``rc_context``, never set globally):
#: TrueType (Type 42) fonts in PDF and PostScript, since IEEE PDF eXpress and many publishers
#: reject Type 3 fonts; SVG text as paths (it then looks the same without the font installed).
SAVE_RC: dict[RcKeyType, Any] = {"pdf.fonttype": 42, "ps.fonttype": 42, "svg.fonttype": "path",
                               "axes.unicode_minus": True}
