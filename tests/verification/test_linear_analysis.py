"""Linear analysis of the reduced attitude loop (verification/lemma1/linear.py): the linear
model against the numerical Jacobian of the nonlinear loop (the shipped law), against
python-control's ``linearize``, against the closed-form per-axis polynomial, and a small-error
nonlinear trajectory against the linear one (scipy.linalg.expm)."""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest
from scipy.linalg import expm

from controller.frames import quat_xyzw_to_R, so3_exp, so3_log
from verification.lemma1 import linear as la
from verification.lemma1.cases import uniform_rotation_from
from verification.lemma1.model import ReducedCase, simulate


def test_right_jacobian_inverse_against_finite_differences_of_log():
    rng = np.random.default_rng(0)
    for _ in range(5):
        phi = rng.standard_normal(3)
        phi *= rng.uniform(0.1, 2.5) / np.linalg.norm(phi)
        w = rng.standard_normal(3)
        tau = 1e-6
        num = (so3_log(so3_exp(phi) @ so3_exp(tau * w)) - so3_log(so3_exp(phi) @ so3_exp(-tau * w))) / (2 * tau)
        np.testing.assert_allclose(la.right_jacobian_inv(phi) @ w, num, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize("I0_fixture", ["I_ROBOT", "I_TILTED"], ids=["robot", "tilted"])
@pytest.mark.parametrize("c0,c1", [(30.0, 75.0), (75.0, 30.0), (50.0, 2 * math.sqrt(50.0))])
def test_linearisation_equals_numerical_jacobian_of_the_nonlinear_loop(I0_fixture, c0, c1, request):
    I0 = request.getfixturevalue(I0_fixture)
    A = la.linear_A(I0, c0, c1)
    R_d = uniform_rotation_from(0.3, 0.6, 0.9)  # constant R_d anywhere: the same error dynamics
    J = la.numerical_jacobian(I0, c0, c1, I_R_d=R_d)
    assert np.abs(A - J).max() <= 1e-8 * np.abs(A).max(), np.abs(A - J).max()


def test_python_control_linearize_agrees(I_TILTED):
    sys = la.nonlinear_system(I_TILTED, 40.0, 60.0)
    lin = control.linearize(sys, np.zeros(9), np.zeros(0))
    A = la.linear_A(I_TILTED, 40.0, 60.0)
    assert np.abs(lin.A - A).max() <= 1e-6 * np.abs(A).max()


def test_the_jacobian_check_can_fail_away_from_the_equilibrium(I_ROBOT):
    """At a 0.5 rad (29°) error the Jacobian is not the hover linearisation (the check has power)."""
    x0 = np.concatenate([np.array([0.5, 0.0, 0.0]), np.zeros(6)])
    J = la.numerical_jacobian(I_ROBOT, 50.0, 50.0, x0=x0)
    assert np.abs(J - la.linear_A(I_ROBOT, 50.0, 50.0)).max() > 1e-2


@pytest.mark.parametrize("c0,c1", [(30.0, 30.0), (30.0, 75.0), (75.0, 30.0), (52.5, 52.5)])
def test_poles_are_the_roots_of_the_per_axis_polynomial(c0, c1, I_TILTED):
    poles = list(np.linalg.eigvals(la.linear_A(I_TILTED, c0, c1)))
    roots = np.concatenate([np.roots(la.axis_polynomial(1.0 / lam, c0, c1)) for lam in np.linalg.eigvalsh(I_TILTED)])
    for r in roots:  # match each root to the nearest unused pole
        j = int(np.argmin([abs(p - r) for p in poles]))
        assert abs(poles[j] - r) <= 1e-8 * max(1.0, abs(r)), (r, poles[j])
        poles.pop(j)


def test_equal_gains_factor_exactly(I_ROBOT):
    """c0 = c1 = c: χ_p(s) = (s + c p)(s² + s + p) — slow pair ω_n = √p, ζ = 1/(2√p), any c."""
    for c in (10.0, 52.5, 120.0):
        m = la.modes(I_ROBOT, c, c)
        for lam in np.linalg.eigvalsh(I_ROBOT):
            p = 1.0 / lam
            assert np.min(np.abs(np.array(m["wn"]) - math.sqrt(p))) < 1e-9
            assert np.min(np.abs(np.array(m["zeta"]) - 0.5 / math.sqrt(p))) < 1e-9
        assert abs(m["slowest_rate"] - 0.5) < 1e-9  # every p > 1/4 for the robot


def test_small_error_nonlinear_trajectory_follows_the_linear_model(I_TILTED):
    """0.5° initial error, constant R_d: the nonlinear reduced loop (DOP853, shipped law) and
    exp(A t) x0 agree to second order in the error (|Δφ| ≤ 1e-2 |φ0| over 5 s)."""
    phi0 = np.radians(0.5) * np.array([0.6, -0.48, 0.64])
    case = ReducedCase(G_B_I0=I_TILTED, c0=40.0, c1=60.0, E0=so3_exp(phi0), reference="constant")
    run = simulate(case, 5.0, 0.5)
    A = la.linear_A(I_TILTED, 40.0, 60.0)
    x0 = np.concatenate([phi0, np.zeros(6)])
    for t in run.t:
        y = run.state_at(float(t))
        phi = so3_log(quat_xyzw_to_R(y[:4]))
        np.testing.assert_allclose(phi, (expm(A * t) @ x0)[:3], atol=1e-2 * np.linalg.norm(phi0))


def test_analysis_report(I_ROBOT):
    r = la.analyse(I_ROBOT)
    json.dumps(r)  # JSON-able
    assert r["summary_grid"]["all_stable"]  # Routh–Hurwitz: every positive gain is stable
    assert len(r["grid"]) == len(la.GRID) ** 2
    # the paper's remark c1 = 2√c0 does not give critical damping for this inertia: the slowest
    # pair stays underdamped (measured min ζ 0.136 at c0 = 30 down to 0.086 at c0 = 75)
    for row in r["remark_c1_2sqrt_c0"]:
        if 30.0 <= row["c0"] <= 75.0:
            assert row["min_zeta"] < 0.2
    # c1 = c0 keeps ζ_min = √λ_min/2 = 0.37 for every gain
    for row in r["c1_equal_c0"]:
        assert abs(row["min_zeta"] - 0.5 * math.sqrt(np.linalg.eigvalsh(I_ROBOT).min())) < 1e-9
