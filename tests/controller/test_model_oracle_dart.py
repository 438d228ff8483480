"""Oracle: DART (plant/) is the oracle for pinocchio (controller/model.py) and vice versa.

Twenty random states within joint limits, set once in the paper's convention through each
wrapper (JetPlant.reset, RobotModel.evaluate): the two engines must agree to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from jetcub_test_helpers import random_state

TOL = 1e-9
N_STATES = 20


@pytest.fixture(scope="module")
def states(model):
    rng = np.random.default_rng(20261213)
    return [random_state(rng, model.s_lower, model.s_upper) for _ in range(N_STATES)]


def dart_to_pin_velocity_map(R: np.ndarray, n: int) -> np.ndarray:
    """T with v_pin = T v_dart, v_dart = [I_omega_B, I_v_B, ds], v_pin = [Rᵀ I_v_B, Rᵀ I_omega_B, ds]."""
    T = np.zeros((6 + n, 6 + n))
    T[:3, 3:6] = R.T
    T[3:6, :3] = R.T
    T[6:, 6:] = np.eye(n)
    return T


def test_mass_pinocchio_vs_dart_oracle(plant, model):
    assert abs(plant.mass - model.mass) <= TOL
    assert 39.0 < model.mass < 41.0  # "about 40 kg", as in the paper


def test_joint_order_and_limits_pinocchio_vs_dart_oracle(plant, model):
    assert plant.joint_names == model.joint_names
    np.testing.assert_allclose(plant.s_lower, model.s_lower, atol=TOL, rtol=0)
    np.testing.assert_allclose(plant.s_upper, model.s_upper, atol=TOL, rtol=0)


def test_com_momentum_jets_pinocchio_vs_dart_oracle(plant, model, states):
    T = np.array([60.0, 75.0, 120.0, 130.0])
    worst = {}
    for st in states:
        plant.reset(**st)
        nu = np.concatenate([st["I_v_B"], st["I_omega_B"], st["ds"]])
        k = model.evaluate(st["I_p_B"], st["I_R_B"], st["s"], nu, T)
        p_dart, l_dart = plant.jet_frames()
        for name, a, b in [
            ("CoM", k.I_p_G, plant.com()),
            ("CoM velocity", k.I_v_G, plant.com_velocity()),
            ("linear momentum", k.G_I_h[:3], plant.centroidal_momentum()[:3]),
            ("angular momentum", k.G_I_h[3:], plant.centroidal_momentum()[3:]),
            ("jet positions", k.I_p_jets, p_dart),
            ("jet directions", k.I_l_jets, l_dart),
            ("A(q)", k.A, plant.thrust_matrix()),
        ]:
            worst[name] = max(worst.get(name, 0.0), float(np.abs(a - b).max()))
    bad = {k: v for k, v in worst.items() if v > TOL}
    assert not bad, f"pinocchio vs DART disagree beyond {TOL}: {bad}"


def test_state_roundtrip_dart(plant, states):
    for st in states:
        plant.reset(**st)
        out = plant.state()
        for key in ("I_p_B", "I_R_B", "I_v_B", "I_omega_B", "s", "ds"):
            np.testing.assert_allclose(getattr(out, key), st[key], atol=1e-12, rtol=0, err_msg=key)


def test_mass_matrix_and_bias_pinocchio_vs_dart_oracle(plant, model, states):
    pm, pd = model.model, model.model.createData()
    worst_M = worst_b = 0.0
    for st in states:
        plant.reset(**st)
        R = st["I_R_B"]
        nu = np.concatenate([st["I_v_B"], st["I_omega_B"], st["ds"]])
        q = model.q_pin(st["I_p_B"], R, st["s"])
        v = model.v_pin(R, nu)
        # DART dofs 6.. follow the URDF joint order, as pinocchio's: map through names anyway
        P = np.zeros((6 + model.n, 6 + model.n))  # v_pin = P @ (v_dart with pinocchio's base block)
        P[:6, :6] = np.eye(6)
        P[6 + model._pin_idx, plant.dof] = 1.0
        Tm = P @ dart_to_pin_velocity_map(R, model.n)
        M_pin = pin.crba(pm, pd, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        M_dart = plant.skel.getMassMatrix()
        worst_M = max(worst_M, float(np.abs(M_dart - Tm.T @ M_pin @ Tm).max()))
        # bias: h_dart = Tᵀ (h_pin + M_pin Ṫ v_dart), Ṫ v_dart = [−Rᵀ(ω × ṗ); 0; 0]
        w, pdot = st["I_omega_B"], st["I_v_B"]
        Tdot_v = np.zeros(6 + model.n)
        Tdot_v[:3] = -R.T @ np.cross(w, pdot)
        h_pin = pin.nonLinearEffects(pm, pd, q, v)
        h_dart = plant.skel.getCoriolisAndGravityForces()
        worst_b = max(worst_b, float(np.abs(h_dart - Tm.T @ (h_pin + M_pin @ Tdot_v)).max()))
    assert worst_M <= TOL, f"mass matrix differs by {worst_M}"
    assert worst_b <= TOL, f"bias forces differ by {worst_b}"


def test_base_frame_quantities_eq14_pinocchio_vs_dart(plant, model, states):
    """^{G[B]}h_ω = ^{G[B]}I B_ω_B + J̄_ω^s ṡ (14) against DART's momentum; ^{G[B]}I depends on s
    only (the same at every base pose); the angular-angular block of J_h^B is ^{G[I]}I."""
    for st in states[:8]:
        plant.reset(**st)
        nu = np.concatenate([st["I_v_B"], st["I_omega_B"], st["ds"]])
        k = model.evaluate(st["I_p_B"], st["I_R_B"], st["s"], nu)
        B_omega_B = st["I_R_B"].T @ st["I_omega_B"]
        G_B_h_w = st["I_R_B"].T @ plant.centroidal_momentum()[3:]
        np.testing.assert_allclose(k.G_B_Ilock @ B_omega_B + k.Jbar_w_s @ st["ds"], G_B_h_w, atol=1e-9, rtol=0)
        k_level = model.evaluate(np.zeros(3), np.eye(3), st["s"])
        np.testing.assert_allclose(k.G_B_Ilock, k_level.G_B_Ilock, atol=1e-12, rtol=0)
        np.testing.assert_allclose(k.J_h_B[3:, 3:], k.G_I_Ilock, atol=1e-12, rtol=0)
        np.testing.assert_allclose(k.G_I_Ilock, k.G_I_Ilock.T, atol=1e-14)
        assert np.all(np.linalg.eigvalsh(k.G_I_Ilock) > 0)


def test_model_rejects_missing_urdf(tmp_path):
    from controller.model import RobotModel

    with pytest.raises(ValueError, match="does not exist"):
        RobotModel(tmp_path / "none.urdf")
