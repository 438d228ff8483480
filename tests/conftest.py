"""Shared fixtures: the generated URDF, a DART plant and a pinocchio model (real ones, no mocks),
hypothesis profiles (``HYPOTHESIS_PROFILE=ci`` — the default — or ``explore``)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, settings

settings.register_profile(
    "ci", max_examples=10, deadline=None, derandomize=True, print_blob=True,
    phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink],
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("explore", max_examples=2000, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def urdf():
    from verification.robot_model import urdf_path

    return urdf_path()


@pytest.fixture(scope="session")
def model(urdf):
    from controller.model import RobotModel

    return RobotModel(urdf)


@pytest.fixture
def plant(urdf):
    from plant.dart_plant import JetPlant

    return JetPlant(urdf)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniform on SO(3) (QR of a Gaussian matrix with the sign fixed)."""
    Q, R = np.linalg.qr(rng.standard_normal((3, 3)))
    Q = Q @ np.diag(np.sign(np.diag(R)))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def random_state(rng: np.random.Generator, lower: np.ndarray, upper: np.ndarray, speed: float = 1.0) -> dict:
    """A random state in the paper's convention with joints strictly within their limits."""
    n = lower.size
    return dict(
        I_p_B=rng.uniform(-2, 2, 3), I_R_B=random_rotation(rng),
        s=rng.uniform(lower + 0.02, upper - 0.02),
        I_v_B=speed * rng.standard_normal(3), I_omega_B=speed * rng.standard_normal(3),
        ds=speed * rng.standard_normal(n),
    )
