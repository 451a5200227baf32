"""The kinematic tree compiled into flat arrays (what the FK and Jacobian kernels read)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ArmDescriptionError, FrameNotFoundError, JointNotFoundError
from .urdf import UrdfJoint, UrdfModel

__all__ = ["KinematicTree", "FIXED", "REVOLUTE", "PRISMATIC"]

FIXED, REVOLUTE, PRISMATIC = 0, 1, 2
_TYPE_CODE = {"fixed": FIXED, "revolute": REVOLUTE, "continuous": REVOLUTE,
              "prismatic": PRISMATIC}

# What leads from a frame to a child frame: a URDF joint, or an extra fixed frame (name, X).
_Child: TypeAlias = "UrdfJoint | tuple[str, NDArray[np.float64]]"


@dataclass(frozen=True)
class KinematicTree:
    """Frames in tree (depth-first) order; frame 0 is the root link.

    For frame ``i > 0`` the joint into it has type ``jtype[i]``, fixed placement
    ``X0[i] = X_parent_joint`` (4×4, at q = 0), unit ``axis[i]`` in the joint frame, and reads
    ``q_urdf[qidx[i]]`` (−1 for fixed joints). The joint frame is the child frame (URDF).
    """

    frame_names: tuple[str, ...]
    joint_names: tuple[str | None, ...]  # joint into each frame (None for the root)
    parent: NDArray[np.intp]  # (n_frames,), -1 for the root
    jtype: NDArray[np.int8]  # (n_frames,)
    X0: NDArray[np.float64]  # (n_frames, 4, 4)
    axis: NDArray[np.float64]  # (n_frames, 3)
    qidx: NDArray[np.intp]  # (n_frames,)
    moving_joint_names: tuple[str, ...]  # the q_urdf order
    moving_frame: NDArray[np.intp]  # (n_urdf,) frame whose joint reads q_urdf[k]

    @property
    def n_frames(self) -> int:
        return len(self.frame_names)

    def chain(self, frame: int) -> NDArray[np.intp]:
        """Frames from the root to ``frame`` inclusive, root first."""
        out = []
        while frame >= 0:
            out.append(frame)
            frame = int(self.parent[frame])
        return np.array(out[::-1], dtype=np.intp)

    # Lookups, built on first use (a frozen dataclass still has an instance __dict__).
    @cached_property
    def frame_index(self) -> dict[str, int]:
        """Frame name -> index."""
        return {n: i for i, n in enumerate(self.frame_names)}

    @cached_property
    def _joint_frame(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.joint_names) if n is not None}

    def frame_id(self, name: str | int) -> int:
        """Index of a frame (a name, or an index that is checked), or FrameNotFoundError."""
        if isinstance(name, (int, np.integer)):
            if not 0 <= int(name) < self.n_frames:
                raise FrameNotFoundError(str(name), self.frame_names)
            return int(name)
        try:
            return self.frame_index[name]
        except (KeyError, TypeError):
            raise FrameNotFoundError(name, self.frame_names) from None

    def joint_frame(self, joint: str) -> int:
        """The frame moved by a URDF joint (its child link; any joint type), or
        JointNotFoundError."""
        try:
            return self._joint_frame[joint]
        except (KeyError, TypeError):
            raise JointNotFoundError(joint, list(self._joint_frame)) from None

    @cached_property
    def moving_revolute(self) -> NDArray[np.bool_]:
        """(n_urdf,) True for the revolute/continuous ones among the moving joints."""
        out = self.jtype[self.moving_frame] == REVOLUTE
        out.setflags(write=False)
        return out

    @cached_property
    def _chain_masks(self) -> dict[int, NDArray[np.bool_]]:
        return {}

    def chain_mask(self, frame: int) -> NDArray[np.bool_]:
        """(n_urdf,) True for the moving joints on the chain from the root to ``frame``
        (cached per frame; read-only)."""
        m = self._chain_masks.get(frame)
        if m is None:
            m = np.zeros(len(self.moving_joint_names), dtype=bool)
            k = self.qidx[self.chain(frame)]
            m[k[k >= 0]] = True
            m.setflags(write=False)
            self._chain_masks[frame] = m
        return m

    @classmethod
    def from_urdf(cls, urdf: UrdfModel,
                  extra_frames: tuple[tuple[str, str, NDArray[np.float64]], ...] = ()
                  ) -> KinematicTree:
        """Compile a parsed URDF, plus fixed ``(name, parent_frame, X_parent_frame)`` frames."""
        by_parent: dict[str, list[_Child]] = {}
        for uj in urdf.joints:
            by_parent.setdefault(uj.parent, []).append(uj)
        for name, parent, X in extra_frames:
            by_parent.setdefault(parent, []).append((name, X))
        names: list[str] = []
        jnames: list[str | None] = []
        parent_idx: list[int] = []
        jtype: list[int] = []
        X0: list[NDArray[np.float64]] = []
        axis: list[NDArray[np.float64]] = []
        qidx: list[int] = []
        moving: list[str] = []
        moving_frame: list[int] = []

        stack: list[tuple[str, int, _Child | None]] = [(urdf.root, -1, None)]
        while stack:
            link, pidx, j = stack.pop()
            idx = len(names)
            names.append(link)
            parent_idx.append(pidx)
            if j is None:
                jnames.append(None)
                jtype.append(FIXED)
                X0.append(np.eye(4))
                axis.append(np.array([1.0, 0.0, 0.0]))
                qidx.append(-1)
            elif isinstance(j, tuple):  # extra fixed frame
                jnames.append(None)
                jtype.append(FIXED)
                X0.append(np.asarray(j[1], dtype=float))
                axis.append(np.array([1.0, 0.0, 0.0]))
                qidx.append(-1)
            else:
                jnames.append(j.name)
                code = _TYPE_CODE[j.type]
                jtype.append(code)
                X0.append(j.origin)
                axis.append(j.axis)
                if code == FIXED:
                    qidx.append(-1)
                else:
                    qidx.append(len(moving))
                    moving.append(j.name)
                    moving_frame.append(idx)
            # Depth-first, children in file order: push reversed so the first pops first.
            for c in reversed(by_parent.get(link, [])):
                if isinstance(c, tuple):
                    stack.append((c[0], idx, c))
                else:
                    stack.append((c.child, idx, c))
        parent_a = np.array(parent_idx, dtype=np.intp)
        jtype_a = np.array(jtype, dtype=np.int8)
        X0_a, axis_a = np.array(X0), np.array(axis)
        qidx_a = np.array(qidx, dtype=np.intp)
        moving_frame_a = np.array(moving_frame, dtype=np.intp)
        for a in (parent_a, jtype_a, X0_a, axis_a, qidx_a, moving_frame_a):
            a.setflags(write=False)
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ArmDescriptionError(f"duplicate frame names {dup}")
        return cls(tuple(names), tuple(jnames), parent=parent_a, jtype=jtype_a, X0=X0_a,
                   axis=axis_a, qidx=qidx_a, moving_joint_names=tuple(moving),
                   moving_frame=moving_frame_a)
