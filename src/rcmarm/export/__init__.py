"""Exports of a robot to other tools' formats: MJCF for MuJoCo (:func:`to_mjcf`)."""

from .mjcf import MjcfModel as MjcfModel
from .mjcf import to_mjcf as to_mjcf

#: The export formats, name -> what it writes (``rcmarm export FORMAT``).
FORMATS: dict[str, str] = {"mjcf": "a MuJoCo model (needs rcmarm[physics])"}
