"""Shared fixtures: the generated URDF, a DART plant and a pinocchio model (real ones, no mocks),
hypothesis profiles (``HYPOTHESIS_PROFILE=ci`` — the default — or ``explore``)."""

from __future__ import annotations

import os

from controller import numerics

# the pinned floating-point environment of every jetcub process, before numpy is imported (here
# and in every process the tests start)
numerics.pin()

import pytest  # noqa: E402
from hypothesis import HealthCheck, Phase, settings  # noqa: E402
from jetcub_test_helpers import random_rotation, random_state  # noqa: E402, F401  (re-exported for fixtures)

settings.register_profile(
    "ci", max_examples=10, deadline=None, derandomize=True, print_blob=True,
    phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink],
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("explore", max_examples=2000, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def urdf():
    from verification.robot.urdf import urdf_path

    return urdf_path()


@pytest.fixture(scope="session")
def model(urdf):
    from controller.model import RobotModel

    return RobotModel(urdf)


@pytest.fixture
def plant(urdf):
    from plant.dart_plant import JetPlant

    return JetPlant(urdf)


