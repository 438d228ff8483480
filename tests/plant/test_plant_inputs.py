"""Bad input to the plant: a clear ValueError naming the field and the value, and no step taken."""

from __future__ import annotations

import numpy as np
import pytest

from plant.dart_plant import JetPlant, PlantConfig
from plant.trim import bounded_least_squares


@pytest.mark.parametrize(
    "u1, u2, match",
    [
        (np.zeros(3), np.zeros(25), r"'u1': shape \(3,\); expected \(4,\)"),
        (np.zeros(4), np.zeros(24), r"'u2': shape \(24,\); expected \(25,\)"),
        (np.array([0.0, np.nan, 0.0, 0.0]), np.zeros(25), r"'u1': element 1 = nan"),
        (np.zeros(4), np.r_[np.zeros(24), np.inf], r"'u2': element 24 = inf"),
    ],
)
def test_bad_inputs_are_rejected_before_stepping(plant, u1, u2, match):
    plant.trim()
    before = plant.skel.getPositions().copy(), plant.T.copy(), plant.steps
    with pytest.raises(ValueError, match=match):
        plant.advance(u1, u2, 10)
    np.testing.assert_array_equal(plant.skel.getPositions(), before[0])
    np.testing.assert_array_equal(plant.T, before[1])
    assert plant.steps == before[2]


def test_bad_reset_values_name_the_field(plant):
    with pytest.raises(ValueError, match=r"'s': joint 'l_elbow' = 0\.0 rad; expected within"):
        s = plant.home.copy()
        s[plant.joint_names.index("l_elbow")] = 0.0  # below its 0.26 rad lower limit
        plant.reset(s=s)
    with pytest.raises(ValueError, match=r"'T': jet 'left_foot' = 300\.0 N"):
        plant.reset(T=np.array([10.0, 10.0, 300.0, 10.0]))
    with pytest.raises(ValueError, match="'I_R_B'"):
        plant.reset(I_R_B=2 * np.eye(3))
    with pytest.raises(ValueError, match=r"'n_steps' = 0"):
        plant.advance(np.zeros(4), np.zeros(25), 0)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"dt": 0.0}, "dt"), ({"dt": float("nan")}, "dt"), ({"joint_mode": "servo"}, "joint_mode"),
     ({"K_P_s": -1.0}, "K_P_s"), ({"K_I_s": float("inf")}, "K_I_s")],
)
def test_plant_config_ranges(kwargs, field):
    with pytest.raises(ValueError, match=f"field '{field}'"):
        PlantConfig(**kwargs)


def test_missing_urdf_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        JetPlant(tmp_path / "nope.urdf")


def test_bounded_least_squares_matches_scipy_oracle():
    from scipy.optimize import lsq_linear

    rng = np.random.default_rng(5)
    for _ in range(50):
        A = rng.standard_normal((6, 4))
        b = rng.standard_normal(6) * 3
        lo, hi = np.zeros(4), np.full(4, 1.0)
        x = bounded_least_squares(A, b, lo, hi)
        ref = lsq_linear(A, b, bounds=(lo, hi), tol=1e-14).x
        assert np.linalg.norm(A @ x - b) <= np.linalg.norm(A @ ref - b) + 1e-10
        assert np.all(x >= lo) and np.all(x <= hi)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 1.0, np.pi - 1e-3, np.pi - 1e-7, np.pi])
def test_base_orientation_roundtrip_including_near_pi(plant, angle):
    """The rotation-vector conversion at DART's FreeJoint boundary, small angles and near π."""
    from plant.skeleton import _exp_so3, _log_so3

    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    R = _exp_so3(angle * axis)
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-14
    r = _log_so3(R)
    np.testing.assert_allclose(_exp_so3(r), R, atol=1e-12)
    plant.reset(I_R_B=R)
    np.testing.assert_allclose(plant.state().I_R_B, R, atol=1e-12)
