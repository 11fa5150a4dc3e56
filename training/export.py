"""ONNX export: the trained network plus the ``armnet`` metadata that lets armnet configure itself from the file.

Opset 17 and IR version 8 so that onnxruntime >= 1.17 (the wheel Blender bundles) can load the file.
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import numpy as np
import onnx
import torch

from armnet import features as feats
from armnet import model as armodel

OPSET = 17
IR_VERSION = 8
INPUT_NAME, OUTPUT_NAME = "features", "outputs"


def metadata(layout: tuple[str, int, dict], spec, name: str, normalisation: str, frame_rate_hz: float = 30.0,
             training: dict | None = None, errors: dict | None = None) -> dict:
    """The ``armnet`` metadata for a model with input ``layout`` and arm ``spec``."""
    lname, lversion, params = layout
    params = feats.check_layout(lname, lversion, params)
    return {
        "format": armodel.FORMAT, "format_version": armodel.FORMAT_VERSION, "name": name,
        "arm_spec": {"name": spec.name, "version": spec.version},
        "features": {"name": lname, "version": lversion, "params": params},
        "input": {"name": INPUT_NAME, "size": feats.input_size(lname, lversion, params)},
        "output": {"name": OUTPUT_NAME, "size": spec.n_outputs},
        "normalisation": normalisation, "frame_rate_hz": frame_rate_hz,
        "training": training or {}, "errors": errors or {},
    }


def to_onnx_bytes(net: torch.nn.Module, n_inputs: int) -> bytes:
    """The network as an ONNX graph ``features (N, n_inputs) -> outputs (N, K)``, batch dimension free."""
    net = net.eval()
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(net, (torch.zeros(2, n_inputs),), buf, input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                          dynamic_axes={INPUT_NAME: {0: "N"}, OUTPUT_NAME: {0: "N"}}, opset_version=OPSET,
                          dynamo=False)
    return buf.getvalue()


def export(net: torch.nn.Module, meta: dict, path, check_inputs: np.ndarray | None = None, atol: float = 1e-5) -> Path:
    """Write ``net`` with ``meta`` to ``path`` and check it: armnet accepts the file and onnxruntime's outputs
    match PyTorch's to ``atol`` on ``check_inputs`` (random inputs when none are given)."""
    armodel.validate_metadata(meta)
    n_in = int(meta["input"]["size"])
    proto = onnx.load_from_string(to_onnx_bytes(net, n_in))
    proto.ir_version = IR_VERSION
    proto.producer_name = "armnet-training"
    del proto.metadata_props[:]
    proto.metadata_props.add(key=armodel.METADATA_KEY, value=json.dumps(meta, sort_keys=True))
    onnx.checker.check_model(proto)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(proto, str(path))
    x = check_inputs if check_inputs is not None else np.random.default_rng(0).normal(size=(64, n_in))
    max_diff = check_against_torch(net, path, np.asarray(x, np.float32))
    if not max_diff <= atol:
        raise RuntimeError(f"{path}: onnxruntime differs from PyTorch by {max_diff:.3g} > {atol}")
    return path


def check_against_torch(net: torch.nn.Module, path, x: np.ndarray) -> float:
    """Largest absolute difference between PyTorch and onnxruntime (through armnet's loader) outputs."""
    pred = armodel.OnnxPredictor(path)
    with torch.no_grad():
        ref = net.eval()(torch.from_numpy(x)).numpy()
    return float(np.max(np.abs(pred.run(x) - ref)))
