"""The FMUs, built once per test session into a temporary directory (real pythonfmu builds,
run through fmpy and libcosim: no mocks)."""

from __future__ import annotations

import pytest

from controller.references import make_reference

START = (0.0, 0.0, 5.0)


@pytest.fixture(scope="session")
def fmu_paths(urdf, tmp_path_factory):
    """{'controller': JetcubController.fmu, 'plant': JetcubPlant.fmu} built from the working tree."""
    from fmus.build import build_all

    controller, plant = build_all(urdf, tmp_path_factory.mktemp("fmus"))
    return {"controller": controller, "plant": plant}


@pytest.fixture
def task1():

    return make_reference("task1")
