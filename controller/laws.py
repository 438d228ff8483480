"""The two flight controllers of the paper, as one class with explicit state.

- ``momentum-based`` (Sec. II C–D, the baseline): eqs. (4)–(7) with the orientation correction
  (10) replacing the angular part of the momentum-error integral.
- ``task-based`` (Sec. III, the contribution): eqs. (12)–(20), Lemma 1's law (18).

Both return thrust rates u1 = dT*/dt [N/s] and joint velocities u2 = ds*/dt [rad/s] from the QP
(7). The controller state (integral of the linear momentum error, ^{G[B]}I_0, the previous QP
solution for the safe input) is an explicit :class:`ControllerState` passed in and returned.

Implemented equations where the paper leaves a choice (see ``ControllerParams``):
  (18a) ḧ* = ḧ^d − (1 + c0 I_0⁻¹) h̃̇ − c1 P h̃ − skv̇ − c0 I_0⁻¹ skv,
        P = I_0⁻¹ (``c1_inertia="I0"``, what the proof of Lemma 1 needs) or ^{G[B]}I⁻¹ ("paper").
  h̃̇ is computed without accelerations: ^{G[B]}ḣ_ω = Rᵀ [0 1] A T − S(ω) ^{G[B]}h_ω.
  Mapping: ``exact`` ^{G[I]}ḧ* = R(ḧ* + 2 S(ω) ḣ_B + S(ω̇) h_B + S(ω)² h_B), ω̇ = I_0⁻¹ ḣ_B;
           ``paper`` ^{G[I]}ḧ* = R ḧ*.
  Momentum-based: desired angular momentum h_d,ω = 0 (Sec. II D assumes R_d constant).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .algebra import rigid_body_momentum
from .evidence import (
    MomentumTask,
    TaskTerms,
    bounds_active,
    lemma1_after_jump,
    lemma1_diagnostics,
    momentum_lyapunov,
    no_lemma1,
    residuals,
)
from .frames import skew
from .linalg import (
    _EYE3,
    _NO_JOINT_MOMENTUM,
    _any,
    _clip,
    _contiguous,
    _cross,
    _inv,
    _minus,
    _norm,
    _vee_skew,
    pinv_and_singular_values,
    singular_values_wide,
)
from .model import Kinematics, RobotModel
from .params import ControllerParams
from .qp import DenseQP, QPResult
from .signals import QP_FAILED, QP_OK, Diagnostics, Measurement, RefPoint, check_measurement

#: a QP solution x -> (u1 [N/s], u2 [rad/s])
_ToU = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
#: one QP form of (7): H, g, C, l, u of  min ½ xᵀH x + gᵀx  s.t.  l <= C x <= u, and x -> (u1, u2)
_QPData = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, _ToU]


@dataclass(frozen=True)
class ControllerState:
    """Integrator state. I_lin: ∫ h̃_l dt [kg m] (eq. 4a/19a); G_B_I0: ^{G[B]}I_0 [kg m²] (eq. 15),
    frozen at the first step (None before it); u_prev: last applied (u1, u2) for the safe input;
    qp_x, qp_y, qp_rho: last OSQP primal/dual solution and rho estimate, the next solve's warm
    start (None: cold start).
    Every field is a float array (or None, or the int ``steps``): the state serializes losslessly."""

    I_lin: np.ndarray
    G_B_I0: np.ndarray | None
    u_prev: np.ndarray
    steps: int = 0
    qp_x: np.ndarray | None = None
    qp_y: np.ndarray | None = None
    qp_rho: float | None = None


class FlightController:
    """One controller instance: model, parameters and the OSQP problem (set up once).

    :meth:`step` follows the paper: ``_momentum_task`` (the momentum error and σ, B of (5)),
    ``_task_based_terms`` (Lemma 1 and (15')–(20)), ``_qp_cost`` (the cost of (7), shared by the
    three QP forms ``_qp_momentum``, ``_qp_task_u2``, ``_qp_task_u3``), ``_apply`` (the applied
    input); the evidence (residuals, Lemma 1's V before and after the jump) is computed from the
    step's terms by controller.evidence. What the parameters fix is computed once, in ``_constants``."""

    def __init__(self, model: RobotModel, params: ControllerParams):
        self.model, self.params = model, params
        n, m = model.n, model.m
        if params.K_P_postural.shape != (n,):
            raise ValueError(f"ControllerParams: field 'K_P_postural' has {params.K_P_postural.size} entries; "
                             f"expected {n} (one per controlled joint)")
        self.s_r = model.home.copy() if params.s_r is None else params.s_r
        self.T_min = np.array([j.T_min for j in model.jets])
        self.T_max = np.array([j.T_max for j in model.jets])
        self._K_tilde = params.K_tilde
        nx = m + n
        self._u2_form = params.kind == "task-based" and params.qp_form == "u2"
        mask = np.zeros((nx + 3 * self._u2_form, nx), dtype=bool)
        mask[:nx, :nx] = np.eye(nx, dtype=bool)
        if params.kind == "task-based" and params.qp_form == "u3":
            mask[m:, m:] = True  # rows of N_ω^s (dense)
        if self._u2_form:
            mask[nx:, m:] = True  # (16) as J̄_ω^s (u2 − u2_bias) = 0
        self.qp = DenseQP(nx, mask, params.qp_eps, params.qp_max_iter)
        self._constants()

    def _constants(self) -> None:
        """The parameters' matrices and scalars as the step uses them (each one computed as the
        step's own expression would: the same values)."""
        p, model = self.params, self.model
        n, m = model.n, model.m
        self._K_P = p.K_P  # (5) [1/s²]
        self._K_D, self._K_O = _contiguous(p.K_D), _contiguous(p.K_O)  # (5) [1/s], [s]
        assert p.K_D is not None  # ControllerParams.__post_init__ sets its default
        self._K_D_1 = p.K_D + np.eye(6)  # (5) K_D + 1
        self._gravity = model.gravity_wrench()  # (2) m g e3 [N; N m]
        self._neg_K_post = -p.K_P_postural  # (6)
        self._eye_n = np.eye(n)
        # (7b): the bound rows' references [T_min, s_lo, T_max, s_hi] (minus [T, s, T, s], over Δt) and boxes
        self._bound_ref = np.concatenate([self.T_min, model.s_lower + p.joint_limit_margin, self.T_max,
                                          model.s_upper - p.joint_limit_margin])
        self._bound_lo = np.concatenate([np.full(m, -p.u1_max), np.full(n, -p.u2_max), np.zeros(m + n)])
        self._bound_hi = np.concatenate([np.zeros(m + n), np.full(m, p.u1_max), np.full(n, p.u2_max)])
        # (7) cost: 2λ_m Mᵀ(·), 2W, 2(λ_p + λ_s) 1_n, −2λ_p p; the u3 form's 2(λ_p + λ_s), λ_p + λ_s, min-norm term
        self._two_lambda_m = 2.0 * p.lambda_m
        self._two_W = 2.0 * p.W
        self._two_lambda_ps = 2.0 * (p.lambda_p + p.lambda_s)
        self._H_joints = self._two_lambda_ps * np.eye(n)
        self._g_posture = -2.0 * p.lambda_p
        self._lambda_ps = p.lambda_p + p.lambda_s
        self._H_u3_min_norm = 2e-8 * np.eye(n)  # tiny: min-norm u3
        # (7b) constraint matrix: the box rows (identity), then (16) (u2 form) or N (u3 form), set per step
        nx = m + n
        if p.kind == "momentum-based":
            self._C = np.eye(nx)
            self._C.flags.writeable = False  # used as it is every step
        elif self._u2_form:
            self._C = np.zeros((nx + 3, nx))
            self._C[:nx, :nx] = np.eye(nx)
        else:
            self._C = np.zeros((nx, nx))
            self._C[:m, :m] = np.eye(m)
        self._nan = {k_: np.full(k_, np.nan) for k_ in {m, n}}
        self._inertia_key: tuple[str, tuple[int, ...], bytes] | None = None  # see _inertia_terms
        self._inertia_cache: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    #: time step of the central differences of h_j(t) = J̄_ω^s(s_r(t)) ṡ_r(t) along s_r's Taylor curve [s]
    POSTURE_FF_STEP = 1e-3

    def posture_momentum(self, ref: RefPoint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """h_j = J̄_ω^s(s_r) ṡ_r [kg m²/s] (G[B]) and its first two time derivatives: the angular
        momentum, relative to the base, that the joints carry when the posture follows s_r(t).
        Zero for a constant s_r (ref.s_r_dot None) or params.posture_momentum_ff False."""
        z = _NO_JOINT_MOMENTUM
        if not self.params.posture_momentum_ff or ref.s_r_dot is None or ref.s_r is None:
            return z, z, z
        d1, d2, d3 = (np.zeros(self.model.n) if d is None else np.asarray(d, dtype=float)
                      for d in (ref.s_r_dot, ref.s_r_ddot, ref.s_r_dddot))
        if not (d1.any() or d2.any() or d3.any()):
            return z, z, z
        e = self.POSTURE_FF_STEP
        J_bar = self.model.G_B_J_h_w_s  # J̄_ω^s(s) = ^{G[B]}J_h^{s,ω}(s): a function of s only

        def H(tau):  # J̄(c(τ)) ċ(τ), c = s_r + τ ṡ_r + τ²/2 s̈_r + τ³/6 s⃛_r
            c = ref.s_r + tau * d1 + 0.5 * tau**2 * d2 + tau**3 / 6.0 * d3
            return J_bar(c) @ (d1 + tau * d2 + 0.5 * tau**2 * d3)

        hm, h0, hp = H(-e), H(0.0), H(e)
        return h0, (hp - hm) / (2 * e), (hp - 2 * h0 + hm) / e**2

    def initial_state(self) -> ControllerState:
        return ControllerState(I_lin=np.zeros(3), G_B_I0=None, u_prev=np.zeros(self.model.m + self.model.n))

    def _bounds(self, meas: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """(7b) bounds (lower, upper), each (u1 [N/s], u2 [rad/s]) stacked: thrust-rate bounds
        shrink so T + u1 Δt stays in [T_min, T_max], joint-velocity bounds so s + u2 Δt stays
        inside the joint limits (minus a margin)."""
        x = _clip((self._bound_ref - np.concatenate((meas.T, meas.s, meas.T, meas.s))) / self.params.period,
                  self._bound_lo, self._bound_hi)
        k_ = self.model.m + self.model.n
        return x[:k_], x[k_:]

    def step(self, state: ControllerState, meas: Measurement,
             ref: RefPoint) -> tuple[np.ndarray, np.ndarray, ControllerState, Diagnostics]:
        """One control step: (u1 [N/s], u2 [rad/s], next state, diagnostics)."""
        flat = check_measurement(meas, self.model.n, self.model.m)
        p, model = self.params, self.model
        m, n = model.m, model.n
        R = _contiguous(meas.I_R_B)
        nu = meas.nu if flat is None else flat[:6 + n]
        T = np.asarray(meas.T, dtype=float)
        k = model.evaluate(meas.I_p_B, R, meas.s, nu, T)
        G_B_I = k.G_B_Ilock
        I0 = self._frozen_inertia(state, ref, G_B_I)
        mt = self._momentum_task(state, meas, ref, k, R, nu, T, I0)
        lower, upper = self._bounds(meas)
        Jbar = k.Jbar_w_s
        Jpinv, sv_Jw = pinv_and_singular_values(Jbar, p.pinv_damping)
        tt: TaskTerms | None
        if p.kind == "momentum-based":
            tt, lyap = None, no_lemma1()
            M_task, c_task = mt.M, mt.sigma
            assert M_task is not None  # momentum-based: _momentum_task builds M = [A B]
            H, g, C, l, u, to_u = self._qp_momentum(M_task, mt, lower, upper)
        else:
            tt = self._task_based_terms(meas, ref, k, R, T, I0, G_B_I, mt, Jbar, Jpinv)
            M_task, c_task = tt.M_task, tt.sigma_bar
            H, g, C, l, u, to_u = (self._qp_task_u2 if self._u2_form else self._qp_task_u3)(tt, mt, lower, upper, Jbar)
            lyap = lemma1_diagnostics(tt, I0, p.c0, p.c1)
        res = self.qp.solve(H, g, C, l, u, state.qp_x, state.qp_y, state.qp_rho)
        u, u1_qp, u2_qp, u1_qp_tol, u2_qp_tol, qp_status = self._apply(res, to_u, state, lower, upper)
        u1, u2 = u[:m], u[m:]
        residual, residual_w, residual_w_held = residuals(c_task, k, mt, tt, m, u1, u2,
                                                          state.u_prev if state.steps > 0 else None)
        if tt is not None:
            lyap.update(lemma1_after_jump(tt, I0, G_B_I, Jbar, u2, lyap["V1"], lyap["V2"], p.c0, p.c1))
        diag = Diagnostics(
            qp_status=qp_status, qp_status_text=res.status, qp_iterations=res.iterations,
            qp_solve_time_s=res.solve_time_s, residual=residual, sv_A_B=singular_values_wide(M_task), sv_Jw=sv_Jw,
            inertia_drift=_norm(G_B_I - I0), Vm=momentum_lyapunov(mt, self._K_P, self._K_D, self._K_O),
            u_bounds_active=bounds_active(res, g, m + n), G_B_I0=I0, G_B_I=G_B_I,
            com_error=k.I_p_G - ref.I_p_G, u1_qp=u1_qp, u2_qp=u2_qp, u1_qp_tol=u1_qp_tol,
            u2_qp_tol=u2_qp_tol, residual_w=residual_w, residual_w_held=residual_w_held, **lyap,
        )
        # (4a)/(19a) İ_l = h̃_l, explicit Euler at the control rate
        new_state = ControllerState(I_lin=state.I_lin + p.period * mt.h_t[:3], G_B_I0=I0, u_prev=u,
                                    steps=state.steps + 1, qp_x=res.x if res.ok else state.qp_x,
                                    qp_y=res.y if res.ok else state.qp_y, qp_rho=res.rho if res.ok else state.qp_rho)
        return u1.copy(), u2.copy(), new_state, diag

    def _frozen_inertia(self, state: ControllerState, ref: RefPoint, G_B_I: np.ndarray) -> np.ndarray:
        """^{G[B]}I_0 [kg m²] of this step (15): frozen at the first step, re-frozen to ^{G[B]}I while the
        desired attitude is at rest (ControllerParams.I0_refreeze, task-based)."""
        p = self.params
        if state.G_B_I0 is None:
            return G_B_I  # (15) ^{G[B]}I_0 = ^{G[B]}I(t = 0)
        if p.I0_refreeze and p.kind == "task-based" and not (
                _any(ref.d_omega_d) or _any(ref.d_omega_d_dot) or _any(ref.d_omega_d_ddot)):
            return G_B_I  # desired attitude at rest: (15) holds with any I_0 when ω = 0, so I_0 follows ^{G[B]}I
        return _contiguous(state.G_B_I0)

    # --- (4)–(6): the momentum task ---------------------------------------------------------------
    def _momentum_task(self, state: ControllerState, meas: Measurement, ref: RefPoint, k: Kinematics, R: np.ndarray,
                       nu: np.ndarray, T: np.ndarray, I0: np.ndarray) -> MomentumTask:
        """The momentum error h̃ = h − h_d, its rate, the integral term and σ, B of (5)."""
        p, Kt = self.params, self._K_tilde
        v_B = nu[:6]
        # desired momentum: linear from the CoM reference; angular zero (momentum-based, Sec. II D
        # assumes R_d constant) or, with momentum_angular_ff, the momentum of a rigid body of inertia I_0
        # following R_d(t) (ours), with its analytic derivatives
        hd = np.zeros((3, 6))  # rows h_d, ḣ_d, ḧ_d
        np.multiply(self.model.mass, (ref.I_v_G, ref.I_a_G, ref.I_j_G), out=hd[:, :3])
        h_d, h_d_dot, h_d_ddot = hd[0], hd[1], hd[2]
        if p.kind == "momentum-based" and p.momentum_angular_ff:
            h_d[3:], h_d_dot[3:], h_d_ddot[3:] = rigid_body_momentum(ref.I_R_d, I0, ref.d_omega_d, ref.d_omega_d_dot,
                                                                     ref.d_omega_d_ddot)
        h_t = k.G_I_h - h_d
        # (2) ḣ = A T − m g e3 (no accelerations needed)
        h_t_dot = k.A.dot(T) - self._gravity - h_d_dot
        I_full = np.zeros(6)
        I_full[:3] = state.I_lin
        if p.kind == "momentum-based":
            # (10) I_ω = ^{G[I]}I skew(I_R_B R_dᵀ)^∨
            I_full[3:] = k.G_I_Ilock.dot(_vee_skew(R.dot(_contiguous(ref.I_R_d).T)))
        KP_I = self._K_P.dot(I_full)
        # (5) σ = (Λ_b + K̃ J_h^B) v_B + (K_D + 1) h̃̇ + K_P I − ḧ_d − K̃ h_d,  B = Λ_s + K̃ J_h^s
        Kt_J = Kt.dot(k.J_h)  # [K̃ J_h^B, K̃ J_h^s]
        LKJ = k.Lambda + Kt_J  # [Λ_b + K̃ J_h^B, B]
        sigma = LKJ[:, :6].dot(v_B) + self._K_D_1.dot(h_t_dot) + KP_I - h_d_ddot - Kt.dot(h_d)
        B = LKJ[:, 6:]
        s_r = self.s_r if ref.s_r is None else ref.s_r
        p_post = self._neg_K_post * (meas.s - s_r)  # (6)
        M = None
        if p.kind == "momentum-based":  # rows of σ + [A B] x
            M = np.empty((6, self.model.m + self.model.n))
            M[:, :self.model.m] = k.A
            M[:, self.model.m:] = B
        return MomentumTask(v_B, h_t, h_t_dot, I_full, KP_I, sigma, B, Kt_J, p_post, M)

    # --- (12)–(20): the task-based law ------------------------------------------------------------
    def _task_based_terms(self, meas: Measurement, ref: RefPoint, k: Kinematics, R: np.ndarray, T: np.ndarray,
                          I0: np.ndarray, G_B_I: np.ndarray, mt: MomentumTask, Jbar: np.ndarray,
                          Jpinv: np.ndarray) -> TaskTerms:
        """(16') u2_bias, Lemma 1's errors and law (17)–(18) in G[B], its mapping to G[I] and (20)."""
        p, m = self.params, self.model.m
        N = self._eye_n - Jpinv.dot(Jbar)
        I0_inv, c0_I0_inv, one_c0_I0_inv, c1_I0_inv = self._inertia_terms(I0)
        RT = R.T
        omega = RT.dot(meas.I_omega_B)  # ^Bω_B
        h_B = RT.dot(k.G_I_h[3:])
        # joint momentum of the scheduled posture motion (0 for a constant s_r):
        # (15') ^{G[B]}h_ω = I_0 ^Bω_B + h_j(t); Lemma 1 is applied to h' = h_B − h_j
        h_j, h_j_dot, h_j_ddot = self.posture_momentum(ref)
        hp_B = _minus(h_B, h_j)
        omega_16 = I0_inv.dot(hp_B) if p.eq16_omega == "momentum" else omega
        # (16') u2 = J̄† ((I_0 − ^{G[B]}I) ^Bω_B + h_j) + N u3
        u2_bias = Jpinv.dot((I0 - G_B_I).dot(omega_16) + h_j)
        Lambda_s = k.Lambda_s
        lam_bias = Lambda_s @ u2_bias
        gam_bias = mt.Kt_J[:, 6:].dot(u2_bias)  # K̃ J_h^s u2_bias
        # Lemma 1 quantities in G[B]; ^{G[B]}ḣ_ω = Rᵀ [0 1] A T − S(ω) h_B (no accelerations)
        RtAT = RT.dot(k.A[3:] @ T)
        hdot_B = RtAT - _cross(omega, h_B)
        hdot_p = _minus(hdot_B, h_j_dot)
        I0_wd, I0_wd_dot, I0_wd_ddot = I0.dot(ref.d_omega_d), I0.dot(ref.d_omega_d_dot), I0.dot(ref.d_omega_d_ddot)
        # (17a)-(17b) h̃ = h' − I_0 ω_d, h̃̇; (18b) skv = (skew(R_dᵀ R))^∨, Ė = E S(ω) − S(ω_d) E
        h_tilde, h_tilde_dot = hp_B - I0_wd, hdot_p - I0_wd_dot
        E = _contiguous(ref.I_R_d).T.dot(R)
        S_w = skew(omega)
        skv = _vee_skew(E)
        skv_dot = _vee_skew(E.dot(S_w) - skew(ref.d_omega_d).dot(E))
        c1_P = c1_I0_inv if p.c1_inertia == "I0" else p.c1 * _inv(G_B_I)
        # (18a) for h', plus the feedforward ḧ_j: ḧ* = ḧ^d − (1 + c0 I_0⁻¹) h̃̇ − c1 P h̃ − skv̇ − c0 I_0⁻¹ skv
        hddot_star = (I0_wd_ddot - one_c0_I0_inv.dot(h_tilde_dot) - c1_P.dot(h_tilde) - skv_dot
                      - c0_I0_inv.dot(skv)) + h_j_ddot
        if p.mapping == "exact":
            # ^{G[I]}ḧ* = R(ḧ* + 2 S(ω) ḣ_B + S(ω̇) h_B + S(ω)² h_B), ω̇ = I_0⁻¹ ḣ'
            hddot_I = R.dot(hddot_star + (2 * S_w).dot(hdot_B) + skew(I0_inv.dot(hdot_p)).dot(h_B)
                            + S_w.dot(S_w).dot(h_B))
        else:
            hddot_I = R.dot(hddot_star)  # Remark after (20)
        # (20) σ̄, B̄
        sigma_bar = np.empty(6)
        sigma_bar[:3] = (mt.sigma + lam_bias + gam_bias)[:3]
        sigma_bar[3:] = (lam_bias + k.Lambda_b @ mt.v_B)[3:] - hddot_I
        # B̄ = B̄' N with B̄' = [[1 0](Λ_s + K̃ J_h^s); [0 1] Λ_s]
        B_pre = np.empty((6, self.model.n))
        B_pre[:3] = mt.B[:3]
        B_pre[3:] = Lambda_s[3:]
        M_task = np.empty((6, m + self.model.n))
        M_task[:, :m] = k.A
        M_task[:, m:] = B_pre.dot(N)
        return TaskTerms(k.A, N, u2_bias, B_pre, M_task, sigma_bar, hddot_I, h_B, hp_B, hdot_B, RtAT, h_j_dot,
                          h_j_ddot, omega, I0_inv, I0_wd_dot, I0_wd_ddot, h_tilde, h_tilde_dot, skv, skv_dot, E,
                          hddot_star, ref.d_omega_d)

    def _inertia_terms(self, I0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """I_0⁻¹, c0 I_0⁻¹, 1 + c0 I_0⁻¹ and c1 I_0⁻¹ of (18a), (21)–(23) [1/(kg m²)]: functions of
        I_0 only, kept while I_0 keeps its value (frozen between re-freezes)."""
        key = (I0.dtype.char, I0.shape, I0.tobytes())
        if key != self._inertia_key:
            I0_inv = _inv(I0)
            c0_I0_inv = self.params.c0 * I0_inv
            self._inertia_key = key
            self._inertia_cache = (I0_inv, c0_I0_inv, _EYE3 + c0_I0_inv, self.params.c1 * I0_inv)
        assert self._inertia_cache is not None  # set with _inertia_key
        return self._inertia_cache

    # --- (7): the QP --------------------------------------------------------------------------------
    def _qp_cost(self, M: np.ndarray, c: np.ndarray, H_x2: np.ndarray,
                 g_x2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(7) λ_m|c + M x|² + x1ᵀ W x1 + (the joint terms in x2) as ½ xᵀH x + gᵀx (+ const), x = (u1, x2):
        H = 2λ_m MᵀM + blkdiag(2W, H_x2), g = 2λ_m Mᵀc + (0, g_x2). The one place the cost is assembled."""
        m = self.model.m
        MT = self._two_lambda_m * M.T
        H = MT.dot(M)
        H[:m, :m] += self._two_W
        H[m:, m:] += H_x2
        g = MT.dot(c)
        g[m:] += g_x2
        return H, g

    def _qp_momentum(self, M: np.ndarray, mt: MomentumTask, lower: np.ndarray, upper: np.ndarray) -> _QPData:
        """(7) for the momentum-based controller: x = (u1, u2), the task σ + A u1 + B u2 of (5);
        joint terms (λ_p + λ_s)|u2|² − 2λ_p pᵀu2; M = mt.M = [A B]."""
        H, g = self._qp_cost(M, mt.sigma, self._H_joints, self._g_posture * mt.p_post)
        return H, g, self._C, lower, upper, _split_u1_u2(self.model.m)

    def _qp_task_u2(self, tt: TaskTerms, mt: MomentumTask, lower: np.ndarray, upper: np.ndarray,
                    Jbar: np.ndarray) -> _QPData:
        """(7) over (u1, u2): σ̄ + A u1 + B̄ u3 = σ̄ − B̄' u2_bias + A u1 + B̄' u2 for u2 = u2_bias + N u3,
        with (16) as the equality rows J̄_ω^s u2 = J̄_ω^s u2_bias; joint terms as the momentum-based QP's."""
        m, nx = self.model.m, self.model.m + self.model.n
        M2 = np.empty((6, nx))
        M2[:, :m] = tt.A
        M2[:, m:] = tt.B_pre
        H, g = self._qp_cost(M2, tt.sigma_bar - tt.B_pre.dot(tt.u2_bias), self._H_joints, self._g_posture * mt.p_post)
        C = self._C.copy()
        C[nx:, m:] = Jbar
        e16 = Jbar.dot(tt.u2_bias)
        return H, g, C, np.concatenate((lower, e16)), np.concatenate((upper, e16)), _split_u1_u2(m)

    def _qp_task_u3(self, tt: TaskTerms, mt: MomentumTask, lower: np.ndarray, upper: np.ndarray,
                    Jbar: np.ndarray) -> _QPData:
        """(7) over (u1, u3) as printed, with u2 = u2_bias + N u3 in the postural and regularisation
        terms: (λ_p + λ_s)|u2_bias + N u3|² − 2λ_p pᵀN u3, plus a tiny min-norm term on u3."""
        m, N, u2_bias = self.model.m, tt.N, tt.u2_bias
        H_x2 = (self._two_lambda_ps * N.T).dot(N) + self._H_u3_min_norm
        g_x2 = (2.0 * N.T).dot(self._lambda_ps * u2_bias - self.params.lambda_p * mt.p_post)
        H, g = self._qp_cost(tt.M_task, tt.sigma_bar, H_x2, g_x2)
        C = self._C.copy()
        C[m:, m:] = N
        l = np.concatenate((lower[:m], lower[m:] - u2_bias))
        u = np.concatenate((upper[:m], upper[m:] - u2_bias))
        return H, g, C, l, u, lambda x: (x[:m], u2_bias + N.dot(x[m:]))

    # --- the applied input ---------------------------------------------------------------------
    def _apply(self, res: QPResult, to_u: _ToU, state: ControllerState, lower: np.ndarray,
               upper: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        """(u1, u2) applied, stacked — the QP's solution, or on a failure the safe input (the previous
        input) — clipped to the bounds (7b); the QP's own solution and tolerance (NaN on a failure); the status."""
        m, n = self.model.m, self.model.n
        if res.ok:
            assert res.x is not None and res.row_tol is not None  # a solved QPResult carries both
            u1_qp, u2_qp = to_u(res.x)
            # box rows: in u1 [N/s] and u2 [rad/s] (u3 form: the rows N u3 of u2 − u2_bias)
            u1_qp_tol, u2_qp_tol = res.row_tol[:m], res.row_tol[m:m + n]
            u, status = np.concatenate((u1_qp, u2_qp)), QP_OK
        else:
            # safe input: the previous (u1, u2) clipped to this step's bounds
            nan = self._nan
            u1_qp, u2_qp, u1_qp_tol, u2_qp_tol = nan[m].copy(), nan[n].copy(), nan[m].copy(), nan[n].copy()
            u, status = state.u_prev, QP_FAILED
        # the applied input never leaves the bounds (the QP's own solution is reported before this clip)
        return _clip(u, lower, upper), u1_qp, u2_qp, u1_qp_tol, u2_qp_tol, status


def _split_u1_u2(m: int) -> _ToU:
    """x = (u1, u2) -> (u1, u2)."""
    return lambda x: (x[:m], x[m:])
