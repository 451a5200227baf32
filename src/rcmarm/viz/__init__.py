"""Drawing rcmarm robots and simulation runs (matplotlib Agg; no pyplot state is kept), and the
browser viewer (``rcmarm.viz.viewer``, viser).

>>> import rcmarm
>>> from rcmarm.viz import figure_home
>>> robot = rcmarm.load_robot()
>>> figure_home(robot, "home.png")  # doctest: +SKIP

Geometry (``meshes``) is plain numpy and can feed other viewers; ``figures`` and ``animation``
draw with matplotlib. The names below are imported on first use so that ``import rcmarm.viz``
(and the CLI) does not pay matplotlib's import time.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .animation import animate_run as animate_run
    from .figures import draw_arm as draw_arm
    from .figures import draw_frame as draw_frame
    from .figures import figure_home as figure_home
    from .figures import plot_run as plot_run
    from .figures import run_figures as run_figures
    from .meshes import MeshError as MeshError
    from .meshes import link_geometry as link_geometry
    from .meshes import load_stl as load_stl
    from .safety import plot_safety as plot_safety
    from .safety import safety_figure as safety_figure

_LAZY = {
    "animate_run": "animation", "draw_arm": "figures", "draw_frame": "figures",
    "figure_home": "figures", "plot_run": "figures", "run_figures": "figures",
    "MeshError": "meshes", "link_geometry": "meshes", "load_stl": "meshes",
    "plot_safety": "safety", "safety_figure": "safety",
}
__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
