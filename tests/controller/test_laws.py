"""The control laws: equations against independent computations, parameters, the safe input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller.frames import rpy_to_R, skew
from controller.laws import FlightController
from controller.linalg import damped_pinv
from controller.params import ControllerParams
from controller.signals import Measurement, RefPoint
from plant.dart_plant import JetPlant

Z3 = np.zeros(3)
EYE3 = np.eye(3)


def hover_ref(I_p_G, R_d=EYE3):
    return RefPoint(I_p_G, Z3, Z3, Z3, R_d, Z3, Z3, Z3)


def measure(plant) -> Measurement:
    ps = plant.state()
    return Measurement(ps.I_p_B, ps.I_R_B, ps.I_v_B, ps.I_omega_B, ps.s, ps.ds, ps.T)


def perturbed_plant(urdf, seed=0):
    """Home posture, trimmed, with a base angular velocity and joint velocities."""
    rng = np.random.default_rng(seed)
    plant = JetPlant(urdf)
    trim = plant.trim(I_p_B=np.array([0.0, 0.0, 5.0]), I_R_B=rpy_to_R(0.05, -0.04, 0.1))
    st = plant.state()
    plant.reset(I_p_B=st.I_p_B, I_R_B=st.I_R_B, s=st.s, I_omega_B=0.2 * rng.standard_normal(3),
                ds=0.1 * rng.standard_normal(plant.n), T=trim.T)
    return plant


def test_eq16_null_space_and_bias_identity(urdf, model):
    """λ_bias + Λ_s N u3 = Λ_s u2 and J̄ u2 = (I_0 − ^{G[B]}I) ^Bω_B for u2 of (16), any u3."""
    plant = perturbed_plant(urdf)
    meas = measure(plant)
    k = model.evaluate(meas.I_p_B, meas.I_R_B, meas.s, meas.nu, meas.T)
    rng = np.random.default_rng(1)
    I0 = k.G_B_Ilock + np.diag([0.05, -0.03, 0.02])
    omega = meas.I_R_B.T @ meas.I_omega_B
    J = k.Jbar_w_s
    Jp = damped_pinv(J, 0.0)
    N = np.eye(model.n) - Jp @ J
    u2_bias = Jp @ (I0 - k.G_B_Ilock) @ omega
    u3 = rng.standard_normal(model.n)
    u2 = u2_bias + N @ u3
    np.testing.assert_allclose(k.Lambda_s @ u2_bias + k.Lambda_s @ N @ u3, k.Lambda_s @ u2, atol=1e-10)
    np.testing.assert_allclose(J @ u2, (I0 - k.G_B_Ilock) @ omega, atol=1e-12)
    np.testing.assert_allclose(J @ N, 0.0, atol=1e-12)


def eq15_residual_after_one_step(urdf, model, dt, eq16_omega):
    plant = perturbed_plant(urdf, seed=2)
    plant = JetPlant(urdf, dataclasses.replace(plant.config, dt=dt)) if dt != plant.config.dt else plant
    if dt != 1e-3:
        ref_plant = perturbed_plant(urdf, seed=2)
        st = ref_plant.state()
        plant.reset(I_p_B=st.I_p_B, I_R_B=st.I_R_B, s=st.s, I_omega_B=st.I_omega_B, ds=st.ds, T=st.T)
    # keep the stale I_0 below
    ctrl = FlightController(model, ControllerParams(eq16_omega=eq16_omega, I0_refreeze=False))
    meas = measure(plant)
    # freeze a different I_0 (as after some flight) so that u2_bias is not zero
    k0 = model.evaluate(meas.I_p_B, meas.I_R_B, meas.s)
    state = dataclasses.replace(ctrl.initial_state(), G_B_I0=k0.G_B_Ilock + np.diag([0.02, -0.02, 0.01]))
    u1, u2, _, _ = ctrl.step(state, meas, hover_ref(plant.com()))
    plant.advance(u1, u2, 1)
    st = plant.state()
    G_B_h_w = st.I_R_B.T @ plant.centroidal_momentum()[3:]
    return np.linalg.norm(G_B_h_w - state.G_B_I0 @ (st.I_R_B.T @ st.I_omega_B)) / np.linalg.norm(G_B_h_w)


def test_eq15_holds_in_dart_after_one_physics_step(urdf, model):
    """With ideal joint tracking, u2 from (16) makes ^{G[B]}h_ω = I_0 ^Bω_B hold in DART after
    one physics step, up to the O(dt) change of the state within that step (thrust torque,
    rotation of G[B], posture change): the relative residual is below 1e-2 at dt = 1 ms
    (measured 1.4e-3) and shrinks at least 5x at dt = 0.1 ms (measured 1.4e-4: first order).
    A residual of 1e-6 after one physics step is not reachable at dt = 1 ms for this reason. From a
    start where (15) does not hold yet, this needs the momentum-consistent ω of
    ``eq16_omega="momentum"``; the measured ω leaves an O(1) residual
    because the base angular velocity jumps when the joint velocities do (momentum is conserved)."""
    r3 = eq15_residual_after_one_step(urdf, model, 1e-3, "momentum")
    r4 = eq15_residual_after_one_step(urdf, model, 1e-4, "momentum")
    assert r3 < 1e-2 and r4 < r3 / 5, (r3, r4)
    m4 = eq15_residual_after_one_step(urdf, model, 1e-4, "measured")
    assert m4 > 10 * r4, (m4, r4)


@pytest.mark.parametrize("kind", ["task-based", "momentum-based"])
def test_qp_solution_satisfies_task_when_bounds_inactive(urdf, model, kind):
    """Near hover the bounds are inactive and (5)/(20) is met: σ̄ + A u1 + B̄ u3 ≈ 0."""
    plant = JetPlant(urdf)
    plant.trim(I_p_B=np.array([0.0, 0.0, 5.0]))
    ctrl = FlightController(model, ControllerParams(kind=kind))
    state = ctrl.initial_state()
    target = plant.com() + np.array([0.01, -0.01, 0.005])  # a small CoM error
    u1, u2, state, d = ctrl.step(state, measure(plant), hover_ref(target))
    assert d.qp_status == 0 and not d.u_bounds_active
    assert d.residual < 1e-4, d.residual
    if kind == "task-based":
        assert abs(d.Vdot - d.Vdot_closed) <= 1e-9 * max(1.0, abs(d.Vdot_closed))  # (22) = (23)


def test_forced_qp_failure_gives_safe_input_and_flag(urdf, model):
    plant = JetPlant(urdf)
    plant.trim(I_p_B=np.array([0.0, 0.0, 5.0]))
    ctrl = FlightController(model, ControllerParams(qp_max_iter=1))  # cannot converge in 1 iteration
    state = ctrl.initial_state()
    prev = np.concatenate([np.full(model.m, 500.0), np.full(model.n, 3.0)])  # beyond every bound
    state = dataclasses.replace(state, u_prev=prev)
    u1, u2, new_state, d = ctrl.step(state, measure(plant), hover_ref(plant.com() + 0.3))
    assert d.qp_status == 1 and d.qp_status_text != "solved"
    p = ctrl.params
    assert np.all(np.abs(u1) <= p.u1_max) and np.all(np.abs(u2) <= p.u2_max + 1e-12)
    assert np.all(np.isfinite(u1)) and np.all(np.isfinite(u2))


@pytest.mark.parametrize(
    "kwargs, field",
    [({"c0": 0.0}, "c0"), ({"c1": -1.0}, "c1"), ({"K_P_lin": -5.0}, "K_P_lin"), ({"kind": "pid"}, "kind"),
     ({"K_O": np.diag([1, 1, 1, 1, 1, -1.0])}, "K_O"), ({"K_O": np.eye(5)}, "K_O"), ({"W": np.ones((4, 4))}, "W"),
     ({"period": 0.5}, "period"), ({"lambda_m": float("nan")}, "lambda_m"), ({"mapping": "fast"}, "mapping")],
)
def test_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"field '{field}'"):
        ControllerParams(**kwargs)


def test_nan_measurement_is_rejected(urdf, model):
    plant = JetPlant(urdf)
    plant.trim()
    ctrl = FlightController(model, ControllerParams())
    meas = dataclasses.replace(measure(plant), ds=np.r_[np.nan, np.zeros(model.n - 1)])
    with pytest.raises(ValueError, match=r"measurement 'ds': element 0 = nan"):
        ctrl.step(ctrl.initial_state(), meas, hover_ref(plant.com()))


def test_eq20_is_eq19c_and_19d_at_the_qp_solution(urdf, model):
    """(20)'s residual σ̄ + A u1 + B̄ u3 is (19c) (linear rows of σ + A u1 + B u2 of (5) with u2
    of (16)) stacked on (19d) (A u1 + Λ_b v_B + Λ_s u2 − ^{G[I]}ḧ*, angular rows): both
    recomputed here from the model's quantities, independently of the controller's σ̄ and B̄,
    so (20) holds exactly when (19c)–(19d) do."""
    plant = JetPlant(urdf)
    trim = plant.trim(I_p_B=np.array([0.0, 0.0, 5.0]))  # level: the home posture's trim is exact
    st = plant.state()
    rng = np.random.default_rng(3)
    plant.reset(I_p_B=st.I_p_B, I_R_B=st.I_R_B, s=st.s, I_omega_B=0.01 * rng.standard_normal(3),
                ds=0.005 * rng.standard_normal(plant.n), T=trim.T)
    meas = measure(plant)
    p = ControllerParams()
    ctrl = FlightController(model, p)
    R_d = meas.I_R_B @ rpy_to_R(0.002, -0.001, 0.0015)
    ref = RefPoint(plant.com() + np.array([0.002, 0.0, -0.002]), np.array([0.01, 0.0, 0.0]), Z3, Z3, R_d,
                   np.array([0.0, 0.0, 0.01]), Z3, Z3)
    u1, u2, state, d = ctrl.step(ctrl.initial_state(), meas, ref)
    u2_qp = u2
    assert d.qp_status == 0 and not d.u_bounds_active, d.qp_status_text
    k = model.evaluate(meas.I_p_B, meas.I_R_B, meas.s, meas.nu, meas.T)
    R, T, v_B = meas.I_R_B, meas.T, meas.nu[:6]
    mass = model.mass
    h_d = np.concatenate([mass * ref.I_v_G, Z3])
    h_d_dot = np.concatenate([mass * ref.I_a_G, Z3])
    h_t_dot = k.A @ T - model.gravity_wrench() - h_d_dot
    I_full = np.zeros(6)  # first step: ∫h̃ = 0
    Kt = p.K_P + p.K_D + np.linalg.inv(p.K_O)
    sigma = (k.Lambda_b + Kt @ k.J_h_B) @ v_B + (p.K_D + np.eye(6)) @ h_t_dot + p.K_P @ I_full - Kt @ h_d
    B = k.Lambda_s + Kt @ k.J_h_s
    # u2 projected on (16) exactly (OSQP meets J̄ u2 = 0 to its tolerance only; u2_bias = 0 here)
    J = k.Jbar_w_s
    u2 = (np.eye(model.n) - np.linalg.pinv(J) @ J) @ u2
    lin = (sigma + k.A @ u1 + B @ u2)[:3]  # (19c)
    # (18a) with I_0 = ^{G[B]}I at this first step, and the exact mapping to G[I]
    I0 = k.G_B_Ilock
    P = np.linalg.inv(I0)
    omega = R.T @ meas.I_omega_B
    h_B = R.T @ k.G_I_h[3:]
    hdot_B = R.T @ (k.A[3:] @ T) - np.cross(omega, h_B)
    E = R_d.T @ R
    skv = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    Ed = E @ skew(omega) - skew(ref.d_omega_d) @ E
    skv_dot = 0.5 * np.array([Ed[2, 1] - Ed[1, 2], Ed[0, 2] - Ed[2, 0], Ed[1, 0] - Ed[0, 1]])
    ht, ht_dot = h_B - I0 @ ref.d_omega_d, hdot_B
    hdd_B = -(np.eye(3) + p.c0 * P) @ ht_dot - p.c1 * P @ ht - skv_dot - p.c0 * P @ skv
    W = skew(omega)
    hdd_I = R @ (hdd_B + 2 * W @ hdot_B + skew(P @ hdot_B) @ h_B + W @ W @ h_B)
    ang = (k.A @ u1 + k.Lambda_b @ v_B + k.Lambda_s @ u2)[3:] - hdd_I  # (19d)
    # the two residual vectors are the same vector: their norms agree to rounding, and the
    # (small, non-zero: the QP trades the task against the postural and |u2|² terms) residual
    # is tiny against the terms it balances
    np.testing.assert_allclose(np.linalg.norm(np.concatenate([lin, ang])), d.residual, rtol=1e-9)
    scale = np.linalg.norm(sigma[:3]) + np.linalg.norm(hdd_I)
    assert d.residual < 1e-3 * scale, (d.residual, scale)
    # and the controller's u2 met (16) J̄ u2 = (I_0 − ^{G[B]}I) ω = 0 to OSQP's tolerance
    assert np.linalg.norm(J @ u2_qp) < 1e-5, np.linalg.norm(J @ u2_qp)


def test_qp_forms_u2_and_u3_give_the_same_input(urdf, model):
    """The QP over (u1, u2) with (16) as equality rows and the paper's QP over (u1, u3) have the
    same minimiser (up to OSQP's tolerance), from a state where I_0 ≠ ^{G[B]}I (u2_bias ≠ 0)."""
    plant = perturbed_plant(urdf, seed=4)
    meas = measure(plant)
    k0 = model.evaluate(meas.I_p_B, meas.I_R_B, meas.s)
    out = {}
    for form in ("u2", "u3"):
        ctrl = FlightController(model, ControllerParams(qp_form=form, qp_eps=1e-9, qp_max_iter=100000,
                                                        I0_refreeze=False))
        state = dataclasses.replace(ctrl.initial_state(), G_B_I0=k0.G_B_Ilock + np.diag([0.02, -0.02, 0.01]))
        u1, u2, _, d = ctrl.step(state, meas, hover_ref(plant.com() + 0.01))
        assert d.qp_status == 0, d.qp_status_text
        out[form] = (u1, u2, d.residual)
    np.testing.assert_allclose(out["u2"][0], out["u3"][0], atol=1e-4)
    np.testing.assert_allclose(out["u2"][1], out["u3"][1], atol=1e-6)
