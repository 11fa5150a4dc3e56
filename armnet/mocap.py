"""Motion-capture files as ArmNet motion: BVH -> :class:`armnet.poses.BodyMotion`, and the labelled file list.

``load_bvh_body_motion`` keeps the BVH's own world axes, converted to metres. ``mocap_files`` lists the BVH files
under a folder with labels parsed from their names (see the mocap folder's README):

- Bandai Namco ``dataset-<1|2>_<content>_<style>_<NNN>.bvh``; performer groups are the styles that share a hips
  offset (one actor each): dataset-2 {active, elderly, exhausted} -> ``bandai2A``, {masculine, normal} ->
  ``bandai2B``; the styled dataset-1 takes (active, childish, ..., tired) -> ``bandai1``. The dataset-1
  ``normal`` takes (call, punch, slash, respond) have other hips offsets (three different ones) and are kept
  apart as ``bandai1n``.
- CMU ``<subject>_<trial>.bvh``; one performer per subject.
Hold out whole performer groups, not frames, when measuring generalisation to new people.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armnet.bvh import BvhMotion, forward_kinematics, read_bvh
from armnet.poses import BodyMotion, Poses
from armnet.skeletons import SIDES, RigMap, anatomical_offsets, rig_for

_BANDAI = re.compile(r"^dataset-(?P<set>[12])_(?P<content>[a-z-]+)_(?P<style>[a-z]+)_(?P<take>\d+)$")
_CMU = re.compile(r"^(?P<subject>\d+)_(?P<trial>\d+)$")
_BANDAI2_GROUPS = {"active": "A", "elderly": "A", "exhausted": "A", "masculine": "B", "normal": "B"}


@dataclass(frozen=True)
class MocapLabels:
    """What a mocap file holds: ``performer`` (group id, one actor), ``style``, ``content``, ``take`` number."""

    source: str
    performer: str
    style: str
    content: str
    take: int

    @property
    def take_name(self) -> str:
        """Thesis-style ``<user>-<task>-<run>`` (hyphens inside the parts become dots)."""
        task = f"{self.content}.{self.style}" if self.style else self.content
        return f"{self.performer}-{task.replace('-', '.')}-{self.take}"

    def to_dict(self) -> dict:
        return {"source": self.source, "performer": self.performer, "style": self.style,
                "content": self.content, "take": self.take}


@dataclass(frozen=True)
class MocapFile:
    path: Path
    labels: MocapLabels


def labels_from_name(path: str | Path) -> MocapLabels:
    """Labels parsed from a BVH file name; unknown names get performer ``unknown`` and the stem as content."""
    stem = Path(path).stem
    m = _BANDAI.match(stem)
    if m:
        style = m["style"]
        if m["set"] == "1":
            group = "1n" if style == "normal" else "1"
        else:
            group = "2" + _BANDAI2_GROUPS.get(style, style)
        return MocapLabels("bandai", f"bandai{group}", style, m["content"], int(m["take"]))
    m = _CMU.match(stem)
    if m:
        return MocapLabels("cmu", f"cmu{int(m['subject'])}", "", f"trial{int(m['trial'])}", 1)
    return MocapLabels("unknown", "unknown", "", stem.replace("_", "-") or "motion", 1)


def mocap_files(root: str | Path) -> list[MocapFile]:
    """Every ``*.bvh`` under ``root`` (recursively, sorted) with its labels."""
    return [MocapFile(p, labels_from_name(p)) for p in sorted(Path(root).rglob("*.bvh"))]


def body_motion_from_bvh(motion: BvhMotion, rig: RigMap | str | Path | None = None,
                         skip_frames: int | None = None) -> BodyMotion:
    """BodyMotion (BVH world axes, metres) from a parsed BVH; ``skip_frames`` overrides the rig's.

    ``meta``: ``frames`` (kept BVH frame indices), ``rig``, ``unit_m``, ``path``, ``frame_time_s``, ``labels``,
    ``up`` (the world axis nearest the torso's mean Y axis: +Y for the usual BVH).
    """
    rig = rig_for(motion, rig)
    skip = rig.skip_frames if skip_frames is None else skip_frames
    if skip >= motion.n_frames:
        raise ValueError(f"{motion.path}: skipping {skip} frames leaves none of {motion.n_frames}")
    frames = np.arange(skip, motion.n_frames)
    pos, rot = forward_kinematics(motion, rig.unit_m, frames, [motion.index(n) for n in rig.joints.values()])
    consts = anatomical_offsets(motion, rig)
    j = lambda role: motion.index(rig.joint(role))  # noqa: E731
    shoulder = {s: pos[:, j(f"{s}_shoulder")] for s in SIDES}
    elbow = {s: pos[:, j(f"{s}_elbow")] for s in SIDES}
    wrist = {s: pos[:, j(f"{s}_wrist")] for s in SIDES}
    hand = {s: Poses(wrist[s], rot[:, j(f"{s}_hand")] @ consts.hand[s]) for s in SIDES}
    torso = Poses(0.5 * (shoulder["left"] + shoulder["right"]), rot[:, j("chest")] @ consts.chest)
    head = Poses(pos[:, j("head")], rot[:, j("head")] @ consts.head)
    _check_proportions(motion, rig, shoulder, elbow, wrist)
    meta = {"path": motion.path, "up": _world_up(torso.rot), "rig": rig.name, "unit_m": rig.unit_m, "frames": frames,
            "frame_time_s": motion.frame_time_s, "labels": labels_from_name(motion.path).to_dict()}
    return BodyMotion(frames * motion.frame_time_s, torso, head, shoulder, elbow, wrist, hand, meta)


def _world_up(torso_rot: np.ndarray) -> np.ndarray:
    """The signed world axis closest to the torso's mean up (Y) axis."""
    mean_up = torso_rot[:, :, 1].mean(axis=0)
    k = int(np.argmax(np.abs(mean_up)))
    up = np.zeros(3)
    up[k] = np.sign(mean_up[k])
    return up


def _check_proportions(motion: BvhMotion, rig: RigMap, shoulder, elbow, wrist) -> None:
    """A clear error when the arms are not human-sized in metres (usually a wrong ``unit_m``)."""
    for side in SIDES:
        for name, a, b in (("upper arm", shoulder, elbow), ("forearm", elbow, wrist)):
            length = float(np.median(np.linalg.norm(a[side] - b[side], axis=-1)))
            if not 0.05 <= length <= 1.0:
                raise ValueError(f"{motion.path}: {side} {name} is {length:.4g} m with rig {rig.name!r} "
                                 f"(unit_m={rig.unit_m:g}); give the file's unit in a rig mapping JSON")


def load_bvh_body_motion(path: str | Path, rig: RigMap | str | Path | None = None,
                         skip_frames: int | None = None) -> BodyMotion:
    """Read a BVH file and map it to BodyMotion (see :func:`body_motion_from_bvh`)."""
    return body_motion_from_bvh(read_bvh(path), rig, skip_frames)
