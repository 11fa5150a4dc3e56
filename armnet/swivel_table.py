"""How real people swivel their elbows: a small table of the elbow swivel given the hand position, fitted from
optical motion capture (``python -m training swivel-table``) and shipped as ``armnet/data/swivel_table.json``.

The table is a regular grid over the right-arm hand position relative to the shoulder, divided by the arm length
``l_ua + l_la`` (torso frame: X to the subject's left, Y up, Z forward). Each node holds the kernel-weighted
circular mean of the ``swivel`` arm specification's angle (:func:`armnet.armspec.swivel_from_elbow`) as a unit
vector scaled by the mean resultant length (so a node where people disagree has a short vector), and the
circular spread in radians; likewise the hand's roll about the forearm (``roll_vec``, ``roll_spread``: the angle of
the palm normal from the elbow's hinge axis, :func:`armnet.motion.hand_roll`). :func:`SwivelTable.lookup` interpolates trilinearly, so the swivel is smooth in the
hand position; outside the grid the nearest face is used.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

FORMAT = "armnet-swivel-table"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class SwivelTable:
    """Grid axes ``(x, y, z)`` (normalised hand position), ``vec`` (nx,ny,nz,2) mean (cos, sin) times the
    resultant length, ``spread`` (nx,ny,nz) circular standard deviation (radians), and the fit's metadata."""

    axes: tuple[np.ndarray, np.ndarray, np.ndarray]
    vec: np.ndarray
    spread: np.ndarray
    roll_vec: np.ndarray
    roll_spread: np.ndarray
    tilt: np.ndarray
    roll_slope: np.ndarray
    meta: dict

    def _interp(self, values: np.ndarray, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, float)
        idx, frac = [], []
        for k, ax in enumerate(self.axes):
            u = np.clip(p[..., k], ax[0], ax[-1])
            i = np.clip(np.searchsorted(ax, u, side="right") - 1, 0, len(ax) - 2)
            idx.append(i)
            frac.append((u - ax[i]) / (ax[i + 1] - ax[i]))
        out: np.ndarray | float = 0.0
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    w = ((frac[0] if dx else 1 - frac[0]) * (frac[1] if dy else 1 - frac[1])
                         * (frac[2] if dz else 1 - frac[2]))
                    v = values[idx[0] + dx, idx[1] + dy, idx[2] + dz]
                    out = out + (w[..., None] * v if v.ndim > w.ndim else w * v)
        return np.asarray(out)

    def lookup(self, hand_rel_shoulder_over_reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean swivel (radians, ``swivel`` specification) and its spread (radians) for right-arm hand positions
        relative to the shoulder divided by the arm length (..., 3)."""
        v = self._interp(self.vec, hand_rel_shoulder_over_reach)
        return np.arctan2(v[..., 1], v[..., 0]), self._interp(self.spread, hand_rel_shoulder_over_reach)

    def lookup_roll(self, hand_rel_shoulder_over_reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean hand roll about the forearm (radians, :func:`armnet.motion.hand_roll`) and its spread."""
        v = self._interp(self.roll_vec, hand_rel_shoulder_over_reach)
        return np.arctan2(v[..., 1], v[..., 0]), self._interp(self.roll_spread, hand_rel_shoulder_over_reach)

    def lookup_tilt(self, hand_rel_shoulder_over_reach: np.ndarray) -> np.ndarray:
        """Mean wrist bend (rotation vector in the hand frame, radians) (..., 3)."""
        return self._interp(self.tilt, hand_rel_shoulder_over_reach)

    def to_dict(self) -> dict:
        r = lambda a: np.round(np.asarray(a, float), 4).tolist()  # noqa: E731
        return {"format": FORMAT, "format_version": FORMAT_VERSION, "axes": [r(a) for a in self.axes],
                "vec": r(self.vec), "spread": r(self.spread), "roll_vec": r(self.roll_vec),
                "roll_spread": r(self.roll_spread), "tilt": r(self.tilt), "roll_slope": r(self.roll_slope), "meta": self.meta}

    @staticmethod
    def from_dict(d: dict, source: str = "swivel table") -> "SwivelTable":
        if d.get("format") != FORMAT or int(d.get("format_version", 0)) != FORMAT_VERSION:
            raise ValueError(f"{source}: not an {FORMAT} v{FORMAT_VERSION} file")
        axes = tuple(np.asarray(a, float) for a in d["axes"])
        try:
            arrays = [np.asarray(d[k], float) for k in ("vec", "spread", "roll_vec", "roll_spread", "tilt", "roll_slope")]
        except (KeyError, ValueError, TypeError) as exc:
            raise ValueError(f"{source}: bad or missing table arrays ({exc})") from None
        shape = tuple(len(a) for a in axes)
        if len(axes) != 3 or any(len(a) < 2 or np.any(np.diff(a) <= 0) for a in axes):
            raise ValueError(f"{source}: axes must be three increasing lists of at least two values")
        for a, want in zip(arrays, (shape + (2,), shape, shape + (2,), shape, shape + (3,), shape), strict=True):
            if a.shape != want or not np.isfinite(a).all():
                raise ValueError(f"{source}: an array of shape {a.shape} (want {want}, finite) does not match the axes")
        vec, spread, roll_vec, roll_spread, tilt, roll_slope = arrays
        return SwivelTable(axes, vec, spread, roll_vec, roll_spread, tilt, roll_slope, dict(d.get("meta", {})))


def default_table_path() -> Path:
    return Path(__file__).parent / "data" / "swivel_table.json"


def read_table(path) -> SwivelTable:
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the swivel table ({exc})") from None
    return SwivelTable.from_dict(d, str(path))


@lru_cache(maxsize=1)
def default_table() -> SwivelTable:
    """The shipped table (read once)."""
    return read_table(default_table_path())
