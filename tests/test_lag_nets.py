"""training.nets sequence models over a hand6d-window row's lags: they train, export through the normal path
(alone and inside the recipe's ensemble) and onnxruntime agrees with torch; source-balanced patterns."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from armnet import armspec
from armnet.model import OnnxPredictor
from training import data, pipeline
from training.default_model import train_recipe
from training.nets import lag_columns
from training.synthetic import synthetic_arms

LAGS = [1 / 30, 4 / 30, 16 / 30]


@pytest.fixture(scope="module")
def arms():
    return synthetic_arms(3, seed=2, seconds=6)


def test_lag_columns_are_the_lags_oldest_first_each_with_the_frame_columns():
    cols = np.array(lag_columns(10 + 9 * 3)).reshape(3, 19)
    assert (cols[:, :10] == np.arange(10)).all()
    assert cols[0, 10] == 10 + 9 * 2 and cols[-1, 10:].tolist() == list(range(10, 19))  # longest lag first
    with pytest.raises(ValueError):
        lag_columns(47)


def _ort_vs_torch(net, path, x) -> float:
    with torch.no_grad():
        return float(np.max(np.abs(OnnxPredictor(path).run(x) - net(torch.from_numpy(x)).numpy())))


@pytest.mark.parametrize("arch,hidden", [("conv", (16, 16)), ("gru", (16,))])
def test_lag_arch_trains_and_exports_like_torch(arch, hidden, arms, tmp_path):
    kind = replace(pipeline.get_kind("window", hidden=hidden, arch=arch, max_epochs=2),
                   layout=("hand6d-window", 1, {"lags_s": LAGS}))
    net, hist, summary = pipeline.train_kind(kind, arms[:2], seed=0, progress=False)
    assert summary["arch"] == arch and len(hist.val) == 2 and np.isfinite(hist.val).all()
    path = pipeline.export_kind(net, kind, tmp_path / f"{arch}.onnx", arch, arms)
    x = data.patterns(arms[2:], kind.layout, armspec.get_spec("swivel", 1)).x
    assert _ort_vs_torch(net, path, x) < 1e-4
    x2 = np.random.default_rng(0).normal(size=(2, x.shape[1])).astype(np.float32)  # the live call's shape
    assert _ort_vs_torch(net, path, x2) < 1e-4


def test_lag_arch_members_export_inside_the_recipe_ensemble(arms, tmp_path):
    net, kind, _, summary = train_recipe(arms[:2], seeds=(0,), augment={}, max_epochs=1, progress=False,
                                         lags_s=LAGS, arch="gru", hidden=(8,), balance="source")
    assert "gru8" in net.shape and "(first 10)" in net.shape and summary["arch"] == "gru"
    path = pipeline.export_kind(net, kind, tmp_path / "ens.onnx", "ens", arms)
    x = data.patterns(arms[2:], kind.layout, armspec.get_spec("swivel", 1)).x
    assert _ort_vs_torch(net, path, x) < 1e-4


def test_unknown_or_misplaced_arch_is_refused():
    with pytest.raises(ValueError):
        pipeline.get_kind("frame", arch="gru")
    with pytest.raises(ValueError):
        pipeline.get_kind("window", arch="lstm")


def test_balanced_patterns_weigh_every_group_equally(arms):
    groups = ["big", "big", "small"]
    small = arms[2].subset(slice(0, 10))
    p = data.Patterns.concat([data.patterns(arms[:2], ("hand6d", 1, {}), armspec.get_spec("swivel", 1)),
                              data.arm_patterns(small, ("hand6d", 1, {}), armspec.get_spec("swivel", 1),
                                                block_base=2_000_000)])
    b = pipeline.balanced(p, groups, np.random.default_rng(0))
    share = np.mean(b.block // 1_000_000 == 2)
    assert len(b) == len(p) and np.mean(p.block // 1_000_000 == 2) < 0.05 and 0.45 < share < 0.55
    unweighted = pipeline.balanced(p, groups, np.random.default_rng(0), power=0.0)
    assert np.mean(unweighted.block // 1_000_000 == 2) < 0.05


def test_ablation_selects_variants_by_name():
    from training import ablation

    assert list(ablation.select(["gru over the 1 s"])) == ["+ GRU over the 1 s lags (window members)",
                                                          "+ source-balanced, GRU over the 1 s lags"]
    assert ablation.select([]) is ablation.VARIANTS
    with pytest.raises(ValueError):
        ablation.select(["no such variant"])
