"""The hypothesis strategies and the numpy samplers behind them (verification/search/strategies.py,
verification/lemma1/{model,cases,checks}.py): the objects are what they claim (rotations, SPD, in range, inside
the joint limits) and the uniform rotations are Haar-distributed (scipy.stats as the oracle)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

from controller.frames import rotation_error_angle
from verification.lemma1.cases import INERTIA_SCALE_RANGE, random_case, robot_inertia, uniform_rotation_from
from verification.lemma1.model import ReducedCase
from verification.search import strategies as vs


def assert_rotation(R):
    assert R.shape == (3, 3)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(R) - 1.0) < 1e-12


def test_uniform_rotation_map_is_haar_oracle_scipy_kstest():
    """Haar measure on SO(3): the rotation angle θ has CDF (θ − sin θ)/π; Kolmogorov–Smirnov
    (scipy.stats) over 4000 seeded samples. A non-uniform map (e.g. uniform angle) fails it."""
    rng = np.random.default_rng(1)
    ang = np.array([rotation_error_angle(np.eye(3), uniform_rotation_from(*rng.uniform(size=3))) for _ in range(4000)])
    cdf = lambda th: (th - np.sin(th)) / np.pi  # noqa: E731
    assert stats.kstest(ang, cdf).pvalue > 1e-3
    # the test has power: angles uniform on [0, π] (not Haar) are rejected
    assert stats.kstest(rng.uniform(0, np.pi, 4000), cdf).pvalue < 1e-6


@given(vs.uniform_rotations())
def test_uniform_rotations_are_rotations(R):
    assert_rotation(R)


@given(vs.rotations_within(math.radians(60.0)))
def test_rotations_within_the_ball(R):
    assert_rotation(R)
    assert rotation_error_angle(np.eye(3), R) <= math.radians(60.0) + 1e-9


def test_rotations_within_rejects_a_ball_past_pi():
    with pytest.raises(ValueError, match="max_angle"):
        vs.rotations_within(4.0)


@given(st.deferred(lambda: vs.spd_inertias(near=robot_inertia())))
def test_spd_inertias_near_the_robot(I_ROBOT, M):
    np.testing.assert_array_equal(M, M.T)
    lam = np.linalg.eigvalsh(M)
    lam_ref = np.linalg.eigvalsh(I_ROBOT)
    assert lam.min() > 0
    # eigenvalues are the reference's scaled within the range (the tilt does not change them)
    assert np.all(lam >= INERTIA_SCALE_RANGE[0] * lam_ref.min() - 1e-12)
    assert np.all(lam <= INERTIA_SCALE_RANGE[1] * lam_ref.max() + 1e-12)


@given(vs.spd_inertias())
def test_spd_inertias_generic(M):
    np.testing.assert_allclose(M, M.T, atol=0)
    lam = np.linalg.eigvalsh(M)
    assert 0.1 - 1e-9 <= lam.min() and lam.max() <= 10.0 + 1e-9


@given(vs.gains())
def test_gains_in_the_papers_range(g):
    assert all(30.0 <= c <= 75.0 for c in g)


def test_postures_near_home_inside_limits(model):
    @given(vs.postures_near_home(model, max_offset=0.3))
    def prop(s):
        assert s.shape == (model.n,)
        assert np.all(s >= model.s_lower + 0.02 - 1e-15) and np.all(s <= model.s_upper - 0.02 + 1e-15)
        assert np.abs(s - model.home).max() <= 0.3 + 1e-12

    prop()


def test_flight_states(model):
    T_max = np.array([j.T_max for j in model.jets])

    @given(vs.flight_states(model))
    def prop(x):
        assert_rotation(x["I_R_B"])
        # tilt of z_B from vertical within 30°
        assert x["I_R_B"][2, 2] >= math.cos(math.radians(30.0)) - 1e-12
        assert np.all(x["T"] >= 0.3 * T_max - 1e-9) and np.all(x["T"] <= 0.9 * T_max + 1e-9)
        assert np.linalg.norm(x["I_omega_B"]) <= 1.0 + 1e-12

    prop()


@given(st.deferred(lambda: vs.reduced_cases(robot_inertia())))
def test_reduced_cases_are_valid_and_round_trip_json_exactly(case):
    assert case.initial_error_angle <= math.radians(120.0) + 1e-9
    back = ReducedCase.from_dict(json.loads(json.dumps(case.to_dict())))
    assert back.to_dict() == case.to_dict()


def test_numpy_cases_are_seeded_bit_for_bit(I_ROBOT):
    a = [random_case(np.random.default_rng(7), I_ROBOT, 2.0, "constant").to_dict() for _ in range(2)]
    assert a[0] == a[1]
    b = random_case(np.random.default_rng(8), I_ROBOT, 2.0, "constant").to_dict()
    assert b != a[0]


def test_reduced_case_rejects_bad_fields():
    with pytest.raises(ValueError, match="G_B_I0"):
        ReducedCase(G_B_I0=-np.eye(3), c0=50.0, c1=50.0)
    with pytest.raises(ValueError, match="c1"):
        ReducedCase(G_B_I0=np.eye(3), c0=50.0, c1=0.0)
    with pytest.raises(ValueError, match="E0"):
        ReducedCase(G_B_I0=np.eye(3), c0=50.0, c1=50.0, E0=2 * np.eye(3))
    with pytest.raises(ValueError, match="reference"):
        ReducedCase(G_B_I0=np.eye(3), c0=50.0, c1=50.0, reference="task9")


def test_seeded_draws_do_not_depend_on_the_modules_loaded_in_the_process(tmp_path, monkeypatch):
    """Hypothesis draws literal constants of the process's local modules; inside
    process_independent_draws a seeded search draws the same values whatever was imported before
    (the reason one seed gives the same falsification cases on every executor)."""
    import importlib

    from hypothesis import given, seed, settings
    from hypothesis import strategies as st

    from verification.search.strategies import process_independent_draws

    def draws():
        out = []

        @seed(7)
        @settings(max_examples=300, database=None, deadline=None)
        @given(st.floats(0.0, 1.0))
        def collect(x):
            out.append(x)

        with process_independent_draws():
            collect()
        return out

    before = draws()
    (tmp_path / "jetcub_probe_constants.py").write_text(
        "VALUES = (" + ", ".join(f"0.{i:03d}7314159" for i in range(200)) + ")\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.import_module("jetcub_probe_constants")
    assert draws() == before
