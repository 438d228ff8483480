"""Controller parameters: one frozen dataclass, every field documented, checked on construction.

Where the paper gives no value the default comes from the authors' reference implementation
(RA-L 2018 momentum controller, MATLAB) as recorded in the project's design notes:
K_P = blkdiag(5 1_3, 50 1_3), K_D = 2 sqrt(K_P), K_O = 10 1_6, postural gain
0.1 diag(torso 10; arms [5 5 5 10 1]; legs 10), weights λ_m = 50, λ_p = 1, λ_s = 50, W = 0.01 1_4.
From the paper (Sec. IV B): |u1| <= 100 N/s, |u2| <= 45 deg/s, 100 Hz, K_Pω = c2 1_3,
stable ranges 20 < c2 < 60, 30 < c0 < 75, 30 < c1 < 75 (defaults are picked inside them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .paper import CONTROL_PERIOD, U1_MAX, U2_MAX

CONTROLLER_KINDS = ("task-based", "momentum-based")
C1_INERTIA = ("I0", "paper")  # which inertia multiplies c1 in (18a)
MAPPING = ("exact", "paper")  # ^{G[B]}ḧ* -> ^{G[I]}ḧ* (Remark after eq. 20)
EQ16_OMEGA = ("momentum", "measured")  # which ^Bω_B enters (16)
QP_FORM = ("u2", "u3")  # variables of the task-based QP (7): (u1, u2) + 3 equality rows, or (u1, u3)

#: postural gain, CONTROLLED joint order: torso 3, left arm 5, right arm 5, legs 6+6 [1/s].
#: The reference implementation's 0.1·diag(10; 5 5 5 10 1; 10) (momentum controller, RA-L 2018)
#: scaled by POSTURAL_SCALE = 20: with its weights (λ_p = 1, λ_s = 50) the postural task moves u2
#: by only λ_p/(λ_p+λ_s) ≈ 2 % of p, a ~50 s time constant; the posture then drifts in the null
#: space of J̄_ω^s, ^{G[B]}I leaves I_0, u2_bias = J̄†(I_0 − ^{G[B]}I)ω outgrows |u2| <= 45°/s
#: and Task 1 diverged at t ≈ 5-8 s in every variant tried. See README "Controller tuning".
_POSTURAL_REF = 0.1 * np.array([10, 10, 10] + [5, 5, 5, 10, 1] * 2 + [10] * 12, dtype=float)
POSTURAL_SCALE = 20.0
_POSTURAL = POSTURAL_SCALE * _POSTURAL_REF


#: Our defaults that differ from the paper as printed, each with the printed setting (field values):
#: the options of :data:`PAPER_AS_PRINTED` and of the ablation (each alone switched to the print).
#: qp_form is not among them: its "u3" setting is the printed form, proven to give the same
#: minimiser (tests/controller/test_laws.py), so it changes round-off only.
PRINTED_OPTIONS: dict[str, dict] = {
    "mapping": {"mapping": "paper"},
    "c1_inertia": {"c1_inertia": "paper"},
    "eq16_omega": {"eq16_omega": "measured"},
    "posture_momentum_ff": {"posture_momentum_ff": False},
    "I0_refreeze": {"I0_refreeze": False},
    "postural_weights": {"K_P_postural": _POSTURAL_REF.tolist(), "lambda_p": 1.0, "lambda_s": 50.0},
}
#: every option as printed (Sec. III; postural gain and weights of the reference implementation)
PAPER_AS_PRINTED: dict = {k: v for opt in PRINTED_OPTIONS.values() for k, v in opt.items()}


def _spd(name: str, M: np.ndarray, size: int) -> np.ndarray:
    M = np.asarray(M, dtype=float)
    if M.shape != (size, size):
        raise ValueError(f"ControllerParams: field '{name}' has shape {M.shape}; expected ({size}, {size})")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"ControllerParams: field '{name}' has non-finite entries; expected a finite SPD matrix")
    if np.abs(M - M.T).max() > 1e-12 * max(1.0, np.abs(M).max()):
        raise ValueError(f"ControllerParams: field '{name}' is not symmetric; "
                         "expected a symmetric positive definite matrix")
    lam = float(np.linalg.eigvalsh(M).min())
    if lam <= 0:
        raise ValueError(f"ControllerParams: field '{name}' has min eigenvalue {lam:.3g}; expected > 0 (SPD)")
    return M


def _positive(name: str, v, allow_zero: bool = False) -> float:
    ok = isinstance(v, (int, float, np.floating)) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"ControllerParams: field '{name}' = {v!r}; "
                         f"expected a finite number {'>=' if allow_zero else '>'} 0")
    return float(v)


@dataclass(frozen=True, eq=False)
class ControllerParams:
    """All parameters of both flight controllers (SI units).

    kind:          ``task-based`` (Sec. III) or ``momentum-based`` (Sec. II C–D).
    period:        control period [s], (0, 0.1]; the paper runs at 100 Hz.
    K_P_lin:       K_P linear block (3 diag) [1/s²]; K_Pl of eq. (19). Default 5.
    c2:            K_Pω = c2 1_3, angular block of K_P of the momentum-based law [1/s²]. Default 50.
    K_D:           6x6 SPD [1/s]; default 2 sqrt(K_P) with K_P = blkdiag(K_P_lin, c2 1_3).
    K_O:           6x6 SPD [s]; eq. (5). Default 10 1_6.
    K_P_postural:  diag of K_P^p (n,) [1/s], eq. (6), > 0. Default 20x the reference implementation's.
    s_r:           postural reference (n,) [rad], eq. (6); None = the robot's home posture in a bare
                   FlightController; verification's loops use the scenario's start posture.
    lambda_p, lambda_m, lambda_s: weights of eq. (7) (postural, momentum task, joint velocity).
                   Defaults 50, 50, 5 (reference implementation: 1, 50, 50; see _POSTURAL).
    W:             4x4 SPD weight of u1 in eq. (7) [s²/N²]. Default 0.01 1_4.
    u1_max:        |u1| bound [N/s] (paper 100).  u2_max: |u2| bound [rad/s] (paper 45 deg/s).
    c0, c1:        gains of eq. (18a) [1/s], > 0. Defaults 50, 50.
    c1_inertia:    ``I0`` (the proof's I_0⁻¹ in the c1 term) or ``paper`` (^{G[B]}I⁻¹ as printed).
    mapping:       ``exact`` (with the rotation terms of B) or ``paper`` (^{G[I]}ḧ* = R ^{G[B]}ḧ*).
    eq16_omega:    ``momentum``: (16) with ^Bω_B := I_0⁻¹ ^{G[B]}h_ω, the angular velocity that (15)
                   leaves once the joints move (the momentum is conserved through the joint-velocity
                   change), so (15) holds after the step even if it did not before; ``measured``:
                   the measured ^Bω_B as printed. Both coincide whenever (15) holds.
    pinv_damping:  damping ε of (J̄_ω^s)† = J̄ᵀ(J̄J̄ᵀ + ε² 1_3)⁻¹ [kg m²/...]; 0 = exact pseudo-inverse.
    joint_limit_margin: joints are kept this far inside their limits by the u2 bounds [rad].
    qp_eps:        OSQP absolute and relative tolerance.  qp_max_iter: OSQP iteration cap.
    posture_momentum_ff: task-based: the joints carry the angular momentum of a scheduled s_r(t)
                   ((15'), (16'), ours); False = the paper's (15), (16).
    I0_refreeze:   task-based: I_0 := ^{G[B]}I while ω_d = ω̇_d = ω̈_d = 0 (ours); False = I_0 frozen at t = 0.
    momentum_angular_ff: momentum-based: desired angular momentum h_d,ω = R_d I_0 ω_d with its analytic
                   derivatives (a rigid body of inertia I_0 following R_d(t); ours); False (default):
                   h_d,ω = 0 as Sec. II D assumes a constant R_d.
    qp_form:       task-based QP variables. ``u3`` as printed: (u1, u3) with u2 = u2_bias + N u3
                   (the 25x25 N makes the constraint matrix dense). ``u2`` (default): the same QP
                   over (u1, u2) with (16) as three equality rows J̄_ω^s (u2 − u2_bias) = 0, whose
                   solutions are exactly u2_bias + range(N) (N projects onto the null space of
                   J̄_ω^s): same minimiser u2, sparse constraints, far fewer OSQP iterations.
    """

    kind: str = "task-based"
    period: float = CONTROL_PERIOD
    K_P_lin: float = 5.0
    c2: float = 50.0
    K_D: np.ndarray | None = None
    K_O: np.ndarray = field(default_factory=lambda: 10.0 * np.eye(6))
    K_P_postural: np.ndarray = field(default_factory=lambda: _POSTURAL.copy())
    s_r: np.ndarray | None = None
    lambda_p: float = 50.0
    lambda_m: float = 50.0
    lambda_s: float = 5.0
    W: np.ndarray = field(default_factory=lambda: 0.01 * np.eye(4))
    u1_max: float = U1_MAX
    u2_max: float = U2_MAX
    c0: float = 50.0
    c1: float = 50.0
    c1_inertia: str = "I0"
    mapping: str = "exact"
    eq16_omega: str = "momentum"
    qp_form: str = "u2"
    pinv_damping: float = 0.0
    joint_limit_margin: float = 0.02
    qp_eps: float = 1e-6
    qp_max_iter: int = 10000
    posture_momentum_ff: bool = True
    I0_refreeze: bool = True
    momentum_angular_ff: bool = False

    def __post_init__(self) -> None:
        if self.kind not in CONTROLLER_KINDS:
            raise ValueError(f"ControllerParams: field 'kind' = {self.kind!r}; expected one of {CONTROLLER_KINDS}")
        if self.c1_inertia not in C1_INERTIA:
            raise ValueError(f"ControllerParams: field 'c1_inertia' = {self.c1_inertia!r}; "
                             f"expected one of {C1_INERTIA}")
        if self.mapping not in MAPPING:
            raise ValueError(f"ControllerParams: field 'mapping' = {self.mapping!r}; expected one of {MAPPING}")
        for name in ("posture_momentum_ff", "I0_refreeze", "momentum_angular_ff"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"ControllerParams: field '{name}' = {getattr(self, name)!r}; expected True or False")
        if self.qp_form not in QP_FORM:
            raise ValueError(f"ControllerParams: field 'qp_form' = {self.qp_form!r}; expected one of {QP_FORM}")
        if self.eq16_omega not in EQ16_OMEGA:
            raise ValueError(f"ControllerParams: field 'eq16_omega' = {self.eq16_omega!r}; "
                             f"expected one of {EQ16_OMEGA}")
        p = _positive("period", self.period)
        if p > 0.1:
            raise ValueError(f"ControllerParams: field 'period' = {p!r}; expected a value in (0, 0.1] s")
        for name in ("K_P_lin", "c2", "lambda_p", "lambda_m", "u1_max", "u2_max", "c0", "c1", "qp_eps"):
            _positive(name, getattr(self, name))
        for name in ("lambda_s", "pinv_damping", "joint_limit_margin"):
            _positive(name, getattr(self, name), allow_zero=True)
        if not isinstance(self.qp_max_iter, int) or self.qp_max_iter < 1:
            raise ValueError(f"ControllerParams: field 'qp_max_iter' = {self.qp_max_iter!r}; expected an integer >= 1")
        K_D = 2.0 * np.sqrt(self.K_P) if self.K_D is None else self.K_D
        object.__setattr__(self, "K_D", _spd("K_D", K_D, 6))
        object.__setattr__(self, "K_O", _spd("K_O", self.K_O, 6))
        object.__setattr__(self, "W", _spd("W", self.W, 4))
        kp = np.asarray(self.K_P_postural, dtype=float)
        if kp.ndim != 1 or not np.all(np.isfinite(kp)) or np.any(kp <= 0):
            raise ValueError(f"ControllerParams: field 'K_P_postural' = {kp!r}; "
                             "expected a vector of finite numbers > 0")
        object.__setattr__(self, "K_P_postural", kp)
        if self.s_r is not None:
            s_r = np.asarray(self.s_r, dtype=float)
            if s_r.shape != kp.shape or not np.all(np.isfinite(s_r)):
                raise ValueError(f"ControllerParams: field 's_r' has shape {s_r.shape}; "
                                 f"expected {kp.shape} finite values [rad]")
            object.__setattr__(self, "s_r", s_r)

    @property
    def K_P(self) -> np.ndarray:
        """K_P = blkdiag(K_P_lin 1_3, c2 1_3) (6x6) [1/s²]."""
        return np.diag([self.K_P_lin] * 3 + [self.c2] * 3)

    @property
    def K_tilde(self) -> np.ndarray:
        """K̃ = K_P + K_D + K_O⁻¹ (eq. 5)."""
        return self.K_P + self.K_D + np.linalg.inv(self.K_O)
