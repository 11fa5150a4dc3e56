"""The Windows and macOS zips' Python code (the add-on and its pure-Python wheels) imports and registers in
Blender with the POSIX-only modules absent, as on Windows: nothing of it needs tty, termios, fcntl or pty at load
time (the serial port and the emulator's transport are imported when connecting)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
import zipfile

import pytest
from conftest import ROOT, ext

POSIX_ONLY = ("tty", "termios", "fcntl", "pty")

_IMPORT_BLOCKED = r'''
import sys
sys.path.insert(0, sys.argv[1])   # the extracted wheels
sys.path.insert(0, sys.argv[2])   # the folder holding the add-on package
import bpy   # Blender itself may use these modules on Linux; a Windows Blender has none of them
BLOCKED = {BLOCKED}
for name in list(sys.modules):
    if name.split(".")[0] in BLOCKED:
        del sys.modules[name]


class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked: not on Windows)", name=name)
        return None


sys.meta_path.insert(0, Block())
import importlib
addon = importlib.import_module("{PACKAGE}")
addon.register()
import armnet
assert armnet.__file__.startswith(sys.argv[1]), armnet.__file__
for name in ("session", "ops", "panels", "props", "compat", "user_data"):
    importlib.import_module("{PACKAGE}." + name)
assert hasattr(bpy.types, "ARMNET_OT_connect") and "armnet" in bpy.types.Scene.bl_rna.properties
from armnet.body import THESIS_USERS  # a scene setting that needs armnet works
bpy.context.scene.armnet.user_preset = "A"
assert abs(bpy.context.scene.armnet.upper_arm - THESIS_USERS["A"].upper_arm_m) < 1e-6
addon.unregister()
loaded = sorted(n for n in sys.modules if n.split(".")[0] in BLOCKED)
assert not loaded, loaded
print("ok", sorted(n for n in sys.modules if n.startswith("armnet")))
sys.stdout.flush()
import os
os._exit(0)  # bpy 4.2 crashes at exit once panels were registered (see blender_ext_session)
'''


def _extract(zip_path, dest):
    """The add-on package and every pure-Python wheel of the zip, unpacked as Blender would."""
    pkg = dest / "pkg" / f"armnet_{zip_path.stem.rsplit('-', 1)[-1]}"
    site = dest / "site"
    with zipfile.ZipFile(zip_path) as zf:
        for name in zf.namelist():
            if name.endswith(".py") and not name.startswith("wheels/"):  # the add-on and its subpackages
                (pkg / name).parent.mkdir(parents=True, exist_ok=True)
                (pkg / name).write_bytes(zf.read(name))
            elif name.startswith("wheels/") and name.endswith("-none-any.whl"):
                whl = dest / name.split("/")[-1]
                whl.write_bytes(zf.read(name))
                with zipfile.ZipFile(whl) as w:
                    w.extractall(site)
    return pkg, site


@pytest.mark.parametrize("platform", ["windows-x64", "macos-arm64"])
def test_zip_code_loads_without_posix_only_modules(platform, tmp_path):
    version = tomllib.loads((ROOT / "blender_manifest.toml").read_text())["version"]
    zip_path = ROOT / "dist" / f"{ext.EXT_ID}-{version}-{platform.replace('-', '_')}.zip"
    if not zip_path.exists() or ext._sources_newer_than(zip_path):
        subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"), "--platform", platform],
                       check=True)
    with zipfile.ZipFile(zip_path) as zf:
        wheels = [n for n in zf.namelist() if n.startswith("wheels/")]
    plat_tag = {"windows-x64": "win_amd64", "macos-arm64": "macosx"}[platform]
    assert any("onnxruntime" in w and plat_tag in w for w in wheels), wheels
    assert not any("manylinux" in w for w in wheels), wheels
    pkg, site = _extract(zip_path, tmp_path)
    code = _IMPORT_BLOCKED.replace("{BLOCKED}", repr(set(POSIX_ONLY))).replace("{PACKAGE}", pkg.name)
    code = code.replace("{{", "{").replace("}}", "}")
    out = subprocess.run([sys.executable, "-P", "-c", code, str(site), str(pkg.parent)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "ok" in out.stdout


def test_the_blocker_would_catch_a_posix_import(tmp_path):
    """The same harness fails when the add-on imports a POSIX-only module at load time."""
    pkg = tmp_path / "pkg" / "armnet_bad"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("import termios\n\ndef register():\n    pass\n")
    code = _IMPORT_BLOCKED.replace("{BLOCKED}", repr(set(POSIX_ONLY))).replace("{PACKAGE}", pkg.name)
    code = code.replace("{{", "{").replace("}}", "}")
    out = subprocess.run([sys.executable, "-P", "-c", code, str(tmp_path), str(pkg.parent)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode != 0 and "blocked: not on Windows" in out.stderr, out.stderr[-2000:]
