"""The experiments runner (training/experiments.py): set composition as in the thesis's tables 5.2, 6.2, 7.1, 7.2,
takes -> arms, appendix-C tables, and a tiny end-to-end run of experiments 1-3 on procedural takes."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from armnet.takes import TakeLabels, open_take  # noqa: E402

from training import appendix_c as C  # noqa: E402
from training import experiments as E  # noqa: E402
from training.synthetic import synthetic_arm  # noqa: E402


def _recording(user, task, run, session, seconds=10.0, seed=0):
    rng = np.random.default_rng(E._seed(user, task, run, session, seed))
    labels = TakeLabels(user, task, run, session)
    arm = synthetic_arm(rng, seconds=seconds, labels={"take": labels.name, "side": "right"})
    return E.Recording(labels, [arm])


def _collection():
    recs = [_recording(u, t, r, 1) for u in "ABC" for t in ("rand", "rot") for r in (1, 2, 3)]
    recs += [_recording(u, t, 4, 2) for u in "ABC" for t in ("rand", "rot")]
    recs += [_recording(u, "highrot", 1, 2) for u in "ABC"]
    recs += [_recording(u, t, 1, 2) for u in "GH" for t in ("rand", "rot", "highrot")]
    return E.Collection(recs)


# ------------------------------------------------------------------------------------------ composition
def test_thesis_plan_is_the_gathering_of_4_2_3():
    plan = E.thesis_plan()
    names = {p.name: p.session for p in plan}
    assert len(plan) == 6 * 6 + 6 * 3 + 8 * 3
    assert names["A-rot-3"] == 1 and names["F-rand-1"] == 1
    assert names["A-rot-4"] == 2 and names["A-highrot-1"] == 2 and names["H-rot-1"] == 2
    assert "G-rot-2" not in names and "A-highrot-2" not in names


def test_original_and_new_users_come_from_sessions():
    coll = _collection()
    assert coll.original_users() == ["A", "B", "C"]
    assert coll.new_users() == ["G", "H"]
    assert coll.runs("A", "rot", 1) == [1, 2, 3]


def test_multi_user_and_multi_task_sets_are_cut_to_single_user_size():
    coll = _collection()
    rng = np.random.default_rng(0)
    single = [E.compose(coll, (u,), ("rot",), (1, 2), 1, rng).n for u in "ABC"]
    all_rot = E.compose(coll, ("A", "B", "C"), ("rot",), (1, 2), 1, rng)
    assert all_rot.name == "all-rot-1,2"
    assert abs(all_rot.n - np.mean(single)) <= 3 * 2  # rounding per arm
    both = E.compose(coll, ("A",), ("rand", "rot"), (1, 2, 3), 1, rng)
    assert both.name == "A-both-1,2,3"
    rand = E.compose(coll, ("A",), ("rand",), (1, 2, 3), 1, rng)
    rot = E.compose(coll, ("A",), ("rot",), (1, 2, 3), 1, rng)
    assert abs(both.n - (rand.n + rot.n) / 2) <= 6
    # every user and take contributes (in proportion), not just the first ones
    assert set(all_rot.takes) == {f"{u}-rot-{r}" for u in "ABC" for r in (1, 2)}
    assert {a.labels["take"] for a in all_rot.arms} == set(all_rot.takes)


def test_block_split_is_disjoint_and_about_the_share():
    coll = _collection()
    ds = E.compose(coll, ("A",), ("rand",), (1, 2, 3), 1, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    rest, test = E.split_blocks(ds.arms, 0.1, rng)
    train, val = E.split_blocks(rest, 0.1, rng)
    E.check_disjoint(training=train, validation=val, testing=test)
    n = ds.n
    assert 0.03 * n < sum(len(a) for a in test) < 0.25 * n
    assert sum(len(a) for a in train) + sum(len(a) for a in val) + sum(len(a) for a in test) == n
    # whole one-second blocks: no block of a take is on both sides
    blocks = lambda arms: {(a.labels["take"], int(b)) for a in arms for b in np.floor(a.t)}  # noqa: E731
    assert not blocks(rest) & blocks(test) and not blocks(train) & blocks(val)


def test_check_disjoint_finds_a_shared_pattern():
    coll = _collection()
    arms = coll.find(("A",), ("rot",), (1,), 1)[0].arms
    with pytest.raises(AssertionError, match="share"):
        E.check_disjoint(training=arms, testing=[arms[0].subset(slice(5, 7))])


def test_shapes_parse_in_thesis_notation():
    assert E.parse_shape("6x8x8x2") == (8, 8)
    assert E.parse_shape("6x16x0x2") == (16,)
    assert E.parse_shape("24x24") == (24, 24)
    assert E.shape_name((8,)) == "6x8x2"
    with pytest.raises(ValueError):
        E.parse_shape("x")


def test_mocap_plan_follows_the_thesis_sessions():
    assert E.mocap_plan(2, "rot", "active") == TakeLabels("active", "rot", 2, 1)
    assert E.mocap_plan(4, "rand", "elderly") == TakeLabels("elderly", "rand", 4, 2)
    assert E.mocap_plan(1, "highrot", "active") == TakeLabels("active", "highrot", 1, 2)
    assert E.mocap_plan(2, "highrot", "active") is None
    assert E.mocap_plan(1, "rot", "normal") == TakeLabels("normal", "rot", 1, 2)
    assert E.mocap_plan(2, "rot", "normal") is None


# ------------------------------------------------------------------------------------------ tables
def test_user_summary_is_same_participant_and_mean_of_the_others():
    rows = []
    for net, errs in {"A": (0.01, 0.05, 0.07), "B": (0.04, 0.02, 0.06), "All": (0.03, 0.03, 0.06)}.items():
        for u, e in zip("ABC", errs):
            rows.append({"trained_on": net, "train_set": f"{net}-rot-1,2", "test_set": f"{u}-rot-3", "test_user": u,
                         "no_ik": 2 * e, "ik": e})
    t = C.user_summary("6x8x8x2", rows)
    by = {r[0]: r for r in t.rows}
    assert by["A"][2] == pytest.approx(0.01) and by["A"][4] == pytest.approx(0.06)
    assert by["B"][2] == pytest.approx(0.02) and by["B"][4] == pytest.approx(0.05)
    assert by["All"][1] is None and by["All"][4] == pytest.approx(0.04)
    md = t.to_markdown()
    assert "| All | — | — |" in md and "0.060000" in md
    res = C.user_results("6x8x8x2", rows).to_markdown()
    assert '| " | " | B-rot-3 |' in res  # appendix C's ditto marks


def test_table_csv_keeps_full_precision(tmp_path):
    t = C.Table("k", "T", ["a", "b"], [["x", 0.0123456789], ["y", None]])
    rows = list(csv.reader(open(t.write_csv(tmp_path / "k.csv"))))
    assert rows == [["a", "b"], ["x", "0.0123456789"], ["y", ""]]


# ------------------------------------------------------------------------------------------ takes
def test_procedural_take_gives_the_true_elbow_back(tmp_path):
    from armnet.body import THESIS_USERS
    from armnet.motion import task_motion
    from armnet.poses import Poses

    lab = TakeLabels("B", "rot", 1, 1)
    motion = task_motion("rot", THESIS_USERS["B"], seed=3, duration_s=6.0, rate_hz=60.0)
    path = E.write_motion_take(tmp_path, motion, lab, sides=("right",),
                               measurements=E.measured(THESIS_USERS["B"], "B"))
    take = open_take(path)
    assert take.labels == lab
    arms = E.arms_from_take(take)
    assert [a.labels["side"] for a in arms] == ["right"]
    arm = arms[0]
    # upper-arm length as measured, elbow within the sensors' re-attachment/distortion error of the truth
    assert np.allclose(np.linalg.norm(arm.elbow - arm.shoulder, axis=1), arm.measurements.upper_arm_m, atol=1e-6)
    true = Poses(motion.elbow["right"], motion.hand["right"].rot).relative_to(motion.torso).pos
    t_motion = motion.t - motion.t[0]
    idx = np.clip(np.searchsorted(t_motion, arm.t), 0, len(t_motion) - 1)
    err = np.linalg.norm(arm.elbow - true[idx], axis=1)
    # nearly constant (p5-p95 4.4-6.0 cm here): the session's upper-arm sensor re-attachment, whose effect depends on
    # the pose the built-in subject holds (its elbows now come from people's swivel table)
    assert np.median(err) < 0.06 and np.percentile(err, 95) - np.percentile(err, 5) < 0.03


def test_tiny_end_to_end_run_writes_appendix_c_tables_and_plots(tmp_path):
    takes = E.make_procedural_takes(tmp_path / "takes", original=("A", "B"), new=("G",), duration_s=8.0,
                                    progress=False)
    recs = E.load_recordings(takes, progress=False)
    coll = E.Collection(recs)
    assert coll.original_users() == ["A", "B"] and coll.new_users() == ["G"]
    opts = E.Options.quick(exp1_shapes=[(4,)], retrain_shapes=[(4, 4)], exp2_shapes=[(4, 4)], epochs=2,
                           patience=2, progress=False)
    runner = E.Runner(coll, tmp_path / "out", opts, "test")
    out = runner.run()
    tdir = tmp_path / "out" / "tables"
    for key in ("c11_summary", "c12_summary", "c1_errors", "c21_results_6x4x4x2", "c21_summary_6x4x4x2",
                "c22_results_6x4x4x2", "c22_summary_6x4x4x2", "c3_1a", "c3_1b", "c3_2a", "c3_2b", "c3_3a", "c3_3b",
                "c3_summary", "c3_errors"):
        assert (tdir / f"{key}.csv").exists(), key
    md = (tdir / "tables.md").read_text()
    assert "A-rand-1,2,3" in md and "A-both-1,2,3" in md and "all-rot-1,2" in md and "G-highrot-1" in md
    res = runner.results
    assert out["results"] == len(res) > 0
    # experiment 2: trained on runs 1,2, tested on run 3 only; every user's network on every user's test set
    user_rows = [r for r in res if r["experiment"] == "2-user"]
    assert {r["test_set"] for r in user_rows} == {"A-rot-3", "B-rot-3"}
    assert {r["train_set"] for r in user_rows} == {"A-rot-1,2", "B-rot-1,2", "all-rot-1,2"}
    # experiment 3: new users only in scenarios 3a/3b, and only on the other session's takes
    s3 = [r for r in res if r.get("scenario") in ("3a", "3b")]
    assert s3 and {r["test_user"] for r in s3} == {"G"} and {r["session"] for r in s3} == {"different"}
    assert {r["test_set"] for r in res if r.get("scenario") == "1a" and r["session"] == "different"} == \
        {"A-rot-4", "A-highrot-1", "B-rot-4", "B-highrot-1"}
    for r in res:
        assert r["n"] > 0 and np.isfinite(r["ik"]["mean_cm"]) and r["ik"]["p95_cm"] >= r["ik"]["median_cm"]
    pngs = sorted(p.name for p in (tmp_path / "out" / "plots").glob("*.png"))
    assert any(p.startswith("exp1_initial") and p.endswith("pitch_yaw.png") for p in pngs)
    assert any(p.startswith("exp2_user_specific") and p.endswith("positional_error.png") for p in pngs)
    assert any(p.startswith("exp3_3a") for p in pngs)
    assert (tmp_path / "out" / "results.csv").exists() and (tmp_path / "out" / "run.json").exists()


@pytest.mark.skipif(not os.environ.get("ARMNET_MOCAP_DIR"), reason="ARMNET_MOCAP_DIR not set")
def test_mocap_takes_have_users_tasks_and_sessions(tmp_path):
    root = Path(os.environ["ARMNET_MOCAP_DIR"])
    folder = E.make_mocap_takes(root, tmp_path / "takes", progress=False)
    coll = E.Collection(E.load_recordings(folder, progress=False))
    assert coll.original_users() == sorted(E.MOCAP_ORIGINAL)
    assert coll.new_users() == sorted(E.MOCAP_NEW)
    assert coll.runs("active", "rot", 1) == [1, 2, 3]
    assert {r.task for r in coll.find(session=2)} == {"rand", "rot", "highrot"}
    # one-handed waving keeps only the working arm; both-hands tasks keep both
    rot = coll.find(("active",), ("rot",), (1,), 1)[0]
    assert [a.labels["side"] for a in rot.arms] == ["right"]
    high = coll.find(("active",), ("highrot",), None, 2)[0]
    assert sorted(a.labels["side"] for a in high.arms) == ["left", "right"]
    assert all(a.labels["side"] == "right" for r in coll.find(tasks=("rot",)) for a in r.arms)
