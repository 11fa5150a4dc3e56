"""The user's files (takes, saved users) live in a data folder that survives uninstalling the extension; files an
earlier version left in the extension's own folder are found, offered in the panel and moved."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import bpy
from conftest import ROOT, ext, wait_frames

# Run in a fresh Blender (its own user folder and data folder): uninstalling replaces the add-on's modules, which
# the other tests of this process hold.
_UNINSTALL_REINSTALL = r'''
import sys, time
sys.path.insert(0, sys.argv[1])
import blender_ext_session as ext
import bpy
from pathlib import Path

mod = ext.install(ext.extension_zip(build_if_missing=False))
sess = ext.submodule("session")
s = bpy.context.scene.armnet
s.user, s.take_user = "B", "B"
assert bpy.ops.armnet.connect() == {'FINISHED'}
assert bpy.ops.armnet.record_start() == {'FINISHED'}
take = sess.STATE.recording.path
end = time.monotonic() + 20
while time.monotonic() < end and sess.STATE.device.frames_seen < 60:
    sess.live_tick(bpy.context)
    sess.STATE.device.reader.records_ready.wait(0.05)  # records: the take grows (not live: the tick drains them)
    sess.STATE.device.reader.records_ready.clear()
assert bpy.ops.armnet.record_stop() == {'FINISHED'}
assert bpy.ops.armnet.save_user() == {'FINISHED'}
assert bpy.ops.armnet.disconnect() == {'FINISHED'}
from armnet.takes import open_take
rows = len(open_take(take))
assert rows >= 100, rows
ext_dir = Path(mod.__file__).parent
print("take", take, rows)

repos = bpy.context.preferences.extensions.repos
index = next(i for i, r in enumerate(repos) if r.module == ext.REPO)
assert bpy.ops.extensions.package_uninstall(repo_index=index, pkg_id=ext.EXT_ID) == {'FINISHED'}
assert ext.MODULE not in bpy.context.preferences.addons and not ext_dir.exists(), "not uninstalled"
assert take.is_dir(), f"uninstall deleted {take}"
print("uninstalled; take kept")

ext.install(ext.extension_zip(build_if_missing=False))
sess = ext.submodule("session")
assert sess.takes_dir() == take.parent, (sess.takes_dir(), take)
assert take in sorted(sess.takes_dir().glob("*.take"))
from armnet.takes import open_take
again = open_take(take)
assert again.complete and len(again) == rows and again.name == take.stem
s = bpy.context.scene.armnet
s.shoulder_half_width = 0.3
assert bpy.ops.armnet.load_user() == {'FINISHED'}
assert abs(s.shoulder_half_width - 0.3) > 1e-3, "saved user B not found after the reinstall"
print("reinstalled; take", again.name, len(again), "rows reopened")
sys.stdout.flush()
import os
os._exit(0)  # bpy 4.2 crashes at exit once panels were registered (see blender_ext_session)
'''


def test_take_and_user_survive_uninstall_and_reinstall(tmp_path):
    zip_path = ext.extension_zip()
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "blender-user"),
               ARMNET_DATA_DIR=str(tmp_path / "data"), ARMNET_EXTENSION_ZIP=str(zip_path))
    out = subprocess.run([sys.executable, "-P", "-c", _UNINSTALL_REINSTALL, str(ROOT / "tools")], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "reinstalled; take B-rand-1" in out.stdout
    takes = sorted((tmp_path / "data" / "takes").glob("*.take"))
    assert [t.name for t in takes] == ["B-rand-1.take"]
    assert (tmp_path / "data" / "users" / "B.json").is_file()


def test_data_folder_resolution_and_panel(scene, sess, tmp_path):
    user_data = ext.submodule("user_data")
    prefs = bpy.context.preferences.addons[ext.MODULE].preferences
    s = scene.armnet
    prefs.takes_folder = ""
    s.data_folder = ""
    prefs.data_folder = str(tmp_path / "user-wide")
    assert user_data.folder("takes") == tmp_path / "user-wide" / "takes"
    s.data_folder = str(tmp_path / "this-file")
    assert sess.takes_dir() == tmp_path / "this-file" / "takes"
    assert sess.users_dir() == tmp_path / "this-file" / "users"
    prefs.data_folder = ""
    s.data_folder = ""
    assert user_data.data_folder() == Path(os.environ["ARMNET_DATA_DIR"])
    from test_panels import draw_all

    log = draw_all(bpy.context)
    assert ("prop", "ArmNetSettings", "data_folder") in log
    assert any(e[0] == "label" and e[1].startswith("Takes: ") for e in log)


def test_takes_in_the_old_location_are_offered_and_moved(scene, sess, tmp_path):
    user_data = ext.submodule("user_data")
    prefs = bpy.context.preferences.addons[ext.MODULE].preferences
    prefs.takes_folder = ""
    scene.armnet.data_folder = str(tmp_path / "data")
    old_takes = Path(bpy.utils.extension_path_user(ext.MODULE, path="takes", create=True))
    old_users = Path(bpy.utils.extension_path_user(ext.MODULE, path="users", create=True))
    # a take as an earlier version wrote it: record one into the old folder
    prefs.takes_folder = str(old_takes)
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    take = sess.STATE.recording.path
    assert wait_frames(sess, 30, live=False) == 30
    assert bpy.ops.armnet.record_stop() == {'FINISHED'}
    sess.disconnect()
    prefs.takes_folder = ""
    (old_users / "Z.json").write_text("{}")
    try:
        found = user_data.legacy_files()
        assert found == {"takes": [take], "users": [old_users / "Z.json"]}
        from test_panels import draw_all

        log = draw_all(bpy.context)
        assert ("operator", "armnet.move_old_data") in log
        assert any(e[0] == "label" and "1 takes, 1 users in the extension folder" in e[1] for e in log)
        assert bpy.ops.armnet.move_old_data() == {'FINISHED'}
        assert not take.exists() and (tmp_path / "data" / "takes" / take.name).is_dir()
        assert (tmp_path / "data" / "users" / "Z.json").is_file()
        from armnet.takes import open_take

        assert len(open_take(tmp_path / "data" / "takes" / take.name)) > 0
        assert user_data.legacy_files() == {}
        assert ("operator", "armnet.move_old_data") not in draw_all(bpy.context)
    finally:
        import shutil

        shutil.rmtree(old_takes, ignore_errors=True)
        shutil.rmtree(old_users, ignore_errors=True)
        scene.armnet.data_folder = ""
