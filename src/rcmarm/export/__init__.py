"""Exports of a robot to other tools' formats: MJCF for MuJoCo (:func:`to_mjcf`)."""

from .mjcf import MjcfModel as MjcfModel
from .mjcf import to_mjcf as to_mjcf
