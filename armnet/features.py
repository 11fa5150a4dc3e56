"""Input layouts of the arm networks: one place that turns right-arm hand poses into network inputs.

Training (``training.data``) and runtime (``armnet.model``) both call :func:`encode`, so a model sees at run time
exactly the numbers it was trained on. A model file names its layout and parameters in its metadata
(``features: {"name", "version", "params"}``); :func:`check_layout` refuses anything else.

Everything here is in the right-arm torso frame (X to the subject's left, Y up, Z forward; metres, seconds):
left arms are mirrored by the caller before they get here.

Layouts
-------
``thesis-6`` v1
    The thesis's 6 inputs (2.5.1): hand position normalised by the maximum reach into [0,1] and the hand's Euler
    angles / 360. Delegated to :mod:`armnet.armspec` (the thesis encoding lives there, not here).
``hand6d`` v1
    Per frame, no temporal context: hand position relative to the shoulder divided by the arm length
    ``l_ua + l_la`` (3), the hand rotation as the continuous 6-D representation (6), and the upper-arm share
    ``l_ua / (l_ua + l_la)`` (1). 10 inputs, no Euler wrap.
``hand6d-window`` v1
    ``hand6d`` plus causal temporal context: for each lag ``L`` in ``params["lags_s"]`` (seconds) the change of
    the normalised hand position and of the 6-D rotation since ``t - L``, divided by ``L`` (so units are
    "per second" and do not depend on the frame rate). Past values are linearly interpolated in time from the
    frames seen so far; before the first frame the first frame is repeated (velocity 0). ``10 + 9 * len(lags)``
    inputs. At run time the predictor keeps the recent frames itself (a fixed window of history), so the ONNX
    graph stays a plain per-frame function.

Context inputs (``hand6d`` and ``hand6d-window``)
    ``params["context"]``, a list of names from ``CONTEXT``, appends 3 per-frame columns per name to the ``hand6d``
    base (after the upper-arm share, before any lag columns; the lags still differentiate only the hand's 9
    moving columns). ``"up"``: the room's up direction seen in the torso frame (a unit vector: live, the
    calibrated torso rotation's transpose applied to the transmitter's up; in mocap, the torso's own Y axis at
    the take's start seen in the current torso frame). ``"other_hand"``: the other wrist's position relative to
    this arm's shoulder divided by this arm's ``l_ua + l_la``, in this arm's (mirrored) right-arm torso frame.
    :func:`encode` takes the per-frame arrays as ``context={name: (N,3)}`` (the ``"other_hand"`` array is the
    wrist position in the torso frame, metres). Without the key the inputs are exactly those of before.

Both ``hand6d`` layouts also take ``params["arm_frame"]`` (default false): six more per-frame columns right after
the upper-arm share, the hand rotation seen from the arm's swivel frame (:func:`arm_frame_columns`). They are a
function of the other columns, written out because the elbow's swivel is nearly linear in them: the swivel that
lines the forearm up with the hand's +Y axis is ``atan2(q.y, r.y)``. Measured, not shipped (docs/training.md).
"""

from __future__ import annotations

from bisect import bisect_right

import numpy as np

from armnet import rotations

DEFAULT_LAGS_S = (1 / 30, 2 / 30, 4 / 30, 8 / 30)
CONTEXT = {"up": "the room's up direction in the torso frame (unit vector)",
           "other_hand": "the other wrist relative to this shoulder / (l_ua + l_la), torso frame"}
N_HAND = 10  # the hand6d columns before any arm-frame and context columns
N_ARM_FRAME = 6  # the arm_frame columns (arm_frame_columns)

LAYOUTS = {
    ("thesis-6", 1): "thesis 2.5.1 inputs (armnet.armspec)",
    ("hand6d", 1): "shoulder-relative hand position / arm length, 6-D hand rotation, upper-arm share",
    ("hand6d-window", 1): "hand6d + hand linear and rotational velocity over past lags (seconds)",
}


def check_layout(name: str, version: int, params: dict | None = None) -> dict:
    """Validate a declared layout and return its full parameters; ValueError names what is wrong."""
    if (name, version) not in LAYOUTS:
        known = ", ".join(f"{n} v{v}" for n, v in LAYOUTS)
        raise ValueError(f"unknown input layout {name!r} v{version} (known: {known})")
    params = dict(params or {})
    if name in ("hand6d", "hand6d-window"):
        arm_frame = params.get("arm_frame", False)
        if not isinstance(arm_frame, bool):
            raise ValueError(f"input layout {name} needs a boolean arm_frame, got {arm_frame!r}")
        if arm_frame:
            params["arm_frame"] = True
        else:
            params.pop("arm_frame", None)  # the v1 files' params, unchanged
    if name == "hand6d-window":
        lags = params.get("lags_s", list(DEFAULT_LAGS_S))
        if not lags or any(float(x) <= 0 for x in lags):
            raise ValueError(f"input layout hand6d-window needs positive lags_s, got {lags!r}")
        params["lags_s"] = [float(x) for x in lags]
    if "context" in params:
        ctx = params["context"]
        if name == "thesis-6" or not isinstance(ctx, (list, tuple)) or any(c not in CONTEXT for c in ctx) \
                or len(set(ctx)) != len(ctx):
            raise ValueError(f"input layout {name} context {ctx!r}: a list of distinct names of {sorted(CONTEXT)}"
                             f"{' (thesis-6 takes none)' if name == 'thesis-6' else ''}")
        params["context"] = [str(c) for c in ctx]
    return params


def context_names(name: str, version: int = 1, params: dict | None = None) -> list[str]:
    """The context inputs a layout declares (``params["context"]``; [] for none)."""
    return list(check_layout(name, version, params).get("context", []))


def input_size(name: str, version: int = 1, params: dict | None = None) -> int:
    """Number of network inputs of a layout."""
    params = check_layout(name, version, params)
    if name == "thesis-6":
        return 6
    base = N_HAND + (N_ARM_FRAME if params.get("arm_frame") else 0) + 3 * len(params.get("context", []))
    if name == "hand6d":
        return base
    return base + 9 * len(params["lags_s"])


def history_s(name: str, version: int = 1, params: dict | None = None) -> float:
    """How many seconds of past frames the layout looks at (0 for per-frame layouts)."""
    params = check_layout(name, version, params)
    return max(params["lags_s"]) if name == "hand6d-window" else 0.0


def frame_features(hand_pos: np.ndarray, hand_rot: np.ndarray, shoulder: np.ndarray, upper_arm_m: float,
                   forearm_m: float, context_names=(), context: dict | None = None,
                   arm_frame: bool = False) -> np.ndarray:
    """The ``hand6d`` inputs (N,10) of right-arm hand poses in the torso frame (metres), then with ``arm_frame``
    the 6 :func:`arm_frame_columns`, then 3 columns per name of ``context_names`` from ``context`` (see the
    module docstring)."""
    reach = float(upper_arm_m) + float(forearm_m)
    p = (np.asarray(hand_pos, float).reshape(-1, 3) - np.asarray(shoulder, float).reshape(1, 3)) / reach
    rot = np.asarray(hand_rot, float).reshape(-1, 3, 3)
    r6 = rotations.sixd_from_matrix(rot)
    share = np.full((len(p), 1), float(upper_arm_m) / reach)
    parts = [p, r6, share] + ([arm_frame_columns(p, rot)] if arm_frame else [])
    for c in context_names:
        if context is None or context.get(c) is None:
            raise ValueError(f"the input layout needs the context input {c!r} ({CONTEXT.get(c, '?')}) per frame")
        v = np.asarray(context[c], float).reshape(-1, 3)
        if len(v) != len(p):
            raise ValueError(f"context {c!r}: {len(v)} rows for {len(p)} frames")
        parts.append((v - np.asarray(shoulder, float).reshape(1, 3)) / reach if c == "other_hand" else v)
    return np.concatenate(parts, axis=1)


def arm_frame_columns(hand_rel: np.ndarray, hand_rot: np.ndarray) -> np.ndarray:
    """(N,6): the hand's X and Y axes in the arm's swivel frame ``(r, q, a)`` (``a`` the shoulder->hand axis,
    ``r`` zero swivel, ``q`` swivel +90 degrees: :func:`armnet.armspec.swivel_basis`), from hand positions relative
    to the shoulder (any scale) and hand rotations (N,3,3): ``r.x, q.x, a.x, r.y, q.y, a.y``."""
    from armnet import armspec

    axis = hand_rel / np.maximum(np.linalg.norm(hand_rel, axis=1, keepdims=True), 1e-9)
    r, q = armspec.swivel_basis(axis)
    basis = np.stack([r, q, axis], axis=1)  # (N,3,3): rows r, q, a
    local = basis @ hand_rot[:, :, :2]  # (N,3,2): the hand's X and Y columns in (r, q, a)
    return np.concatenate([local[:, :, 0], local[:, :, 1]], axis=1)


def sample_at(t: np.ndarray, values: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` (N,D) sampled at increasing times ``t`` (N,) s at ``t_query`` (M,),
    clamped to the first/last sample outside the range."""
    t = np.asarray(t, float)
    values = np.asarray(values, float)
    tq = np.clip(np.asarray(t_query, float), t[0], t[-1])
    if len(t) == 1:
        return np.repeat(values[:1], len(tq), axis=0)
    i = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
    dt = t[i + 1] - t[i]
    w = np.divide(tq - t[i], dt, out=np.zeros_like(tq), where=dt > 0)[:, None]
    return values[i] * (1 - w) + values[i + 1] * w


def window_features(t: np.ndarray, base: np.ndarray, lags_s) -> np.ndarray:
    """``hand6d-window`` inputs from ``hand6d`` rows ``base`` (N,10) of consecutive frames at times ``t`` (N,) s.

    Causal: row i uses only rows 0..i."""
    t = np.asarray(t, float)
    moving = base[:, :9]
    parts = [base]
    for lag in lags_s:
        past = sample_at(t, moving, t - lag)
        parts.append((moving - past) / lag)
    return np.concatenate(parts, axis=1)


def window_rows(t: np.ndarray, base: np.ndarray, lags_s, n: int) -> np.ndarray:
    """The last ``n`` rows of :func:`window_features` (t, base: the frames so far, oldest first), computing only
    those rows: what a live stream needs per new frame, equal to the corresponding rows of the whole batch."""
    t = np.asarray(t, float)
    moving = base[:, :9]
    lags = np.asarray(lags_s, float)
    past = sample_at(t, moving, (t[-n:][None, :] - lags[:, None]).reshape(-1)).reshape(len(lags), n, 9)
    vel = (moving[-n:][None] - past) / lags[:, None, None]  # (L, n, 9): one interpolation for every lag
    return np.concatenate([base[-n:], vel.transpose(1, 0, 2).reshape(n, -1)], axis=1)


def frame_features_one(hand_pos, hand_rot, shoulder, upper_arm_m: float, forearm_m: float, context_names=(),
                       context: dict | None = None, arm_frame: bool = False) -> list:
    """:func:`frame_features` of one frame in plain floats (hand_pos, shoulder: 3 floats; hand_rot: rows;
    ``context``: name -> 3 floats)."""
    reach = float(upper_arm_m) + float(forearm_m)
    r = hand_rot
    out = [(hand_pos[0] - shoulder[0]) / reach, (hand_pos[1] - shoulder[1]) / reach,
           (hand_pos[2] - shoulder[2]) / reach, r[0][0], r[1][0], r[2][0], r[0][1], r[1][1], r[2][1],
           float(upper_arm_m) / reach]
    if arm_frame:
        from armnet import small_arm

        a = small_arm.normalize((out[0], out[1], out[2]))
        rr, q = small_arm.swivel_basis(a)
        x, y = (r[0][0], r[1][0], r[2][0]), (r[0][1], r[1][1], r[2][1])
        out += [small_arm.dot(rr, x), small_arm.dot(q, x), small_arm.dot(a, x),
                small_arm.dot(rr, y), small_arm.dot(q, y), small_arm.dot(a, y)]
    for c in context_names:
        if context is None or context.get(c) is None:
            raise ValueError(f"the input layout needs the context input {c!r} ({CONTEXT.get(c, '?')}) per frame")
        v = context[c]
        if c == "other_hand":
            out += [(v[0] - shoulder[0]) / reach, (v[1] - shoulder[1]) / reach, (v[2] - shoulder[2]) / reach]
        else:
            out += [float(v[0]), float(v[1]), float(v[2])]
    return out


def window_row_one(t: list, base: list, lags_s) -> list:
    """:func:`window_rows` with ``n = 1`` in plain floats: the newest frame's inputs from the frames so far
    (``t`` times, ``base`` rows of 10, oldest first); equal to the last row of :func:`window_features`."""
    last, now, t0, t1 = base[-1], t[-1], t[0], t[-1]
    moving = last[:9]
    out = list(last)
    hi = len(t) - 2
    for lag in lags_s:
        tq = min(max(now - lag, t0), t1)
        if len(t) == 1:
            out += [(m - p) / lag for m, p in zip(moving, base[0])]
            continue
        i = min(max(bisect_right(t, tq) - 1, 0), hi)
        dt = t[i + 1] - t[i]
        w = (tq - t[i]) / dt if dt > 0 else 0.0
        v = 1 - w
        out += [(m - (a * v + b * w)) / lag for m, a, b in zip(moving, base[i], base[i + 1])]
    return out


def encode(name: str, version: int, params: dict | None, hand_pos: np.ndarray, hand_rot: np.ndarray,
           measurements, t: np.ndarray | None = None, context: dict | None = None) -> np.ndarray:
    """Network inputs (N,D) float32 for N consecutive right-arm frames in the torso frame.

    ``measurements`` is an :class:`armnet.body.Measurements` (its ``shoulder`` is the right shoulder in the torso
    frame); ``t`` (N,) seconds, needed by temporal layouts (consecutive frames, oldest first); ``context``
    ``{name: (N,3)}`` the layout's context inputs (ignored by a layout without them)."""
    params = check_layout(name, version, params)
    hand_pos = np.asarray(hand_pos, float).reshape(-1, 3)
    hand_rot = np.asarray(hand_rot, float).reshape(-1, 3, 3)
    if name == "thesis-6":
        from armnet import armspec

        return np.asarray(armspec.thesis_inputs(hand_pos, hand_rot, measurements), np.float32)
    base = frame_features(hand_pos, hand_rot, measurements.shoulder, measurements.upper_arm_m, measurements.forearm_m,
                          params.get("context", ()), context, bool(params.get("arm_frame")))
    if name == "hand6d":
        return base.astype(np.float32)
    if t is None:
        raise ValueError("input layout hand6d-window needs frame times t (seconds)")
    t = np.asarray(t, float).reshape(-1)
    if len(t) != len(base):
        raise ValueError(f"{len(t)} frame times for {len(base)} frames")
    if np.any(np.diff(t) < 0):
        raise ValueError("frame times must not decrease")
    return window_features(t, base, params["lags_s"]).astype(np.float32)
