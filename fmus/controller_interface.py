"""The controller FMU's interface tables: its diagnostic outputs and the parameter values of a ControllerParams.

- :data:`DIAGNOSTICS`: one output group per field of the controller's Diagnostics; the table
  ``fmus.controller_fmu`` declares the diagnostic outputs from and writes them by;
- :func:`parameter_values`: the FMU parameter values that reproduce a ControllerParams.

Masters (verification.loops) use them for the variable names and values; this module imports
neither pythonfmu nor (at run time) the controller package, so it can be bundled in the FMU.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from .fmi_declarations import BOOLEAN, INTEGER, REAL, XYZ, matrix_labels

if TYPE_CHECKING:
    from controller.model import RobotModel
    from controller.params import ControllerParams

_123456, _123 = ("1", "2", "3", "4", "5", "6"), ("1", "2", "3")
_I0_LABELS = ("xx", "xy", "xz", "yx", "yy", "yz", "zx", "zy", "zz")
#: DIAGNOSTICS labels standing for the model's jet names or joint names (see diagnostic_labels)
JETS, JOINTS = ("<jets>",), ("<joints>",)
#: The step's diagnostics as outputs: (controller.signals.Diagnostics field, FMU variable prefix, labels,
#: type, unit, description, start). Every field but qp_status_text is here (a test checks it).
DIAGNOSTICS = (
    ("qp_status", "qp_status", (), INTEGER, None, "QP (7) status: 0 solved, 1 failed (safe input applied), -1 no "
     "step yet", -1),
    ("qp_iterations", "qp_iterations", (), INTEGER, None, "OSQP iterations of the step", 0),
    ("qp_solve_time_s", "qp_solve_time_s", (), REAL, "s", "wall time of the OSQP call [s] (not deterministic)", 0.0),
    ("u_bounds_active", "bounds_active", (), BOOLEAN, None, "some bound of (7b) has a nonzero OSQP dual (it changes "
     "the optimum)", False),
    ("residual", "eq20_residual", (), REAL, None, "residual |sigma_bar + A u1 + B_bar u3| of (20) (task-based) or "
     "|sigma + A u1 + B u2| (momentum-based) at the applied input [mixed N/s, N m/s]", 0.0),
    ("sv_A_B", "sv_A_B", _123456, REAL, None, "singular value {label} (descending) of [A B_bar] (task-based) or [A B]; "
     "sv_A_B_6 = sigma_min [mixed units]", 0.0),
    ("sv_Jw", "sv_Jw", _123, REAL, "kg.m2", "singular value {label} (descending) of J_bar_w^s, eq. (14) [kg.m2]", 0.0),
    ("V", "V", (), REAL, None, "Lyapunov function V of (21), task-based [consistent units] (NaN for momentum-based)",
     0.0),
    ("V1", "V1", (), REAL, None, "V1 = (c0+c1)/2 tr(1 - R_d^T R) of (21) [consistent units, as V] (NaN for "
     "momentum-based)", 0.0),
    ("V2", "V2", (), REAL, None, "V2 = (c0+c1)/2 h_tilde^T I_0^-1 h_tilde of (21) [consistent units, as V] (NaN for "
     "momentum-based)", 0.0),
    ("V3", "V3", (), REAL, None, "V3 = |h_tilde_dot + skv + h_tilde|^2 / 2 of (21) [consistent units, as V] (NaN for "
     "momentum-based)", 0.0),
    ("Vdot", "Vdot", (), REAL, None, "dV/dt of (22) with the measured omega_tilde [consistent units, V per s] (NaN "
     "for momentum-based)", 0.0),
    ("Vdot_closed", "Vdot_closed", (), REAL, None, "dV/dt closed form (23), <= 0 by Lemma 1 [consistent units, V per "
     "s] (NaN for momentum-based)", 0.0),
    ("h_tilde_w", "G_B_h_tilde_w", XYZ, REAL, "kg.m2/s", "angular momentum error h_tilde_w, {label} component "
     "[kg.m2/s], frame G[B] (NaN for momentum-based)", 0.0),
    ("h_tilde_w_dot", "G_B_h_tilde_w_dot", XYZ, REAL, "N.m", "its rate h_tilde_w_dot, {label} component [N.m], frame "
     "G[B] (NaN for momentum-based)", 0.0),
    ("skv", "skv", XYZ, REAL, "1", "skv = (skew(R_d^T R))^vee of (18b), {label} component [1] (NaN for "
     "momentum-based)", 0.0),
    ("eq15_residual", "eq15_residual", (), REAL, "kg.m2/s", "|^{G[B]}h_w - I_0 ^B omega_B|, residual of (15) "
     "[kg.m2/s] (NaN for momentum-based)", 0.0),
    ("G_B_h_w", "G_B_h_w", XYZ, REAL, "kg.m2/s", "angular momentum ^{G[B]}h_w, {label} component [kg.m2/s], frame "
     "G[B] (NaN for momentum-based)", 0.0),
    ("G_B_h_w_dot", "G_B_h_w_dot", XYZ, REAL, "N.m", "its rate R^T [0 1] A T - S(omega) h_w, {label} component [N.m], "
     "frame G[B] (NaN for momentum-based)", 0.0),
    ("G_B_I0", "G_B_I0", _I0_LABELS, REAL, "kg.m2", "locked inertia I_0 of this step, element {label} (row-major) "
     "[kg.m2], frame G[B] (eq. 15; re-frozen while the desired attitude is at rest if I0_refreeze)", 0.0),
    ("G_B_I", "G_B_I", _I0_LABELS, REAL, "kg.m2", "locked inertia ^{G[B]}I(s) of this step, element {label} "
     "(row-major) [kg.m2], frame G[B]", 0.0),
    ("inertia_drift", "inertia_drift", (), REAL, "kg.m2", "|^{G[B]}I - ^{G[B]}I_0|_F, locked-inertia drift [kg.m2]",
     0.0),
    ("Vm", "Vm", (), REAL, None, "momentum-based Lyapunov function V_m [consistent units]", 0.0),
    ("com_error", "I_p_G_error", XYZ, REAL, "m", "CoM error I_p_G - I_p_G^d, {label} component [m], inertial frame I",
     0.0),
    ("u1_qp", "qp_u1", JETS, REAL, "N/s", "the QP's thrust-rate solution for jet {label} before the final clip to "
     "the bounds [N/s] (NaN when the QP failed and the safe input was applied)", 0.0),
    ("u2_qp", "qp_u2", JOINTS, REAL, "rad/s", "the QP's velocity solution for joint {label} before the final clip to "
     "the bounds [rad/s] (NaN when the QP failed)", 0.0),
    ("u1_qp_tol", "qp_u1_tol", JETS, REAL, "N/s", "how far OSQP's termination criterion lets the QP's thrust-rate "
     "solution for jet {label} lie outside its bound [N/s] (NaN when the QP failed)", 0.0),
    ("u2_qp_tol", "qp_u2_tol", JOINTS, REAL, "rad/s", "how far OSQP's termination criterion lets the QP's velocity "
     "solution for joint {label} lie outside its bound [rad/s] (NaN when the QP failed)", 0.0),
    ("residual_w_held", "eq20_residual_w_held", (), REAL, "N.m/s", "angular error of (19d) of the previous step's "
     "command against this step's target: what the held command leaves at the end of its hold [N.m/s] "
     "(task-based; NaN at the first step and for momentum-based)", 0.0),
    ("hddot_star", "G_B_hddot_star", XYZ, REAL, "N.m/s", "Lemma 1's command (18a) ^{G[B]}h_w'' , {label} component "
     "[N.m/s], frame G[B] (NaN for momentum-based)", 0.0),
    ("V_plus", "V_plus", (), REAL, None, "V of (21) just after the step's joint-velocity change (base rate from (14) "
     "with the applied u2) [consistent units] (NaN for momentum-based)", 0.0),
    ("V3_plus", "V3_plus", (), REAL, None, "V3 of (21) just after the step's joint-velocity change [consistent "
     "units] (NaN for momentum-based)", 0.0),
    ("Vdot_closed_plus", "Vdot_closed_plus", (), REAL, None, "V-dot (23) just after the step's joint-velocity change "
     "[consistent units, V per s] (NaN for momentum-based)", 0.0),
    ("eq15_residual_plus", "eq15_residual_plus", (), REAL, "kg.m2/s", "residual of (15) just after the step's "
     "joint-velocity change [kg.m2/s] (NaN for momentum-based)", 0.0),
    ("residual_w", "eq20_residual_w", (), REAL, "N.m/s", "angular rows of the residual of (20) (task-based: the "
     "error of (19d) in ^{G[I]}h_w'' [N.m/s]) or of (5) (momentum-based) at the applied input", 0.0),
)


def diagnostic_labels(labels: Sequence[str], joint_names: Iterable[str], jet_names: Iterable[str]) -> tuple[str, ...]:
    """The labels of a DIAGNOSTICS entry: its own, or the jet or joint names for JETS, JOINTS."""
    if labels == JETS:
        return tuple(jet_names)
    if labels == JOINTS:
        return tuple(joint_names)
    return tuple(labels)


#: (field, prefix, scalar cast or None for an array): how a step writes DIAGNOSTICS
DIAGNOSTICS_WRITE: tuple[tuple[str, str, type | None], ...] = tuple(
    (f, p, None if labels else {REAL: float, INTEGER: int, BOOLEAN: bool}[t]) for f, p, labels, t, *_ in DIAGNOSTICS)
#: the Diagnostics fields written as arrays (in DIAGNOSTICS order), and (field, prefix, cast) of the scalars
DIAGNOSTICS_ARRAYS = tuple(f for f, _, cast in DIAGNOSTICS_WRITE if cast is None)
DIAGNOSTICS_SCALARS = tuple((f, p, cast) for f, p, cast in DIAGNOSTICS_WRITE if cast is not None)


def parameter_values(params: ControllerParams, model: RobotModel) -> dict[str, object]:
    """The FMU parameter values {variable name: value} that reproduce ``params``
    (a ControllerParams; s_r None = the model's home posture) exactly."""
    joints = model.joint_names
    values = {"kind": params.kind, "period": float(params.period), "K_P_lin": float(params.K_P_lin),
              "c2": float(params.c2), "K_D_auto": False, "lambda_p": float(params.lambda_p),
              "lambda_m": float(params.lambda_m), "lambda_s": float(params.lambda_s), "u1_max": float(params.u1_max),
              "u2_max": float(params.u2_max), "c0": float(params.c0), "c1": float(params.c1),
              "c1_inertia": params.c1_inertia, "mapping": params.mapping, "eq16_omega": params.eq16_omega,
              "pinv_damping": float(params.pinv_damping), "joint_limit_margin": float(params.joint_limit_margin),
              "qp_eps": float(params.qp_eps), "qp_max_iter": int(params.qp_max_iter), "qp_form": params.qp_form,
              "posture_momentum_ff": bool(params.posture_momentum_ff), "I0_refreeze": bool(params.I0_refreeze),
              "momentum_angular_ff": bool(params.momentum_angular_ff)}
    for prefix, M, n in (("K_D", params.K_D, 6), ("K_O", params.K_O, 6), ("W", params.W, 4)):
        values.update(zip((f"{prefix}_{lab}" for lab in matrix_labels(n)), map(float, np.asarray(M).ravel())))
    s_r = model.home if params.s_r is None else params.s_r
    values.update({f"K_P_postural_{j}": float(v) for j, v in zip(joints, params.K_P_postural)})
    values.update({f"s_r_{j}": float(v) for j, v in zip(joints, s_r)})
    return values
