"""The dVRK Classic set-up joints (SUJ) as data (docs/planning.md, "Set-up joints").

Source: ``share/arm/suj-simulated.json`` of the da Vinci Research Kit,
https://github.com/jhu-dvrk/sawIntuitiveResearchKit (commit
9e535e68eb7ff276d0516142bde82474fe9dc4bf, 2026-04-17), read through the mirror of that
repository; the numbers below are that file's, transcribed (no code copied). Licence: the
cisst licence of the sawIntuitiveResearchKit (http://github.com/jhu-cisst/cisst/blob/master/
license.txt), an open-source licence; the numbers are the published kinematics of the arms.

Per arm: the modified-DH rows (Craig: ``Rx(alpha) Tx(A) Rz(theta) Tz(D)``; the joint value
added to ``theta + offset`` for a revolute row, to ``D + offset`` for the prismatic first row),
``world_to_suj`` (the SUJ's base in the cart's world frame) and ``tip_to_arm`` (the arm's base
frame, where the dVRK's PSM and ECM kinematics start, at the RCM, in the SUJ's last DH frame):
the dVRK computes ``world_to_suj · DH(q) · tip_to_arm`` (mtsIntuitiveResearchKitSUJ.cpp,
``update_forward_kinematics``).

Joint limits: the dVRK file gives none; its SUJ component sets the simulated limits to
±2 m (the prismatic column) and ±2π (the revolute joints), "arbitrarily wide"
(mtsIntuitiveResearchKitSUJ.cpp). Those are the defaults here: they are *not* the mechanical
stops of a real cart; give your cart's measured limits (``Suj(..., lower=, upper=)``).
"""

from __future__ import annotations

import math

__all__ = ["SUJ_CLASSIC", "SUJ_SOURCE", "SUJ_LOWER", "SUJ_UPPER"]

SUJ_SOURCE = ("jhu-dvrk/sawIntuitiveResearchKit share/arm/suj-simulated.json @ "
              "9e535e68eb7ff276d0516142bde82474fe9dc4bf (cisst licence)")

#: The simulated limits of the dVRK SUJ component: prismatic ±2 m, revolute ±2π.
SUJ_LOWER = (-2.0, -2 * math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi)
SUJ_UPPER = (2.0, 2 * math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi)

_R_TIP = ((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0))

# rows: (alpha, A, theta, D, type, offset)
_PSM12 = ((0.0, 0.0896, 0.0, 0.0, "prismatic", 0.0),
          (0.0, 0.0, 0.0, 0.4166, "revolute", 0.0),
          (0.0, 0.4318, 0.0, 0.1429, "revolute", 0.0),
          (0.0, 0.4318, 0.0, -0.1302, "revolute", 1.5708),
          (1.5708, 0.0, 0.0, 0.4089, "revolute", 0.0),
          (-1.5708, 0.0, 0.0, -0.1029, "revolute", -1.5708))

#: name -> {"dh": rows, "world_to_suj": (R, t), "tip_to_arm": (R, t), "start": q}
SUJ_CLASSIC: dict[str, dict[str, object]] = {
    "ECM": {
        "dh": ((0.0, 0.0896, 0.0, 0.0, "prismatic", 0.0),
               (0.0, 0.0, 0.0, 0.4166, "revolute", 0.0),
               (0.0, 0.4318, 0.0, 0.1429, "revolute", 0.0),
               (0.0, 0.4318, 0.0, -0.3459, "revolute", 1.5708),
               (-0.7853, 0.0, 0.0, 0.0, "revolute", 1.5708),
               (0.0, -0.0667, 0.0, 0.0, "revolute", 0.0)),
        "world_to_suj": (((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
                         (0.0, 0.0, 0.43)),
        "tip_to_arm": (_R_TIP, (0.6126, 0.0, 0.1016)),
        "start": (0.6647, 0.5782, -1.2662, 3.7818, 0.0, 0.0),
    },
    "PSM1": {
        "dh": _PSM12,
        "world_to_suj": (((-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
                         (-0.1016, -0.1016, 0.43)),
        "tip_to_arm": (_R_TIP, (0.4864, 0.0, 0.1524)),
        "start": (0.0007, -0.5892, -0.8590, -0.6241, -0.2479, -0.4422),
    },
    "PSM2": {
        "dh": _PSM12,
        "world_to_suj": (((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
                         (0.1016, -0.1016, 0.43)),
        "tip_to_arm": (_R_TIP, (0.4864, 0.0, 0.1524)),
        "start": (0.0628, 0.0913, 1.9073, -0.1297, 0.4351, 0.0353),
    },
    "PSM3": {
        "dh": ((0.0, 0.0896, 0.0, 0.0, "prismatic", 0.0),
               (0.0, 0.0, 0.0, 0.3404, "revolute", 0.0),
               (0.0, 0.5842, 0.0, 0.1429, "revolute", 0.0),
               (0.0, 0.4318, 0.0, 0.2571, "revolute", 1.5708),
               (1.5708, 0.0, 0.0, 0.4089, "revolute", 0.0),
               (-1.5708, 0.0, 0.0, -0.1029, "revolute", -1.5708)),
        "world_to_suj": (((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
                         (0.0, 0.0, 0.1264)),
        "tip_to_arm": (_R_TIP, (0.4864, 0.0, 0.1524)),
        "start": (-0.0261, -1.5892, 1.3076, 0.6994, 0.1361, 0.3359),
    },
}
