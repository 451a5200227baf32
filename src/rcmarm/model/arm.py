"""Arm description: names an RCM arm's parts beside its URDF (a small TOML file).

```toml
urdf = "arm.urdf"                  # relative to this file
eef_frame = "Link13"               # end effector: origin of the distal wrist axis
rcm_frame = "rcm"                  # frame at the remote center, or "auto"
cartesian_joints = ["Joint1", "Joint2", "Joint3", "Joint4", "Joint5"]
roll_joint = "Joint6"              # spherical arm roll; its origin is p_car
[coupling]                         # needed only when the URDF has no <mimic>
Joint8 = { joint = "Joint7", multiplier = -1.0 }
```

Optional keys: ``tip_frame``, ``pitch_joint``, ``insertion_joint``, ``instrument_roll_joint``,
``wrist_joints`` (inferred along the chain to the end effector when absent) and ``home``
(n_act values, the start configuration).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..arm_io import read_toml_table
from ..exceptions import ArmDescriptionError
from .urdf import Mimic

__all__ = ["ArmDescription", "read_arm_toml"]

_KEYS = {"urdf", "eef_frame", "rcm_frame", "tip_frame", "cartesian_joints", "roll_joint",
         "pitch_joint", "insertion_joint", "instrument_roll_joint", "wrist_joints", "home",
         "coupling", "name"}


@dataclass(frozen=True)
class ArmDescription:
    """The named parts of an RCM arm, as written in its description (names, not indices)."""

    eef_frame: str
    roll_joint: str
    rcm_frame: str = "auto"
    cartesian_joints: tuple[str, ...] = ()
    tip_frame: str | None = None
    pitch_joint: str | None = None
    insertion_joint: str | None = None
    instrument_roll_joint: str | None = None
    wrist_joints: tuple[str, ...] | None = None
    home: tuple[float, ...] | None = None
    coupling: dict[str, Mimic] = field(default_factory=dict)


def _str(d: dict, key: str, path: Path, required: bool = True) -> str | None:
    v = d.get(key)
    if v is None:
        if required:
            raise ArmDescriptionError(f"{path}: missing key {key!r}")
        return None
    if not isinstance(v, str) or not v:
        raise ArmDescriptionError(f"{path}: {key!r} must be a non-empty string, got {v!r}")
    return v


def _names(d: dict, key: str, path: Path) -> tuple[str, ...] | None:
    v = d.get(key)
    if v is None:
        return None
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ArmDescriptionError(f"{path}: {key!r} must be a list of joint names, got {v!r}")
    return tuple(v)


def read_arm_toml(path: str | os.PathLike) -> tuple[ArmDescription, Path]:
    """Read an arm description; returns it and the resolved URDF path."""
    p = Path(path)
    d = read_toml_table(p, "arm description", ArmDescriptionError)
    unknown = set(d) - _KEYS
    if unknown:
        raise ArmDescriptionError(f"{p}: unknown keys {sorted(unknown)} "
                                  f"(valid: {', '.join(sorted(_KEYS))})")
    urdf = Path(_str(d, "urdf", p))
    if not urdf.is_absolute():
        urdf = p.resolve().parent / urdf
    coupling: dict[str, Mimic] = {}
    raw = d.get("coupling", {})
    if not isinstance(raw, dict):
        raise ArmDescriptionError(f"{p}: [coupling] must be a table")
    for name, spec in raw.items():
        if not isinstance(spec, dict) or not isinstance(spec.get("joint"), str):
            raise ArmDescriptionError(
                f"{p}: coupling {name!r} must be {{ joint = \"...\", multiplier = m, "
                f"offset = o }}, got {spec!r}")
        extra = set(spec) - {"joint", "multiplier", "offset"}
        if extra:
            raise ArmDescriptionError(f"{p}: coupling {name!r}: unknown keys {sorted(extra)}")
        try:
            m, o = float(spec.get("multiplier", 1.0)), float(spec.get("offset", 0.0))
        except (TypeError, ValueError):
            raise ArmDescriptionError(f"{p}: coupling {name!r}: multiplier/offset must be "
                                      "numbers") from None
        if not (math.isfinite(m) and math.isfinite(o)):
            raise ArmDescriptionError(f"{p}: coupling {name!r}: NaN or inf")
        coupling[name] = Mimic(spec["joint"], m, o)
    home = d.get("home")
    if home is not None:
        if not isinstance(home, list) or not all(isinstance(x, (int, float)) for x in home):
            raise ArmDescriptionError(f"{p}: 'home' must be a list of numbers")
        if not all(math.isfinite(x) for x in home):
            raise ArmDescriptionError(f"{p}: 'home' holds NaN or inf")
        home = tuple(float(x) for x in home)
    desc = ArmDescription(
        eef_frame=_str(d, "eef_frame", p),
        roll_joint=_str(d, "roll_joint", p),
        rcm_frame=_str(d, "rcm_frame", p, required=False) or "auto",
        cartesian_joints=_names(d, "cartesian_joints", p) or (),
        tip_frame=_str(d, "tip_frame", p, required=False),
        pitch_joint=_str(d, "pitch_joint", p, required=False),
        insertion_joint=_str(d, "insertion_joint", p, required=False),
        instrument_roll_joint=_str(d, "instrument_roll_joint", p, required=False),
        wrist_joints=_names(d, "wrist_joints", p),
        home=home,
        coupling=coupling,
    )
    return desc, urdf


def closest_point_between_lines(p1: NDArray[np.float64], u1: NDArray[np.float64],
                                p2: NDArray[np.float64], u2: NDArray[np.float64]
                                ) -> tuple[NDArray[np.float64], float]:
    """Midpoint of the common perpendicular of two lines, and the lines' distance [m]."""
    w0 = p1 - p2
    a, b, c = u1 @ u1, u1 @ u2, u2 @ u2
    d, e = u1 @ w0, u2 @ w0
    den = a * c - b * b
    if den < 1e-12:
        raise ArmDescriptionError("rcm_frame = 'auto': the roll axis and the insertion axis are "
                                  "parallel; the remote center is not defined")
    s = (b * e - c * d) / den
    t = (a * e - b * d) / den
    c1, c2 = p1 + s * u1, p2 + t * u2
    return 0.5 * (c1 + c2), float(np.linalg.norm(c1 - c2))
