"""Calibrations for takes recorded without Blender (``armnet record``): a saved user file, and the sit-upright
initialisation from the take's first second (torso correction and stage anchor from the mean torso pose)."""

from __future__ import annotations

import json
from pathlib import Path

from armnet.body import Calibration, part_poses, upright_correction
from armnet.poses import Poses  # noqa: F401  (the anchor's type)

UPRIGHT_S = 1.0  # the sit-upright initialisation averages the take's first second


def load_calibration_file(path) -> Calibration:
    """A calibration JSON: the add-on's saved user file (``{"user", "calibration"}``) or a bare calibration."""
    return load_user_file(path)[1]


def load_user_file(path) -> tuple[str | None, Calibration]:
    """(the user's name, or None for a bare calibration; the calibration) of :func:`load_calibration_file`'s JSON."""
    path = Path(path)
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such calibration file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a JSON calibration ({exc})") from None
    user = None
    if isinstance(obj, dict) and isinstance(obj.get("calibration"), dict):
        user = str(obj["user"]) if obj.get("user") is not None else None
        obj = obj["calibration"]
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: expected a JSON object with a calibration")
    try:
        return user, Calibration.from_dict(obj)
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: {exc}") from None


def upright_from_records(calibration: Calibration, records, units: str) -> tuple[Calibration, Poses]:
    """Sit-upright from records (the first second of a take): the calibration with the torso correction [C]
    from the torso sensor's samples, and the stage anchor (the corrected mean torso pose)."""
    from armnet.fastrak.sensor_poses import records_to_poses
    from armnet.rig_pose import stage_anchor

    torso = next((s for s, p in calibration.stations.items() if p == "torso"), None)
    recs = [r for r in records if r.station == torso]
    if torso is None or not recs:
        raise ValueError(f"sit-upright: no records of the torso station {torso} in the first {UPRIGHT_S:g} s")
    poses = records_to_poses(recs, units)[torso]
    c = upright_correction(poses.rot, calibration.offset("torso").axes)
    cal = Calibration(calibration.measurements, calibration.stations, calibration.offsets, c)
    part = part_poses({torso: poses}, cal)["torso"]
    return cal, stage_anchor(part)
