"""The FMI master for a controller FMU the suite did not build, against the suite's DART plant.

    trace = run_foreign(urdf, reference, duration, controller_fmu="PdHoverController.fmu")

Any FMU that honours the controller-FMU contract (docs/fmu-interface.md,
:mod:`verification.requirements.fmu_interface`) can be flown; jetcub's own JetcubController.fmu is
one (and flies bit-identical to :func:`verification.loops.cosim.run_cosim` here). The master:

- Start state as every loop of the suite (:func:`verification.loops.closed_loop.loop_setup`): the
  plant trimmed with its CoM on the reference at t = 0 (the posture trimmed too where the home
  posture cannot hover at the start attitude: task2, task3), the postural reference s_r = the
  start posture.
- Parameters: only the contract's, and only those the FMU declares (fmi2SetupExperiment, then the
  values, then fmi2Enter/ExitInitializationMode): ``period`` = 0.01 s; ``s_r_<joint>`` = the start
  posture; ``posture_schedule`` (the start posture is trimmed); ``orientation_input`` (see below);
  for an FMU WITHOUT the reference inputs the scenario: ``reference`` = its name,
  ``ref_I_p_G0_*``, ``ref_default_rpy0`` = false, ``ref_rpy0_*``; and the gains a campaign asks for
  (``parameters``: e.g. c0, c1 — a gain the FMU does not declare is a ValueError).
- Inputs, per control step k, before fmi2DoStep(t_k = k·0.01, 0.01): the plant state at t_k
  (I_p_B, the quaternion I_q_B with w >= 0, I_v_B, I_omega_B, s, ds, T) and, for an FMU with
  them, the reference inputs: the suite's RefSample at min(t_k, duration) (I_R_d as the
  quaternion I_q_d, w >= 0). Orientation: the quaternion always; an FMU that also declares the
  matrix I_R_B_* and the parameter orientation_input gets ``orientation_input = "matrix"`` and
  the matrix too (``orientation_input="auto"``, the default: exact, no quaternion round trip —
  what the suite's own master does), or ``"quaternion"`` on request.
- Gauss-Seidel at the FMU's 0.01 s step: the command the FMU computed from the state at t_k is
  held by the plant over [t_k, t_k+1) (10 physics steps of 1 ms).
- The Trace: the rows of :func:`verification.loops.closed_loop.record_row`, the suite's own
  definitions. The plant rows, the CoM error (DART's CoM minus the suite's reference) and the
  reference rows (the suite's own reference, never the FMU's ref_* self-report); u1, u2; and the
  optional diagnostic rows only where the FMU has every output that fills them (the contract's
  optional outputs, named as the shipped controller's: fmus.controller_interface.DIAGNOSTICS, which
  tests/fmus/test_fmu_interface.py keeps equal to verification.requirements.fmu_contract) — the
  others are absent, not NaN, and ``meta['absent_rows']`` maps each to the FMU outputs it lacks,
  so a check that reads one is ``n/a`` with the missing output named. (This floor reads the
  contract off the FMU by name; the interface check itself, units included, is the caller's:
  ``fmu_interface.check_interface`` before a run.) meta: ``controller`` = the FMU's modelName,
  ``controller_fmu``, ``controller_fmu_sha256``, ``foreign`` = True, ``reference_inputs``, and
  c0, c1, c2, u1_max, u2_max (the FMU's parameter values — start value or the value set — or
  None without the parameter; joint_limit_margin 0 without it).

An FMU without the reference inputs that rejects the scenario it is given (fmi2Error at
initialization or at the first step) raises :class:`ScenarioRejected` naming the scenario and
what the FMU logged; any later FMI failure is an :class:`verification.loops.fmu_instance.FmuError`.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from controller.frames import R_to_quat_xyzw
from controller.params import ControllerParams
from controller.signals import Diagnostics
from fmus.controller_interface import DIAGNOSTICS, JETS, JOINTS, diagnostic_labels
from plant.dart_plant import PlantConfig, PlantDiverged, PlantState
from reports.trace import Trace
from verification.loops.closed_loop import UrdfPath, finish_trace, loop_setup, record_row
from verification.loops.fmu_instance import MAT3, QUAT, XYZ, FmuError, FmuInstance, var_names

if TYPE_CHECKING:
    from controller.model import RobotModel
    from controller.references import Reference, RefSample

ORIENTATIONS = ("auto", "quaternion", "matrix")
#: the contract's communication step [s] (verification.requirements.fmu_contract.STEP_SIZE)
PERIOD = 0.01
RPY = ("roll", "pitch", "yaw")
#: the reference inputs (fmu_contract.REFERENCE_INPUTS) in the order the master writes them:
#: (prefix, labels, RefSample field; None: I_R_d as the quaternion I_q_d)
REFERENCE_INPUTS = (("I_p_G_d", XYZ, "I_p_G"), ("I_v_G_d", XYZ, "I_v_G"), ("I_a_G_d", XYZ, "I_a_G"),
                    ("I_j_G_d", XYZ, "I_j_G"), ("I_q_d", QUAT, None), ("d_omega_d", XYZ, "d_omega_d"),
                    ("d_omega_d_dot", XYZ, "d_omega_d_dot"), ("d_omega_d_ddot", XYZ, "d_omega_d_ddot"))


class _Absent:
    """What record_row stores for a diagnostic the FMU does not output (names its field)."""

    __slots__ = ("field",)

    def __init__(self, field: str):
        self.field = field


def _pattern(prefix: str, labels) -> str:
    """Output names as the contract writes them: 'qp_u1_<jet>', 'sv_Jw_{1,2,3}', 'qp_status'."""
    if labels == JETS:
        return f"{prefix}_<jet>"
    if labels == JOINTS:
        return f"{prefix}_<joint>"
    return f"{prefix}_{{{','.join(labels)}}}" if labels else prefix


class ScenarioRejected(RuntimeError):
    """An FMU without the reference inputs rejected the scenario (its parameter ``reference``)."""

    def __init__(self, scenario: str, message: str):
        super().__init__(f"the controller FMU rejected reference = {scenario!r}: {message}")
        self.scenario = scenario


def _start_value(var):
    """A variable's start value as its type (None without one)."""
    s = getattr(var, "start", None)
    if s is None:
        return None
    if var.type == "Real":
        return float(s)
    if var.type == "Integer":
        return int(s)
    if var.type == "Boolean":
        return s if isinstance(s, bool) else str(s).lower() in ("true", "1")
    return s


class ForeignController(FmuInstance):
    """A controller FMU that honours the contract, configured for one scenario run (module docstring).

    ``model``: the robot (controller.model.RobotModel: joint and jet names); ``reference``: the
    scenario (controller.references); ``s_r``: the postural reference for ``s_r_<joint>``;
    ``schedule``: value of ``posture_schedule``; ``parameters``: further contract parameters
    (gains) by name."""

    def __init__(self, fmu_path: str | os.PathLike[str], model: RobotModel, reference: Reference,
                 s_r: np.ndarray | None = None, schedule: bool = False, *, orientation_input: str = "auto",
                 parameters: Mapping[str, Any] | None = None, instance_name: str = "controller") -> None:
        if orientation_input not in ORIENTATIONS:
            raise ValueError(f"orientation_input = {orientation_input!r}; expected one of {', '.join(ORIENTATIONS)}")
        super().__init__(fmu_path, instance_name)
        try:
            self._configure(model, reference, s_r, schedule, orientation_input, dict(parameters or {}))
        except BaseException:
            self.close()
            raise

    def _configure(self, model: RobotModel, reference: Reference, s_r: np.ndarray | None, schedule: bool,
                   orientation: str, extra: dict[str, Any]) -> None:
        V = self.variables
        J, K = list(model.joint_names), [j.name for j in model.jets]
        self.scenario = getattr(reference, "name", "?")

        def declared(names, causality: str, kind: str = "Real") -> bool:
            return all(n in V and V[n].causality == causality and V[n].type == kind for n in names)

        self.reference_inputs = all(declared(var_names(p, labels), "input") for p, labels, _ in REFERENCE_INPUTS)
        matrix_ok = "orientation_input" in V and all(n in V for n in var_names("I_R_B", MAT3))
        if orientation == "matrix" and not matrix_ok:
            raise ValueError(f"{self.path.name}: orientation_input = 'matrix' needs the inputs I_R_B_* and the "
                             "parameter orientation_input; the FMU has not both")
        self.matrix = matrix_ok and orientation in ("auto", "matrix")

        def param(name) -> bool:
            return name in V and V[name].causality == "parameter"

        values: dict[str, Any] = {}
        if param("period"):
            values["period"] = PERIOD
        if matrix_ok:
            values["orientation_input"] = "matrix" if self.matrix else "quaternion"
        if s_r is not None and all(param(n) for n in var_names("s_r", J)):
            values.update(zip(var_names("s_r", J), map(float, s_r)))
        if param("posture_schedule"):
            values["posture_schedule"] = bool(schedule)
        if not self.reference_inputs:
            values["reference"] = self.scenario
            if all(param(n) for n in var_names("ref_I_p_G0", XYZ)):
                values.update(zip(var_names("ref_I_p_G0", XYZ), map(float, reference.I_p_G0)))
            if param("ref_default_rpy0"):
                values["ref_default_rpy0"] = False
            if all(param(n) for n in var_names("ref_rpy0", RPY)):
                values.update(zip(var_names("ref_rpy0", RPY), map(float, reference.rpy0)))
        unknown = [n for n in extra if not param(n)]
        if unknown:
            raise ValueError(f"{self.path.name} has no parameters {unknown}; it declares "
                             f"{sorted(n for n in V if param(n))}")
        values.update(extra)
        self.values = {n: (values[n] if n in values else _start_value(V[n])) for n in V if param(n)}
        try:
            self.initialize(values)
        except FmuError as exc:
            if not self.reference_inputs:
                raise ScenarioRejected(self.scenario, str(exc)) from None
            raise
        self.steps = 0
        rotation = var_names("I_q_B", QUAT) + (var_names("I_R_B", MAT3) if self.matrix else [])
        names = (var_names("I_p_B", XYZ) + rotation + var_names("I_v_B", XYZ) + var_names("I_omega_B", XYZ)
                 + var_names("s", J) + var_names("ds", J) + var_names("T", K))
        if self.reference_inputs:
            for ref_prefix, ref_labels, _ in REFERENCE_INPUTS:
                names += var_names(ref_prefix, ref_labels)
        self._in = self.vars(names)
        # outputs: the command, and each optional diagnostic block the FMU has (Real, Integer, Boolean)
        self.m, self.nu = len(K), len(K) + len(J)
        order: dict[str, list[str]] = {"Real": var_names("u1", K) + var_names("u2", J), "Integer": [], "Boolean": []}
        # (type, Diagnostics field, slice, shape or None, scalar)
        self._fields: list[tuple[str, str, slice, tuple[int, int] | None, bool]] = []
        self.missing: dict[str, str] = {}  # Diagnostics field -> the output names it lacks
        for field, prefix, labels, kind, *_ in DIAGNOSTICS:
            ns = var_names(prefix, diagnostic_labels(labels, J, K)) if labels else [prefix]
            if not declared(ns, "output", kind):
                self.missing[field] = _pattern(prefix, labels)
                continue
            i = len(order[kind])
            order[kind] += ns
            shape = (3, 3) if field in ("G_B_I0", "G_B_I") else None
            self._fields.append((kind, field, slice(i, i + len(ns)), shape, not labels))
        self._out = {kind: self.vars(ns) if ns else None for kind, ns in order.items()}
        self._absent = {name: _Absent(name) for name in Diagnostics.__dataclass_fields__}

    def meta(self) -> dict[str, Any]:
        """What the Trace meta records about the FMU (module docstring)."""
        v = self.values
        sha = hashlib.sha256(self.path.read_bytes()).hexdigest()
        margin = v.get("joint_limit_margin")
        return {"controller": self.md.modelName, "controller_fmu": self.path.name, "controller_fmu_sha256": sha,
                "foreign": True, "reference_inputs": self.reference_inputs,
                "orientation_input": "matrix" if self.matrix else "quaternion",
                **{k: (float(v[k]) if v.get(k) is not None else None) for k in ("c0", "c1", "c2", "u1_max", "u2_max")},
                "joint_limit_margin": float(margin) if margin is not None else 0.0}

    def step(self, t: float, ps: PlantState, sample: RefSample) -> tuple[np.ndarray, np.ndarray, SimpleNamespace]:
        """Inputs <- the plant at t (and the reference ``sample``), fmi2DoStep(t, 0.01), the outputs:
        (u1 [N/s], u2 [rad/s], the diagnostics as controller.signals.Diagnostics fields; a field the FMU
        does not output holds a marker, and the rows record_row fills with it are dropped)."""
        parts = [ps.I_p_B, R_to_quat_xyzw(ps.I_R_B)] + ([ps.I_R_B.ravel()] if self.matrix else []) + \
            [ps.I_v_B, ps.I_omega_B, ps.s, ps.ds, ps.T]
        if self.reference_inputs:
            parts += [R_to_quat_xyzw(sample.I_R_d) if f is None else getattr(sample, f) for _, _, f in REFERENCE_INPUTS]
        self.put(self._in, np.concatenate(parts))
        try:
            self.do_step(t, PERIOD)
        except FmuError as exc:
            if self.steps == 0 and not self.reference_inputs:
                raise ScenarioRejected(self.scenario, str(exc)) from None
            raise
        self.steps += 1
        out = {kind: (self.get(v) if v is not None else None) for kind, v in self._out.items()}
        x = out["Real"]
        assert x is not None  # u1, u2 are Real outputs
        d = SimpleNamespace(**self._absent)
        for kind, field, sl, shape, scalar in self._fields:
            block = out[kind]
            assert block is not None  # a type with a field has outputs
            a = block[sl]
            if scalar:
                setattr(d, field, {"Real": float, "Integer": int, "Boolean": bool}[kind](a[0]))
            else:
                setattr(d, field, a.reshape(shape) if shape else a)
        return x[:self.m], x[self.m:self.nu], d


def run_foreign(urdf: UrdfPath, reference: Reference, duration: float, plant_config: PlantConfig | None = None,
                initial: dict[str, Any] | None = None, record_links: bool = True, posture_schedule: bool = True, *,
                controller_fmu: str | os.PathLike[str], parameters: Mapping[str, Any] | None = None,
                orientation_input: str = "auto") -> Trace:
    """Fly ``reference`` with the controller FMU ``controller_fmu`` for ``duration`` s against the
    in-process DART plant (module docstring); arguments as
    :func:`verification.loops.closed_loop.run_closed_loop`, ``parameters``: contract parameters to
    set (e.g. {"c0": 40.0, "c1": 60.0}). A run whose plant diverges stops there (meta['diverged'])."""
    params = ControllerParams(period=PERIOD)
    setup = loop_setup(urdf, reference, params, duration, plant_config, initial, record_links, posture_schedule)
    model, trace, h, n_sub, plant = setup.model, setup.trace, setup.params.period, setup.n_sub, setup.plant
    with ForeignController(controller_fmu, model, reference, setup.params.s_r, setup.schedule is not None,
                           orientation_input=orientation_input, parameters=parameters) as ctrl:
        absent: dict[str, str] = {}
        for k in range(setup.n_steps + 1):
            t = k * h
            ps = plant.state()
            sample = reference.sample(min(t, reference.duration))
            u1, u2, d = ctrl.step(t, ps, sample)
            record_row(trace, t, plant, ps, sample, u1, u2, d, record_links)
            # the CoM error is the plant's: DART's CoM minus the suite's reference (record_row's own
            # definition; set again here so no FMU self-report can enter the row)
            trace.rows["com_error"][-1] = trace.rows["I_p_G"][-1] - np.asarray(sample.I_p_G)
            if k == 0:  # the rows record_row filled with a marker: the FMU lacks their outputs
                absent = {row: ctrl.missing.get(vals[-1].field, vals[-1].field) for row, vals in trace.rows.items()
                          if isinstance(vals[-1], _Absent)}
            if k < setup.n_steps:
                try:
                    plant.advance(u1, u2, n_sub)
                except PlantDiverged as exc:
                    trace.meta["diverged"] = {"t": exc.t, "reason": str(exc)}
                    break
        trace.meta.update(ctrl.meta(), coupling="gauss-seidel", plant="in-process", absent_rows=absent)
    for row in absent:  # what the FMU does not output stays absent
        trace.rows.pop(row, None)
    if "G_B_I0" in trace.rows:
        return finish_trace(trace)
    trace.finish()
    trace.meta.setdefault("diverged", None)
    return trace


def fmu_label(fmu_path: str | os.PathLike[str]) -> str:
    """The name a controller FMU goes by in summaries: its modelName (the file name without one)."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path), validate=False)
    return md.modelName or Path(fmu_path).stem
