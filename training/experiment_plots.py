"""The thesis's experiment figures as PNG files: pitch and yaw predicted vs target over the patterns (figures 5.1,
5.3, 6.1, 6.3, 7.1), positional error over the patterns without and with IK (figures 6.2, 6.4, 7.2). Training
and validation curves come from :func:`training.train.plot_curves`.

Inputs are plain arrays so any experiment can use them: ``outputs``/``targets`` (N,2) in the network's units
(pitch, yaw / 360 for the thesis specifications), distances in metres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (no screen needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi: int = 100) -> Path:
    """Lay out, write ``fig`` as a PNG (creating its folder) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


def plot_pitch_yaw(outputs: np.ndarray, targets: np.ndarray, path, title: str,
                   names=("pitch", "yaw"), unit: str = "/ 360°") -> Path:
    """Network outputs against their targets over the patterns, one panel per output (thesis figure 6.1 a, b)."""
    plt = pyplot()
    outputs, targets = np.asarray(outputs, float), np.asarray(targets, float)
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.6 * len(names)), sharex=True)
    axes = np.atleast_1d(axes)
    for k, (ax, name) in enumerate(zip(axes, names)):
        ax.plot(targets[:, k], lw=1.2, label="target")
        ax.plot(outputs[:, k], lw=1.0, label="network")
        ax.set_ylabel(f"{name} {unit}")
        ax.legend(loc="upper right", fontsize=8)
    axes[0].set_title(title, fontsize=10)
    axes[-1].set_xlabel("pattern")
    return save_figure(fig, path)


def plot_positional_error(dist_no_ik_m: np.ndarray, dist_ik_m: np.ndarray, path, title: str) -> Path:
    """Elbow positional error (cm) over the patterns without and with the IK correction (figure 6.2)."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(8, 4.8), sharex=True, sharey=True)
    for ax, d, label in ((axes[0], dist_no_ik_m, "without IK"), (axes[1], dist_ik_m, "with IK")):
        d = np.asarray(d, float) * 100.0
        ax.plot(d, lw=0.9)
        ax.set_ylabel("error (cm)")
        ax.set_title(f"{label}: mean {d.mean():.1f} cm, median {np.median(d):.1f} cm, "
                     f"p95 {np.percentile(d, 95):.1f} cm" if d.size else label, fontsize=9)
    fig.suptitle(title, fontsize=10)
    axes[-1].set_xlabel("pattern")
    return save_figure(fig, path)
