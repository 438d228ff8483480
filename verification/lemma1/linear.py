"""Linear analysis of the reduced attitude loop (17)–(18) about R = R_d at hover.

Hover: R_d constant, ω_d = ω̇_d = ω̈_d = 0, so h^d = 0 and h̃ = ^{G[B]}h_ω. State (9):

    x = (φ, h̃, h̃̇),   R_dᵀ I_R_B = exp(S(φ)) (φ: attitude-error rotation vector [rad]).

Linearising (17)+(18a) at x = 0, with P = I_0⁻¹, skv ≈ φ, skv̇ ≈ φ̇ = ω = P h̃:

    φ̇ = P h̃,   d/dt h̃ = h̃̇,   d/dt h̃̇ = −c0 P φ − (c1 + 1) P h̃ − (1 + c0 P) h̃̇,

    A = [[0, P, 0], [0, 0, 1], [−c0 P, −(c1 + 1) P, −(1_3 + c0 P)]].

In the principal axes of I_0 (eigenvalue λ, p = 1/λ) this is three decoupled 3rd-order systems
with characteristic polynomial

    χ_p(s) = s³ + (1 + c0 p) s² + (c1 + 1) p s + c0 p².

Routh–Hurwitz: stable iff (1 + c0 p)(c1 + 1) p > c0 p², which holds for every c0, c1, p > 0 — the
linearised reduced loop is exponentially stable for all positive gains (the paper's finite stable
range must come from what the reduced loop leaves out). For c0 = c1 = c the polynomial factors
exactly: χ_p(s) = (s + c p)(s² + s + p), i.e. a slow pair with ω_n = √p and ζ = 1/(2√p)
independent of the gain. The paper's remark c1 = 2√c0 ("as for the classical critically damped
systems") is measured here over the c0 × c1 grid (:func:`analyse`).

The module also builds the NONLINEAR loop in the same coordinates (:func:`error_rhs`, through
``verification.lemma1.model.ReducedLoop``, i.e. the shipped law) and its numerical Jacobian,
and python-control's ``linearize`` of it, so the linear model is checked against the real law.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import control
import numpy as np

from controller.frames import R_to_quat_xyzw, skew, so3_exp
from verification.lemma1.cases import GAIN_RANGE, robot_inertia
from verification.lemma1.model import ReducedCase, ReducedLoop

#: default grid (extends past the paper's 30 < c0, c1 < 75 on both sides)
GRID = tuple(sorted({float(c) for c in np.arange(10.0, 121.0, 10.0)} | {75.0}))


# ---------------------------------------------------------------------------------------------
# SO(3) helpers for the error coordinates
# ---------------------------------------------------------------------------------------------


def right_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """J_r⁻¹(φ): d/dt φ = J_r⁻¹(φ) ω for d/dt exp(S(φ)) = exp(S(φ)) S(ω) (body-frame rate)."""
    th = float(np.linalg.norm(phi))
    K = skew(phi)
    if th < 1e-6:
        return np.eye(3) + 0.5 * K + K @ K / 12.0
    return np.eye(3) + 0.5 * K + (1.0 / th**2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))) * K @ K


# ---------------------------------------------------------------------------------------------
# Linear model, nonlinear loop in the same coordinates
# ---------------------------------------------------------------------------------------------


def linear_A(G_B_I0: np.ndarray, c0: float, c1: float) -> np.ndarray:
    """The 9x9 state matrix of the linearised reduced loop (module docstring)."""
    P = np.linalg.inv(np.asarray(G_B_I0, dtype=float))
    Z, I3 = np.zeros((3, 3)), np.eye(3)
    return np.block([[Z, P, Z], [Z, Z, I3], [-c0 * P, -(c1 + 1.0) * P, -(I3 + c0 * P)]])


def linear_system(G_B_I0: np.ndarray, c0: float, c1: float) -> control.StateSpace:
    """python-control StateSpace (A of :func:`linear_A`; input: a torque-rate disturbance on h̃̈
    [N m/s]; output: φ [rad])."""
    A = linear_A(G_B_I0, c0, c1)
    B = np.vstack([np.zeros((6, 3)), np.eye(3)])
    C = np.hstack([np.eye(3), np.zeros((3, 6))])
    return control.ss(A, B, C, np.zeros((3, 3)))


def error_rhs(x: np.ndarray, G_B_I0: np.ndarray, c0: float, c1: float, I_R_d: np.ndarray | None = None) -> np.ndarray:
    """d/dt (φ, h̃, h̃̇) of the NONLINEAR reduced loop (17)+(18) at hover (constant R_d), computed
    by ``ReducedLoop.evaluate`` (which calls controller.algebra.attitude_error and lemma1_law)."""
    I_R_d = np.eye(3) if I_R_d is None else np.asarray(I_R_d, dtype=float)
    case = ReducedCase(G_B_I0=G_B_I0, c0=c0, c1=c1, reference="constant", R_d0=I_R_d)
    loop = ReducedLoop(case)
    phi, ht, htd = x[:3], x[3:6], x[6:9]
    R = I_R_d @ so3_exp(phi)
    y = np.concatenate([R_to_quat_xyzw(R), ht, htd])  # ω_d = 0: h = h̃, ḣ = h̃̇
    ydot, _, _, omega, hdd = loop.evaluate(0.0, y)
    return np.concatenate([right_jacobian_inv(phi) @ omega, htd, hdd])


def numerical_jacobian(G_B_I0: np.ndarray, c0: float, c1: float, x0: np.ndarray | None = None,
                       eps: float = 1e-6, I_R_d: np.ndarray | None = None) -> np.ndarray:
    """Central-difference Jacobian of :func:`error_rhs` at x0 (default 0)."""
    x0 = np.zeros(9) if x0 is None else np.asarray(x0, dtype=float)
    J = np.empty((9, 9))
    for j in range(9):
        e = np.zeros(9)
        e[j] = eps
        J[:, j] = (error_rhs(x0 + e, G_B_I0, c0, c1, I_R_d) - error_rhs(x0 - e, G_B_I0, c0, c1, I_R_d)) / (2 * eps)
    return J


def nonlinear_system(G_B_I0: np.ndarray, c0: float, c1: float) -> control.NonlinearIOSystem:
    """The nonlinear reduced loop in error coordinates as a python-control ``nlsys`` (no input)."""
    return control.nlsys(lambda t, x, u, params: error_rhs(x, G_B_I0, c0, c1), None, states=9, inputs=0, outputs=9,
                         name="reduced_attitude_loop")


# ---------------------------------------------------------------------------------------------
# Along Task 1's R_d(t): a time-periodic linearisation (Floquet)
# ---------------------------------------------------------------------------------------------


def tracking_error_rhs(x: np.ndarray, t: float, loop: ReducedLoop) -> np.ndarray:
    """d/dt (φ, h̃, h̃̇) of the NONLINEAR reduced loop tracking the loop's R_d(t), at time t [s]:
    E = R_dᵀR = exp(S(φ)), Ė = E S(ω) − S(ω_d) E gives φ̇ = J_r⁻¹(φ)(ω − Eᵀω_d); h̃ = h − I_0 ω_d,
    h̃̇ = ḣ − I_0 ω̇_d, d/dt h̃̇ = ḧ* − I_0 ω̈_d (the shipped law through ReducedLoop.evaluate)."""
    d = loop.desired(t)
    I0 = loop.I0
    phi, ht, htd = x[:3], x[3:6], x[6:9]
    E = so3_exp(phi)
    y = np.concatenate([R_to_quat_xyzw(d.I_R_d @ E), ht + I0 @ d.d_omega_d, htd + I0 @ d.d_omega_d_dot])
    _, _, _, omega, hdd = loop.evaluate(t, y)
    return np.concatenate([right_jacobian_inv(phi) @ (omega - E.T @ d.d_omega_d), htd, hdd - I0 @ d.d_omega_d_ddot])


def tracking_jacobian(loop: ReducedLoop, t: float, eps: float = 1e-6) -> np.ndarray:
    """A(t): central-difference Jacobian of :func:`tracking_error_rhs` at x = 0 (R = R_d(t))."""
    J = np.empty((9, 9))
    for j in range(9):
        e = np.zeros(9)
        e[j] = eps
        J[:, j] = (tracking_error_rhs(e, t, loop) - tracking_error_rhs(-e, t, loop)) / (2 * eps)
    return J


#: subintervals of one period for the monodromy matrix (midpoint rule: second order in the step)
FLOQUET_STEPS = 100


def floquet_task1(G_B_I0: np.ndarray, c0: float, c1: float, steps: int = FLOQUET_STEPS) -> dict:
    """Floquet analysis of the reduced loop linearised along Task 1's R_d(t): after its ramp-in
    the desired body rate ω_d(t) is periodic with the roll/pitch period 1/f (Sec. IV C: 0.25 Hz;
    the yaw spin is uniform), so the error dynamics ẋ = A(t) x are periodic. The monodromy matrix
    Φ(T) = Π exp(A(t_i + h/2) h) over one period; Floquet exponents ln|eig Φ| / T [1/s]. Returns
    the slowest decay rate −max exponent (the rate a small error falls at, on average) and the
    exponents."""
    from scipy.linalg import expm

    from controller.paper import TASK1_FREQUENCY
    from controller.references import RAMP_DURATION

    loop = ReducedLoop(ReducedCase(G_B_I0=G_B_I0, c0=c0, c1=c1, reference="task1"))
    period = 1.0 / TASK1_FREQUENCY
    h = period / steps
    Phi = np.eye(9)
    for i in range(steps):
        Phi = expm(tracking_jacobian(loop, RAMP_DURATION + (i + 0.5) * h) * h) @ Phi
    mu = np.log(np.abs(np.linalg.eigvals(Phi))) / period
    return dict(c0=float(c0), c1=float(c1), period_s=period, exponents=sorted(float(x) for x in mu),
                slowest_rate=float(-mu.max()), stable=bool(mu.max() < 0))


# ---------------------------------------------------------------------------------------------
# Modal quantities
# ---------------------------------------------------------------------------------------------


def modes(G_B_I0: np.ndarray, c0: float, c1: float) -> dict:
    """Poles, natural frequencies ω_n [rad/s] and damping ratios ζ (python-control ``damp``) of the
    linearised loop; the slowest decay rate min(−Re s) [1/s], the minimum ζ, and the linear time
    for a 60° error to fall to 1° along the slowest mode, ln(60)/rate [s]."""
    wn, zeta, poles = control.damp(linear_system(G_B_I0, c0, c1), doprint=False)
    order = np.argsort(-poles.real)
    wn, zeta, poles = wn[order], zeta[order], poles[order]
    rate = float(-poles.real.max())
    return dict(c0=float(c0), c1=float(c1), poles=[[float(p.real), float(p.imag)] for p in poles],
                wn=[float(w) for w in wn], zeta=[float(z) for z in zeta], min_zeta=float(zeta.min()),
                slowest_rate=rate, t_60_to_1_deg=float(math.log(60.0) / rate) if rate > 0 else None,
                stable=bool(rate > 0))


def axis_polynomial(p: float, c0: float, c1: float) -> np.ndarray:
    """Coefficients of χ_p(s) = s³ + (1 + c0 p) s² + (c1 + 1) p s + c0 p² (module docstring)."""
    return np.array([1.0, 1.0 + c0 * p, (c1 + 1.0) * p, c0 * p * p])


def analyse(G_B_I0: np.ndarray | None = None, c0_grid: Sequence[float] = GRID, c1_grid: Sequence[float] = GRID) -> dict:
    """Modes over the c0 × c1 grid and along the paper's remark c1 = 2√c0 and along c1 = c0;
    JSON-able. ``G_B_I0`` defaults to the robot's at home."""
    I0 = robot_inertia() if G_B_I0 is None else np.asarray(G_B_I0, dtype=float)
    lam = np.linalg.eigvalsh(I0)
    grid = [modes(I0, c0, c1) for c0 in c0_grid for c1 in c1_grid]
    lo, hi = GAIN_RANGE
    inside = [g for g in grid if lo <= g["c0"] <= hi and lo <= g["c1"] <= hi]

    def summary(rows):
        rows = list(rows)
        worst_rate = min(rows, key=lambda g: g["slowest_rate"])
        worst_zeta = min(rows, key=lambda g: g["min_zeta"])
        return dict(n=len(rows), all_stable=all(g["stable"] for g in rows),
                    min_zeta=worst_zeta["min_zeta"], min_zeta_at=[worst_zeta["c0"], worst_zeta["c1"]],
                    max_zeta_of_min=max(g["min_zeta"] for g in rows),
                    slowest_rate=worst_rate["slowest_rate"], slowest_rate_at=[worst_rate["c0"], worst_rate["c1"]],
                    fastest_slowest_rate=max(g["slowest_rate"] for g in rows),
                    max_t_60_to_1_deg=worst_rate["t_60_to_1_deg"])

    remark = []
    for c0 in c0_grid:
        m = modes(I0, c0, 2.0 * math.sqrt(c0))
        remark.append(dict(c0=c0, c1=2.0 * math.sqrt(c0), min_zeta=m["min_zeta"], slowest_rate=m["slowest_rate"],
                           t_60_to_1_deg=m["t_60_to_1_deg"]))
    equal = []
    for c0 in c0_grid:
        m = modes(I0, c0, c0)
        equal.append(dict(c0=c0, c1=c0, min_zeta=m["min_zeta"], slowest_rate=m["slowest_rate"]))
    # per principal axis, the slow pair of c1 = c0 in closed form: ω_n = √p, ζ = 1/(2√p)
    per_axis_equal = [dict(inertia=float(l), wn=float(math.sqrt(1.0 / l)), zeta=float(0.5 * math.sqrt(l)))
                      for l in lam]
    # gains for which the slowest mode is critically damped, per axis (ζ of the slow pair = 1):
    return dict(
        I0=I0.tolist(), I0_eigenvalues=lam.tolist(), c0_grid=list(c0_grid), c1_grid=list(c1_grid),
        grid=grid, summary_grid=summary(grid), summary_paper_range=summary(inside) if inside else None,
        remark_c1_2sqrt_c0=remark, remark_summary=summary(modes(I0, r["c0"], r["c1"]) for r in remark),
        c1_equal_c0=equal, c1_equal_c0_slow_pair_per_axis=per_axis_equal,
        routh_hurwitz="(1 + c0 p)(c1 + 1) p > c0 p^2 for all c0, c1, p > 0: stable for all positive gains",
    )
