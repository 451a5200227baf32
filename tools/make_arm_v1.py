#!/usr/bin/env python3
"""Generate the bundled Arm V1.0 model: ``arm_v1.urdf`` and its STL meshes.

The arm is designed once, below, as the pose of every link frame in the base
frame at q = 0 (base z up).  The URDF joint origins, rpy and axes are then
derived from those poses and written in the layout and number format of the
SolidWorks to URDF Exporter (sw_urdf_exporter): multi-line attributes,
15 significant digits (C# ``ToString()``), ``E-17`` style exponents, a little
CAD float noise on joints that do not affect the remote center of motion.

Usage::

    python tools/make_arm_v1.py            # (re)write the model files
    python tools/make_arm_v1.py --table    # also print the joint table (Markdown)

Only numpy is needed.  Output is deterministic: running it again gives the
same bytes.  See docs/arm_v1.md for the design.
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT_DIR = ROOT / "src" / "rcmarm" / "models" / "arm_v1"
MESH_DIR = OUT_DIR / "meshes"
PACKAGE = "arm_v1"

# --------------------------------------------------------------------------
# Design parameters [m].  All directions are base-frame directions at q = 0.
# --------------------------------------------------------------------------
S = math.sqrt(0.5)
X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])
U = np.array([S, 0.0, -S])  # roll axis, from p_car towards the RCM (45 deg down)
D = -Z  # instrument axis at q = 0, pointing distally (straight down)

ROLL_TO_PIVOT_A = 0.06  # p_car -> pitch pivot A, along the roll axis
ROLL_TO_RCM = 0.40  # p_car -> RCM, along the roll axis
LINK7_LENGTH = 0.30  # |A -> B| in the pitch plane (parallel to the instrument)
PITCH_OFFSET = 0.07  # B and C sit 70 mm beside the instrument plane (along pitch axis)
RCM_TO_ADAPTOR = 0.325  # RCM -> Link10 origin (instrument adaptor) at q10 = 0
ADAPTOR_TO_ROLL = 0.045  # Link10 origin -> Link11 origin (instrument roll)
SHAFT_LENGTH = 0.40  # Link11 origin -> wrist pitch axis (Joint12)
WRIST_OFFSET = 0.0091  # Joint12 axis -> Joint13 axis (da Vinci EndoWrist 9.1 mm)
JAW_LENGTH = 0.0102  # Joint13 axis -> jaw tip

# Link frame origins at q = 0, base frame.
O1 = np.array([0.15, 0.0, -0.0825])  # X carriage under the gantry beam
O2 = O1 + np.array([0.0, 0.0, -0.125])  # Y carriage under the Y beam
O3 = O2 + np.array([0.15, 0.0, -0.0925])  # Z slide carriage
O4 = O3 + np.array([0.06, 0.0, -0.12])  # yaw axis (vertical)
O5 = O4 + np.array([0.0, 0.0, -0.10])  # tilt axis (horizontal, base y)
O6 = O5 + 0.10 * U  # p_car: roll joint origin on the roll axis
O7 = O6 + ROLL_TO_PIVOT_A * U  # pivot A (on Link6)
O8 = O7 - LINK7_LENGTH * D + PITCH_OFFSET * Y  # pivot B (on Link7)
O9 = O8 + (ROLL_TO_RCM - ROLL_TO_PIVOT_A) * U  # pivot C (on Link8), C - B = RCM - A
RCM = O6 + ROLL_TO_RCM * U  # = A + (C - B)
O10 = RCM - RCM_TO_ADAPTOR * D  # instrument adaptor, on the instrument axis
O11 = O10 + ADAPTOR_TO_ROLL * D
O12 = O11 + SHAFT_LENGTH * D  # wrist pitch axis crosses the instrument axis here
O13 = O12 + WRIST_OFFSET * D  # wrist yaw axis; end effector (eef) point
OTIP = O13 + JAW_LENGTH * D

assert np.allclose(O7 + (O9 - O8), RCM, atol=1e-15)
assert np.allclose(RCM - O12, -0.12 * D, atol=1e-15)


def frame(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Rotation matrix with columns x, y, x cross y (base-frame directions)."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    return np.column_stack([x, y, np.cross(x, y)])


# Link frame orientations at q = 0 (columns = link axes in the base frame).
# They are chosen like a CAD user would place the joint reference frames, so
# the URDF shows rotated frames and axes such as "0 0 -1" or "-1 0 0".
R = {
    "base_link": np.eye(3),
    "Link1": frame(X, Z),  # z1 = -y
    "Link2": frame(-Z, Y),  # z2 = +x
    "Link3": frame(X, -Y),  # z3 = down
    "Link4": frame(-Y, X),  # z4 = up
    "Link5": frame(-Y, U),  # y5 along the tilt bracket
    "Link6": frame(U, np.cross(Y, U)),  # x6 = roll axis towards the RCM, z6 = pitch axis
    "Link7": frame(-D, -X),  # x7 along the bar A -> B, z7 = -pitch axis
    "Link8": None,  # = Link6 (filled below): Link8 keeps Link6's orientation
    "Link9": frame(D, Y),  # x9 along the instrument, y9 = pitch axis
    "Link10": frame(X, -Y),  # z10 = instrument axis, distal
    "Link11": frame(X, -Y),  # z11 = instrument axis, distal
    "Link12": frame(-Y, D),  # y12 = instrument axis, x12 = -wrist pitch axis
    "Link13": frame(D, -Y),  # x13 = jaw direction, z13 = -wrist yaw axis
    "rcm": frame(X, -Y),  # z = instrument axis at q7 = 0, distal
    "tip": frame(X, -Y),  # z = jaw direction
}
R["Link8"] = R["Link6"].copy()

P = {
    "base_link": np.zeros(3),
    "Link1": O1, "Link2": O2, "Link3": O3, "Link4": O4, "Link5": O5,
    "Link6": O6, "Link7": O7, "Link8": O8, "Link9": O9, "Link10": O10,
    "Link11": O11, "Link12": O12, "Link13": O13, "rcm": RCM, "tip": OTIP,
}  # fmt: skip

# Joints: name, type, parent, child, world axis at q = 0 (direction of +q),
# limits (lower, upper, effort, velocity), and optional CAD noise added to the
# written origin xyz / axis (only on joints that cannot move the RCM relative
# to Link6: the Cartesian stages, the instrument roll and the wrist).
JOINTS = [
    dict(name="Joint1", type="prismatic", parent="base_link", child="Link1", axis=X,
         limit=(-0.3, 0.3, 300, 0.15), xyz_noise=(0, -2.7756e-17, 0)),
    dict(name="Joint2", type="prismatic", parent="Link1", child="Link2", axis=Y,
         limit=(-0.3, 0.3, 300, 0.15), axis_noise=(0, 0, 1e-17)),
    dict(name="Joint3", type="prismatic", parent="Link2", child="Link3", axis=Z,
         limit=(-0.2, 0.2, 400, 0.1), xyz_noise=(0, 1.3878e-17, 0)),
    dict(name="Joint4", type="revolute", parent="Link3", child="Link4", axis=Z,
         limit=(-2.0944, 2.0944, 60, 1.0), axis_noise=(1.2246e-16, 0, 0)),
    dict(name="Joint5", type="revolute", parent="Link4", child="Link5", axis=Y,
         limit=(-0.5236, 0.5236, 80, 1.0), xyz_noise=(1e-17, 0, 0)),
    dict(name="Joint6", type="revolute", parent="Link5", child="Link6", axis=-U,
         limit=(-1.5708, 1.5708, 40, 1.5)),
    dict(name="Joint7", type="revolute", parent="Link6", child="Link7", axis=Y,
         limit=(-0.5, 0.7, 40, 1.5)),
    dict(name="Joint8", type="revolute", parent="Link7", child="Link8", axis=Y,
         limit=(-0.7, 0.5, 40, 1.5)),
    dict(name="Joint9", type="revolute", parent="Link8", child="Link9", axis=Y,
         limit=(-0.5, 0.7, 40, 1.5)),
    dict(name="Joint10", type="prismatic", parent="Link9", child="Link10", axis=D,
         limit=(-0.1, 0.15, 50, 0.2)),
    dict(name="Joint11", type="revolute", parent="Link10", child="Link11", axis=D,
         limit=(-4.5379, 4.5379, 0.5, 3.0), xyz_noise=(-2.7756e-17, 0, 0)),
    dict(name="Joint12", type="revolute", parent="Link11", child="Link12", axis=Y,
         limit=(-1.3963, 1.3963, 0.5, 3.0)),
    dict(name="Joint13", type="revolute", parent="Link12", child="Link13", axis=X,
         limit=(-1.3963, 1.3963, 0.5, 3.0), axis_noise=(0, -1.2246e-16, 0)),
    dict(name="rcm_joint", type="fixed", parent="Link6", child="rcm"),
    dict(name="tip_joint", type="fixed", parent="Link13", child="tip",
         xyz_noise=(0, 2.7756e-17, 0)),
]  # fmt: skip

BODY_LINKS = ["base_link"] + [f"Link{k}" for k in range(1, 14)]  # links with a body and a mesh

# Link masses [kg] (plausible for a light surgical arm; inertia from the mesh primitives).
MASS = {
    "base_link": 12.0, "Link1": 3.5, "Link2": 3.0, "Link3": 2.2, "Link4": 1.6,
    "Link5": 1.4, "Link6": 1.2, "Link7": 0.8, "Link8": 0.9, "Link9": 1.3,
    "Link10": 0.45, "Link11": 0.12, "Link12": 0.004, "Link13": 0.003,
}  # fmt: skip

GREY = "0.792156862745098 0.819607843137255 0.933333333333333 1"  # exporter default
DARK = "0.298039215686275 0.298039215686275 0.298039215686275 1"
WHITE = "1 1 1 1"
STEEL = "0.752941176470588 0.752941176470588 0.752941176470588 1"
BLUE = "0.250980392156863 0.43921568627451 0.709803921568627 1"
COLOR = {
    "base_link": DARK, "Link1": GREY, "Link2": GREY, "Link3": GREY, "Link4": WHITE,
    "Link5": WHITE, "Link6": WHITE, "Link7": BLUE, "Link8": BLUE, "Link9": BLUE,
    "Link10": DARK, "Link11": STEEL, "Link12": STEEL, "Link13": STEEL,
}  # fmt: skip


# --------------------------------------------------------------------------
# Geometry primitives (base-frame coordinates at q = 0)
# --------------------------------------------------------------------------
def box(center, axes, size):
    """Solid box: center, 3 unit axis vectors (rows), full edge lengths."""
    return ("box", np.asarray(center, float), np.asarray(axes, float), np.asarray(size, float))


def box_between(p0, p1, side, width, thick):
    """Box along p0 -> p1 (extended by `thick`/2 at both ends); `side` orients the width."""
    p0 = np.asarray(p0, float)
    p1 = np.asarray(p1, float)
    a = (p1 - p0) / np.linalg.norm(p1 - p0)
    b = np.asarray(side, float)
    b = b - a * (a @ b)
    b /= np.linalg.norm(b)
    c = np.cross(a, b)
    length = np.linalg.norm(p1 - p0) + thick
    return box((p0 + p1) / 2, [a, b, c], [length, width, thick])


def cyl(p0, p1, radius, n=20):
    """Solid cylinder from p0 to p1."""
    return ("cyl", np.asarray(p0, float), np.asarray(p1, float), float(radius), n)


def cyl_about(center, axis, length, radius, n=20):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    c = np.asarray(center, float)
    return cyl(c - axis * length / 2, c + axis * length / 2, radius, n)


PRIMS = {
    "base_link": [
        box([0.15, 0.0, 0.0], [X, Y, Z], [1.0, 0.12, 0.10]),  # gantry X beam
        box([-0.25, 0.0, 0.20], [X, Y, Z], [0.12, 0.12, 0.30]),  # mount post
    ],
    "Link1": [
        box(O1, [X, Y, Z], [0.18, 0.20, 0.065]),  # X carriage
        box(O1 + [0.0, 0.0, -0.0625], [X, Y, Z], [0.10, 0.70, 0.06]),  # Y beam
    ],
    "Link2": [
        box(O2, [X, Y, Z], [0.18, 0.18, 0.065]),  # Y carriage
        box([0.23, 0.0, -0.39], [X, Y, Z], [0.06, 0.10, 0.42]),  # Z column
    ],
    "Link3": [
        box(O3, [X, Y, Z], [0.06, 0.14, 0.16]),  # Z carriage
        box([0.35, 0.0, -0.36], [X, Y, Z], [0.10, 0.08, 0.04]),  # bracket
        cyl(O4 + [0.0, 0.0, 0.04], O4, 0.04),  # yaw motor housing
    ],
    "Link4": [
        cyl(O4, O4 + [0.0, 0.0, -0.04], 0.04),  # yaw output
        box(O4 + [0.0, 0.0, -0.07], [X, Y, Z], [0.06, 0.14, 0.06]),  # fork
    ],
    "Link5": [
        cyl_about(O5, Y, 0.12, 0.04),  # tilt housing
        box_between(O5, O6, Y, 0.06, 0.06),  # bracket to the roll joint
    ],
    "Link6": [
        cyl(O6, O6 + 0.08 * U, 0.05),  # roll housing
        cyl(O7 - 0.01 * Y, O7 + 0.035 * Y, 0.025),  # pivot A boss
        box_between(O6 + 0.02 * U, O7, Y, 0.05, 0.05),  # web to pivot A
    ],
    "Link7": [
        cyl(O7 + 0.035 * Y, O7 + 0.06 * Y, 0.022),  # bearing A
        box_between(O7 + 0.0475 * Y, O8 - 0.0225 * Y, X, 0.035, 0.025),  # bar A -> B
        cyl(O8 - 0.035 * Y, O8 - 0.01 * Y, 0.022),  # bearing B
    ],
    "Link8": [
        cyl(O8 - 0.01 * Y, O8 + 0.015 * Y, 0.022),  # bearing B
        box_between(O8 + 0.0025 * Y, O9 + 0.0025 * Y, Y, 0.025, 0.035),  # bar B -> C
        cyl(O9 - 0.01 * Y, O9 + 0.015 * Y, 0.022),  # bearing C
    ],
    "Link9": [
        cyl(O9 - 0.035 * Y, O9 - 0.01 * Y, 0.022),  # bearing C
        box(RCM - 0.305 * D + 0.055 * Y, [D, X, -Y], [0.35, 0.03, 0.04]),  # insertion rail
    ],
    "Link10": [
        box(O10 - 0.02 * D, [D, X, -Y], [0.08, 0.06, 0.06]),  # instrument housing
        box(O10 + 0.0325 * Y, [D, X, -Y], [0.06, 0.04, 0.005]),  # carriage plate
    ],
    "Link11": [
        cyl(O11, O11 + 0.008 * D, 0.012),  # roll hub
        cyl(O11, O12 - 0.002 * D, 0.004),  # shaft, 8 mm diameter
    ],
    "Link12": [
        cyl_about(O12, Y, 0.008, 0.0035, n=16),  # pitch clevis pin
        box(O12 + 0.5 * WRIST_OFFSET * D, [D, X, -Y], [WRIST_OFFSET, 0.006, 0.005]),
    ],
    "Link13": [
        cyl_about(O13, X, 0.007, 0.0028, n=16),  # yaw pin
        box(O13 + 0.006 * D + 0.0011 * Y, [D, X, -Y], [0.012, 0.003, 0.0014]),  # jaw 1
        box(O13 + 0.006 * D - 0.0011 * Y, [D, X, -Y], [0.012, 0.003, 0.0014]),  # jaw 2
    ],
}


def prim_triangles(p) -> np.ndarray:
    """Triangles (n, 3, 3) of a primitive, counter-clockwise seen from outside."""
    if p[0] == "box":
        _, c, axes, size = p
        h = size / 2
        tris = []
        for k in range(3):  # face normal along +/- axes[k]
            i, j = (k + 1) % 3, (k + 2) % 3
            for sgn in (1.0, -1.0):
                fc = c + sgn * h[k] * axes[k]
                a = h[i] * axes[i]
                b = h[j] * axes[j]
                q = [fc - a - b, fc + a - b, fc + a + b, fc - a + b]
                if sgn < 0:
                    q = q[::-1]
                tris += [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
        return np.array(tris)
    _, p0, p1, r, n = p
    a = (p1 - p0) / np.linalg.norm(p1 - p0)
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    ang = 2 * np.pi * np.arange(n) / n
    ring = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2
    b0 = p0 + r * ring
    b1 = p1 + r * ring
    tris = []
    for i in range(n):
        k = (i + 1) % n
        tris += [[b0[i], b0[k], b1[k]], [b0[i], b1[k], b1[i]]]  # side
        tris += [[p1, b1[i], b1[k]]]  # top cap
        tris += [[p0, b0[k], b0[i]]]  # bottom cap
    return np.array(tris)


def prim_mass_props(p):
    """Volume, centroid and inertia about the centroid (unit density), base frame."""
    if p[0] == "box":
        _, c, axes, size = p
        vol = float(np.prod(size))
        a, b, cc = size
        diag = vol / 12 * np.array([b * b + cc * cc, a * a + cc * cc, a * a + b * b])
        Rp = np.column_stack(axes)
        return vol, c, Rp @ np.diag(diag) @ Rp.T
    _, p0, p1, r, _n = p
    h = float(np.linalg.norm(p1 - p0))
    a = (p1 - p0) / h
    vol = math.pi * r * r * h
    i_ax = vol * r * r / 2
    i_perp = vol * (3 * r * r + h * h) / 12
    inertia = i_perp * np.eye(3) + (i_ax - i_perp) * np.outer(a, a)
    return vol, (p0 + p1) / 2, inertia


def link_inertial(link):
    """COM and inertia (about COM) in the link frame, scaled to MASS[link]."""
    props = [prim_mass_props(p) for p in PRIMS[link]]
    vol = sum(v for v, _, _ in props)
    rho = MASS[link] / vol
    com = sum(v * c for v, c, _ in props) / vol
    inertia = np.zeros((3, 3))
    for v, c, i_c in props:
        d = c - com
        inertia += rho * (i_c + v * (d @ d * np.eye(3) - np.outer(d, d)))
    Rk, Pk = R[link], P[link]
    return Rk.T @ (com - Pk), Rk.T @ inertia @ Rk


# --------------------------------------------------------------------------
# Number formatting and URDF writing
# --------------------------------------------------------------------------
def fmt(x: float) -> str:
    """C# double.ToString() style (15 significant digits): 0.15, -2.7756E-17, 1.5707963267949."""
    if x == 0:
        return "0"
    s = f"{x:.15G}"
    if "E" in s:
        mant, exp = s.split("E")
        s = f"{mant}E{exp[0]}{exp[1:].lstrip('0').rjust(2, '0')}"
    return s


def fmt3(v) -> str:
    return " ".join(fmt(float(x)) for x in v)


def clean(v, nd=12):
    """Round away floating-point dust of the design arithmetic (not CAD noise)."""
    out = np.round(np.asarray(v, float), nd)
    out[np.abs(out) < 10.0 ** (-nd)] = 0.0
    return out + 0.0


def snap_angle(a: float) -> float:
    k = round(a / (math.pi / 4))
    if abs(a - k * math.pi / 4) < 1e-9:
        return k * math.pi / 4
    return a


def rot_rpy(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))  # fmt: skip
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def rpy_from(Rm: np.ndarray):
    """URDF fixed-axis roll, pitch, yaw with Rm = Rz(yaw) Ry(pitch) Rx(roll)."""
    if abs(Rm[2, 0]) < 1 - 1e-12:
        p = math.asin(-Rm[2, 0])
        r = math.atan2(Rm[2, 1], Rm[2, 2])
        y = math.atan2(Rm[1, 0], Rm[0, 0])
    elif Rm[2, 0] < 0:  # pitch = +pi/2: only roll - yaw is defined
        p, y = math.pi / 2, 0.0
        r = math.atan2(Rm[0, 1], Rm[1, 1])
    else:  # pitch = -pi/2: only roll + yaw is defined
        p, y = -math.pi / 2, 0.0
        r = math.atan2(-Rm[0, 1], Rm[1, 1])
    rpy = [snap_angle(a) for a in (r, p, y)]
    rpy = [0.0 if abs(a) < 1e-12 else a for a in rpy]
    if abs(rpy[0] + math.pi) < 1e-12:  # prefer +pi for a half turn, as the exporter does
        rpy[0] = math.pi
    if abs(rpy[2] + math.pi) < 1e-12:
        rpy[2] = math.pi
    assert np.allclose(rot_rpy(rpy), Rm, atol=1e-14), (Rm, rpy)
    return rpy


def joint_numbers(j):
    """Origin xyz, rpy and local axis (floats, noise included) of joint j."""
    Rp, Pp = R[j["parent"]], P[j["parent"]]
    Rc, Pc = R[j["child"]], P[j["child"]]
    xyz = clean(Rp.T @ (Pc - Pp)) + np.asarray(j.get("xyz_noise", (0, 0, 0)), float)
    rpy = rpy_from(Rp.T @ Rc)
    axis = None
    if j["type"] != "fixed":
        axis = clean(Rc.T @ j["axis"]) + np.asarray(j.get("axis_noise", (0, 0, 0)), float)
    return xyz, rpy, axis


HEADER = "\n".join(
    [
        '<?xml version="1.0" encoding="utf-8"?>',
        # The exporter's own header, trailing space included.
        "<!-- This URDF was automatically created by SolidWorks to URDF Exporter! "
        "Originally created by Stephen Brawner (brawner@gmail.com) ",
        "     Commit Version: 1.6.0-4-g7f85cfe  Build Version: 1.6.7995.38578",
        "     For more information, please see http://wiki.ros.org/sw_urdf_exporter -->",
        "<!-- Arm V1.0 \u2014 synthetic model in the exporter's format, "
        "written by tools/make_arm_v1.py (do not edit by hand).",
        "     RCM 0.4 m from p_car along the roll axis \u2192 see docs/arm_v1.md; "
        "instrument 45\u00b0 from the roll axis at q = 0,",
        "     pitch Joint7 \u221228.6\u00b0 \u2026 +40.1\u00b0, "
        "wrist axes 9.1 mm apart (EndoWrist). -->",
        "",
    ]
)


def urdf_link(name: str) -> str:
    if name not in MASS:  # fixed reference frames carry no body
        return f'  <link\n    name="{name}" />\n'
    com, inertia = link_inertial(name)
    mesh = f"package://{PACKAGE}/meshes/{name}.STL"
    ixx, ixy, ixz, iyy, iyz, izz = (inertia[0, 0], inertia[0, 1], inertia[0, 2],
                                    inertia[1, 1], inertia[1, 2], inertia[2, 2])  # fmt: skip
    return f"""  <link
    name="{name}">
    <inertial>
      <origin
        xyz="{fmt3(com)}"
        rpy="0 0 0" />
      <mass
        value="{fmt(MASS[name])}" />
      <inertia
        ixx="{fmt(ixx)}"
        ixy="{fmt(ixy)}"
        ixz="{fmt(ixz)}"
        iyy="{fmt(iyy)}"
        iyz="{fmt(iyz)}"
        izz="{fmt(izz)}" />
    </inertial>
    <visual>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="{mesh}" />
      </geometry>
      <material
        name="">
        <color
          rgba="{COLOR[name]}" />
      </material>
    </visual>
    <collision>
      <origin
        xyz="0 0 0"
        rpy="0 0 0" />
      <geometry>
        <mesh
          filename="{mesh}" />
      </geometry>
    </collision>
  </link>
"""


def urdf_joint(j) -> str:
    xyz, rpy, axis = joint_numbers(j)
    s = f"""  <joint
    name="{j["name"]}"
    type="{j["type"]}">
    <origin
      xyz="{fmt3(xyz)}"
      rpy="{fmt3(rpy)}" />
    <parent
      link="{j["parent"]}" />
    <child
      link="{j["child"]}" />
"""
    if axis is not None:
        lo, hi, effort, vel = j["limit"]
        s += f"""    <axis
      xyz="{fmt3(axis)}" />
    <limit
      lower="{fmt(lo)}"
      upper="{fmt(hi)}"
      effort="{fmt(effort)}"
      velocity="{fmt(vel)}" />
"""
    else:  # the exporter writes a null axis on fixed joints
        s += """    <axis
      xyz="0 0 0" />
"""
    return s + "  </joint>\n"


def build_urdf() -> str:
    parts = [HEADER, '<robot\n  name="arm_v1">\n', urdf_link("base_link")]
    for j in JOINTS:  # exporter order: each child link, then the joint that carries it
        parts += [urdf_link(j["child"]), urdf_joint(j)]
    parts.append("</robot>")
    return "".join(parts)


# --------------------------------------------------------------------------
# Binary STL writer
# --------------------------------------------------------------------------
def stl_bytes(name: str, tris: np.ndarray) -> bytes:
    header = f"binary STL {PACKAGE}/{name} from tools/make_arm_v1.py, link frame, metres".encode()
    out = [header.ljust(80, b" "), struct.pack("<I", len(tris))]
    for t in tris:
        n = np.cross(t[1] - t[0], t[2] - t[0])
        n /= np.linalg.norm(n)
        n = np.where(np.abs(n) < 1e-12, 0.0, n) + 0.0
        out.append(struct.pack("<12fH", *n, *t[0], *t[1], *t[2], 0))
    return b"".join(out)


def link_mesh(link: str) -> bytes:
    tris = np.concatenate([prim_triangles(p) for p in PRIMS[link]])
    Rk, Pk = R[link], P[link]
    local = (tris - Pk) @ Rk  # R^T (v - P) for every vertex
    return stl_bytes(link, local)


def joint_table() -> str:
    rows = [
        "| joint | type | parent -> child | origin xyz [m] | origin rpy [rad] | axis "
        "| lower | upper | effort | velocity |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for j in JOINTS:
        xyz, rpy, axis = joint_numbers(j)
        lim = j.get("limit")
        cells = [
            j["name"], j["type"], f"{j['parent']} -> {j['child']}", f"`{fmt3(xyz)}`",
            f"`{fmt3(rpy)}`", f"`{fmt3(axis)}`" if axis is not None else "",
            *((fmt(v) for v in lim) if lim else ("", "", "", "")),
        ]  # fmt: skip
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", action="store_true", help="print the joint table (Markdown)")
    args = ap.parse_args(argv)
    MESH_DIR.mkdir(parents=True, exist_ok=True)
    (OUT_DIR / "arm_v1.urdf").write_text(build_urdf() + "\n", encoding="utf-8", newline="\n")
    for link in BODY_LINKS:
        (MESH_DIR / f"{link}.STL").write_bytes(link_mesh(link))
    if args.table:
        print(joint_table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
