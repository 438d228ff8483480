"""controller/references.py: analytic derivatives vs finite differences, continuity at the
transitions, the paper's numbers (Sec. IV B-D), the attitude sign convention, rest at t = 0,
bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from controller.frames import ATTITUDE_YAW_OFFSET, R_to_attitude, attitude_to_R, rpy_to_R, vee
from controller.jets import Jet, body_rate_jets, smoothstep
from controller.paper import CHIRP_AMPLITUDE, CHIRP_F0, CHIRP_K, FLIGHT_SPEED
from controller.references import REFERENCES, chirp_frequency, make_reference

NAMES = ["hover", "task1", "task2", "task3", "chirp"]
P0 = np.array([0.3, -0.2, 5.0])  # CoM at t = 0 [m]
H = 1e-5  # finite-difference step [s]
RTOL = 1e-6
DEG = math.pi / 180.0
V = 30.0 / 3.6


def ref(name, rpy0=None):
    return make_reference(name, P0, rpy0)


def fd(f, t, h=H):
    """4th-order central difference of f at t."""
    return (f(t - 2 * h) - 8 * f(t - h) + 8 * f(t + h) - f(t + 2 * h)) / (12 * h)


def sample_times(r):
    """~50 times: a uniform grid (incl. beyond duration), near t = 0 and 1e-3 s either side of
    each transition boundary (the 4th derivative jumps there, so stencils must not straddle)."""
    ts = list(np.linspace(3e-3, r.duration + 1.0, 40))
    ts += [1e-3, 0.5, r.duration]
    for tb in r.breakpoints:
        ts += [tb - 1e-3, tb + 1e-3]
    return sorted(ts)


def assert_close(analytic, numeric, what, t):
    err = np.linalg.norm(np.asarray(analytic) - np.asarray(numeric))
    tol = RTOL * max(1.0, np.linalg.norm(analytic))
    assert err <= tol, f"{what} at t={t}: |analytic - FD| = {err:.3e} > {tol:.3e}"


# --- analytic derivatives ----------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_derivatives_match_finite_differences(name):
    r = ref(name)
    for t in sample_times(r):
        s = r.sample(t)
        S = {k: r.sample(t + k * H) for k in (-2, -1, 1, 2)}
        S[0] = s

        def d(field):  # used only in this iteration (no late binding of S)
            return (S[-2].__dict__[field] - 8 * S[-1].__dict__[field] + 8 * S[1].__dict__[field]  # noqa: B023
                    - S[2].__dict__[field]) / (12 * H)  # noqa: B023

        assert_close(s.I_v_G, d("I_p_G"), f"{name} I_v_G", t)
        assert_close(s.I_a_G, d("I_v_G"), f"{name} I_a_G", t)
        assert_close(s.I_j_G, d("I_a_G"), f"{name} I_j_G", t)
        Rdot = d("I_R_d")
        A = s.I_R_d.T @ Rdot
        assert np.linalg.norm(A + A.T) < 1e-8, f"{name}: R_dᵀṘ_d not skew at t={t}"
        assert_close(s.d_omega_d, vee(A), f"{name} d_omega_d", t)
        assert_close(s.d_omega_d_dot, d("d_omega_d"), f"{name} d_omega_d_dot", t)
        assert_close(s.d_omega_d_ddot, d("d_omega_d_dot"), f"{name} d_omega_d_ddot", t)
        R = s.I_R_d
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and abs(np.linalg.det(R) - 1) < 1e-12
        assert np.allclose(R, attitude_to_R(s.rpy), atol=0)


def test_body_rate_formula_against_rotation_derivative():
    """ω = [r' − y' sin p, p' cos r + y' cos p sin r, −p' sin r + y' cos p cos r] is R(rpy)ᵀṘ(rpy)."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        c = rng.uniform(-1.5, 1.5, size=(3, 4))  # cubic angle trajectories a_i(t) = Σ c_ik t^k

        def angles(t):  # angles and jets are used only in this iteration (no late binding of c)
            return np.array([np.polyval(ci[::-1], t) for ci in c])  # noqa: B023

        def jets(t):
            tt = Jet.time(t)
            return [ci[0] + ci[1] * tt + ci[2] * tt * tt + ci[3] * tt * tt * tt for ci in c]  # noqa: B023

        t = rng.uniform(-1, 1)
        w = body_rate_jets(*jets(t))
        R = rpy_to_R(*angles(t))
        w_fd = vee(R.T @ fd(lambda u: rpy_to_R(*angles(u)), t))
        assert np.allclose([j.d[0] for j in w], w_fd, atol=1e-8)


def test_smoothstep_endpoints():
    assert smoothstep(0.0) == 0.0 and smoothstep(1.0) == 1.0 and smoothstep(0.5) == pytest.approx(0.5)
    assert smoothstep(-3.0) == 0.0 and smoothstep(4.0) == 1.0


# --- continuity --------------------------------------------------------------------------------

FIELDS = ["I_p_G", "I_v_G", "I_a_G", "I_j_G", "rpy", "I_R_d", "d_omega_d", "d_omega_d_dot", "d_omega_d_ddot"]


@pytest.mark.parametrize("name", NAMES)
def test_continuity_at_boundaries(name):
    r = ref(name)
    assert r.breakpoints or name == "hover"
    for tb in list(r.breakpoints) + [r.duration]:
        a, b = r.sample(tb - 1e-9), r.sample(tb + 1e-9)
        for f in FIELDS:
            jump = np.max(np.abs(getattr(a, f) - getattr(b, f)))
            assert jump < 1e-6, f"{name}: {f} jumps by {jump:.3e} at t = {tb} s"
    a, b = r.sample(0.0), r.sample(1e-9)
    for f in FIELDS:
        assert np.max(np.abs(getattr(a, f) - getattr(b, f))) < 1e-6, f"{name}: {f} jumps at t = 0+"


# --- paper numbers -----------------------------------------------------------------------------


def test_task2_paper_numbers():
    r = ref("task2")
    assert r.duration == 18.0 and FLIGHT_SPEED == pytest.approx(8.3333333333)
    for t in np.linspace(0, 2, 9):
        s = r.sample(t)
        assert np.allclose(s.I_v_G, [V, 0, 0], atol=1e-12) and np.allclose(s.I_a_G, 0, atol=1e-12)
        assert np.allclose(s.rpy, [0, -60 * DEG, 0], atol=1e-12)
        assert np.allclose(s.I_p_G, P0 + [V * t, 0, 0], atol=1e-12)
    speeds = [np.linalg.norm(r.sample(t).I_v_G) for t in np.linspace(2, 7, 51)]
    assert np.all(np.diff(speeds) <= 1e-12), "speed must decrease monotonically during the stop"
    for t in np.linspace(7, 18, 12):
        s = r.sample(t)
        assert np.allclose(s.I_v_G, 0, atol=1e-12)
        assert np.allclose(s.I_p_G, P0 + [V * 2 + V * 5 / 2, 0, 0], atol=1e-9)  # 37.5 m of stop
        assert s.rpy[1] == pytest.approx(0.0, abs=1e-12)
    for t in np.linspace(0, 9, 10):
        assert r.sample(t).rpy[2] == pytest.approx(0.0, abs=1e-12)
    for t in np.linspace(14, 18, 5):
        assert r.sample(t).rpy[2] == pytest.approx(90 * DEG, abs=1e-12)


def test_task3_paper_numbers():
    r = ref("task3")
    assert r.duration == 12.0
    for t in np.linspace(0, 12, 97):
        s = r.sample(t)
        assert np.linalg.norm(s.I_v_G) == pytest.approx(V, rel=1e-12)
        assert s.I_v_G[2] == 0.0 and s.I_p_G[2] == P0[2]
        assert s.rpy[1] == pytest.approx(-60 * DEG, abs=1e-12)
        assert s.rpy[2] == pytest.approx(math.atan2(s.I_v_G[1], s.I_v_G[0]), abs=1e-12)  # yaw = ψ
        if t <= 2:
            assert np.allclose(s.I_v_G, [V, 0, 0], atol=1e-12) and np.allclose(s.I_a_G, 0, atol=1e-12)
        if t >= 7:
            assert np.allclose(s.I_v_G, [0, V, 0], atol=1e-12) and np.allclose(s.I_a_G, 0, atol=1e-12)


def test_task3_position_is_integral_of_velocity():
    r = ref("task3")
    for t in [1.0, 2.0, 3.1, 4.5, 6.99, 7.0, 9.0, 12.0]:
        # quad calls the integrand at once, for this i: no late binding
        exact = [quad(lambda u: r.sample(u).I_v_G[i], 0, t, points=[2, 7], epsabs=1e-12, limit=200)[0]  # noqa: B023
                 for i in range(2)]
        assert np.allclose(r.sample(t).I_p_G[:2] - P0[:2], exact, atol=1e-9), t


def test_task1_paper_numbers():
    r = ref("task1")
    assert r.duration == 20.0
    for t in np.linspace(2, 20, 19):
        assert r.sample(t).rpy[2] == pytest.approx(t - 1.0, abs=1e-12)  # 1 rad/s after the ramp
        assert (r.sample(t + 0.1).rpy[2] - r.sample(t).rpy[2]) / 0.1 == pytest.approx(1.0, rel=1e-12)
    for t, sign in [(5.0, 1), (7.0, -1), (13.0, 1)]:  # sin(2π 0.25 t) = ±1
        assert np.allclose(r.sample(t).rpy[:2], sign * 15 * DEG, atol=1e-12)
    peak = max(np.max(np.abs(r.sample(t).rpy[:2])) for t in np.linspace(0, 20, 801))
    assert peak == pytest.approx(15 * DEG, abs=1e-12)
    for t in np.linspace(0, 20, 41):
        assert np.all(r.sample(t).I_p_G == P0) and np.all(r.sample(t).I_v_G == 0)


def test_chirp_paper_numbers():
    r = ref("chirp")
    assert r.duration == 40.0
    assert (CHIRP_AMPLITUDE, CHIRP_F0, CHIRP_K) == pytest.approx((7.5 * DEG, 0.2, 0.0175))
    assert chirp_frequency(0.0) == 0.2 and chirp_frequency(40.0) == pytest.approx(0.9)
    assert np.allclose(chirp_frequency(np.array([0.0, 10.0])), [0.2, 0.375])
    ts = np.linspace(0, 40, 4001)
    alpha = np.array([r.sample(t).rpy for t in ts])
    assert np.all(alpha[:, 0] == alpha[:, 1]) and np.all(alpha[:, 0] == alpha[:, 2])
    assert np.max(np.abs(alpha)) <= 7.5 * DEG + 1e-12 and np.max(np.abs(alpha[ts > 2])) > 7.49 * DEG
    # instantaneous frequency from successive zero crossings (half a period apart)
    g = lambda t: r.sample(t).rpy[0]  # noqa: E731
    idx = np.nonzero(np.sign(alpha[:-1, 0]) * np.sign(alpha[1:, 0]) < 0)[0]
    zeros = [brentq(g, ts[i], ts[i + 1], xtol=1e-13) for i in idx if ts[i] > 2.5]
    for za, zb in zip(zeros[:-1], zeros[1:]):
        assert 1.0 / (2.0 * (zb - za)) == pytest.approx(chirp_frequency(0.5 * (za + zb)), rel=1e-4)
    for t in [2.0, 11.3, 33.0]:  # exact formula after the ramp
        assert g(t) == pytest.approx(7.5 * DEG * math.sin(2 * math.pi * (0.2 * t + 0.0175 * t * t / 2)), abs=1e-12)
    rpy0 = np.array([0.1, -0.2, 0.3])
    assert np.allclose(ref("chirp", rpy0).sample(0.0).rpy, rpy0)


# --- attitude convention -----------------------------------------------------------------------


def test_attitude_convention():
    fwd_B, head_B = np.array([-1.0, 0, 0]), np.array([0, 0, 1.0])  # root_link: x backward, z up
    R0 = attitude_to_R([0, 0, 0])
    assert np.allclose(R0 @ fwd_B, [1, 0, 0]) and np.allclose(R0 @ head_B, [0, 0, 1])  # (a)
    head = attitude_to_R([0, -60 * DEG, 0]) @ head_B
    assert np.allclose(head, [math.sin(60 * DEG), 0, 0.5])  # (b) head first towards +x_I
    assert np.allclose(attitude_to_R([0, 0, 90 * DEG]) @ fwd_B, [0, 1, 0])  # (c) faces +y_I
    assert ATTITUDE_YAW_OFFSET == pytest.approx(math.pi)
    rng = np.random.default_rng(3)
    for _ in range(50):
        a = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        assert np.allclose(R_to_attitude(attitude_to_R(a)), a, atol=1e-10)


@pytest.mark.parametrize("name", ["task2", "task3"])
def test_flight_leans_head_first_into_the_velocity(name):
    r = ref(name)
    for t in np.linspace(0, 2 if name == "task2" else 12, 25):
        s = r.sample(t)
        head = s.I_R_d @ [0, 0, 1.0]
        fwd = s.I_R_d @ [-1.0, 0, 0]
        v = s.I_v_G / np.linalg.norm(s.I_v_G)
        assert head @ v == pytest.approx(math.sin(60 * DEG), abs=1e-12)  # 60° from vertical, forward
        assert head[0] * v[1] - head[1] * v[0] == pytest.approx(0.0, abs=1e-12)  # head parallel to flight
        assert fwd @ v > 0


# --- rest at t = 0 -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_state_at_t0(name):
    s = ref(name).sample(0.0)
    for f in ["d_omega_d", "d_omega_d_dot", "d_omega_d_ddot", "I_a_G", "I_j_G"]:
        assert np.allclose(getattr(s, f), 0, atol=1e-12), f"{name}: {f} != 0 at t = 0"
    assert np.allclose(s.I_p_G, P0, atol=0)
    assert np.allclose(s.I_v_G, [V, 0, 0] if name in ("task2", "task3") else 0, atol=1e-12)
    assert np.allclose(s.rpy, [0, -60 * DEG, 0] if name in ("task2", "task3") else 0, atol=1e-12)


def test_beyond_duration_continues_smoothly():
    r = ref("task3")
    s = r.sample(20.0)
    assert np.allclose(s.I_v_G, [0, V, 0]) and s.I_p_G[1] > r.sample(12.0).I_p_G[1]
    assert np.allclose(ref("task2").sample(30.0).I_v_G, 0)


# --- API and bad input -------------------------------------------------------------------------


def test_registry_and_samples_are_read_only():
    assert sorted(REFERENCES) == sorted(NAMES)
    for name in NAMES:
        r = ref(name)
        assert r.name == name and r.duration > 0
        s = r.sample(1.0)
        with pytest.raises(ValueError):
            s.I_p_G[0] = 1.0
    assert make_reference("hover", [0, 0, 1], rpy0=[0.1, 0.2, 0.3]).sample(3).rpy == pytest.approx([0.1, 0.2, 0.3])


def test_unknown_name():
    with pytest.raises(ValueError, match=r"'task4'.*chirp, hover, task1, task2, task3"):
        make_reference("task4", P0)


@pytest.mark.parametrize("t, msg", [(float("nan"), "finite"), (float("inf"), "finite"),
                                    (-1e-3, ">= 0"), ("abc", "real number")])
def test_bad_time(t, msg):
    for name in NAMES:
        with pytest.raises(ValueError, match=msg):
            ref(name).sample(t)


def test_bad_initial_conditions():
    with pytest.raises(ValueError, match="I_p_G0"):
        make_reference("hover", [0, 0])
    with pytest.raises(ValueError, match="rpy0"):
        make_reference("task1", P0, rpy0=[0, float("nan"), 0])
