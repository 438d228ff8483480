"""The terms of one control step and the evidence computed from them.

:class:`MomentumTask` (the momentum task of (4)-(6)) and :class:`TaskTerms` (the task-based law's
terms of (15')-(20) and Lemma 1's errors) are what ``FlightController`` computes on its way to
the QP (7); the functions here turn them, with the applied input, into the per-step evidence of
:class:`controller.signals.Diagnostics`: the residuals of (5)/(20), Lemma 1's V (21) and V̇
(22)/(23) before and after the joint-velocity jump, the momentum-based V_m, the active bounds.
Nothing here feeds back into the applied input.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .algebra import AttitudeError, _V3_and_Vdot_closed, lyapunov
from .linalg import _cross, _max, _minus, _norm, _or, _solve
from .model import Kinematics
from .qp import QPResult

#: |dual| above this (relative to max|g|) marks a QP bound as active
ACTIVE_DUAL_TOL = 1e-7

_NAN3 = np.full(3, np.nan)


class MomentumTask(NamedTuple):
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


class TaskTerms(NamedTuple):
    """The task-based law of one step (G[B] unless named): A; N (n, n) and u2_bias [rad/s] of (16');
    B̄' (6, n) and M_task = [A B̄]; σ̄ (20); ^{G[I]}ḧ* [N m/s]; h_B = ^{G[B]}h_ω, h' = h_B − h_j
    [kg m²/s]; ḣ_B [N m]; Rᵀ[0 1]A T [N m]; ḣ_j, ḧ_j; ^Bω_B; I_0⁻¹; I_0 ω̇_d, I_0 ω̈_d; Lemma 1's
    h̃, h̃̇, skv, skv̇, E; ḧ* (18a) incl. ḧ_j; ω_d (desired body frame)."""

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


# --- the residuals ---------------------------------------------------------------------------------
def residuals(c_task: np.ndarray, k: Kinematics, mt: MomentumTask, tt: TaskTerms | None, m: int,
              u1: np.ndarray, u2: np.ndarray, u_held: np.ndarray | None) -> tuple[float, float, float]:
    """|residual| of (5) (momentum, ``tt`` None) or (20) (task) at the applied input (u1 [N/s], u2
    [rad/s]), its angular rows, and (task-based) the angular error of (19d) left by ``u_held``, the
    previous step's applied input (u1, u2) stacked (NaN when None: the first step). ``m``: the jets."""
    if tt is None:
        r = c_task + k.A.dot(u1) + mt.B.dot(u2)
    else:
        # (20) at the applied input: B̄ u3 = B̄' N u3 = B̄' (u2 − u2_bias) for u2 in u2_bias + range(N)
        r = c_task + k.A.dot(u1) + tt.B_pre.dot(tt.N.dot(u2 - tt.u2_bias))
    held = np.nan
    if tt is not None and u_held is not None:
        # the held command's (19d) error at the end of its hold: the previous step's applied input
        # against this step's target, ^{G[I]}ḧ_ω = [0 1](A u1 + Λ_s u2 + Λ_b v_B) − ^{G[I]}ḧ*
        u_prev = u_held
        held = _norm(k.A[3:] @ u_prev[:m] + k.Lambda_s[3:] @ u_prev[m:] + k.Lambda_b[3:] @ mt.v_B
                     - tt.hddot_I)
    return _norm(r), _norm(r[3:]), held


def bounds_active(res: QPResult, g: np.ndarray, nx: int) -> bool:
    """A bound of (7b) is active when its OSQP dual is nonzero (the constraint changes the optimum):
    the box rows (the first ``nx``) against ACTIVE_DUAL_TOL (1 + max|g|); on a QP failure the safe
    input is reported as bound-limited."""
    return True if res.y is None else \
        bool(_or(np.abs(res.y[:nx]) > ACTIVE_DUAL_TOL * (1.0 + _max(np.abs(g)))))  # box rows only


def momentum_lyapunov(mt: MomentumTask, K_P: np.ndarray, K_D: np.ndarray, K_O: np.ndarray) -> float:
    """The momentum-based Lyapunov function V_m = ½ Iᵀ K_P I + ½|h̃|² + ½ ξ̃ᵀ K_O ξ̃, ξ̃ = h̃̇ + K_D h̃ + K_P I."""
    xi = mt.h_t_dot + K_D.dot(mt.h_t) + mt.KP_I
    return 0.5 * float(mt.I_full.dot(K_P).dot(mt.I_full) + mt.h_t.dot(mt.h_t) + xi.dot(K_O).dot(xi))


# --- Lemma 1's evidence ------------------------------------------------------------------------------
def lemma1_diagnostics(tt: TaskTerms, I0: np.ndarray, c0: float, c1: float) -> dict[str, Any]:
    """Lemma 1's V (21), V̇ (22)/(23) with h̃̈ = the commanded (17c), its errors and the (15) residual
    (Diagnostics fields); I0 = ^{G[B]}I_0 [kg m²], c0, c1 the gains of (18a)."""
    hddot_cmd = _minus(tt.hddot_star, tt.h_j_ddot)  # (18a) for h' = h_B − h_j
    err = AttitudeError(tt.h_tilde, tt.h_tilde_dot, tt.skv, tt.skv_dot, tt.E)
    ly = lyapunov(err, I0, c0, c1, tt.omega - tt.omega_d, hddot_cmd - tt.I0_wd_ddot, I0_inv=tt.I0_inv)
    return dict(V=ly.V, V1=ly.V1, V2=ly.V2, V3=ly.V3, Vdot=ly.Vdot, Vdot_closed=ly.Vdot_closed,
                h_tilde_w=tt.h_tilde, h_tilde_w_dot=tt.h_tilde_dot, skv=tt.skv,
                eq15_residual=_norm(tt.hp_B - I0.dot(tt.omega)), G_B_h_w=tt.h_B, G_B_h_w_dot=tt.hdot_B,
                hddot_star=hddot_cmd)


def lemma1_after_jump(tt: TaskTerms, I0: np.ndarray, G_B_I: np.ndarray, Jbar: np.ndarray, u2: np.ndarray,
                      V1: float, V2: float, c0: float, c1: float) -> dict[str, Any]:
    """V, V3, V̇ (23) and the (15) residual just after this step's joint-velocity change u2 [rad/s]
    (Diagnostics fields V_plus, V3_plus, Vdot_closed_plus, eq15_residual_plus).

    The momentum does not jump, the base rate does, by (14) ^{G[B]}h_ω = ^{G[B]}I ω⁺ + J̄_ω^s u2 —
    so h̃̇ and V3 jump at every control instant, and Lemma 1's continuous V̇ applies from V⁺ on,
    over the held period. h̃ and E, so V1 and V2, are those before the jump."""
    omega_p = _solve(G_B_I, tt.h_B - Jbar.dot(u2))
    hdot_p = tt.RtAT - _cross(omega_p, tt.h_B)
    h_tilde_dot_p = _minus(hdot_p, tt.h_j_dot) - tt.I0_wd_dot  # (17b) at ω⁺
    V3_p, Vdot_closed_p = _V3_and_Vdot_closed(h_tilde_dot_p + tt.skv, tt.h_tilde, tt.I0_inv, c0, c1)
    return dict(V_plus=V1 + V2 + V3_p, V3_plus=V3_p, Vdot_closed_plus=Vdot_closed_p,
                eq15_residual_plus=_norm(tt.hp_B - I0.dot(omega_p)))


def no_lemma1() -> dict[str, Any]:
    """The task-based diagnostics' values for the momentum-based controller (NaN)."""
    nan3 = _NAN3
    return dict(V=np.nan, V1=np.nan, V2=np.nan, V3=np.nan, Vdot=np.nan, Vdot_closed=np.nan,
                h_tilde_w=nan3.copy(), h_tilde_w_dot=nan3.copy(), skv=nan3.copy(), eq15_residual=np.nan,
                G_B_h_w=nan3.copy(), G_B_h_w_dot=nan3.copy(), hddot_star=nan3.copy(), V_plus=np.nan,
                V3_plus=np.nan, Vdot_closed_plus=np.nan, eq15_residual_plus=np.nan)
