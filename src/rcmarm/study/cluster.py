"""The studies' executor, chunked deterministic tasks on ``dask.distributed``: it lives in
:mod:`rcmarm.cluster` (below the simulation, whose sweeps run on it too); this module names the
same objects."""

from ..cluster import IN_FLIGHT_PER_WORKER as IN_FLIGHT_PER_WORKER
from ..cluster import Progress as Progress
from ..cluster import StudyError as StudyError
from ..cluster import connect as connect
from ..cluster import run_tasks as run_tasks

__all__ = ["run_tasks", "StudyError", "Progress", "connect"]
