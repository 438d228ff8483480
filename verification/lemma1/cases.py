"""Random cases of the reduced loop (numpy, from an injected Generator: a seed reproduces them bit
for bit); ``verification/search/strategies.py`` draws the same parameters with hypothesis."""

from __future__ import annotations

import functools
import math
import os

import numpy as np

from controller.frames import axis_angle_to_R, quat_xyzw_to_R
from verification.lemma1.model import ReducedCase

#: gains c0, c1 of (18a) are drawn in this range (paper Sec. IV B)
GAIN_RANGE = (30.0, 75.0)


def unit_vector_from(u: float, v: float) -> np.ndarray:
    """Uniform point on S² from two numbers in [0, 1] (z = 2u − 1, azimuth 2πv)."""
    z = 2.0 * u - 1.0
    r = math.sqrt(max(0.0, 1.0 - z * z))
    phi = 2.0 * math.pi * v
    return np.array([r * math.cos(phi), r * math.sin(phi), z])


def uniform_rotation_from(u1: float, u2: float, u3: float) -> np.ndarray:
    """Haar-uniform rotation from three numbers in [0, 1] (Shoemake's quaternion method)."""
    a, b = math.sqrt(1.0 - u1), math.sqrt(u1)
    q = np.array([a * math.sin(2 * math.pi * u2), a * math.cos(2 * math.pi * u2),
                  b * math.sin(2 * math.pi * u3), b * math.cos(2 * math.pi * u3)])
    return quat_xyzw_to_R(q)


def inertia_near(G_B_I_ref: np.ndarray, scales: np.ndarray, tilt: np.ndarray) -> np.ndarray:
    """SPD inertia near a reference one: the reference's eigenvalues times ``scales`` (> 0), its
    principal axes turned by the rotation vector ``tilt`` [rad]: Q' diag(λ·scales) Q'ᵀ."""
    lam, Q = np.linalg.eigh(np.asarray(G_B_I_ref, dtype=float))
    tilt = np.asarray(tilt, dtype=float)
    ang = float(np.linalg.norm(tilt))
    Rt = np.eye(3) if ang == 0.0 else axis_angle_to_R(tilt, ang)
    Qn = Rt @ Q
    M = Qn @ np.diag(lam * np.asarray(scales, dtype=float)) @ Qn.T
    return 0.5 * (M + M.T)


#: "near the robot's": eigenvalues scaled within these factors, principal axes tilted up to 15°
INERTIA_SCALE_RANGE = (0.7, 1.4)
INERTIA_MAX_TILT = math.radians(15.0)


def random_rotation_within(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    """Rotation with a uniform axis and an angle uniform in [0, max_angle] [rad]."""
    return axis_angle_to_R(unit_vector_from(rng.uniform(), rng.uniform()), rng.uniform(0.0, max_angle))


def random_inertia_near(rng: np.random.Generator, G_B_I_ref: np.ndarray) -> np.ndarray:
    scales = rng.uniform(*INERTIA_SCALE_RANGE, 3)
    tilt = unit_vector_from(rng.uniform(), rng.uniform()) * rng.uniform(0.0, INERTIA_MAX_TILT)
    return inertia_near(G_B_I_ref, scales, tilt)


def random_symmetric_unit(rng: np.random.Generator) -> np.ndarray:
    """A random symmetric 3x3 matrix with spectral norm 1 (direction of an inertia drift)."""
    A = rng.standard_normal((3, 3))
    S = 0.5 * (A + A.T)
    return S / np.linalg.norm(S, 2)


def random_case(rng: np.random.Generator, G_B_I_ref: np.ndarray, max_angle: float, reference: str,
                omega_max: float = 0.5, hdot_max: float = 1.0, angle: float | None = None) -> ReducedCase:
    """A case with I_0 near ``G_B_I_ref``, c0, c1 uniform in GAIN_RANGE, an initial attitude error
    with a uniform axis and an angle uniform in [0, max_angle] (or exactly ``angle``), |ω̃(0)| ≤
    omega_max [rad/s], |h̃̇(0)| ≤ hdot_max [N m] (uniform directions), R_d0 uniform (``constant``)."""
    I0 = random_inertia_near(rng, G_B_I_ref)
    c0, c1 = (float(x) for x in rng.uniform(*GAIN_RANGE, 2))
    ang = float(rng.uniform(0.0, max_angle)) if angle is None else float(angle)
    E0 = axis_angle_to_R(unit_vector_from(rng.uniform(), rng.uniform()), ang)
    w0 = unit_vector_from(rng.uniform(), rng.uniform()) * rng.uniform(0.0, omega_max)
    hd0 = unit_vector_from(rng.uniform(), rng.uniform()) * rng.uniform(0.0, hdot_max)
    R_d0 = uniform_rotation_from(*rng.uniform(size=3)) if reference == "constant" else np.eye(3)
    return ReducedCase(G_B_I0=I0, c0=c0, c1=c1, E0=E0, omega_tilde0=w0, h_tilde_dot0=hd0,
                       reference=reference, R_d0=R_d0)


def robot_inertia(urdf: str | os.PathLike[str] | None = None) -> np.ndarray:
    """^{G[B]}I of the robot at its home posture [kg m²] (``Kinematics.G_B_Ilock``, I_R_B = 1);
    computed once per URDF file (a fresh copy returned each call)."""
    from verification.robot.urdf import urdf_path

    return _robot_inertia(str(urdf_path() if urdf is None else urdf)).copy()


@functools.lru_cache(maxsize=8)
def _robot_inertia(urdf: str) -> np.ndarray:
    from controller.model import RobotModel

    model = RobotModel(urdf)
    return model.evaluate(np.zeros(3), np.eye(3), model.home).G_B_Ilock
