"""Run the built ArmNet extension inside Blender-as-a-module (bpy), for the Blender tests, the demo and the
benchmark. Import this BEFORE ``bpy``: it points Blender's user folder at a throwaway directory (so installing the
extension never touches a real Blender configuration) unless ``BLENDER_USER_RESOURCES`` is already set, and the
add-on's data folder likewise (``ARMNET_DATA_DIR``).

    from tools import blender_ext_session as ext   # or: import blender_ext_session (tools/ on sys.path)
    zip_path = ext.extension_zip()                 # dist/armnet-<version>-linux_x64.zip, built when missing
    mod = ext.install(zip_path)                    # installed with Blender's own operator and enabled
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_THROWAWAY: list[str] = []   # the folders made here, removed at exit (an installed extension is ~200 MB)


def remove_throwaway() -> None:
    """Remove the throwaway folders this module made (at exit; also before the 4.2 line's early exit)."""
    import shutil

    while _THROWAWAY:
        shutil.rmtree(_THROWAWAY.pop(), ignore_errors=True)


for _var, _prefix in (("BLENDER_USER_RESOURCES", "armnet-blender-user-"),
                      ("ARMNET_DATA_DIR", "armnet-data-")):   # the add-on's user-wide data folder (takes, users)
    if _var not in os.environ:
        os.environ[_var] = tempfile.mkdtemp(prefix=_prefix)
        _THROWAWAY.append(os.environ[_var])
if _THROWAWAY:
    import atexit

    atexit.register(remove_throwaway)

REPO = "user_default"
EXT_ID = tomllib.loads((ROOT / "blender_manifest.toml").read_text())["id"]
MODULE = f"bl_ext.{REPO}.{EXT_ID}"


def platform_tag() -> str:
    import platform

    machine = platform.machine().lower()
    if sys.platform.startswith("linux"):
        return "linux_x64"
    if sys.platform == "win32":
        return "windows_x64"
    if sys.platform == "darwin" and machine in ("arm64", "aarch64"):
        return "macos_arm64"
    raise RuntimeError(f"no ArmNet extension build for {sys.platform}/{machine}")


def extension_zip(build_if_missing: bool = True) -> Path:
    """The zip for this platform from dist/ (ARMNET_EXTENSION_ZIP overrides); built when missing."""
    env = os.environ.get("ARMNET_EXTENSION_ZIP")
    if env:
        return Path(env)
    version = tomllib.loads((ROOT / "blender_manifest.toml").read_text())["version"]
    tag = platform_tag()
    path = ROOT / "dist" / f"{EXT_ID}-{version}-{tag}.zip"
    if build_if_missing and (not path.exists() or _sources_newer_than(path)):
        subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"), "--platform",
                        tag.replace("_", "-")], check=True)
    if not path.exists():
        raise FileNotFoundError(f"{path} missing: run `make extension`")
    return path


def _sources_newer_than(path: Path) -> bool:
    """True if the add-on, armnet or the manifest changed after ``path`` was built."""
    built = path.stat().st_mtime
    sources = [ROOT / "blender_manifest.toml", ROOT / "pyproject.toml"]
    for folder in ("blender_addon", "armnet"):
        sources += [p for p in (ROOT / folder).rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    return any(p.stat().st_mtime > built for p in sources)


def install(zip_path: Path | str):
    """Install the zip into Blender's user repository with Blender's own operator and enable it; returns the
    add-on's package module."""
    import importlib

    import bpy

    if MODULE not in bpy.context.preferences.addons:
        result = bpy.ops.extensions.package_install_files(filepath=str(Path(zip_path).resolve()), repo=REPO,
                                                          enable_on_install=True)
        if result != {'FINISHED'} or MODULE not in bpy.context.preferences.addons:
            raise RuntimeError(f"installing {zip_path} failed: {result}")
    return importlib.import_module(MODULE)


def extension_site_packages() -> Path:
    """Where Blender installed the extension's wheels."""
    import bpy

    base = Path(bpy.utils.user_resource('EXTENSIONS')) / ".local" / "lib"
    hits = sorted(base.glob("python3*/site-packages"))
    if not hits:
        raise FileNotFoundError(f"no wheel site-packages under {base}")
    return hits[0]


def enable(default_set: bool = True):
    import addon_utils

    return addon_utils.enable(MODULE, default_set=default_set)


def disable() -> None:
    import addon_utils

    addon_utils.disable(MODULE, default_set=True)


def submodule(name: str):
    import importlib

    return importlib.import_module(f"{MODULE}.{name}")


EXIT_STATUS = [0]


def exit_cleanly_on_old_bpy() -> None:
    """bpy 4.2 as a module crashes at process exit (SIGSEGV in ``bpy_class_free`` from ``~SpaceType``, after
    Python is finalised) once an add-on registered panels; a real Blender does not. There, end the process from
    ``atexit`` (after Python's own clean-up) with ``EXIT_STATUS[0]``, skipping the C exit handlers."""
    import atexit

    import bpy

    if bpy.app.version[:2] != (4, 2):
        return

    def _exit():
        sys.stdout.flush()
        sys.stderr.flush()
        remove_throwaway()
        os._exit(EXIT_STATUS[0])

    atexit.register(_exit)
