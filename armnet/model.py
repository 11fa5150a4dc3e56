"""Arm models at run time: ONNX files that declare what they are, predictors that turn hand poses into elbows.

A model file is an ONNX graph ``features (N, D) float32 -> outputs (N, K) float32`` with one metadata property,
key ``"armnet"``, holding JSON (``METADATA_KEY``; schema ``FORMAT``/``FORMAT_VERSION``)::

    {"format": "armnet-arm-model", "format_version": 1,
     "arm_spec": {"name": "swivel", "version": 1},             # armnet.armspec: what the outputs mean
     "features": {"name": "hand6d-window", "version": 1,        # armnet.features: what the inputs are
                  "params": {"lags_s": [...]}},
     "input": {"name": "features", "size": 46}, "output": {"name": "outputs", "size": 2},
     "normalisation": "...",                                   # human-readable; the numbers live in the graph
     "frame_rate_hz": 30,                                      # assumed when no frame times are given
     "smoothing": {"kind": "ema", "tau_s": 0.05},              # optional: causal output filter (armnet.smoothing)
     "training": {...}, "errors": {...}}                       # data summary and measured errors (informative)

:func:`load_onnx` refuses (``ModelFileError``, a ``ValueError``, naming the file) a file that is not ONNX, has no
``armnet`` metadata, declares an unknown specification or layout, a ``frame_rate_hz`` outside 1..1000 or lags outside
(0, 10] s, whose graph does not have the declared shapes, or whose graph uses a control-flow operator (``Loop``,
``Scan``, ``If``: their run time is not bounded by the input size, so a model could hang the live loop), or whose
``smoothing`` (optional) is not a valid :mod:`armnet.smoothing` spec for two outputs. A network of plain operators
runs in time proportional to its size.

With ``smoothing``, each stream's network outputs are filtered over the frames' times (causal, rate independent)
before they are decoded, in the batch path and the live one-frame path alike; ``reset()`` clears the filter. A file
without the key is not filtered.

Outputs are checked: a frame whose network output (or decoded elbow) is not finite gets the
:class:`HeuristicPredictor`'s elbow instead, counted in ``OnnxPredictor.fallback_frames``, with one warning per
predictor (not one per frame).

Predictors implement :class:`armnet.arms.Predictor`, called by :func:`armnet.arms.solve_arms` for right arms in
the torso frame (left arms mirrored by the caller)::

    predictor.predict_elbow(hand_pos (N,3) m, hand_rot (N,3,3), measurements, *, stream="right", t=None)
        -> elbow (N,3) m, the predicted elbow before IK correction (the shoulder is ``measurements.shoulder``)

A model whose layout declares context inputs (``features.params.context``, :mod:`armnet.features`;
``OnnxPredictor.context_names``) also needs them per frame: ``context={name: (N,3)}`` in
:meth:`OnnxPredictor.predict_elbow`, ``contexts`` (one dict per stream) in :func:`predict_elbows` and
:meth:`OnnxPredictor.elbows_one` (3 floats each there); without them it refuses (ValueError) rather than mis-feed
the network. :func:`armnet.arms.solve_arms` and :mod:`armnet.small_body` give them from the torso rotation and the
other hand (:func:`armnet.arms.arm_context`).
    predictor.reset()    # forget temporal state of every stream (a new take, a new user, a reconnect)
    predictor.name       # short label for reports
    predictor.temporal   # True if predictions depend on earlier calls

A temporal model keeps a separate history per ``stream`` (one per arm). ``t`` are the frame times in seconds of
the N consecutive frames (oldest first); without them frames are taken to be ``frame_rate_hz`` apart (from the
metadata; 30 Hz = a FASTRAK's 120 Hz shared by four sensors). Times that go backwards start that stream afresh.

:class:`HeuristicPredictor` is the no-network fallback (weaker, see its docstring); :class:`FixedDirectionPredictor`
is the "IK with a fixed elbow direction" baseline.
"""

from __future__ import annotations

import json
import math
import warnings
from bisect import bisect_left
from dataclasses import replace
from pathlib import Path

import numpy as np

from armnet import features as feats
from armnet import small_arm
from armnet import smoothing as smoothing_mod

METADATA_KEY = "armnet"
FORMAT = "armnet-arm-model"
FORMAT_VERSION = 1
DEFAULT_MODEL = "default_model.onnx"
HEURISTIC = "heuristic"
FRAME_RATE_RANGE_HZ = (1.0, 1000.0)
MAX_LAG_S = 10.0
CONTROL_FLOW_OPS = frozenset(("Loop", "Scan", "If"))  # run time not bounded by the graph's size: refused
MAX_MODEL_BYTES = 512 << 20


class ModelFileError(ValueError):
    """A model file that armnet cannot use, with the reason in the message."""


def default_model_path() -> Path:
    """The shipped default model inside the package (``armnet/data/default_model.onnx``)."""
    return Path(__file__).resolve().parent / "data" / DEFAULT_MODEL


# --------------------------------------------------------------------------------------------- arm specifications
def _armspec():
    from armnet import armspec

    return armspec


def get_spec(name: str, version: int):
    """The :class:`armnet.armspec.ArmSpec` a model declares; ModelFileError if armnet does not know it."""
    try:
        return _armspec().get_spec(name, version)
    except (KeyError, ValueError) as exc:
        raise ModelFileError(str(exc)) from None


def spec_output_size(name: str, version: int) -> int:
    """Number of network outputs of a named arm specification."""
    return int(get_spec(name, version).n_outputs)


def small_rows_spec(spec):
    """``spec`` with its decode in plain floats for a few rows (a live frame: :mod:`armnet.small_arm`) where
    armnet has that path (``swivel`` v1); the numpy decode for batches. Same elbows to rounding."""
    if spec.key != "swivel/v1":
        return spec
    batch = spec.decode

    def decode(out, hand, m):
        out, hand = np.asarray(out, dtype=float), np.asarray(hand, dtype=float)
        if out.ndim != 2 or out.shape[1] != 2 or len(out) > small_arm.SMALL_ROWS or hand.shape != (len(out), 3):
            return batch(out, hand, m)
        s, ua, fa = tuple(m.shoulder.tolist()), float(m.upper_arm_m), float(m.forearm_m)
        return np.array([small_arm.elbow_from_swivel(s, h, math.atan2(o[1], o[0]), ua, fa)
                         for h, o in zip(hand.tolist(), out.tolist())], dtype=float).reshape(-1, 3)

    return replace(spec, decode=decode)


# ----------------------------------------------------------------------------------------------------- metadata
def validate_metadata(meta: dict) -> dict:
    """Check an ``armnet`` metadata dict and return it with the layout parameters filled in."""
    if not isinstance(meta, dict):
        raise ModelFileError("armnet metadata must be a JSON object")
    if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(f"armnet metadata format {meta.get('format')!r} v{meta.get('format_version')!r} "
                             f"is not {FORMAT!r} v{FORMAT_VERSION}")
    for key in ("arm_spec", "features", "input", "output"):
        if not isinstance(meta.get(key), dict):
            raise ModelFileError(f"armnet metadata lacks {key!r}")
    spec, layout = meta["arm_spec"], meta["features"]
    try:
        n_out = spec_output_size(str(spec["name"]), int(spec["version"]))
        params = feats.check_layout(str(layout["name"]), int(layout["version"]), layout.get("params"))
        n_in = feats.input_size(str(layout["name"]), int(layout["version"]), params)
        in_size, out_size = int(meta["input"]["size"]), int(meta["output"]["size"])
        str(meta["input"]["name"]), str(meta["output"]["name"])
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"armnet metadata is incomplete or wrong: {exc}") from None
    if in_size != n_in:
        raise ModelFileError(f"metadata input size {in_size} does not match layout {layout['name']} ({n_in})")
    if out_size != n_out:
        raise ModelFileError(f"metadata output size {out_size} does not match spec {spec['name']} ({n_out})")
    meta = dict(meta)
    meta["features"] = dict(layout, params=params)
    meta.setdefault("frame_rate_hz", 30.0)
    rate = meta["frame_rate_hz"]
    lo, hi = FRAME_RATE_RANGE_HZ
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not lo <= rate <= hi:
        raise ModelFileError(f"metadata frame_rate_hz {rate!r} is not a number within {lo:g}..{hi:g} Hz")
    lags = params.get("lags_s", [])
    if any(not np.isfinite(lag) or not 0 < lag <= MAX_LAG_S for lag in lags):
        raise ModelFileError(f"metadata features.params.lags_s {lags!r}: each lag must be within (0, {MAX_LAG_S:g}] s")
    if meta.get("smoothing") is not None:
        if n_out != 2:
            raise ModelFileError(f"metadata smoothing needs a model of two outputs, not {n_out}")
        try:
            meta["smoothing"] = smoothing_mod.check(meta["smoothing"])
        except ValueError as exc:
            raise ModelFileError(f"metadata {exc}") from None
    return meta


def check_operators(path: Path) -> None:
    """Refuse a graph with a control-flow operator (``CONTROL_FLOW_OPS``) anywhere, subgraphs included."""
    from armnet.onnx_ops import OnnxWireError, operators

    size = path.stat().st_size
    if size > MAX_MODEL_BYTES:
        raise ModelFileError(f"{path}: {size} bytes, more than an arm model may have ({MAX_MODEL_BYTES})")
    try:
        ops = operators(path.read_bytes())
    except OnnxWireError as exc:
        _open_session(path)  # onnxruntime's own message for a file that is not ONNX at all
        raise ModelFileError(f"{path}: not a well-formed ONNX file ({exc})") from None
    found = sorted(CONTROL_FLOW_OPS & set(ops))
    if found:
        raise ModelFileError(f"{path}: the graph uses control-flow operator(s) {found}; armnet refuses them (their "
                             f"run time is not bounded by the input, so a model could hang the live loop)")


def _open_session(path: Path):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    try:
        return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own types (InvalidProtobuf, Fail, ...)
        raise ModelFileError(f"{path}: not a loadable ONNX model ({type(exc).__name__}: {exc})") from None


def _check_graph(session, meta: dict, path: Path) -> None:
    ins, outs = session.get_inputs(), session.get_outputs()
    if len(ins) != 1 or ins[0].name != meta["input"]["name"]:
        raise ModelFileError(f"{path}: graph inputs {[i.name for i in ins]} are not [{meta['input']['name']!r}]")
    if not outs or outs[0].name != meta["output"]["name"]:
        raise ModelFileError(f"{path}: graph output {[o.name for o in outs]} is not {meta['output']['name']!r}")
    for what, node, size in (("input", ins[0], meta["input"]["size"]), ("output", outs[0], meta["output"]["size"])):
        shape = list(node.shape)
        if len(shape) != 2 or shape[1] != size:
            raise ModelFileError(f"{path}: graph {what} shape {shape} is not [N, {size}] as the metadata declares")
        if node.type != "tensor(float)":
            raise ModelFileError(f"{path}: graph {what} type {node.type} is not float32")


def read_metadata(path) -> dict:
    """The validated ``armnet`` metadata of a model file (ModelFileError when missing or wrong)."""
    return load_onnx(path)[1]


def load_onnx(path):
    """Open a model file: (onnxruntime session, validated metadata)."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file")
    check_operators(path)  # before onnxruntime builds (or optimises) anything from the graph
    session = _open_session(path)
    raw = session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
    if raw is None:
        raise ModelFileError(f"{path}: ONNX file without {METADATA_KEY!r} metadata; armnet needs a model that "
                             "declares its arm specification, input layout and normalisation")
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: {METADATA_KEY!r} metadata is not JSON ({exc})") from None
    try:
        meta = validate_metadata(meta)
    except ModelFileError as exc:
        raise ModelFileError(f"{path}: {exc}") from None
    _check_graph(session, meta, path)
    return session, meta


# --------------------------------------------------------------------------------------------------- predictors
class OnnxPredictor:
    """A network from a model file; keeps the recent frames of each stream when its input layout is temporal."""

    def __init__(self, path):
        self.path = Path(path)
        self.session, self.meta = load_onnx(self.path)
        layout = self.meta["features"]
        self._layout = (layout["name"], int(layout["version"]), layout["params"])
        self._arm_frame = bool(self._layout[2].get("arm_frame"))
        self.spec = small_rows_spec(get_spec(self.meta["arm_spec"]["name"], int(self.meta["arm_spec"]["version"])))
        self._in, self._out = self.meta["input"]["name"], self.meta["output"]["name"]
        self.history_s = feats.history_s(*self._layout)
        self.context_names = feats.context_names(*self._layout)  # per-frame context inputs the caller must give
        self.temporal = self.history_s > 0
        self.frame_rate_hz = float(self.meta["frame_rate_hz"])
        self.name = str(self.meta.get("name", self.path.stem))
        self.fallback_frames = 0  # frames whose output was not finite and got the heuristic's elbow
        self._fallback = HeuristicPredictor()
        self.smoothing = self.meta.get("smoothing")
        self.reset()

    @property
    def smoothing(self) -> dict | None:
        """The output filter's spec (:mod:`armnet.smoothing`; None: none), from the metadata; settable (a new
        filter, state cleared)."""
        return self._filter.spec if self._filter else None

    @smoothing.setter
    def smoothing(self, spec) -> None:
        spec = smoothing_mod.check(spec)
        if spec is not None and self.meta["output"]["size"] != 2:
            raise ValueError("smoothing needs a model of two outputs")
        self._filter = smoothing_mod.OutputFilter(spec) if spec else None

    def reset(self) -> None:
        self._history: dict[str, tuple[list, list]] = {}  # stream -> (times (H,), base feature rows (H, 10 or 16))
        if self._filter:
            self._filter.reset()

    def _last_time(self, stream: str) -> float | None:
        if self.temporal:
            past_t = self._history.get(stream, ([], []))[0]
            return past_t[-1] if past_t else None
        return self._filter.last_time(stream) if self._filter else None

    def frame_times(self, stream: str, n: int, t=None) -> np.ndarray:
        """The times (N,) s of the stream's next ``n`` frames: ``t``, or ``frame_rate_hz`` apart after its last."""
        if t is not None:
            return np.asarray(t, float).reshape(-1)
        last = self._last_time(stream)
        start = last + 1.0 / self.frame_rate_hz if last is not None else 0.0
        return start + np.arange(n) / self.frame_rate_hz

    def smooth(self, stream: str, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Network outputs (N,K) of the stream's frames at times ``t``, filtered (unchanged without smoothing)."""
        if not self._filter or not len(y):
            return y
        return np.array(self._filter.rows(stream, np.asarray(t, float).tolist(), y.tolist()), dtype=float)

    def run(self, x: np.ndarray) -> np.ndarray:
        """Raw network outputs (N,K) for inputs (N,D)."""
        return self.session.run([self._out], {self._in: np.ascontiguousarray(x, np.float32)})[0]

    def inputs(self, hand_pos, hand_rot, measurements, *, stream: str = "right", t=None,
               context: dict | None = None) -> np.ndarray:
        """The network inputs (N,D) for these frames, updating the stream's history (``context``: the layout's
        context inputs, name -> (N,3))."""
        if not self.temporal:
            return feats.encode(*self._layout, hand_pos, hand_rot, measurements, context=context)
        # the stream's history is kept as per-frame base features (a ring of the last history_s seconds), so a
        # new frame costs its own features only; rows equal those of encoding the whole stream at once
        n = len(hand_pos)
        past_t, past_base = self._history.get(stream, ([], []))
        t = self.frame_times(stream, n, t)
        if len(t) != n:
            raise ValueError(f"{len(t)} frame times for {n} frames")
        if n > 1 and np.any(np.diff(t) < 0):
            raise ValueError("frame times must not decrease")
        m = measurements
        if n == 1:  # a live frame: plain floats over the short history, the same row as the batch's
            ctx = None if not self.context_names or context is None else \
                {k: np.asarray(v, float).reshape(3).tolist() for k, v in context.items() if k in self.context_names}
            row = self.row_one(stream, float(t[0]), np.asarray(hand_pos, float).reshape(3).tolist(),
                               np.asarray(hand_rot, float).reshape(3, 3).tolist(), m, ctx)
            return np.array([row], dtype=np.float32)
        if past_t and t[0] <= past_t[-1]:
            past_t, past_base = [], []
        base = feats.frame_features(hand_pos, hand_rot, m.shoulder, m.upper_arm_m, m.forearm_m, self.context_names,
                                    context, self._arm_frame)
        all_t = np.concatenate([past_t, t]) if past_t else t
        all_base = np.concatenate([np.reshape(past_base, (-1, base.shape[1])), base]) if past_t else base
        x = feats.window_rows(all_t, all_base, self._layout[2]["lags_s"], n).astype(np.float32)
        keep = all_t >= all_t[-1] - self.history_s - 2.0 / self.frame_rate_hz
        keep[-2:] = True
        self._history[stream] = (all_t[keep].tolist(), all_base[keep].tolist())
        return x

    def row_one(self, stream: str, t: float, hand_pos, hand_rot, m, context: dict | None = None) -> list:
        """:meth:`inputs` of one frame of a temporal layout in plain floats (``hand_pos`` 3 floats, ``hand_rot``
        rows): features.frame_features_one / window_row_one over the stream's ring of recent frames, updated
        alike (the frames of the last ``history_s`` seconds and two more, as the batch keeps). ``context``: the
        layout's context inputs, name -> 3 floats."""
        past_t, past_base = self._history.get(stream, ([], []))
        if past_t and t <= past_t[-1]:
            past_t, past_base = [], []
        base = feats.frame_features_one(hand_pos, hand_rot, self._shoulder_of(m), m.upper_arm_m, m.forearm_m,
                                        self.context_names, context, self._arm_frame)
        all_t, all_base = past_t + [t], past_base + [base]
        row = feats.window_row_one(all_t, all_base, self._layout[2]["lags_s"])
        # times increase, so the frames kept (at or after the cut, or among the last two) are a suffix
        i0 = min(bisect_left(all_t, t - self.history_s - 2.0 / self.frame_rate_hz), len(all_t) - 2)
        self._history[stream] = (all_t[i0:], all_base[i0:]) if i0 > 0 else (all_t, all_base)
        return row

    @staticmethod
    def _shoulder_of(m) -> list:
        return [-m.shoulder_half_width_m, 0.0, 0.0] if m.right_shoulder_m is None else list(m.right_shoulder_m)

    def elbows_one(self, hands: list, measurements, t: float | None, contexts: list | None = None) -> list:
        """Predicted elbows (3-tuples) of one frame's right-arm hands [(stream, pos 3 floats, rot rows)], each
        stream's history updated: ONE onnxruntime call for all of them; the row of :meth:`predict_elbow`.
        ``contexts``: per hand, the layout's context inputs (name -> 3 floats; needed when it has any)."""
        if self.context_names and contexts is None:
            raise ValueError(f"{self.path}: the model needs the context inputs {self.context_names} per frame "
                             f"(contexts=...)")
        m = measurements
        x, times = [], []
        for i, (stream, p, r) in enumerate(hands):
            ctx = contexts[i] if self.context_names and contexts is not None else None
            last = self._last_time(stream)
            tt = float(t if t is not None else (last + 1.0 / self.frame_rate_hz if last is not None else 0.0))
            times.append(tt)
            if not self.temporal:
                arrays = None if ctx is None else {k: np.array([v], float) for k, v in ctx.items()}
                x.append(feats.encode(*self._layout, np.array([p]), np.array([r]), m, context=arrays)[0])
                continue
            x.append(self.row_one(stream, tt, p, r, m, ctx))
        y = self.session.run([self._out], {self._in: np.array(x, dtype=np.float32)})[0]
        out = y.tolist()
        if self._filter:
            out = [self._filter.one(stream, tt, o) for (stream, _, _), tt, o in zip(hands, times, out)]
            y = np.array(out, dtype=float)
        if self.spec.key == "swivel/v1" and math.isfinite(math.fsum(v for o in out for v in o)):
            s, ua, fa = self._shoulder_of(m), float(m.upper_arm_m), float(m.forearm_m)
            elbows = [small_arm.elbow_from_swivel(s, h, math.atan2(o[1], o[0]), ua, fa)
                      for (_, h, _), o in zip(hands, out)]
            if math.isfinite(math.fsum(v for e in elbows for v in e)):
                return elbows
        e = self.decode(y.astype(float), np.array([h for _, h, _ in hands], dtype=float),
                        np.array([r for _, _, r in hands], dtype=float), m)
        return [tuple(v) for v in e.tolist()]

    def predict_elbow(self, hand_pos, hand_rot, measurements, *, stream: str = "right", t=None,
                      context: dict | None = None) -> np.ndarray:
        hand_pos = np.asarray(hand_pos, float).reshape(-1, 3)
        hand_rot = np.asarray(hand_rot, float).reshape(-1, 3, 3)
        if len(hand_pos) == 0:
            return np.zeros((0, 3))
        if self._filter:
            t = self.frame_times(stream, len(hand_pos), t)
        y = self.run(self.inputs(hand_pos, hand_rot, measurements, stream=stream, t=t, context=context)).astype(float)
        if self._filter:
            y = self.smooth(stream, t, y)
        return self.decode(y, hand_pos, hand_rot, measurements)

    def decode(self, y: np.ndarray, hand_pos: np.ndarray, hand_rot: np.ndarray, measurements) -> np.ndarray:
        """Elbows (N,3) from network outputs (N,K); a frame whose output or elbow is not finite gets the
        heuristic's elbow (counted in ``fallback_frames``; one warning per predictor)."""
        if len(y) <= small_arm.SMALL_ROWS and self.spec.key == "swivel/v1" and math.isfinite(sum(y.ravel().tolist())):
            elbow = np.asarray(self.spec.decode(y, hand_pos, measurements), float)  # a live frame: plain floats
            if math.isfinite(sum(elbow.ravel().tolist())):
                return elbow
        bad = ~np.isfinite(y).all(axis=1)
        with np.errstate(all="ignore"):
            elbow = np.array(self.spec.decode(np.where(bad[:, None], 0.0, y), hand_pos, measurements), float)
        bad |= ~np.isfinite(elbow).all(axis=1)
        if bad.any():
            elbow[bad] = self._fallback.predict_elbow(hand_pos[bad], hand_rot[bad], measurements)
            if not self.fallback_frames:
                warnings.warn(f"{self.path}: the network gave non-finite outputs; those frames use the heuristic "
                              f"elbow (warned once; see fallback_frames)", RuntimeWarning, stacklevel=2)
            self.fallback_frames += int(bad.sum())
        return elbow


def predict_elbows(predictor, hands, measurements, t=None, contexts: list | None = None) -> list[np.ndarray]:
    """Elbows for several streams at once, ``hands`` [(stream, hand_pos (N,3), hand_rot (N,3,3))]: a network runs
    ONE onnxruntime call for all of them (each stream keeps its own history); other predictors per stream.
    ``contexts``: per stream, the context inputs ({name: (N,3)}) of a model that has them."""
    run = getattr(predictor, "run", None)
    uses = bool(getattr(predictor, "context_names", None)) and contexts is not None
    ctx = [({"context": c} if uses else {}) for c in (contexts or [None] * len(hands))]
    if run is None or not hasattr(predictor, "inputs") or not hands:
        return [np.asarray(predictor.predict_elbow(p, r, measurements, stream=s, t=t, **c), float)
                for (s, p, r), c in zip(hands, ctx)]
    pos = [np.asarray(p, float).reshape(-1, 3) for _, p, _ in hands]
    rot = [np.asarray(r, float).reshape(-1, 3, 3) for _, _, r in hands]
    smooth = getattr(predictor, "smoothing", None) is not None
    times = [predictor.frame_times(s, len(p), t) if smooth else t for (s, _, _), p in zip(hands, pos)]
    x = np.concatenate([predictor.inputs(p, r, measurements, stream=s, t=tt, **c)
                        for (s, _, _), p, r, tt, c in zip(hands, pos, rot, times, ctx)])
    y = run(x).astype(float)
    if smooth:  # each stream's outputs filtered over its own frames
        parts = np.split(y, np.cumsum([len(p) for p in pos])[:-1])
        y = np.concatenate([predictor.smooth(s, tt, yy) for (s, _, _), tt, yy in zip(hands, times, parts)])
    decode = getattr(predictor, "decode", None)
    if decode is not None:  # checked: non-finite outputs fall back to the heuristic per frame
        elbows = decode(y, np.concatenate(pos), np.concatenate(rot), measurements)
    else:
        elbows = np.asarray(predictor.spec.decode(y, np.concatenate(pos), measurements), float)
    return np.split(elbows, np.cumsum([len(p) for p in pos])[:-1])


class FixedDirectionPredictor:
    """IK with a fixed elbow direction: the predicted upper arm always points along ``direction`` (torso frame,
    right arm); :func:`armnet.ik.ik_correct` then bends it so the hand lands on its sensor. A baseline."""

    temporal = False

    def __init__(self, direction=(0.0, -1.0, 0.0), name: str = "fixed-direction"):
        d = np.asarray(direction, float).reshape(3)
        self.direction = d / np.linalg.norm(d)
        self.name = name

    def reset(self) -> None:
        pass

    def predict_elbow(self, hand_pos, hand_rot, measurements, *, stream: str = "right", t=None) -> np.ndarray:
        n = len(np.asarray(hand_pos).reshape(-1, 3))
        return np.repeat((measurements.shoulder + measurements.upper_arm_m * self.direction)[None], n, 0)


class HeuristicPredictor:
    """The no-network fallback, an elbow-placement rule of the kind VR IK rigs use. WEAKER than the shipped
    network (see docs/training.md for measured errors); use it only when no model file is available.

    Rule: the forearm follows the hand. In the anatomical hand frame the forearm runs from the wrist along the
    hand's +Y axis, and a wrist rarely bends far, so the elbow is guessed at ``wrist + l_la * dir`` with ``dir``
    the hand's +Y axis pulled ``down_weight`` towards straight down and ``out_weight`` outwards (elbows hang and
    flare away from the body). IK correction then keeps that bend plane and fixes the angle. The two weights were
    chosen by a grid search on the default model's training performers only (docs/training.md)."""

    temporal = False
    name = "heuristic"

    def __init__(self, down_weight: float = 0.3, out_weight: float = 0.7):
        self.bias = np.array([-out_weight, -down_weight, 0.0])

    def reset(self) -> None:
        pass

    def predict_elbow(self, hand_pos, hand_rot, measurements, *, stream: str = "right", t=None) -> np.ndarray:
        hand_pos = np.asarray(hand_pos, float).reshape(-1, 3)
        forearm_dir = np.asarray(hand_rot, float).reshape(-1, 3, 3)[:, :, 1] + self.bias
        forearm_dir /= np.maximum(np.linalg.norm(forearm_dir, axis=1, keepdims=True), 1e-9)
        return hand_pos + measurements.forearm_m * forearm_dir

    def elbows_one(self, hands: list, measurements, t: float | None = None) -> list:
        """:meth:`predict_elbow` of one frame's hands [(stream, pos 3 floats, rot rows)] in plain floats."""
        bx, by, bz = self.bias.tolist()
        fa = float(measurements.forearm_m)
        out = []
        for _, p, r in hands:
            d = (r[0][1] + bx, r[1][1] + by, r[2][1] + bz)
            n = max(small_arm.norm(d), 1e-9)
            out.append((p[0] + fa * (d[0] / n), p[1] + fa * (d[1] / n), p[2] + fa * (d[2] / n)))
        return out


def load_predictor(path=None):
    """A predictor for ``path``: a model file, ``"heuristic"`` for the no-network fallback, or ``None`` for the
    shipped default model."""
    if path is None:
        path = default_model_path()
    if str(path) == HEURISTIC:
        return HeuristicPredictor()
    return OnnxPredictor(path)
