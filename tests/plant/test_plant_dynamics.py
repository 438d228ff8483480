"""The DART plant: thrust wrench, Λ, eq. (13), open-loop hover, joint modes and joint limits.

pinocchio (controller/model.py) is the oracle for the model quantities; DART produces the motion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.dart_plant import JetPlant, PlantConfig

T_TEST = np.array([60.0, 75.0, 120.0, 130.0])


def moving_state(model, rng):
    s = np.clip(model.home + 0.2 * rng.standard_normal(model.n), model.s_lower + 0.1, model.s_upper - 0.1)
    return dict(I_p_B=np.array([0.0, 0.0, 5.0]), s=s, I_omega_B=0.3 * rng.standard_normal(3),
                I_v_B=np.array([0.5, -0.2, 0.1]), ds=0.5 * rng.standard_normal(model.n), T=T_TEST)


def one_step_errors(urdf, model, dt, seed=3):
    """Errors, over one physics step of size dt from the same states, of
    (a) the momentum rate DART produces vs A T − m g e3 (eq. 2), relative to |A T − m g e3|, and
    (b) the rate of A(q(t)) T vs Λ ν (eq. after 4), relative to |Λ ν|."""
    plant = JetPlant(urdf, PlantConfig(dt=dt))
    rng = np.random.default_rng(seed)
    err_h, err_L = [], []
    for _ in range(4):
        st = moving_state(model, rng)
        plant.reset(**st)
        h0 = plant.centroidal_momentum()
        s0 = plant.state()
        k0 = model.evaluate(s0.I_p_B, s0.I_R_B, s0.s, s0.nu, T_TEST)
        plant.advance(np.zeros(plant.m), st["ds"], 1)
        h1 = plant.centroidal_momentum()
        s1 = plant.state()
        k1 = model.evaluate(s1.I_p_B, s1.I_R_B, s1.s, s1.nu, T_TEST)
        wrench = k0.A @ T_TEST - model.gravity_wrench()
        err_h.append(np.abs((h1 - h0) / dt - wrench).max() / np.abs(wrench).max())
        # semi-implicit Euler: q1 = q0 ⊕ dt ν1, so the forward difference pairs with Λ(q0) ν1
        L = k0.Lambda @ s1.nu
        err_L.append(np.abs((k1.A - k0.A) @ T_TEST / dt - L).max() / np.abs(L).max())
    return max(err_h), max(err_L)


def test_thrust_wrench_and_Lambda_pinocchio_vs_dart_trajectory(urdf, model):
    """A(q) T is the momentum rate DART produces, and Λ ν the rate of A(q(t)) T with moving joints.

    A one-step finite difference is first order: its error is O(dt) (dt/2 times the second
    derivative). So the check is twofold: the relative error at dt = 1 ms is below 1e-2, and it
    shrinks at least 5x when dt shrinks 10x (a wrong A or Λ leaves an O(1) error that does not).
    """
    eh3, eL3 = one_step_errors(urdf, model, 1e-3)
    eh4, eL4 = one_step_errors(urdf, model, 1e-4)
    assert eh3 < 1e-2 and eL3 < 1e-2, (eh3, eL3)
    assert eh4 < eh3 / 5 and eL4 < eL3 / 5, f"no O(dt) convergence: h {eh3:.2e}->{eh4:.2e}, Λ {eL3:.2e}->{eL4:.2e}"


def test_locked_angular_velocity_eq13_pinocchio_vs_dart(plant, model):
    """ω_o = ω_B + J_ω^s ṡ (12) reproduces DART's angular momentum as ^{G[I]}I ω_o (13)."""
    rng = np.random.default_rng(7)
    for _ in range(10):
        st = moving_state(model, rng)
        plant.reset(**st)
        s = plant.state()
        k = model.evaluate(s.I_p_B, s.I_R_B, s.s, s.nu, T_TEST)
        omega_o = s.I_omega_B + k.J_w_s @ s.ds
        np.testing.assert_allclose(k.G_I_Ilock @ omega_o, plant.centroidal_momentum()[3:], atol=1e-9, rtol=0)


@pytest.mark.parametrize("mode", ["ideal", "torque"])
def test_open_loop_hover_holds_2s(urdf, mode):
    plant = JetPlant(urdf, PlantConfig(joint_mode=mode))
    trim = plant.trim(I_p_B=np.array([0.0, 0.0, 5.0]))
    T_max = np.array([j.T_max for j in plant.jets])
    assert np.all(trim.T > 0) and np.all(trim.T < T_max), trim.T
    assert trim.residual < 1e-3, trim.residual
    _, l = plant.jet_frames()
    assert np.all(l[:, 2] > 0.7), l  # thrust axes mostly upward at home
    c0 = plant.com().copy()
    plant.advance(np.zeros(plant.m), np.zeros(plant.n), 2000)
    assert np.linalg.norm(plant.com() - c0) < 1e-3
    np.testing.assert_allclose(plant.T, trim.T, atol=0, rtol=0)  # u1 = 0 keeps the thrusts


def test_thrust_integration_rate_limit_and_bounds(plant):
    plant.trim()
    T0 = plant.T.copy()
    u1 = np.array([50.0, -50.0, 500.0, -500.0])  # the last two exceed rate_max = 100 N/s
    plant.advance(u1, np.zeros(plant.n), 10)
    np.testing.assert_allclose(plant.T, T0 + np.array([0.5, -0.5, 1.0, -1.0]), atol=1e-12)
    assert plant.rate_saturations == 10
    plant.advance(np.array([100.0, -100.0, 100.0, -100.0]), np.zeros(plant.n), 2000)  # 200 N of ramp
    T_max = np.array([j.T_max for j in plant.jets])
    np.testing.assert_array_equal(plant.T, [T_max[0], 0.0, T_max[2], 0.0])  # clamped to [T_min, T_max]


def discrete_torque_loop_response(e0: float, K_P: float, K_I: float, dt: float, n: int) -> np.ndarray:
    """Velocity error e_k of eq. (9)'s loop in closed form for DART's semi-implicit Euler:
    e_{k+1} = e_k − dt (K_P e_k + K_I z_k), z_{k+1} = z_k + dt e_k (exact linearization of (8))."""
    e, z, out = e0, 0.0, []
    for _ in range(n):
        e, z = e - dt * (K_P * e + K_I * z), z + dt * e
        out.append(e)
    return np.array(out)


@pytest.mark.parametrize("K_I", [1000.0, 2.0e4])
def test_torque_mode_eq9_tracks_velocity_step(urdf, K_I):
    """Eq. (9) linearizes the joints exactly: DART's response to a step of ds* equals the
    closed-form discrete response of s̈ = −K_P (ṡ−ṡ*) − K_I ∫(ṡ−ṡ*) to 1e-9, while the other
    joints stay at zero velocity.

    With the paper's default gains (K_I = 1000, K_P = 2√1000, ω = 31.6 rad/s, critically damped)
    that response is e(t) ≈ e0 (1 − ωt) e^{−ωt}: 12.7 % of the step remains at 50 ms, so the
    "< 1 % after 50 ms" goal needs stiffer gains; with K_I = 2e4 (ω = 141 rad/s) it is met.
    """
    K_P = 2.0 * math.sqrt(K_I)
    plant = JetPlant(urdf, PlantConfig(joint_mode="torque", K_P_s=K_P, K_I_s=K_I))
    plant.trim(I_p_B=np.array([0.0, 0.0, 5.0]))
    j = plant.joint_names.index("l_elbow")
    u2 = np.zeros(plant.n)
    u2[j] = 0.5
    errors = []
    for _ in range(100):
        plant.advance(np.zeros(plant.m), u2, 1)
        errors.append(plant.state().ds - u2)
    errors = np.array(errors)
    expected = discrete_torque_loop_response(-0.5, K_P, K_I, plant.config.dt, 100)
    np.testing.assert_allclose(errors[:, j], expected, atol=1e-9, rtol=0)
    assert np.abs(np.delete(errors, j, axis=1)).max() < 1e-9
    if K_I >= 2.0e4:
        assert np.abs(errors[49:, j]).max() < 0.01 * 0.5  # < 1 % of the step from 50 ms on


@pytest.mark.parametrize("mode", ["ideal", "torque"])
def test_joints_stop_at_their_limits(urdf, mode):
    plant = JetPlant(urdf, PlantConfig(joint_mode=mode))
    plant.trim(I_p_B=np.array([0.0, 0.0, 5.0]))
    j = plant.joint_names.index("l_elbow")
    k = plant.joint_names.index("r_knee")
    u2 = np.zeros(plant.n)
    u2[j] = 1.0  # toward the elbow's upper limit (1.85 rad) from 0.40 rad: reached in ~1.5 s
    u2[k] = 1.0  # toward the knee's upper limit (0.07 rad) from -0.20 rad
    worst = -np.inf
    for _ in range(250):
        plant.advance(np.zeros(plant.m), u2, 10)
        s = plant.state().s
        worst = max(worst, float(np.max(s - plant.s_upper)))
    st = plant.state()
    assert worst <= 1e-6, f"a joint passed its upper limit by {worst}"
    for i in (j, k):
        assert abs(st.s[i] - plant.s_upper[i]) < 1e-3 and abs(st.ds[i]) < 1e-3, \
            (plant.joint_names[i], st.s[i], st.ds[i])
