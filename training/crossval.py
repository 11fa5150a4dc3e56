"""Honest accuracy: leave-one-performer-out (LOPO) and leave-one-source-out (LOSO) folds over several mocap folders.

A *source* is a capture source with its own skeleton: the first folder under a mocap root (``bandai``, ``cmu_daz``,
``cmu_asf``). A *performer* is the file-name group of :func:`armnet.mocap.labels_from_name` (one actor each). Every
fold trains a recipe on everything but the held-out performers (or source) and measures elbow error with IK on the
held-out arms only, through the exported ONNX file (the run-time path). Files that do not load are skipped with the
reason printed, never silently.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from training import data, evaluate
from training.data import Arm, CleanReport

# LOPO folds: whole performer groups held out together (groups of CMU subjects keep the number of folds small).
LOPO_FOLDS: dict[str, tuple[str, ...]] = {
    "bandai2B": ("bandai2B",), "bandai2A": ("bandai2A",), "bandai1_1n": ("bandai1", "bandai1n"),
    "cmu13_14": ("cmu13", "cmu14"), "cmu3_7_8_9_10_12": ("cmu3", "cmu7", "cmu8", "cmu9", "cmu10", "cmu12"),
}

# Issue #14's goals for these protocols, cm with IK: the mean elbow error, and the LOPO p95.
GOALS_CM: dict[str, float] = {"lopo": 1.0, "loso": 2.0}
GOAL_P95_CM_LOPO = 3.0


def source_of(root: Path, path: Path) -> str:
    """The capture source of a file: its first folder under ``root`` (the file's name-parsed source otherwise)."""
    rel = Path(path).relative_to(root)
    if len(rel.parts) > 1:
        return rel.parts[0]
    from armnet.mocap import labels_from_name

    return labels_from_name(path).source


def load_arms(roots, report: CleanReport | None = None, log=sys.stderr) -> list[Arm]:
    """Cleaned arms (right + mirrored left) of every BVH under each root, labelled with ``source`` (folder),
    ``performer``, ``file`` and ``take``; files that fail to load are skipped with the reason printed to ``log``."""
    from armnet.mocap import load_bvh_body_motion, mocap_files

    arms = []
    for root in roots:
        if not root:
            continue
        root = Path(root)
        for f in mocap_files(root):
            lab = dict(f.labels.to_dict(), source=source_of(root, f.path), take=f.labels.take_name, file=f.path.name)
            try:
                motion = load_bvh_body_motion(f.path)
            except (ValueError, KeyError, OSError) as exc:
                print(f"skipped {f.path.name}: {str(exc).splitlines()[0][:160]}", file=log)
                continue
            arms += data.cleaned(data.arms_from_motion(motion, lab), report)
    return arms


@dataclass
class Fold:
    """One fold: its name, the protocol (``lopo``/``loso``) and which arms are held out."""

    name: str
    protocol: str
    held_out: tuple[str, ...]
    key: str  # "performer" or "source"

    def split(self, arms: list[Arm]) -> tuple[list[Arm], list[Arm]]:
        test = [a for a in arms if a.labels[self.key] in self.held_out]
        train = [a for a in arms if a.labels[self.key] not in self.held_out]
        return train, test


def folds(arms: list[Arm], protocols=("lopo", "loso"), lopo=LOPO_FOLDS) -> list[Fold]:
    """The folds that have data: LOPO folds whose performers are present, one LOSO fold per source when there
    are at least two sources."""
    performers = {a.labels["performer"] for a in arms}
    sources = sorted({a.labels["source"] for a in arms})
    out = []
    if "lopo" in protocols:
        for name, group in lopo.items():
            present = tuple(p for p in group if p in performers)
            if present:
                out.append(Fold(name, "lopo", present, "performer"))
    if "loso" in protocols and len(sources) > 1:
        out += [Fold(s, "loso", (s,), "source") for s in sources]
    return out


@dataclass
class FoldResult:
    fold: Fold
    results: dict[str, list] = field(default_factory=dict)  # predictor name -> list[evaluate.ArmResult]
    train_frames: int = 0
    seconds: float = 0.0


def cap_frames(arms: list[Arm], max_frames: int | None, rng: np.random.Generator) -> list[Arm]:
    """At most ``max_frames`` frames, every arm keeping the same share (one contiguous stretch, velocities intact)."""
    return arms if not max_frames else data.cut_to(arms, max_frames, rng)


def run_folds(arms: list[Arm], fold_list: list[Fold], train_fn, extra_predictors: dict | None = None,
              max_train_frames: int | None = None, out_dir: Path = Path("out/crossval"), seed: int = 0,
              log=sys.stderr) -> list[FoldResult]:
    """For each fold: ``train_fn(train_arms, path) -> predictor`` (trains, exports to ``path``, loads it) and the
    fixed ``extra_predictors`` (no training), measured on the held-out arms."""
    import time

    out = []
    for fold in fold_list:
        t0 = time.time()
        train, test = fold.split(arms)
        train = cap_frames(train, max_train_frames, np.random.default_rng(seed))
        train = [replace(a, labels=dict(a.labels)) for a in train]
        fr = FoldResult(fold, train_frames=data.n_frames(train))
        path = Path(out_dir) / f"{fold.protocol}_{fold.name}.onnx"
        pred = train_fn(train, path)
        fr.results["model"] = evaluate.run(pred, test)
        for name, p in (extra_predictors or {}).items():
            fr.results[name] = evaluate.run(p, test)
        fr.seconds = time.time() - t0
        print(f"fold {fold.protocol} {fold.name}: {data.n_frames(test)} held-out frames, "
              f"{fr.train_frames} training frames, {fr.seconds:.0f} s", file=log)
        out.append(fr)
    return out


def distances(results: list) -> np.ndarray:
    """All per-frame IK elbow errors (m) of a list of ArmResults."""
    return np.concatenate([r.dist_ik for r in results]) if results else np.zeros(0)


def summarise(fold_results: list[FoldResult], predictor: str = "model") -> dict:
    """``{protocol: {"overall": summary, "per_source": {source: summary}, "per_fold": {fold: summary}}}``, each
    summary the mean/median/p95 elbow error (cm, with IK) over all held-out frames it covers (each frame once)."""
    from armnet.metrics import error_summary

    out: dict = {}
    for protocol in sorted({f.fold.protocol for f in fold_results}):
        frs = [f for f in fold_results if f.fold.protocol == protocol]
        every = [r for f in frs for r in f.results[predictor]]
        per_source = {}
        for s in sorted({r.arm.labels["source"] for r in every}):
            per_source[s] = error_summary(distances([r for r in every if r.arm.labels["source"] == s]))
        out[protocol] = {"overall": error_summary(distances(every)), "per_source": per_source,
                         "per_fold": {f.fold.name: error_summary(distances(f.results[predictor])) for f in frs}}
    return out


def print_figures(summary: dict, suffix: str = "", file=sys.stdout) -> None:
    """``name=value`` lines: ``elbow_err_cm_<protocol>``, ``elbow_err_p95_cm_<protocol>`` overall, then per source
    and per fold (``..._<protocol>_<source>``, ``..._<protocol>_fold_<fold>``); ``suffix`` names another predictor."""
    for protocol, s in summary.items():
        print(f"elbow_err_cm_{protocol}{suffix}={s['overall']['mean_cm']:.2f}", file=file)
        print(f"elbow_err_p95_cm_{protocol}{suffix}={s['overall']['p95_cm']:.2f}", file=file)
        for src, v in s["per_source"].items():
            print(f"elbow_err_cm_{protocol}{suffix}_{src}={v['mean_cm']:.2f}", file=file)
            print(f"elbow_err_p95_cm_{protocol}{suffix}_{src}={v['p95_cm']:.2f}", file=file)
        for name, v in s["per_fold"].items():
            print(f"elbow_err_cm_{protocol}{suffix}_fold_{name}={v['mean_cm']:.2f}", file=file)
