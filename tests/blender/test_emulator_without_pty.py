"""The add-on's *Emulator* where the OS has no pty (Windows): the in-process ``fastrak://`` URL transport, the
same reader and live path (armnet.fastrak.emulator picks it when ``pty_available()`` is false)."""

from __future__ import annotations

import bpy
from conftest import mixamo_rig, wait_frames

from armnet.body import THESIS_USERS


def test_emulator_streams_live_over_the_fastrak_url_without_a_pty(scene, sess, monkeypatch):
    import armnet.fastrak.emulator as emulator

    monkeypatch.setattr(emulator, "pty_available", lambda: False)
    s = scene.armnet
    s.armature = mixamo_rig(THESIS_USERS["B"])
    s.model_path = "heuristic"
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    dev = sess.STATE.device
    assert dev.emulator.path.startswith("fastrak://") and dev.emulator.device == dev.emulator.path
    assert bpy.ops.armnet.live_start() == {'FINISHED'}, sess.STATE.status
    assert wait_frames(sess, 20) == 20, sess.STATE.status
    stats = dev.reader.stats
    assert stats.connected and stats.stations == (1, 2, 3, 4) and stats.damaged == 0
