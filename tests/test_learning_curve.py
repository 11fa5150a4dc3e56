"""The learning curve's subset draw, pooling and fits (training.learning_curve; no training here)."""

from __future__ import annotations

import numpy as np

from training import learning_curve as lc

# a fold's training groups as in the real data: one source with a single group, two with several
GROUPS = {"bandai1": "bandai", "bandai1n": "bandai", "bandai2A": "bandai", "cmu16": "cmu_asf",
          **{f"cmu{i}": "cmu_daz" for i in (3, 7, 8, 9, 10, 12)}}


def test_subsets_are_nested_in_k_and_cover_the_sources_once_k_allows():
    sources = set(GROUPS.values())
    for draw in range(20):
        subsets = {k: lc.subset(GROUPS, k, lc.draw_rng(draw, 3)) for k in range(1, len(GROUPS) + 1)}
        for k, s in subsets.items():
            assert len(s) == k == len(set(s)) and set(s) <= set(GROUPS)
            chosen_sources = {GROUPS[g] for g in s}
            assert chosen_sources == sources if k >= len(sources) else len(chosen_sources) == k
            if k > 1:
                assert set(subsets[k - 1]) < set(s)  # a larger subset adds people to the smaller one
        assert subsets[len(GROUPS)] == sorted(GROUPS)
    assert lc.subset(GROUPS, 0, lc.draw_rng(0, 0)) == lc.subset(GROUPS, 99, lc.draw_rng(5, 1)) == sorted(GROUPS)


def test_draws_are_reproducible_and_differ_between_draws_and_folds():
    assert lc.subset(GROUPS, 4, lc.draw_rng(1, 2)) == lc.subset(GROUPS, 4, lc.draw_rng(1, 2))
    assert len({tuple(lc.subset(GROUPS, 4, lc.draw_rng(d, 0))) for d in range(10)}) > 3
    assert len({tuple(lc.subset(GROUPS, 4, lc.draw_rng(0, f))) for f in range(10)}) > 3
    # within a source the draw is even: the single-source group is always in, the others come up alike
    counts: dict[str, int] = {}
    for d in range(400):
        for g in lc.subset(GROUPS, 3, lc.draw_rng(d, 0)):
            counts[g] = counts.get(g, 0) + 1
    assert counts["cmu16"] == 400
    assert all(abs(counts[g] - 400 / 3) < 45 for g in ("bandai1", "bandai1n", "bandai2A"))
    assert all(abs(counts[f"cmu{i}"] - 400 / 6) < 30 for i in (3, 7, 8, 9, 10, 12))


def test_pooling_counts_every_held_out_frame_once_and_only_complete_folds(tmp_path):
    rng = np.random.default_rng(0)
    entries, every = {}, {}
    for k in (2, 0):
        for fold, n in (("f1", 50), ("f2", 150)):
            d = {"bandai": rng.uniform(0, 0.05, n), "cmu_daz": rng.uniform(0, 0.03, n // 2)}
            np.savez(tmp_path / f"{k}_{fold}.npz", **d)
            every.setdefault(k, []).append(d)
            entries[f"0|{k}|{fold}"] = {"draw": 0, "k": k, "fold": fold, "dist": f"{k}_{fold}.npz",
                                        "n_groups": 2 if k else (12 if fold == "f1" else 7),
                                        "train_frames": 5000 if k else 20000}
    pool = lc.pooled({"entries": entries, "max_frames": 20000}, tmp_path)["0"]
    for k, ds in every.items():
        allv = np.concatenate([x for d in ds for x in d.values()])
        assert pool[str(k)]["overall"]["n"] == allv.size
        assert np.isclose(pool[str(k)]["overall"]["mean_cm"], 100 * allv.mean())
        bandai = np.concatenate([d["bandai"] for d in ds])
        assert np.isclose(pool[str(k)]["per_source"]["bandai"]["p95_cm"], 100 * np.percentile(bandai, 95))
    assert lc.pooled({"entries": entries, "max_frames": 20000, "folds": ["f1", "f2", "f3"]}, tmp_path) == {}
    assert pool["0"]["n_groups"] == 9.5 and pool["2"]["folds_short_of_cap"] == 2 and pool["0"]["folds_short_of_cap"] == 0


def test_fits_recover_a_known_curve_and_its_goal():
    k = np.array([2, 3, 4, 5, 7, 9, 10.6])
    p = lc.fit_power(k, 0.8 + 2.0 * k ** -0.7)
    assert abs(p["a"] - 0.8) < 0.01 and abs(p["c"] - 0.7) < 0.02 and p["rms_cm"] < 1e-3
    assert abs(p["k_goal"] - (2.0 / 0.2) ** (1 / 0.7)) < 0.5
    assert lc.fit_power(k, 1.5 + 2.0 * k ** -0.7)["k_goal"] is None  # the asymptote above the goal
    lg = lc.fit_log(k, 3.0 - 0.5 * np.log(k))
    assert abs(lg["beta"] + 0.5) < 1e-9 and abs(lg["k_goal"] - np.exp(4.0)) < 1e-6
    assert lc.fit_log(k, 1.5 + 0.0 * k)["k_goal"] is None


def test_same_source_table_and_fit_recover_which_people_help(tmp_path):
    # fold "fb" holds out a bandai performer, "fc" a cmu one; a subset's error falls with its same-source groups
    # for "fb" (-1 cm per ln(1 + n)) and with its other-source groups for "fc" (-0.5 cm per ln(1 + n))
    src = {"b1": "bandai", "b2": "bandai", "b3": "bandai", "c1": "cmu", "c2": "cmu", "c3": "cmu"}
    entries = {}
    subsets = [["b1"], ["c1"], ["b1", "c1"], ["b1", "b2", "c1"], ["b1", "c1", "c2"], ["b1", "b2", "b3", "c1"],
               ["b1", "c1", "c2", "c3"], ["b2", "b3"], ["c2", "c3"]]
    for fold, held in (("fb", "bandai"), ("fc", "cmu")):
        for i, groups in enumerate(subsets):
            same = sum(src[g] == held for g in groups)
            other = len(groups) - same
            cm = 3.0 - (np.log1p(same) if fold == "fb" else 0.5 * np.log1p(other))
            np.savez(tmp_path / f"{fold}{i}.npz", **{held: np.full(10, cm / 100)})
            entries[f"0|{i}|{fold}"] = {"draw": 0, "k": i, "fold": fold, "groups": groups, "dist": f"{fold}{i}.npz"}
    entries["1|0|fb"] = dict(entries["0|0|fb"], draw=1)  # the same subset again: counted once
    report = {"entries": entries, "group_sources": src, "held_out_sources": {"fb": ["bandai"], "fc": ["cmu"]}}
    same = lc.by_same_source(report, tmp_path)
    assert same["table"]["fb"][1][1] == 4 and np.isclose(same["table"]["fb"][0][0], 3.0)
    assert np.isclose(same["fit"]["bandai"]["same"], -1.0) and abs(same["fit"]["bandai"]["other"]) < 1e-9
    assert np.isclose(same["fit"]["cmu"]["other"], -0.5) and abs(same["fit"]["cmu"]["same"]) < 1e-9
