"""The ceiling study's take split and training sets (training.ceiling_study): nothing is trained here."""

import os
from collections import Counter

import numpy as np
import pytest

from training import crossval, data
from training.ceiling_study import take_halves, training_set
from training.data import Arm


def fake_arm(performer: str, content: str, take: str, side: str, n: int, source: str = "src") -> Arm:
    z = np.zeros((n, 3))
    return Arm(t=np.arange(n) / 30.0, hand_pos=z, hand_rot=np.zeros((n, 3, 3)), elbow=z, shoulder=np.zeros(3),
               measurements=None, labels={"performer": performer, "content": content, "take": take, "side": side,
                                          "source": source})


def group() -> list[Arm]:
    """Two performers: p1 with two contents of 3 and 2 takes, p2 with one trial-numbered content per take."""
    arms = []
    for content, k in (("wave", 3), ("bow", 2)):
        for i in range(1, k + 1):
            arms += [fake_arm("p1", content, f"p1-{content}-{i}", s, 40 + i) for s in ("right", "left")]
    for i in (1, 2, 10, 11):
        arms += [fake_arm("p2", f"trial{i}", f"p2-trial{i}-1", s, 100 + i) for s in ("right", "left")]
    return arms


def check_halves(arms: list[Arm]) -> tuple[list[Arm], list[Arm]]:
    a, b = take_halves(arms)
    takes_a, takes_b = {x.labels["take"] for x in a}, {x.labels["take"] for x in b}
    assert not takes_a & takes_b, "a take on both sides"
    assert takes_a | takes_b == {x.labels["take"] for x in arms}
    assert sorted(map(id, a + b)) == sorted(map(id, arms)), "every arm once"
    assert a and b
    # balanced by takes: the halves differ by at most one take per performer
    for p in {x.labels["performer"] for x in arms}:
        na = len({x.labels["take"] for x in a if x.labels["performer"] == p})
        nb = len({x.labels["take"] for x in b if x.labels["performer"] == p})
        assert abs(na - nb) <= 1, p
    return a, b


def test_take_halves_disjoint_cover_and_keep_both_arms_of_a_take_together():
    arms = group()
    a, b = check_halves(arms)
    # deterministic, whatever the arms' order
    a2, b2 = take_halves(list(reversed(arms)))
    assert {x.labels["take"] for x in a2} == {x.labels["take"] for x in a}
    # every content with two takes or more on both sides, both sides of a take together (two arms each)
    for content in ("wave", "bow"):
        assert any(x.labels["content"] == content for x in a) and any(x.labels["content"] == content for x in b)
    assert set(Counter(x.labels["take"] for x in a).values()) == {2}
    # p2's trials alternate in numeric order (trial1, trial2, trial10, trial11), not string order
    p2_a = sorted({x.labels["take"] for x in a if x.labels["performer"] == "p2"})
    p2_b = sorted({x.labels["take"] for x in b if x.labels["performer"] == "p2"})
    assert {tuple(p2_a), tuple(p2_b)} == {("p2-trial1-1", "p2-trial10-1"), ("p2-trial11-1", "p2-trial2-1")}


def test_training_sets_keep_the_budget_or_the_whole_half():
    train = [fake_arm(f"t{i}", "c", f"t{i}-c-1", s, 500, "other") for i in range(8) for s in ("right", "left")]
    a, b = take_halves(group())
    budget = 2000
    unseen, _ = training_set("unseen", train, a, b, budget)
    seen, _ = training_set("seen", train, a, b, budget)
    assert abs(data.n_frames(seen) - budget) < len(train + a) and abs(data.n_frames(unseen) - budget) < len(train)
    assert not {x.labels["take"] for x in unseen} & {x.labels["take"] for x in a + b}
    assert {x.labels["take"] for x in seen} >= {x.labels["take"] for x in a}
    assert not {x.labels["take"] for x in seen} & {x.labels["take"] for x in b}
    weighted, n_a = training_set("seen_weighted", train, a, b, budget)
    assert n_a == data.n_frames(a)
    kept_a = [x for x in weighted if x.labels["take"] in {y.labels["take"] for y in a}]
    assert data.n_frames(kept_a) == data.n_frames(a)  # all of A
    assert abs(data.n_frames(weighted) - max(budget, n_a + budget // 2)) < len(train)
    inside, n_b = training_set("in_sample", train, a, b, budget)
    kept_b = [x for x in inside if x.labels["take"] in {y.labels["take"] for y in b}]
    assert n_b == data.n_frames(b) == data.n_frames(kept_b)
    with pytest.raises(ValueError):
        training_set("nope", train, a, b, budget)


@pytest.mark.skipif(not os.environ.get("ARMNET_MOCAP_DIR"), reason="ARMNET_MOCAP_DIR not set")
def test_take_halves_of_every_benchmark_fold():
    arms = crossval.load_arms([os.environ["ARMNET_MOCAP_DIR"], os.environ.get("ARMNET_MOCAP_EXTRA_DIR")])
    for fold in crossval.folds(arms):
        a, b = check_halves(fold.split(arms)[1])
        for p in {x.labels["performer"] for x in a + b}:  # every performer with two takes on both sides
            if len({x.labels["take"] for x in a + b if x.labels["performer"] == p}) >= 2:
                assert any(x.labels["performer"] == p for x in a) and any(x.labels["performer"] == p for x in b)
        a, b = take_halves(fold.split(arms)[1], "content")
        assert not ({(x.labels["performer"], x.labels["content"]) for x in a}
                    & {(x.labels["performer"], x.labels["content"]) for x in b})
        assert a and b and len(a) + len(b) == len(fold.split(arms)[1])


def test_content_halves_keep_a_performers_content_on_one_side():
    arms = group()
    a, b = take_halves(arms, "content")
    units_a = {(x.labels["performer"], x.labels["content"]) for x in a}
    units_b = {(x.labels["performer"], x.labels["content"]) for x in b}
    assert not units_a & units_b
    assert units_a | units_b == {(x.labels["performer"], x.labels["content"]) for x in arms}
    assert len(a) + len(b) == len(arms)
    # p1's two contents split, p2's one-take trials as the take split deals them
    assert {("p1", "bow"), ("p1", "wave")} & units_a and {("p1", "bow"), ("p1", "wave")} & units_b
    take_a = {x.labels["take"] for x in take_halves(arms)[0] if x.labels["performer"] == "p2"}
    content_a = {x.labels["take"] for x in a if x.labels["performer"] == "p2"}
    assert content_a in (take_a, {x.labels["take"] for x in arms if x.labels["performer"] == "p2"} - take_a)
    with pytest.raises(ValueError):
        take_halves(arms, "style")
