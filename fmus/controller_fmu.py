"""The flight controller as an FMI 2.0 co-simulation FMU (pythonfmu slave ``JetcubController``).

One instance = one :class:`controller.laws.FlightController` (task-based or momentum-based) with
its built-in reference (hover, task1, task2, task3, chirp) and the robot URDF bundled in the FMU's
resources. Variables (value references in this order; the same names as the plant FMU's, so an
SSP or a master connects them by name):

Parameters (``fixed`` where a change would alter the problem's structure or the time base,
``tunable`` otherwise; a tunable change takes effect at the next fmi2DoStep):
  kind, reference, ref_I_p_G0_{x,y,z}, ref_default_rpy0, ref_rpy0_{roll,pitch,yaw},
  orientation_input, posture_schedule, period, c1_inertia, mapping, qp_form, posture_momentum_ff,
  I0_refreeze, momentum_angular_ff, eq16_omega (fixed);
  K_P_lin, c2, K_D_auto, K_D_{ij}, K_O_{ij}, K_P_postural_<joint>, s_r_<joint>, lambda_p,
  lambda_m, lambda_s, W_{ij}, u1_max, u2_max, c0, c1, pinv_damping, joint_limit_margin, qp_eps,
  qp_max_iter (tunable). Every field of :class:`controller.params.ControllerParams` has one.
Inputs (paper convention, inertial frame I): I_p_B_{x,y,z}, I_q_B_{x,y,z,w} (quaternion of
  I_R_B, normalised here) or I_R_B_{11..33} (row-major; used if orientation_input = "matrix"),
  I_v_B_{x,y,z}, I_omega_B_{x,y,z}, s_<joint>, ds_<joint> (25 each), T_<jet> (4).
Outputs: u1_<jet> = dT*/dt, u2_<joint> = ds*/dt; diagnostics (QP status, iterations, solve
  time, bound activity, residual of (20), singular values of [A B̄] and J̄_ω^s, Lemma 1's V,
  V1..V3, V̇ (22) and (23), h̃_ω, h̃̇_ω, skv, residual of (15), inertia drift, V_m, CoM error);
  the reference the step used (ref_*: CoM position and velocity, I_R_d as quaternion and matrix,
  the scenario attitude, omega_d), so a master need not evaluate it again.

Timing (FMI 2.0 §4.2.2): fmi2DoStep(t_k, h) requires h = ``period`` and t_k = start + k·period;
it reads the inputs set before the call (the plant state at t_k), evaluates the reference at
τ_k = k·period (scenario time since the start), runs one control step and sets the outputs to
its result: after fmi2DoStep(t_k, h) the outputs are the command computed from the state at t_k
(zero computation delay; the outputs do not depend on inputs between steps). Before the first
step u1 = u2 = 0, qp_status = -1 and ref_* is the reference at τ = 0.

Orientation input: the quaternion is the documented interface; ``orientation_input = "matrix"``
takes I_R_B itself. A quaternion round trip changes I_R_B by ~1e-16, and the closed loop
amplifies that (OSQP's tolerance-based termination makes it non-smooth): the matrix input is
what makes an FMU run bit-identical to the in-process loop.

Build: ``fmus.build.build_all(urdf)``; the slave's module name carries a hash of the bundled
sources, so two builds can live in one process (pythonfmu caches slave modules in sys.modules).
"""

from __future__ import annotations

import importlib
import json
from dataclasses import fields
from pathlib import Path

import numpy as np


def _project(module: str):
    """A jetcub module: the copy bundled in this FMU's resources when running as an FMU (the
    build writes jetcub_bundle.json next to the script), else the project's own. (The same lines
    stand in plant_fmu.py: the bundle must be found before any project module can be imported.)"""
    meta = Path(__file__).with_name("jetcub_bundle.json")
    prefix = json.loads(meta.read_text())["package"] + "." if meta.is_file() else ""
    return importlib.import_module(prefix + module)


_layer = _project("fmus.fmi_layer")
_laws = _project("controller.laws")
_model = _project("controller.model")
_params = _project("controller.params")
_refs = _project("controller.references")
_frames = _project("controller.frames")
_posture = _project("controller.posture")

Group, Fmi2Slave, SlaveError = _layer.Group, _layer.Fmi2Slave, _layer.SlaveError
from pythonfmu import DefaultExperiment  # noqa: E402

REAL, INTEGER, BOOLEAN, STRING = _layer.REAL, _layer.INTEGER, _layer.BOOLEAN, _layer.STRING
P, IN, OUT = _layer.PARAMETER, _layer.INPUT, _layer.OUTPUT
FIXED, TUNABLE, DISCRETE, CONTINUOUS = _layer.FIXED, _layer.TUNABLE, _layer.DISCRETE, _layer.CONTINUOUS
EXACT, CALCULATED = _layer.EXACT, _layer.CALCULATED

XYZ = ("x", "y", "z")
QUAT = ("x", "y", "z", "w")
RPY = ("roll", "pitch", "yaw")
ORIENTATION_INPUTS = ("quaternion", "matrix")
#: bundled file names
URDF_NAME = "robot.urdf"
#: QPs replayed into a restored solver (two reproduce the solver's state exactly; one spare)
QP_HISTORY = 3


def matrix_labels(n: int) -> tuple[str, ...]:
    """Row-major element labels '11', '12', ... of an n x n matrix (1-based)."""
    return tuple(f"{i}{j}" for i in range(1, n + 1) for j in range(1, n + 1))


_123456, _123 = ("1", "2", "3", "4", "5", "6"), ("1", "2", "3")
_I0_LABELS = ("xx", "xy", "xz", "yx", "yy", "yz", "zx", "zy", "zz")
#: DIAGNOSTICS labels standing for the model's jet names or joint names (see diagnostic_labels)
JETS, JOINTS = ("<jets>",), ("<joints>",)
#: The step's diagnostics as outputs: (controller.laws.Diagnostics field, FMU variable prefix, labels,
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


def diagnostic_labels(labels, joint_names, jet_names) -> tuple[str, ...]:
    """The labels of a DIAGNOSTICS entry: its own, or the jet or joint names for JETS, JOINTS."""
    if labels == JETS:
        return tuple(jet_names)
    if labels == JOINTS:
        return tuple(joint_names)
    return tuple(labels)


#: (field, prefix, scalar cast or None for an array): how a step writes DIAGNOSTICS
_DIAGNOSTICS_WRITE = tuple((f, p, None if labels else {REAL: float, INTEGER: int, BOOLEAN: bool}[t])
                           for f, p, labels, t, *_ in DIAGNOSTICS)
_DIAGNOSTICS_ARRAYS = tuple(f for f, _, cast in _DIAGNOSTICS_WRITE if cast is None)
_DIAGNOSTICS_SCALARS = tuple(w for w in _DIAGNOSTICS_WRITE if w[2] is not None)
#: the reference outputs, in the order _write_reference fills them
_REFERENCE_OUTPUTS = ("ref_I_p_G", "ref_I_v_G", "ref_I_q_d", "ref_d_omega_d", "ref_I_R_d", "ref_rpy")


def controller_groups(joint_names, jet_names, home) -> list:
    """Every variable of the controller FMU (value references in this order)."""
    d = _params.ControllerParams()
    J, K = tuple(joint_names), tuple(jet_names)
    refs = tuple(sorted(_refs.REFERENCES))

    def p(prefix, labels, t, var, desc, unit=None, start=0.0, **kw):
        return Group(prefix, labels, t, P, var, desc, unit, start, **kw)

    def o(prefix, labels, t, desc, unit=None, start=0.0, initial=EXACT, **kw):
        return Group(prefix, labels, t, OUT, DISCRETE, desc, unit, start, initial, **kw)

    ref_params = ("reference", "ref_I_p_G0", "ref_default_rpy0", "ref_rpy0")
    return [
        # --- parameters: structure and time base (fixed) ----------------------------------
        p("kind", (), STRING, FIXED, "controller law: 'task-based' (paper Sec. III, Lemma 1) or 'momentum-based' "
          "(Sec. II C-D)", start=d.kind, choices=_params.CONTROLLER_KINDS),
        p("reference", (), STRING, FIXED, "built-in reference (controller.references): " + ", ".join(refs),
          start="task1", choices=refs),
        p("ref_I_p_G0", XYZ, REAL, FIXED, "reference CoM position at t = 0, {label} component [m], inertial frame I",
          "m", start=(0.0, 0.0, 5.0)),
        p("ref_default_rpy0", (), BOOLEAN, FIXED, "true: the reference's default start attitude (zeros; pitch "
          "-60 deg for task2/task3); false: ref_rpy0_*", start=True),
        p("ref_rpy0", RPY, REAL, FIXED, "reference start attitude, {label} [rad], scenario ZYX angles of the "
          "root_link (controller.references)", "rad"),
        p("orientation_input", (), STRING, FIXED, "base orientation input used: 'quaternion' (I_q_B_*) or "
          "'matrix' (I_R_B_*, bit-exact)", start="quaternion", choices=ORIENTATION_INPUTS),
        p("posture_schedule", (), BOOLEAN, FIXED, "true: the postural reference follows the reference pitch, "
          "s_r(pitch) = w s_r_* + (1 - w) home, w = clip(pitch / pitch(0), 0, 1) (the in-process loop's "
          "PostureSchedule for a trimmed, non-level start); false: s_r = s_r_*", start=False),
        p("period", (), REAL, FIXED, "control period [s] = the only communication step size accepted; 0.01 in "
          "the paper", "s", start=d.period, min=1e-4, max=0.1),
        p("c1_inertia", (), STRING, FIXED, "inertia multiplying c1 in (18a): 'I0' (proof of Lemma 1) or 'paper' "
          "(^{G[B]}I as printed)", start=d.c1_inertia, choices=_params.C1_INERTIA),
        p("mapping", (), STRING, FIXED, "G[B] -> G[I] map of the angular momentum acceleration (Remark after (20)): "
          "'exact' or 'paper'", start=d.mapping, choices=_params.MAPPING),
        p("qp_form", (), STRING, FIXED, "variables of the task-based QP (7): 'u2' ((u1, u2) with (16) as 3 equality "
          "rows) or 'u3' ((u1, u3) as printed, u2 = u2_bias + N u3)", start=d.qp_form, choices=_params.QP_FORM),
        p("posture_momentum_ff", (), BOOLEAN, FIXED, "true: feed forward the angular momentum the joints carry while "
          "a scheduled s_r(t) moves, (15')/(16'); false: the paper as printed", start=d.posture_momentum_ff),
        p("I0_refreeze", (), BOOLEAN, FIXED, "true: ^{G[B]}I_0 re-frozen to ^{G[B]}I while the desired attitude is at "
          "rest (task-based); false: frozen at the first step, as in (15)", start=d.I0_refreeze),
        p("momentum_angular_ff", (), BOOLEAN, FIXED, "momentum-based: true: desired angular momentum R_d I_0 omega_d "
          "with its derivatives (a rigid body following R_d(t)); false: zero, as Sec. II D assumes a constant R_d",
          start=d.momentum_angular_ff),
        p("eq16_omega", (), STRING, FIXED, "angular velocity in (16): 'momentum' (I_0^-1 ^{G[B]}h_w) or 'measured'",
          start=d.eq16_omega, choices=_params.EQ16_OMEGA),
        # --- parameters: gains, weights, bounds (tunable) ----------------------------------
        p("K_P_lin", (), REAL, TUNABLE, "K_P linear block K_Pl, eq. (19): K_P = blkdiag(K_P_lin 1_3, c2 1_3) [1/s2]",
          "1/s2", start=d.K_P_lin),
        p("c2", (), REAL, TUNABLE, "angular block K_Pw = c2 1_3 of K_P, momentum-based law [1/s2]", "1/s2",
          start=d.c2),
        p("K_D_auto", (), BOOLEAN, TUNABLE, "true: K_D = 2 sqrt(K_P) (K_D_* ignored); false: K_D_*", start=True),
        p("K_D", matrix_labels(6), REAL, TUNABLE, "K_D element {label} (row, column) of eq. (5) [1/s], used if "
          "K_D_auto = false; symmetric positive definite", "1/s", start=d.K_D.ravel()),
        p("K_O", matrix_labels(6), REAL, TUNABLE, "K_O element {label} (row, column) of eq. (5) [s]; symmetric "
          "positive definite", "s", start=d.K_O.ravel()),
        p("K_P_postural", J, REAL, TUNABLE, "postural gain K_P^p of joint {label}, eq. (6) [1/s]", "1/s",
          start=d.K_P_postural),
        p("s_r", J, REAL, TUNABLE, "postural reference of joint {label}, eq. (6) [rad]", "rad", start=home),
        p("lambda_p", (), REAL, TUNABLE, "postural-task weight lambda_p of eq. (7) [1]", "1", start=d.lambda_p),
        p("lambda_m", (), REAL, TUNABLE, "momentum-task weight lambda_m of eq. (7) [1]", "1", start=d.lambda_m),
        p("lambda_s", (), REAL, TUNABLE, "joint-velocity regularisation weight lambda_s of eq. (7) [1]", "1",
          start=d.lambda_s),
        p("W", matrix_labels(4), REAL, TUNABLE, "thrust-rate weight W element {label} of eq. (7) [s2/N2]; "
          "symmetric positive definite", "s2/N2", start=d.W.ravel()),
        p("u1_max", (), REAL, TUNABLE, "bound |u1| <= u1_max of (7b) [N/s]", "N/s", start=d.u1_max),
        p("u2_max", (), REAL, TUNABLE, "bound |u2| <= u2_max of (7b) [rad/s]", "rad/s", start=d.u2_max),
        p("c0", (), REAL, TUNABLE, "gain c0 of (18a) [1/s]", "1/s", start=d.c0),
        p("c1", (), REAL, TUNABLE, "gain c1 of (18a) [1/s]", "1/s", start=d.c1),
        p("pinv_damping", (), REAL, TUNABLE,
          "damping eps of the pseudo-inverse of J_bar_w^s in (16) [kg.m2]; 0 = exact", "kg.m2", start=d.pinv_damping),
        p("joint_limit_margin", (), REAL, TUNABLE, "joints are kept this far inside their limits by the u2 bounds "
          "[rad]", "rad", start=d.joint_limit_margin),
        p("qp_eps", (), REAL, TUNABLE, "OSQP absolute and relative tolerance [1]", "1", start=d.qp_eps),
        p("qp_max_iter", (), INTEGER, TUNABLE, "OSQP iteration cap", start=d.qp_max_iter),
        # --- inputs: the measured state (paper convention, inertial frame I) ----------------
        Group("I_p_B", XYZ, REAL, IN, CONTINUOUS, "base (root_link) position I_p_B, {label} component [m], "
              "inertial frame I", "m"),
        Group("I_q_B", QUAT, REAL, IN, CONTINUOUS, "base orientation I_R_B as a quaternion, {label} component "
              "(x, y, z, w) [1], normalised by the FMU; used if orientation_input = 'quaternion'", "1",
              start=(0.0, 0.0, 0.0, 1.0)),
        Group("I_R_B", matrix_labels(3), REAL, IN, CONTINUOUS, "base rotation matrix I_R_B element {label} (row, "
              "column) [1], maps B to I coordinates; used if orientation_input = 'matrix'", "1",
              start=np.eye(3).ravel()),
        Group("I_v_B", XYZ, REAL, IN, CONTINUOUS, "base linear velocity I_v_B, {label} component [m/s], inertial "
              "frame I", "m/s"),
        Group("I_omega_B", XYZ, REAL, IN, CONTINUOUS, "base angular velocity I_omega_B, {label} component [rad/s], "
              "inertial frame I axes", "rad/s"),
        Group("s", J, REAL, IN, CONTINUOUS, "position of joint {label} [rad]", "rad", start=home),
        Group("ds", J, REAL, IN, CONTINUOUS, "velocity of joint {label} [rad/s]", "rad/s"),
        Group("T", K, REAL, IN, CONTINUOUS, "thrust of jet {label} [N], along its thrust axis", "N"),
        # --- outputs: the command ------------------------------------------------------------
        o("u1", K, REAL, "u1 = dT*/dt, thrust-rate command of jet {label} [N/s]", "N/s"),
        o("u2", J, REAL, "u2 = ds*/dt, velocity command of joint {label} [rad/s]", "rad/s"),
        # --- outputs: diagnostics of the step (one group per Diagnostics field, see DIAGNOSTICS)
        *[o(prefix, diagnostic_labels(labels, J, K), t, desc, unit, start=start)
          for _, prefix, labels, t, unit, desc, start in DIAGNOSTICS],
        # --- outputs: the reference used in the step (calculated from the reference parameters)
        o("ref_I_p_G", XYZ, REAL, "reference CoM position I_p_G^d, {label} component [m], inertial frame I", "m",
          initial=CALCULATED, depends=ref_params),
        o("ref_I_v_G", XYZ, REAL, "reference CoM velocity, {label} component [m/s], inertial frame I", "m/s",
          initial=CALCULATED, depends=ref_params),
        o("ref_I_q_d", QUAT, REAL, "desired base orientation I_R_d as a quaternion, {label} component (x, y, z, w) "
          "[1]", "1", initial=CALCULATED, depends=ref_params),
        o("ref_d_omega_d", XYZ, REAL, "desired angular velocity omega_d, {label} component [rad/s], desired body "
          "frame d", "rad/s", initial=CALCULATED, depends=ref_params),
        o("ref_I_R_d", matrix_labels(3), REAL, "desired base rotation matrix I_R_d element {label} (row, column) [1]",
          "1", initial=CALCULATED, depends=ref_params),
        o("ref_rpy", RPY, REAL, "desired scenario attitude, {label} [rad] (unwrapped ZYX angles, "
          "controller.references)", "rad", initial=CALCULATED, depends=ref_params),
    ]


def parameter_values(params, model) -> dict[str, object]:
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


def encode_dataclass(obj) -> dict:
    """A dataclass of arrays / None / numbers as JSON-able data (exact floats)."""
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            out[f.name] = {"array": [float(x) for x in v.ravel()], "shape": list(v.shape)}
        elif isinstance(v, (bool, np.bool_)):
            out[f.name] = bool(v)
        elif isinstance(v, (int, np.integer)):
            out[f.name] = int(v)
        elif isinstance(v, (float, np.floating)):
            out[f.name] = float(v)
        elif v is None:
            out[f.name] = None
        else:
            raise SlaveError(f"cannot serialize field '{f.name}' of type {type(v).__name__}")
    return out


def _encode_value(v):
    if isinstance(v, np.ndarray):
        return {"array": [float(x) for x in v.ravel()], "shape": list(v.shape)}
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def _decode_value(v):
    return np.array(v["array"], dtype=float).reshape(v["shape"]) if isinstance(v, dict) else v


def decode_dataclass(cls, data: dict):
    """Inverse of :func:`encode_dataclass`."""
    names = {f.name for f in fields(cls)}
    if set(data) != names:
        raise SlaveError(f"state fields {sorted(data)}; expected {sorted(names)}")
    return cls(**{k: _decode_value(v) for k, v in data.items()})


class JetcubController(Fmi2Slave):
    """The jet-powered iCub's flight controller (paper Sec. II-III) as an FMI 2.0 CS slave."""

    author = "jetcub"
    description = ("Flight controller of the jet-powered iCub (task-based, Lemma 1, or momentum-based): "
                   "inputs the measured state, outputs thrust-rate and joint-velocity commands")
    single_quantum = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        urdf = self.resource(URDF_NAME)
        self.model = _model.RobotModel(urdf)
        self.jet_names = [j.name for j in self.model.jets]
        for g in controller_groups(self.model.joint_names, self.jet_names, self.model.home):
            self.declare(g)
        self.default_experiment = DefaultExperiment(start_time=0.0, step_size=_params.ControllerParams().period)
        self.ctrl = self.state = self.reference = None
        self._qp_history, self._pending_qp = [], None  # the last QPs solved (see _record_qp)
        self._output_plan = None  # positions of a step's array outputs in the output buffer (first step)
        self.applied: dict | None = None
        self._preview_reference()

    # --- parameters ---------------------------------------------------------------------------
    def parameter_snapshot(self) -> dict:
        """All parameter values (JSON-able) keyed by group prefix."""
        out = {}
        for prefix, g in self.groups.items():
            if g.causality == P:
                v = self.values[prefix]
                out[prefix] = [float(x) for x in v] if isinstance(v, np.ndarray) else v
        return out

    def _controller_params(self, snap: dict):
        v = {k: (np.array(x, dtype=float) if isinstance(x, list) else x) for k, x in snap.items()}
        return _params.ControllerParams(
            kind=v["kind"], period=v["period"], K_P_lin=v["K_P_lin"], c2=v["c2"],
            K_D=None if v["K_D_auto"] else v["K_D"].reshape(6, 6), K_O=v["K_O"].reshape(6, 6),
            K_P_postural=v["K_P_postural"], s_r=v["s_r"], lambda_p=v["lambda_p"], lambda_m=v["lambda_m"],
            lambda_s=v["lambda_s"], W=v["W"].reshape(4, 4), u1_max=v["u1_max"], u2_max=v["u2_max"], c0=v["c0"],
            c1=v["c1"], c1_inertia=v["c1_inertia"], mapping=v["mapping"], eq16_omega=v["eq16_omega"],
            pinv_damping=v["pinv_damping"], joint_limit_margin=v["joint_limit_margin"], qp_eps=v["qp_eps"],
            qp_max_iter=int(v["qp_max_iter"]), qp_form=v["qp_form"], posture_momentum_ff=bool(v["posture_momentum_ff"]),
            I0_refreeze=bool(v["I0_refreeze"]), momentum_angular_ff=bool(v["momentum_angular_ff"]))

    def _make_reference(self, snap: dict):
        rpy0 = None if snap["ref_default_rpy0"] else np.array(snap["ref_rpy0"])
        return _refs.make_reference(snap["reference"], np.array(snap["ref_I_p_G0"]), rpy0)

    def _build(self, snap: dict) -> None:
        """Controller and reference from a parameter snapshot (raises ValueError naming the field).
        A controller whose QP set-up (kind, qp_form, qp_eps, qp_max_iter) is unchanged keeps the OSQP solver."""
        params = self._controller_params(snap)
        reference = self._make_reference(snap)
        ctrl = _laws.FlightController(self.model, params)
        old = self.ctrl
        if old is not None and all(snap[k] == self.applied[k] for k in ("kind", "qp_form", "qp_eps", "qp_max_iter")):
            ctrl.qp = old.qp  # same solver history: as if only the gains had changed in place
        else:
            self._record_qp(ctrl)
        self.ctrl, self.reference, self.applied, self.quantum = ctrl, reference, snap, params.period
        self.pitch0 = float(reference.sample(0.0).rpy[1])  # start pitch of the posture schedule [rad]

    @staticmethod
    def _sample(reference, tau: float):
        """The reference at scenario time tau [s] (held at its end like the in-process loop)."""
        return reference.sample(min(tau, reference.duration))

    def _write_reference(self, sample) -> None:
        x = self.values
        x["ref_I_p_G"][:] = sample.I_p_G
        x["ref_I_v_G"][:] = sample.I_v_G
        x["ref_I_q_d"][:] = _frames.R_to_quat_xyzw(sample.I_R_d)
        x["ref_d_omega_d"][:] = sample.d_omega_d
        x["ref_I_R_d"][:] = sample.I_R_d.ravel()
        x["ref_rpy"][:] = sample.rpy

    def _preview_reference(self) -> None:
        try:
            self._write_reference(self._sample(self._make_reference(self.parameter_snapshot()), 0.0))
        except ValueError:
            pass  # an invalid reference parameter is reported by fmi2ExitInitializationMode

    def preview(self) -> None:
        self._preview_reference()

    # --- FMI hooks ----------------------------------------------------------------------------
    def initialize(self) -> None:
        self._build(self.parameter_snapshot())
        self.state = self.ctrl.initial_state()
        self._write_reference(self._sample(self.reference, 0.0))

    def apply_tunables(self) -> None:
        snap = self.parameter_snapshot()
        fixed = [k for k, g in self.groups.items() if g.causality == P and g.variability == FIXED
                 and snap[k] != self.applied[k]]
        if fixed:  # cannot happen through fmi2Set* (rejected there); guards fmi2SetFMUstate mixes
            raise SlaveError(f"fixed parameters {fixed} differ from the initialised ones")
        self._build(snap)

    def _measurement(self):
        x = self.values
        if self.applied["orientation_input"] == "matrix":
            R = x["I_R_B"].reshape(3, 3).copy()
        else:
            q = x["I_q_B"]
            norm = float(np.linalg.norm(q))
            if not norm > 1e-6:
                raise SlaveError(f"input I_q_B = {q.tolist()} has norm {norm!r}; "
                                 "expected a unit quaternion (x, y, z, w)")
            R = _frames.quat_xyzw_to_R(q)
        return _laws.Measurement(x["I_p_B"].copy(), R, x["I_v_B"].copy(), x["I_omega_B"].copy(), x["s"].copy(),
                                 x["ds"].copy(), x["T"].copy())

    def _scheduled_s_r(self, tau: float):
        """RefPoint s_r at scenario time tau [s]: None (the constant s_r_*) without posture_schedule,
        else (s_r, ṡ_r, s̈_r, s⃛_r) of controller.posture.PostureSchedule (as the in-process loop)."""
        if not self.applied["posture_schedule"]:
            return None
        schedule = _posture.PostureSchedule(np.asarray(self.applied["s_r"], dtype=float), self.pitch0, self.model.home)
        return schedule.jets(self.reference.attitude_derivatives(min(tau, self.reference.duration))[1])

    def step(self, n_quanta: int) -> None:
        meas = self._measurement()
        tau = self.n * self.quantum  # scenario time since the start (the in-process loop's t_k = k period)
        sample = self._sample(self.reference, tau)
        s_r = self._scheduled_s_r(tau)
        ref = _laws.RefPoint(sample.I_p_G, sample.I_v_G, sample.I_a_G, sample.I_j_G, sample.I_R_d,
                             sample.d_omega_d, sample.d_omega_d_dot, sample.d_omega_d_ddot,
                             *((None,) if s_r is None else s_r))
        u1, u2, state, d = self.ctrl.step(self.state, meas, ref)
        # the outputs: u1, u2, the array diagnostics and the reference in one write of the output buffer
        arrays = [u1, u2]
        arrays += [getattr(d, field).ravel() for field in _DIAGNOSTICS_ARRAYS]
        arrays += [sample.I_p_G, sample.I_v_G, _frames.R_to_quat_xyzw(sample.I_R_d), sample.d_omega_d,
                   sample.I_R_d.ravel(), sample.rpy]
        out = np.concatenate(arrays)
        if self._output_plan is None:
            self._output_plan = self.output_positions(("u1", "u2", *(p for f, p, c in _DIAGNOSTICS_WRITE if c is None),
                                                       *_REFERENCE_OUTPUTS))
        if out.size != self._output_plan.size:
            raise SlaveError(f"the step's outputs have {out.size} values; expected {self._output_plan.size}")
        # commit (nothing above changed the instance but the solver's history, see _record_qp)
        self.state = state
        self._commit_qp()
        self.write_outputs(self._output_plan, out)
        x = self.values
        for field, prefix, cast in _DIAGNOSTICS_SCALARS:
            x[prefix] = cast(getattr(d, field))

    # --- the QP solver's history ----------------------------------------------------------------
    # ControllerState (integrals, ^{G[B]}I_0, warm start) does not determine a step completely:
    # OSQP's update path rescales the new data with the previous problem's scaling, so a solve
    # depends on the previous QPs' data at the round-off level (measured: a fresh and a continued
    # solver differ by 2e-11 N/s in u1 after 100 steps of Task 1; replaying the last QP leaves
    # 1e-11, the last two 0), and the closed loop amplifies that. The FMU state therefore carries
    # the last QP_HISTORY QPs, and a restored (fresh) solver replays them before the next step.
    def _record_qp(self, ctrl) -> None:
        solve = ctrl.qp.solve

        def recording_solve(*args, **kwargs):
            self._pending_qp = (args, kwargs)
            return solve(*args, **kwargs)

        ctrl.qp.solve = recording_solve
        self._qp_history, self._pending_qp = [], None

    def _commit_qp(self) -> None:
        if self._pending_qp is not None:
            self._qp_history = (self._qp_history + [self._pending_qp])[-QP_HISTORY:]
            self._pending_qp = None

    def save_state(self) -> dict:
        history = [{"args": [_encode_value(a) for a in args], "kwargs": {k: _encode_value(v) for k, v in kw.items()}}
                   for args, kw in self._qp_history]
        return {"controller_state": encode_dataclass(self.state), "applied": self.applied, "qp_history": history}

    def load_state(self, state: dict) -> None:
        self.ctrl = None  # a fresh solver, primed below
        self._build(state["applied"])
        self.state = decode_dataclass(_laws.ControllerState, state["controller_state"])
        for call in state["qp_history"]:  # replay: the fresh solver gets the saved one's history
            self.ctrl.qp.solve(*[_decode_value(a) for a in call["args"]],
                               **{k: _decode_value(v) for k, v in call["kwargs"].items()})
        self._pending_qp = None
        self._qp_history = [([_decode_value(a) for a in c["args"]],
                             {k: _decode_value(v) for k, v in c["kwargs"].items()})
                            for c in state["qp_history"]]

