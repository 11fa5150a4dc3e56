"""Accuracy tooling: the shipped swivel table and the built-in subject that uses it, sensor augmentation,
leave-one-performer/source-out folds."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from armnet import armspec
from armnet import motion as M
from armnet.body import THESIS_USERS
from armnet.swivel_table import SwivelTable, default_table, read_table
from training import crossval, data
from training.synthetic import synthetic_arms


def test_shipped_swivel_table_loads_and_is_smooth():
    t = default_table()
    assert t.meta["performers"] and t.meta["seconds"] > 600
    g = np.stack(np.meshgrid(*[np.linspace(a[0] - 0.2, a[-1] + 0.2, 25) for a in t.axes], indexing="ij"), -1)
    mean, spread = t.lookup(g)
    assert np.isfinite(mean).all() and (spread > 0).all() and (spread < np.pi).all()
    step = np.abs(np.angle(np.exp(1j * np.diff(mean, axis=0))))
    assert np.degrees(step).max() < 30.0  # neighbouring positions 0.1 arm lengths apart: no jumps
    roll, _ = t.lookup_roll(g)
    assert np.isfinite(roll).all() and np.isfinite(t.lookup_tilt(g)).all()


def test_bad_swivel_table_named_in_the_error(tmp_path):
    d = default_table().to_dict()
    d["vec"] = d["vec"][:-1]
    bad = tmp_path / "bad_table.json"
    bad.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="bad_table.json"):
        read_table(bad)
    with pytest.raises(ValueError, match="not an armnet-swivel-table"):
        SwivelTable.from_dict({"format": "other"}, "x.json")


def test_builtin_subject_swivels_like_the_table():
    """The procedural elbow follows people's mean swivel at each hand position (plus the user's offset, noise and
    the trunk push), both arms."""
    user = THESIS_USERS["C"]
    m = M.task_motion("rand", user, seed=2, duration_s=15.0, rate_hz=30.0)
    for arm in data.arms_from_motion(m):
        mm = arm.measurements
        sw = armspec.swivel_from_elbow(arm.shoulder, arm.elbow, arm.hand_pos)
        table, spread = default_table().lookup((arm.hand_pos - arm.shoulder) / (mm.upper_arm_m + mm.forearm_m))
        dev = np.degrees(np.abs(np.angle(np.exp(1j * (sw - table)))))
        assert np.median(dev) < 15.0, arm.labels["side"]


def test_remount_moves_the_whole_arm_with_the_torso_sensor():
    rng = np.random.default_rng(0)
    a = synthetic_arms(1, seed=3, seconds=2)[0]
    b = data.remount(a, rng)
    # the true arm keeps its lengths in the (wrongly mounted) torso frame; the shoulder moves with it
    np.testing.assert_allclose(np.linalg.norm(b.elbow - b.shoulder, axis=1), np.linalg.norm(a.elbow - a.shoulder, axis=1))
    np.testing.assert_allclose(b.measurements.shoulder, b.shoulder)
    assert np.allclose(b.hand_rot @ np.swapaxes(b.hand_rot, 1, 2), np.eye(3), atol=1e-9)
    assert not np.allclose(b.hand_rot, a.hand_rot)


def test_room_error_stays_within_two_centimetres():
    rng = np.random.default_rng(1)
    a = synthetic_arms(1, seed=4, seconds=10)[0]
    d = np.linalg.norm(data.room_error(a, rng).hand_pos - a.hand_pos, axis=1)
    assert 0.001 < d.mean() and d.max() < 0.04
    np.testing.assert_array_equal(data.room_error(a, rng).elbow, a.elbow)


def test_resample_gives_other_rates_and_drops():
    rng = np.random.default_rng(2)
    a = synthetic_arms(1, seed=5, seconds=10, rate_hz=120.0)[0]
    rates = []
    for _ in range(6):
        b = data.resample(a, rng)
        assert (np.diff(b.t) >= 0).all() and b.t[0] == a.t[0]
        rates.append(len(b) / (b.t[-1] - b.t[0]))
        ua = np.linalg.norm(b.elbow - b.shoulder, axis=1)
        assert np.abs(ua - a.measurements.upper_arm_m).max() < 0.002
    assert 25 < min(rates) and max(rates) < 125 and max(rates) - min(rates) > 10


def test_folds_hold_out_whole_performers_and_sources():
    arms = []
    for i, (src, perf) in enumerate([("bandai", "bandai2A"), ("bandai", "bandai2B"), ("cmu_daz", "cmu13"),
                                     ("cmu_daz", "cmu14"), ("cmu_daz", "cmu7")]):
        a = synthetic_arms(1, seed=i, seconds=1)[0]
        arms.append(replace(a, labels=dict(a.labels, source=src, performer=perf)))
    folds = crossval.folds(arms)
    names = {(f.protocol, f.name) for f in folds}
    assert ("lopo", "bandai2B") in names and ("lopo", "cmu13_14") in names and ("loso", "cmu_daz") in names
    assert ("lopo", "bandai1_1n") not in names  # no data: no fold
    for f in folds:
        train, test = f.split(arms)
        assert test and train
        held = {a.labels[f.key] for a in test}
        assert held <= set(f.held_out) and not held & {a.labels[f.key] for a in train}
