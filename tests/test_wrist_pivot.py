"""The wrist pivot (armnet.wrist_pivot, ``armnet pivot``): the hand sensor's offset to the wrist measured from a
few seconds of the emulated subject waving a hand about a resting forearm, through virtual FASTRAK sensors with
their imperfections and a re-attached sensor, and through a real take on disk."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from armnet.body import THESIS_USERS, SensorOffset, part_poses
from armnet.cli import main as cli
from armnet.motion import wrist_pivot_motion
from armnet.takes import TakeLabels, open_take, write_take_from_track
from armnet.virtual_sensors import Imperfections, sensor_track
from armnet.wrist_pivot import PivotError, fit_pivot, offset_from_pivot, turn_spread_deg

REATTACHED = Imperfections(distortion_m=0.0, reattach_offset_m=0.015)  # the room's error would move c only


def _capture(side="right", seed=0, imperfections=REATTACHED, **motion):
    m = wrist_pivot_motion(THESIS_USERS["B"], side=side, seed=seed, **motion)
    cap = sensor_track(m, imperfections=imperfections, seed=seed + 10)
    station = next(k for k, p in cap.calibration.stations.items() if p == f"{side}_hand")
    return cap, station


def _wrist_error_m(cap, station, cal, side="right") -> float:
    pos = cap.to_world(part_poses({station: cap.track.stations[station]}, cal)[f"{side}_hand"]).pos
    return float(np.linalg.norm(pos - cap.motion.wrist[side], axis=1).mean())


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pivot_puts_a_reattached_hand_sensor_back_on_the_wrist(side, seed):
    cap, station = _capture(side, seed)
    part = f"{side}_hand"
    off = cap.calibration.offset(part)
    offsets = dict(cap.calibration.offsets)
    offsets[part] = SensorOffset(off.axes, off.offset_m + np.array([0.02, -0.015, 0.01]))  # the grip of another day
    worn = replace(cap.calibration, offsets=offsets)
    fit = fit_pivot(cap.track.stations[station])
    new = offset_from_pivot(worn, part, fit)
    before = _wrist_error_m(cap, station, worn, side)
    after = _wrist_error_m(cap, station, new, side)
    # what is left is the motion's own imperfection: a pivot 5 mm off the wrist and a forearm drifting 2 mm
    assert before > 0.015 and after < 0.009, (before, after)
    assert fit.rms_m < 0.006 and fit.spread_deg[1] > 8.0
    assert np.allclose(new.offset(part).axes, worn.offset(part).axes)
    others = {p for p in new.stations.values() if p != f"{side}_hand"}
    assert all(np.array_equal(new.offset(p).offset_m, worn.offset(p).offset_m) for p in others)


def test_an_ideal_pivot_gives_the_offset_exactly_whatever_the_mounting_turn():
    cap, station = _capture(seed=3, imperfections=Imperfections(0.0, 0.0, 0.0, 1.5, 0.015, np.radians(8.0), 0.0),
                            centre_offset_m=0.0, forearm_drift_m=0.0)
    new = offset_from_pivot(cap.calibration, "right_hand", fit_pivot(cap.track.stations[station]))
    assert _wrist_error_m(cap, station, new) < 1e-6 < _wrist_error_m(cap, station, cap.calibration)


def test_motion_that_cannot_fix_the_wrist_is_refused_with_the_reason():
    cap, station = _capture(seed=4)
    poses = cap.track.stations[station]
    with pytest.raises(PivotError, match="pivot T: 10 usable samples"):
        fit_pivot(type(poses)(poses.pos[:10], poses.rot[:10]), what="pivot T")
    one_axis = wrist_pivot_motion(THESIS_USERS["B"], seed=4)
    flat = type(one_axis.hand["right"])(np.repeat(one_axis.wrist["right"][:1], len(one_axis), 0),
                                        one_axis.hand["right"].rot[:1].repeat(len(one_axis), 0))
    with pytest.raises(PivotError, match="hardly turned"):
        fit_pivot(flat)
    from armnet.rotations import rot_x

    swing = np.radians(30.0) * np.sin(np.linspace(0, 6 * np.pi, len(one_axis)))
    hinge = type(poses)(np.repeat(one_axis.wrist["right"][:1], len(one_axis), 0), rot_x(swing))
    with pytest.raises(PivotError, match="one axis only"):
        fit_pivot(hinge)
    with pytest.raises(ValueError, match="torso is not a hand"):
        offset_from_pivot(cap.calibration, "torso", fit_pivot(poses))
    moving = _capture(seed=4, imperfections=Imperfections.none(), forearm_drift_m=0.05)
    with pytest.raises(PivotError, match="the wrist moved"):
        fit_pivot(moving[0].track.stations[moving[1]])
    nan = poses.pos.copy()
    nan[::2] = np.nan  # dropped samples are skipped, not fitted
    fit = fit_pivot(type(poses)(nan, poses.rot))
    assert fit.frames_given == len(poses.pos) and fit.frames <= (len(poses.pos) + 1) // 2


def test_turn_spread_is_the_turns_standard_deviation_about_each_axis():
    from armnet.rotations import rot_x, rot_z

    a = np.radians(np.random.default_rng(0).normal(0.0, 20.0, 4000))
    spread = turn_spread_deg(rot_z(np.radians(30.0))[None] @ rot_x(a))
    assert abs(spread[0] - 20.0) < 1.0 and spread[1] < 1e-6


def test_armnet_pivot_on_a_take_writes_a_calibration_the_recorder_reads(tmp_path, capsys):
    cap, station = _capture(seed=5)
    take = write_take_from_track(tmp_path / "B-pivot-1.take", cap.track, cap.calibration, TakeLabels("B", "rand", 1, 1))
    out = tmp_path / "B.json"
    assert cli(["pivot", str(take), "--part", "right_hand", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "offset O (part axes, cm)" in printed and "wrote" in printed
    saved = json.loads(out.read_text())
    from armnet.take_calibration import load_calibration_file

    cal = load_calibration_file(out)
    assert saved["user"] == "B" and saved["wrist_pivot"]["right_hand"]["take"] == "B-rand-1"
    assert _wrist_error_m(cap, station, cal) < 0.5 * _wrist_error_m(cap, station, cap.calibration)
    direct = offset_from_pivot(cap.calibration, "right_hand", fit_pivot(cap.track.stations[station]))
    np.testing.assert_allclose(cal.offset("right_hand").offset_m, direct.offset("right_hand").offset_m, atol=2e-4)
    assert open_take(take).complete


def test_armnet_pivot_names_the_take_when_it_cannot(tmp_path, capsys):
    cap, _ = _capture(seed=6, imperfections=Imperfections.none(), forearm_drift_m=0.05)
    take = write_take_from_track(tmp_path / "B-rand-2.take", cap.track, cap.calibration, TakeLabels("B", "rand", 2, 1))
    assert cli(["pivot", str(take), "--part", "left_hand"]) == 2  # the left hand did not wave: it did not turn
    err = capsys.readouterr().err
    assert "B-rand-2.take station" in err and "left_hand" in err
    assert cli(["pivot", str(tmp_path / "missing.take")]) == 2


def test_pivot_end_to_end_from_the_emulator_through_armnet_record(tmp_path, capsys):
    """``armnet record`` from the in-process emulator doing the wrist pivot (``motion=wrist_pivot``, counted on the
    device's clock), then ``armnet pivot`` with a saved calibration: the right hand's offset lands near where the
    emulated sensor sits (its placement), from the default offset 1 cm+ away."""
    from armnet.body import Calibration
    from armnet.take_calibration import load_calibration_file
    from armnet.virtual_sensors import Placement

    start = Calibration(THESIS_USERS["B"], {1: "torso", 2: "head", 3: "right_hand", 4: "left_hand"},
                        {"right_hand": SensorOffset(offset_m=np.array([0.01, 0.06, -0.02]))})
    user = tmp_path / "B.json"
    user.write_text(json.dumps({"user": "B", "calibration": start.to_dict()}))
    take = tmp_path / "B-rand-1.take"
    assert cli(["record", "--port", "fastrak://?stations=4&motion=wrist_pivot", "--seconds", "6", "--items",
                "2,11,1", "--out", str(take)]) == 0
    out = tmp_path / "B-pivot.json"
    assert cli(["pivot", str(take), "--calibration", str(user), "--out", str(out)]) == 0
    capsys.readouterr()
    truth = Placement().offsets["right_hand"]
    o = load_calibration_file(out).offset("right_hand").offset_m
    assert np.linalg.norm(o - truth) < 0.012 < np.linalg.norm(start.offset("right_hand").offset_m - truth)
