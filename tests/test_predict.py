"""``armnet predict`` and ``armnet convert-bvh``: the live pipeline over BVH files, CSV and take outputs."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
import pytest

from armnet import cli
from armnet.body import Calibration
from armnet.ik import mirror_points
from armnet.mocap import load_bvh_body_motion, mocap_files
from armnet.commands.predict import HEADER, load_default_predictor, predict_elbows
from armnet.rotations import apply
from armnet.takes import open_take

FIXTURE = Path(__file__).parent / "fixtures" / "synthetic" / "daz_like.bvh"


class OraclePredictor:
    """Returns the true elbows (torso frame, right-arm canonical) of a known motion: the pipeline must then
    reproduce the BVH's own elbows."""

    name = "oracle"

    def __init__(self, motion):
        self.truth = {}
        for side in ("right", "left"):
            rel = apply(np.swapaxes(motion.torso.rot, 1, 2), motion.elbow[side] - motion.torso.pos)
            self.truth[side] = rel if side == "right" else mirror_points(rel)
        self.calls = []

    def predict_elbow(self, hand_pos, hand_rot, measurements, *, stream, t=None):
        self.calls.append((stream, None if t is None else np.asarray(t)))
        return self.truth[stream]

    def reset(self):
        pass


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def test_predict_reproduces_the_bvh_elbows_with_a_perfect_predictor():
    motion = load_bvh_body_motion(FIXTURE)
    oracle = OraclePredictor(motion)
    elbows = predict_elbows(motion, oracle)
    for side in ("left", "right"):
        np.testing.assert_allclose(elbows[side], motion.elbow[side], atol=1e-9)
    # the predictor is given the frame times, so temporal models see the BVH's real frame rate
    assert {c[0] for c in oracle.calls} == {"left", "right"}
    np.testing.assert_allclose(oracle.calls[0][1], motion.t)


def test_predict_cli_writes_one_row_per_kept_frame_in_metres(tmp_path, capsys):
    out = tmp_path / "pred.csv"
    assert cli.main(["predict", "--model", "heuristic", "--bvh", str(FIXTURE), "--out", str(out)]) == 0
    assert "16 frames, predictor heuristic; elbow error against the BVH's own elbows: mean" in capsys.readouterr().out
    header, rows = read_csv(out)
    assert tuple(header) == HEADER == ("frame", "left_x", "left_y", "left_z", "right_x", "right_y", "right_z")
    np.testing.assert_array_equal(rows[:, 0], np.arange(8, 24))  # CMU Daz T-pose + blend frames 0-7 absent
    motion = load_bvh_body_motion(FIXTURE)
    for side, cols in (("left", slice(1, 4)), ("right", slice(4, 7))):
        # the elbow is an upper arm's length from the BVH shoulder (metres, BVH world axes)
        dist = np.linalg.norm(rows[:, cols] - motion.shoulder[side], axis=1)
        np.testing.assert_allclose(dist, 0.28, atol=2e-6)
        # and the predicted arm reaches the wrist
        np.testing.assert_allclose(np.linalg.norm(rows[:, cols] - motion.wrist[side], axis=1), 0.25, atol=2e-6)


def test_predict_default_model_and_skip_override(tmp_path):
    out = tmp_path / "p.csv"
    assert cli.main(["predict", "--bvh", str(FIXTURE), "--out", str(out), "--skip-frames", "0"]) == 0
    _, rows = read_csv(out)
    np.testing.assert_array_equal(rows[:, 0], np.arange(24))
    assert np.all(np.isfinite(rows))
    assert load_default_predictor(None) is not None


def test_predict_reports_a_malformed_bvh_with_file_and_line(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text(FIXTURE.read_text().replace("OFFSET 0 25 0", "OFFSET 0 x 0"))
    assert cli.main(["predict", "--bvh", str(bad), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:" in err and "expected a number" in err
    assert not (tmp_path / "o.csv").exists()


def test_convert_bvh_writes_a_take_that_decodes_back_to_the_sensors(tmp_path):
    from armnet.commands.convert_bvh import convert

    path = convert(FIXTURE, tmp_path, arm="right", imperfect=False)
    take = open_take(path)
    assert path.name == "unknown-daz.like-1.take" and take.labels.user == "unknown"
    assert take.stations == {1: "torso", 2: "head", 3: "right_hand", 4: "right_upper_arm"}
    calibration = Calibration.from_dict(take.header["calibration"])
    motion = load_bvh_body_motion(FIXTURE)
    assert abs(calibration.measurements.upper_arm_m - 0.28) < 1e-9
    # station 3's positions in the take (cm) put the hand at the wrist through the calibration
    rows = take.station_rows(3)
    assert len(rows) == len(motion)
    from armnet.body import part_poses
    from armnet.poses import Poses
    from armnet.rotations import matrix_from_quaternion

    poses = {s: Poses(take.station_rows(s)["pos"] / 100.0, matrix_from_quaternion(take.station_rows(s)["quat"]))
             for s in take.stations}
    hand = part_poses(poses, calibration)["right_hand"]
    tx = take.header["extra"]["transmitter_in_bvh_world_m"]
    world = apply(np.array(tx["rot"]), hand.pos) + np.array(tx["pos"])
    np.testing.assert_allclose(world, motion.wrist["right"], atol=1e-9)


def test_predict_is_the_spine_over_the_frames_of_the_converted_take(tmp_path):
    """One path: predict's elbows are what the spine's one solve (live's and the bake's) gives over the complete
    frames of the take convert-bvh writes from the same BVH, in that take's stage frame."""
    from armnet.commands.convert_bvh import convert
    from armnet.spine import solve_frames

    motion = load_bvh_body_motion(FIXTURE)
    predictor = load_default_predictor(None)
    want = predict_elbows(motion, predictor)
    take = open_take(convert(FIXTURE, tmp_path, imperfect=False))
    calibration = take.calibration()
    frames = take.frames([s for s, part in take.stations.items() if part in ("torso", "right_hand", "left_hand")])
    assert len(frames) == len(motion)
    predictor.reset()
    body = solve_frames(None, frames, calibration, predictor)
    assert body.rig is None
    # the take carries the stage anchor the spine takes from its first frame
    np.testing.assert_allclose(take.stage_anchor().pos, body.anchor.pos, atol=1e-12)
    np.testing.assert_allclose(take.stage_anchor().rot, body.anchor.rot, atol=1e-12)
    tx = take.header["extra"]["transmitter_in_bvh_world_m"]
    torso = body.parts["torso"]
    for side in ("left", "right"):
        got = apply(np.array(tx["rot"]), apply(torso.rot, body.arms[side].elbow) + torso.pos) + np.array(tx["pos"])
        np.testing.assert_allclose(got, want[side], atol=1e-6)


def test_convert_bvh_cli_with_imperfections(tmp_path, capsys):
    assert cli.main(["convert-bvh", str(FIXTURE), "--out", str(tmp_path / "x.take"), "--seed", "3"]) == 0
    take = open_take(tmp_path / "x.take")
    assert len(take.stations) == 6 and take.header["extra"]["imperfect"] is True
    t = take.station_rows(1)["arrival_s"]
    np.testing.assert_allclose(np.diff(t), 6 / 120.0, atol=1e-9)  # 120 Hz shared by six stations


# ------------------------------------------------------------------------------------------- real mocap


def test_predict_runs_on_every_mocap_file():
    root = os.environ.get("ARMNET_MOCAP_DIR")
    if not root or not Path(root).is_dir():
        pytest.skip("ARMNET_MOCAP_DIR not set: real mocap tests skipped")
    predictor = load_default_predictor(None)
    errors = []
    for f in mocap_files(root):
        motion = load_bvh_body_motion(f.path)
        elbows = predict_elbows(motion, predictor)
        for side in ("left", "right"):
            e = elbows[side]
            assert e.shape == (len(motion), 3) and np.all(np.isfinite(e)), f.path
            errors.append(np.linalg.norm(e - motion.elbow[side], axis=1).mean())
    # whatever the predictor, its elbows belong to the same bodies: within a forearm of the truth on average
    assert np.mean(errors) < 0.10, np.mean(errors)


def test_predict_cli_on_a_real_cmu_file(tmp_path):
    root = os.environ.get("ARMNET_MOCAP_DIR")
    if not root or not (Path(root) / "cmu_daz" / "14_07.bvh").exists():
        pytest.skip("ARMNET_MOCAP_DIR not set: real mocap tests skipped")
    out = tmp_path / "p.csv"
    assert cli.main(["predict", "--bvh", str(Path(root) / "cmu_daz" / "14_07.bvh"), "--out", str(out)]) == 0
    _, rows = read_csv(out)
    assert rows[0, 0] == 8 and np.all(np.diff(rows[:, 0]) == 1)


def test_a_file_shorter_than_its_skipped_frames_is_refused(tmp_path, capsys):
    text = FIXTURE.read_text()
    head, motion = text.split("MOTION\n")
    lines = motion.splitlines()
    short = tmp_path / "short.bvh"
    short.write_text(head + "MOTION\nFrames: 5\n" + "\n".join(lines[1:7]) + "\n")
    assert cli.main(["predict", "--bvh", str(short), "--out", str(tmp_path / "o.csv")]) == 2
    assert f"{short}: skipping 8 frames leaves none of 5" in capsys.readouterr().err
