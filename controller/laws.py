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

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .frames import skew
from .model import Kinematics, RobotModel
from .params import ControllerParams
from .qp import DenseQP, QPResult, _all, _or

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
    [kg m²]: the I_0 of this step (frozen, or re-frozen: ControllerParams.I0_refreeze); G_B_I (3,3) [kg m²]: the
    locked inertia ^{G[B]}I(s) of this step; inertia_drift |^{G[B]}I − I_0|_F;
    Vm (momentum-based Lyapunov function); u_bounds_active: some bound of (7b) has a nonzero OSQP dual (it
    changes the optimum);
    com_error: I_p_G − I_p_G^d [m];
    u1_qp [N/s], u2_qp [rad/s]: the QP's solution (7) before the final clip to the bounds (NaN when the
    QP failed and the safe input was applied); u1_qp_tol (m) [N/s], u2_qp_tol (n) [rad/s]: how far
    OSQP's termination criterion lets that solution lie outside its box bounds
    (:attr:`controller.qp.QPResult.row_tol`; NaN on failure); residual_w: the angular rows of the residual —
    |[0 1](σ̄ + A u1 + B̄ u3)| (task, the ^{G[I]}ḧ_ω error of (19d) [N m/s]) or |[0 1](σ + A u1 + B u2)|
    (momentum) — at the applied input;
    residual_w_held [N m/s] (task-based): the same angular error for the PREVIOUS step's applied input
    against this step's target — what the held command leaves at the end of its hold (NaN at the
    first step); hddot_star (3) [N m/s]: Lemma 1's command (18a), G[B] (for h' = ^{G[B]}h_ω − h_j, see
    posture_momentum);
    V_plus, V3_plus, Vdot_closed_plus, eq15_residual_plus: V (21), V3, V̇ (23) and the (15) residual just
    after this step's joint-velocity change (base rate ω⁺ from (14) with the applied u2: the momentum is
    continuous, ω and so h̃̇ jump at a control instant); V, V3, ... above are the values before it.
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
    G_B_I: np.ndarray
    inertia_drift: float
    Vm: float
    u_bounds_active: bool
    com_error: np.ndarray
    u1_qp: np.ndarray
    u2_qp: np.ndarray
    u1_qp_tol: np.ndarray
    u2_qp_tol: np.ndarray
    residual_w: float
    residual_w_held: float
    hddot_star: np.ndarray
    V_plus: float
    V3_plus: float
    Vdot_closed_plus: float
    eq15_residual_plus: float


# --- reductions as ndarray.max/sum run them (the ufunc's reduce over every axis), without the
# methods' Python wrappers (all/any: controller.qp's _all, _or)
def _max(x):
    return np.maximum.reduce(x, axis=None)


def _sum(x):
    return np.add.reduce(x, axis=None)


# --- numpy's LAPACK gufuncs without numpy.linalg's per-call wrapper (argument checks, error-state
# context): the same routines and results; a non-finite result (singular matrix, no convergence)
# is recomputed through numpy.linalg, which raises its usual LinAlgError.
try:
    from numpy.linalg import _umath_linalg as _lapack

    def _inv(a: np.ndarray) -> np.ndarray:
        r = _lapack.inv(a, signature="d->d")
        return r if _all(np.isfinite(r)) else np.linalg.inv(a)

    def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        r = _lapack.solve1(a, b, signature="dd->d")
        return r if _all(np.isfinite(r)) else np.linalg.solve(a, b)

    def _eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w, v = _lapack.eigh_lo(a, signature="d->dd")
        return (w, v) if _all(np.isfinite(w)) else tuple(np.linalg.eigh(a))

    def _eigvalsh(a: np.ndarray) -> np.ndarray:
        w = _lapack.eigvalsh_lo(a, signature="d->d")
        return w if _all(np.isfinite(w)) else np.linalg.eigvalsh(a)
except (ImportError, AttributeError):  # another numpy layout: the public functions
    _inv, _solve, _eigvalsh = np.linalg.inv, np.linalg.solve, np.linalg.eigvalsh

    def _eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return tuple(np.linalg.eigh(a))

# numpy.clip's ufunc (numpy.clip adds argument handling around it)
_clip = getattr(getattr(np, "_core", None), "umath", None)
_clip = getattr(_clip, "clip", None) or np.clip


def damped_pinv(J: np.ndarray, eps: float) -> np.ndarray:
    """J†: Moore–Penrose pseudo-inverse (eps = 0) or Jᵀ(JJᵀ + eps² 1)⁻¹, for a wide J."""
    return pinv_and_singular_values(J, eps)[0]


def pinv_and_singular_values(J: np.ndarray, eps: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(J†, singular values of J descending) for a wide J (rows <= columns) from the symmetric
    eigen-decomposition JJᵀ = V Λ Vᵀ: σ = √λ and J† = Jᵀ V diag(1/λ) Vᵀ over the λ above
    numpy.linalg.pinv's cut-off (rcond = 1e-15 of σ_max, i.e. λ > 1e-30 λ_max) — the Moore–Penrose
    inverse for any rank; with eps > 0 the damped Jᵀ(JJᵀ + eps² 1)⁻¹. One 3x3 eigh instead of
    the SVD of a 3x25 matrix."""
    lam, V = _eigh(J @ J.T)
    lam = np.maximum(lam, 0.0)
    sv = np.sqrt(lam[::-1])
    if eps > 0.0:
        inv = 1.0 / (lam + eps**2)
    else:
        cut = 1e-30 * max(float(lam[-1]), 0.0)
        inv = np.array([1.0 / x if x > cut else 0.0 for x in lam.tolist()])
    return J.T @ (V * inv).dot(V.T), sv


def singular_values_wide(M: np.ndarray) -> np.ndarray:
    """Singular values of a wide M, descending, from the eigenvalues of MMᵀ (relative accuracy
    ~1e-16·(σ_1/σ_i)²: ample for the rank checks, whose σ_6/σ_1 stays above 1e-2)."""
    lam = _eigvalsh(M @ M.T)
    return np.sqrt(np.maximum(lam[::-1], 0.0))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for 3-vectors (numpy.cross costs ~40 µs a call)."""
    a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else a
    b0, b1, b2 = b.tolist() if isinstance(b, np.ndarray) else b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _vee_skew(A: np.ndarray) -> np.ndarray:
    """(skew(A))^∨ = vee(skew_part(A)) of a 3x3 A, elementwise as frames.vee and frames.skew_part
    compute it (½ of the differences of ½(A − Aᵀ)), on Python floats."""
    (_, a01, a02), (a10, _, a12), (a20, a21, _) = A.tolist()
    return np.array([0.5 * (0.5 * (a21 - a12) - 0.5 * (a12 - a21)), 0.5 * (0.5 * (a02 - a20) - 0.5 * (a20 - a02)),
                     0.5 * (0.5 * (a10 - a01) - 0.5 * (a01 - a10))])


# Products: ndarray.dot where both matrix operands are stored in one block (C or F order; it makes
# the same BLAS call as matmul then, and costs a quarter of matmul's call overhead); matmul (@)
# where a matrix operand is a strided block of a larger array (Λ_b = Λ[:, :6], A[3:], ...), as
# before: ndarray.dot would copy the block first, and BLAS may round a product differently for
# another leading dimension.
def _contiguous(a) -> np.ndarray:
    """``a`` as a float array stored in one block (C or F order): the step multiplies with
    ndarray.dot, which equals matmul for such arrays (for a strided block the two can round
    differently); a strided input is copied."""
    a = np.asarray(a, dtype=float)
    return a if a.flags.c_contiguous or a.flags.f_contiguous else np.ascontiguousarray(a)


def _norm(x: np.ndarray) -> float:
    """|x|_2 (Frobenius for a matrix) exactly as numpy.linalg.norm computes it: √(x·x), x flattened."""
    x = x.ravel()
    return math.sqrt(x.dot(x))


_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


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
    skv = _vee_skew(E)
    skv_dot = _vee_skew(E.dot(skew(B_omega_B)) - skew(d_omega_d).dot(E))
    return AttitudeError(ht, ht_dot, skv, skv_dot, E)


def lemma1_law(err: AttitudeError, G_B_I0: np.ndarray, c0: float, c1: float, d_omega_d_ddot: np.ndarray,
               P1: np.ndarray | None = None, I0_inv: np.ndarray | None = None) -> np.ndarray:
    """(18a) ^{G[B]}ḧ*_ω = ḧ^d − (1 + c0 I_0⁻¹) h̃̇ − c1 P h̃ − skv̇ − c0 I_0⁻¹ skv   [N m/s].

    P = ``P1`` if given (^{G[B]}I⁻¹ as printed in the paper), else I_0⁻¹ (what the proof needs).
    ``I0_inv``: I_0⁻¹ if the caller has it (else computed here).
    """
    if I0_inv is None:
        I0_inv = np.linalg.inv(G_B_I0)
    P = I0_inv if P1 is None else P1
    hd_ddot = G_B_I0 @ d_omega_d_ddot
    c0_I0_inv = c0 * I0_inv
    # (18a)
    return hd_ddot - (_EYE3 + c0_I0_inv).dot(err.h_tilde_dot) - (c1 * P).dot(err.h_tilde) - err.skv_dot \
        - c0_I0_inv.dot(err.skv)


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
             h_tilde_ddot: np.ndarray, I0_inv: np.ndarray | None = None) -> Lyapunov:
    """(21) V = ½(c0+c1) tr(1 − R_dᵀR) + ½(c0+c1) h̃ᵀI_0⁻¹h̃ + ½|h̃̇ + skv + h̃|²;
    (22) V̇ along the given ω̃ = ω − ω_d (body) and h̃̈; (23) V̇ = −c1 h̃ᵀI_0⁻¹h̃ − c0 aᵀI_0⁻¹a, a = h̃̇ + skv.
    ``I0_inv``: I_0⁻¹ if the caller has it (else computed here)."""
    if I0_inv is None:
        I0_inv = np.linalg.inv(G_B_I0)
    a, b = err.h_tilde_dot + err.skv, err.h_tilde
    c01 = c0 + c1
    bI = b.dot(I0_inv)
    bIb = float(bI.dot(b))
    # (21); tr(1 − E) = ½|E − 1|_F² for a rotation E (no cancellation when E ≈ 1)
    dE = err.E - _EYE3
    V1 = 0.25 * c01 * float(_sum(dE * dE))
    V2 = 0.5 * c01 * bIb
    # (21) V3 and (23)
    V3, Vdot_closed = _V3_and_Vdot_closed(a, b, I0_inv, c0, c1, bIb)
    # (22) d/dt tr(1 − E) = 2 ω̃ᵀ skv
    Vdot = c01 * float(omega_tilde.dot(err.skv)) + c01 * float(bI.dot(err.h_tilde_dot)) \
        + float((a + b).dot(h_tilde_ddot + err.h_tilde_dot + err.skv_dot))
    return Lyapunov(V1 + V2 + V3, V1, V2, V3, Vdot, Vdot_closed)


def _V3_and_Vdot_closed(a: np.ndarray, b: np.ndarray, I0_inv: np.ndarray, c0: float, c1: float,
                        bIb: float | None = None) -> tuple[float, float]:
    """(21) V3 = ½|a + b|² and (23) V̇ = −c1 bᵀI_0⁻¹b − c0 aᵀI_0⁻¹a for a = h̃̇ + skv, b = h̃
    (``bIb``: bᵀI_0⁻¹b if known)."""
    if bIb is None:
        bIb = float(b.dot(I0_inv).dot(b))
    ab = a + b
    return 0.5 * float(ab.dot(ab)), -c1 * bIb - c0 * float(a.dot(I0_inv).dot(a))


def rigid_body_momentum(I_R_d: np.ndarray, G_B_I: np.ndarray, d_omega_d: np.ndarray, d_omega_d_dot: np.ndarray,
                        d_omega_d_ddot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Angular momentum about the CoM, inertial axes [kg m²/s], and its first two time derivatives, of a
    rigid body of body-frame inertia ``G_B_I`` [kg m²] whose attitude follows R_d(t) (Ṙ_d = R_d S(ω_d),
    ω_d in the desired body frame): h = R_d I ω_d, ḣ = R_d (S(ω_d) I ω_d + I ω̇_d),
    ḧ = R_d (S(ω_d) X + S(ω̇_d) I ω_d + S(ω_d) I ω̇_d + I ω̈_d) with X = S(ω_d) I ω_d + I ω̇_d (ours: the
    momentum-based baseline's angular feed-forward when R_d is not constant)."""
    Iw = G_B_I @ d_omega_d
    Iw_dot = G_B_I @ d_omega_d_dot
    X = _cross(d_omega_d, Iw) + Iw_dot
    X_dot = _cross(d_omega_d, X) + _cross(d_omega_d_dot, Iw) + _cross(d_omega_d, Iw_dot) + G_B_I @ d_omega_d_ddot
    return I_R_d @ Iw, I_R_d @ X, I_R_d @ X_dot


class FlightController:
    """One controller instance: model, parameters and the OSQP problem (set up once).

    :meth:`step` follows the paper: ``_momentum_task`` (the momentum error and σ, B of (5)),
    ``_task_based_terms`` (Lemma 1 and (15')–(20)), ``_qp_cost`` (the cost of (7), shared by the
    three QP forms ``_qp_momentum``, ``_qp_task_u2``, ``_qp_task_u3``), ``_apply`` (the applied
    input), ``_residuals`` and ``_lemma1_diagnostics`` / ``_lemma1_after_jump`` (the evidence).
    What the parameters fix is computed once, in ``_constants``."""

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
        self._nan = {k_: np.full(k_, np.nan) for k_ in {3, m, n}}
        self._inertia_key, self._inertia_cache = None, None  # see _inertia_terms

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

    # -------------------------------------------------------------------------------------
    def _check(self, meas: Measurement) -> np.ndarray | None:
        """Reject a malformed or non-finite measurement (ValueError naming it). Returns
        [I_v_B, I_omega_B, ds, I_p_B, s, T] concatenated when every vector is an array (ν is its head)."""
        n, m = self.model.n, self.model.m
        v, w, ds, p, s, T = meas.I_v_B, meas.I_omega_B, meas.ds, meas.I_p_B, meas.s, meas.T
        flat = None
        if (type(v) is np.ndarray and type(w) is np.ndarray and type(ds) is np.ndarray and type(p) is np.ndarray
                and type(s) is np.ndarray and type(T) is np.ndarray and v.shape == (3,) and w.shape == (3,)
                and p.shape == (3,) and ds.shape == (n,) and s.shape == (n,) and T.shape == (m,)):
            flat = np.concatenate((v, w, ds, p, s, T))
        if flat is None or not _all(np.isfinite(flat)):
            flat = None
            for name, size in (("I_p_B", 3), ("I_v_B", 3), ("I_omega_B", 3), ("s", n), ("ds", n), ("T", m)):
                x = np.asarray(getattr(meas, name), dtype=float)
                if x.shape != (size,):
                    raise ValueError(f"controller measurement '{name}': shape {x.shape}; expected ({size},)")
                if not np.all(np.isfinite(x)):
                    i = int(np.flatnonzero(~np.isfinite(x))[0])
                    raise ValueError(f"controller measurement '{name}': element {i} = {float(x[i])!r}; expected finite")
        R = _contiguous(meas.I_R_B)
        if R.shape != (3, 3) or not _all(np.isfinite(R)) or _max(np.abs(R.T.dot(R) - _EYE3)) > 1e-6:
            raise ValueError("controller measurement 'I_R_B': expected a finite 3x3 rotation matrix")
        return flat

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
        flat = self._check(meas)
        p, model = self.params, self.model
        m, n = model.m, model.n
        R = _contiguous(meas.I_R_B)
        nu = meas.nu if flat is None else flat[:6 + n]
        T = np.asarray(meas.T, dtype=float)
        k = model.evaluate(meas.I_p_B, R, meas.s, nu, T)
        G_B_I = k.G_B_Ilock
        if state.G_B_I0 is None:
            I0 = G_B_I  # (15) ^{G[B]}I_0 = ^{G[B]}I(t = 0)
        elif p.I0_refreeze and p.kind == "task-based" and not (
                _any(ref.omega_d) or _any(ref.omega_d_dot) or _any(ref.omega_d_ddot)):
            I0 = G_B_I  # desired attitude at rest: (15) holds with any I_0 when ω = 0, so I_0 follows ^{G[B]}I
        else:
            I0 = _contiguous(state.G_B_I0)
        mt = self._momentum_task(state, meas, ref, k, R, nu, T, I0)
        lower, upper = self._bounds(meas)
        Jbar = k.Jbar_w_s
        Jpinv, sv_Jw = pinv_and_singular_values(Jbar, p.pinv_damping)
        if p.kind == "momentum-based":
            tt, lyap = None, None
            M_task, c_task = mt.M, mt.sigma
            H, g, C, l, u, to_u = self._qp_momentum(mt, lower, upper)
        else:
            tt = self._task_based_terms(meas, ref, k, R, T, I0, G_B_I, mt, Jbar, Jpinv)
            M_task, c_task = tt.M_task, tt.sigma_bar
            H, g, C, l, u, to_u = (self._qp_task_u2 if self._u2_form else self._qp_task_u3)(tt, mt, lower, upper, Jbar)
            lyap = self._lemma1_diagnostics(tt, I0)
        res = self.qp.solve(H, g, C, l, u, state.qp_x, state.qp_y, state.qp_rho)
        u, u1_qp, u2_qp, u1_qp_tol, u2_qp_tol, qp_status = self._apply(res, to_u, state, lower, upper)
        u1, u2 = u[:m], u[m:]
        residual, residual_w, residual_w_held = self._residuals(c_task, k, mt, tt, state, u1, u2)
        if tt is not None:
            lyap.update(self._lemma1_after_jump(tt, I0, G_B_I, Jbar, u2, lyap["V1"], lyap["V2"]))
        # a bound is active when its OSQP dual is nonzero (the constraint changes the optimum);
        # on a QP failure the safe input is reported as bound-limited
        active = True if res.y is None else \
            bool(_or(np.abs(res.y[:m + n]) > ACTIVE_DUAL_TOL * (1.0 + _max(np.abs(g)))))  # box rows only
        # Momentum-based Lyapunov function V_m = ½ Iᵀ K_P I + ½|h̃|² + ½ ξ̃ᵀ K_O ξ̃, ξ̃ = h̃̇ + K_D h̃ + K_P I
        xi = mt.h_t_dot + self._K_D.dot(mt.h_t) + mt.KP_I
        Vm = 0.5 * float(mt.I_full.dot(self._K_P).dot(mt.I_full) + mt.h_t.dot(mt.h_t) + xi.dot(self._K_O).dot(xi))
        diag = Diagnostics(
            qp_status=qp_status, qp_status_text=res.status, qp_iterations=res.iterations,
            qp_solve_time_s=res.solve_time_s, residual=residual, sv_A_B=singular_values_wide(M_task), sv_Jw=sv_Jw,
            inertia_drift=_norm(G_B_I - I0), Vm=Vm, u_bounds_active=active, G_B_I0=I0, G_B_I=G_B_I,
            com_error=k.I_p_G - ref.I_p_G, u1_qp=u1_qp, u2_qp=u2_qp, u1_qp_tol=u1_qp_tol,
            u2_qp_tol=u2_qp_tol, residual_w=residual_w, residual_w_held=residual_w_held,
            **(lyap if tt is not None else self._no_lemma1()),
        )
        # (4a)/(19a) İ_l = h̃_l, explicit Euler at the control rate
        new_state = ControllerState(I_lin=state.I_lin + p.period * mt.h_t[:3], G_B_I0=I0, u_prev=u,
                                    steps=state.steps + 1, qp_x=res.x if res.ok else state.qp_x,
                                    qp_y=res.y if res.ok else state.qp_y, qp_rho=res.rho if res.ok else state.qp_rho)
        return u1.copy(), u2.copy(), new_state, diag

    # --- (4)–(6): the momentum task ---------------------------------------------------------------
    def _momentum_task(self, state, meas, ref, k, R, nu, T, I0) -> _MomentumTask:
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
            h_d[3:], h_d_dot[3:], h_d_ddot[3:] = rigid_body_momentum(ref.I_R_d, I0, ref.omega_d, ref.omega_d_dot,
                                                                     ref.omega_d_ddot)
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
        return _MomentumTask(v_B, h_t, h_t_dot, I_full, KP_I, sigma, B, Kt_J, p_post, M)

    # --- (12)–(20): the task-based law ------------------------------------------------------------
    def _task_based_terms(self, meas, ref, k, R, T, I0, G_B_I, mt, Jbar, Jpinv) -> _TaskTerms:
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
        I0_wd, I0_wd_dot, I0_wd_ddot = I0.dot(ref.omega_d), I0.dot(ref.omega_d_dot), I0.dot(ref.omega_d_ddot)
        # (17a)-(17b) h̃ = h' − I_0 ω_d, h̃̇; (18b) skv = (skew(R_dᵀ R))^∨, Ė = E S(ω) − S(ω_d) E
        h_tilde, h_tilde_dot = hp_B - I0_wd, hdot_p - I0_wd_dot
        E = _contiguous(ref.I_R_d).T.dot(R)
        S_w = skew(omega)
        skv = _vee_skew(E)
        skv_dot = _vee_skew(E.dot(S_w) - skew(ref.omega_d).dot(E))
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
        return _TaskTerms(k.A, N, u2_bias, B_pre, M_task, sigma_bar, hddot_I, h_B, hp_B, hdot_B, RtAT, h_j_dot,
                          h_j_ddot, omega, I0_inv, I0_wd_dot, I0_wd_ddot, h_tilde, h_tilde_dot, skv, skv_dot, E,
                          hddot_star, ref.omega_d)

    def _inertia_terms(self, I0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """I_0⁻¹, c0 I_0⁻¹, 1 + c0 I_0⁻¹ and c1 I_0⁻¹ of (18a), (21)–(23) [1/(kg m²)]: functions of
        I_0 only, kept while I_0 keeps its value (frozen between re-freezes)."""
        key = (I0.dtype.char, I0.shape, I0.tobytes())
        if key != self._inertia_key:
            I0_inv = _inv(I0)
            c0_I0_inv = self.params.c0 * I0_inv
            self._inertia_key = key
            self._inertia_cache = (I0_inv, c0_I0_inv, _EYE3 + c0_I0_inv, self.params.c1 * I0_inv)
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

    def _qp_momentum(self, mt, lower, upper):
        """(7) for the momentum-based controller: x = (u1, u2), the task σ + A u1 + B u2 of (5);
        joint terms (λ_p + λ_s)|u2|² − 2λ_p pᵀu2."""
        H, g = self._qp_cost(mt.M, mt.sigma, self._H_joints, self._g_posture * mt.p_post)
        return H, g, self._C, lower, upper, _split_u1_u2(self.model.m)

    def _qp_task_u2(self, tt, mt, lower, upper, Jbar):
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

    def _qp_task_u3(self, tt, mt, lower, upper, Jbar):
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

    # --- the applied input and the residuals ---------------------------------------------------
    def _apply(self, res: QPResult, to_u, state: ControllerState, lower: np.ndarray, upper: np.ndarray):
        """(u1, u2) applied, stacked — the QP's solution, or on a failure the safe input (the previous
        input) — clipped to the bounds (7b); the QP's own solution and tolerance (NaN on a failure); the status."""
        m, n = self.model.m, self.model.n
        if res.ok:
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

    def _residuals(self, c_task, k: Kinematics, mt, tt, state: ControllerState, u1, u2) -> tuple[float, float, float]:
        """|residual| of (5) (momentum) or (20) (task) at the applied input, its angular rows, and
        (task-based) the angular error of (19d) left by the previous step's input (NaN at the first step)."""
        if tt is None:
            r = c_task + k.A.dot(u1) + mt.B.dot(u2)
        else:
            # (20) at the applied input: B̄ u3 = B̄' N u3 = B̄' (u2 − u2_bias) for u2 in u2_bias + range(N)
            r = c_task + k.A.dot(u1) + tt.B_pre.dot(tt.N.dot(u2 - tt.u2_bias))
        held = np.nan
        if tt is not None and state.steps > 0:
            # the held command's (19d) error at the end of its hold: the previous step's applied input
            # against this step's target, ^{G[I]}ḧ_ω = [0 1](A u1 + Λ_s u2 + Λ_b v_B) − ^{G[I]}ḧ*
            m, u_prev = self.model.m, state.u_prev
            held = _norm(k.A[3:] @ u_prev[:m] + k.Lambda_s[3:] @ u_prev[m:] + k.Lambda_b[3:] @ mt.v_B
                         - tt.hddot_I)
        return _norm(r), _norm(r[3:]), held

    # --- Lemma 1's evidence -------------------------------------------------------------------------
    def _lemma1_diagnostics(self, tt, I0: np.ndarray) -> dict:
        """Lemma 1's V (21), V̇ (22)/(23) with h̃̈ = the commanded (17c), its errors and the (15) residual."""
        p = self.params
        hddot_cmd = _minus(tt.hddot_star, tt.h_j_ddot)  # (18a) for h' = h_B − h_j
        err = AttitudeError(tt.h_tilde, tt.h_tilde_dot, tt.skv, tt.skv_dot, tt.E)
        ly = lyapunov(err, I0, p.c0, p.c1, tt.omega - tt.omega_d, hddot_cmd - tt.I0_wd_ddot, I0_inv=tt.I0_inv)
        return dict(V=ly.V, V1=ly.V1, V2=ly.V2, V3=ly.V3, Vdot=ly.Vdot, Vdot_closed=ly.Vdot_closed,
                    h_tilde_w=tt.h_tilde, h_tilde_w_dot=tt.h_tilde_dot, skv=tt.skv,
                    eq15_residual=_norm(tt.hp_B - I0.dot(tt.omega)), G_B_h_w=tt.h_B, G_B_h_w_dot=tt.hdot_B,
                    hddot_star=hddot_cmd)

    def _lemma1_after_jump(self, tt, I0: np.ndarray, G_B_I: np.ndarray, Jbar: np.ndarray, u2: np.ndarray,
                           V1: float, V2: float) -> dict:
        """V, V3, V̇ (23) and the (15) residual just after this step's joint-velocity change.

        The momentum does not jump, the base rate does, by (14) ^{G[B]}h_ω = ^{G[B]}I ω⁺ + J̄_ω^s u2 —
        so h̃̇ and V3 jump at every control instant, and Lemma 1's continuous V̇ applies from V⁺ on,
        over the held period. h̃ and E, so V1 and V2, are those before the jump."""
        p = self.params
        omega_p = _solve(G_B_I, tt.h_B - Jbar.dot(u2))
        hdot_p = tt.RtAT - _cross(omega_p, tt.h_B)
        h_tilde_dot_p = _minus(hdot_p, tt.h_j_dot) - tt.I0_wd_dot  # (17b) at ω⁺
        V3_p, Vdot_closed_p = _V3_and_Vdot_closed(h_tilde_dot_p + tt.skv, tt.h_tilde, tt.I0_inv, p.c0, p.c1)
        return dict(V_plus=V1 + V2 + V3_p, V3_plus=V3_p, Vdot_closed_plus=Vdot_closed_p,
                    eq15_residual_plus=_norm(tt.hp_B - I0.dot(omega_p)))

    def _no_lemma1(self) -> dict:
        """The task-based diagnostics' values for the momentum-based controller (NaN)."""
        nan3 = self._nan[3]
        return dict(V=np.nan, V1=np.nan, V2=np.nan, V3=np.nan, Vdot=np.nan, Vdot_closed=np.nan,
                    h_tilde_w=nan3.copy(), h_tilde_w_dot=nan3.copy(), skv=nan3.copy(), eq15_residual=np.nan,
                    G_B_h_w=nan3.copy(), G_B_h_w_dot=nan3.copy(), hddot_star=nan3.copy(), V_plus=np.nan,
                    V3_plus=np.nan, Vdot_closed_plus=np.nan, eq15_residual_plus=np.nan)


#: h_j, ḣ_j, ḧ_j of a constant posture reference (posture_momentum): zero, shared and read-only
_NO_JOINT_MOMENTUM = np.zeros(3)
_NO_JOINT_MOMENTUM.flags.writeable = False


def _minus(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a − b, skipped for b = _NO_JOINT_MOMENTUM (x − 0 is x, bit for bit, for every float x)."""
    return a if b is _NO_JOINT_MOMENTUM else a - b


def _any(x) -> bool:
    return bool(_or(x)) if isinstance(x, np.ndarray) else bool(np.any(x))


def _split_u1_u2(m: int):
    """x = (u1, u2) -> (u1, u2)."""
    return lambda x: (x[:m], x[m:])


class _MomentumTask(NamedTuple):
    """The momentum task of one step: v_B = ν[:6]; h̃, h̃̇ (6) [kg m/s, kg m²/s; N, N m]; the integral
    term (4a)/(10) and K_P times it; σ, B of (5); K̃ J_h; the postural target p of (6); M = [A B]
    (momentum-based) or None."""

    v_B: np.ndarray
    h_t: np.ndarray
    h_t_dot: np.ndarray
    I_full: np.ndarray
    KP_I: np.ndarray
    sigma: np.ndarray
    B: np.ndarray
    Kt_J: np.ndarray
    p_post: np.ndarray
    M: np.ndarray | None


class _TaskTerms(NamedTuple):
    """The task-based law of one step (G[B] unless named): A; N (n, n) and u2_bias [rad/s] of (16');
    B̄' (6, n) and M_task = [A B̄]; σ̄ (20); ^{G[I]}ḧ* [N m/s]; h_B = ^{G[B]}h_ω, h' = h_B − h_j
    [kg m²/s]; ḣ_B [N m]; Rᵀ[0 1]A T [N m]; ḣ_j, ḧ_j; ^Bω_B; I_0⁻¹; I_0 ω̇_d, I_0 ω̈_d; Lemma 1's
    h̃, h̃̇, skv, skv̇, E; ḧ* (18a) incl. ḧ_j; ω_d."""

    A: np.ndarray
    N: np.ndarray
    u2_bias: np.ndarray
    B_pre: np.ndarray
    M_task: np.ndarray
    sigma_bar: np.ndarray
    hddot_I: np.ndarray
    h_B: np.ndarray
    hp_B: np.ndarray
    hdot_B: np.ndarray
    RtAT: np.ndarray
    h_j_dot: np.ndarray
    h_j_ddot: np.ndarray
    omega: np.ndarray
    I0_inv: np.ndarray
    I0_wd_dot: np.ndarray
    I0_wd_ddot: np.ndarray
    h_tilde: np.ndarray
    h_tilde_dot: np.ndarray
    skv: np.ndarray
    skv_dot: np.ndarray
    E: np.ndarray
    hddot_star: np.ndarray
    omega_d: np.ndarray
