"""The calibration study's calibration sets (training.calibration_study): nothing is trained here."""

import numpy as np
import pytest

from training import data
from training.calibration_study import calibration_arms, frame_rate, seconds_per_performer
from training.ceiling_study import take_halves
from training.data import Arm


def fake_arm(performer: str, content: str, take: str, side: str, n: int, rate: float = 30.0) -> Arm:
    z = np.zeros((n, 3))
    return Arm(t=np.arange(n) / rate, hand_pos=z, hand_rot=np.zeros((n, 3, 3)), elbow=z, shoulder=np.zeros(3),
               measurements=None, labels={"performer": performer, "content": content, "take": take, "side": side,
                                          "source": "src"})


def group() -> list[Arm]:
    """p1: four 4-second takes at 30 Hz (the left arm one frame shorter, as cleaning leaves it); p2: three
    3-second trials at 120 Hz, numbered so that string order is not number order."""
    arms = []
    for i in (1, 2, 3, 4):
        arms += [fake_arm("p1", "wave", f"p1-wave-{i}", "right", 120), fake_arm("p1", "wave", f"p1-wave-{i}", "left", 119)]
    for i in (2, 10, 11):
        arms += [fake_arm("p2", f"trial{i}", f"p2-trial{i}-1", s, 360, 120.0) for s in ("right", "left")]
    return arms


def takes(arms):
    return {a.labels["take"] for a in arms}


def test_first_seconds_per_performer_from_half_a_only_both_arms():
    a, b = take_halves(group())
    for s in (1.0, 2.0, 5.0, 7.5):
        calib = calibration_arms(a, s)
        assert takes(calib) <= takes(a) and not takes(calib) & takes(b), "a frame from half B"
        per = seconds_per_performer(calib)
        assert set(per) == {"p1", "p2"}
        for p, got in per.items():
            available = seconds_per_performer([x for x in a if x.labels["performer"] == p])[p]
            assert got == pytest.approx(min(s, available), abs=1 / 30)
        # both arms of every take used, each from its first frame, the same time span
        for take in takes(calib):
            pair = [x for x in calib if x.labels["take"] == take]
            assert sorted(x.labels["side"] for x in pair) == ["left", "right"]
            src = {x.labels["side"]: x for x in a if x.labels["take"] == take}
            for x in pair:
                np.testing.assert_array_equal(x.t, src[x.labels["side"]].t[:len(x)])
            assert abs(pair[0].t[-1] - pair[1].t[-1]) <= 1 / 30 + 1e-9


def test_takes_are_used_in_a_order_and_lengths_follow_each_arms_rate():
    a, _ = take_halves(group())
    p1_a = sorted(takes(x for x in a if x.labels["performer"] == "p1"))  # p1-wave-1, p1-wave-3
    calib = calibration_arms(a, 5.0)  # 4 s of the first take, 1 s of the second
    p1 = [x for x in calib if x.labels["performer"] == "p1"]
    by_take = {t: [x for x in p1 if x.labels["take"] == t] for t in p1_a}
    assert [len(x) for x in by_take[p1_a[0]]] in ([120, 119], [119, 120])
    assert sorted(len(x) for x in by_take[p1_a[1]]) == [30, 30]
    # p2 at 120 Hz: its A trials by number (trial2, trial11), 3 s of the first, 2 s of the second
    p2 = {x.labels["take"]: len(x) for x in calib if x.labels["performer"] == "p2"}
    assert p2 == {"p2-trial2-1": 360, "p2-trial11-1": 240}
    assert frame_rate(p2_arm := next(x for x in calib if x.labels["performer"] == "p2")) == pytest.approx(120.0)
    assert len(p2_arm) in (360, 240)
    # short: the first take only; long: all of A
    assert takes(calibration_arms(a, 1.0)) == {p1_a[0], "p2-trial2-1"}
    assert data.n_frames(calibration_arms(a, 1000.0)) == data.n_frames(a)
    with pytest.raises(ValueError):
        calibration_arms(a, 0.0)


def test_figures_pool_every_b_frame_once_and_name_the_calibration_length(tmp_path):
    from training.calibration_study import figure_lines, markdown

    rng = np.random.default_rng(0)
    (tmp_path / "errors").mkdir()
    report = {"folds": ["loso:x", "loso:y"], "split": {}, "measured": {}}
    dist = {}
    for fold, n in (("x", 50), ("y", 150)):
        report["split"][f"loso:{fold}"] = {"A": {"takes": 1, "frames": 10}, "B": {"takes": 1, "frames": n}}
        for cond, scale in (("unseen", 0.03), ("s10", 0.01)):
            d = rng.uniform(0, 2 * scale, n)
            dist[(fold, cond)] = d.astype(np.float32).astype(float)
            np.savez_compressed(tmp_path / "errors" / f"loso_{fold}_{cond}.npz", dist=d.astype(np.float32),
                                source=np.array([fold] * n))
            entry = {"fold": f"loso:{fold}", "condition": cond}
            if cond != "unseen":
                entry.update(personalise_seconds=2.0 if fold == "x" else 4.0, guard_increase_cm=0.5,
                             calib_seconds_total=10.0, calib_frames=600, kept_original=False)
            report["measured"][f"loso:{fold}|{cond}"] = entry
    lines = dict(x.split("=") for x in figure_lines(report, tmp_path))
    pooled = np.concatenate([dist[("x", "s10")], dist[("y", "s10")]]) * 100
    assert float(lines["calib_elbow_err_cm_loso_s10"]) == pytest.approx(pooled.mean(), abs=0.006)
    assert float(lines["calib_elbow_err_p95_cm_loso_s10"]) == pytest.approx(np.percentile(pooled, 95), abs=0.006)
    assert float(lines["calib_elbow_err_cm_loso_s10_fold_y"]) == pytest.approx(dist[("y", "s10")].mean() * 100,
                                                                               abs=0.006)
    assert "calib_elbow_err_cm_loso_unseen" in lines and lines["calib_personalise_seconds_loso_s10"] == "3.0"
    table = markdown(report, tmp_path)
    assert "| 10 s on B |" in table and "**LOSO pooled** (goal 2.0; 2 of 2 folds)" in table
    # a fold without the calibration: its cell is empty and the pooled row is not claimed
    del report["measured"]["loso:y|s10"]
    table = markdown(report, tmp_path)
    pooled_row = next(r for r in table.splitlines() if r.startswith("| **LOSO pooled**"))
    assert pooled_row.rstrip(" |").endswith("-")
