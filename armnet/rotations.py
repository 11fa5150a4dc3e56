"""Rotation helpers, vectorised over frames: vectors (N,3), matrices (N,3,3), quaternions (N,4) scalar first.

Angles are radians except where a name says ``_deg`` (the device and thesis edges).
"""

from __future__ import annotations

import math

import numpy as np

EPS = 1e-12


# The live loop runs these for one frame at a time, where numpy's general-purpose np.cross/np.linalg.norm cost
# more in argument handling than in arithmetic; these last-axis versions do the same sums with less overhead.

def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products along the last axis (any length: vectors and quaternions)."""
    return np.multiply(a, b).sum(axis=-1)


def norm(v: np.ndarray) -> np.ndarray:
    """Euclidean lengths along the last axis."""
    return np.sqrt(dot(v, v))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products along the last axis (broadcasting like np.cross)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis; zero vectors stay zero (never NaN)."""
    v = np.asarray(v, dtype=float)
    return v / np.maximum(norm(v)[..., None], EPS)


def apply(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``rot @ v`` for stacks: rot (...,3,3), v (...,3)."""
    return (rot @ np.asarray(v, dtype=float)[..., None])[..., 0]


def transpose(rot: np.ndarray) -> np.ndarray:
    return np.swapaxes(rot, -1, -2)


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Right-handed rotation by ``angle`` (radians) about unit ``axis`` (Rodrigues), (...,3) x (...) -> (...,3,3)."""
    axis = normalize(axis)
    angle = np.asarray(angle, dtype=float)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    m = np.empty(np.broadcast(x, angle).shape + (3, 3))
    m[..., 0, 0] = c + x * x * C
    m[..., 0, 1] = x * y * C - z * s
    m[..., 0, 2] = x * z * C + y * s
    m[..., 1, 0] = y * x * C + z * s
    m[..., 1, 1] = c + y * y * C
    m[..., 1, 2] = y * z * C - x * s
    m[..., 2, 0] = z * x * C - y * s
    m[..., 2, 1] = z * y * C + x * s
    m[..., 2, 2] = c + z * z * C
    return m


def rotate_about(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` right-handedly about ``axis`` by ``angle`` radians."""
    return apply(axis_angle_matrix(axis, angle), v)


def _basic(axis: int, angle: np.ndarray) -> np.ndarray:
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[..., axis, axis] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def rot_x(a):
    return _basic(0, a)


def rot_y(a):
    return _basic(1, a)


def rot_z(a):
    return _basic(2, a)


def matrix_from_euler_zyx(z: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``Rz(z) @ Ry(y) @ Rx(x)`` (radians): FASTRAK azimuth, elevation, roll order."""
    return rot_z(z) @ rot_y(y) @ rot_x(x)


def euler_zyx_from_matrix(rot: np.ndarray) -> np.ndarray:
    """Inverse of :func:`matrix_from_euler_zyx`: (...,3) of (z, y, x) radians; y in [-pi/2, pi/2]."""
    rot = np.asarray(rot, dtype=float)
    y = np.arcsin(np.clip(-rot[..., 2, 0], -1.0, 1.0))
    z = np.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    x = np.arctan2(rot[..., 2, 1], rot[..., 2, 2])
    gimbal = np.abs(rot[..., 2, 0]) > 1.0 - 1e-9
    # at gimbal lock put all of the free rotation into z
    z = np.where(gimbal, np.arctan2(-rot[..., 0, 1], rot[..., 1, 1]), z)
    x = np.where(gimbal, 0.0, x)
    return np.stack([z, y, x], axis=-1)


def matrix_from_euler_deg(azimuth, elevation, roll) -> np.ndarray:
    """FASTRAK Euler angles in degrees (azimuth, elevation, roll) -> rotation matrices."""
    return matrix_from_euler_zyx(np.radians(azimuth), np.radians(elevation), np.radians(roll))


def euler_deg_from_matrix(rot: np.ndarray) -> np.ndarray:
    """Rotation matrices -> FASTRAK (azimuth, elevation, roll) in degrees, (...,3)."""
    return np.degrees(euler_zyx_from_matrix(rot))


def matrix_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Quaternions (...,4), q0 scalar, any norm and sign -> rotation matrices (...,3,3)."""
    q = np.asarray(q, dtype=float)
    if q.size <= SMALL_MATRICES * 4 and q.ndim >= 1 and q.shape[-1] == 4:  # a live frame's sensors
        flat = [_matrix_from_quaternion_row(v) for v in q.reshape(-1, 4).tolist()]
        return np.array(flat, dtype=float).reshape(q.shape[:-1] + (3, 3))
    q = normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def quaternion_from_matrix(rot: np.ndarray) -> np.ndarray:
    """Rotation matrices (...,3,3) -> unit quaternions (...,4), scalar first, q0 >= 0."""
    rot = np.asarray(rot, dtype=float)
    if rot.size <= SMALL_MATRICES * 9 and rot.ndim >= 2 and rot.shape[-2:] == (3, 3):  # a live frame's bones
        flat = [_quaternion_from_rows(m) for m in rot.reshape(-1, 3, 3).tolist()]
        return np.array(flat, dtype=float).reshape(rot.shape[:-2] + (4,))
    m00, m11, m22 = rot[..., 0, 0], rot[..., 1, 1], rot[..., 2, 2]
    # four candidate magnitudes; pick the largest per frame for numerical stability
    t = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = np.argmax(t, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(t, k[..., None], -1)[..., 0], EPS)) * 2.0
    r = lambda i, j: rot[..., i, j]  # noqa: E731
    cand = np.stack(
        [
            np.stack([s / 4, (r(2, 1) - r(1, 2)) / s, (r(0, 2) - r(2, 0)) / s, (r(1, 0) - r(0, 1)) / s], -1),
            np.stack([(r(2, 1) - r(1, 2)) / s, s / 4, (r(0, 1) + r(1, 0)) / s, (r(0, 2) + r(2, 0)) / s], -1),
            np.stack([(r(0, 2) - r(2, 0)) / s, (r(0, 1) + r(1, 0)) / s, s / 4, (r(1, 2) + r(2, 1)) / s], -1),
            np.stack([(r(1, 0) - r(0, 1)) / s, (r(0, 2) + r(2, 0)) / s, (r(1, 2) + r(2, 1)) / s, s / 4], -1),
        ],
        -2,
    )
    q = np.take_along_axis(cand, k[..., None, None], -2)[..., 0, :]
    q = normalize(q)
    return np.where(q[..., :1] < 0, -q, q)


SMALL_MATRICES = 32  # quaternion_from_matrix of up to this many matrices runs in plain floats (same result)


def _matrix_from_quaternion_row(q) -> list:
    """:func:`matrix_from_quaternion` of one quaternion in plain floats (normalised as :func:`normalize` does)."""
    n = max(math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]), EPS)
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def _quaternion_from_rows(m) -> list:
    """:func:`quaternion_from_matrix` of one matrix given as rows, in plain floats: the same candidate choice
    (the largest of the four, the first on ties), normalisation and sign."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    t = (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22)
    k = 0
    for i in (1, 2, 3):  # np.argmax: the first NaN, else the first largest
        if t[k] != t[k]:
            break
        if t[i] > t[k] or t[i] != t[i]:
            k = i
    s = math.sqrt(max(t[k], EPS)) * 2.0
    if k == 0:
        q = (s / 4, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif k == 1:
        q = ((m21 - m12) / s, s / 4, (m01 + m10) / s, (m02 + m20) / s)
    elif k == 2:
        q = ((m02 - m20) / s, (m01 + m10) / s, s / 4, (m12 + m21) / s)
    else:
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, s / 4)
    n = max(math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]), EPS)
    q = [v / n for v in q]
    return [-v for v in q] if q[0] < 0 else q


def sixd_from_matrix(rot: np.ndarray) -> np.ndarray:
    """The continuous 6-D rotation representation (Zhou et al. 2019): first two columns, (...,6)."""
    rot = np.asarray(rot, dtype=float)
    return np.concatenate([rot[..., :, 0], rot[..., :, 1]], axis=-1)


def matrix_from_sixd(d6: np.ndarray) -> np.ndarray:
    """Inverse of :func:`sixd_from_matrix` with Gram-Schmidt, (...,6) -> (...,3,3)."""
    d6 = np.asarray(d6, dtype=float)
    a = normalize(d6[..., :3])
    b = normalize(d6[..., 3:] - dot(a, d6[..., 3:])[..., None] * a)
    return np.stack([a, b, cross(a, b)], axis=-1)


def orthonormalize(rot: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (SVD), for drifted or noisy matrices."""
    u, _, vt = np.linalg.svd(np.asarray(rot, dtype=float))
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, -1] *= d[..., None]
    return u @ vt


def frame_from_axes(y_axis: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Right-handed frames with Y along ``y_axis`` and X as close as possible to ``x_hint`` (columns X, Y, Z)."""
    y = normalize(y_axis)
    x = normalize(x_hint - dot(x_hint, y)[..., None] * y)
    z = cross(x, y)
    return np.stack([x, y, z], axis=-1)



def cross_safe_axis(a: np.ndarray, b: np.ndarray, fallback=(0.0, 0.0, -1.0), second=(1.0, 0.0, 0.0)) -> np.ndarray:
    """Unit normal ``a x b``; where a and b are (anti)parallel, ``b x fallback`` (or ``b x second`` where b is
    along the fallback too), so the result is always a unit vector perpendicular to b."""
    n = cross(a, b)
    alt = cross(b, np.asarray(fallback, dtype=float))
    alt2 = cross(b, np.asarray(second, dtype=float))
    alt = np.where(norm(alt)[..., None] > 1e-6, alt, alt2)
    return normalize(np.where(norm(n)[..., None] > 1e-9, n, alt))
