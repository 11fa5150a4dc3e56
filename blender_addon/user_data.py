"""Where the add-on keeps the user's files (takes, saved users, bone-map presets): a data folder that survives
uninstalling and upgrading the extension. Blender deletes the extension's own user folder on uninstall, so
nothing the user made is kept there. The data folder is, in order:

1. the scene's *Data folder* (Record panel; saved in the .blend, so it survives a reinstall; ``//`` is
   relative to the .blend, e.g. ``//ArmNet`` beside it);
2. the preferences' *Data folder* (user-wide);
3. the environment variable ``ARMNET_DATA_DIR``;
4. the user-wide default: ``$XDG_DATA_HOME/armnet`` (``~/.local/share/armnet``) on Linux,
   ``%APPDATA%\\ArmNet`` on Windows, ``~/Library/Application Support/ArmNet`` on macOS.

Inside it: ``takes/`` (unless the preferences' *Takes folder* overrides it), ``users/``, ``bone_maps/``.
Files an earlier version left in the extension's user folder are found by :func:`legacy_files` and moved by
:func:`move_legacy`.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import bpy

KINDS = ("takes", "users", "bone_maps")
#: What each kind's files look like in the old location (a take is a folder named <name>.take).
_PATTERNS = {"takes": "*.take", "users": "*.json", "bone_maps": "*.json"}


def default_folder() -> Path:
    """The user-wide default data folder (ARMNET_DATA_DIR, else the platform's per-user data folder)."""
    env = os.environ.get("ARMNET_DATA_DIR")
    if env:
        return Path(env).expanduser()
    home = Path.home()
    if sys.platform == "win32":
        return Path(os.environ.get("APPDATA") or home / "AppData" / "Roaming") / "ArmNet"
    if sys.platform == "darwin":
        return home / "Library" / "Application Support" / "ArmNet"
    return Path(os.environ.get("XDG_DATA_HOME") or home / ".local" / "share") / "armnet"


def _prefs(context):
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon else None


def data_folder(context=None) -> Path:
    """The data folder in force for ``context``'s scene (see the module docstring); not created."""
    context = context or bpy.context
    s = getattr(getattr(context, "scene", None), "armnet", None)
    p = _prefs(context)
    for chosen in (getattr(s, "data_folder", ""), getattr(p, "data_folder", "")):
        if chosen and chosen.strip():
            return Path(bpy.path.abspath(chosen.strip())).expanduser()
    return default_folder()


def folder(kind: str, context=None, create: bool = True) -> Path:
    """``<data folder>/<kind>`` (takes: the preferences' Takes folder when set), created unless ``create`` is
    False."""
    if kind not in KINDS:
        raise ValueError(f"unknown user data kind {kind!r}; one of {KINDS}")
    context = context or bpy.context
    p = _prefs(context)
    path = data_folder(context) / kind
    if kind == "takes" and p is not None and p.takes_folder.strip():
        path = Path(bpy.path.abspath(p.takes_folder.strip())).expanduser()
    if create:
        path.mkdir(parents=True, exist_ok=True)
    return path


def legacy_folder(kind: str) -> Path | None:
    """The extension's own user folder for ``kind`` (deleted by Blender on uninstall), or None."""
    try:
        return Path(bpy.utils.extension_path_user(__package__, path=kind, create=False))
    except (ValueError, RuntimeError):
        return None


def legacy_files(context=None) -> dict[str, list[Path]]:
    """The takes, users and bone maps still in the old location, by kind (only kinds that have any)."""
    out = {}
    for kind in KINDS:
        old = legacy_folder(kind)
        if old is None or not old.is_dir():
            continue
        try:
            if old.resolve() == folder(kind, context, create=False).resolve():
                continue
        except OSError:
            pass
        hits = sorted(old.glob(_PATTERNS[kind]))
        if hits:
            out[kind] = hits
    return out


def move_legacy(context=None) -> tuple[list[Path], list[str]]:
    """Move everything :func:`legacy_files` finds into the data folder. A name already taken there is left in
    place and reported. Returns (the new paths, the problems)."""
    moved, problems = [], []
    for kind, paths in legacy_files(context).items():
        target_dir = folder(kind, context)
        for src in paths:
            dst = target_dir / src.name
            if dst.exists():
                problems.append(f"{dst} exists: {src.name} left in {src.parent}")
                continue
            try:
                shutil.move(str(src), str(dst))
            except OSError as exc:
                problems.append(f"{src.name}: {exc}")
                continue
            moved.append(dst)
    return moved, problems
