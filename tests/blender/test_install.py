"""The built zip installs into real Blender with Blender's own operator, brings its own dependencies, and
registers/unregisters cleanly, twice."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import zipfile
from pathlib import Path

import bpy
import numpy as np
from conftest import ext

OPERATORS = ("connect", "disconnect", "calibrate_upright", "save_user", "load_user", "detect_bones",
             "scale_to_user", "check_model", "live_start", "live_stop", "build_task", "record_start",
             "record_stop", "bake", "move_old_data", "report")
PANELS = ("device", "calibration", "rig", "model", "live", "record", "bake")


def _registered() -> dict:
    return {
        "addon": ext.MODULE in bpy.context.preferences.addons,
        "scene_prop": "armnet" in bpy.types.Scene.bl_rna.properties,
        "operators": [o for o in OPERATORS if hasattr(bpy.types, f"ARMNET_OT_{o}")],
        "panels": [p for p in PANELS if hasattr(bpy.types, f"ARMNET_PT_{p}")],
        "handlers": [h for name in ("load_pre", "undo_post", "redo_post") for h in getattr(bpy.app.handlers, name)
                     if getattr(h, "__module__", "").startswith(ext.MODULE)],
        "threads": [t.name for t in threading.enumerate()
                    if t.name.startswith(("fastrak", "take-flush", "armnet-solve"))],
    }


def test_zip_is_a_valid_extension_with_bundled_wheels():
    z = ext.extension_zip()
    with zipfile.ZipFile(z) as zf:
        names = zf.namelist()
        manifest = zf.read("blender_manifest.toml").decode()
    assert "__init__.py" in names and "panels.py" in names
    wheels = [n for n in names if n.startswith("wheels/")]
    assert any(n.startswith("wheels/armnet-") for n in wheels)
    assert any("onnxruntime" in n and "cp311" in n and "linux" in n for n in wheels)
    assert any("onnxruntime" in n and "cp313" in n for n in wheels)
    assert not any("numpy" in n for n in wheels), "numpy comes with Blender"
    assert not any(n.startswith("tests/") or n.endswith(".pyc") for n in names)
    assert 'blender_version_min = "4.2.0"' in manifest
    # Blender's own validator accepts the zip.
    script = sorted(Path(bpy.utils.resource_path('LOCAL')).glob("scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    out = subprocess.run([sys.executable, str(script[0]), "validate", str(z)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_installed_from_zip_uses_bundled_wheels(addon):
    import armnet

    site = ext.extension_site_packages()
    assert Path(armnet.__file__).is_relative_to(site), armnet.__file__
    assert Path(addon.__file__).is_relative_to(Path(bpy.utils.user_resource('EXTENSIONS')))
    for pkg in ("onnxruntime", "serial", "armnet", "flatbuffers", "google/protobuf"):
        assert (site / pkg).is_dir(), pkg
    assert (site / "armnet" / "data" / "default_model.onnx").is_file(), "the shipped model comes in the wheel"
    # The bundled wheels work on their own: a Python with only them and numpy (as Blender ships it) on its path.
    numpy_dir = Path(np.__file__).parent.parent
    shim = Path(os.environ["BLENDER_USER_RESOURCES"]) / "numpy-only"
    shim.mkdir(exist_ok=True)
    if not (shim / "numpy").exists():
        (shim / "numpy").symlink_to(numpy_dir / "numpy")
        if (numpy_dir / "numpy.libs").exists():
            (shim / "numpy.libs").symlink_to(numpy_dir / "numpy.libs")
    # the wheels folders as the add-on set them up (on Blender 4.2.0 it unpacks the right onnxruntime itself)
    user = os.environ["BLENDER_USER_RESOURCES"]
    paths = [p for p in sys.path if p.startswith(user) and p != str(site)] + [str(site)]
    code = ("import sys; sys.path[:0] = %r + [%r]\n"
            "import onnxruntime, serial, armnet, armnet.fastrak.reader, armnet.model\n"
            "assert all(m.__file__.startswith(%r) for m in (onnxruntime, serial, armnet)), "
            "[onnxruntime.__file__, serial.__file__]\n"
            "p = armnet.model.load_predictor('heuristic'); print('ok', onnxruntime.__version__)") % (
        paths, str(shim), user)
    out = subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and "ok" in out.stdout, out.stdout + out.stderr


def test_register_unregister_twice_leaves_nothing_behind(addon, sess):
    full = _registered()
    assert full["addon"] and full["scene_prop"]
    assert full["operators"] == list(OPERATORS) and full["panels"] == list(PANELS)
    assert len(full["handlers"]) == 3
    for _ in range(2):
        # a running device and its threads must go with the add-on
        bpy.context.preferences.addons[ext.MODULE].preferences.serial_port = "EMULATOR"
        assert bpy.ops.armnet.connect() == {'FINISHED'}
        assert sess.STATE.device is not None
        ext.disable()
        gone = _registered()
        assert gone == {"addon": False, "scene_prop": False, "operators": [], "panels": [], "handlers": [],
                        "threads": []}, gone
        assert sess.STATE.device is None and not bpy.app.timers.is_registered(sess._timer_fn)
        ext.enable()
        again = _registered()
        assert again["addon"] and again["scene_prop"] and again["operators"] == list(OPERATORS)
        assert again["panels"] == list(PANELS) and len(again["handlers"]) == 3
