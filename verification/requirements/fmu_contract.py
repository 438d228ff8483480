"""The controller-FMU contract of jetcub's suite, as data (its checker is
:mod:`verification.requirements.fmu_interface`; docs/fmu-interface.md is the prose of both: keep
them together).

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

:class:`Need` and :data:`REQUIREMENT_NEEDS`: what each requirement of
verification.requirements.registry needs from the controller FMU.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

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

    def names(self, joint_names: Iterable[str] = (), jet_names: Iterable[str] = ()) -> list[str]:
        labels = self.resolved_labels(joint_names, jet_names)
        return [f"{self.prefix}_{x}" for x in labels] if labels else [self.prefix]

    def resolved_labels(self, joint_names: Iterable[str] = (), jet_names: Iterable[str] = ()) -> tuple[str, ...]:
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
