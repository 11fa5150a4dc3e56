"""Model checks (issue row 8): non-finite outputs fall back to the heuristic per frame (one warning), graphs with
control flow are refused, metadata rates and lags must be sane, ``predict`` exits non-zero for a bad model."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
pytest.importorskip("torch")
from onnx import TensorProto, helper  # noqa: E402

from armnet import armspec  # noqa: E402
from armnet import model as armodel  # noqa: E402
from armnet.body import THESIS_USERS  # noqa: E402
from armnet.cli import main as cli_main  # noqa: E402
from training.export import INPUT_NAME, IR_VERSION, OPSET, OUTPUT_NAME, metadata, to_onnx_bytes  # noqa: E402
from training.nets import ArmMLP  # noqa: E402

LAYOUT = ("hand6d", 1, {})
FIXTURES = Path(__file__).parent / "fixtures" / "synthetic"


def save(graph, path: Path, meta: dict | None = None) -> Path:
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = IR_VERSION
    meta = meta if meta is not None else metadata(LAYOUT, armspec.get_spec("swivel", 1), "test", "none")
    model.metadata_props.add(key="armnet", value=json.dumps(meta))
    onnx.save(model, str(path))
    return path


def io():
    return ([helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, ["N", 10])],
            [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["N", 2])])


def sqrt_model(path: Path) -> Path:
    """outputs = sqrt(x[:, 0:2]): NaN for every frame whose first two features are negative."""
    w = np.zeros((10, 2), np.float32)
    w[0, 0] = w[1, 1] = 1.0
    inputs, outputs = io()
    graph = helper.make_graph(
        [helper.make_node("MatMul", [INPUT_NAME, "w"], ["xy"]), helper.make_node("Sqrt", ["xy"], [OUTPUT_NAME])],
        "sqrt", inputs, outputs, [helper.make_tensor("w", TensorProto.FLOAT, (10, 2), w.ravel().tolist())])
    return save(graph, path)


def test_non_finite_outputs_fall_back_to_the_heuristic_per_frame_with_one_warning(tmp_path):
    pred = armodel.load_predictor(sqrt_model(tmp_path / "sqrt.onnx"))
    m = THESIS_USERS["B"]
    hand = m.shoulder + np.array([[0.3, 0.2, 0.1], [-0.3, -0.2, 0.1], [0.2, 0.3, 0.0], [-0.1, -0.4, 0.0]])
    rot = np.repeat(np.eye(3)[None], 4, 0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        elbows = [pred.predict_elbow(hand, rot, m) for _ in range(5)]  # five live frames' worth
    assert sum(issubclass(w.category, RuntimeWarning) for w in caught) == 1
    heuristic = armodel.HeuristicPredictor().predict_elbow(hand, rot, m)
    for e in elbows:
        assert np.isfinite(e).all()
        np.testing.assert_allclose(e[[1, 3]], heuristic[[1, 3]])  # the NaN frames
        assert not np.allclose(e[[0, 2]], heuristic[[0, 2]])       # the others are the model's
    assert pred.fallback_frames == 10
    both = armodel.predict_elbows(pred, [("right", hand, rot), ("left", hand, rot)], m)  # one call, both arms
    assert all(np.isfinite(e).all() for e in both) and pred.fallback_frames == 14
    np.testing.assert_allclose(both[1][[1, 3]], heuristic[[1, 3]])


def test_predict_with_a_nan_model_exits_non_zero_with_finite_elbows(tmp_path, capsys):
    w = np.full((10, 2), np.nan, np.float32)
    inputs, outputs = io()
    graph = helper.make_graph([helper.make_node("MatMul", [INPUT_NAME, "w"], [OUTPUT_NAME])], "nan", inputs, outputs,
                              [helper.make_tensor("w", TensorProto.FLOAT, (10, 2), w.ravel().tolist())])
    model = save(graph, tmp_path / "nan.onnx")
    out = tmp_path / "elbows.csv"
    code = cli_main(["predict", "--bvh", str(FIXTURES / "daz_like.bvh"), "--out", str(out), "--model", str(model)])
    err = capsys.readouterr().err
    assert code == 3 and "non-finite outputs" in err and "Traceback" not in err
    values = np.loadtxt(out, delimiter=",", skiprows=1)
    assert len(values) and np.isfinite(values).all()


def loop_graph():
    """outputs = x[:, :2] after a Loop of 10^12 iterations (onnxruntime would run it)."""
    cond_in = helper.make_tensor_value_info("cond_in", TensorProto.BOOL, [])
    iter_in = helper.make_tensor_value_info("i", TensorProto.INT64, [])
    cond_out = helper.make_tensor_value_info("cond_out", TensorProto.BOOL, [])
    body = helper.make_graph([helper.make_node("Identity", ["cond_in"], ["cond_out"])], "body",
                             [iter_in, cond_in], [cond_out])
    inputs, outputs = io()
    nodes = [
        helper.make_node("Constant", [], ["trips"], value=helper.make_tensor("t", TensorProto.INT64, [], [10**12])),
        helper.make_node("Constant", [], ["yes"], value=helper.make_tensor("c", TensorProto.BOOL, [], [True])),
        helper.make_node("Loop", ["trips", "yes"], [], body=body),
        helper.make_node("Constant", [], ["w"], value=helper.make_tensor("w", TensorProto.FLOAT, (10, 2), [0.0] * 20)),
        helper.make_node("MatMul", [INPUT_NAME, "w"], [OUTPUT_NAME]),
    ]
    return helper.make_graph(nodes, "loop", inputs, outputs)


def if_graph():
    """The control flow hidden one level down: an If whose branch holds the computation."""
    inputs, outputs = io()
    w = helper.make_tensor("w", TensorProto.FLOAT, (10, 2), [0.0] * 20)
    branch = helper.make_graph([helper.make_node("MatMul", [INPUT_NAME, "w"], ["y"])], "branch", [],
                               [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["N", 2])], [w])
    nodes = [helper.make_node("Constant", [], ["c"], value=helper.make_tensor("c", TensorProto.BOOL, [], [True])),
             helper.make_node("If", ["c"], [OUTPUT_NAME], then_branch=branch, else_branch=branch)]
    return helper.make_graph(nodes, "if", inputs, outputs)


@pytest.mark.parametrize("make, op", [(loop_graph, "Loop"), (if_graph, "If")])
def test_graphs_with_control_flow_are_refused(tmp_path, make, op, capsys):
    path = save(make(), tmp_path / f"{op}.onnx")
    refused = rf"{op}\.onnx: the graph uses control-flow operator\(s\) \['{op}'\]"
    with pytest.raises(armodel.ModelFileError, match=refused):
        armodel.load_predictor(path)
    code = cli_main(["predict", "--bvh", str(FIXTURES / "daz_like.bvh"), "--out", str(tmp_path / "o.csv"),
                     "--model", str(path)])
    assert code == 2 and op in capsys.readouterr().err


@pytest.mark.parametrize("change, problem", [
    (dict(frame_rate_hz=0), "frame_rate_hz 0"),
    (dict(frame_rate_hz=-30), "frame_rate_hz -30"),
    (dict(frame_rate_hz="30"), "frame_rate_hz '30'"),
    (dict(frame_rate_hz=True), "frame_rate_hz True"),
    (dict(features={"name": "hand6d-window", "version": 1, "params": {"lags_s": [0.1, 1e9]}}), "lags_s"),
])
def test_metadata_rates_and_lags_must_be_sane(tmp_path, change, problem):
    layout = ("hand6d-window", 1, {"lags_s": [0.1, 0.2]}) if "features" in change else LAYOUT
    n_in = 28 if "features" in change else 10
    meta = {**metadata(layout, armspec.get_spec("swivel", 1), "test", "none"), **change}
    proto = onnx.load_from_string(to_onnx_bytes(ArmMLP(n_in, (4,), 2), n_in))
    proto.metadata_props.add(key="armnet", value=json.dumps(meta))
    path = tmp_path / "meta.onnx"
    onnx.save(proto, str(path))
    with pytest.raises(armodel.ModelFileError, match=rf"meta\.onnx: metadata .*{problem}"):
        armodel.load_predictor(path)
