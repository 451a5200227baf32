"""Batch studies of an RCM arm: workspace maps, port placement and design sweeps, as chunked
deterministic tasks on ``dask.distributed`` (see docs/studies.md).

Dask, Zarr and pyarrow come with the ``study`` extra (``pip install 'rcmarm[study]'``); they
are imported only when a study runs.
"""

from .cluster import StudyError as StudyError
from .cluster import run_tasks as run_tasks
from .workspace import WorkspaceMap as WorkspaceMap
from .workspace import load_workspace as load_workspace
from .workspace import merge_workspaces as merge_workspaces
from .workspace import workspace as workspace
