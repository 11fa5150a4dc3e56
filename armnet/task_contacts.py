"""Contacts with the thesis's task scenes (4.2) during a live session: which sphere a palm touches (it vanishes),
which cylinder a hand grasps, carrying it, and its top touching the target sphere. Pure numpy, no bpy: the
Blender add-on passes the objects' placements and the solved hands, and applies the returned events to its
objects.

Everything is in one "scene" frame of the caller's choosing (the add-on: Blender world), with lengths in its
units; ``scale`` converts the user's metres (the hand-frame offsets of :mod:`armnet.motion`, the tolerances)
into them. The hand-frame points and the thresholds are :mod:`armnet.motion`'s, so a live palm touches a sphere
exactly when the generated motion's palm would (``tests/test_task_contacts.py`` checks both against each other).

Decisions:

- Sphere: touched when the palm centre (:data:`armnet.motion.PALM_OFFSET`) is within the sphere's radius plus
  :data:`armnet.motion.HAND_CONTACT_M`; a sphere vanishes once.
- Grasp (while the grasp input is held): the cylinder whose centre is nearest a hand's grip centre
  (:data:`armnet.motion.GRIP_CENTER`), if within half its height plus its radius (looser than the generator's,
  which plans exact grips; a live hand needs room). Grasping starts a new turn: the target sphere is back.
- Carry: the cylinder keeps its pose relative to the hand's anatomical frame from the grasp on.
- Touch: while carried, the cylinder's top (:data:`armnet.motion.CYLINDER_TOP`, mirrored for a left hand) within
  the target's radius plus ``touch_factor`` x :data:`armnet.motion.TOUCH_TOLERANCE_M` (default twice the
  generator's: live frames come at 30 Hz, a brief touch must not fall between two). The target then vanishes.
- Release: when the grasp input is let go.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armnet.motion import CYLINDER_TOP, GRIP_CENTER, HAND_CONTACT_M, PALM_OFFSET, TOUCH_TOLERANCE_M, side_offset

SIDES = ("right", "left")


class ScenePlacement:
    """Task-scene points (:func:`armnet.motion.task_scene`: world of armnet.motion, Y up, subject facing +Z,
    metres) -> the scene frame, through the rig's rest torso frame (:class:`armnet.rig_pose.RigSolver`'s ``K``,
    ``origin_rest``, ``motion_scale``) and the armature's 4x4 object matrix ``world``:
    ``scene = world @ (origin_rest + K @ ((p - torso_rest_origin) * motion_scale))``."""

    def __init__(self, solver, world: np.ndarray, torso_rest_origin):
        self.K = np.asarray(solver.K, float)
        self.origin = np.asarray(solver.origin_rest, float)
        self.ms = float(solver.motion_scale)
        self.mw = np.asarray(world, float)
        self.o = np.asarray(torso_rest_origin, float)
        self.world_scale = float(np.cbrt(abs(np.linalg.det(self.mw[:3, :3]))))

    def point(self, p) -> np.ndarray:
        a = self.origin + self.K @ ((np.asarray(p, float) - self.o) * self.ms)
        return self.mw[:3, :3] @ a + self.mw[:3, 3]

    def length(self, d: float) -> float:
        return float(d * self.ms * self.world_scale)

    def rotation(self) -> np.ndarray:
        """Scene rotation of the rig's rest torso frame (X left, Y up, Z forward)."""
        return self.mw[:3, :3] / self.world_scale @ self.K

    def cylinder_matrix(self, center) -> np.ndarray:
        """The 4x4 pose of a task cylinder standing at ``center`` (its local Z, the mesh's axis, up)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation() @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
        m[:3, 3] = self.point(center)
        return m


@dataclass
class HandPose:
    """One hand in the scene frame: ``pos`` (3,) the hand joint, ``rot`` (3,3) its anatomical frame (columns X, Y,
    Z of armnet's hand frame, orthonormal), ``scale`` scene units per user metre."""

    side: str
    pos: np.ndarray
    rot: np.ndarray
    scale: float = 1.0

    def point(self, offset) -> np.ndarray:
        """A point fixed in the hand (``offset`` in user metres, given for a right hand as in armnet.motion)."""
        return self.pos + self.scale * (self.rot @ side_offset(offset, self.side))

    def matrix(self) -> np.ndarray:
        """The rigid 4x4 pose of the hand frame (no scale)."""
        m = np.eye(4)
        m[:3, :3] = self.rot
        m[:3, 3] = self.pos
        return m


def hands_in_scene(rig_pose, world: np.ndarray | None = None, frame: int = -1) -> dict[str, HandPose]:
    """Both hands of one frame of an :class:`armnet.rig_pose.RigPose` (armature space) in the scene frame, with
    ``world`` the armature's 4x4 object matrix (rotation, uniform scale, translation; None: identity)."""
    mw = np.eye(4) if world is None else np.asarray(world, float)
    lin = mw[:3, :3]
    ws = float(np.cbrt(abs(np.linalg.det(lin))))
    rot = lin / ws
    out = {}
    for side in SIDES:
        pos = lin @ rig_pose.targets[f"{side}_hand"][frame] + mw[:3, 3]
        out[side] = HandPose(side, pos, rot @ rig_pose.frames[f"{side}_hand"][frame], float(rig_pose.scale) * ws)
    return out


@dataclass
class ContactEvent:
    """``kind``: ``vanish`` (sphere ``index``), ``grasp`` / ``release`` / ``touch`` (cylinder ``index``)."""

    kind: str
    index: int
    side: str


@dataclass
class TaskContacts:
    """The contact state of one task scene. ``spheres`` (S,3) centres and ``sphere_radii`` (S,); ``alive`` (S,)
    which are still there; ``cylinders`` (C,4,4) their poses (updated while carried) with ``cylinder_radii`` and
    ``cylinder_heights`` (C,); ``target`` (3,) and ``target_radius`` (None: no target); all in the scene frame."""

    spheres: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sphere_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    alive: np.ndarray | None = None
    cylinders: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    cylinder_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cylinder_heights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    target: np.ndarray | None = None
    target_radius: float = 0.0
    target_visible: bool = True
    touch_factor: float = 2.0
    held: tuple | None = None        # (cylinder index, side, hand-relative 4x4 pose)

    def __post_init__(self) -> None:
        self.spheres = np.asarray(self.spheres, float).reshape(-1, 3)
        self.sphere_radii = np.broadcast_to(np.asarray(self.sphere_radii, float), len(self.spheres)).copy()
        self.alive = np.ones(len(self.spheres), bool) if self.alive is None else np.asarray(self.alive, bool).copy()
        self.cylinders = np.asarray(self.cylinders, float).reshape(-1, 4, 4).copy()
        n = len(self.cylinders)
        self.cylinder_radii = np.broadcast_to(np.asarray(self.cylinder_radii, float), n).copy()
        self.cylinder_heights = np.broadcast_to(np.asarray(self.cylinder_heights, float), n).copy()
        if self.target is not None:
            self.target = np.asarray(self.target, float).reshape(3)

    # ------------------------------------------------------------------------------------------------ spheres
    def touched_spheres(self, hands: dict[str, HandPose]) -> list[ContactEvent]:
        """Spheres a palm touches now (they vanish: ``alive`` is cleared)."""
        events = []
        if not self.alive.any():
            return events
        for side, hand in hands.items():
            d = np.linalg.norm(self.spheres - hand.point(PALM_OFFSET), axis=1)
            hit = self.alive & (d <= self.sphere_radii + HAND_CONTACT_M * hand.scale)
            for i in np.flatnonzero(hit):
                self.alive[i] = False
                events.append(ContactEvent("vanish", int(i), side))
        return events

    # ---------------------------------------------------------------------------------------------- cylinders
    def grasp_candidate(self, hands: dict[str, HandPose]) -> tuple[int, str] | None:
        """The cylinder (index, hand) a grasp would take now: nearest centre to a grip centre within reach."""
        if not len(self.cylinders):
            return None
        centres = self.cylinders[:, :3, 3]
        reach = self.cylinder_heights / 2 + self.cylinder_radii
        best = None
        for side, hand in hands.items():
            d = np.linalg.norm(centres - hand.point(GRIP_CENTER), axis=1)
            d = np.where(d <= reach, d, np.inf)
            i = int(np.argmin(d))
            if np.isfinite(d[i]) and (best is None or d[i] < best[0]):
                best = (d[i], i, side)
        return None if best is None else (best[1], best[2])

    def update_cylinders(self, hands: dict[str, HandPose], grasp: bool) -> list[ContactEvent]:
        """Grasp, carry (``cylinders[i]`` follows the hand), touch the target, release."""
        events = []
        if self.held is None and grasp:
            pick = self.grasp_candidate(hands)
            if pick is not None:
                i, side = pick
                self.held = (i, side, np.linalg.inv(hands[side].matrix()) @ self.cylinders[i])
                events.append(ContactEvent("grasp", i, side))
                self.target_visible = True     # a new turn: the target sphere is back
        elif self.held is not None and not grasp:
            events.append(ContactEvent("release", self.held[0], self.held[1]))
            self.held = None
        if self.held is not None:
            i, side, rel = self.held
            hand = hands[side]
            self.cylinders[i] = hand.matrix() @ rel
            if self.target is not None and self.target_visible:
                d = np.linalg.norm(self.target - hand.point(CYLINDER_TOP))
                if d <= self.target_radius + self.touch_factor * TOUCH_TOLERANCE_M * hand.scale:
                    events.append(ContactEvent("touch", i, side))
                    self.target_visible = False    # touched: it vanishes
        return events

    def step(self, hands: dict[str, HandPose], grasp: bool = False) -> list[ContactEvent]:
        """One live frame: sphere contacts, then the cylinders. Returns the events in order."""
        events = self.touched_spheres(hands)
        if len(self.cylinders):
            events += self.update_cylinders(hands, grasp)
        return events
