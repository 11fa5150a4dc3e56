"""The thesis's experiments 1–3 (chapters 5–7) on any take collection with users, tasks, runs and sessions.

``python -m training experiments`` (hook in ``training/__main__.py``) or ``python -m training.experiments`` (all
flags, ``--help``). The runner reads a folder of takes (:class:`armnet.takes` / :class:`armnet.take_sets.
TakeCollection`); it can first make one from ``armnet.motion`` (procedural thesis tasks for the users of table A.1)
or from the mocap folder (performer styles as users, motion contents as tasks), both through virtual FASTRAK
sensors (``armnet.virtual_sensors``) with the true elbow from upper-arm sensors, as the thesis gathered it.

Sets are composed by user/task/session/run exactly as tables 5.2, 6.2, 7.1 and 7.2 do:

* Experiment 1 (5.2): one user's session-1 runs of ``rand``, ``rot`` and ``both`` (= rand + rot cut to one task's
  size); 10% of each set (whole one-second blocks) is held out for testing, the remaining 90% is split 90/10 into
  training and validation the same way. The network shapes of table 5.1 are trained first with the un-translated
  ``thesis-gathered`` specification (initial results, 5.3: yaw wraps), then the 2-layer shapes again with the
  translated ``thesis-pitch-yaw`` specification (re-training, 5.4).
* Experiment 2 (6.2): ``?-rot-1,2`` (90/10) per user and ``all-rot-1,2`` cut to one user's size, tested on every
  user's ``?-rot-3``; ``all-rand-1,2``, ``all-rot-1,2``, ``all-both-1,2`` (cut to one user's, one task's size) tested
  on ``?-rand-3`` and ``?-rot-3``. Training runs are every session-1 run but the last; the last is the test run.
* Experiment 3 (7.1, 7.2): scenarios 1a/1b (user-specific ``?-rot-1,2`` / ``?-rand-1,2``), 2a/2b (``all-rot-1,2``
  / ``all-rand-1,2``, existing users) and 3a/3b (the same networks on new users, who have no session-1 takes),
  tested on the same session's ``?-rot-3`` and on the other session's rot and highrot takes.

No pattern is shared between training, validation and test: splits are by whole one-second blocks or whole runs,
and :func:`check_disjoint` verifies it on (take, side, frame time) keys for every trained network.

Positional errors (4.1.3) are measured through the run-time path (:func:`training.evaluate.run_arm`:
``armnet.arms.solve_arm`` with and without the IK correction, ``armnet.metrics``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from armnet import armspec, metrics
from armnet import features as feats
from armnet.body import THESIS_USERS, Measurements
from armnet.poses import Poses
from armnet.takes import Take, TakeError, TakeLabels, open_take
from armnet.take_sets import TakeCollection

from training import appendix_c as C
from training import data, evaluate, pipeline
from training.data import Arm
from training import experiment_plots as plots
from training.train import plot_curves

GATHERED = ("thesis-gathered", 1)
TRANSLATED = ("thesis-pitch-yaw", 1)

# table 5.1 (experiment 1), table 5.4 (re-training), table 6.1 (experiment 2)
EXP1_SHAPES = [(8,), (16,), (24,), (32,), (4, 4), (8, 8), (12, 12), (16, 16), (20, 20), (24, 24)]
RETRAIN_SHAPES = [(8, 8), (12, 12), (16, 16), (20, 20), (24, 24)]
EXP2_SHAPES = [(8, 8), (16, 16), (24, 24)]
QUICK_EXP1_SHAPES = [(8,), (24,), (8, 8), (24, 24)]
QUICK_RETRAIN_SHAPES = [(8, 8), (24, 24)]
QUICK_EXP2_SHAPES = [(8, 8), (24, 24)]

TASK_LABEL = {"rand": "random", "rot": "rotation", "highrot": "high-rotation"}
STATIONS_NEEDED = ("torso", "right_hand", "left_hand", "right_upper_arm", "left_upper_arm")


def shape_name(hidden, n_in: int = 6, n_out: int = 2) -> str:
    """Thesis notation 4.1.4: ``6x8x8x2``; a one-layer net is ``6x8x2`` (appendix C's spelling)."""
    return "x".join(str(v) for v in (n_in, *hidden, n_out))


def parse_shape(text: str) -> tuple[int, ...]:
    """``6x8x8x2``, ``8x8`` or ``8`` -> hidden sizes ``(8, 8)``; zeros (``6x8x0x2``) mean no layer."""
    parts = [int(p) for p in text.lower().split("x") if p.strip()]
    if len(parts) >= 3 and parts[0] == 6 and parts[-1] == 2:
        parts = parts[1:-1]
    hidden = tuple(p for p in parts if p > 0)
    if not hidden:
        raise ValueError(f"network shape {text!r}: expected e.g. 6x8x8x2, 8x8 or 16")
    return hidden


# ================================================================================================ recordings
@dataclass
class Recording:
    """One take's usable arms (right arm and mirrored left arm, torso frame, cleaned) with its labels."""

    labels: TakeLabels
    arms: list[Arm]

    @property
    def name(self) -> str:
        return self.labels.name

    @property
    def user(self) -> str:
        return self.labels.user

    @property
    def task(self) -> str:
        return self.labels.task

    @property
    def run(self) -> int:
        return self.labels.run

    @property
    def session(self) -> int:
        return self.labels.session

    @property
    def n_frames(self) -> int:
        return data.n_frames(self.arms)


def arms_from_take(take: Take, sides=None) -> list[Arm]:
    """The arms of a take (needs its calibration, a torso sensor and, per arm, hand and upper-arm sensors): the hand
    in the torso frame and the true elbow from the upper-arm sensor (2.4.3 step 2), left arms mirrored (2.5.3),
    cleaned (4.3.2, 4.3.3), on the take's complete frames (the one rule: :meth:`armnet.takes.Take.body_frames`).
    ``sides`` default: the header's ``extra["sides"]``, else every side with both sensors."""
    from training.takes_data import arms_from_take as from_take

    return from_take(take, sides=sides)


def load_recordings(folder, progress: bool = True) -> list[Recording]:
    """Every take of a folder (``TakeCollection``) as a :class:`Recording`."""
    coll = TakeCollection(folder)
    if not len(coll):
        raise TakeError(f"{folder}: no takes")
    out = []
    for name in tqdm(sorted(coll.paths), desc="reading takes", disable=not progress, leave=False):
        take = open_take(coll.paths[name], on_corrupt="skip")
        arms = arms_from_take(take)
        if arms:
            out.append(Recording(coll.labels[name], arms))
    return out


# ============================================================================================ making takes
def _write_capture(path: Path, cap, labels: TakeLabels, extra: dict) -> Path:
    from armnet.commands.convert_bvh import write_take

    return write_take(path, cap, labels, extra)


def _seed(*parts) -> int:
    return zlib.crc32("/".join(map(str, parts)).encode())


def session_imperfections(rate_hz: float | None = None):
    """FASTRAK imperfections of ``armnet.virtual_sensors`` with the re-attachment error on and the measurement
    error off: the thesis re-attached the sensors and re-measured the offsets per session, but read the user's
    dimensions back from the file (7.3). The per-user measurement error is applied by the callers instead."""
    from armnet.virtual_sensors import Imperfections

    return Imperfections(measurement_error_m=0.0, rate_hz=rate_hz)


def measured(true: Measurements, user: str, sd_m: float = 0.005) -> Measurements:
    """A tape measure's reading of ``true`` for ``user``: one fixed error per user (the same in both sessions)."""
    e = np.random.default_rng(_seed("measure", user)).normal(0.0, sd_m, 3)
    return Measurements(true.shoulder_half_width_m + e[0], true.upper_arm_m + e[1], true.forearm_m + e[2])


def write_motion_take(folder, motion, labels: TakeLabels, *, sides=("right",), rate_hz: float | None = None,
                      measurements: Measurements | None = None, source: str = "") -> Path:
    """``motion`` through virtual sensors (torso, both hands, both upper arms) as ``folder/<name>.take``. The
    sensor attachment error is seeded by (user, session): one attachment per user per session."""
    from armnet.virtual_sensors import measurements_from_motion, sensor_track

    meas = measurements or measured(measurements_from_motion(motion), labels.user)
    cap = sensor_track(motion, imperfections=session_imperfections(rate_hz),
                       seed=_seed("session", labels.user, labels.session), parts=STATIONS_NEEDED,
                       measurements=meas)
    path = Path(folder) / f"{labels.name}.take"
    path.parent.mkdir(parents=True, exist_ok=True)
    return _write_capture(path, cap, labels, {"sides": list(sides), "source": source})


def thesis_plan(original=tuple("ABCDEF"), new=tuple("GHIJKLMN")) -> list[TakeLabels]:
    """The takes the thesis gathered (4.2.3): session 1, users A–F, rand and rot three times each; session 2, the
    same users once more (rand-4, rot-4) plus highrot-1, and new users G–N rand-1, rot-1, highrot-1."""
    plan = [TakeLabels(u, task, r, 1) for u in original for task in ("rand", "rot") for r in (1, 2, 3)]
    plan += [TakeLabels(u, task, 4, 2) for u in original for task in ("rand", "rot")]
    plan += [TakeLabels(u, "highrot", 1, 2) for u in original]
    plan += [TakeLabels(u, task, 1, 2) for u in new for task in ("rand", "rot", "highrot")]
    return plan


def make_procedural_takes(folder, *, original=tuple("ABCDEF"), new=tuple("GHIJKLMN"), duration_s: float | None = 30.0,
                          rate_hz: float | None = None, progress: bool = True) -> Path:
    """Procedural takes (``armnet.motion.task_motion``, users of table A.1) following :func:`thesis_plan`; right
    arm only, as the thesis. Existing takes are kept (a take is never overwritten)."""
    from armnet.motion import task_motion
    from training.procedural import take_seed

    folder = Path(folder)
    for lab in tqdm(thesis_plan(original, new), desc="procedural takes", disable=not progress, leave=False):
        path = folder / f"{lab.name}.take"
        if path.exists():
            continue
        motion = task_motion(lab.task, THESIS_USERS[lab.user], seed=take_seed(lab.user, lab.task, lab.run),
                             duration_s=duration_s, rate_hz=60.0)
        write_motion_take(folder, motion, lab, sides=("right",), rate_hz=rate_hz,
                          measurements=measured(THESIS_USERS[lab.user], lab.user), source="armnet.motion")
    return folder


# mocap: motion contents as the thesis's task roles, with the arms that do the work
MOCAP_TASKS = {
    "raise-up-both-hands": ("rand", ("right", "left")),   # the broad sweep, rest to overhead: the random task's role
    "wave-right-hand": ("rot", ("right",)),               # the structured task
    "wave-both-hands": ("highrot", ("right", "left")),    # a variation of the structured task, both arms raised
}
MOCAP_ORIGINAL = ("active", "elderly", "exhausted")   # one actor (bandai2A): the "original participants"
MOCAP_NEW = ("masculine", "normal")                    # another actor (bandai2B): the "new participants"


def mocap_plan(take_number: int, task: str, style: str) -> TakeLabels | None:
    """Labels for Bandai dataset-2 take (group) ``take_number`` of a task role and style, thesis-style (4.2.3): original
    styles' takes 1–3 are session 1 runs 1–3, take 4 is session 2 run 4 (highrot: take 1 is session 2 run 1); new
    styles' take 1 is session 2 run 1. Other takes are not used."""
    if style in MOCAP_ORIGINAL:
        if task == "highrot":
            return TakeLabels(style, task, 1, 2) if take_number == 1 else None
        if take_number <= 3:
            return TakeLabels(style, task, take_number, 1)
        return TakeLabels(style, task, 4, 2) if take_number == 4 else None
    if style in MOCAP_NEW and take_number == 1:
        return TakeLabels(style, task, 1, 2)
    return None


def concat_motions(motions: list):
    """Clips of one performer one after another as one motion (one run of a task made of several repetitions);
    each clip keeps its own frame spacing, the next starts one frame after the last."""
    from armnet.poses import BodyMotion

    if len(motions) == 1:
        return motions[0]
    ts, t0 = [], 0.0
    for m in motions:
        dt = float(np.median(np.diff(m.t))) if len(m.t) > 1 else 1 / 30
        ts.append(m.t - m.t[0] + t0)
        t0 = ts[-1][-1] + dt
    cat = lambda xs: np.concatenate(xs)  # noqa: E731
    poses = lambda ps: Poses(cat([p.pos for p in ps]), cat([p.rot for p in ps]))  # noqa: E731
    sides = motions[0].shoulder.keys()
    return BodyMotion(cat(ts), poses([m.torso for m in motions]), poses([m.head for m in motions]),
                      {s: cat([m.shoulder[s] for m in motions]) for s in sides},
                      {s: cat([m.elbow[s] for m in motions]) for s in sides},
                      {s: cat([m.wrist[s] for m in motions]) for s in sides},
                      {s: poses([m.hand[s] for m in motions]) for s in sides},
                      dict(motions[0].meta, clips=[str(m.meta.get("path", "")) for m in motions]))


def make_mocap_takes(mocap_root, folder, *, rate_hz: float | None = 30.0, takes_per_run: int = 2,
                     progress: bool = True) -> Path:
    """Takes from the Bandai dataset-2 BVH files under ``mocap_root`` following :func:`mocap_plan`. The files of
    one style and content, in take order, are grouped ``takes_per_run`` at a time into one run (the clips are a few
    seconds each; the thesis's runs were a minute): group ``k`` plays the role of take number ``k``."""
    from armnet.mocap import load_bvh_body_motion, mocap_files

    folder = Path(folder)
    groups: dict[tuple, list] = {}
    for f in mocap_files(mocap_root):
        lab = f.labels
        if lab.source == "bandai" and lab.content in MOCAP_TASKS:
            groups.setdefault((lab.style, lab.content), []).append(f)
    todo = []
    for (style, content), files in sorted(groups.items()):
        files = sorted(files, key=lambda f: f.labels.take)
        task, sides = MOCAP_TASKS[content]
        for k in range(len(files) // takes_per_run):
            chunk = files[k * takes_per_run:(k + 1) * takes_per_run]
            tl = mocap_plan(k + 1, task, style)
            if tl is not None:
                todo.append((chunk, replace(tl, notes="from " + " ".join(f.path.name for f in chunk)), sides))
    if not todo:
        raise TakeError(f"{mocap_root}: no Bandai dataset-2 files of {', '.join(MOCAP_TASKS)}")
    for chunk, tl, sides in tqdm(todo, desc="mocap takes", disable=not progress, leave=False):
        if (folder / f"{tl.name}.take").exists():
            continue
        motion = concat_motions([load_bvh_body_motion(f.path) for f in chunk])
        write_motion_take(folder, motion, tl, sides=sides, rate_hz=rate_hz,
                          source="mocap " + " ".join(f.path.name for f in chunk))
    return folder


# ============================================================================================ composition
@dataclass
class DataSet:
    """A composed set: its thesis name, its arms and the takes they come from."""

    name: str
    arms: list[Arm]
    takes: list[str]

    @property
    def n(self) -> int:
        return data.n_frames(self.arms)


class Collection:
    """Recordings indexed by user, task, run and session."""

    def __init__(self, recordings: list[Recording]):
        self.recordings = sorted(recordings, key=lambda r: (r.session, r.user, r.task, r.run))

    def find(self, users=None, tasks=None, runs=None, session=None) -> list[Recording]:
        return [r for r in self.recordings
                if (users is None or r.user in users) and (tasks is None or r.task in tasks)
                and (runs is None or r.run in runs) and (session is None or r.session == session)]

    def users(self, session=None, task=None) -> list[str]:
        return sorted({r.user for r in self.find(tasks=None if task is None else (task,), session=session)})

    def runs(self, user, task, session) -> list[int]:
        return sorted({r.run for r in self.find((user,), (task,), session=session)})

    @property
    def sessions(self) -> list[int]:
        return sorted({r.session for r in self.recordings})

    @property
    def training_session(self) -> int:
        return self.sessions[0]

    def original_users(self) -> list[str]:
        """Users with takes in the first session (the thesis's A–F)."""
        return self.users(session=self.training_session)

    def new_users(self) -> list[str]:
        """Users with no takes in the first session (the thesis's G–N)."""
        first = set(self.original_users())
        return sorted({r.user for r in self.recordings} - first)

    def summary(self) -> dict:
        out: dict = {}
        for r in self.recordings:
            k = f"session {r.session}"
            out.setdefault(k, {}).setdefault(r.user, []).append(f"{r.task}-{r.run}")
        return out


def set_name(users, tasks, runs, all_users) -> str:
    """Thesis set name (4.2.3): ``B-rot-1,2``, ``all-rand-1,2``, ``A-both-1,2,3``."""
    users, tasks = sorted(set(users)), sorted(set(tasks))
    u = "all" if len(users) > 1 and set(users) == set(all_users) else ",".join(users)
    t = "both" if set(tasks) == {"rand", "rot"} else ",".join(tasks)
    return f"{u}-{t}-{','.join(str(r) for r in sorted(set(runs)))}"


def compose(coll: Collection, users, tasks, runs, session, rng: np.random.Generator, all_users=None,
            cut: bool = True) -> DataSet:
    """The arms of every take of ``users`` x ``tasks`` x ``runs`` in ``session``; a set of several users or tasks is
    cut to the average single-user, single-task size (``training.data.cut_to``, contiguous stretches)."""
    recs = coll.find(users, tasks, runs, session)
    if not recs:
        raise TakeError(f"no takes for users {list(users)}, tasks {list(tasks)}, runs {runs}, session {session}")
    arms = [a for r in recs for a in r.arms]
    n_groups = len({r.user for r in recs}) * len({r.task for r in recs})
    if cut and n_groups > 1:
        arms = data.cut_to(arms, int(round(data.n_frames(arms) / n_groups)), rng)
    name = set_name({r.user for r in recs}, {r.task for r in recs}, {r.run for r in recs},
                    all_users if all_users is not None else coll.original_users())
    return DataSet(name, arms, sorted(r.name for r in recs))


def split_blocks(arms: list[Arm], share: float, rng: np.random.Generator, block_s: float = 1.0
                 ) -> tuple[list[Arm], list[Arm]]:
    """``(rest, held)``: ``share`` of all the set's one-second blocks (each block one arm's frames within one second,
    at least one block) drawn at random and held out, the rest kept. Frames keep their times, so a second split of
    ``rest`` uses the same blocks (thesis 5.2: 10% testing, then 10% of the rest for validation)."""
    blocks = [np.floor(a.t / block_s).astype(np.int64) for a in arms]
    pool = [(i, b) for i, blk in enumerate(blocks) for b in np.unique(blk)]
    if not pool:
        return list(arms), []
    k = min(max(int(round(share * len(pool))), 1), len(pool) - 1) if len(pool) > 1 else 0
    chosen = {pool[j] for j in rng.choice(len(pool), size=k, replace=False)}
    if k and not any((blocks[i] == b).sum() > 1 for i, b in chosen):
        # only one-frame remnants (the end of a take) were drawn: hold out the largest block instead
        chosen = {max(pool, key=lambda ib: (blocks[ib[0]] == ib[1]).sum())}
    rest, held = [], []
    for i, (a, blk) in enumerate(zip(arms, blocks)):
        is_held = np.isin(blk, [b for (j, b) in chosen if j == i])
        if (~is_held).sum() > 1:
            rest.append(a.subset(~is_held))
        if is_held.sum() > 1:
            held.append(a.subset(is_held))
    return rest, held


def pattern_keys(arms: list[Arm]) -> set[tuple]:
    """(take, side, frame time in µs) of every pattern: what two sets must not share."""
    return {(a.labels.get("take"), a.labels.get("side"), int(round(t * 1e6))) for a in arms for t in a.t}


def check_disjoint(**sets: list[Arm]) -> None:
    """Raise if any two of the named sets of arms share a pattern (same take, side and frame)."""
    keys = {k: pattern_keys(v) for k, v in sets.items()}
    names = list(keys)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            shared = keys[a] & keys[b]
            if shared:
                raise AssertionError(f"{a} and {b} share {len(shared)} patterns, e.g. {sorted(shared)[0]}")


# ============================================================================================ training
@dataclass
class Options:
    """How much to run. ``quick`` = the scaled-down subset (see docs/experiments.md)."""

    exp1_shapes: list = field(default_factory=lambda: list(EXP1_SHAPES))
    retrain_shapes: list = field(default_factory=lambda: list(RETRAIN_SHAPES))
    exp2_shapes: list = field(default_factory=lambda: list(EXP2_SHAPES))
    exp3_shape: tuple | None = None
    epochs: int = 200
    patience: int = 25
    lr: float | None = None
    batch_size: int | None = None
    experiments: tuple = (1, 2, 3)
    exp1_user: str | None = None
    example_user: str | None = None
    example_new_user: str | None = None
    seed: int = 0
    threads: int | None = 1
    restarts: int = 2
    progress: bool = True
    plots: bool = True

    @classmethod
    def quick(cls, **kw) -> "Options":
        base = dict(exp1_shapes=list(QUICK_EXP1_SHAPES), retrain_shapes=list(QUICK_RETRAIN_SHAPES),
                    exp2_shapes=list(QUICK_EXP2_SHAPES), epochs=100, patience=20, lr=0.1)
        base.update(kw)
        return cls(**base)


@dataclass
class Trained:
    """A trained network and what it was trained on."""

    key: str
    shape: str
    spec: tuple
    train_set: str
    net: torch.nn.Module
    kind: pipeline.Kind
    history: object
    summary: dict


class TorchPredictor:
    """An :class:`armnet.arms.Predictor` around a PyTorch network of a ``pipeline.Kind`` (per-frame layouts):
    inputs through ``armnet.features.encode``, outputs decoded by the kind's arm specification."""

    temporal = False

    def __init__(self, net: torch.nn.Module, kind: pipeline.Kind, name: str = "torch"):
        self.net, self.kind, self.name = net.eval(), kind, name
        self.spec = armspec.get_spec(*kind.spec)

    def reset(self) -> None:
        pass

    def outputs(self, hand_pos, hand_rot, measurements, t=None) -> np.ndarray:
        x = feats.encode(*self.kind.layout, hand_pos, hand_rot, measurements, t)
        with torch.no_grad():
            return self.net(torch.from_numpy(np.ascontiguousarray(x, np.float32))).numpy().astype(float)

    def predict_elbow(self, hand_pos, hand_rot, measurements, *, stream: str = "right", t=None) -> np.ndarray:
        hand_pos = np.asarray(hand_pos, float).reshape(-1, 3)
        y = self.outputs(hand_pos, hand_rot, measurements, t)
        return np.asarray(self.spec.decode(y, hand_pos, measurements), float)


class torch_threads:
    """Context: torch uses ``n`` threads, even where ``training.train.set_seed`` asks for 2.

    The thesis networks are tiny (at most 6x32x2, batches of 16): on a busy 2-core machine two intra-op threads
    make each step ~40x slower than one (measured 118 ms vs 3 ms per step), so the runner trains with one thread
    by default. (Asked of training/train.py: a ``threads`` setting in ``TrainConfig``; until then this wrapper.)"""

    def __init__(self, n: int | None):
        self.n = n

    def __enter__(self):
        if self.n:
            self._orig = torch.set_num_threads
            self._orig(self.n)
            n = self.n
            torch.set_num_threads = lambda k, _o=self._orig: _o(min(int(k), n))  # noqa: E731
        return self

    def __exit__(self, *exc):
        if self.n:
            torch.set_num_threads = self._orig
        return False


class Runner:
    """Runs the experiments on one collection, collecting results, tables and plots under ``out``."""

    def __init__(self, coll: Collection, out, opts: Options, label: str = ""):
        self.coll, self.out, self.opts, self.label = coll, Path(out), opts, label
        self.rng = np.random.default_rng(opts.seed)
        self.results: list[dict] = []   # one row per (network, test set)
        self.tables: list[C.Table] = []
        self.trained: dict[str, Trained] = {}
        self.notes: list[str] = []
        self.bar = None

    # ---------------------------------------------------------------------------------------- basics
    def kind(self, hidden, spec) -> pipeline.Kind:
        cfg = {"max_epochs": self.opts.epochs, "patience": self.opts.patience}
        if self.opts.lr:
            cfg["lr"] = self.opts.lr
        if self.opts.batch_size:
            cfg["batch_size"] = self.opts.batch_size
        return replace(pipeline.get_kind("thesis", tuple(hidden), **cfg), spec=tuple(spec))

    def train(self, key: str, hidden, spec, train_set: DataSet, val: list[Arm], train: list[Arm],
              test: list[Arm] | None = None) -> Trained:
        """Train one network on ``train`` with validation ``val`` (after checking no pattern is shared)."""
        if key in self.trained:
            return self.trained[key]
        check_disjoint(training=train, validation=val, **({"testing": test} if test else {}))
        kind = self.kind(hidden, spec)
        # a sigmoid MLP sometimes settles on a plateau or saturates (5.3: "it seems equally likely it could settle
        # on a higher one"): when the lowest validation error explains less than 3/4 of the targets' variance,
        # train again from other initial weights with half the learning rate (up to ``restarts`` times) and keep
        # the lowest validation error
        s = armspec.get_spec(*kind.spec)
        y_val = data.patterns(val, kind.layout, s).y
        baseline = float(0.5 * ((y_val - y_val.mean(0)) ** 2).sum(1).mean())
        best = None
        for attempt in range(1 + max(self.opts.restarts, 0)):
            seed = self.opts.seed + _seed(key, attempt) % 10_000
            k = kind if attempt == 0 else replace(kind, config=replace(kind.config, lr=kind.config.lr / 2**attempt))
            with torch_threads(self.opts.threads):
                net, hist, summary = pipeline.train_kind(k, train, val_arms=val, seed=seed, desc=key[:40],
                                                         progress=self.opts.progress)
            if best is None or hist.best_val < best[1].best_val:
                best = (net, hist, summary)
            if best[1].best_val < 0.25 * baseline:
                break
        net, hist, summary = best
        summary = dict(summary, attempts=attempt + 1, val_baseline=baseline)
        t = Trained(key, shape_name(hidden), tuple(spec), train_set.name, net, kind, hist, summary)
        self.trained[key] = t
        if self.bar is not None:
            self.bar.update(1)
        return t

    def split_train(self, key, hidden, spec, ds: DataSet, test=None) -> Trained:
        """The thesis's 90/10 training/validation split of ``ds`` (one-second blocks), then train."""
        rng = np.random.default_rng(self.opts.seed + _seed("split", ds.name, *(ds.takes)) % 10_000)
        train, val = split_blocks(ds.arms, 0.1, rng)
        return self.train(key, hidden, spec, ds, val, train, test)

    def evaluate(self, t: Trained, test_name: str, arms: list[Arm], experiment: str, **extra) -> dict:
        """Positional error of ``t`` on ``arms`` (4.1.3), without and with IK; a results row."""
        pred = TorchPredictor(t.net, t.kind, t.key)
        res = evaluate.run(pred, arms)
        no_ik = np.concatenate([r.dist_no_ik for r in res]) if res else np.zeros(0)
        ik = np.concatenate([r.dist_ik for r in res]) if res else np.zeros(0)
        row = {"experiment": experiment, "net": t.key, "shape": t.shape, "spec": "/v".join(map(str, t.spec)),
               "train_set": t.train_set, "test_set": test_name, "n": int(len(ik)),
               "no_ik": metrics.error_summary(no_ik), "ik": metrics.error_summary(ik),
               "no_ik_m": float(no_ik.mean()) if len(no_ik) else None, "ik_m": float(ik.mean()) if len(ik) else None,
               "best_val": t.history.best_val, "best_epoch": t.history.best_epoch, "epochs": len(t.history.val),
               "train_patterns": t.summary["train_patterns"], "val_patterns": t.summary["val_patterns"]}
        row.update(extra)
        self.results.append(row)
        return row

    def plot_example(self, t: Trained, arms: list[Arm], test_name: str, stem: str, title: str) -> None:
        """The thesis's figures for one network on one test set: pitch/yaw vs target, positional error, curves."""
        if not self.opts.plots or not arms:
            return
        pdir = self.out / "plots"
        pred = TorchPredictor(t.net, t.kind, t.key)
        spec = armspec.get_spec(*t.spec)
        outs, targs, d0, d1 = [], [], [], []
        for a in arms:
            outs.append(pred.outputs(a.hand_pos, a.hand_rot, a.measurements, a.t))
            targs.append(spec.encode(a.elbow, a.hand_pos, a.measurements))
            r = evaluate.run_arm(pred, a)
            d0.append(r.dist_no_ik)
            d1.append(r.dist_ik)
        what = f"\n{t.shape} ({t.spec[0]}) trained on {t.train_set}, tested on {test_name}"
        plots.plot_pitch_yaw(np.concatenate(outs), np.concatenate(targs), pdir / f"{stem}_pitch_yaw.png",
                             f"{title}: pitch and yaw, {what}")
        plots.plot_positional_error(np.concatenate(d0), np.concatenate(d1), pdir / f"{stem}_positional_error.png",
                                    f"{title}: positional error, {what}")
        plot_curves(t.history, pdir / f"{stem}_training.png", f"{title}: {t.shape} on {t.train_set}",
                    "error per pattern (SSE/2 = thesis MSE)")

    def test_runs(self, user: str, task: str) -> tuple[list[int], int | None]:
        """Training runs (all session-1 runs but the last) and the test run (the last) of a user's task."""
        runs = self.coll.runs(user, task, self.coll.training_session)
        if len(runs) < 2:
            return runs, None
        return runs[:-1], runs[-1]

    # ------------------------------------------------------------------------------------ experiment 1
    def experiment1(self) -> None:
        coll, s1 = self.coll, self.coll.training_session
        users = coll.original_users()
        user = self.opts.exp1_user or users[0]
        task_sets = [(t,) for t in ("rand", "rot") if coll.find((user,), (t,), session=s1)]
        if len(task_sets) == 2:
            task_sets.append(("rand", "rot"))
        if not task_sets:
            self.notes.append(f"experiment 1: user {user} has no rand or rot takes in session {s1}; skipped")
            return
        sets = []
        for tasks in task_sets:
            ds = compose(coll, (user,), tasks, None, s1, np.random.default_rng(_seed("exp1", user, *tasks)))
            rng = np.random.default_rng(self.opts.seed + _seed("exp1-split", ds.name) % 10_000)
            rest, test = split_blocks(ds.arms, 0.1, rng)
            train, val = split_blocks(rest, 0.1, rng)
            sets.append((ds, train, val, test))
        set_names = [ds.name for ds, *_ in sets]
        dist_rows = []
        for spec, shapes, tag, unit in ((GATHERED, self.opts.exp1_shapes, "initial", "MSE"),
                                        (TRANSLATED, self.opts.retrain_shapes, "retrained", "RMS")):
            best = {}
            for hidden in shapes:
                for ds, train, val, test in sets:
                    t = self.train(f"exp1/{tag}/{shape_name(hidden)}/{ds.name}", hidden, spec, ds, val, train, test)
                    v = t.history.best_val
                    best[(t.shape, ds.name)] = v if unit == "MSE" else math.sqrt(v)
                    row = self.evaluate(t, f"{ds.name} (10% test)", test, "1", stage=tag, set=ds.name)
                    dist_rows.append({"net": f"{t.shape} {spec[0]} ({ds.name}, 90%)", "test_set": row["test_set"],
                                      "n": row["n"], "no_ik": row["no_ik"], "ik": row["ik"]})
            key = "c11_summary" if tag == "initial" else "c12_summary"
            title = ("Experiment 1 Summary (C.1.1, table 5.3): initial results, un-translated thesis-gathered spec"
                     if tag == "initial" else
                     "Experiment 1 Re-training Summary (C.1.2, table 5.4): translated thesis-pitch-yaw spec")
            tab = C.exp1_summary(key, title, [shape_name(h) for h in shapes], set_names, best, unit)
            tab.note = self._wrap_note(sets, spec)
            self.tables.append(tab)
            # figures 5.1-5.3 / 5.7-5.8: the largest network on the set whose gathered yaw wraps most often
            big = max(shapes, key=lambda h: (len(h), sum(h)))
            ds, train, val, test = max(sets, key=lambda st: self._wraps([st], GATHERED)[0])
            t = self.trained[f"exp1/{tag}/{shape_name(big)}/{ds.name}"]
            self.plot_example(t, test, f"{ds.name} (10% test)", f"exp1_{tag}_{shape_name(big)}_{ds.name}",
                              f"Experiment 1 {tag}")
        self.tables.append(C.distribution_table("c1_errors", "Experiment 1: elbow error on the 10% test part "
                                                "(cm; 4.1.3)", dist_rows))

    @staticmethod
    def _wraps(sets, spec) -> tuple[int, int]:
        """(frames where the target yaw jumps by more than half its range, frames) over the sets' arms."""
        s = armspec.get_spec(*spec)
        jumps = frames = 0
        for ds, *_ in sets:
            for a in ds.arms:
                y = s.encode(a.elbow, a.hand_pos, a.measurements)[:, 1]
                jumps += int((np.abs(np.diff(y)) > 0.5).sum())
                frames += len(y)
        return jumps, frames

    def _wrap_note(self, sets, spec) -> str:
        """How often the target yaw wraps (jumps by more than half its range between consecutive frames)."""
        jumps, frames = self._wraps(sets, spec)
        return (f"{spec[0]} targets: the yaw wraps between 0 and 1 at {jumps} of {frames} frames of these sets "
                f"(sets: {', '.join(ds.name + ' = ' + ' '.join(ds.takes) for ds, *_ in sets)}).")

    # ------------------------------------------------------------------------------------ experiment 2
    def experiment2(self) -> None:
        coll, s1 = self.coll, self.coll.training_session
        users = [u for u in coll.original_users() if self.test_runs(u, "rot")[1] is not None]
        if not users:
            self.notes.append("experiment 2: no user has two or more session-1 rot runs; skipped")
            return
        rng = lambda *k: np.random.default_rng(_seed(*k))  # noqa: E731
        test_sets = {}
        for task in ("rand", "rot"):
            for u in coll.original_users():
                train_runs, test_run = self.test_runs(u, task)
                if test_run is not None:
                    test_sets[(u, task)] = compose(coll, (u,), (task,), (test_run,), s1, rng("t", u, task))
        train_runs = {u: self.test_runs(u, "rot")[0] for u in users}
        all_runs = sorted({r for rs in train_runs.values() for r in rs})
        for hidden in self.opts.exp2_shapes:
            sname = shape_name(hidden)
            # 6.3 user-specific vs user-independent (rotation task)
            rows = []
            nets = [(u, compose(coll, (u,), ("rot",), train_runs[u], s1, rng("rot", u))) for u in users]
            nets.append(("All", compose(coll, users, ("rot",), all_runs, s1, rng("all-rot"), all_users=users)))
            for who, ds in nets:
                t = self.split_train(f"exp2/{sname}/{ds.name}", hidden, TRANSLATED, ds)
                for u in users:
                    test = test_sets.get((u, "rot"))
                    if test is None:
                        continue
                    check_disjoint(training=ds.arms, testing=test.arms)
                    r = self.evaluate(t, test.name, test.arms, "2-user", trained_on=who, test_user=u, test_task="rot")
                    rows.append({"trained_on": who, "train_set": ds.name, "test_set": test.name, "test_user": u,
                                 "no_ik": r["no_ik_m"], "ik": r["ik_m"]})
            self.tables += [C.user_results(sname, rows), C.user_summary(sname, rows)]
            # 6.4 task-specific vs task-independent (all users)
            rows = []
            for who, tasks in (("Random", ("rand",)), ("Rotation", ("rot",)), ("Both", ("rand", "rot"))):
                if not all(coll.find(users, (tk,), session=s1) for tk in tasks):
                    continue
                ds = compose(coll, users, tasks, all_runs, s1, rng("all", *tasks), all_users=users)
                t = self.split_train(f"exp2/{sname}/{ds.name}", hidden, TRANSLATED, ds)
                for task in ("rand", "rot"):
                    for u in users:
                        test = test_sets.get((u, task))
                        if test is None:
                            continue
                        r = self.evaluate(t, test.name, test.arms, "2-task", trained_on=who, test_user=u,
                                          test_task=task)
                        rows.append({"trained_on": who, "train_set": ds.name, "test_set": test.name,
                                     "test_task": task, "no_ik": r["no_ik_m"], "ik": r["ik_m"]})
            if rows:
                self.tables += [C.task_results(sname, rows),
                                C.task_summary(sname, rows, [("rand", "random"), ("rot", "rotation")])]
        # figures 6.1-6.8 for the example user, smallest shape
        ex = self.opts.example_user or (users[1] if len(users) > 1 else users[0])
        sname = shape_name(self.opts.exp2_shapes[0])
        test = test_sets.get((ex, "rot"))
        if test is not None:
            for key, stem, title in ((f"{ex}-rot-", "user_specific", "User-specific"),
                                     ("all-rot-", "user_independent", "User-independent"),
                                     ("all-rand-", "task_independent", "Task-independent")):
                t = next((v for k, v in self.trained.items() if k.startswith(f"exp2/{sname}/{key}")), None)
                if t is not None:
                    self.plot_example(t, test.arms, test.name, f"exp2_{stem}_{sname}_{test.name}", title)
        self._exp2_users, self._exp2_test_sets, self._exp2_train_runs = users, test_sets, train_runs

    def best_exp2_shape(self) -> tuple:
        """The structure for experiment 3: ``exp3_shape``, else the lowest mean with-IK error of the
        user-independent rotation network in experiment 2 (the thesis chose 6x8x8x2 as marginally as good)."""
        if self.opts.exp3_shape:
            return tuple(self.opts.exp3_shape)
        scores = {}
        for r in self.results:
            if r["experiment"] == "2-user" and r.get("trained_on") == "All" and r["ik_m"] is not None:
                scores.setdefault(r["shape"], []).append(r["ik_m"])
        if not scores:
            return tuple(self.opts.exp2_shapes[0])
        best = min(scores, key=lambda s: np.mean(scores[s]))
        return parse_shape(best)

    # ------------------------------------------------------------------------------------ experiment 3
    def experiment3(self) -> None:
        coll, s1 = self.coll, self.coll.training_session
        if not hasattr(self, "_exp2_users"):
            self.experiment2_sets_only()
        users, test_sets = self._exp2_users, self._exp2_test_sets
        if not users:
            self.notes.append("experiment 3: no original users; skipped")
            return
        later = [s for s in coll.sessions if s != s1]
        hidden = self.best_exp2_shape()
        sname = shape_name(hidden)
        rng = lambda *k: np.random.default_rng(_seed(*k))  # noqa: E731
        all_runs = sorted({r for rs in self._exp2_train_runs.values() for r in rs})

        def diff_tests(u):
            out = []
            for task in ("rot", "highrot"):
                for rec in coll.find((u,), (task,), session=None):
                    if rec.session in later:
                        out.append((task, DataSet(rec.name, rec.arms, [rec.name])))
            return out

        nets = {}
        for u in users:
            ds = compose(coll, (u,), ("rot",), self._exp2_train_runs[u], s1, rng("rot", u))
            nets[("1a", u)] = self.split_train(f"exp2/{sname}/{ds.name}", hidden, TRANSLATED, ds)
            rruns = self.test_runs(u, "rand")[0]
            if rruns:
                ds = compose(coll, (u,), ("rand",), rruns, s1, rng("rand", u))
                nets[("1b", u)] = self.split_train(f"exp3/{sname}/{ds.name}", hidden, TRANSLATED, ds)
        for sc, tasks in (("a", ("rot",)), ("b", ("rand",))):
            if coll.find(users, tasks, session=s1):
                ds = compose(coll, users, tasks, all_runs, s1, rng("all", *tasks), all_users=users)
                nets[("2" + sc, None)] = nets[("3" + sc, None)] = self.split_train(
                    f"exp2/{sname}/{ds.name}", hidden, TRANSLATED, ds)

        summary: dict[str, dict] = {}
        titles = {"1a": "1a: User-Specific, Task-Specific (existing user)",
                  "1b": "1b: User-Specific, Task-Independent (existing user)",
                  "2a": "2a: User-Independent, Task-Specific (existing user)",
                  "2b": "2b: User-Independent, Task-Independent (existing user)",
                  "3a": "3a: User-Independent, Task-Specific (new user)",
                  "3b": "3b: User-Independent, Task-Independent (new user)"}
        dist_rows = []
        for sc in ("1a", "1b", "2a", "2b", "3a", "3b"):
            test_users = coll.new_users() if sc.startswith("3") else users
            rows, acc = [], {"same_rot": [], "diff_rot": [], "diff_highrot": []}
            for u in test_users:
                t = nets.get((sc, u)) or nets.get((sc, None))
                if t is None:
                    continue
                same = test_sets.get((u, "rot")) if not sc.startswith("3") else None
                r_same = self.evaluate(t, same.name, same.arms, "3", scenario=sc, test_user=u, session="same") \
                    if same is not None else None
                if r_same:
                    acc["same_rot"].append((r_same["no_ik_m"], r_same["ik_m"]))
                    dist_rows.append({"net": f"{sc} {t.train_set}", "test_set": same.name, "n": r_same["n"],
                                      "no_ik": r_same["no_ik"], "ik": r_same["ik"]})
                diffs = diff_tests(u)
                first = True
                for task, test in diffs or [(None, None)]:
                    row = {"train_set": t.train_set}
                    if first and r_same:
                        row.update(same=same.name, same_no_ik=r_same["no_ik_m"], same_ik=r_same["ik_m"])
                    first = False
                    if test is not None:
                        r = self.evaluate(t, test.name, test.arms, "3", scenario=sc, test_user=u, session="different",
                                          test_task=task)
                        row.update(diff=test.name, diff_no_ik=r["no_ik_m"], diff_ik=r["ik_m"])
                        acc[f"diff_{task}"].append((r["no_ik_m"], r["ik_m"]))
                        dist_rows.append({"net": f"{sc} {t.train_set}", "test_set": test.name, "n": r["n"],
                                          "no_ik": r["no_ik"], "ik": r["ik"]})
                    if len(row) > 1:
                        rows.append(row)
            if rows:
                self.tables.append(C.scenario_table(sc, f"{titles[sc]} — {sname}", rows))
                summary[sc] = {k: (C._mean(a for a, _ in v), C._mean(b for _, b in v)) for k, v in acc.items()}
        if summary:
            tab = C.scenario_summary(summary)
            tab.title += f" — {sname}"
            self.tables.append(tab)
            self.tables.append(C.distribution_table("c3_errors", f"Experiment 3: elbow error distribution (cm) — "
                                                    f"{sname}", dist_rows))
        # figures 7.1-7.4: scenarios 3a and 3b on the example new user's rotation take
        new = [u for u in coll.new_users() if any(task == "rot" for task, _ in diff_tests(u))]
        ex = self.opts.example_new_user or (new[1] if len(new) > 1 else (new[0] if new else None))
        if ex:
            rot = [test for task, test in diff_tests(ex) if task == "rot"]
            for sc in ("3a", "3b"):
                t = nets.get((sc, None))
                if t is not None and rot:
                    self.plot_example(t, rot[0].arms, rot[0].name, f"exp3_{sc}_{sname}_{rot[0].name}",
                                      f"Scenario {sc}")

    def experiment2_sets_only(self) -> None:
        """Experiment 3 without experiment 2: the same test sets and training runs, no experiment-2 tables."""
        coll, s1 = self.coll, self.coll.training_session
        users = [u for u in coll.original_users() if self.test_runs(u, "rot")[1] is not None]
        test_sets = {}
        for task in ("rand", "rot"):
            for u in coll.original_users():
                _, test_run = self.test_runs(u, task)
                if test_run is not None:
                    test_sets[(u, task)] = compose(coll, (u,), (task,), (test_run,), s1,
                                                   np.random.default_rng(_seed("t", u, task)))
        self._exp2_users, self._exp2_test_sets = users, test_sets
        self._exp2_train_runs = {u: self.test_runs(u, "rot")[0] for u in users}

    # ---------------------------------------------------------------------------------------- all
    def planned_trainings(self) -> int:
        o = self.opts
        n_sets = 3
        users = [u for u in self.coll.original_users() if self.test_runs(u, "rot")[1] is not None]
        n = 0
        if 1 in o.experiments:
            n += n_sets * (len(o.exp1_shapes) + len(o.retrain_shapes))
        if 2 in o.experiments:
            n += len(o.exp2_shapes) * (len(users) + 3)
        if 3 in o.experiments:
            n += len(users) + (0 if 2 in o.experiments else len(users) + 2)
        return n

    def run(self) -> dict:
        t0 = time.time()
        self.out.mkdir(parents=True, exist_ok=True)
        with tqdm(total=self.planned_trainings(), desc=f"experiments {self.label}".strip(),
                  disable=not self.opts.progress) as bar:
            self.bar = bar
            if 1 in self.opts.experiments:
                self.experiment1()
            if 2 in self.opts.experiments:
                self.experiment2()
            if 3 in self.opts.experiments:
                self.experiment3()
            self.bar = None
        return self.write(time.time() - t0)

    def write(self, seconds: float) -> dict:
        tdir = self.out / "tables"
        heading = (f"# Experiments 1–3 (thesis appendix C layout){' — ' + self.label if self.label else ''}\n\n"
                   f"Positional errors in metres (mean over the test set's patterns, 4.1.3) unless marked cm.\n")
        if self.notes:
            heading += "\n" + "\n".join(f"- {n}" for n in self.notes) + "\n"
        md = C.write_tables(self.tables, tdir, heading=heading)
        flat = []
        for r in self.results:
            f = {k: v for k, v in r.items() if k not in ("no_ik", "ik")}
            for k in ("no_ik", "ik"):
                for m, v in r[k].items():
                    f[f"{k}_{m}"] = v
            flat.append(f)
        if flat:
            import csv

            cols = list(dict.fromkeys(k for f in flat for k in f))
            with open(self.out / "results.csv", "w", newline="", encoding="utf-8") as fh:
                w = csv.DictWriter(fh, cols)
                w.writeheader()
                w.writerows(flat)
        run = {"label": self.label, "seconds": round(seconds, 1), "trained": len(self.trained),
               "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(self.opts).items()},
               "collection": self.coll.summary(), "notes": self.notes,
               "networks": {k: {"train_set": t.train_set, **t.summary} for k, t in self.trained.items()}}
        (self.out / "run.json").write_text(json.dumps(run, indent=1, default=str), encoding="utf-8")
        return {"tables": str(md), "results": len(self.results), "seconds": seconds, "trained": len(self.trained)}


# ================================================================================================ CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--takes", help="a folder of takes to run on (any user's own recordings)")
    p.add_argument("--source", choices=["procedural", "mocap"], default=None,
                   help="make the takes first: procedural (armnet.motion, users A-N) or mocap (--mocap DIR)")
    p.add_argument("--mocap", help="mocap folder for --source mocap (default: $ARMNET_MOCAP_DIR)")
    p.add_argument("--out", default="out/experiments", help="output folder (tables/, plots/, results.csv)")
    p.add_argument("--quick", action="store_true", help="the scaled-down run (docs/experiments.md)")
    p.add_argument("--experiments", default="1,2,3", help="which experiments, e.g. 2,3")
    p.add_argument("--exp1-shapes", nargs="*", help="shapes for experiment 1 initial results, e.g. 6x8x2 6x24x24x2")
    p.add_argument("--retrain-shapes", nargs="*", help="shapes for experiment 1 re-training")
    p.add_argument("--exp2-shapes", nargs="*", help="shapes for experiment 2")
    p.add_argument("--exp3-shape", help="shape for experiment 3 (default: best of experiment 2)")
    p.add_argument("--epochs", type=int, help="maximum epochs per network")
    p.add_argument("--patience", type=int, help="early-stopping patience (epochs)")
    p.add_argument("--lr", type=float, help="learning rate (backprop, default the 'thesis' kind's)")
    p.add_argument("--duration", type=float, default=None,
                   help="seconds per procedural take (default 30 with --quick, else the whole task)")
    p.add_argument("--users", default=None, help="procedural original users (default ABCDEF)")
    p.add_argument("--new-users", default=None, help="procedural new users (default GHIJKLMN)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--restarts", type=int, default=2,
                   help="extra trainings from new initial weights for a network stuck on a plateau")
    p.add_argument("--threads", type=int, default=1, help="torch threads while training (0: leave as is)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-progress", action="store_true")


def options_from_args(args) -> Options:
    g = lambda name, default=None: getattr(args, name, default)  # noqa: E731
    kw = {}
    for name in ("exp1_shapes", "retrain_shapes", "exp2_shapes"):
        if g(name):
            kw[name] = [parse_shape(s) for s in g(name)]
    if g("exp3_shape"):
        kw["exp3_shape"] = parse_shape(g("exp3_shape"))
    for name in ("epochs", "patience", "lr"):
        if g(name) is not None:
            kw[name] = g(name)
    kw["experiments"] = tuple(int(x) for x in str(g("experiments", "1,2,3")).split(",") if x.strip())
    kw["seed"] = int(g("seed", 0) or 0)
    kw["threads"] = g("threads", 1) or None
    if g("restarts") is not None:
        kw["restarts"] = g("restarts")
    kw["progress"] = not g("no_progress", False)
    kw["plots"] = not g("no_plots", False)
    return Options.quick(**kw) if g("quick", False) else Options(**kw)


def main(args=None) -> dict:
    """Run from parsed ``args`` (the ``python -m training experiments`` hook passes its own, with ``source``,
    ``mocap``, ``out``, ``quick``) or from an argv list."""
    if args is None or isinstance(args, (list, tuple)):
        p = argparse.ArgumentParser(prog="python -m training.experiments", description=__doc__.splitlines()[0])
        add_arguments(p)
        args = p.parse_args(args)
    g = lambda name, default=None: getattr(args, name, default)  # noqa: E731
    out = Path(g("out") or "out/experiments")
    progress = not g("no_progress", False)
    takes, source = g("takes"), g("source")
    if takes is None and source is None:
        source = "procedural"
    label = ""
    if takes is None:
        takes = out / "takes"
        if source == "mocap":
            root = g("mocap") or os.environ.get("ARMNET_MOCAP_DIR")
            if not root:
                raise SystemExit("experiments: --source mocap needs --mocap DIR (or ARMNET_MOCAP_DIR)")
            make_mocap_takes(root, takes, progress=progress)
            label = "mocap takes (Bandai dataset-2 styles as users)"
        else:
            duration = g("duration") or (30.0 if g("quick", False) else None)
            original = tuple(g("users") or "ABCDEF")
            new = tuple(g("new_users") or "GHIJKLMN")
            make_procedural_takes(takes, original=original, new=new, duration_s=duration, progress=progress)
            label = "procedural takes (armnet.motion, users of table A.1)"
    else:
        label = f"takes from {Path(takes).name}"
    recordings = load_recordings(takes, progress=progress)
    runner = Runner(Collection(recordings), out, options_from_args(args), label)
    result = runner.run()
    print(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
