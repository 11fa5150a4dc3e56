"""armnet.model: model files are refused unless they declare what armnet needs; predictors behave."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
import torch

from armnet import armspec
from armnet import features as feats
from armnet import model as armodel
from armnet.arms import solve_arm
from armnet.metrics import elbow_distances
from armnet.poses import Poses
from training.export import export, metadata, to_onnx_bytes
from training.nets import ArmMLP
from training.synthetic import synthetic_arms

WINDOW = ("hand6d-window", 1, {"lags_s": [1 / 30, 4 / 30]})


def _window_model(tmp_path, name="m.onnx"):
    torch.manual_seed(0)
    net = ArmMLP(feats.input_size(*WINDOW), (16,), 2)
    meta = metadata(WINDOW, armspec.get_spec("swivel", 1), "test", "standardised in graph")
    return net, export(net, meta, tmp_path / name), meta


def _write(proto, path):
    onnx.save(proto, str(path))
    return path


def test_export_roundtrip_matches_torch_and_declares_everything(tmp_path):
    net, path, meta = _window_model(tmp_path)
    pred = armodel.load_predictor(path)
    assert pred.temporal and pred.spec.name == "swivel"
    assert pred.meta["input"]["size"] == 10 + 9 * 2
    x = np.random.default_rng(1).normal(size=(100, 28)).astype(np.float32)
    with torch.no_grad():
        ref = net(torch.from_numpy(x)).numpy()
    assert np.max(np.abs(pred.run(x) - ref)) < 1e-5
    proto = onnx.load(str(path))
    assert proto.opset_import[0].version == 17 and proto.ir_version <= 8


def test_not_onnx_is_refused(tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"this is not a protobuf at all \x00\x01")
    with pytest.raises(armodel.ModelFileError, match="not a loadable ONNX"):
        armodel.load_predictor(bad)
    with pytest.raises(armodel.ModelFileError, match="no such model file"):
        armodel.load_predictor(tmp_path / "missing.onnx")


def test_onnx_without_metadata_is_refused(tmp_path):
    proto = onnx.load_from_string(to_onnx_bytes(ArmMLP(10, (4,), 2), 10))
    path = _write(proto, tmp_path / "plain.onnx")
    with pytest.raises(armodel.ModelFileError, match="without 'armnet' metadata"):
        armodel.load_predictor(path)


def _with_meta(tmp_path, n_in, meta, name):
    proto = onnx.load_from_string(to_onnx_bytes(ArmMLP(n_in, (4,), 2), n_in))
    proto.metadata_props.add(key="armnet", value=json.dumps(meta))
    return _write(proto, tmp_path / name)


def test_wrong_input_shape_unknown_spec_and_layout_are_refused(tmp_path):
    meta = metadata(WINDOW, armspec.get_spec("swivel", 1), "t", "")
    with pytest.raises(armodel.ModelFileError, match=r"graph input shape \[.*10\] is not \[N, 28\]"):
        armodel.load_predictor(_with_meta(tmp_path, 10, meta, "shape.onnx"))
    bad_spec = dict(meta, arm_spec={"name": "quaternion-elbow", "version": 3})
    with pytest.raises(armodel.ModelFileError, match="unknown arm specification"):
        armodel.load_predictor(_with_meta(tmp_path, 28, bad_spec, "spec.onnx"))
    bad_layout = dict(meta, features={"name": "hand-euler", "version": 1})
    with pytest.raises(armodel.ModelFileError, match="unknown input layout"):
        armodel.load_predictor(_with_meta(tmp_path, 28, bad_layout, "layout.onnx"))
    with pytest.raises(armodel.ModelFileError, match="not JSON"):
        proto = onnx.load_from_string(to_onnx_bytes(ArmMLP(28, (4,), 2), 28))
        proto.metadata_props.add(key="armnet", value="{not json")
        armodel.load_predictor(_write(proto, tmp_path / "json.onnx"))
    with pytest.raises(armodel.ModelFileError, match="format"):
        armodel.load_predictor(_with_meta(tmp_path, 28, dict(meta, format_version=99), "fmt.onnx"))


def test_temporal_predictor_streams_frame_by_frame_like_a_batch(tmp_path):
    _, path, _ = _window_model(tmp_path)
    arm = synthetic_arms(1, seed=3, seconds=4)[0]
    pred = armodel.load_predictor(path)
    batch = pred.predict_elbow(arm.hand_pos, arm.hand_rot, arm.measurements, stream="right", t=arm.t)
    pred.reset()
    steps = [pred.predict_elbow(arm.hand_pos[i:i + 1], arm.hand_rot[i:i + 1], arm.measurements, stream="right",
                                t=arm.t[i:i + 1]) for i in range(len(arm))]
    np.testing.assert_allclose(np.concatenate(steps), batch, atol=1e-6)
    # another stream has its own history: interleaving a left arm does not change the right one
    pred.reset()
    inter = []
    for i in range(60):
        inter.append(pred.predict_elbow(arm.hand_pos[i:i + 1], arm.hand_rot[i:i + 1], arm.measurements,
                                        stream="right", t=arm.t[i:i + 1]))
        pred.predict_elbow(arm.hand_pos[-1 - i:len(arm) - i], arm.hand_rot[-1 - i:len(arm) - i], arm.measurements,
                           stream="left", t=arm.t[i:i + 1])
    np.testing.assert_allclose(np.concatenate(inter), batch[:60], atol=1e-6)
    # without times, frames are frame_rate_hz apart: synthetic arms are 30 Hz like the metadata default
    pred.reset()
    np.testing.assert_allclose(pred.predict_elbow(arm.hand_pos, arm.hand_rot, arm.measurements), batch, atol=1e-6)


def test_heuristic_rule_beats_a_fixed_elbow_direction_and_both_land_the_hand():
    """Without its mocap-fitted pulls the rule is "the forearm follows the hand", which synthetic arms (wrist bent
    at most 0.25 rad) nearly obey; the default pulls are fitted to real mocap and measured in bench_accuracy."""
    arms = synthetic_arms(3, seed=5)
    errs = {}
    for p in (armodel.HeuristicPredictor(0.0, 0.0), armodel.FixedDirectionPredictor((0, -1, 0))):
        d = []
        for a in arms:
            solved = solve_arm(Poses(a.hand_pos, a.hand_rot), a.measurements,
                               p.predict_elbow(a.hand_pos, a.hand_rot, a.measurements, stream="right"))
            np.testing.assert_allclose(solved.hand, a.hand_pos, atol=1e-6)   # IK puts the hand on its sensor
            d.append(elbow_distances(a.elbow, solved.elbow))
        errs[p.name] = float(np.concatenate(d).mean())
    assert errs["heuristic"] < 0.5 * errs["fixed-direction"]
    assert armodel.load_predictor("heuristic").name == "heuristic"


def test_shipped_default_model_loads_and_declares_its_training():
    pred = armodel.load_predictor()
    assert pred.path == armodel.default_model_path()
    assert pred.meta["arm_spec"] == {"name": "swivel", "version": 1}
    assert pred.temporal
    errors, training = pred.meta["errors"], pred.meta["training"]
    assert errors["lopo_mean_cm"] > 0 and errors["loso_mean_cm"] > 0 and "performers" in training
    arm = synthetic_arms(1, seed=2, seconds=2)[0]
    elbow = pred.predict_elbow(arm.hand_pos, arm.hand_rot, arm.measurements, stream="right", t=arm.t)
    assert elbow.shape == (len(arm), 3) and np.isfinite(elbow).all()


def test_shipped_model_recipe_beats_the_heuristic_on_performers_and_sources_it_never_saw():
    """The shipped model trains on every performer; its recipe's leave-one-performer-out and leave-one-source-out
    folds (recorded in its metadata with the heuristic on the same held-out frames) are what it never saw."""
    s = armodel.load_predictor().meta["errors"]["summary"]
    for protocol in ("lopo", "loso"):
        assert s["model"][protocol]["overall"]["mean_cm"] < s["heuristic"][protocol]["overall"]["mean_cm"]


def test_an_arm_frame_model_streams_live_like_a_batch(tmp_path):
    """A window model with the arm-frame columns (16 per-frame inputs): the live one-frame path (elbows_one, plain
    floats) gives the batch's elbows frame by frame."""
    layout = ("hand6d-window", 1, {"lags_s": [1 / 30, 4 / 30], "arm_frame": True})
    torch.manual_seed(0)
    net = ArmMLP(feats.input_size(*layout), (16,), 2)
    path = export(net, metadata(layout, armspec.get_spec("swivel", 1), "test", "standardised in graph"),
                  tmp_path / "af.onnx")
    pred = armodel.load_predictor(path)
    assert pred.meta["input"]["size"] == 16 + 9 * 2
    arm = synthetic_arms(1, seed=4, seconds=3)[0]
    batch = pred.predict_elbow(arm.hand_pos, arm.hand_rot, arm.measurements, stream="right", t=arm.t)
    pred.reset()
    live = [pred.elbows_one([("right", arm.hand_pos[i].tolist(), arm.hand_rot[i].tolist())], arm.measurements,
                            float(arm.t[i]))[0] for i in range(len(arm))]
    np.testing.assert_allclose(np.array(live), batch, atol=1e-5)
