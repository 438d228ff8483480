"""The pure algebra of the task-based law's attitude part (Sec. III, Lemma 1), in G[B] (body axes):
the errors (17)-(18b), the law (18a), the Lyapunov function (21) and its rate (22)/(23); and the
momentum of a rigid body following R_d(t) (the momentum-based baseline's angular feed-forward).

Pure functions of their arguments: the verification's reduced loop (verification.lemma1) calls
these very functions, so the law it verifies is the one shipped. FlightController.step evaluates
the same equations inline (with its cached I_0⁻¹ terms and the posture feed-forward) and uses
:func:`_V3_and_Vdot_closed` for V3 and (23).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frames import skew
from .linalg import _EYE3, _cross, _sum, _vee_skew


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

