"""Drawing rcmarm robots and simulation runs (matplotlib Agg; no pyplot state is kept).

>>> import rcmarm
>>> from rcmarm.viz import figure_home
>>> robot = rcmarm.load_robot()
>>> figure_home(robot, "home.png")  # doctest: +SKIP

Geometry (``meshes``) is plain numpy and can feed other viewers; ``figures`` and ``animation``
draw with matplotlib.
"""

from .animation import animate_run as animate_run
from .figures import draw_arm as draw_arm
from .figures import draw_frame as draw_frame
from .figures import figure_home as figure_home
from .figures import plot_run as plot_run
from .figures import run_figures as run_figures
from .meshes import MeshError as MeshError
from .meshes import link_geometry as link_geometry
from .meshes import load_stl as load_stl
