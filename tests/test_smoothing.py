"""Causal output smoothing (armnet.smoothing, the model file's ``smoothing`` key): causal, rate independent, reset
per stream, absent = today's outputs, the live one-frame path equal to the batch path."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from armnet import model as armodel
from armnet.body import THESIS_USERS
from armnet.model import load_predictor, predict_elbows
from armnet.motion import task_motion
from armnet.poses import Poses
from armnet.smoothing import OutputFilter, check

SPECS = [{"kind": "ema", "tau_s": 0.05}, {"kind": "one_euro", "min_cutoff_hz": 1.0, "beta": 1.0}]


def _signal(t):
    """A continuous swivel (cos, sin) with some noise-free wiggle, at times ``t``."""
    a = 0.8 * np.sin(2 * np.pi * 0.7 * t) + 0.3 * np.sin(2 * np.pi * 2.3 * t + 1.0)
    return np.stack([np.cos(a), np.sin(a)], 1)


@pytest.mark.parametrize("spec", SPECS)
def test_the_filter_is_causal(spec):
    t = np.arange(60) / 30
    y = _signal(t)
    later = y.copy()
    later[30:] = -later[30:]  # change the future only
    a = OutputFilter(spec).rows("right", t, y.tolist())
    b = OutputFilter(spec).rows("right", t, later.tolist())
    np.testing.assert_array_equal(np.array(a)[:30], np.array(b)[:30])
    assert not np.allclose(np.array(a)[30:], np.array(b)[30:])
    assert a[0] == y[0].tolist()  # the first frame passes unchanged


@pytest.mark.parametrize("spec", SPECS)
def test_the_same_motion_at_30_and_120_hz_is_smoothed_alike(spec):
    """Every 4th frame at 120 Hz is a 30 Hz frame: the two filtered signals agree there to a small fraction of what
    the filter changes, while a filter with a fixed per-frame factor (the 30 Hz one) would not."""
    t30, t120 = np.arange(90) / 30, np.arange(360) / 120
    y30 = np.array(OutputFilter(spec).rows("s", t30, _signal(t30).tolist()))
    y120 = np.array(OutputFilter(spec).rows("s", t120, _signal(t120).tolist()))[::4]
    change = np.abs(y30 - _signal(t30))[10:].max()
    assert change > 0.01  # it does smooth
    assert np.abs(y30 - y120)[10:].max() < 0.35 * change
    if spec["kind"] == "ema":  # a per-frame factor fixed at its 30 Hz value smooths 120 Hz four times as long
        a = 1 - math.exp(-(1 / 30) / spec["tau_s"])
        naive = [_signal(t120)[0]]
        for x in _signal(t120)[1:]:
            naive.append(naive[-1] + a * (x - naive[-1]))
        assert np.abs(np.array(naive)[::4] - y30)[10:].max() > 2 * np.abs(y30 - y120)[10:].max()


@pytest.mark.parametrize("spec", SPECS)
def test_streams_are_separate_and_reset_clears_them(spec):
    t = np.arange(40) / 60
    y = _signal(t).tolist()
    f = OutputFilter(spec)
    right = f.rows("right", t, y)
    left = f.rows("left", t, y[::-1])  # another stream does not disturb "right"
    assert f.rows("right", t + t[-1] + 1 / 60, y) != right  # continues from its state
    f.reset()
    assert f.rows("right", t, y) == right and f.rows("left", t, y[::-1]) == left
    g = OutputFilter(spec)
    g.rows("right", t, y)
    assert g.rows("right", t, y) == right  # times that do not advance start the stream afresh


def test_spec_validation():
    assert check(None) is None
    assert check({"kind": "one_euro", "min_cutoff_hz": 1, "beta": 0}) == {
        "kind": "one_euro", "min_cutoff_hz": 1.0, "beta": 0.0, "d_cutoff_hz": 1.0}
    for bad in ({"kind": "ema"}, {"kind": "ema", "tau_s": 0}, {"kind": "ema", "tau_s": float("nan")},
                {"kind": "median"}, {"kind": "one_euro", "min_cutoff_hz": 1, "beta": -1}, [1], "ema"):
        with pytest.raises(ValueError):
            check(bad)
    meta = dict(load_predictor().meta, smoothing={"kind": "ema", "tau_s": -1})
    with pytest.raises(armodel.ModelFileError, match="smoothing"):
        armodel.validate_metadata(meta)


def _hands(n=40, seed=3):
    """Right-hand poses in the torso frame (m, rotations) and times (s) of a built-in task, every 3rd frame."""
    mo = task_motion("rand", THESIS_USERS["B"], seed=seed)
    hand = Poses(mo.wrist["right"], mo.hand["right"].rot).relative_to(mo.torso)
    return hand.pos[: 3 * n: 3], hand.rot[: 3 * n: 3], np.asarray(mo.t, float)[: 3 * n: 3]


def test_without_the_key_the_outputs_are_todays():
    p = load_predictor()
    assert "smoothing" not in p.meta and p.smoothing is None
    pos, rot, t = _hands()
    m = THESIS_USERS["B"]
    got = p.predict_elbow(pos, rot, m, t=t)
    p.reset()
    raw = p.decode(p.run(p.inputs(pos, rot, m, t=t)).astype(float), pos, rot, m)
    np.testing.assert_array_equal(got, raw)


@pytest.mark.parametrize("spec", SPECS)
def test_live_frames_equal_the_batch_and_the_filter_changes_it(spec):
    m = THESIS_USERS["B"]
    pos, rot, t = _hands()
    plain = load_predictor()
    unfiltered = plain.predict_elbow(pos, rot, m, t=t)
    p = load_predictor()
    p.smoothing = spec
    batch = p.predict_elbow(pos, rot, m, t=t)
    assert np.abs(batch - unfiltered).max() > 1e-4
    np.testing.assert_array_equal(batch[0], unfiltered[0])
    p.reset()
    two = predict_elbows(p, [("right", pos, rot), ("left", pos[::-1].copy(), rot[::-1].copy())], m, t=t)
    np.testing.assert_allclose(two[0], batch, atol=1e-9)
    p.reset()
    live, live_left = [], []
    for k in range(len(t)):
        e = p.elbows_one([("right", pos[k].tolist(), rot[k].tolist()),
                          ("left", pos[-1 - k].tolist(), rot[-1 - k].tolist())], m, float(t[k]))
        live.append(e[0])
        live_left.append(e[1])
    np.testing.assert_allclose(np.array(live), batch, atol=1e-6)
    np.testing.assert_allclose(np.array(live_left), two[1], atol=1e-6)
    p.reset()  # without times: frame_rate_hz apart, the same in both paths
    nt = p.predict_elbow(pos, rot, m)
    p.reset()
    one = [p.predict_elbow(pos[k:k + 1], rot[k:k + 1], m)[0] for k in range(len(t))]
    np.testing.assert_allclose(np.array(one), nt, atol=1e-6)


def test_the_key_in_a_model_file(tmp_path):
    onnx = pytest.importorskip("onnx")
    proto = onnx.load(str(armodel.default_model_path()))
    meta = json.loads(next(p.value for p in proto.metadata_props if p.key == "armnet"))
    for p in proto.metadata_props:
        if p.key == "armnet":
            p.value = json.dumps(dict(meta, smoothing={"kind": "ema", "tau_s": 0.05}))
    path = tmp_path / "smoothed.onnx"
    onnx.save(proto, str(path))
    p = load_predictor(path)
    assert p.smoothing == {"kind": "ema", "tau_s": 0.05}
    q = load_predictor()
    q.smoothing = {"kind": "ema", "tau_s": 0.05}
    pos, rot, t = _hands()
    np.testing.assert_array_equal(p.predict_elbow(pos, rot, THESIS_USERS["B"], t=t),
                                  q.predict_elbow(pos, rot, THESIS_USERS["B"], t=t))
