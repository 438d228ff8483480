"""What one control step reads and reports: the :class:`Measurement` (and its check) and the
reference :class:`RefPoint` it reads, the :class:`Diagnostics` it returns (with the QP status codes).

The controller's own state, :class:`controller.laws.ControllerState`, lives with the class that
evolves it (controller.laws).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .linalg import _EYE3, _all, _contiguous, _max

#: Diagnostics.qp_status: the QP solved, or failed (the safe input was applied)
QP_OK, QP_FAILED = 0, 1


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


def check_measurement(meas: Measurement, n: int, m: int) -> np.ndarray | None:
    """Reject a malformed or non-finite measurement (ValueError naming it) of a robot with ``n``
    controlled joints and ``m`` jets. Returns [I_v_B, I_omega_B, ds, I_p_B, s, T] concatenated when
    every vector is an array (ν is its head), else None."""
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


@dataclass(frozen=True)
class RefPoint:
    """The reference at one instant (see controller/references.py, RefSample: the same names):
    CoM position, velocity, acceleration, jerk (I) and R_d with ω_d, ω̇_d, ω̈_d in the desired body
    frame d; optionally a time-varying postural reference s_r (else the constant ControllerParams.s_r)."""

    I_p_G: np.ndarray  # [m]
    I_v_G: np.ndarray  # [m/s]
    I_a_G: np.ndarray  # [m/s²]
    I_j_G: np.ndarray  # [m/s³]
    I_R_d: np.ndarray  # desired root_link rotation (3, 3)
    d_omega_d: np.ndarray  # desired angular velocity in the desired body frame, R_dᵀṘ_d = S(ω_d) [rad/s]
    d_omega_d_dot: np.ndarray  # its time derivative [rad/s²]
    d_omega_d_ddot: np.ndarray  # its second time derivative [rad/s³]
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
