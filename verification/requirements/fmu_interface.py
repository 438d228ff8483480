"""The controller-FMU contract of jetcub's suite, as data, and its checker.

Any FMI 2.0 co-simulation FMU that declares the variables below can be flown by the suite
against the DART plant (docs/fmu-interface.md is the prose of this module: keep them together).

- :data:`REQUIRED_INPUTS`, :data:`REQUIRED_OUTPUTS`: what every controller FMU must declare
  (Real; causality input / output; the unit given, compared through the modelDescription's
  UnitDefinitions by SI base exponents, factor 1, offset 0).
- :data:`OPTIONAL_INPUTS`: the rotation-matrix orientation input ``I_R_B_*``, used when the FMU
  also declares the parameter ``orientation_input`` (values ``"quaternion"`` / ``"matrix"``).
- :data:`REFERENCE_INPUTS`: the scenario reference of each control step (CoM position, velocity,
  acceleration and jerk in I; R_d as a quaternion; omega_d and its two derivatives in the desired
  body frame d: controller.references.RefSample). All or nothing. An FMU with them is fed the
  suite's reference and flies every scenario; an FMU without them needs the String parameter
  ``reference`` naming one of :data:`BUILT_IN_REFERENCES` (its start value is checked), which the
  suite sets to each scenario.
- :data:`OPTIONAL_OUTPUTS`: diagnostics, grouped by the Trace row (reports.trace.Trace) they
  fill; :data:`ROW_OUTPUTS` maps a row to its FMU variables (row ``"u1_qp"`` <- outputs
  ``qp_u1_<jet>``). A row without its outputs is missing from the run; the requirements that
  need it (:data:`REQUIREMENT_NEEDS`) are then ``n/a`` naming the missing outputs, unless the
  master can fill the row itself (``Spec.fallback``).
- :data:`PARAMETERS`: what the suite may set (scenario, orientation input, control period,
  postural reference, gains) — each optional, checked when present.
- The communication step: :data:`STEP_SIZE` = 0.01 s, declared by DefaultExperiment
  ``stepSize`` and/or the parameter ``period`` (start value); both, when present, must be 0.01 s.

``check_interface(fmu, joint_names, jet_names)`` lists every problem (empty = conforming);
``available_optional(fmu)`` says which optional rows the FMU fills; ``has_reference_inputs(fmu)``
whether the suite feeds it the reference; ``not_applicable(fmu)`` which requirements cannot be
judged for it and why; ``fmu_provenance(fmu)`` identifies the file.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

from controller.references import REFERENCES
from verification.loops.imperfections import AXES

REAL, INTEGER, BOOLEAN, STRING = "Real", "Integer", "Boolean", "String"
INPUT, OUTPUT, PARAMETER = "input", "output", "parameter"
#: the communication step size the suite steps every controller FMU with [s]
STEP_SIZE = 0.01
#: tolerance on step sizes [s] (1 ns, as fmus.fmi_layer.TIME_TOL)
TIME_TOL = 1e-9
#: label placeholders: one variable per controlled joint / per jet, named by it
JOINTS, JETS = "<joint>", "<jet>"
XYZ, QUAT, RPY = ("x", "y", "z"), ("x", "y", "z", "w"), ("roll", "pitch", "yaw")
MAT3 = tuple(f"{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
I0_LABELS = ("xx", "xy", "xz", "yx", "yy", "yz", "zx", "zy", "zz")

#: SI base-unit exponents (FMI 2.0 §2.2.2 BaseUnit) of the contract's units
UNITS: dict[str, dict[str, int]] = {
    "1": {}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2}, "N/s": {"kg": 1, "m": 1, "s": -3}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/s": {"kg": 1, "m": 2, "s": -3}, "kg.m2": {"kg": 1, "m": 2}, "kg.m2/s": {"kg": 1, "m": 2, "s": -1},
    "s": {"s": 1}, "1/s": {"s": -1}, "1/s2": {"s": -2}, "m/s2": {"m": 1, "s": -2}, "m/s3": {"m": 1, "s": -3},
    "rad/s2": {"rad": 1, "s": -2}, "rad/s3": {"rad": 1, "s": -3},
}
#: the scenarios the suite flies, i.e. the values a controller FMU's parameter ``reference`` may name
#: (controller.references; the shipped controller has all of them built in)
BUILT_IN_REFERENCES: tuple[str, ...] = tuple(REFERENCES)
_BASE = ("kg", "m", "rad", "s", "A", "K", "mol", "cd")  # the order units are written in

_INPUT_VARIABILITY = ("continuous", "discrete")
_OUTPUT_VARIABILITY = ("continuous", "discrete")
_PARAMETER_VARIABILITY = ("fixed", "tunable")


@dataclass(frozen=True)
class Spec:
    """A block of FMU variables ``f"{prefix}_{label}"`` (``prefix`` alone without labels).

    ``labels``: a tuple, or :data:`JOINTS` / :data:`JETS` (one variable per joint / jet name).
    ``unit``: a key of :data:`UNITS`, or None (mixed units: no unit required). ``rows``: the
    Trace rows the outputs fill. ``group``: what they are about (for the docs and summaries).
    ``fallback``: how the master fills the rows without these outputs ('' = it cannot).
    ``values``: allowed values of a String parameter (documentation)."""

    prefix: str
    labels: tuple[str, ...] | str
    type: str
    causality: str
    unit: str | None
    description: str
    rows: tuple[str, ...] = ()
    group: str = ""
    fallback: str = ""
    values: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.unit is not None and self.unit not in UNITS:
            raise ValueError(f"Spec '{self.prefix}': unit {self.unit!r} is not in UNITS")

    def names(self, joint_names=(), jet_names=()) -> list[str]:
        labels = self.resolved_labels(joint_names, jet_names)
        return [f"{self.prefix}_{x}" for x in labels] if labels else [self.prefix]

    def resolved_labels(self, joint_names=(), jet_names=()) -> tuple[str, ...]:
        if self.labels == JOINTS:
            return tuple(joint_names)
        if self.labels == JETS:
            return tuple(jet_names)
        return tuple(self.labels)

    @property
    def pattern(self) -> str:
        """The variable names as a pattern: 'qp_u1_<jet>', 'I_q_B_{x,y,z,w}', 'qp_status'."""
        if self.labels in (JOINTS, JETS):
            return f"{self.prefix}_{self.labels}"
        if self.labels:
            return f"{self.prefix}_{{{','.join(self.labels)}}}"
        return self.prefix


def _i(prefix, labels, unit, description):
    return Spec(prefix, labels, REAL, INPUT, unit, description)


#: every controller FMU's inputs (the plant state at t_k; frames: I inertial, z up, gravity -z)
REQUIRED_INPUTS: tuple[Spec, ...] = (
    _i("I_p_B", XYZ, "m", "base (root_link) position, inertial frame I"),
    _i("I_q_B", QUAT, "1", "base orientation I_R_B (maps base to inertial coordinates) as a unit quaternion "
       "(x, y, z, w); the suite sends w >= 0"),
    _i("I_v_B", XYZ, "m/s", "base linear velocity d/dt I_p_B, inertial frame I"),
    _i("I_omega_B", XYZ, "rad/s", "base angular velocity, inertial frame I axes (not body axes)"),
    _i("s", JOINTS, "rad", "position of each controlled joint"),
    _i("ds", JOINTS, "rad/s", "velocity of each controlled joint"),
    _i("T", JETS, "N", "thrust of each jet along its thrust axis (the plant's state, within [T_min, T_max])"),
)
#: the orientation as a matrix, for an FMU that also declares the parameter orientation_input
OPTIONAL_INPUTS: tuple[Spec, ...] = (
    _i("I_R_B", MAT3, "1", "base rotation matrix I_R_B, element (row, column); used when orientation_input = "
       "'matrix' (exact: no quaternion round trip)"),
)
#: the scenario reference at t_k, set before every fmi2DoStep(t_k, h) (controller.references.RefSample
#: at min(t_k, duration); all or nothing). Frames: I inertial; d the desired base frame (orientation I_R_d)
REFERENCE_INPUTS: tuple[Spec, ...] = (
    _i("I_p_G_d", XYZ, "m", "desired CoM position I_p_G^d (RefSample.I_p_G), inertial frame I"),
    _i("I_v_G_d", XYZ, "m/s", "its velocity (RefSample.I_v_G), inertial frame I"),
    _i("I_a_G_d", XYZ, "m/s2", "its acceleration (RefSample.I_a_G), inertial frame I"),
    _i("I_j_G_d", XYZ, "m/s3", "its jerk (RefSample.I_j_G), inertial frame I"),
    _i("I_q_d", QUAT, "1", "desired base orientation I_R_d (RefSample.I_R_d) as a unit quaternion (x, y, z, w); "
       "the suite sends w >= 0"),
    _i("d_omega_d", XYZ, "rad/s", "desired angular velocity omega_d, R_d^T dR_d/dt = S(omega_d) (RefSample.d_omega_d), "
       "desired body frame d"),
    _i("d_omega_d_dot", XYZ, "rad/s2", "its time derivative (RefSample.d_omega_d_dot), desired body frame d"),
    _i("d_omega_d_ddot", XYZ, "rad/s3", "its second time derivative (RefSample.d_omega_d_ddot), desired body frame d"),
)
#: every controller FMU's outputs: the command the plant holds over [t_k, t_k + h)
REQUIRED_OUTPUTS: tuple[Spec, ...] = (
    Spec("u1", JETS, REAL, OUTPUT, "N/s", "thrust-rate command dT*/dt of each jet (the plant clips |u1| to the "
         "jet's rate_max and T to [T_min, T_max])", rows=("u1",), group="command"),
    Spec("u2", JOINTS, REAL, OUTPUT, "rad/s", "velocity command ds*/dt of each joint (the plant keeps the joints "
         "inside their limits)", rows=("u2",), group="command"),
)

_REF_FALLBACK = ("always the suite's own reference (controller.references, with the reference parameters it "
                 "set), never these outputs")


def _o(prefix, labels, type_, unit, description, rows, group, fallback=""):
    return Spec(prefix, labels, type_, OUTPUT, unit, description, rows=rows, group=group, fallback=fallback)


#: optional outputs: each fills the Trace rows ``rows`` (the shipped JetcubController has all of them)
OPTIONAL_OUTPUTS: tuple[Spec, ...] = (
    # the QP (7) of the paper's controllers
    _o("qp_status", (), INTEGER, None, "QP status of the step: 0 solved, 1 failed (a safe input was applied), -1 no "
       "step yet", ("qp_status",), "qp"),
    _o("qp_iterations", (), INTEGER, None, "solver iterations of the step", ("qp_iterations",), "qp"),
    _o("qp_solve_time_s", (), REAL, "s", "wall time of the solver call [s] (not deterministic)", ("qp_solve_time_s",),
       "qp"),
    _o("bounds_active", (), BOOLEAN, None, "some input bound changes the QP's optimum (nonzero dual)",
       ("bounds_active",), "qp"),
    _o("qp_u1", JETS, REAL, "N/s", "the QP's thrust-rate solution before any clip to the bounds (NaN when the QP "
       "failed)", ("u1_qp",), "qp"),
    _o("qp_u2", JOINTS, REAL, "rad/s", "the QP's joint-velocity solution before any clip (NaN when the QP failed)",
       ("u2_qp",), "qp"),
    _o("qp_u1_tol", JETS, REAL, "N/s", "how far the solver's termination criterion lets qp_u1 lie outside its bound "
       "(NaN when the QP failed)", ("u1_qp_tol",), "qp"),
    _o("qp_u2_tol", JOINTS, REAL, "rad/s", "how far the solver's termination criterion lets qp_u2 lie outside its "
       "bound (NaN when the QP failed)", ("u2_qp_tol",), "qp"),
    # rank conditions of the task-based law
    _o("eq20_residual", (), REAL, None, "|sigma_bar + A u1 + B_bar u3| of (20) (task-based) or |sigma + A u1 + B u2| "
       "(momentum-based) at the applied input [mixed N/s, N m/s]", ("eq20_residual", "residual"), "rank"),
    _o("sv_A_B", ("1", "2", "3", "4", "5", "6"), REAL, None, "singular values (descending) of [A B_bar] (task-based) "
       "or [A B]; sv_A_B_6 = sigma_min [mixed units]", ("sv_A_B",), "rank"),
    _o("sv_Jw", ("1", "2", "3"), REAL, "kg.m2", "singular values (descending) of J_bar_w^s, eq. (14)", ("sv_Jw",),
       "rank"),
    # Lemma 1 (task-based law; NaN for the momentum-based one)
    _o("V", (), REAL, None, "Lyapunov function V of (21) at the measured state [consistent units]", ("V",), "lemma1"),
    _o("V1", (), REAL, None, "V1 = (c0+c1)/2 tr(1 - R_d^T R) of (21)", ("V1",), "lemma1"),
    _o("V2", (), REAL, None, "V2 = (c0+c1)/2 h_tilde^T I_0^-1 h_tilde of (21)", ("V2",), "lemma1"),
    _o("V3", (), REAL, None, "V3 = |h_tilde_dot + skv + h_tilde|^2 / 2 of (21)", ("V3",), "lemma1"),
    _o("Vdot", (), REAL, None, "dV/dt of (22) with the measured omega_tilde [V per s]", ("Vdot",), "lemma1"),
    _o("Vdot_closed", (), REAL, None, "dV/dt closed form (23), <= 0 by Lemma 1 [V per s]", ("Vdot_closed",),
       "lemma1"),
    _o("V_plus", (), REAL, None, "V just after the step's joint-velocity change (base rate from (14) with the "
       "applied u2)", ("V_plus",), "lemma1"),
    _o("V3_plus", (), REAL, None, "V3 just after the step's joint-velocity change", ("V3_plus",), "lemma1"),
    _o("Vdot_closed_plus", (), REAL, None, "(23) just after the step's joint-velocity change [V per s]",
       ("Vdot_closed_plus",), "lemma1"),
    _o("G_B_h_tilde_w", XYZ, REAL, "kg.m2/s", "angular momentum error h_tilde_w, frame G[B]", ("h_tilde_w",),
       "lemma1"),
    _o("G_B_h_tilde_w_dot", XYZ, REAL, "N.m", "its rate h_tilde_w_dot, frame G[B]", ("h_tilde_w_dot",), "lemma1"),
    _o("skv", XYZ, REAL, "1", "skv = (skew(R_d^T R))^vee of (18b)", ("skv",), "lemma1"),
    _o("G_B_hddot_star", XYZ, REAL, "N.m/s", "Lemma 1's command (18a), frame G[B]", ("hddot_star",), "lemma1"),
    _o("eq15_residual", (), REAL, "kg.m2/s", "|^{G[B]}h_w - I_0 ^B omega_B|, residual of (15)", ("eq15_residual",),
       "lemma1"),
    _o("eq15_residual_plus", (), REAL, "kg.m2/s", "residual of (15) just after the step's joint-velocity change",
       ("eq15_residual_plus",), "lemma1"),
    _o("eq20_residual_w", (), REAL, "N.m/s", "angular rows of the residual of (20) (the error of (19d)) at the "
       "applied input", ("eq20_residual_w",), "lemma1"),
    _o("eq20_residual_w_held", (), REAL, "N.m/s", "the same rows for the previous step's (held) command against this "
       "step's target (NaN at the first step)", ("eq20_residual_w_held",), "lemma1"),
    _o("G_B_h_w", XYZ, REAL, "kg.m2/s", "angular momentum ^{G[B]}h_w, frame G[B]", ("G_B_h_w",), "lemma1"),
    _o("G_B_h_w_dot", XYZ, REAL, "N.m", "its rate, frame G[B]", ("G_B_h_w_dot",), "lemma1"),
    # the locked inertia (eq. 15)
    _o("G_B_I0", I0_LABELS, REAL, "kg.m2", "locked inertia I_0 of the step, row-major, frame G[B] (also V's "
       "metric: Lemma 1 checks skip steps where it changes)", ("G_B_I0",), "inertia"),
    _o("G_B_I", I0_LABELS, REAL, "kg.m2", "locked inertia ^{G[B]}I(s) of the step, row-major, frame G[B]",
       ("G_B_I",), "inertia"),
    _o("inertia_drift", (), REAL, "kg.m2", "|^{G[B]}I - ^{G[B]}I_0|_F", ("inertia_drift",), "inertia"),
    # the momentum-based law
    _o("Vm", (), REAL, None, "momentum-based Lyapunov function V_m (NaN for the task-based law)", ("Vm",), "momentum"),
    # tracking, as the controller sees it (the suite's row com_error is always the plant's: DART's CoM
    # minus the suite's reference)
    _o("I_p_G_error", XYZ, REAL, "m", "CoM error I_p_G - I_p_G^d of the controller's own model, inertial frame I",
       ("com_error_controller",), "tracking"),
    # the reference the step used (an FMU with its own built-in scenarios)
    _o("ref_I_p_G", XYZ, REAL, "m", "reference CoM position, inertial frame I", ("I_p_G_ref",), "reference",
       _REF_FALLBACK),
    _o("ref_I_v_G", XYZ, REAL, "m/s", "reference CoM velocity, inertial frame I", ("I_v_G_ref",), "reference",
       _REF_FALLBACK),
    _o("ref_I_R_d", MAT3, REAL, "1", "desired base rotation I_R_d, element (row, column)", ("I_R_d", "rot_error"),
       "reference", _REF_FALLBACK),
    _o("ref_d_omega_d", XYZ, REAL, "rad/s", "desired angular velocity omega_d, desired body frame d", ("omega_d",),
       "reference", _REF_FALLBACK),
    _o("ref_rpy", RPY, REAL, "rad", "desired scenario attitude (unwrapped ZYX angles, controller.references)",
       ("rpy_ref",), "reference", _REF_FALLBACK),
)

#: Trace row -> the Spec of the FMU outputs that fill it
ROW_OUTPUTS: dict[str, Spec] = {row: spec for spec in REQUIRED_OUTPUTS + OPTIONAL_OUTPUTS for row in spec.rows}
#: optional rows by group
GROUPS: dict[str, tuple[str, ...]] = {}
for _spec in OPTIONAL_OUTPUTS:
    GROUPS[_spec.group] = GROUPS.get(_spec.group, ()) + _spec.rows
#: rows the master fills from the plant itself (any FMU)
PLANT_ROWS = ("t", "I_p_B", "I_R_B", "I_v_B", "I_omega_B", "s", "ds", "T", "I_p_G", "I_v_G", "rpy", "jet_p", "jet_l",
              "com_error", "rot_error",
              "plant_thrust_clips", "plant_thrust_clip_max", "plant_joint_clips", "plant_joint_clip_max",
              "plant_rate_saturations", "link_p", "link_q", "omega_d_dot")


def _p(prefix, labels, type_, unit, description, values=()):
    return Spec(prefix, labels, type_, PARAMETER, unit, description, values=values)


#: parameters the suite may set (all optional; checked when present). Set after fmi2SetupExperiment,
#: before fmi2EnterInitializationMode.
PARAMETERS: tuple[Spec, ...] = (
    _p("period", (), REAL, "s", "control period = the only communication step size (start value 0.01)"),
    _p("reference", (), STRING, None, "the scenario to fly (built-in reference of the FMU); set only for an FMU "
       "without the reference inputs, whose start value must name one of them", BUILT_IN_REFERENCES),
    _p("ref_I_p_G0", XYZ, REAL, "m", "reference CoM position at t = 0, inertial frame I"),
    _p("ref_default_rpy0", (), BOOLEAN, None, "true: the scenario's default start attitude; false: ref_rpy0_*"),
    _p("ref_rpy0", RPY, REAL, "rad", "start attitude, scenario ZYX angles: I_R_d = Rz(pi) Rz(yaw) Ry(pitch) Rx(roll)"),
    _p("orientation_input", (), STRING, None, "which orientation input the FMU reads", ("quaternion", "matrix")),
    _p("s_r", JOINTS, REAL, "rad", "postural reference of each joint (the suite sets the start posture)"),
    _p("posture_schedule", (), BOOLEAN, None, "the postural reference follows the reference pitch (trimmed, "
       "non-level starts of task2/task3)"),
    _p("kind", (), STRING, None, "controller law", ("task-based", "momentum-based")),
    _p("c0", (), REAL, "1/s", "gain c0 of (18a)"),
    _p("c1", (), REAL, "1/s", "gain c1 of (18a)"),
    _p("c2", (), REAL, "1/s2", "angular gain of the momentum-based law"),
    _p("lambda_m", (), REAL, "1", "momentum-task weight of the QP (7)"),
    _p("momentum_angular_ff", (), BOOLEAN, None, "momentum-based: angular momentum feed-forward (FIG2's second "
       "baseline)"),
)
PARAMETER_SPECS: dict[str, Spec] = {p.prefix: p for p in PARAMETERS}


@dataclass(frozen=True)
class Need:
    """What one requirement of verification.requirements.registry needs from the controller FMU.

    ``rows``: Trace rows it reads that only optional outputs fill (missing: n/a); ``uses``: rows
    it reads when the FMU fills them (else the master's fallback, or judged without them);
    ``parameters``: parameters its runs need (missing: n/a); ``sets``: parameters the suite sets
    for its runs when the FMU has them; ``scenarios``: the scenarios its runs fly — the FMU needs
    the reference inputs or the parameter ``reference`` (else n/a; an FMU that rejects the
    scenario it is given makes the requirement n/a at run time); ``foreign``: False when the
    requirement is about jetcub's own (shipped) control law (n/a for any other FMU: a white-box
    check of the law, not of the FMU); ``note``: in words; ``about``: what such a requirement is
    about (the n/a reason's first words)."""

    rows: tuple[str, ...] = ()
    uses: tuple[str, ...] = ()
    parameters: tuple[str, ...] = ()
    sets: tuple[str, ...] = ()
    scenarios: tuple[str, ...] = ()
    foreign: bool = True
    note: str = ""
    about: str = "a white-box check of jetcub's shipped control law"


#: Trace rows of Lemma 1 in the closed loop (verification.lemma1.sampled.ROWS without the time)
L1_ROWS = ("V", "V_plus", "V3", "V3_plus", "Vdot_closed", "Vdot_closed_plus", "skv", "G_B_h_w", "G_B_I0",
           "eq15_residual", "eq15_residual_plus", "eq20_residual_w", "eq20_residual_w_held", "qp_status")
_TASKS = ("task1", "task2", "task3")
#: what the suite sets for a scenario run, when the FMU has it (``reference`` and the ref_* start
#: parameters only for an FMU without the reference inputs)
SCENARIO_SETS = ("period", "reference", "ref_I_p_G0", "ref_default_rpy0", "ref_rpy0", "orientation_input", "s_r",
                 "posture_schedule")


def _task(rows=(), uses=(), parameters=(), sets=(), scenarios=_TASKS, note=""):
    return Need(rows, uses, tuple(parameters), SCENARIO_SETS + tuple(sets), scenarios, True, note)


#: requirement id -> what it needs (every requirement of verification.requirements.registry.REQUIREMENTS)
REQUIREMENT_NEEDS: dict[str, Need] = {
    "FMU-VALID": Need(note="fmpy validate_fmu and fmutool -check on the FMU file (any FMU)"),
    "FMU-EQUIVALENT": Need(foreign=False, note="compares the FMU in the loop with jetcub's in-process controller"),
    "TASK1-COM": _task(scenarios=("task1",), note="CoM error of the run: the plant's CoM minus the suite's reference"),
    "TASK2-COM": _task(scenarios=("task2",), note="CoM error of the run (trimmed start posture)"),
    "TASK3-COM": _task(scenarios=("task3",), note="CoM error of the run (trimmed start posture)"),
    "TASK-ATTITUDE": _task(note="the plant's attitude against the suite's reference"),
    "INPUT-BOUNDS": _task(rows=("u1_qp", "u2_qp", "u1_qp_tol", "u2_qp_tol", "qp_status"),
                          note="the QP's solution before any clip, its tolerance and status"),
    "THRUST-LIMITS": _task(uses=("u1_qp_tol", "u2_qp_tol", "qp_status"),
                           note="T_k + u1 h against the plant's limits, the plant's clip counters, no NaN, no "
                                "divergence; its QP-OK part needs qp_status, the tolerances count as 0 without "
                                "qp_u1_tol / qp_u2_tol"),
    "THRUST-SATURATION": _task(note="the plant's thrusts (row T)"),
    "JOINT-SATURATION": _task(note="the plant's joint positions (row s)"),
    "INERTIA-DRIFT": _task(rows=("G_B_I", "G_B_I0"), note="the controller's locked inertia and its I_0"),
    "RANK-A-BBAR": _task(rows=("sv_A_B",), note="singular values of [A B_bar] at every step"),
    "SV-JW": _task(rows=("sv_Jw",), note="singular values of J_bar_w^s at every step"),
    "L1-CLOSED-LOOP": _task(rows=L1_ROWS, parameters=("c0", "c1"),
                            note="V, V+ and the premise residuals of Lemma 1; the allowance needs c0, c1"),
    "L1-COVERAGE": _task(rows=L1_ROWS, parameters=("c0", "c1"), sets=("lambda_m",),
                         note="as L1-CLOSED-LOOP; the trade-off rows fly Task 1 with other lambda_m"),
    "L1-REDUCED": Need(foreign=False, note="the reduced loop (17)+(18) of the paper's law, no FMU"),
    "L1-LOCAL": Need(foreign=False, note="the reduced loop of the paper's law, no FMU"),
    "EQ18A-INERTIA": Need(foreign=False, note="the reduced loop of the paper's law, no FMU"),
    "LINEAR-ANALYSIS": Need(foreign=False, note="the linearised attitude loop of the paper's law, no FMU"),
    "FIG2-COMPARISON": Need(sets=SCENARIO_SETS + ("c0", "c1"), scenarios=("chirp",),
                            note="the chirp runs of the FMU (in the task-based law's place; with the random c0, c1 "
                                 "draws when it has them, else one run) against the suite's momentum-based "
                                 "baselines and holding R_d(0)"),
    "STABLE-RANGE": Need(parameters=("c0", "c1"), sets=SCENARIO_SETS, scenarios=("chirp",),
                         note="the FMU flown over the c0 x c1 grid around the paper's range (its c0, c1 set)"),
    "PAPER-AS-PRINTED-TASK1": Need(foreign=False, note="jetcub's controller with its options as printed"),
    "PAPER-AS-PRINTED-TASK2": Need(foreign=False, note="jetcub's controller with its options as printed"),
    "PAPER-AS-PRINTED-TASK3": Need(foreign=False, note="jetcub's controller with its options as printed"),
    "ABLATION": Need(foreign=False, note="jetcub's controller with one option at a time as printed"),
    "PLANT-ORACLE": Need(note="the suite's plant: DART vs pinocchio, no controller (judged for any FMU)"),
    "FMU-STATE": Need(foreign=False, about="a check of jetcub's shipped controller FMU",
                      note="its saved state holds the integral (4a), I_0 and the QP warm start"),
    "REFERENCES": Need(scenarios=_TASKS + ("chirp",), note="the reference rows of the runs: the suite's own references "
                       "(never the FMU's self-report), against the paper's printed values"),
}
for _rid in ("BASELINE-TASKS", "BASELINE-LEMMA1", "BASELINE-CAMPAIGNS", "BASELINE-ANALYSES"):
    REQUIREMENT_NEEDS[_rid] = Need(foreign=False, about="a back-to-back comparison with the reviewed run of jetcub's "
                                   "own controller", note="verification/baselines")
#: the robustness rows (verification.loops.imperfections.AXES, MARGIN-COMBINED, FAULT-FLAMEOUT): sweeps of
#: jetcub's own controllers under the plant's and the interface's imperfections, in process
_SWEEP = "a robustness sweep of jetcub's own controllers"
for _rid in [a.rid for a in AXES] + ["MARGIN-COMBINED", "FAULT-FLAMEOUT"]:
    REQUIREMENT_NEEDS[_rid] = Need(foreign=False, about=_SWEEP, note="imperfect loops flown in process; the "
                                   "controller-FMU master flies the perfect loop only")


# --- reading a model description ------------------------------------------------------------------
def _read(fmu_path) -> tuple[object | None, list[str]]:
    """(fmpy ModelDescription or None, problems reading it)."""
    from fmpy import read_model_description

    path = Path(fmu_path)
    if not path.is_file():
        return None, [f"{path}: no such file; expected an FMI 2.0 co-simulation FMU"]
    try:
        return read_model_description(str(path)), []
    except Exception as exc:  # noqa: BLE001 - a schema violation: report it, then read without validation
        text = " ".join(str(exc).split())  # fmpy lists its findings on several lines
        problems = [f"modelDescription.xml does not validate: {text}"]
    try:
        return read_model_description(str(path), validate=False), problems
    except Exception as exc:  # noqa: BLE001
        return None, problems + [f"modelDescription.xml cannot be read: {type(exc).__name__}: {exc}"]


def _si(exponents: dict[str, int]) -> str:
    parts = [k if e == 1 else f"{k}{e}" for k in _BASE for e in [exponents.get(k, 0)] if e]
    return ".".join(parts) or "1 (dimensionless)"


def _unit_problem(var, expected: str, definitions: dict) -> str | None:
    """None if the variable's unit has the SI base exponents of ``expected`` (factor 1, offset 0)."""
    want = UNITS[expected]
    name = var.unit or (var.declaredType.unit if getattr(var, "declaredType", None) is not None else None)
    if not name:
        return f"has no unit; expected '{expected}' = {_si(want)}"
    unit = definitions.get(name)
    if unit is None:
        return (f"has unit '{name}', which the modelDescription's UnitDefinitions do not define (its SI base "
                f"exponents are unknown); expected '{expected}' = {_si(want)}")
    base = unit.baseUnit
    have = {k: int(getattr(base, k, 0) or 0) for k in _BASE} if base is not None else {}
    factor = float(getattr(base, "factor", 1.0) or 1.0) if base is not None else 1.0
    offset = float(getattr(base, "offset", 0.0) or 0.0) if base is not None else 0.0
    if any(have.get(k, 0) != want.get(k, 0) for k in _BASE):
        return f"has unit '{name}' = {_si(have)}; expected '{expected}' = {_si(want)}"
    if factor != 1.0 or offset != 0.0:
        return (f"has unit '{name}' = {factor:g}·{_si(have)}" + (f" + {offset:g}" if offset else "")
                + f"; expected '{expected}' = {_si(want)} with factor 1 and offset 0 (the suite does not convert)")
    return None


def _var_problems(spec: Spec, var, definitions: dict, variabilities: tuple[str, ...]) -> list[str]:
    out = []
    if var.type != spec.type:
        out.append(f"is of type {var.type}; expected {spec.type}")
    if var.causality != spec.causality:
        out.append(f"has causality '{var.causality}'; expected '{spec.causality}'")
    if var.variability not in variabilities:
        out.append(f"has variability '{var.variability}'; expected {' or '.join(repr(v) for v in variabilities)}")
    if spec.unit is not None and var.type == REAL:
        p = _unit_problem(var, spec.unit, definitions)
        if p:
            out.append(p)
    return out


_KIND = {INPUT: "input", OUTPUT: "output", PARAMETER: "parameter"}
_VARIABILITIES = {INPUT: _INPUT_VARIABILITY, OUTPUT: _OUTPUT_VARIABILITY, PARAMETER: _PARAMETER_VARIABILITY}


def _spec_problems(spec: Spec, variables: dict, definitions: dict, names: list[str], required: bool,
                   what: str) -> tuple[list[str], bool]:
    """(problems, complete) of one Spec: missing variables (all of them for a required spec, the
    rest of a partly present optional one) and every mistyped one, grouped by problem."""
    kind = _KIND[spec.causality]
    present = [n for n in names if n in variables]
    missing = [n for n in names if n not in variables]
    problems = []
    unit = f" [{spec.unit}]" if spec.unit else ""
    if missing and (required or present):
        label = f"{what} {kind}" + ("s" if len(missing) > 1 else "")
        count = f" ({len(missing)} of {len(names)})" if len(missing) > 1 else ""
        head = f"missing {label} {', '.join(missing)}{count}"
        context = f" ({spec.pattern}, {spec.type}{unit}: {spec.description})"
        if not required:
            context += f"; {', '.join(present)} present: an optional group is all or nothing"
        problems.append(head + context)
    grouped: dict[str, list[str]] = {}
    for n in present:
        for p in _var_problems(spec, variables[n], definitions, _VARIABILITIES[spec.causality]):
            grouped.setdefault(p, []).append(n)
    for p, ns in grouped.items():
        if len(ns) > 1:  # plural: "inputs a, b have unit ...", "are of type ..."
            p = "have" + p[3:] if p.startswith("has ") else "are" + p[2:] if p.startswith("is ") else p
        problems.append(f"{what} {kind}{'s' if len(ns) > 1 else ''} {', '.join(ns)} {p}")
    return problems, not missing and not grouped


def _step_problems(md, variables: dict, definitions: dict) -> list[str]:
    """The communication step: DefaultExperiment stepSize and/or the parameter 'period', each 0.01 s."""
    problems, declared = [], False
    de = md.defaultExperiment
    step = getattr(de, "stepSize", None) if de is not None else None
    if step not in (None, ""):
        declared = True
        try:
            h = float(step)
        except ValueError:
            h = math.nan
        if not abs(h - STEP_SIZE) <= TIME_TOL:
            problems.append(f"DefaultExperiment stepSize = {step!s} s; the suite steps every controller FMU with "
                            f"{STEP_SIZE:g} s")
    period = variables.get("period")
    if period is not None:
        declared = True
        start = getattr(period, "start", None)
        try:
            p = float(start)
        except (TypeError, ValueError):
            p = math.nan
        if period.type == REAL and not abs(p - STEP_SIZE) <= TIME_TOL:
            problems.append(f"parameter period has start value {start!s} s; the suite steps every controller FMU "
                            f"with {STEP_SIZE:g} s")
    if not declared:
        problems.append(f"no communication step size declared: expected DefaultExperiment stepSize=\"{STEP_SIZE:g}\" "
                        f"and/or a Real parameter 'period' [s] with start value {STEP_SIZE:g}")
    return problems


def check_interface(fmu_path, joint_names, jet_names) -> list[str]:
    """Every way the FMU at ``fmu_path`` departs from the contract, as sentences naming the
    variable and what was expected (empty: the suite can fly it). ``joint_names``, ``jet_names``:
    the robot's (controller.model.RobotModel(urdf).joint_names, [j.name for j in .jets])."""
    md, problems = _read(fmu_path)
    if md is None:
        return problems
    if not str(md.fmiVersion).startswith("2."):
        problems.append(f"fmiVersion = {md.fmiVersion!r}; the suite's master runs FMI 2.0 co-simulation FMUs")
    if md.coSimulation is None:
        problems.append("the FMU has no CoSimulation interface (model exchange only); expected FMI 2.0 co-simulation")
    elif getattr(md.coSimulation, "canBeInstantiatedOnlyOncePerProcess", False):
        problems.append("CoSimulation canBeInstantiatedOnlyOncePerProcess = true; the suite instantiates the "
                        "controller FMU once per run, several runs per process")
    variables = {v.name: v for v in md.modelVariables}
    definitions = {u.name: u for u in (md.unitDefinitions or [])}
    J, K = list(joint_names), list(jet_names)
    for spec in REQUIRED_INPUTS + REQUIRED_OUTPUTS:
        problems += _spec_problems(spec, variables, definitions, spec.names(J, K), True, "required")[0]
    # the orientation as a matrix: with the parameter orientation_input, or not at all
    R_spec = OPTIONAL_INPUTS[0]
    R_names = R_spec.names()
    R_problems, _ = _spec_problems(R_spec, variables, definitions, R_names, False, "optional")
    problems += R_problems
    has_R = any(n in variables for n in R_names)
    if has_R and "orientation_input" not in variables:
        problems.append("inputs I_R_B_* are declared without the String parameter 'orientation_input' "
                        "('quaternion' or 'matrix'): the suite cannot tell which orientation input the FMU reads")
    if "orientation_input" in variables and not has_R:
        problems.append("parameter orientation_input is declared without the inputs I_R_B_{11..33}")
    problems += _reference_problems(variables, definitions)
    for spec in OPTIONAL_OUTPUTS:
        problems += _spec_problems(spec, variables, definitions, spec.names(J, K), False, "optional")[0]
    for spec in PARAMETERS:
        problems += _spec_problems(spec, variables, definitions, spec.names(J, K), False, "optional")[0]
    problems += _step_problems(md, variables, definitions)
    return problems


def _reference_state(variables: dict, definitions: dict) -> tuple[list[str], bool, list[str]]:
    """(problems of the reference input blocks, every block complete and right, the blocks present)."""
    problems, complete, present = [], True, []
    for spec in REFERENCE_INPUTS:
        names = spec.names()
        probs, ok = _spec_problems(spec, variables, definitions, names, False, "reference")
        problems += probs
        complete &= ok
        if any(n in variables for n in names):
            present.append(spec.pattern)
    return problems, complete, present


def _reference_problems(variables: dict, definitions: dict) -> list[str]:
    """The scenario: the reference inputs (all or nothing), else the parameter 'reference' whose start
    value names a built-in reference."""
    problems, _, present = _reference_state(variables, definitions)
    if present and len(present) < len(REFERENCE_INPUTS):
        missing = [s.pattern for s in REFERENCE_INPUTS if s.pattern not in present]
        problems.append(f"reference inputs are all or nothing: {', '.join(present)} declared, {', '.join(missing)} "
                        "missing")
    if present:
        return problems
    ref = variables.get("reference")
    names = ", ".join(BUILT_IN_REFERENCES)
    if ref is None:
        problems.append("neither the reference inputs (" + ", ".join(s.pattern for s in REFERENCE_INPUTS)
                        + f") nor the String parameter 'reference' naming a built-in reference ({names}): the "
                        "suite cannot give the FMU the scenario to fly")
    elif ref.type == STRING and ref.causality == PARAMETER:
        start = getattr(ref, "start", None)
        if start not in BUILT_IN_REFERENCES:
            problems.append(f"parameter reference has start value {start!r}; without the reference inputs it must "
                            f"name a built-in reference ({names}), which the suite sets to each scenario")
    return problems


def has_reference_inputs(fmu_path) -> bool:
    """The FMU declares every reference input (:data:`REFERENCE_INPUTS`) as the contract says: the
    suite feeds it the scenario reference at every step (else it sets the parameter ``reference``)."""
    md, problems = _read(fmu_path)
    if md is None:
        raise ValueError(f"has_reference_inputs: {'; '.join(problems)}")
    variables = {v.name: v for v in md.modelVariables}
    definitions = {u.name: u for u in (md.unitDefinitions or [])}
    return _reference_state(variables, definitions)[1]


def _names_from_inputs(variables: dict) -> tuple[list[str], list[str]]:
    """Joint and jet names read off the FMU's inputs s_<joint> and T_<jet>."""
    inputs = [n for n, v in variables.items() if v.causality == INPUT]
    return [n[2:] for n in inputs if n.startswith("s_")], [n[2:] for n in inputs if n.startswith("T_")]


def available_optional(fmu_path, joint_names=None, jet_names=None) -> dict[str, bool]:
    """{Trace row: the FMU declares every output that fills it, with the contract's type,
    causality and unit} for every optional row of :data:`OPTIONAL_OUTPUTS`. Joint and jet names
    default to those of the FMU's inputs s_<joint>, T_<jet>."""
    md, problems = _read(fmu_path)
    if md is None:
        raise ValueError(f"available_optional: {'; '.join(problems)}")
    variables = {v.name: v for v in md.modelVariables}
    definitions = {u.name: u for u in (md.unitDefinitions or [])}
    J, K = _names_from_inputs(variables)
    J = list(joint_names) if joint_names is not None else J
    K = list(jet_names) if jet_names is not None else K
    out = {}
    for spec in OPTIONAL_OUTPUTS:
        names = spec.names(J, K)
        _, complete = _spec_problems(spec, variables, definitions, names, False, "optional")
        for row in spec.rows:
            out[row] = bool(names) and complete
    return out


def missing_outputs(available: dict[str, bool], rows) -> list[str]:
    """The output patterns (e.g. 'qp_u1_<jet>') of the ``rows`` the FMU does not fill, without a
    master fallback, each once."""
    out = []
    for row in rows:
        spec = ROW_OUTPUTS[row]
        if not available.get(row, False) and not spec.fallback and spec.pattern not in out:
            out.append(spec.pattern)
    return out


def not_applicable(fmu_path, foreign: bool = True, joint_names=None, jet_names=None) -> dict[str, str]:
    """{requirement id: why it cannot be judged for this FMU} (status n/a): a requirement about
    jetcub's own controller (for a ``foreign`` FMU), or one whose rows come from outputs the FMU
    lacks (named), or whose runs need a parameter it lacks (named)."""
    md, problems = _read(fmu_path)
    if md is None:
        raise ValueError(f"not_applicable: {'; '.join(problems)}")
    variables = {v.name: v for v in md.modelVariables}
    definitions = {u.name: u for u in (md.unitDefinitions or [])}
    available = available_optional(fmu_path, joint_names, jet_names)
    scenario_input = _reference_state(variables, definitions)[1] or (
        "reference" in variables and variables["reference"].causality == PARAMETER)
    out = {}
    from verification.requirements.registry import REQUIREMENTS

    for rid in [r.id for r in REQUIREMENTS if r.id not in REQUIREMENT_NEEDS]:  # a gap (tests flag it)
        out[rid] = "the controller-FMU contract does not say what this requirement needs: not judged for an FMU"
    for rid, need in REQUIREMENT_NEEDS.items():
        if not need.foreign and foreign:
            out[rid] = f"{need.about} ({need.note}), not of the controller FMU under test"
            continue
        missing = missing_outputs(available, need.rows)
        params = [p for p in need.parameters if p not in variables or variables[p].causality != PARAMETER]
        reasons = []
        if need.scenarios and not scenario_input:
            reasons.append(f"the FMU has neither the reference inputs nor the parameter reference (the suite cannot "
                           f"give it the scenario {'/'.join(need.scenarios)})")
        if missing:
            reasons.append(f"the FMU has no outputs {', '.join(missing)}")
        if params:
            reasons.append(f"the FMU has no parameter{'s' if len(params) > 1 else ''} {', '.join(params)}")
        if reasons:
            out[rid] = "; ".join(reasons)
    return out


def fmu_provenance(fmu_path) -> dict:
    """What identifies the FMU file: name, size, sha256, and the modelDescription's fmiVersion,
    modelName, modelIdentifier, GUID, generationTool, generationDateAndTime, author."""
    path = Path(fmu_path)
    if not path.is_file():
        raise ValueError(f"fmu_provenance: {path} does not exist; expected an FMU file")
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    md, _ = _read(path)
    cs = getattr(md, "coSimulation", None)
    return {"file": path.name, "size_bytes": path.stat().st_size, "sha256": h.hexdigest(),
            "fmiVersion": getattr(md, "fmiVersion", None), "modelName": getattr(md, "modelName", None),
            "modelIdentifier": getattr(cs, "modelIdentifier", None), "guid": getattr(md, "guid", None),
            "generationTool": getattr(md, "generationTool", None),
            "generationDateAndTime": getattr(md, "generationDateAndTime", None),
            "author": getattr(md, "author", None)}
