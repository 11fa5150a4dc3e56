"""Where Blender versions differ (4.2 ... 5.x): actions with slots and layers (4.4+), ``Action.fcurves`` gone in
5.0, ``fcurves.new(group_name=...)`` only on 5.0 channelbags. Everything else in the add-on uses this module."""

from __future__ import annotations

import bpy

LAYERED_ACTIONS = bpy.app.version >= (4, 4, 0)


def assign_action(obj, action):
    """Assign ``action`` to ``obj`` and return the slot it animates (None before 4.4)."""
    ad = obj.animation_data or obj.animation_data_create()
    ad.action = action
    if not LAYERED_ACTIONS:
        return None
    slot = ad.action_slot
    if slot is None:
        slot = next((s for s in action.slots if s.target_id_type == 'OBJECT'), None) or \
            action.slots.new(id_type='OBJECT', name=obj.name)
        ad.action_slot = slot
    return slot


def channelbag(action, slot):
    """The channel bag holding ``slot``'s F-curves (created when missing); the action itself before 4.4."""
    if not LAYERED_ACTIONS:
        return action
    layer = action.layers[0] if action.layers else action.layers.new("Layer")
    strip = layer.strips[0] if layer.strips else layer.strips.new(type='KEYFRAME')
    return strip.channelbag(slot, ensure=True)


def fcurves(action, slot=None):
    """Every F-curve of ``action`` (of ``slot``, or of all slots)."""
    if not LAYERED_ACTIONS:
        return list(action.fcurves)
    out = []
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                if slot is None or bag.slot == slot:
                    out.extend(bag.fcurves)
    return out


def new_fcurve(bag, data_path: str, index: int, group: str):
    """A new F-curve in ``bag`` (from :func:`channelbag`) in the group ``group``."""
    if not LAYERED_ACTIONS:
        return bag.fcurves.new(data_path, index=index, action_group=group)
    try:
        return bag.fcurves.new(data_path, index=index, group_name=group)
    except TypeError:  # 4.4 / 4.5 channelbags have no group_name
        fc = bag.fcurves.new(data_path, index=index)
        grp = bag.groups.get(group) or bag.groups.new(group)
        fc.group = grp
        return fc


def find_fcurve(action, slot, data_path: str, index: int):
    for fc in fcurves(action, slot):
        if fc.data_path == data_path and fc.array_index == index:
            return fc
    return None


def remove_fcurves(action, slot, data_paths: set[str]) -> None:
    """Remove the F-curves whose data path is in ``data_paths`` (before a re-bake)."""
    if not LAYERED_ACTIONS:
        for fc in [f for f in action.fcurves if f.data_path in data_paths]:
            action.fcurves.remove(fc)
        return
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                if slot is None or bag.slot == slot:
                    for fc in [f for f in bag.fcurves if f.data_path in data_paths]:
                        bag.fcurves.remove(fc)


# ------------------------------------------------------------------------------------------ bundled wheels
def _wheel_tags(filename: str) -> tuple[str, str, str, str]:
    """(distribution, python tag, abi tag, platform tag) of a wheel file name."""
    parts = filename[:-4].split("-")
    return parts[0], parts[-3], parts[-2], parts[-1]


def _installed_python_tags(dist_name: str) -> set[str] | None:
    """The Python tags of the installed wheel of ``dist_name`` (None when it is not installed)."""
    from importlib import metadata

    try:
        text = metadata.distribution(dist_name).read_text("WHEEL") or ""
    except metadata.PackageNotFoundError:
        return None
    return {line.split(":", 1)[1].strip().split("-")[0] for line in text.splitlines() if line.startswith("Tag:")}


def ensure_matching_wheels(addon_dir, cache_dir) -> list[str]:
    """Blender 4.2.0 installs every bundled wheel whatever its Python tag (4.2.1 and later skip the wheels of
    other Pythons), so of the cp311 and cp313 onnxruntime wheels the last one wins and its binary does not load
    (``No module named 'onnxruntime.capi.onnxruntime_pybind11_state'``). For each bundled binary wheel built for
    this Python whose distribution is installed from another Python's wheel, unpack the right one into
    ``cache_dir`` (once) and put that first on ``sys.path``. Returns the wheel names unpacked or reused."""
    import sys
    import zipfile
    from pathlib import Path

    here = f"cp{sys.version_info[0]}{sys.version_info[1]}"
    used = []
    for whl in sorted(Path(addon_dir, "wheels").glob("*.whl")):
        dist, py, _abi, _plat = _wheel_tags(whl.name)
        if py != here:
            continue
        tags = _installed_python_tags(dist)
        if tags is None or here in tags:
            continue
        target = Path(cache_dir) / whl.stem
        stamp = target / ".unpacked"
        if not stamp.is_file():
            target.mkdir(parents=True, exist_ok=True)
            with zipfile.ZipFile(whl) as zf:
                zf.extractall(target)
            stamp.write_text(whl.name)
        if str(target) not in sys.path:
            sys.path.insert(0, str(target))
        top = dist.lower().replace("-", "_")
        for name in [m for m in sys.modules if m == top or m.startswith(top + ".")]:
            del sys.modules[name]  # a half-imported wrong binary must not stay cached
        used.append(whl.name)
    if used:
        from importlib import invalidate_caches

        invalidate_caches()
    return used
