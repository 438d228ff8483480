"""Rotation bookkeeping for the writers (representation changes only, no physics)."""

from __future__ import annotations

import numpy as np


def R_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
        q[3] = (R[k, j] - R[j, k]) / s
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def quat_x_to(v: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) of the shortest rotation taking +x onto the direction of ``v``
    (a Foxglove ArrowPrimitive points along +x of its pose). Zero ``v``: identity."""
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0.0:
        return np.array([0.0, 0.0, 0.0, 1.0])
    d = v / n
    w = 1.0 + d[0]
    if w < 1e-12:  # v along -x: half turn about z
        return np.array([0.0, 0.0, 1.0, 0.0])
    q = np.array([0.0, -d[2], d[1], w])  # axis x × d = (0, -d_z, d_y)
    return q / np.linalg.norm(q)
