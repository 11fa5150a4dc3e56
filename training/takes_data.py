"""Takes -> training arms: the user's own recordings (or ``armnet convert-bvh`` takes) as :class:`training.data.Arm`.

A training take has a torso sensor and, per arm, a hand and an upper-arm sensor (a training session trades one of
the four FASTRAK receivers for the upper-arm sensor, thesis 4.2). The true elbow comes from the upper-arm sensor
(2.4.3 step 2, :func:`armnet.arms.sensor_elbows`), after the offsets of the take's calibration (or one given here,
e.g. re-calibrated upper-arm offsets: the take itself stays raw). Sets are chosen by the thesis's set names through
:class:`armnet.take_sets.TakeCollection` (``B-rot-1,2``, ``all-both-1,2``); the same cleaning as mocap (4.3.2,
4.3.3) with its report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from armnet.arms import arm_context, canonical_hand, room_up, sensor_elbows
from armnet.ik import mirror_points
from armnet.take_sets import TakeCollection
from armnet.takes import Take, TakeError, open_take

from training import data
from training.data import Arm, CleanReport


def take_sides(take: Take) -> list[str]:
    """The arms a take can train: the header's ``extra["sides"]`` if given, else every side with a hand and an
    upper-arm sensor."""
    parts = set(take.stations.values())
    sides = take.header.get("extra", {}).get("sides")
    if sides:
        return [s for s in sides if f"{s}_hand" in parts and f"{s}_upper_arm" in parts]
    return [s for s in ("right", "left") if f"{s}_hand" in parts and f"{s}_upper_arm" in parts]


def arms_from_take(take: Take, sides=None, calibration=None, report: CleanReport | None = None) -> list[Arm]:
    """The arms of one take in its torso frame, left arms mirrored (2.5.3), cleaned (counts added to ``report``).

    ``calibration`` overrides the header's (e.g. ``armnet.body.calibrate_upper_arm_offsets``); raises
    :class:`TakeError` naming the take when it has no torso or no upper-arm sensor for a requested side."""
    cal = calibration if calibration is not None else take.calibration()
    by_part = set(cal.stations.values())
    sides = list(sides) if sides is not None else take_sides(take)
    if "torso" not in by_part:
        raise TakeError(f"{take.path}: no torso sensor")
    missing = sorted({f"{s}_{k}" for s in sides for k in ("hand", "upper_arm")} - by_part)
    if not sides or missing:
        raise TakeError(f"{take.path}: no sensor for {', '.join(missing) or 'a hand and its upper arm'} (training "
                        f"needs the true elbow from an upper-arm sensor: record with --parts ...,right_upper_arm)")
    from armnet.body import part_poses, torso_frame

    track = take.sensor_track([s for s in cal.stations if np.any(take.rows["station"] == s)])  # as body_frames
    raw = part_poses(track.stations, cal)
    t, parts = track.t, torso_frame(raw)
    up = room_up(raw["torso"])  # the context inputs a model may use (armnet.features): the room's up, other hand
    m = cal.measurements
    elbows = sensor_elbows(parts, m, sides)
    lab = take.labels
    arms = []
    for side in sides:
        hand = canonical_hand(parts, side)
        elbow = elbows[side] if side == "right" else mirror_points(elbows[side])
        labels = {"take": lab.name, "user": lab.user, "performer": lab.user, "task": lab.task, "run": lab.run,
                  "session": lab.session, "side": side, "source": "take"}
        names = ["up"] + (["other_hand"] if f"{'left' if side == 'right' else 'right'}_hand" in parts else [])
        arms.append(Arm(t - t[0], hand.pos, hand.rot, elbow, m.shoulder.copy(), m, labels,
                        arm_context(names, parts, side, up)))
    return data.cleaned(arms, report)


@dataclass
class TakeData:
    """The arms of a selection of takes and what the model's metadata says about them."""

    arms: list[Arm]
    takes: dict[str, int] = field(default_factory=dict)   # take name -> frames (all its arms, after cleaning)
    take_seconds: dict[str, float] = field(default_factory=dict)  # take name -> seconds of motion kept
    users: list[str] = field(default_factory=list)
    tasks: list[str] = field(default_factory=list)
    sessions: list[int] = field(default_factory=list)
    sets: list[str] = field(default_factory=list)
    cleaning: CleanReport = field(default_factory=CleanReport)

    @property
    def frames(self) -> int:
        return data.n_frames(self.arms)

    def summary(self, folder_name: str = "") -> dict:
        return {"source": "takes", "folder": folder_name, "sets": self.sets or ["every take"],
                "users": self.users, "tasks": self.tasks, "sessions": self.sessions,
                "takes": dict(sorted(self.takes.items())), "frames": self.frames,
                "seconds": round(sum(self.take_seconds.values()), 1),
                "arms": "right + mirrored left", "cleaning": self.cleaning.as_dict()}


def select_takes(folder, select=(), session: int | None = None) -> dict[str, Path]:
    """Take name -> path for the union of the thesis sets ``select`` (every take when empty) in ``folder``."""
    coll = TakeCollection(folder)
    if not len(coll):
        raise TakeError(f"{folder}: no takes (*.take folders)")
    if not select:
        return {n: p for n, p in coll.paths.items()
                if session is None or coll.labels[n].session == session}
    out: dict[str, Path] = {}
    for name in select:
        out.update(coll.select(name, session=session).paths)
    return out


def load_take_data(folder, select=(), session: int | None = None, calibration_for=None,
                   progress: bool = True) -> TakeData:
    """Every take of ``folder`` in the sets ``select`` (``["B-rot-1,2"]``; empty: every take) as cleaned arms.

    ``calibration_for(take)`` may return a calibration that replaces the take's own (None keeps it)."""
    paths = select_takes(folder, select, session)
    out = TakeData([], sets=list(select))
    for name in tqdm(sorted(paths), desc="reading takes", disable=not progress, leave=False):
        take = open_take(paths[name], on_corrupt="skip")
        cal = calibration_for(take) if calibration_for else None
        arms = arms_from_take(take, calibration=cal, report=out.cleaning)
        for i, a in enumerate(arms):
            a.labels["origin"] = len(out.arms) + i
        out.arms += arms
        out.takes[name] = int(sum(len(a) for a in arms))
        out.take_seconds[name] = max((float(a.t[-1] - a.t[0]) for a in arms), default=0.0)
    if not out.arms:
        raise TakeError(f"{folder}: no usable frames in {len(paths)} take(s)")
    labs = [a.labels for a in out.arms]
    out.users = sorted({str(lab["user"]) for lab in labs})
    out.tasks = sorted({str(lab["task"]) for lab in labs})
    out.sessions = sorted({int(lab["session"]) for lab in labs})
    return out


def split_arms(arms: list[Arm], share: float, rng: np.random.Generator, block_s: float = 1.0
               ) -> tuple[list[Arm], list[Arm]]:
    """(rest, held out): whole ``block_s`` blocks of every arm, about ``share`` of them, as contiguous pieces (so
    temporal features see real history), no frame in both."""
    rest, held = [], []
    for a in arms:
        block = np.floor((a.t - a.t[0]) / block_s).astype(int)
        n_blocks = int(block.max()) + 1
        chosen = rng.random(n_blocks) < share
        if n_blocks >= 2 and not chosen.any():
            chosen[rng.integers(n_blocks)] = True
        is_held = chosen[block]
        for mask, dest in ((~is_held, rest), (is_held, held)):
            idx = np.flatnonzero(mask)
            if len(idx) < 2:
                continue
            # contiguous runs of frames become separate arms
            cuts = np.flatnonzero(np.diff(idx) > 1) + 1
            for run in np.split(idx, cuts):
                if len(run) >= 2:
                    dest.append(a.subset(run))
    return rest, held
