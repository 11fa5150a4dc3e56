"""The positional error of 4.1.3: distances between target and predicted elbows (metres)."""

from __future__ import annotations

import numpy as np


def elbow_distances(target: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """``Distance_p = |E_target - E_pred|`` per pattern, metres (N,)."""
    return np.linalg.norm(np.asarray(target, dtype=float) - np.asarray(predicted, dtype=float), axis=-1)


def error_summary(distances_m: np.ndarray) -> dict[str, float]:
    """Mean (the thesis's positional error), median and 95th percentile in centimetres, and the count."""
    d = np.asarray(distances_m, dtype=float).ravel() * 100.0
    if d.size == 0:
        return {"mean_cm": float("nan"), "median_cm": float("nan"), "p95_cm": float("nan"), "n": 0}
    return {"mean_cm": float(d.mean()), "median_cm": float(np.median(d)), "p95_cm": float(np.percentile(d, 95)),
            "n": int(d.size)}
