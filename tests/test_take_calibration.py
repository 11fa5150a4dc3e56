"""``armnet record`` with a calibration: a saved user file, and sit-upright from the take's first second; the take
then carries its calibration and stage anchor, and its frames come on the device clock."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from conftest_fastrak import running_emulator, small_track

from armnet.body import THESIS_USERS, Calibration, SensorOffset
from armnet.take_calibration import load_calibration_file

STATIONS = {1: "torso", 2: "head", 3: "right_hand", 4: "left_hand"}


def _calibration():
    return Calibration(THESIS_USERS["B"], STATIONS, {p: SensorOffset(offset_m=np.zeros(3)) for p in STATIONS.values()})


def test_record_with_a_user_file_and_sit_upright(tmp_path):
    from armnet.commands import record as record_cli
    from armnet.takes import open_take

    user = tmp_path / "B.json"
    user.write_text(json.dumps({"user": "B", "calibration": _calibration().to_dict()}))
    parser = argparse.ArgumentParser()
    record_cli.add_arguments(parser)
    out = tmp_path / "B-rot-1.take"
    with running_emulator(small_track((1, 2, 3, 4), duration_s=6.0)) as emu:
        args = parser.parse_args(["--port", emu.path, "--out", str(out), "--seconds", "1.5", "--items", "2,11,1",
                                  "--calibration", str(user), "--upright"])
        assert record_cli.run(args) == 0
    take = open_take(out)
    cal = take.calibration()
    assert cal.measurements == THESIS_USERS["B"]
    assert not np.allclose(cal.torso_correction, np.eye(3))  # the emulated torso is not upright in the sensor
    anchor = take.stage_anchor()
    assert anchor is not None and np.allclose(anchor.rot[0] @ anchor.rot[0].T, np.eye(3))
    frames = take.frames()
    assert len(frames) > 60  # 2.5 s at 30 frames/s (the first second held back, then written)
    steps = np.diff(frames.index)
    assert np.median(steps) == 4 and np.all(steps % 4 == 0)  # one frame per four cycles, on the device clock


def test_bad_calibration_files_are_named(tmp_path):
    p = tmp_path / "x.json"
    with pytest.raises(ValueError, match="no such calibration file"):
        load_calibration_file(p)
    p.write_text("{nope")
    with pytest.raises(ValueError, match="x.json: not a JSON calibration"):
        load_calibration_file(p)
    p.write_text(json.dumps({"calibration": {"stations": {}}}))
    with pytest.raises(ValueError, match="x.json"):
        load_calibration_file(p)
