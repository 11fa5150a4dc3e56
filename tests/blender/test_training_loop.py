"""The user's own data loop end to end: the emulator with an upper-arm station (a training session: torso, right
hand, right upper arm, left hand) -> live and recording in Blender through the add-on's operators (the Record
panel's elbow error against the upper-arm sensor) -> a take -> the Train step (``python -m training train
--takes ... --from-model`` in the training Python) -> the .onnx loaded by the add-on, live -> ``armnet predict
--model`` on a BVH.

The training Python comes from ``ARMNET_TRAINING_PYTHON`` (or the add-on preference); skipped without one."""

from __future__ import annotations

import csv
import os
import subprocess
from pathlib import Path

import bpy
import pytest
from conftest import ext, mixamo_rig, wait_frames

from armnet.body import THESIS_USERS
from armnet.takes import open_take

SESSION = {"torso": 1, "right_hand": 2, "right_upper_arm": 3, "left_hand": 4, "head": 0, "left_upper_arm": 0}
BVH = Path(__file__).resolve().parents[1] / "fixtures" / "synthetic" / "daz_like.bvh"


DEFAULT_MAP = {"torso": 1, "head": 2, "right_hand": 3, "left_hand": 4, "right_upper_arm": 0, "left_upper_arm": 0}


@pytest.fixture(autouse=True)
def _default_station_map_after():
    """The scene settings outlive a test: put the live station map back for the tests that follow."""
    yield
    training = ext.submodule("training")
    training.cancel()
    if bpy.app.timers.is_registered(training._poll_timer):
        bpy.app.timers.unregister(training._poll_timer)
    training.JOB = None
    s = bpy.context.scene.armnet
    for part, station in DEFAULT_MAP.items():
        setattr(s, f"station_{part}", station)
    s.train_select, s.train_epochs, s.train_out = "", 0, ""


def _python():
    exe = os.environ.get("ARMNET_TRAINING_PYTHON", "")
    if not exe or not Path(exe).is_file():
        pytest.skip("set ARMNET_TRAINING_PYTHON to a Python with ArmNet's training package (PyTorch)")
    return exe


def _record(scene, sess, device_seconds: float):
    """Live + recording until the emulator's own clock has run ``device_seconds`` more."""
    assert bpy.ops.armnet.record_start() == {'FINISHED'}, sess.STATE.status
    emu = sess.STATE.device.emulator
    t0 = emu.elapsed_s
    frames = 0
    while emu.elapsed_s - t0 < device_seconds and sess.STATE.device is not None:
        frames += wait_frames(sess, 10, timeout_s=5.0)
    assert bpy.ops.armnet.record_stop() == {'FINISHED'}
    return frames


def test_no_training_python_says_how_to_make_one(scene, sess, monkeypatch):
    monkeypatch.delenv("ARMNET_TRAINING_PYTHON", raising=False)
    bpy.context.preferences.addons[ext.MODULE].preferences.training_python = ""
    with pytest.raises(RuntimeError, match="make venv"):  # bpy.ops raises on an operator's ERROR report
        bpy.ops.armnet.train()
    level, text = sess.STATE.status
    assert level == "ERROR" and "make venv" in text and "Training Python" in text


def test_record_train_load_live_and_predict(scene, sess, monkeypatch, tmp_path):
    python = _python()
    training = ext.submodule("training")
    s = scene.armnet
    s.armature = mixamo_rig(THESIS_USERS["B"])
    for part, station in SESSION.items():
        setattr(s, f"station_{part}", station)
    s.take_user, s.take_task, s.emulator_task, s.take_session = "B", "rot", "rot", 1
    s.model_path = ""  # the shipped model
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}, sess.STATE.status
    assert sess.STATE.device.calibration.stations == {1: "torso", 2: "right_hand", 3: "right_upper_arm",
                                                      4: "left_hand"}
    assert bpy.ops.armnet.live_start() == {'FINISHED'}, sess.STATE.status
    assert _record(scene, sess, 12.0) > 100
    take_path = Path(s.last_take)
    take = open_take(take_path)
    assert take.complete and take.name == "B-rot-1"
    assert take.stations == {1: "torso", 2: "right_hand", 3: "right_upper_arm", 4: "left_hand"}
    # the Record panel's live error: network + IK against the worn upper-arm sensor, every frame
    errs = sess.STATE.live.elbow_error_cm["right"]
    assert len(errs) > 100 and "left" not in sess.STATE.live.elbow_error_cm
    assert 0.0 < sum(errs) / len(errs) < 15.0

    # Train: personalise the shipped model on the take, in the training Python (tiny: 3 epochs)
    monkeypatch.delenv("ARMNET_MOCAP_DIR", raising=False)  # the guard's small procedural reference
    bpy.context.preferences.addons[ext.MODULE].preferences.training_python = python
    s.train_select, s.train_personalise, s.train_epochs = "B-rot-1", True, 3
    s.train_out = str(tmp_path / "B-personal.onnx")
    assert bpy.ops.armnet.train() == {'FINISHED'}, sess.STATE.status
    job = training.JOB
    assert job.running
    assert job.wait(timeout=240) == 0, job.stderr_tail
    assert training.poll(bpy.context) is False
    assert not job.finish_error() and job.loaded, job.finish_error()
    assert [e["epoch"] for e in job.events if e["event"] == "epoch"][-1] <= 3
    assert s.model_path == str(tmp_path / "B-personal.onnx")
    live = sess.STATE.live
    assert live.model_label.endswith("-personal-B") and live.predictor.meta["training"]["data"]["takes"] == {
        "B-rot-1": job.events[0]["frames"]}
    n0 = live.frames_applied
    assert wait_frames(sess, 30) == 30 and live.frames_applied >= n0 + 30  # live on the new model

    # the same file in armnet predict on a BVH
    out_csv = tmp_path / "pred.csv"
    run = subprocess.run([python, "-m", "armnet", "predict", "--model", s.model_path, "--bvh", str(BVH),
                          "--out", str(out_csv)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "-personal-B" in run.stdout and "elbow error" in run.stdout
    rows = list(csv.reader(out_csv.open()))
    assert rows[0][:2] == ["frame", "left_x"] and len(rows) > 10


def test_cancel_ends_the_training_child(scene, sess, tmp_path):
    python = _python()
    training = ext.submodule("training")
    takes = Path(bpy.context.preferences.addons[ext.MODULE].preferences.takes_folder)
    takes.mkdir(parents=True, exist_ok=True)
    bpy.context.preferences.addons[ext.MODULE].preferences.training_python = python
    s = scene.armnet
    s.train_select, s.train_epochs, s.train_out = "", 0, str(tmp_path / "never.onnx")
    assert bpy.ops.armnet.train() == {'FINISHED'}
    assert bpy.ops.armnet.train_cancel() == {'FINISHED'}
    job = training.JOB
    assert not job.running and job.process.returncode != 0
    training.poll(bpy.context)
    assert job.finish_error() == "training cancelled" and not (tmp_path / "never.onnx").exists()
