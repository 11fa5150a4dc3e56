"""Procedural thesis takes (``armnet.motion``: tasks ``rand``, ``rot``, ``highrot``) as training arms.

A take ``<user>-<task>-<run>`` (thesis 4.2.3 naming) is one :func:`armnet.motion.task_motion` run seeded from its
name, for a table-A.1 user; only the working right arm is used, as in the thesis (2.5.3), unless asked otherwise.
"""

from __future__ import annotations

import zlib

from armnet.body import THESIS_USERS
from armnet.motion import task_motion

from training import data
from training.data import Arm


def take_seed(user: str, task: str, run: int) -> int:
    return zlib.crc32(f"{user}-{task}-{run}".encode())


def procedural_arms(users, tasks, runs, rate_hz: float = 30.0, sides=("right",), duration_s: float | None = None,
                    session: int | None = None) -> list[Arm]:
    """Arms of every take ``user-task-run``; labels performer/task/run/session/take."""
    arms = []
    for user in users:
        for task in tasks:
            for run in runs:
                motion = task_motion(task, THESIS_USERS[user], seed=take_seed(user, task, run), rate_hz=rate_hz,
                                     duration_s=duration_s)
                sess = session if session is not None else (1 if run <= 3 else 2)
                labels = {"source": "procedural", "performer": user, "task": task, "run": run, "session": sess,
                          "take": f"{user}-{task}-{run}"}
                for arm in data.arms_from_motion(motion, labels, sides=sides):
                    arm, _ = data.clean(arm)
                    arms.append(arm)
    return arms
