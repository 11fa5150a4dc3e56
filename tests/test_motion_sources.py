"""The emulator's built-in motions (armnet.commands.motion_source): a smooth head, and the stylus pressed during
grasps (one rule: armnet.motion.stylus_held)."""

from __future__ import annotations

import numpy as np
import pytest

from armnet.body import THESIS_USERS
from armnet.commands.motion_source import TASKS, load_motion
from armnet.motion import stylus_held, task_motion

MAX_STEP_M, MAX_STEP_DEG = 0.02, 10.0  # between samples at 120 Hz


def largest_steps(pos: np.ndarray, rot: np.ndarray) -> tuple[float, float]:
    """Largest sample-to-sample position step (m) and rotation step (degrees)."""
    dp = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    rel = np.einsum("nji,njk->nik", rot[:-1], rot[1:])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return float(dp.max()), float(np.degrees(np.arccos(cos)).max())


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("task", TASKS)
def test_every_built_in_motion_has_a_smooth_head(task, seed):
    motion = task_motion(task, THESIS_USERS["B"], seed=seed)
    assert motion.t[1] - motion.t[0] == pytest.approx(1 / 120)
    step_m, step_deg = largest_steps(motion.head.pos, motion.head.rot)
    assert step_m < MAX_STEP_M and step_deg < MAX_STEP_DEG, (step_m, step_deg)
    # and the head sensor the emulator reports (station 2, through the virtual sensor mounting)
    track = load_motion(task, seed=seed)
    assert track.t[1] - track.t[0] == pytest.approx(1 / 120)
    step_m, step_deg = largest_steps(track.stations[2].pos, track.stations[2].rot)
    assert step_m < MAX_STEP_M and step_deg < MAX_STEP_DEG, (step_m, step_deg)


@pytest.mark.parametrize("task", ["rot", "highrot"])
def test_rot_tasks_press_the_stylus_while_grasping(task):
    track = load_motion(task)
    pressed = track.buttons[1]
    assert set(np.unique(pressed)) == {0, 1}
    motion = task_motion(task, THESIS_USERS["B"])
    assert np.array_equal(pressed, stylus_held(motion, track.t))  # the add-on's rule, the one place it lives
    grasps = [e["t"] for e in motion.meta["events"] if e["kind"] == "grasp"]
    assert grasps and all(pressed[track.index_at(t + 0.05)] == 1 for t in grasps)


def test_rand_never_presses_the_stylus():
    assert not load_motion("rand").buttons[1].any()


def test_the_emulated_rot_subject_reports_the_stylus_while_grasping():
    """``armnet emulate --motion rot``: the device model reports item 16 = 1 during each grasp (device time)."""
    from armnet.fastrak.codec import StreamParser
    from armnet.fastrak.device_model import CYCLE_S, FastrakDevice

    track = load_motion("rot")
    dev = FastrakDevice(track)
    dev.power_on(0.0)
    for cmd in (b"e1,0\r", b"O1,2,16,1\r", b"l2,0\r", b"l3,0\r", b"l4,0\r", b"C"):
        dev.receive(cmd, 0.0)
    data = b""
    for t in np.arange(0.01, 20.0, 0.01):  # a host reading every 10 ms
        dev.advance(float(t))
        data += dev.take_output()
    recs = StreamParser(layouts={1: (2, 16, 1)}).feed(data)
    pressed = np.array([r.values[16][0] for r in recs])
    assert len(recs) > 2000 and set(np.unique(pressed)) == {0.0, 1.0}
    expected = track.buttons[1][[track.index_at((k + 1) * CYCLE_S) for k in range(len(recs))]]
    assert np.mean(pressed == expected) > 0.99  # the same rule, sample for sample (the first cycle aside)
