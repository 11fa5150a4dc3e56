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


def test_the_matrix_tests_the_oldest_declared_blender():
    """make test runs these tests under the manifest's blender_version_min (and the newest 5.x on Python 3.13)."""
    import re
    import tomllib

    minimum = tomllib.loads((ext.ROOT / "blender_manifest.toml").read_text())["blender_version_min"]
    makefile = (ext.ROOT / "Makefile").read_text()
    specs = dict(re.findall(r"^BPY_SPEC_(\d+) := (\S+)$", makefile, flags=re.M))
    lines = re.search(r"^BPY_VERSIONS := (.*)$", makefile, flags=re.M).group(1).split()
    lines += re.search(r"^BPY_EDGE_VERSIONS := (.*)$", makefile, flags=re.M).group(1).split()
    assert f"bpy=={minimum}" in [specs[v] for v in lines], (minimum, specs)
    assert any(specs[v].startswith("bpy==5.") and v >= "51" for v in lines), specs


def test_installed_zip_starts_live_with_the_shipped_model(scene, sess):
    """On every Blender of the matrix (4.2.0 included: it installs the wrong Python's onnxruntime, which the
    add-on replaces), Live starts with the shipped network from the bundled onnxruntime."""
    import onnxruntime
    from conftest import mixamo_rig, wait_frames

    from armnet.body import THESIS_USERS
    from armnet.model import default_model_path, read_metadata

    own = list(Path(sys.prefix).glob("lib/python3*/site-packages/onnxruntime"))
    if not own:  # a Blender-like Python (the matrix's edge lines): onnxruntime must come from the zip
        assert Path(onnxruntime.__file__).is_relative_to(os.environ["BLENDER_USER_RESOURCES"]), onnxruntime.__file__
    scene.armnet.armature = mixamo_rig(THESIS_USERS["B"])
    scene.armnet.model_path = ""   # the shipped model
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert wait_frames(sess, 2, live=False) >= 2
    assert bpy.ops.armnet.live_start() == {'FINISHED'}
    assert sess.STATE.live.model_label == read_metadata(default_model_path())["name"]
    assert wait_frames(sess, 10) == 10
    print("bpy", bpy.app.version_string, "onnxruntime", onnxruntime.__version__, onnxruntime.__file__)


def test_the_onnxruntime_binary_matches_this_python(addon):
    """Blender 4.2.0 installs every bundled wheel whatever its Python tag, so the cp313 onnxruntime lands in the
    wheels folder; the add-on then unpacks the cp311 one itself. Later releases install the right one."""
    import onnxruntime

    here = f"cp{sys.version_info[0]}{sys.version_info[1]}"
    site = ext.extension_site_packages()
    wheel = next(site.glob("onnxruntime-*.dist-info")) / "WHEEL"
    installed = {line.split(":", 1)[1].strip().split("-")[0] for line in wheel.read_text().splitlines()
                 if line.startswith("Tag:")}
    unpacked = [p for p in sys.path if "python-wheels" in p]
    if here in installed:
        assert not unpacked, unpacked
    else:
        assert bpy.app.version[:2] == (4, 2), (bpy.app.version, installed)  # only 4.2.0 is known to do this
        assert len(unpacked) == 1 and "onnxruntime-" in unpacked[0] and f"-{here}-" in unpacked[0], unpacked
        if not list(Path(sys.prefix).glob("lib/python3*/site-packages/onnxruntime")):
            assert Path(onnxruntime.__file__).is_relative_to(unpacked[0]), onnxruntime.__file__
    print("onnxruntime", sorted(installed), "installed;", unpacked or "nothing", "unpacked")
