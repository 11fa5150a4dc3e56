"""Both arms from the torso-frame body: network prediction, IK correction, forearm roll, left arm by mirroring.

The same vectorised path serves one live frame (N=1) and offline batches. Positions in metres, torso frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from armnet import small_arm
from armnet.body import SIDES, Measurements, elbow_from_upper_arm_sensor
from armnet.ik import forearm_frame, ik_correct, mirror_points, mirror_rotations, place_hand, upper_arm_frame
from armnet.poses import Poses
from armnet.rotations import apply, norm


class Predictor(Protocol):
    """What ``solve_arms`` needs of a model (``armnet.model`` provides ONNX models and the fallback heuristic).

    ``predict_elbow`` takes right-arm hands in the torso frame (left arms arrive mirrored) and returns the
    predicted elbow (N,3) before IK. ``stream`` names the arm ("right"/"left") so temporal models keep their
    history apart; ``t`` (N,) seconds are the frames' times, which temporal models need (None: evenly spaced at
    the model's rate, or no history); ``reset()`` forgets all history (a new take, a reconnect)."""

    def predict_elbow(self, hand_pos: np.ndarray, hand_rot: np.ndarray, measurements: Measurements, *,
                      stream: str, t: np.ndarray | None = None) -> np.ndarray: ...

    def reset(self) -> None: ...


@dataclass
class ArmPoses:
    """One arm over N frames (metres; frames as in armnet.poses). ``elbow_pred`` is the elbow before IK."""

    shoulder: np.ndarray
    elbow: np.ndarray
    hand: np.ndarray
    elbow_pred: np.ndarray
    upper_arm_rot: np.ndarray
    forearm_rot: np.ndarray
    hand_rot: np.ndarray
    reachable: np.ndarray

    def rows(self, index) -> "ArmPoses":
        """Some frames (a slice or index array along N)."""
        return ArmPoses(self.shoulder[index], self.elbow[index], self.hand[index], self.elbow_pred[index],
                        self.upper_arm_rot[index], self.forearm_rot[index], self.hand_rot[index],
                        self.reachable[index])

    def in_frame(self, parent: Poses) -> "ArmPoses":
        """These torso-frame poses expressed in the torso's parent (e.g. the world or the transmitter frame)."""
        p = lambda v: apply(parent.rot, v) + parent.pos  # noqa: E731
        r = lambda m: parent.rot @ m  # noqa: E731
        return ArmPoses(p(self.shoulder), p(self.elbow), p(self.hand), p(self.elbow_pred), r(self.upper_arm_rot),
                        r(self.forearm_rot), r(self.hand_rot), self.reachable)


def canonical_hand(parts: dict[str, Poses], side: str) -> Poses:
    """The hand of ``side`` as a right hand in the torso frame (the left one mirrored, 2.5.3)."""
    hand = parts[f"{side}_hand"]
    if side == "right":
        return hand
    return Poses(mirror_points(hand.pos), mirror_rotations(hand.rot))


def solve_arm(hand: Poses, measurements: Measurements, elbow_pred: np.ndarray, ik: bool = True) -> ArmPoses:
    """A right arm from its hand and a predicted elbow: IK correction (2.5.2) then both segment frames."""
    return solve_arm_on(hand, measurements.shoulder, measurements.upper_arm_m, measurements.forearm_m, elbow_pred,
                        ik=ik)


def solve_arm_on(hand: Poses, shoulder, upper_arm_m, forearm_m, elbow_pred: np.ndarray, ik: bool = True) -> ArmPoses:
    """:func:`solve_arm` with the shoulder (3,) or (N,3) and the segment lengths (float or (N,)) given directly,
    so several arms of different proportions go through one batch."""
    s = np.asarray(shoulder, dtype=float)
    if len(hand.pos) <= small_arm.SMALL_ROWS:
        return _solve_arm_rows(hand, s, upper_arm_m, forearm_m, elbow_pred, ik)
    elbow = ik_correct(s, elbow_pred, hand.pos, upper_arm_m, forearm_m) if ik else np.asarray(elbow_pred, dtype=float)
    reach = norm(hand.pos - s)
    reachable = (reach <= upper_arm_m + forearm_m) & (reach >= np.abs(upper_arm_m - forearm_m))
    hand_pos = place_hand(elbow, hand.pos, forearm_m)
    forearm = forearm_frame(elbow, hand_pos, hand.rot)
    upper = upper_arm_frame(s, elbow, hand_pos, forearm)
    shoulder_n = np.broadcast_to(s, elbow.shape).copy()
    return ArmPoses(shoulder_n, elbow, hand_pos, np.asarray(elbow_pred, dtype=float), upper, forearm, hand.rot,
                    reachable)


SAME_ARM_TOL_M = 1e-6  # metres: an arm "already sits" on a shoulder and lengths within this (a rig in Blender
# keeps its bones in float32, ~1e-7 m at human scale; reuse then differs from a re-solve by at most ~3e-6 rad)


def arm_already_on(arm: ArmPoses, shoulder, upper_arm_m: float, forearm_m: float,
                   tol_m: float = SAME_ARM_TOL_M) -> ArmPoses | None:
    """IK once: ``arm`` (a solved arm of its own side) as :func:`solve_arm_on` would solve it again on
    ``shoulder`` (3,) or (N,3) and these segment lengths with its elbow as the prediction, when it already sits
    there (every frame's shoulder within ``tol_m``, both segments of these lengths): that second solve is then the
    identity up to rounding, so the arm is reused (``elbow_pred`` its elbow, ``reachable`` recomputed as the
    solve does). None when it does not sit there (another rig's proportions: solve again)."""
    s = np.asarray(shoulder, dtype=float)
    if len(arm.elbow) <= small_arm.SMALL_ROWS:  # a live frame: plain floats
        return _already_on_rows(arm, s, float(upper_arm_m), float(forearm_m), tol_m)
    if np.abs(arm.shoulder - s).max(initial=0.0) > tol_m:
        return None
    upper = norm(arm.elbow - arm.shoulder)
    fore = norm(arm.hand - arm.elbow)
    if np.abs(upper - upper_arm_m).max(initial=0.0) > tol_m or np.abs(fore - forearm_m).max(initial=0.0) > tol_m:
        return None
    reach = norm(arm.hand - s)
    reachable = (reach <= upper_arm_m + forearm_m) & (reach >= abs(upper_arm_m - forearm_m))
    return ArmPoses(arm.shoulder, arm.elbow, arm.hand, arm.elbow, arm.upper_arm_rot, arm.forearm_rot, arm.hand_rot,
                    reachable)


def _already_on_rows(arm: ArmPoses, s: np.ndarray, ua: float, fa: float, tol_m: float) -> ArmPoses | None:
    """:func:`arm_already_on` of a few rows in plain floats."""
    n = len(arm.elbow)
    reachable = []
    for sh, want, e, h in zip(arm.shoulder.tolist(), np.broadcast_to(s, (n, 3)).tolist(), arm.elbow.tolist(),
                              arm.hand.tolist()):
        if max(abs(sh[0] - want[0]), abs(sh[1] - want[1]), abs(sh[2] - want[2])) > tol_m:
            return None
        if abs(small_arm.norm(small_arm.sub(e, sh)) - ua) > tol_m or abs(small_arm.norm(small_arm.sub(h, e)) - fa) > tol_m:
            return None
        reach = small_arm.norm(small_arm.sub(h, want))
        reachable.append(reach <= ua + fa and reach >= abs(ua - fa))
    return ArmPoses(arm.shoulder, arm.elbow, arm.hand, arm.elbow, arm.upper_arm_rot, arm.forearm_rot, arm.hand_rot,
                    np.array(reachable, dtype=bool))


def _solve_arm_rows(hand: Poses, s: np.ndarray, upper_arm_m, forearm_m, elbow_pred, ik: bool) -> ArmPoses:
    """:func:`solve_arm_on` of a few rows in plain floats (:mod:`armnet.small_arm`, no numpy dispatch per op)."""
    n = len(hand.pos)
    shoulder_n = np.array(np.broadcast_to(s, (n, 3)), dtype=float)
    ua = np.broadcast_to(np.asarray(upper_arm_m, dtype=float), (n,)).tolist()
    fa = np.broadcast_to(np.asarray(forearm_m, dtype=float), (n,)).tolist()
    elbow_pred = np.asarray(elbow_pred, dtype=float)
    rows = [small_arm.solve_arm(h, r, sh, a, f, e, ik) for h, r, sh, a, f, e in
            zip(hand.pos.tolist(), hand.rot.tolist(), shoulder_n.tolist(), ua, fa,
                np.broadcast_to(elbow_pred, (n, 3)).tolist())]
    return ArmPoses(shoulder_n, np.array([r[0] for r in rows]).reshape(n, 3), np.array([r[1] for r in rows]).reshape(n, 3),
                    elbow_pred, np.array([r[2] for r in rows]).reshape(n, 3, 3),
                    np.array([r[3] for r in rows]).reshape(n, 3, 3), hand.rot,
                    np.array([r[4] for r in rows], dtype=bool).reshape(n))


def mirror_arm(arm: ArmPoses) -> ArmPoses:
    """A canonical (right) arm back to the left side, or the other way round."""
    mp, mr = mirror_points, mirror_rotations
    return ArmPoses(mp(arm.shoulder), mp(arm.elbow), mp(arm.hand), mp(arm.elbow_pred), mr(arm.upper_arm_rot),
                    mr(arm.forearm_rot), mr(arm.hand_rot), arm.reachable)


def arm_context(names, parts: dict, side: str, up=None, mirror=mirror_points) -> dict:
    """The context inputs ``names`` (:mod:`armnet.features`) of the ``side`` arm as a right arm, from torso-frame
    parts (``Poses`` or, with ``mirror`` a plain-float mirror, (pos, rot) of one frame): ``"other_hand"`` the
    other hand's position, ``"up"`` the room's up ``up`` in the torso frame; the left arm's mirrored."""
    out = {}
    for name in names:
        if name == "other_hand":
            other = "left" if side == "right" else "right"
            hand = parts.get(f"{other}_hand")
            if hand is None:
                raise ValueError(f"the model needs the other hand's sensor ({other}_hand) for the {side} arm")
            v = hand.pos if isinstance(hand, Poses) else hand[0]
        elif name == "up":
            if up is None:
                raise ValueError("the model needs the room's up direction in the torso frame (the torso rotation)")
            v = up
        else:
            raise ValueError(f"unknown context input {name!r}")
        out[name] = v if side == "right" else mirror(v)
    return out


def room_up(torso: Poses) -> np.ndarray:
    """The room's up (the transmitter's, :data:`armnet.body.TRANSMITTER_UP`) in the torso frame (N,3) of the
    calibrated torso part poses ``torso`` (transmitter frame): the ``"up"`` context input."""
    from armnet.body import TRANSMITTER_UP

    return np.einsum("nji,j->ni", torso.rot, TRANSMITTER_UP)


def solve_arms(parts: dict[str, Poses], measurements: Measurements, predictor: Predictor,
               sides=SIDES, ik: bool = True, t: np.ndarray | None = None,
               up: np.ndarray | None = None) -> dict[str, ArmPoses]:
    """Both arms (torso frame) from torso-frame parts that include ``right_hand``/``left_hand``; ``t`` (N,)
    seconds for temporal models. The network runs once for both arms (each keeps its own history); the IK and segment frames
    of all arms run as one batch (as right arms, the left mirrored there and back). A model with context inputs
    gets them from the parts (the other hand) and ``up`` (N,3), the room's up in the torso frame (:func:`room_up`)."""
    present = [side for side in sides if f"{side}_hand" in parts]
    if not present:
        return {}
    from armnet.model import predict_elbows

    hands = [canonical_hand(parts, side) for side in present]
    names = getattr(predictor, "context_names", None)
    contexts = [arm_context(names, parts, side, up) for side in present] if names else None
    preds = predict_elbows(predictor, [(side, h.pos, h.rot) for side, h in zip(present, hands)], measurements, t=t,
                           contexts=contexts)
    n = len(hands[0])
    both = solve_arm(Poses(np.concatenate([h.pos for h in hands]), np.concatenate([h.rot for h in hands])),
                     measurements, np.concatenate(preds).reshape(-1, 3), ik=ik)
    arms = {}
    for i, side in enumerate(present):
        arm = both.rows(slice(i * n, (i + 1) * n))
        arms[side] = arm if side == "right" else mirror_arm(arm)
    return arms


def upper_arm_elbow_errors(parts: dict[str, Poses], arms: dict[str, "ArmPoses"], measurements: Measurements
                           ) -> dict[str, np.ndarray]:
    """Per side with a worn upper-arm sensor and a solved arm: the distance (N,) metres between the solved elbow
    (network + IK) and the sensor's elbow (:func:`sensor_elbows`), both in the torso frame (``parts``)."""
    truth = sensor_elbows(parts, measurements, [s for s in SIDES if s in arms])
    return {side: np.linalg.norm(arms[side].elbow - e, axis=-1) for side, e in truth.items()}


def sensor_elbows(parts: dict[str, Poses], measurements: Measurements, sides=SIDES) -> dict[str, np.ndarray]:
    """Ground-truth elbows (torso frame) from worn upper-arm sensors (2.4.3 step 2), by side."""
    out = {}
    for side in sides:
        arm = parts.get(f"{side}_upper_arm")
        if arm is None:
            continue
        s = measurements.shoulder if side == "right" else mirror_points(measurements.shoulder)
        out[side] = elbow_from_upper_arm_sensor(arm.pos, s, measurements.upper_arm_m)
    return out
