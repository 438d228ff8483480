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
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any


def _project(module: str) -> ModuleType:
    """A jetcub module: the copy bundled in this FMU's resources when running as an FMU (the
    build writes jetcub_bundle.json next to the script), else the project's own. (The same lines
    stand in plant_fmu.py: the bundle must be found before any project module can be imported.)"""
    meta = Path(__file__).with_name("jetcub_bundle.json")
    prefix = json.loads(meta.read_text())["package"] + "." if meta.is_file() else ""
    return importlib.import_module(prefix + module)


# the floating-point environment every jetcub process pins (controller.numerics: the same numbers
# on every x86-64 machine), set here before numpy is first imported in a host that embeds Python
_project("controller.numerics").pin()

import numpy as np  # noqa: E402

if TYPE_CHECKING:  # mypy reads the project's modules (an FMU imports its bundled copies of the same sources)
    from controller import frames as _frames
    from controller import laws as _laws
    from controller import model as _model
    from controller import params as _params
    from controller import posture as _posture
    from controller import references as _refs
    from controller import signals as _signals
    from fmus import controller_interface as _iface
    from fmus import fmi_declarations as _decl
    from fmus import fmi_layer as _layer
else:
    _layer = _project("fmus.fmi_layer")
    _decl = _project("fmus.fmi_declarations")
    _iface = _project("fmus.controller_interface")
    _laws = _project("controller.laws")
    _signals = _project("controller.signals")
    _model = _project("controller.model")
    _params = _project("controller.params")
    _refs = _project("controller.references")
    _frames = _project("controller.frames")
    _posture = _project("controller.posture")

Group = _decl.Group
Fmi2Slave = _layer.Fmi2Slave
SlaveError = _decl.SlaveError
encode_dataclass = _layer.encode_dataclass
decode_dataclass = _layer.decode_dataclass
_encode_value, _decode_value = _layer.encode_value, _layer.decode_value
from pythonfmu import DefaultExperiment  # noqa: E402

REAL, INTEGER, BOOLEAN, STRING = _decl.REAL, _decl.INTEGER, _decl.BOOLEAN, _decl.STRING
P, IN, OUT = _decl.PARAMETER, _decl.INPUT, _decl.OUTPUT
FIXED, TUNABLE, DISCRETE, CONTINUOUS = _decl.FIXED, _decl.TUNABLE, _decl.DISCRETE, _decl.CONTINUOUS
EXACT, CALCULATED = _decl.EXACT, _decl.CALCULATED

XYZ, QUAT, matrix_labels = _decl.XYZ, _decl.QUAT, _decl.matrix_labels
RPY = ("roll", "pitch", "yaw")
ORIENTATION_INPUTS = ("quaternion", "matrix")
#: bundled file names
URDF_NAME = "robot.urdf"
#: QPs replayed into a restored solver (two reproduce the solver's state exactly; one spare)
QP_HISTORY = 3

#: one recorded QP solve: (positional, keyword arguments) of DenseQP.solve
_QPCall = tuple[tuple[Any, ...], dict[str, Any]]
#: the reference outputs, in the order _write_reference fills them
_REFERENCE_OUTPUTS = ("ref_I_p_G", "ref_I_v_G", "ref_I_q_d", "ref_d_omega_d", "ref_I_R_d", "ref_rpy")


def _p(prefix: str, labels: tuple[str, ...], t: str, var: str, desc: str, unit: str | None = None,
       start: object = 0.0, **kw: Any) -> Group:
    """A parameter group of variability ``var``."""
    return Group(prefix, labels, t, P, var, desc, unit, start, **kw)


def _o(prefix: str, labels: tuple[str, ...], t: str, desc: str, unit: str | None = None, start: object = 0.0,
       initial: str = EXACT, **kw: Any) -> Group:
    """A discrete output group (``initial`` exact unless given)."""
    return Group(prefix, labels, t, OUT, DISCRETE, desc, unit, start, initial, **kw)


def controller_groups(joint_names: Iterable[str], jet_names: Iterable[str], home: np.ndarray) -> list[Group]:
    """Every variable of the controller FMU (value references in this order)."""
    d = _params.ControllerParams()
    J, K = tuple(joint_names), tuple(jet_names)
    return [*_fixed_parameters(d), *_tunable_parameters(d, J, home), *_inputs(J, K, home), *_outputs(J, K)]


def _fixed_parameters(d: _params.ControllerParams) -> list[Group]:
    """The parameters of the structure and the time base (fixed); ``d``: the default ControllerParams."""
    refs = tuple(sorted(_refs.REFERENCES))
    return [
        _p("kind", (), STRING, FIXED, "controller law: 'task-based' (paper Sec. III, Lemma 1) or 'momentum-based' "
           "(Sec. II C-D)", start=d.kind, choices=_params.CONTROLLER_KINDS),
        _p("reference", (), STRING, FIXED, "built-in reference (controller.references): " + ", ".join(refs),
           start="task1", choices=refs),
        _p("ref_I_p_G0", XYZ, REAL, FIXED, "reference CoM position at t = 0, {label} component [m], inertial frame I",
           "m", start=(0.0, 0.0, 5.0)),
        _p("ref_default_rpy0", (), BOOLEAN, FIXED, "true: the reference's default start attitude (zeros; pitch "
           "-60 deg for task2/task3); false: ref_rpy0_*", start=True),
        _p("ref_rpy0", RPY, REAL, FIXED, "reference start attitude, {label} [rad], scenario ZYX angles of the "
           "root_link (controller.references)", "rad"),
        _p("orientation_input", (), STRING, FIXED, "base orientation input used: 'quaternion' (I_q_B_*) or "
           "'matrix' (I_R_B_*, bit-exact)", start="quaternion", choices=ORIENTATION_INPUTS),
        _p("posture_schedule", (), BOOLEAN, FIXED, "true: the postural reference follows the reference pitch, "
           "s_r(pitch) = w s_r_* + (1 - w) home, w = clip(pitch / pitch(0), 0, 1) (the in-process loop's "
           "PostureSchedule for a trimmed, non-level start); false: s_r = s_r_*", start=False),
        _p("period", (), REAL, FIXED, "control period [s] = the only communication step size accepted; 0.01 in "
           "the paper", "s", start=d.period, min=1e-4, max=0.1),
        _p("c1_inertia", (), STRING, FIXED, "inertia multiplying c1 in (18a): 'I0' (proof of Lemma 1) or 'paper' "
           "(^{G[B]}I as printed)", start=d.c1_inertia, choices=_params.C1_INERTIA),
        _p("mapping", (), STRING, FIXED, "G[B] -> G[I] map of the angular momentum acceleration (Remark after (20)): "
           "'exact' or 'paper'", start=d.mapping, choices=_params.MAPPING),
        _p("qp_form", (), STRING, FIXED, "variables of the task-based QP (7): 'u2' ((u1, u2) with (16) as 3 equality "
           "rows) or 'u3' ((u1, u3) as printed, u2 = u2_bias + N u3)", start=d.qp_form, choices=_params.QP_FORM),
        _p("posture_momentum_ff", (), BOOLEAN, FIXED, "true: feed forward the angular momentum the joints carry while "
           "a scheduled s_r(t) moves, (15')/(16'); false: the paper as printed", start=d.posture_momentum_ff),
        _p("I0_refreeze", (), BOOLEAN, FIXED, "true: ^{G[B]}I_0 re-frozen to ^{G[B]}I while the desired attitude is at "
           "rest (task-based); false: frozen at the first step, as in (15)", start=d.I0_refreeze),
        _p("momentum_angular_ff", (), BOOLEAN, FIXED, "momentum-based: true: desired angular momentum R_d I_0 omega_d "
           "with its derivatives (a rigid body following R_d(t)); false: zero, as Sec. II D assumes a constant R_d",
           start=d.momentum_angular_ff),
        _p("eq16_omega", (), STRING, FIXED, "angular velocity in (16): 'momentum' (I_0^-1 ^{G[B]}h_w) or 'measured'",
           start=d.eq16_omega, choices=_params.EQ16_OMEGA),
    ]


def _tunable_parameters(d: _params.ControllerParams, J: tuple[str, ...], home: np.ndarray) -> list[Group]:
    """The gains, weights and bounds (tunable); ``J``: the joint names, ``home``: their home posture [rad]."""
    assert d.K_D is not None, "ControllerParams resolves K_D = None to 2 sqrt(K_P)"
    return [
        _p("K_P_lin", (), REAL, TUNABLE, "K_P linear block K_Pl, eq. (19): K_P = blkdiag(K_P_lin 1_3, c2 1_3) [1/s2]",
           "1/s2", start=d.K_P_lin),
        _p("c2", (), REAL, TUNABLE, "angular block K_Pw = c2 1_3 of K_P, momentum-based law [1/s2]", "1/s2",
           start=d.c2),
        _p("K_D_auto", (), BOOLEAN, TUNABLE, "true: K_D = 2 sqrt(K_P) (K_D_* ignored); false: K_D_*", start=True),
        _p("K_D", matrix_labels(6), REAL, TUNABLE, "K_D element {label} (row, column) of eq. (5) [1/s], used if "
           "K_D_auto = false; symmetric positive definite", "1/s", start=d.K_D.ravel()),
        _p("K_O", matrix_labels(6), REAL, TUNABLE, "K_O element {label} (row, column) of eq. (5) [s]; symmetric "
           "positive definite", "s", start=d.K_O.ravel()),
        _p("K_P_postural", J, REAL, TUNABLE, "postural gain K_P^p of joint {label}, eq. (6) [1/s]", "1/s",
           start=d.K_P_postural),
        _p("s_r", J, REAL, TUNABLE, "postural reference of joint {label}, eq. (6) [rad]", "rad", start=home),
        _p("lambda_p", (), REAL, TUNABLE, "postural-task weight lambda_p of eq. (7) [1]", "1", start=d.lambda_p),
        _p("lambda_m", (), REAL, TUNABLE, "momentum-task weight lambda_m of eq. (7) [1]", "1", start=d.lambda_m),
        _p("lambda_s", (), REAL, TUNABLE, "joint-velocity regularisation weight lambda_s of eq. (7) [1]", "1",
           start=d.lambda_s),
        _p("W", matrix_labels(4), REAL, TUNABLE, "thrust-rate weight W element {label} of eq. (7) [s2/N2]; "
           "symmetric positive definite", "s2/N2", start=d.W.ravel()),
        _p("u1_max", (), REAL, TUNABLE, "bound |u1| <= u1_max of (7b) [N/s]", "N/s", start=d.u1_max),
        _p("u2_max", (), REAL, TUNABLE, "bound |u2| <= u2_max of (7b) [rad/s]", "rad/s", start=d.u2_max),
        _p("c0", (), REAL, TUNABLE, "gain c0 of (18a) [1/s]", "1/s", start=d.c0),
        _p("c1", (), REAL, TUNABLE, "gain c1 of (18a) [1/s]", "1/s", start=d.c1),
        _p("pinv_damping", (), REAL, TUNABLE,
           "damping eps of the pseudo-inverse of J_bar_w^s in (16) [kg.m2]; 0 = exact", "kg.m2", start=d.pinv_damping),
        _p("joint_limit_margin", (), REAL, TUNABLE, "joints are kept this far inside their limits by the u2 bounds "
           "[rad]", "rad", start=d.joint_limit_margin),
        _p("qp_eps", (), REAL, TUNABLE, "OSQP absolute and relative tolerance [1]", "1", start=d.qp_eps),
        _p("qp_max_iter", (), INTEGER, TUNABLE, "OSQP iteration cap", start=d.qp_max_iter),
    ]


def _inputs(J: tuple[str, ...], K: tuple[str, ...], home: np.ndarray) -> list[Group]:
    """The measured state (paper convention, inertial frame I); ``J``, ``K``: joint and jet names."""
    return [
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
    ]


def _outputs(J: tuple[str, ...], K: tuple[str, ...]) -> list[Group]:
    """The command, the step's diagnostics (one group per Diagnostics field, see DIAGNOSTICS) and the
    reference used in the step (calculated from the reference parameters)."""
    ref_params = ("reference", "ref_I_p_G0", "ref_default_rpy0", "ref_rpy0")
    return [
        # --- outputs: the command ------------------------------------------------------------
        _o("u1", K, REAL, "u1 = dT*/dt, thrust-rate command of jet {label} [N/s]", "N/s"),
        _o("u2", J, REAL, "u2 = ds*/dt, velocity command of joint {label} [rad/s]", "rad/s"),
        # --- outputs: diagnostics of the step (one group per Diagnostics field, see DIAGNOSTICS)
        *[_o(prefix, _iface.diagnostic_labels(labels, J, K), t, desc, unit, start=start)
           for _, prefix, labels, t, unit, desc, start in _iface.DIAGNOSTICS],
        # --- outputs: the reference used in the step (calculated from the reference parameters)
        _o("ref_I_p_G", XYZ, REAL, "reference CoM position I_p_G^d, {label} component [m], inertial frame I", "m",
           initial=CALCULATED, depends=ref_params),
        _o("ref_I_v_G", XYZ, REAL, "reference CoM velocity, {label} component [m/s], inertial frame I", "m/s",
           initial=CALCULATED, depends=ref_params),
        _o("ref_I_q_d", QUAT, REAL, "desired base orientation I_R_d as a quaternion, {label} component (x, y, z, w) "
           "[1]", "1", initial=CALCULATED, depends=ref_params),
        _o("ref_d_omega_d", XYZ, REAL, "desired angular velocity omega_d, {label} component [rad/s], desired body "
           "frame d", "rad/s", initial=CALCULATED, depends=ref_params),
        _o("ref_I_R_d", matrix_labels(3), REAL, "desired base rotation matrix I_R_d element {label} (row, column) [1]",
           "1", initial=CALCULATED, depends=ref_params),
        _o("ref_rpy", RPY, REAL, "desired scenario attitude, {label} [rad] (unwrapped ZYX angles, "
           "controller.references)", "rad", initial=CALCULATED, depends=ref_params),
    ]


class JetcubController(Fmi2Slave):
    """The jet-powered iCub's flight controller (paper Sec. II-III) as an FMI 2.0 CS slave."""

    author = "jetcub"
    description = ("Flight controller of the jet-powered iCub (task-based, Lemma 1, or momentum-based): "
                   "inputs the measured state, outputs thrust-rate and joint-velocity commands")
    single_quantum = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        urdf = self.resource(URDF_NAME)
        self.model = _model.RobotModel(urdf)
        self.jet_names = [j.name for j in self.model.jets]
        for g in controller_groups(self.model.joint_names, self.jet_names, self.model.home):
            self.declare(g)
        self.default_experiment = DefaultExperiment(start_time=0.0, step_size=_params.ControllerParams().period)
        self.ctrl: _laws.FlightController | None = None
        self.state: _laws.ControllerState | None = None
        self.reference: _refs.Reference | None = None
        self._qp_history: list[_QPCall] = []  # the last QPs solved (see _record_qp)
        self._pending_qp: _QPCall | None = None
        self._output_plan: np.ndarray | None = None  # positions of a step's array outputs in the output buffer
        self.applied: dict[str, Any] | None = None  # the parameter snapshot in use (after initialization)
        self._preview_reference()

    # --- parameters ---------------------------------------------------------------------------
    def _controller_params(self, snap: dict[str, Any]) -> _params.ControllerParams:
        v: dict[str, Any] = {k: (np.array(x, dtype=float) if isinstance(x, list) else x) for k, x in snap.items()}
        return _params.ControllerParams(
            kind=v["kind"], period=v["period"], K_P_lin=v["K_P_lin"], c2=v["c2"],
            K_D=None if v["K_D_auto"] else v["K_D"].reshape(6, 6), K_O=v["K_O"].reshape(6, 6),
            K_P_postural=v["K_P_postural"], s_r=v["s_r"], lambda_p=v["lambda_p"], lambda_m=v["lambda_m"],
            lambda_s=v["lambda_s"], W=v["W"].reshape(4, 4), u1_max=v["u1_max"], u2_max=v["u2_max"], c0=v["c0"],
            c1=v["c1"], c1_inertia=v["c1_inertia"], mapping=v["mapping"], eq16_omega=v["eq16_omega"],
            pinv_damping=v["pinv_damping"], joint_limit_margin=v["joint_limit_margin"], qp_eps=v["qp_eps"],
            qp_max_iter=int(v["qp_max_iter"]), qp_form=v["qp_form"], posture_momentum_ff=bool(v["posture_momentum_ff"]),
            I0_refreeze=bool(v["I0_refreeze"]), momentum_angular_ff=bool(v["momentum_angular_ff"]))

    def _make_reference(self, snap: dict[str, Any]) -> _refs.Reference:
        rpy0 = None if snap["ref_default_rpy0"] else np.array(snap["ref_rpy0"])
        return _refs.make_reference(snap["reference"], np.array(snap["ref_I_p_G0"]), rpy0)

    def _build(self, snap: dict[str, Any]) -> None:
        """Controller and reference from a parameter snapshot (raises ValueError naming the field).
        A controller whose QP set-up (kind, qp_form, qp_eps, qp_max_iter) is unchanged keeps the OSQP solver."""
        params = self._controller_params(snap)
        reference = self._make_reference(snap)
        ctrl = _laws.FlightController(self.model, params)
        old, applied = self.ctrl, self.applied  # set together by the last _build
        if old is not None and applied is not None and all(
                snap[k] == applied[k] for k in ("kind", "qp_form", "qp_eps", "qp_max_iter")):
            ctrl.qp = old.qp  # same solver history: as if only the gains had changed in place
        else:
            self._record_qp(ctrl)
        self.ctrl, self.reference, self.applied, self.quantum = ctrl, reference, snap, params.period
        self.pitch0 = float(reference.sample(0.0).rpy[1])  # start pitch of the posture schedule [rad]

    @staticmethod
    def _sample(reference: _refs.Reference, tau: float) -> _refs.RefSample:
        """The reference at scenario time tau [s] (held at its end like the in-process loop)."""
        return reference.sample(min(tau, reference.duration))

    def _write_reference(self, sample: _refs.RefSample) -> None:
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
        """The reference outputs (ref_*) at tau = 0 from the current parameters."""
        self._preview_reference()

    # --- FMI hooks ----------------------------------------------------------------------------
    def initialize(self) -> None:
        """Build the controller and the reference from the parameters; the reference outputs at tau = 0."""
        self._build(self.parameter_snapshot())
        assert self.ctrl is not None and self.reference is not None  # set by _build
        self.state = self.ctrl.initial_state()
        self._write_reference(self._sample(self.reference, 0.0))

    def apply_tunables(self) -> None:
        """Rebuild the controller from the changed parameters (the OSQP solver kept if its set-up is)."""
        snap = self.parameter_snapshot()
        assert self.applied is not None  # called while stepping
        fixed = [k for k, g in self.groups.items() if g.causality == P and g.variability == FIXED
                 and snap[k] != self.applied[k]]
        if fixed:  # cannot happen through fmi2Set* (rejected there); guards fmi2SetFMUstate mixes
            raise SlaveError(f"fixed parameters {fixed} differ from the initialised ones")
        self._build(snap)

    def _measurement(self) -> _signals.Measurement:
        x = self.values
        assert self.applied is not None  # called while stepping
        if self.applied["orientation_input"] == "matrix":
            R = x["I_R_B"].reshape(3, 3).copy()
        else:
            q = x["I_q_B"]
            norm = float(np.linalg.norm(q))
            if not norm > 1e-6:
                raise SlaveError(f"input I_q_B = {q.tolist()} has norm {norm!r}; "
                                 "expected a unit quaternion (x, y, z, w)")
            R = _frames.quat_xyzw_to_R(q)
        return _signals.Measurement(x["I_p_B"].copy(), R, x["I_v_B"].copy(), x["I_omega_B"].copy(), x["s"].copy(),
                                    x["ds"].copy(), x["T"].copy())

    def _scheduled_s_r(self, tau: float) -> tuple[np.ndarray, ...] | None:
        """RefPoint s_r at scenario time tau [s]: None (the constant s_r_*) without posture_schedule,
        else (s_r, ṡ_r, s̈_r, s⃛_r) of controller.posture.PostureSchedule (as the in-process loop)."""
        assert self.applied is not None and self.reference is not None  # called while stepping
        if not self.applied["posture_schedule"]:
            return None
        schedule = _posture.PostureSchedule(np.asarray(self.applied["s_r"], dtype=float), self.pitch0, self.model.home)
        return schedule.jets(self.reference.attitude_derivatives(min(tau, self.reference.duration))[1])

    def step(self, n_quanta: int) -> None:
        """One control step from the inputs: the command, the diagnostics and the reference as outputs."""
        assert self.ctrl is not None and self.state is not None and self.reference is not None  # stepping
        meas = self._measurement()
        tau = self.n * self.quantum  # scenario time since the start (the in-process loop's t_k = k period)
        sample = self._sample(self.reference, tau)
        s_r = self._scheduled_s_r(tau)
        ref = _signals.RefPoint(sample.I_p_G, sample.I_v_G, sample.I_a_G, sample.I_j_G, sample.I_R_d,
                                sample.d_omega_d, sample.d_omega_d_dot, sample.d_omega_d_ddot,
                                *((None,) if s_r is None else s_r))
        u1, u2, state, d = self.ctrl.step(self.state, meas, ref)
        # the outputs: u1, u2, the array diagnostics and the reference in one write of the output buffer
        arrays = [u1, u2]
        arrays += [getattr(d, field).ravel() for field in _iface.DIAGNOSTICS_ARRAYS]
        arrays += [sample.I_p_G, sample.I_v_G, _frames.R_to_quat_xyzw(sample.I_R_d), sample.d_omega_d,
                   sample.I_R_d.ravel(), sample.rpy]
        out = np.concatenate(arrays)
        if self._output_plan is None:
            array_diagnostics = (p for f, p, c in _iface.DIAGNOSTICS_WRITE if c is None)
            self._output_plan = self.output_positions(("u1", "u2", *array_diagnostics, *_REFERENCE_OUTPUTS))
        if out.size != self._output_plan.size:
            raise SlaveError(f"the step's outputs have {out.size} values; expected {self._output_plan.size}")
        # commit (nothing above changed the instance but the solver's history, see _record_qp)
        self.state = state
        self._commit_qp()
        self.write_outputs(self._output_plan, out)
        x = self.values
        for field, prefix, cast in _iface.DIAGNOSTICS_SCALARS:
            x[prefix] = cast(getattr(d, field))

    # --- the QP solver's history ----------------------------------------------------------------
    # ControllerState (integrals, ^{G[B]}I_0, warm start) does not determine a step completely:
    # OSQP's update path rescales the new data with the previous problem's scaling, so a solve
    # depends on the previous QPs' data at the round-off level (measured: a fresh and a continued
    # solver differ by 2e-11 N/s in u1 after 100 steps of Task 1; replaying the last QP leaves
    # 1e-11, the last two 0), and the closed loop amplifies that. The FMU state therefore carries
    # the last QP_HISTORY QPs, and a restored (fresh) solver replays them before the next step.
    def _record_qp(self, ctrl: _laws.FlightController) -> None:
        solve = ctrl.qp.solve

        def recording_solve(*args: Any, **kwargs: Any) -> Any:
            self._pending_qp = (args, kwargs)
            return solve(*args, **kwargs)

        vars(ctrl.qp)["solve"] = recording_solve  # an instance attribute: it shadows DenseQP.solve
        self._qp_history, self._pending_qp = [], None

    def _commit_qp(self) -> None:
        if self._pending_qp is not None:
            self._qp_history = (self._qp_history + [self._pending_qp])[-QP_HISTORY:]
            self._pending_qp = None

    def save_state(self) -> dict[str, Any]:
        """The controller state, the parameters in use and the last QPs (see above), JSON-able."""
        history = [{"args": [_encode_value(a) for a in args], "kwargs": {k: _encode_value(v) for k, v in kw.items()}}
                   for args, kw in self._qp_history]
        return {"controller_state": encode_dataclass(self.state), "applied": self.applied, "qp_history": history}

    def load_state(self, state: dict[str, Any]) -> None:
        """A fresh controller from the saved parameters, its state, and its solver primed with the last QPs."""
        self.ctrl = None  # a fresh solver, primed below
        self._build(state["applied"])
        assert self.ctrl is not None  # set by _build
        self.state = decode_dataclass(_laws.ControllerState, state["controller_state"])
        for call in state["qp_history"]:  # replay: the fresh solver gets the saved one's history
            self.ctrl.qp.solve(*[_decode_value(a) for a in call["args"]],
                               **{k: _decode_value(v) for k, v in call["kwargs"].items()})
        self._pending_qp = None
        self._qp_history = [([_decode_value(a) for a in c["args"]],
                             {k: _decode_value(v) for k, v in c["kwargs"].items()})
                            for c in state["qp_history"]]

