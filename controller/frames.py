"""Frames, names and the SO(3) helpers of jetcub: one home for the controller, the verification
and the writers. (The plant keeps its own few rotation conversions at the DART boundary on
purpose: it is the reference the controller is checked against and shares no code with it;
tests compare the two.)

Glossary (one convention for all of jetcub; DART's and pinocchio's conventions are converted at
their wrapper boundaries and nowhere else):

  I          inertial frame, z up (gravity is -9.81 m/s² along I_z).
  B          base frame = the ``root_link`` of the robot.
  G[I]       frame at the centre of mass (CoM) with the orientation of I.
  G[B]       frame at the CoM with the orientation of B.
  k          frame of the k-th jet (link ``jet_<name>``); its thrust axis a_k is fixed in it.

  I_R_B      rotation matrix ^I R_B (maps B coordinates to I coordinates).
  I_p_B      position of B's origin in I [m];   I_v_B its time derivative [m/s].
  I_omega_B  angular velocity of B w.r.t. I, in I coordinates [rad/s].
  B_omega_B  the same angular velocity in B coordinates: B_omega_B = I_R_B.T @ I_omega_B.
  I_p_G      CoM position [m].  I_v_G its velocity [m/s].
  G_I_h      centroidal momentum ^{G[I]}h = (linear [kg m/s]; angular [kg m²/s]), about the CoM,
             inertial axes (paper eq. 2).  G_B_h_w = I_R_B.T @ G_I_h[3:] is ^{G[B]}h_ω (eq. 14).
  G_I_Ilock  locked (composite) inertia ^{G[I]}I about the CoM, inertial axes [kg m²].
  G_B_Ilock  ^{G[B]}I = I_R_B.T G_I_Ilock I_R_B: depends on the joint positions s only.
  nu         robot velocity ν = (I_v_B, I_omega_B, ds) ∈ R^{6+n}: the paper's "mixed" velocity.
  s, ds      joint positions [rad] and velocities [rad/s], in CONTROLLED_JOINTS order.
  T, dT      jet thrusts [N] and their rates [N/s], in jet order.

  F          the flight frame: I turned by ATTITUDE_YAW_OFFSET = π about z_I (I_R_F = Rz(π)).

Two kinds of angles, two names:

  rpy        ZYX angles (roll, pitch, yaw) of a rotation relative to the frame it is expressed
             in: R = Rz(yaw) Ry(pitch) Rx(roll) (:func:`rpy_to_R`, :func:`R_to_rpy`; also the
             URDF's fixed-axis <origin rpy>).
  attitude   the scenario attitude: ZYX angles of B measured from the flight frame F,
             I_R_B = I_R_F Rz(yaw) Ry(pitch) Rx(roll) (:func:`attitude_to_R`,
             :func:`R_to_attitude`). These are the angles of the paper's scenarios and of every
             plotted roll/pitch/yaw: attitude (0, 0, 0) is the upright robot facing +x_I (its
             forward axis is -x_B), pitch -60° leans it head first towards +x_I, yaw +90° faces
             +y_I (see ``controller.references`` for why the offset is a left factor).

Rotation vectors r = θ a (unit axis a, angle θ [rad]): :func:`so3_exp`, :func:`so3_log`,
:func:`axis_angle_to_R`; quaternions are (x, y, z, w) (Foxglove's and scipy's order).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def skew(x: np.ndarray) -> np.ndarray:
    """S(x): the 3x3 matrix with S(x) y = x × y (paper, Notation 3)."""
    x0, x1, x2 = x.tolist() if isinstance(x, np.ndarray) else x
    return np.array([0.0, -x2, x1, x2, 0.0, -x0, -x1, x0, 0.0]).reshape(3, 3)


def vee(S: np.ndarray) -> np.ndarray:
    """(·)^∨, the inverse of :func:`skew` (paper, Notation 5); reads the skew part only."""
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def skew_part(A: np.ndarray) -> np.ndarray:
    """skew(A) = (A − Aᵀ)/2 (paper, Notation 4)."""
    return 0.5 * (A - A.T)


def rpy_to_R(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """I_R_B from ZYX angles [rad]: Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def R_to_rpy(R: np.ndarray) -> np.ndarray:
    """ZYX angles (roll, pitch, yaw) [rad] of a rotation matrix; pitch in [-π/2, π/2]. At gimbal
    lock (|cos pitch| < 1e-9) roll is 0 and the whole turn about z is put in yaw."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if abs(np.cos(pitch)) < 1e-9:
        return np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def axis_angle_to_R(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: exp(angle S(axis/|axis|)) [angle in rad, axis any non-zero vector]."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = skew(a)
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def so3_exp(r: np.ndarray) -> np.ndarray:
    """exp(S(r)): rotation matrix of a rotation vector r [rad] (Rodrigues; a second-order series
    below |r| = 1e-8)."""
    theta = math.sqrt(float(r @ r))
    K = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (math.sin(theta) / theta) * K + ((1 - math.cos(theta)) / theta**2) * K @ K


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector r [rad], |r| ≤ π, with exp(S(r)) = R (inverse of :func:`so3_exp`; near π the
    axis is read from the symmetric part (1 − cos θ) a aᵀ)."""
    c = max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))
    theta = math.acos(c)
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-6:
        return w * (1.0 + theta**2 / 6.0)
    if math.pi - theta < 1e-4:
        S = 0.5 * (R + R.T) - c * np.eye(3)
        i = int(np.argmax(np.diag(S)))
        a = S[:, i] / math.sqrt(S[i, i] * (1.0 - c))
        return theta * (a if a @ w >= 0 else -a)
    return (theta / math.sin(theta)) * w


def quat_rate(q: np.ndarray, B_omega: np.ndarray) -> np.ndarray:
    """q̇ = ½ q ⊗ (B_omega, 0) for q = (x, y, z, w) and the body-frame angular velocity [rad/s]."""
    x, y, z, w = q
    wx, wy, wz = B_omega
    return 0.5 * np.array([w * wx + y * wz - z * wy, w * wy + z * wx - x * wz, w * wz + x * wy - y * wx,
                           -(x * wx + y * wy + z * wz)])


def quat_x_to(v: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) of the shortest rotation taking +x onto the direction of ``v``
    (a Foxglove ArrowPrimitive points along +x of its pose). Zero or non-finite ``v``: identity."""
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


def quat_xyzw_to_R(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w); the quaternion is normalised first."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def R_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method).

    Scalar arithmetic on Python floats (the same IEEE operations as the array form: trace
    (R11 + R22) + R33, correctly rounded square roots); the branch is that of the largest
    diagonal element (the first one on ties, a NaN counting as the largest, as numpy.argmax)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    t = r00 + r11 + r22
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [(r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s]
    else:
        M = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
        d = (r00, r11, r22)
        i = 0
        for c in (1, 2):
            if d[i] != d[i]:
                break
            if d[c] > d[i] or d[c] != d[c]:
                i = c
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * _sqrt(1.0 + M[i][i] - M[j][j] - M[k][k])
        q = [0.0] * 4
        q[i] = 0.25 * s
        q[j] = (M[j][i] + M[i][j]) / s
        q[k] = (M[k][i] + M[i][k]) / s
        q[3] = (M[k][j] - M[j][k]) / s
    return np.array(q) if q[3] >= 0 else -np.array(q)


def _sqrt(x: float) -> float:
    """√x like numpy (NaN for x < 0, no exception)."""
    return math.sqrt(x) if x >= 0.0 else math.nan


def rotation_error_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Geodesic angle [rad] between two rotations: |log(R_aᵀ R_b)| (the trace summed as numpy.trace
    does, (m11 + m22) + m33; the cosine clipped to [−1, 1])."""
    (m00, _, _), (_, m11, _), (_, _, m22) = (R_a.T @ R_b).tolist()
    c = 0.5 * (m00 + m11 + m22 - 1.0)
    return float(np.arccos(min(max(c, -1.0), 1.0)))


# ---------------------------------------------------------------------------------------------
# The scenario attitude: ZYX angles of B measured from the flight frame F (see the glossary and
# ``controller.references`` for why the offset is a left factor)
# ---------------------------------------------------------------------------------------------

ATTITUDE_YAW_OFFSET = math.pi  # [rad] F = I turned by π about z_I; see the module docstring
I_R_F = rpy_to_R(0.0, 0.0, ATTITUDE_YAW_OFFSET)  # rotation of the flight frame F in I


def attitude_to_R(rpy: Sequence[float] | np.ndarray) -> np.ndarray:
    """I_R_B (root_link) of the scenario attitude rpy = (roll, pitch, yaw) [rad] (module docstring)."""
    r, p, y = (float(a) for a in rpy)
    return rpy_to_R(r, p, y + ATTITUDE_YAW_OFFSET)


def R_to_attitude(I_R_B: np.ndarray) -> np.ndarray:
    """Scenario attitude (roll, pitch, yaw) [rad] of a root_link rotation; inverse of
    :func:`attitude_to_R`, pitch in [-π/2, π/2], roll and yaw in (-π, π]."""
    return R_to_rpy(I_R_F.T @ np.asarray(I_R_B, dtype=float))
