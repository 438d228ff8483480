"""Fixtures of the Lemma 1 tests: the robot's locked inertia at its home posture, built once per
session (never at import), and a non-diagonal inertia with well separated eigenvalues near it."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def I_ROBOT():
    from verification.lemma1.cases import robot_inertia

    return robot_inertia()


@pytest.fixture(scope="session")
def I_TILTED(I_ROBOT):
    from verification.lemma1.cases import inertia_near

    return inertia_near(I_ROBOT, np.array([1.2, 0.8, 1.1]), np.array([0.1, -0.2, 0.15]))
