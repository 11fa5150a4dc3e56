"""Evaluation (4.1.3): elbow positional error with and without IK, through the run-time path
(:mod:`armnet.model` predictors, :func:`armnet.arms.solve_arm`, :mod:`armnet.metrics`), plus the thesis's plots."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armnet import armspec, metrics
from armnet.arms import solve_arm
from armnet.poses import Poses

from training.data import Arm


@dataclass
class ArmResult:
    """Per-frame results of one arm: true, predicted (no IK) and IK-corrected elbows (N,3) m."""

    arm: Arm
    elbow_pred: np.ndarray
    elbow_ik: np.ndarray

    @property
    def dist_no_ik(self) -> np.ndarray:
        return metrics.elbow_distances(self.arm.elbow, self.elbow_pred)

    @property
    def dist_ik(self) -> np.ndarray:
        return metrics.elbow_distances(self.arm.elbow, self.elbow_ik)


def run_arm(predictor, arm: Arm) -> ArmResult:
    """Predict one arm's take frame by frame history (the whole take in one call, causal), then IK-correct."""
    predictor.reset()
    ctx = {"context": arm.context} if getattr(predictor, "context_names", None) else {}  # only models that use it
    pred = predictor.predict_elbow(arm.hand_pos, arm.hand_rot, arm.measurements, stream=arm.labels.get("side", "right"),
                                   t=arm.t, **ctx)
    solved = solve_arm(Poses(arm.hand_pos, arm.hand_rot), arm.measurements, pred, ik=True)
    return ArmResult(arm, np.asarray(pred, float), solved.elbow)


def run(predictor, arms: list[Arm]) -> list[ArmResult]:
    return [run_arm(predictor, a) for a in arms]


def summary(results: list[ArmResult]) -> dict:
    """Mean/median/p95 elbow error in cm with and without IK over all frames of ``results``."""
    if not results:
        return {"with_ik": metrics.error_summary(np.zeros(0)), "without_ik": metrics.error_summary(np.zeros(0))}
    return {"with_ik": metrics.error_summary(np.concatenate([r.dist_ik for r in results])),
            "without_ik": metrics.error_summary(np.concatenate([r.dist_no_ik for r in results]))}


def plot_arm(result: ArmResult, path: Path, title: str) -> Path:
    """The thesis's figures for one take: pitch and yaw (thesis-pitch-yaw, /360) predicted vs target over the
    frames (figure 6.1) and the positional error with and without IK (figure 6.2), as one PNG."""
    from .experiment_plots import pyplot, save_figure

    plt = pyplot()

    a = result.arm
    spec = armspec.get_spec("thesis-pitch-yaw", 1)
    target = spec.encode(a.elbow, a.hand_pos, a.measurements)
    pred = spec.encode(result.elbow_ik, a.hand_pos, a.measurements)
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for k, name in enumerate(("pitch", "yaw")):
        axes[k].plot(target[:, k], label="target")
        axes[k].plot(pred[:, k], label="predicted (with IK)")
        axes[k].set_ylabel(f"{name} / 360°")
        axes[k].legend(loc="upper right", fontsize=8)
    axes[2].plot(result.dist_ik * 100, label="with IK")
    axes[2].plot(result.dist_no_ik * 100, label="without IK", alpha=0.6)
    axes[2].set_ylabel("elbow error (cm)")
    axes[2].set_xlabel("pattern (frame)")
    axes[2].legend(loc="upper right", fontsize=8)
    axes[0].set_title(title)
    return save_figure(fig, path)
