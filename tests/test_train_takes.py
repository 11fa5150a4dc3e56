"""python -m training train --takes / --from-model: real takes (virtual sensors on procedural thesis motion, a
training session's four stations with the upper-arm sensor), real torch training, ONNX read back by onnxruntime."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armnet import model as armodel
from armnet.body import THESIS_USERS
from armnet.motion import task_motion
from armnet.takes import TakeError, TakeLabels, write_take_from_track
from armnet.virtual_sensors import Imperfections, sensor_track
from training.__main__ import main as training_main
from training.takes_data import load_take_data, split_arms

SESSION_PARTS = ("torso", "head", "right_hand", "right_upper_arm")  # a thesis training session's four receivers


def _write(folder, user, task, run, parts=SESSION_PARTS, seconds=12.0, session=1):
    motion = task_motion(task, THESIS_USERS[user], seed=run, duration_s=seconds, rate_hz=60.0)
    cap = sensor_track(motion, imperfections=Imperfections(rate_hz=30.0), seed=run, parts=parts,
                       stations={i + 1: p for i, p in enumerate(parts)})
    lab = TakeLabels(user, task, run, session)
    return write_take_from_track(folder / f"{lab.name}.take", cap.track, cap.calibration, lab)


@pytest.fixture(scope="module")
def takes(tmp_path_factory):
    d = tmp_path_factory.mktemp("takes")
    for run in (1, 2, 3):
        _write(d, "B", "rot", run)
    _write(d, "B", "rand", 1)
    _write(d, "C", "rot", 1)
    return d


def test_select_uses_thesis_set_names_and_reports_what_it_read(takes):
    td = load_take_data(takes, ["B-rot-1,2"], progress=False)
    assert sorted(td.takes) == ["B-rot-1", "B-rot-2"]
    assert td.users == ["B"] and td.tasks == ["rot"] and td.sessions == [1]
    assert td.frames == sum(len(a) for a in td.arms) and td.frames > 500
    assert td.cleaning.kept == td.frames
    # the ground truth is the upper-arm sensor's elbow: at the user's upper-arm length from the shoulder
    a = td.arms[0]
    assert np.allclose(np.linalg.norm(a.elbow - a.shoulder, axis=1), a.measurements.upper_arm_m, atol=1e-6)
    both = load_take_data(takes, ["all-rot-1"], progress=False)
    assert sorted(both.takes) == ["B-rot-1", "C-rot-1"]
    with pytest.raises(TakeError, match="no takes in set"):
        load_take_data(takes, ["D-rot-1"], progress=False)


def test_a_take_without_upper_arm_sensor_is_refused_by_name(tmp_path):
    _write(tmp_path, "B", "rot", 1, parts=("torso", "head", "right_hand", "left_hand"))
    with pytest.raises(TakeError, match=r"B-rot-1\.take.*upper-arm"):
        load_take_data(tmp_path, progress=False)


def test_split_arms_holds_out_whole_blocks_without_overlap(takes):
    td = load_take_data(takes, ["B-rot-1,2,3"], progress=False)
    rest, held = split_arms(td.arms, 0.2, np.random.default_rng(0))
    key = lambda arms: {(a.labels["take"], a.labels["side"], round(float(t), 6)) for a in arms for t in a.t}  # noqa
    assert held and rest and not key(rest) & key(held)
    n_held = sum(len(a) for a in held)
    assert 0.05 < n_held / td.frames < 0.4


def test_train_from_takes_writes_model_with_its_data_in_the_metadata(takes, tmp_path, capsys):
    out = tmp_path / "m.onnx"
    assert training_main(["train", "--takes", str(takes), "--select", "B-rot-1,2", "--kind", "frame",
                          "--hidden", "32", "32", "--epochs", "3", "--out", str(out), "--progress-json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith("{")]
    assert lines[0]["event"] == "data" and [x["epoch"] for x in lines if x["event"] == "epoch"] == [1, 2, 3]
    assert lines[-1]["event"] == "done" and lines[-1]["model"] == str(out)
    pred = armodel.OnnxPredictor(out)
    tr = pred.meta["training"]
    assert tr["users"] == ["B"] and tr["tasks"] == ["rot"] and tr["sessions"] == [1]
    assert sorted(tr["data"]["takes"]) == ["B-rot-1", "B-rot-2"] and tr["frames"] > 500
    assert tr["cleaning"]["kept"] == tr["frames"] and tr["data"]["sets"] == ["B-rot-1,2"]
    assert out.with_suffix(".curves.png").stat().st_size > 1000
    td = load_take_data(takes, ["B-rot-3"], progress=False)
    el = pred.predict_elbow(td.arms[0].hand_pos, td.arms[0].hand_rot, td.arms[0].measurements, t=td.arms[0].t)
    assert np.isfinite(el).all() and el.shape == td.arms[0].elbow.shape


def test_personalise_shipped_model_improves_held_out_and_reports_forgetting(takes, tmp_path, monkeypatch):
    from training.personalise import load_torch

    monkeypatch.delenv("ARMNET_MOCAP_DIR", raising=False)
    net, meta = load_torch(armodel.default_model_path())  # the shipped ensemble, rebuilt and checked vs onnxruntime
    assert len(net.members) == meta["training"]["members"] * 2
    out = tmp_path / "p.onnx"
    assert training_main(["train", "--takes", str(takes), "--select", "B-both-1,2,3", "--from-model",
                          "--epochs", "4", "--out", str(out)]) == 0
    m = armodel.OnnxPredictor(out).meta
    ft, err = m["training"]["fine_tune"], m["errors"]
    assert ft["epochs"] <= 4 and m["training"]["personalised_from"]["name"] == meta["name"]
    held = err["held_out_takes"]
    assert held["after"]["with_ik"]["mean_cm"] <= held["before"]["with_ik"]["mean_cm"]
    guard = err["forgetting_guard"]
    assert "procedural" in guard["data"] and guard["before"]["n"] == guard["after"]["n"] > 500
    assert m["training"]["data"]["users"] == ["B"] and m["name"].endswith("-personal-B")


@pytest.mark.parametrize("adapt", ["bias", "last"])
def test_personalise_adapt_moves_only_the_chosen_parameters(takes, tmp_path, monkeypatch, adapt):
    """--adapt bias / last: the personalised file's initializers differ from the shipped ones only in the biases /
    each member's output layer, and the held-out takes are no worse."""
    from training.personalise import load_torch

    monkeypatch.delenv("ARMNET_MOCAP_DIR", raising=False)
    out = tmp_path / f"{adapt}.onnx"
    assert training_main(["train", "--takes", str(takes), "--select", "B-both-1,2,3", "--from-model", "--adapt",
                          adapt, "--lr", "3e-3", "--epochs", "3", "--out", str(out)]) == 0
    before = dict(load_torch(armodel.default_model_path())[0].named_parameters())
    after = dict(load_torch(out)[0].named_parameters())
    moved = {k for k in before if not np.array_equal(before[k].detach().numpy(), after[k].detach().numpy())}
    m = armodel.OnnxPredictor(out).meta
    assert m["training"]["fine_tune"]["adapt"] == adapt
    assert not m["training"]["fine_tune"]["kept_original"] and moved  # it did fine-tune
    if adapt == "bias":
        assert all(k.endswith(".bias") for k in moved)
    else:  # the last Linear of each member: the highest-numbered layer of its Sequential
        def layer(k):  # "members.0.net.4.weight" -> ("members.0.net", 4)
            stem, i = k.rsplit(".", 1)[0].rsplit(".", 1)
            return stem, int(i)

        last: dict[str, int] = {}
        for stem, i in map(layer, before):
            last[stem] = max(last.get(stem, -1), i)
        assert all(layer(k)[1] == last[layer(k)[0]] for k in moved)
    held = m["errors"]["held_out_takes"]
    assert held["after"]["with_ik"]["mean_cm"] <= held["before"]["with_ik"]["mean_cm"] + 1e-6


def test_trainable_freezes_the_rest_and_fine_tune_gives_the_flags_back():
    import torch

    from training.nets import ArmMLP, Ensemble, ThesisMLP
    from training.personalise import PersonaliseConfig, fine_tune, trainable

    net = Ensemble([ArmMLP(6, (8,), 2), ArmMLP(6, (8, 8), 2)])
    last = trainable(net, "last")
    assert {id(p) for p in last} == {id(p) for m in net.members for p in m.net[-1].parameters()}
    assert [n for n, p in net.named_parameters() if p.requires_grad] == [
        "members.0.net.2.weight", "members.0.net.2.bias", "members.1.net.4.weight", "members.1.net.4.bias"]
    trainable(net, "bias")
    assert all(p.requires_grad == n.endswith("bias") for n, p in net.named_parameters())
    with pytest.raises(ValueError, match="adapt must be one of"):
        trainable(net, "weights")
    no_bias = ThesisMLP(6, (4,), 2)
    for layer in no_bias.layers:
        layer.bias = None
    before = [p.requires_grad for p in no_bias.parameters()]
    with pytest.raises(ValueError, match="leaves no parameter"):
        trainable(no_bias, "bias")
    assert [p.requires_grad for p in no_bias.parameters()] == before  # flags untouched on refusal

    from training.data import Patterns

    rng = np.random.default_rng(0)
    x = rng.normal(size=(64, 6)).astype(np.float32)
    y = rng.normal(size=(64, 2)).astype(np.float32)
    pats = Patterns(x, y, np.ones(64, np.float32), np.arange(64) // 8)
    net = Ensemble([ArmMLP(6, (8,), 2)])
    net.members[0].net[0].weight.requires_grad_(False)  # a caller's own frozen layer stays frozen
    w0 = net.members[0].net[0].weight.detach().clone()
    fine_tune(net, pats, pats, PersonaliseConfig(max_epochs=2, adapt="bias"), weighted=False, progress=False)
    assert [p.requires_grad for p in net.parameters()] == [False, True, True, True]
    assert torch.equal(net.members[0].net[0].weight, w0)


def test_from_model_needs_takes_and_a_fine_tunable_file(tmp_path, takes):
    with pytest.raises(SystemExit, match="--takes"):
        training_main(["train", "--from-model", "--out", str(tmp_path / "x.onnx")])
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not onnx")
    with pytest.raises(SystemExit, match="bad.onnx"):
        training_main(["train", "--takes", str(takes), "--from-model", str(bad), "--out", str(tmp_path / "y.onnx")])


def test_emulator_motion_carries_an_upper_arm_station_with_the_others_imperfections():
    """``--parts torso,head,right_hand,right_upper_arm``: station 4 is the upper-arm sensor, from the motion's
    ground truth through the same virtual sensors (noise, distortion) as the hand; bad part names are refused."""
    from armnet.commands.motion_source import check_parts, load_motion

    parts = "torso,head,right_hand,right_upper_arm"
    tr = load_motion("rot", parts=parts, duration_s=5.0, seed=3)
    live = load_motion("rot", duration_s=5.0, seed=3)
    assert sorted(tr.stations) == [1, 2, 3, 4] and len(tr) == len(live)
    # stations 1-3 are the same sensors; station 4 moves with the arm (not the left hand's track)
    assert np.allclose(tr.stations[3].pos, live.stations[3].pos, atol=0.02)
    d_hand = np.linalg.norm(tr.stations[4].pos - tr.stations[3].pos, axis=1)
    assert 0.05 < d_hand.mean() < 0.6 and np.std(np.diff(tr.stations[4].pos, axis=0)) > 0
    with pytest.raises(ValueError, match="right_elbow"):
        check_parts("torso,right_elbow")


def test_upper_arm_offset_calibration_puts_the_sensor_point_on_the_bone(tmp_path):
    """A sensor strapped 2 cm off where the calibration says: the fitted offset moves the elbow of 2.4.3 step 2
    back onto the true elbow (the recorded take is not changed)."""
    from armnet.arms import sensor_elbows
    from armnet.body import body_in_torso_frame, calibrate_upper_arm_offsets
    from armnet.poses import Poses
    from armnet.takes import open_take

    parts = ("torso", "head", "right_hand", "right_upper_arm")
    motion = task_motion("rand", THESIS_USERS["B"], seed=1, duration_s=30.0, rate_hz=60.0)
    imp = Imperfections(reattach_offset_m=0.02, distortion_m=0.0, reattach_rotation_rad=0.0, position_noise_m=0.0,
                        orientation_noise_rad=0.0, measurement_error_m=0.0)
    cap = sensor_track(motion, imperfections=imp, seed=2, parts=parts, stations={i + 1: p for i, p in enumerate(parts)})
    truth = Poses(cap.motion.elbow["right"], cap.motion.hand["right"].rot).relative_to(cap.motion.torso).pos

    def err(cal):
        el = sensor_elbows(body_in_torso_frame(cap.track.stations, cal), cal.measurements, ("right",))["right"]
        return float(np.linalg.norm(el - truth, axis=1).mean())

    fitted = calibrate_upper_arm_offsets(cap.track.stations, cap.calibration)
    assert err(cap.calibration) > 0.015 and err(fitted) < 0.5 * err(cap.calibration)
    assert fitted.offset("right_hand").offset_m.tolist() == cap.calibration.offset("right_hand").offset_m.tolist()
    path = write_take_from_track(tmp_path / "B-rand-1.take", cap.track, cap.calibration, TakeLabels("B", "rand", 1))
    raw = open_take(path).calibration().offset("right_upper_arm").offset_m
    assert np.allclose(raw, cap.calibration.offset("right_upper_arm").offset_m)  # the take keeps what was recorded
    out = tmp_path / "m.onnx"
    assert training_main(["train", "--takes", str(tmp_path), "--kind", "frame", "--hidden", "16", "--epochs", "2",
                          "--calibrate-upper-arm", "--out", str(out)]) == 0
    assert armodel.OnnxPredictor(out).meta["training"]["frames"] > 500
