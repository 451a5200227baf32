"""Batch studies of an RCM arm: workspace maps, port placement and design sweeps, as chunked
deterministic tasks on ``dask.distributed`` (see docs/studies.md).

Dask, Zarr and pyarrow come with the ``study`` extra (``pip install 'rcmarm[study]'``); they
are imported only when a study runs.
"""

from ..cluster import run_tasks as run_tasks
from ..exceptions import StudyError as StudyError
from .ports import Box as Box
from .ports import Ellipsoid as Ellipsoid
from .ports import PortStudy as PortStudy
from .ports import load_ports as load_ports
from .ports import ports as ports
from .ports import sphere_ports as sphere_ports
from .setup import Setup as Setup
from .setup import port_setup as port_setup
from .workspace import WorkspaceMap as WorkspaceMap
from .workspace import load_workspace as load_workspace
from .workspace import merge_workspaces as merge_workspaces
from .workspace import workspace as workspace
