"""The two-bone arm solve for a few rows (a live frame: both arms) in plain Python floats.

Numpy's per-call overhead dominates at N = 1 (a ufunc on a (1,3) array costs more in dispatch than in
arithmetic), so :func:`armnet.arms.solve_arm_on` and the swivel decode of :mod:`armnet.model` call these for small
batches. Each function is the row-wise twin of its numpy original (same formulas, thresholds and fallbacks:
:func:`armnet.ik.ik_circle`, :func:`armnet.ik.ik_correct`, :func:`armnet.ik.place_hand`,
:func:`armnet.ik.forearm_frame`, :func:`armnet.ik.upper_arm_frame`, :func:`armnet.armspec.elbow_from_swivel`), so
results agree to rounding (tests/test_small_arm.py). Vectors are 3-tuples, matrices tuples of rows; metres,
radians, the right-arm torso frame.
"""

from __future__ import annotations

from math import acos, cos, sin, sqrt

from armnet import armspec

EPS = 1e-12  # armnet.rotations.EPS
SMALL_ROWS = 4  # batches up to this many rows take the plain-float path


def dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b) -> tuple:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def sub(a, b) -> tuple:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def add_scaled(a, k: float, b) -> tuple:
    """a + k b"""
    return (a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2])


def norm(a) -> float:
    return sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def normalize(a) -> tuple:
    n = max(norm(a), EPS)
    return (a[0] / n, a[1] / n, a[2] / n)


def clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def ik_circle(s, h, ua: float, fa: float, fallback_axis=(0.0, -1.0, 0.0)):
    """:func:`armnet.ik.ik_circle` of one row: (axis, center, radius, hand, reachable, upper_arm_angle)."""
    sh = sub(h, s)
    dist = norm(sh)
    axis = normalize(sh) if dist > 1e-12 else tuple(float(v) for v in fallback_axis)
    lo, hi = abs(ua - fa), ua + fa
    reachable = lo <= dist <= hi
    d = clip(dist, max(lo, 1e-9), hi)
    cos_t = clip((d * d + ua * ua - fa * fa) / (2.0 * d * ua), -1.0, 1.0)
    theta = acos(cos_t)
    return axis, add_scaled(s, ua * cos_t, axis), ua * sin(theta), add_scaled(s, d, axis), reachable, theta


def _cross_safe_axis(a, b, fallback=(0.0, 0.0, -1.0), second=(1.0, 0.0, 0.0)) -> tuple:
    n = cross(a, b)
    alt = cross(b, fallback)
    if not norm(alt) > 1e-6:
        alt = cross(b, second)
    return normalize(n if norm(n) > 1e-9 else alt)


def _rotate_about(v, axis, angle: float) -> tuple:
    """:func:`armnet.rotations.rotate_about` (Rodrigues' matrix, the axis normalised) of one vector."""
    x, y, z = normalize(axis)
    c, s = cos(angle), sin(angle)
    C = 1.0 - c
    m = ((c + x * x * C, x * y * C - z * s, x * z * C + y * s),
         (y * x * C + z * s, c + y * y * C, y * z * C - x * s),
         (z * x * C - y * s, z * y * C + x * s, c + z * z * C))
    return (dot(m[0], v), dot(m[1], v), dot(m[2], v))


def ik_correct(s, e_pred, h, ua: float, fa: float) -> tuple:
    """:func:`armnet.ik.ik_correct` of one row: the elbow."""
    axis, _, _, _, _, theta = ik_circle(s, h, ua, fa)
    u = normalize(sub(e_pred, s))
    if u[0] == 0 and u[1] == 0 and u[2] == 0:
        u = (-axis[0], -axis[1], -axis[2])
    theta_pred = acos(clip(dot(u, axis), -1.0, 1.0))
    u_new = _rotate_about(u, _cross_safe_axis(u, axis), theta_pred - theta)
    return add_scaled(s, ua, u_new)


def _frame(x, y) -> tuple:
    """Rows of the matrix whose columns are x, y, x cross y."""
    z = cross(x, y)
    return ((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]))


def forearm_frame(e, h, hand_rot) -> tuple:
    """:func:`armnet.ik.forearm_frame` of one row (hand_rot: rows)."""
    y = normalize(sub(e, h))
    zh = (hand_rot[0][2], hand_rot[1][2], hand_rot[2][2])
    xh = (hand_rot[0][0], hand_rot[1][0], hand_rot[2][0])
    x = cross(y, zh)
    if norm(x) < 1e-6:
        x = add_scaled(xh, -dot(xh, y), y)
    return _frame(normalize(x), y)


def upper_arm_frame(s, e, h, forearm_rot) -> tuple:
    """:func:`armnet.ik.upper_arm_frame` of one row (forearm_rot: rows)."""
    y = normalize(sub(s, e))
    es = sub(e, s)
    x = cross(sub(h, e), es)
    if norm(x) < 1e-6 * dot(es, es):
        x = (forearm_rot[0][0], forearm_rot[1][0], forearm_rot[2][0])
    return _frame(normalize(add_scaled(x, -dot(x, y), y)), y)


def solve_arm(h, hand_rot, s, ua: float, fa: float, e_pred, ik: bool = True):
    """:func:`armnet.arms.solve_arm_on` of one row: (elbow, hand, upper-arm rows, forearm rows, reachable)."""
    e = ik_correct(s, e_pred, h, ua, fa) if ik else tuple(e_pred)
    reach = norm(sub(h, s))
    reachable = (reach <= ua + fa) and (reach >= abs(ua - fa))
    hand = add_scaled(e, fa, normalize(sub(h, e)))
    fore = forearm_frame(e, hand, hand_rot)
    return e, hand, upper_arm_frame(s, e, hand, fore), fore, reachable


# ------------------------------------------------------------------------------------------------------ swivel
SWIVEL_POLE = tuple(float(v) for v in armspec.SWIVEL_POLE)
SWIVEL_POLE_REF = tuple(float(v) for v in armspec.SWIVEL_POLE_REF)


def swivel_basis(axis, pole=SWIVEL_POLE, ref=SWIVEL_POLE_REF) -> tuple:
    """:func:`armnet.armspec.swivel_basis` of one unit axis: (r, q)."""
    w = cross(pole, axis)
    c = dot(pole, axis)
    wr = cross(w, ref)
    k = max(1.0 + c, 1e-9)
    wwr = cross(w, wr)
    r = (ref[0] + wr[0] + wwr[0] / k, ref[1] + wr[1] + wwr[1] / k, ref[2] + wr[2] + wwr[2] / k)
    r = normalize(add_scaled(r, -dot(r, axis), axis))
    return r, cross(axis, r)


def elbow_from_swivel(s, h, phi: float, ua: float, fa: float, pole=SWIVEL_POLE, ref=SWIVEL_POLE_REF) -> tuple:
    """:func:`armnet.armspec.elbow_from_swivel` of one row."""
    axis, center, radius, _, _, _ = ik_circle(s, h, ua, fa)
    r, q = swivel_basis(axis, pole, ref)
    c, sn = cos(phi), sin(phi)
    return (center[0] + radius * (c * r[0] + sn * q[0]), center[1] + radius * (c * r[1] + sn * q[1]),
            center[2] + radius * (c * r[2] + sn * q[2]))
