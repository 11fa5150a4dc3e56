"""Accuracy tooling (training): sensor augmentation, leave-one-performer/source-out folds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("torch")

from training import crossval, data  # noqa: E402
from training.synthetic import synthetic_arms  # noqa: E402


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
