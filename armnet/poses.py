"""The shared arrays of the data path: poses of sensors or body parts, and whole-body motion.

Positions are metres ``(N,3)``; rotations are matrices ``(N,3,3)`` whose columns are the part's axes expressed in
the parent frame (``parent_vec = rot @ local_vec``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Poses:
    """N poses of one sensor or body part: ``pos`` (N,3) metres, ``rot`` (N,3,3)."""

    pos: np.ndarray
    rot: np.ndarray

    def __post_init__(self) -> None:
        self.pos = np.asarray(self.pos, dtype=float).reshape(-1, 3)
        self.rot = np.asarray(self.rot, dtype=float).reshape(-1, 3, 3)
        if len(self.pos) != len(self.rot):
            raise ValueError(f"Poses: {len(self.pos)} positions but {len(self.rot)} rotations")

    @classmethod
    def of(cls, pos: np.ndarray, rot: np.ndarray) -> "Poses":
        """Poses of arrays already float (N,3) and (N,3,3), taken as they are (no conversion or check: a live
        frame's solve builds ten of them)."""
        out = cls.__new__(cls)
        out.pos, out.rot = pos, rot
        return out

    def __len__(self) -> int:
        return len(self.pos)

    def __getitem__(self, index) -> "Poses":
        return Poses(self.pos[index], self.rot[index])

    @classmethod
    def identity(cls, n: int = 1) -> "Poses":
        return cls(np.zeros((n, 3)), np.broadcast_to(np.eye(3), (n, 3, 3)).copy())

    def relative_to(self, parent: "Poses") -> "Poses":
        """These poses in the frame of ``parent`` (thesis 2.4.3: ``M_part^rel = M_parent^-1 M_part``)."""
        rt = np.swapaxes(parent.rot, -1, -2)
        pos = np.einsum("nij,nj->ni", rt, self.pos - parent.pos)
        return Poses(pos, rt @ self.rot)

    def compose(self, child: "Poses") -> "Poses":
        """Child poses given in this frame, expressed in this frame's parent (the inverse of ``relative_to``)."""
        pos = np.einsum("nij,nj->ni", self.rot, child.pos) + self.pos
        return Poses(pos, self.rot @ child.rot)


@dataclass
class BodyMotion:
    """Whole-body motion in a world frame (metres), the common form of BVH, procedural and recorded motion.

    ``torso`` and ``head`` are anatomical frames (X to the subject's left, Y up, Z forward); ``torso.pos`` is the
    point between the shoulders. For each side (``"right"``, ``"left"``): ``shoulder``, ``elbow``, ``wrist``
    positions (N,3) and ``hand`` (anatomical hand frame at the wrist, Poses). ``t`` is seconds (N,).
    """

    t: np.ndarray
    torso: Poses
    head: Poses
    shoulder: dict[str, np.ndarray]
    elbow: dict[str, np.ndarray]
    wrist: dict[str, np.ndarray]
    hand: dict[str, Poses]
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class SensorTrack:
    """What a tracker sees: per-station sensor poses in the FASTRAK transmitter frame (+X forward, +Y right,
    +Z down; metres), sampled at times ``t`` (N,) seconds. ``buttons`` holds the stylus/3D-mouse button state
    (N,) int per station where there is one. Emulator, takes and virtual sensors all exchange this."""

    t: np.ndarray
    stations: dict[int, Poses]
    buttons: dict[int, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)

    def index_at(self, time_s: float) -> int:
        """Index of the latest sample at or before ``time_s`` (clamped to the track)."""
        i = int(np.searchsorted(self.t, time_s, side="right")) - 1
        return min(max(i, 0), len(self.t) - 1)
