"""Every skeleton convention in the shared mocap folders auto-detected through the one naming table, units from
the skeleton when nothing declares them, the same clips renamed to unprefixed HumanIK names in centimetres and
in metres (made here), and rig mapping JSON files that are not one (clear errors naming the file)."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from armnet.bvh import read_bvh
from armnet.mocap import load_bvh_body_motion
from armnet.skeletons import RigMap, rig_for, unit_from_skeleton


def _dirs():
    return [Path(d) for d in (os.environ.get("ARMNET_MOCAP_DIR"), os.environ.get("ARMNET_MOCAP_EXTRA_DIR")) if d]


def _families():
    """One file per family folder (bandai, cmu_daz, cmu_asf, ...) of every mocap folder."""
    out = {}
    for d in _dirs():
        for f in sorted(d.rglob("*.bvh")):
            out.setdefault(f"{d.name}/{f.parent.name}", f)
    return out


EXPECTED = {"bandai": ("bandai", 0.01), "cmu_daz": ("daz", 0.01), "cmu_asf": ("cmu_asf", 0.0254 / 0.45)}


def test_every_shared_file_is_auto_detected(tmp_path):
    """Every file loads as ``armnet predict --bvh`` loads it (armnet.mocap.load_bvh_body_motion, detection
    included), with its convention and unit; ``armnet predict --bvh`` itself runs on one file per family."""
    files = [f for d in _dirs() for f in sorted(d.rglob("*.bvh"))]
    if not files:
        pytest.skip("ARMNET_MOCAP_DIR / ARMNET_MOCAP_EXTRA_DIR not set: real mocap tests skipped")
    from armnet import cli

    assert len(files) >= 153
    for f in files:
        name, unit = EXPECTED[f.parent.name]
        meta = load_bvh_body_motion(f).meta
        assert meta["rig"] == name and meta["unit_m"] == pytest.approx(unit), (f, meta["rig"], meta["unit_m"])
    for fam, f in _families().items():
        out = tmp_path / f"{fam.replace('/', '_')}.csv"
        assert cli.main(["predict", "--bvh", str(f), "--out", str(out), "--model", "heuristic"]) == 0, f


# HumanIK / MotionBuilder names for each family's joints
_HUMANIK = {
    "bandai": {"Hips": "Hips", "Spine": "Spine", "Chest": "Spine2", "Neck": "Neck", "Head": "Head",
               "Shoulder_L": "LeftShoulder", "UpperArm_L": "LeftArm", "LowerArm_L": "LeftForeArm",
               "Hand_L": "LeftHand", "Shoulder_R": "RightShoulder", "UpperArm_R": "RightArm",
               "LowerArm_R": "RightForeArm", "Hand_R": "RightHand"},
    "cmu_daz": {"hip": "Hips", "abdomen": "Spine", "chest": "Spine2", "neck": "Neck", "head": "Head",
                "lCollar": "LeftShoulder", "lShldr": "LeftArm", "lForeArm": "LeftForeArm", "lHand": "LeftHand",
                "rCollar": "RightShoulder", "rShldr": "RightArm", "rForeArm": "RightForeArm", "rHand": "RightHand",
                "lIndex1": "LeftHandIndex1", "lPinky1": "LeftHandPinky1", "rIndex1": "RightHandIndex1",
                "rPinky1": "RightHandPinky1", "lMid1": "LeftHandMiddle1", "rMid1": "RightHandMiddle1"},
    "cmu_asf": {"hip": "Hips", "lowerback": "Spine", "upperback": "Spine1", "thorax": "Spine2",
                "lowerneck": "Neck", "upperneck": "Neck1", "head": "Head", "lclavicle": "LeftShoulder",
                "lhumerus": "LeftArm", "lradius": "LeftForeArm", "lwrist": "LeftHand", "rclavicle": "RightShoulder",
                "rhumerus": "RightArm", "rradius": "RightForeArm", "rwrist": "RightHand"},
}


def _renamed(src: Path, out: Path, names: dict[str, str], factor: float) -> Path:
    """``src`` with joints renamed and every offset and position channel times ``factor`` (a unit change)."""
    text = src.read_text()
    head, motion = text.split("MOTION", 1)
    head = re.sub(r"((?:ROOT|JOINT)\s+)(\S+)", lambda m: m.group(1) + names.get(m.group(2), m.group(2)), head)
    head = re.sub(r"(OFFSET\s+)(\S+)\s+(\S+)\s+(\S+)",
                  lambda m: m.group(1) + " ".join(f"{float(v) * factor:.6f}" for v in m.groups()[1:]), head)
    lines = motion.strip().splitlines()
    motion_rows = [np.array(r.split(), float) for r in lines[2:]]
    cols = read_bvh(src)
    pos_cols = [k for j, ch in enumerate(cols.channels) for k, c in zip(range(cols._columns[j].start,
                                                                            cols._columns[j].stop), ch)
                if c.endswith("position")]
    rows = []
    for r in motion_rows:
        r = r.copy()
        r[pos_cols] *= factor
        rows.append(" ".join(f"{v:.6f}" for v in r))
    out.write_text(head + "MOTION\n" + "\n".join(lines[:2]) + "\n" + "\n".join(rows) + "\n")
    return out


@pytest.mark.parametrize("unit", ["cm", "m"])
def test_clips_renamed_to_unprefixed_humanik_are_detected_in_cm_and_m(tmp_path, unit):
    fams = {k.split("/")[1]: v for k, v in _families().items()}
    if not fams:
        pytest.skip("ARMNET_MOCAP_DIR not set: real mocap tests skipped")
    from armnet import cli

    for fam, src in sorted(fams.items()):
        native = EXPECTED[fam][1]
        factor = native / (0.01 if unit == "cm" else 1.0)
        path = _renamed(src, tmp_path / f"{fam}_{unit}.bvh", _HUMANIK[fam], factor)
        rig = rig_for(read_bvh(path))
        assert rig.name == "mixamo" and rig.unit_m == pytest.approx(0.01 if unit == "cm" else 1.0), (fam, rig)
        assert rig.joints["chest"] == "Spine2"
        a = load_bvh_body_motion(src)
        b = load_bvh_body_motion(path)
        if fam == "bandai":   # no fingers: the palm from the rest pose's T; positions equal the original's
            np.testing.assert_allclose(b.wrist["left"], a.wrist["left"], atol=1e-5)
        else:
            skip = a.meta["frames"][0]
            np.testing.assert_allclose(b.wrist["left"][skip:], a.wrist["left"], atol=1e-5)
        out = tmp_path / f"{fam}_{unit}.csv"
        assert cli.main(["predict", "--bvh", str(path), "--out", str(out), "--model", "heuristic"]) == 0
        assert out.read_text().startswith("frame,left_x")


def test_units_from_the_skeleton_and_implausible_ones():
    assert unit_from_skeleton("a.bvh", 18.0, 55.0) == 0.01
    assert unit_from_skeleton("a.bvh", 0.18, 0.52) == 1.0
    assert unit_from_skeleton("a.bvh", 3.2, 9.0) == pytest.approx(0.0254 / 0.45)
    with pytest.raises(ValueError, match="a.bvh: implausible proportions"):
        unit_from_skeleton("a.bvh", 1.0, 55.0)
    with pytest.raises(ValueError, match="a.bvh: the arm is 3000 file units"):
        unit_from_skeleton("a.bvh", 1000.0, 3000.0)


@pytest.mark.parametrize("content, message", [
    ('[1, 2]', "must be a JSON object"),
    ('{"joints": ["Chest", "Neck"]}', "'joints' must be an object"),
    ('{"joints": {"chest": 1}}', "'joints' must be an object"),
    ("[" * 100000 + "]" * 100000, "nested too deeply|not valid JSON"),
    ('{"joints": {}, "unit_m": -1}', "unit_m must be a positive number"),
    ('{"joints": {}, "unit_m": "cm"}', "unit_m must be a positive number"),
    ('{"joints": {}, "skip_frames": 1.5}', "skip_frames must be a whole number"),
    ('{"joints": {}, "skip_frames": -2}', "skip_frames must be a whole number"),
    ('{"joints": {"chest": "Spine"}}', "missing roles"),
])
def test_bad_rig_mapping_files_are_clear_errors(tmp_path, content, message):
    path = tmp_path / "rig.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=f"rig.json.*({message})"):
        RigMap.from_json(path)


def test_a_non_utf8_rig_mapping_names_the_file(tmp_path):
    path = tmp_path / "latin1.json"
    path.write_bytes('{"name": "caf\u00e9"}'.encode("latin-1"))
    with pytest.raises(ValueError, match="latin1.json: rig mapping is not UTF-8"):
        RigMap.from_json(path)


def test_predict_takes_a_bone_map_preset_file(tmp_path):
    fams = {k.split("/")[1]: v for k, v in _families().items()}
    if "bandai" not in fams:
        pytest.skip("ARMNET_MOCAP_DIR not set: real mocap tests skipped")
    from armnet import cli

    rig = rig_for(read_bvh(fams["bandai"]))
    path = tmp_path / "bandai_map.json"
    path.write_text(json.dumps(rig.to_dict()))
    out = tmp_path / "p.csv"
    assert cli.main(["predict", "--bvh", str(fams["bandai"]), "--rig", str(path), "--out", str(out),
                     "--model", "heuristic"]) == 0


def test_a_bone_map_preset_from_the_rig_panel_drives_predict(tmp_path):
    """The Rig panel's preset (armnet.rig_names.bone_map_to_dict) of a BVH-imported rig is a valid
    ``armnet predict --rig FILE``: its bones are the BVH's joints."""
    from armnet import cli, rig_names

    fams = {k.split("/")[1]: v for k, v in _families().items()}
    if "cmu_asf" not in fams:
        pytest.skip("ARMNET_MOCAP_EXTRA_DIR not set: real mocap tests skipped")
    motion = read_bvh(fams["cmu_asf"])
    names = [n for n, e in zip(motion.names, motion.is_end) if not e]
    det = rig_names.detect(names, {n: (motion.names[p] if p >= 0 else None)
                                   for n, p, e in zip(motion.names, motion.parents, motion.is_end) if not e})
    path = tmp_path / "asf_map.json"
    path.write_text(json.dumps(rig_names.bone_map_to_dict(det.mapping, "asf")))
    assert rig_names.read_bone_map(path) == {r: b for r, b in det.mapping.items() if r in rig_names.ROLES}
    rig = rig_for(motion, path)
    assert rig.name == "asf" and rig.unit_m == pytest.approx(0.0254 / 0.45)
    out = tmp_path / "p.csv"
    assert cli.main(["predict", "--bvh", str(fams["cmu_asf"]), "--rig", str(path), "--out", str(out),
                     "--model", "heuristic"]) == 0
    bad = tmp_path / "bad_map.json"
    bad.write_text('{"bones": {"elbow": "x"}}')
    with pytest.raises(ValueError, match="bad_map.json: unknown roles"):
        rig_names.read_bone_map(bad)
