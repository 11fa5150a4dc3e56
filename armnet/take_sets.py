"""Take collections queried the way the thesis names its data sets (4.2.3, "Categorisation of Data Sets").

A set name is ``<users>-<tasks>-<runs>``:

- users: one user letter (``A``), several (``A,B``), ``all`` (every user in the collection) or ``?`` (each user on
  their own: one set per user, ``TakeCollection.select_each``);
- tasks: ``rand``, ``rot``, ``highrot``, or ``both`` (= ``rand`` and ``rot``);
- runs: a list of run numbers, ``1,2`` or ``1-2-3`` (appendix C's spelling); omitted = every run.

``D-rand-2``, ``A-both-1,2``, ``all-rot-1,2``, ``?-rot-3``. Sets of several users or tasks are cut down to the size of
the equivalent single-user, single-task set ("all-rand-1,2 contains the same number of patterns as C-rand-1,2"):
``TakeSelection.cut_fraction`` is ``1 / (users x tasks)`` and ``cut_indices`` draws that share of every take's
patterns.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from armnet.takes import TAKE_SUFFIX, Take, TakeError, TakeLabels, open_take, read_header

TASKS = ("rand", "rot", "highrot")
TASK_GROUPS = {"both": ("rand", "rot")}
ALL, EACH = "all", "?"
_USER = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class SetSpec:
    """A parsed set name. ``users`` is a tuple of users, or ``"all"`` / ``"?"``; ``runs`` None = every run."""

    users: tuple[str, ...] | str
    tasks: tuple[str, ...]
    runs: tuple[int, ...] | None
    name: str = ""

    def matches(self, labels: TakeLabels) -> bool:
        user_ok = self.users in (ALL, EACH) or labels.user in self.users
        return user_ok and labels.task in self.tasks and (self.runs is None or labels.run in self.runs)

    def for_user(self, user: str) -> "SetSpec":
        """This set restricted to one user (``?-rot-3`` -> ``B-rot-3``)."""
        tasks = next((g for g, ts in TASK_GROUPS.items() if ts == self.tasks), ",".join(self.tasks))
        runs = "" if self.runs is None else "-" + ",".join(map(str, self.runs))
        return SetSpec((user,), self.tasks, self.runs, f"{user}-{tasks}{runs}")


def parse_set_name(name: str) -> SetSpec:
    """Parse a thesis set name such as ``all-rot-1,2``, ``?-rand-3``, ``A-both-1,2,3``, ``A-rand-1-2-3``."""
    parts = name.strip().split("-")
    if len(parts) < 2 or not parts[0] or not parts[1]:
        raise ValueError(f"set name {name!r}: expected <users>-<tasks>-<runs>, e.g. all-rot-1,2")
    users_tok, tasks_tok, runs_toks = parts[0], parts[1], parts[2:]
    if users_tok in (ALL, EACH):
        users: tuple[str, ...] | str = users_tok
    else:
        users = tuple(users_tok.split(","))
        bad = [u for u in users if not _USER.match(u) or u == ALL]
        if bad:
            raise ValueError(f"set name {name!r}: bad user {bad[0]!r} (a user id, 'all' or '?')")
    tasks: list[str] = []
    for tok in tasks_tok.split(","):
        if tok in TASK_GROUPS:
            tasks.extend(TASK_GROUPS[tok])
        elif tok in TASKS:
            tasks.append(tok)
        else:
            raise ValueError(f"set name {name!r}: unknown task {tok!r} (one of {', '.join(TASKS + tuple(TASK_GROUPS))})")
    runs: tuple[int, ...] | None = None
    if runs_toks:
        items = [r for tok in runs_toks for r in tok.split(",")]
        if not all(r.strip().isdigit() for r in items):
            raise ValueError(f"set name {name!r}: runs must be numbers like 1,2 or 1-2-3")
        runs = tuple(sorted({int(r) for r in items}))
    return SetSpec(users, tuple(dict.fromkeys(tasks)), runs, name.strip())


@dataclass
class TakeSelection:
    """The takes of one set, by name (sorted), with what is needed to cut it to single-user, single-task size."""

    spec: SetSpec
    paths: dict[str, Path]
    labels: dict[str, TakeLabels]

    def __len__(self) -> int:
        return len(self.paths)

    @property
    def names(self) -> list[str]:
        return sorted(self.paths)

    @property
    def users(self) -> list[str]:
        return sorted({lab.user for lab in self.labels.values()})

    @property
    def tasks(self) -> list[str]:
        return sorted({lab.task for lab in self.labels.values()})

    @property
    def cut_fraction(self) -> float:
        """Share of the patterns kept so the set matches one user's, one task's size (thesis 4.2.3)."""
        return 1.0 / (max(len(self.users), 1) * max(len(self.tasks), 1))

    def open(self, on_corrupt: str = "raise") -> list[Take]:
        return [open_take(self.paths[n], on_corrupt=on_corrupt) for n in self.names]

    def cut_indices(self, pattern_counts: Mapping[str, int], seed: int = 0) -> dict[str, np.ndarray]:
        """For each take (name -> its number of patterns), sorted indices of the patterns to keep: a random
        ``cut_fraction`` share of each take, so every take and user contributes in proportion."""
        missing = set(self.paths) - set(pattern_counts)
        if missing:
            raise ValueError(f"set {self.spec.name}: no pattern count for {sorted(missing)}")
        rng = np.random.default_rng(seed)
        out = {}
        for name in self.names:
            n = int(pattern_counts[name])
            k = int(round(n * self.cut_fraction))
            out[name] = np.sort(rng.choice(n, size=k, replace=False))
        return out


class TakeCollection:
    """Every ``*.take`` directory under ``folder`` (recursively), indexed by the labels in its header."""

    def __init__(self, folder):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise TakeError(f"{self.folder}: not a folder of takes")
        self.paths: dict[str, Path] = {}
        self.labels: dict[str, TakeLabels] = {}
        for path in sorted(self.folder.rglob(f"*{TAKE_SUFFIX}")):
            if not path.is_dir():
                continue
            header = read_header(path)
            labels = TakeLabels.from_dict(header["labels"])
            name = labels.name
            if name in self.paths:
                raise TakeError(f"two takes named {name}: {self.paths[name]} and {path}")
            self.paths[name] = path
            self.labels[name] = labels

    def __len__(self) -> int:
        return len(self.paths)

    @property
    def users(self) -> list[str]:
        return sorted({lab.user for lab in self.labels.values()})

    def _select(self, spec: SetSpec, session: int | None) -> TakeSelection:
        names = [n for n, lab in self.labels.items()
                 if spec.matches(lab) and (session is None or lab.session == session)]
        return TakeSelection(spec, {n: self.paths[n] for n in names}, {n: self.labels[n] for n in names})

    def select(self, set_name: str | SetSpec, session: int | None = None) -> TakeSelection:
        """The takes of a set (``all-rot-1,2``); ``?`` sets need ``select_each``. Raises if nothing matches."""
        spec = parse_set_name(set_name) if isinstance(set_name, str) else set_name
        if spec.users == EACH:
            raise ValueError(f"set {spec.name!r} means one set per user: use select_each")
        sel = self._select(spec, session)
        if not len(sel):
            raise TakeError(f"{self.folder}: no takes in set {spec.name!r}")
        if spec.users != ALL:
            absent = sorted(set(spec.users) - set(sel.users))
            if absent:
                raise TakeError(f"{self.folder}: set {spec.name!r} has no takes for user(s) {', '.join(absent)}")
        return sel

    def select_each(self, set_name: str | SetSpec, session: int | None = None) -> dict[str, TakeSelection]:
        """``?-rot-3``: user -> that user's set, for every user with at least one matching take."""
        spec = parse_set_name(set_name) if isinstance(set_name, str) else set_name
        out = {}
        for user in self.users:
            sel = self._select(spec.for_user(user), session)
            if len(sel):
                out[user] = sel
        if not out:
            raise TakeError(f"{self.folder}: no takes in set {spec.name!r}")
        return out
