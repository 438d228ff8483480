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

from dataclasses import dataclass, replace

import numpy as np

from .frames import skew, skew_part, vee
from .model import Kinematics, RobotModel
from .params import ControllerParams
from .qp import DenseQP

QP_OK, QP_FAILED = 0, 1
#: |dual| above this (relative to max|g|) marks a QP bound as active
ACTIVE_DUAL_TOL = 1e-7


@dataclass(frozen=True)
class Measurement:
    """What the controller reads (paper convention, SI): I_p_B [m], I_R_B, I_v_B [m/s],
    I_omega_B [rad/s] (inertial axes), s [rad], ds [rad/s] (CONTROLLED order), T [N]."""

    I_p_B: np.ndarray
    I_R_B: np.ndarray
    I_v_B: np.ndarray
    I_omega_B: np.ndarray
    s: np.ndarray
    ds: np.ndarray
    T: np.ndarray

    @property
    def nu(self) -> np.ndarray:
        return np.concatenate([self.I_v_B, self.I_omega_B, self.ds])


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


@dataclass(frozen=True)
class RefPoint:
    """The reference at one instant (see controller/references.py): CoM position, velocity,
    acceleration, jerk (I) and R_d with ω_d, ω̇_d, ω̈_d in the desired body frame; optionally a
    time-varying postural reference s_r (else the constant ControllerParams.s_r)."""

    I_p_G: np.ndarray
    I_v_G: np.ndarray
    I_a_G: np.ndarray
    I_j_G: np.ndarray
    I_R_d: np.ndarray
    omega_d: np.ndarray
    omega_d_dot: np.ndarray
    omega_d_ddot: np.ndarray
    s_r: np.ndarray | None = None  # postural reference (6) [rad] at this instant; None: ControllerParams.s_r
    #: time derivatives of a time-varying s_r [rad/s, rad/s², rad/s³] (None: s_r is constant). The
    #: task-based law then lets the joints carry the angular momentum of the scheduled posture motion.
    s_r_dot: np.ndarray | None = None
    s_r_ddot: np.ndarray | None = None
    s_r_dddot: np.ndarray | None = None


@dataclass(frozen=True)
class Diagnostics:
    """Per-step evidence. Units SI; NaN where a quantity does not apply to the controller kind.

    qp_status (0 ok, 1 failed -> safe input), qp_status_text, qp_iterations, qp_solve_time_s;
    residual: |σ̄ + A u1 + B̄ u3| (task) or |σ + A u1 + B u2| (momentum) at the applied input;
    sv_A_B: singular values of [A B̄] (or [A B]), descending; sv_Jw: of J̄_ω^s (3);
    V, V1, V2, V3, Vdot (eq. 22 with measured ω̃), Vdot_closed (eq. 23), h_tilde_w, h_tilde_w_dot,
    skv (3 each, G[B]); eq15_residual |^{G[B]}h_ω − I_0 ^Bω_B|; G_B_h_w [kg m²/s], G_B_h_w_dot [N m]:
    ^{G[B]}h_ω and its rate Rᵀ[0 1]A T − S(ω)h_ω (the inputs of Lemma 1's errors); G_B_I0 (3,3)
    [kg m²]: the I_0 of this step (frozen, or re-frozen: ControllerParams.I0_refreeze); inertia_drift |^{G[B]}I − I_0|_F;
    Vm (momentum-based Lyapunov function); u_bounds_active: some bound of (7b) has a nonzero OSQP dual (it changes the optimum);
    com_error: I_p_G − I_p_G^d [m].
    """

    qp_status: int
    qp_status_text: str
    qp_iterations: int
    qp_solve_time_s: float
    residual: float
    sv_A_B: np.ndarray
    sv_Jw: np.ndarray
    V: float
    V1: float
    V2: float
    V3: float
    Vdot: float
    Vdot_closed: float
    h_tilde_w: np.ndarray
    h_tilde_w_dot: np.ndarray
    skv: np.ndarray
    eq15_residual: float
    G_B_h_w: np.ndarray
    G_B_h_w_dot: np.ndarray
    G_B_I0: np.ndarray
    inertia_drift: float
    Vm: float
    u_bounds_active: bool
    com_error: np.ndarray


def damped_pinv(J: np.ndarray, eps: float) -> np.ndarray:
    """J†: Moore–Penrose pseudo-inverse (eps = 0) or Jᵀ(JJᵀ + eps² 1)⁻¹, for a wide J."""
    return pinv_and_singular_values(J, eps)[0]


def pinv_and_singular_values(J: np.ndarray, eps: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(J†, singular values of J descending) for a wide J (rows <= columns) from the symmetric
    eigen-decomposition JJᵀ = V Λ Vᵀ: σ = √λ and J† = Jᵀ V diag(1/λ) Vᵀ over the λ above
    numpy.linalg.pinv's cut-off (rcond = 1e-15 of σ_max, i.e. λ > 1e-30 λ_max) — the Moore–Penrose
    inverse for any rank; with eps > 0 the damped Jᵀ(JJᵀ + eps² 1)⁻¹. One 3x3 eigh instead of
    the SVD of a 3x25 matrix."""
    lam, V = np.linalg.eigh(J @ J.T)
    lam = np.maximum(lam, 0.0)
    sv = np.sqrt(lam[::-1])
    if eps > 0.0:
        inv = 1.0 / (lam + eps**2)
    else:
        keep = lam > 1e-30 * max(float(lam[-1]), 0.0)
        inv = np.where(keep, 1.0 / np.where(keep, lam, 1.0), 0.0)
    return J.T @ ((V * inv) @ V.T), sv


def singular_values_wide(M: np.ndarray) -> np.ndarray:
    """Singular values of a wide M, descending, from the eigenvalues of MMᵀ (relative accuracy
    ~1e-16·(σ_1/σ_i)²: ample for the rank checks, whose σ_6/σ_1 stays above 1e-2)."""
    lam = np.linalg.eigvalsh(M @ M.T)
    return np.sqrt(np.maximum(lam[::-1], 0.0))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for 3-vectors (numpy.cross costs ~40 µs a call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@dataclass(frozen=True)
class AttitudeError:
    """Lemma 1's error quantities in G[B] (body axes): h̃_ω = ^{G[B]}h_ω − I_0 ω_d [kg m²/s],
    its rate h̃̇_ω [N m], skv = (skew(R_dᵀR))^∨ (18b) and its rate skv̇ [1/s]; E = R_dᵀ R."""

    h_tilde: np.ndarray
    h_tilde_dot: np.ndarray
    skv: np.ndarray
    skv_dot: np.ndarray
    E: np.ndarray


def attitude_error(I_R_B: np.ndarray, I_R_d: np.ndarray, B_omega_B: np.ndarray, d_omega_d: np.ndarray,
                   d_omega_d_dot: np.ndarray, G_B_h_w: np.ndarray, G_B_h_w_dot: np.ndarray,
                   G_B_I0: np.ndarray) -> AttitudeError:
    """h̃_ω, h̃̇_ω, skv, skv̇ from the attitude, ω, ω_d and the angular momentum and its rate (G[B])."""
    # (17a)-(17b) desired momentum ^{G[B]}h^d_ω = I_0 ω_d and its rate
    ht = G_B_h_w - G_B_I0 @ d_omega_d
    ht_dot = G_B_h_w_dot - G_B_I0 @ d_omega_d_dot
    E = I_R_d.T @ I_R_B
    # (18b) skv = (skew(R_dᵀ R))^∨, Ė = E S(ω) − S(ω_d) E
    skv = vee(skew_part(E))
    skv_dot = vee(skew_part(E @ skew(B_omega_B) - skew(d_omega_d) @ E))
    return AttitudeError(ht, ht_dot, skv, skv_dot, E)


def lemma1_law(err: AttitudeError, G_B_I0: np.ndarray, c0: float, c1: float, d_omega_d_ddot: np.ndarray,
               P1: np.ndarray | None = None) -> np.ndarray:
    """(18a) ^{G[B]}ḧ*_ω = ḧ^d − (1 + c0 I_0⁻¹) h̃̇ − c1 P h̃ − skv̇ − c0 I_0⁻¹ skv   [N m/s].

    P = ``P1`` if given (^{G[B]}I⁻¹ as printed in the paper), else I_0⁻¹ (what the proof needs).
    """
    I0_inv = np.linalg.inv(G_B_I0)
    P = I0_inv if P1 is None else P1
    hd_ddot = G_B_I0 @ d_omega_d_ddot
    # (18a)
    return hd_ddot - (np.eye(3) + c0 * I0_inv) @ err.h_tilde_dot - c1 * P @ err.h_tilde - err.skv_dot \
        - c0 * I0_inv @ err.skv


@dataclass(frozen=True)
class Lyapunov:
    """Lemma 1's V (21) = V1 + V2 + V3 and V̇: ``Vdot`` from (22) with the given ω̃ and h̃̈,
    ``Vdot_closed`` the closed form (23). Units: V [kg² m⁴/s²·(1/kg m²)] — consistent, not SI-named."""

    V: float
    V1: float
    V2: float
    V3: float
    Vdot: float
    Vdot_closed: float


def lyapunov(err: AttitudeError, G_B_I0: np.ndarray, c0: float, c1: float, omega_tilde: np.ndarray,
             h_tilde_ddot: np.ndarray) -> Lyapunov:
    """(21) V = ½(c0+c1) tr(1 − R_dᵀR) + ½(c0+c1) h̃ᵀI_0⁻¹h̃ + ½|h̃̇ + skv + h̃|²;
    (22) V̇ along the given ω̃ = ω − ω_d (body) and h̃̈; (23) V̇ = −c1 h̃ᵀI_0⁻¹h̃ − c0 aᵀI_0⁻¹a, a = h̃̇ + skv."""
    I0_inv = np.linalg.inv(G_B_I0)
    a, b = err.h_tilde_dot + err.skv, err.h_tilde
    c01 = c0 + c1
    # (21)
    V1 = 0.5 * c01 * float(np.trace(np.eye(3) - err.E))
    V2 = 0.5 * c01 * float(b @ I0_inv @ b)
    V3 = 0.5 * float((a + b) @ (a + b))
    # (22) d/dt tr(1 − E) = 2 ω̃ᵀ skv
    Vdot = c01 * float(omega_tilde @ err.skv) + c01 * float(b @ I0_inv @ err.h_tilde_dot) \
        + float((a + b) @ (h_tilde_ddot + err.h_tilde_dot + err.skv_dot))
    # (23)
    Vdot_closed = -c1 * float(b @ I0_inv @ b) - c0 * float(a @ I0_inv @ a)
    return Lyapunov(V1 + V2 + V3, V1, V2, V3, Vdot, Vdot_closed)


class FlightController:
    """One controller instance: model, parameters and the OSQP problem (set up once)."""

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

    #: time step of the central differences of h_j(t) = J̄_ω^s(s_r(t)) ṡ_r(t) along s_r's Taylor curve [s]
    POSTURE_FF_STEP = 1e-3

    def posture_momentum(self, ref: RefPoint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """h_j = J̄_ω^s(s_r) ṡ_r [kg m²/s] (G[B]) and its first two time derivatives: the angular
        momentum, relative to the base, that the joints carry when the posture follows s_r(t).
        Zero for a constant s_r (ref.s_r_dot None) or params.posture_momentum_ff False."""
        z = np.zeros(3)
        if not self.params.posture_momentum_ff or ref.s_r_dot is None or ref.s_r is None:
            return z, z, z
        d1, d2, d3 = (np.zeros(self.model.n) if d is None else np.asarray(d, dtype=float)
                      for d in (ref.s_r_dot, ref.s_r_ddot, ref.s_r_dddot))
        if not (np.any(d1) or np.any(d2) or np.any(d3)):
            return z, z, z
        e = self.POSTURE_FF_STEP

        def H(tau):  # J̄(c(τ)) ċ(τ), c = s_r + τ ṡ_r + τ²/2 s̈_r + τ³/6 s⃛_r; J̄ in G[B] depends on s only
            c = ref.s_r + tau * d1 + 0.5 * tau**2 * d2 + tau**3 / 6.0 * d3
            Jb = self.model.evaluate(np.zeros(3), np.eye(3), c).J_h[3:, 6:]
            return Jb @ (d1 + tau * d2 + 0.5 * tau**2 * d3)

        hm, h0, hp = H(-e), H(0.0), H(e)
        return h0, (hp - hm) / (2 * e), (hp - 2 * h0 + hm) / e**2

    def initial_state(self) -> ControllerState:
        return ControllerState(I_lin=np.zeros(3), G_B_I0=None, u_prev=np.zeros(self.model.m + self.model.n))

    # -------------------------------------------------------------------------------------
    def _check(self, meas: Measurement) -> None:
        n, m = self.model.n, self.model.m
        for name, size in (("I_p_B", 3), ("I_v_B", 3), ("I_omega_B", 3), ("s", n), ("ds", n), ("T", m)):
            v = np.asarray(getattr(meas, name), dtype=float)
            if v.shape != (size,):
                raise ValueError(f"controller measurement '{name}': shape {v.shape}; expected ({size},)")
            if not np.all(np.isfinite(v)):
                i = int(np.flatnonzero(~np.isfinite(v))[0])
                raise ValueError(f"controller measurement '{name}': element {i} = {float(v[i])!r}; expected finite")
        R = np.asarray(meas.I_R_B, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)) or np.abs(R.T @ R - np.eye(3)).max() > 1e-6:
            raise ValueError("controller measurement 'I_R_B': expected a finite 3x3 rotation matrix")

    def _bounds(self, meas: Measurement) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(7b) bounds; thrust-rate bounds shrink so T + u1 Δt stays in [T_min, T_max] and
        joint-velocity bounds so s + u2 Δt stays inside the joint limits (minus a margin)."""
        p, dt = self.params, self.params.period
        lb1 = np.clip((self.T_min - meas.T) / dt, -p.u1_max, 0.0)
        ub1 = np.clip((self.T_max - meas.T) / dt, 0.0, p.u1_max)
        lo = self.model.s_lower + p.joint_limit_margin
        hi = self.model.s_upper - p.joint_limit_margin
        lb2 = np.clip((lo - meas.s) / dt, -p.u2_max, 0.0)
        ub2 = np.clip((hi - meas.s) / dt, 0.0, p.u2_max)
        return lb1, ub1, lb2, ub2

    def step(self, state: ControllerState, meas: Measurement, ref: RefPoint) -> tuple[np.ndarray, np.ndarray, ControllerState, Diagnostics]:
        """One control step: (u1 [N/s], u2 [rad/s], next state, diagnostics)."""
        self._check(meas)
        p, model = self.params, self.model
        n, m = model.n, model.m
        R = np.asarray(meas.I_R_B, dtype=float)
        nu = meas.nu
        T = np.asarray(meas.T, dtype=float)
        k = model.evaluate(meas.I_p_B, R, meas.s, nu, T)
        if state.G_B_I0 is None:
            state = replace(state, G_B_I0=k.G_B_Ilock)  # (15) ^{G[B]}I_0 = ^{G[B]}I(t = 0)
        elif p.I0_refreeze and p.kind == "task-based" and not (np.any(ref.omega_d) or np.any(ref.omega_d_dot) or np.any(ref.omega_d_ddot)):
            # desired attitude at rest: (15) holds with any I_0 when ω = 0, so I_0 follows ^{G[B]}I
            state = replace(state, G_B_I0=k.G_B_Ilock)
        mass, Kt = model.mass, self._K_tilde
        v_B = nu[:6]
        # desired momentum: linear from the CoM reference; angular zero (momentum-based)
        h_d = np.concatenate([mass * ref.I_v_G, np.zeros(3)])
        h_d_dot = np.concatenate([mass * ref.I_a_G, np.zeros(3)])
        h_d_ddot = np.concatenate([mass * ref.I_j_G, np.zeros(3)])
        h = k.G_I_h
        h_t = h - h_d
        # (2) ḣ = A T − m g e3 (no accelerations needed)
        h_t_dot = k.A @ T - model.gravity_wrench() - h_d_dot
        I_full = np.concatenate([state.I_lin, np.zeros(3)])
        if p.kind == "momentum-based":
            # (10) I_ω = ^{G[I]}I skew(I_R_B R_dᵀ)^∨
            I_full[3:] = k.G_I_Ilock @ vee(skew_part(R @ ref.I_R_d.T))
        # (5) σ = (Λ_b + K̃ J_h^B) v_B + (K_D + 1) h̃̇ + K_P I − ḧ_d − K̃ h_d,  B = Λ_s + K̃ J_h^s
        sigma = (k.Lambda_b + Kt @ k.J_h_B) @ v_B + (p.K_D + np.eye(6)) @ h_t_dot + p.K_P @ I_full - h_d_ddot - Kt @ h_d
        B = k.Lambda_s + Kt @ k.J_h_s
        s_r = self.s_r if ref.s_r is None else ref.s_r
        p_post = -p.K_P_postural * (meas.s - s_r)  # (6)
        lb1, ub1, lb2, ub2 = self._bounds(meas)
        Jbar = k.Jbar_w_s
        Jpinv, sv_Jw = pinv_and_singular_values(Jbar, p.pinv_damping)
        lyap = dict(V=np.nan, V1=np.nan, V2=np.nan, V3=np.nan, Vdot=np.nan, Vdot_closed=np.nan,
                    h_tilde_w=np.full(3, np.nan), h_tilde_w_dot=np.full(3, np.nan), skv=np.full(3, np.nan),
                    eq15_residual=np.nan, G_B_h_w=np.full(3, np.nan), G_B_h_w_dot=np.full(3, np.nan))
        omega = R.T @ meas.I_omega_B
        I0 = state.G_B_I0
        drift = float(np.linalg.norm(k.G_B_Ilock - I0))

        if p.kind == "momentum-based":
            M_task = np.hstack([k.A, B])  # rows of σ + [A B] x
            c_task = sigma
            # cost: λ_m|σ + A u1 + B u2|² + λ_p|u2 − p|² + λ_s|u2|² + u1ᵀ W u1   (7)
            H = 2.0 * p.lambda_m * M_task.T @ M_task
            H[:m, :m] += 2.0 * p.W
            H[m:, m:] += 2.0 * (p.lambda_p + p.lambda_s) * np.eye(n)
            g = 2.0 * p.lambda_m * M_task.T @ c_task
            g[m:] += -2.0 * p.lambda_p * p_post
            C = np.eye(m + n)
            l, u = np.concatenate([lb1, lb2]), np.concatenate([ub1, ub2])
            to_u = lambda x: (x[:m], x[m:])  # noqa: E731
        else:
            N = np.eye(n) - Jpinv @ Jbar
            G_B_I = k.G_B_Ilock
            I0_inv = np.linalg.inv(I0)
            h_B = R.T @ h[3:]
            # joint momentum of the scheduled posture motion (0 for a constant s_r):
            # (15') ^{G[B]}h_ω = I_0 ^Bω_B + h_j(t); Lemma 1 is applied to h' = h_B − h_j
            h_j, h_j_dot, h_j_ddot = self.posture_momentum(ref)
            hp_B = h_B - h_j
            omega_16 = I0_inv @ hp_B if p.eq16_omega == "momentum" else omega
            # (16') u2 = J̄† ((I_0 − ^{G[B]}I) ^Bω_B + h_j) + N u3
            u2_bias = Jpinv @ ((I0 - G_B_I) @ omega_16 + h_j)
            lam_bias = k.Lambda_s @ u2_bias
            gam_bias = Kt @ k.J_h_s @ u2_bias
            # Lemma 1 quantities in G[B]
            hdot_B = R.T @ (k.A[3:] @ T) - _cross(omega, h_B)  # ^{G[B]}ḣ_ω (no accelerations)
            err = attitude_error(R, ref.I_R_d, omega, ref.omega_d, ref.omega_d_dot, hp_B, hdot_B - h_j_dot, I0)
            P1 = None if p.c1_inertia == "I0" else np.linalg.inv(G_B_I)
            # (18a) for h', plus the feedforward ḧ_j
            hddot_star = lemma1_law(err, I0, p.c0, p.c1, ref.omega_d_ddot, P1) + h_j_ddot
            if p.mapping == "exact":
                omega_dot = I0_inv @ (hdot_B - h_j_dot)
                W_ = skew(omega)
                hddot_I = R @ (hddot_star + 2 * W_ @ hdot_B + skew(omega_dot) @ h_B + W_ @ W_ @ h_B)
            else:
                hddot_I = R @ hddot_star  # Remark after (20)
            # (20) σ̄, B̄
            sigma_bar = np.concatenate([
                (sigma + lam_bias + gam_bias)[:3],
                (lam_bias + k.Lambda_b @ v_B)[3:] - hddot_I,
            ])
            # B̄ = B̄' N with B̄' = [[1 0](Λ_s + K̃ J_h^s); [0 1] Λ_s]
            B_pre = np.vstack([(k.Lambda_s + Kt @ k.J_h_s)[:3], k.Lambda_s[3:]])
            B_bar = B_pre @ N
            M_task = np.hstack([k.A, B_bar])
            c_task = sigma_bar
            if self._u2_form:
                # (7) over (u1, u2): σ̄ + A u1 + B̄ u3 = σ̄ − B̄' u2_bias + A u1 + B̄' u2 for u2 = u2_bias + N u3
                M2 = np.hstack([k.A, B_pre])
                c2 = sigma_bar - B_pre @ u2_bias
                H = 2.0 * p.lambda_m * M2.T @ M2
                H[:m, :m] += 2.0 * p.W
                H[m:, m:] += 2.0 * (p.lambda_p + p.lambda_s) * np.eye(n)
                g = 2.0 * p.lambda_m * M2.T @ c2
                g[m:] += -2.0 * p.lambda_p * p_post
                C = np.zeros((m + n + 3, m + n))
                C[:m + n, :m + n] = np.eye(m + n)
                C[m + n:, m:] = Jbar
                e16 = Jbar @ u2_bias
                l = np.concatenate([lb1, lb2, e16])
                u = np.concatenate([ub1, ub2, e16])
                to_u = lambda x: (x[:m], x[m:])  # noqa: E731
            else:
                # (7) over (u1, u3), with u2 = u2_bias + N u3 in the postural and regularisation terms
                H = 2.0 * p.lambda_m * M_task.T @ M_task
                H[:m, :m] += 2.0 * p.W
                H[m:, m:] += 2.0 * (p.lambda_p + p.lambda_s) * N.T @ N + 2e-8 * np.eye(n)  # tiny: min-norm u3
                g = 2.0 * p.lambda_m * M_task.T @ c_task
                g[m:] += 2.0 * N.T @ ((p.lambda_p + p.lambda_s) * u2_bias - p.lambda_p * p_post)
                C = np.zeros((m + n, m + n))
                C[:m, :m] = np.eye(m)
                C[m:, m:] = N
                l = np.concatenate([lb1, lb2 - u2_bias])
                u = np.concatenate([ub1, ub2 - u2_bias])
                to_u = lambda x: (x[:m], u2_bias + N @ x[m:])  # noqa: E731
            # Lemma 1's V (21) and V̇ (22)/(23); h̃̈ = commanded (17c)
            ly = lyapunov(err, I0, p.c0, p.c1, omega - ref.omega_d, hddot_star - h_j_ddot - I0 @ ref.omega_d_ddot)
            lyap = dict(V=ly.V, V1=ly.V1, V2=ly.V2, V3=ly.V3, Vdot=ly.Vdot, Vdot_closed=ly.Vdot_closed,
                        h_tilde_w=err.h_tilde, h_tilde_w_dot=err.h_tilde_dot, skv=err.skv,
                        eq15_residual=float(np.linalg.norm(hp_B - I0 @ omega)), G_B_h_w=h_B, G_B_h_w_dot=hdot_B)

        res = self.qp.solve(H, g, C, l, u, state.qp_x, state.qp_y, state.qp_rho)
        if res.ok:
            x = res.x
            u1, u2 = to_u(x)
            qp_status = QP_OK
        else:
            # safe input: the previous (u1, u2) clipped to this step's bounds
            u1 = np.clip(state.u_prev[:m], lb1, ub1)
            u2 = np.clip(state.u_prev[m:], lb2, ub2)
            x = None
            qp_status = QP_FAILED
        u1 = np.clip(u1, lb1, ub1)
        u2 = np.clip(u2, lb2, ub2)
        if p.kind == "momentum-based":
            residual = float(np.linalg.norm(sigma + k.A @ u1 + B @ u2))
        else:
            # (20) at the applied input: B̄ u3 = B̄' N u3 = B̄' (u2 − u2_bias) for u2 in u2_bias + range(N)
            residual = float(np.linalg.norm(sigma_bar + k.A @ u1 + B_pre @ (N @ (u2 - u2_bias))))
        sv_AB = singular_values_wide(M_task)
        # a bound is active when its OSQP dual is nonzero (the constraint changes the optimum);
        # on a QP failure the safe input is reported as bound-limited
        active = True if res.y is None else \
            bool(np.any(np.abs(res.y[:m + n]) > ACTIVE_DUAL_TOL * (1.0 + np.abs(g).max())))  # box rows only
        # Momentum-based Lyapunov function V_m = ½ Iᵀ K_P I + ½|h̃|² + ½ ξ̃ᵀ K_O ξ̃, ξ̃ = h̃̇ + K_D h̃ + K_P I
        xi = h_t_dot + p.K_D @ h_t + p.K_P @ I_full
        Vm = 0.5 * float(I_full @ p.K_P @ I_full + h_t @ h_t + xi @ p.K_O @ xi)
        diag = Diagnostics(
            qp_status=qp_status, qp_status_text=res.status, qp_iterations=res.iterations,
            qp_solve_time_s=res.solve_time_s, residual=residual, sv_A_B=sv_AB, sv_Jw=sv_Jw,
            inertia_drift=drift, Vm=Vm, u_bounds_active=active, G_B_I0=I0,
            com_error=k.I_p_G - ref.I_p_G, **lyap,
        )
        # (4a)/(19a) İ_l = h̃_l, explicit Euler at the control rate
        new_state = ControllerState(I_lin=state.I_lin + p.period * h_t[:3], G_B_I0=state.G_B_I0,
                                    u_prev=np.concatenate([u1, u2]), steps=state.steps + 1,
                                    qp_x=res.x if res.ok else state.qp_x, qp_y=res.y if res.ok else state.qp_y,
                                    qp_rho=res.rho if res.ok else state.qp_rho)
        return u1, u2, new_state, diag
