"""The FMI co-simulation master: the controller FMU (fmpy FMU2Slave) against the DART plant.

    trace = run_cosim(urdf, reference, params, duration, controller_fmu=".../JetcubController.fmu")

Same arguments, same start state and the same :class:`reports.trace.Trace` rows as
:func:`verification.loops.closed_loop.run_closed_loop` (both use ``closed_loop.loop_setup`` and
``closed_loop.record_row``); the controller is the FMU, the plant is the in-process
:class:`plant.dart_plant.JetPlant` (``plant_fmu=None``) or the plant FMU.

Fixed-step coupling at the control period h (100 Hz); t_k = k·h; the plant takes h/dt physics
steps (1 kHz) inside one communication step (in-process: JetPlant.advance; FMU: one fmi2DoStep
of size h). Before the first step both FMUs are initialised (FMI 2.0 §4.2.4): the controller
with the parameters of ``params`` and the built-in reference, the plant with the trimmed start
state of ``loop_setup``.

``coupling="gauss-seidel"`` (default; what the in-process loop does), per step k:
  1. controller inputs  <- plant outputs at t_k (I_p_B, I_R_B [or I_q_B], I_v_B, I_omega_B, s, ds, T);
  2. controller fmi2DoStep(t_k, h): its outputs u1, u2 (and diagnostics) are the command computed
     from the state at t_k;
  3. plant inputs u1, u2 <- controller outputs of step 2 (the newest: Gauss-Seidel order
     controller -> plant);
  4. plant steps from t_k to t_{k+1}; its outputs are the state at t_{k+1}.
``coupling="jacobi"`` (what libcosim's fixed-step algorithm does), per step k:
  1. controller inputs <- plant outputs at t_k; plant inputs <- controller outputs at t_k, i.e. of
     the controller's step k-1 (u = 0 before the first step);
  2. both step from t_k to t_{k+1} (independently);
  so the plant sees each command one control period later than in Gauss-Seidel (a pure delay of
  h on u1, u2), and the trajectories differ from the first step on (measured on 5 s of Task 1:
  |I_p_B(GS) - I_p_B(Jacobi)| up to 8e-3 m; largest CoM error 4 mm with GS, 12 mm with Jacobi).
Trace row k holds the plant state at t_k, the command the plant received over [t_k, t_{k+1})
(u1, u2: the controller's step-k output in Gauss-Seidel, its step k-1 output in Jacobi) and the
diagnostics of the controller's step k; its reference columns are the controller FMU's ref_*
outputs (the reference its step k used). meta['coupling'] names the scheme.

The FMU instances (fmpy's FMU2Slave, the FMI calls, FmuError) are :mod:`verification.loops.fmu_instance`.

Orientation: the master feeds the controller's I_R_B (matrix) input by default, which makes the
Gauss-Seidel run bit-identical to run_closed_loop; ``orientation_input="quaternion"`` feeds
I_q_B instead (a 1e-16 rounding of I_R_B per step, which the loop amplifies).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from controller.frames import R_to_quat_xyzw
from controller.params import ControllerParams
from controller.signals import Diagnostics
from fmus.controller_interface import DIAGNOSTICS, diagnostic_labels, parameter_values
from plant.dart_plant import JetPlant, PlantConfig, PlantDiverged, PlantState
from plant.sensors import Interface, InterfaceConfig
from reports.trace import Trace
from verification.loops.closed_loop import (
    UrdfPath,
    finish_trace,
    loop_imperfections,
    loop_setup,
    record_imperfect_row,
    record_row,
)
from verification.loops.fmu_instance import MAT3, QUAT, XYZ, FmuError, FmuInstance, var_names

if TYPE_CHECKING:
    from controller.model import RobotModel
    from controller.references import Reference

COUPLINGS = ("gauss-seidel", "jacobi")


def controller_parameters(model: RobotModel, params: ControllerParams, reference: Reference,
                          orientation_input: str = "matrix", posture_schedule: bool = False) -> dict[str, Any]:
    """The controller FMU's parameter values {name: value} for a FlightController(model, params)
    flying ``reference`` (a controller.references.Reference: name, I_p_G0, rpy0)."""

    values = parameter_values(params, model)
    values.update(reference=reference.name, ref_default_rpy0=False, orientation_input=orientation_input,
                  posture_schedule=bool(posture_schedule))
    values.update(zip(var_names("ref_I_p_G0", XYZ), map(float, reference.I_p_G0)))
    values.update(zip(var_names("ref_rpy0", ("roll", "pitch", "yaw")), map(float, reference.rpy0)))
    return values


#: a DIAGNOSTICS entry with its labels resolved: (Diagnostics field, FMU variable prefix, labels, FMI type)
_DiagEntry = tuple[str, str, tuple[str, ...], str]


@dataclass
class _DiagnosticsLayout:
    """How to read each Diagnostics field from the controller FMU's outputs (one fmi2Get* per type):
    the output names per FMI type; Real scalars (field, position), Real arrays (field, slice, 2-D
    shape or None), Integer and Boolean scalars (field, position). A field is its position in
    Diagnostics (positional construction); ``text_field`` (qp_status_text) is no output."""

    names: dict[str, list[str]]
    real_scalars: list[tuple[int, int]] = field(default_factory=list)
    real_arrays: list[tuple[int, slice, tuple[int, int] | None]] = field(default_factory=list)
    int_fields: list[tuple[int, int]] = field(default_factory=list)
    bool_fields: list[tuple[int, int]] = field(default_factory=list)
    n_fields: int = 0
    text_field: int = 0


def _diagnostics_layout(joint_names: Sequence[str], jet_names: Sequence[str], n_real_before: int) -> _DiagnosticsLayout:
    """The layout of the diagnostics outputs: one output group per Diagnostics field
    (fmus.controller_interface.DIAGNOSTICS), the Real ones after ``n_real_before`` Real outputs (u1, u2)."""
    diag: list[_DiagEntry] = [(f, prefix, diagnostic_labels(labels, joint_names, jet_names), t)
                              for f, prefix, labels, t, *_ in DIAGNOSTICS]
    by_type = {t: [e for e in diag if e[3] == t] for t in ("Real", "Integer", "Boolean")}
    names = {t: [n for e in entries for n in (var_names(e[1], e[2]) if e[2] else [e[1]])]
             for t, entries in by_type.items()}
    order = {name: j for j, name in enumerate(Diagnostics.__dataclass_fields__)}
    layout = _DiagnosticsLayout(names, n_fields=len(order), text_field=order["qp_status_text"])
    scalars = {"Real": layout.real_scalars, "Integer": layout.int_fields, "Boolean": layout.bool_fields}
    offsets = {"Real": n_real_before, "Integer": 0, "Boolean": 0}
    for name, _, labels, t in diag:
        n, i = max(len(labels), 1), offsets[t]
        if t == "Real" and labels:
            layout.real_arrays.append((order[name], slice(i, i + n), (3, 3) if name in ("G_B_I0", "G_B_I") else None))
        else:
            scalars[t].append((order[name], i))
        offsets[t] += n
    return layout


class ControllerFmu(FmuInstance):
    """The controller FMU configured like a FlightController(model, params) on ``reference``;
    ``extra``: further parameter values (override)."""

    def __init__(self, fmu_path: str | os.PathLike[str], model: RobotModel, params: ControllerParams,
                 reference: Reference, *, orientation_input: str = "matrix", posture_schedule: bool = False,
                 instance_name: str = "controller", extra: Mapping[str, Any] | None = None) -> None:
        super().__init__(fmu_path, instance_name)
        try:
            self.period = float(params.period)
            J, K = model.joint_names, [j.name for j in model.jets]
            values = controller_parameters(model, params, reference, orientation_input, posture_schedule)
            values.update(extra or {})
            self.initialize(values)
            self.orientation = orientation_input
            rotation = var_names("I_R_B", MAT3) if orientation_input == "matrix" else var_names("I_q_B", QUAT)
            self._in = self.vars(var_names("I_p_B", XYZ) + rotation + var_names("I_v_B", XYZ)
                                 + var_names("I_omega_B", XYZ) + var_names("s", J) + var_names("ds", J)
                                 + var_names("T", K))
            self.m, self.nu = len(K), len(K) + len(J)
            layout = _diagnostics_layout(J, K, self.nu)
            ref = (var_names("ref_I_p_G", XYZ) + var_names("ref_I_v_G", XYZ) + var_names("ref_d_omega_d", XYZ)
                   + var_names("ref_I_R_d", MAT3) + var_names("ref_rpy", ("roll", "pitch", "yaw")))
            self._out_real = self.vars(var_names("u1", K) + var_names("u2", J) + layout.names["Real"] + ref)
            #: the reference the last step used (from the FMU's ref_* outputs)
            self.reference_sample: SimpleNamespace | None = None
            self._out_int = self.vars(layout.names["Integer"])
            self._out_bool = self.vars(layout.names["Boolean"])
            self._real_scalars, self._real_arrays = layout.real_scalars, layout.real_arrays
            self._int_fields, self._bool_fields = layout.int_fields, layout.bool_fields
            # the Diagnostics arguments in field order, filled in place by each outputs()
            self._diag_values: list[Any] = [None] * layout.n_fields
            self._diag_values[layout.text_field] = "(FMU)"
            f = self._slave()
            self._get_real = (f.fmi2GetReal, f.component, self._out_real.vr, self._out_real.n, self._out_real.buf)
            self._get_int = (f.fmi2GetInteger, f.component, self._out_int.vr, self._out_int.n, self._out_int.buf)
            self._get_bool = (f.fmi2GetBoolean, f.component, self._out_bool.vr, self._out_bool.n, self._out_bool.buf)
            self._set_real = (f.fmi2SetReal, f.component, self._in.vr, self._in.n, self._in.buf)
        except BaseException:
            self.close()
            raise

    def set_inputs(self, ps: PlantState) -> None:
        """The controller's inputs <- the plant state ``ps`` (I_R_B as a matrix or a quaternion)."""
        rotation = ps.I_R_B.ravel() if self.orientation == "matrix" else R_to_quat_xyzw(ps.I_R_B)
        np.concatenate((ps.I_p_B, rotation, ps.I_v_B, ps.I_omega_B, ps.s, ps.ds, ps.T), out=self._in.view)
        self._call("fmi2SetReal", *self._set_real)

    def outputs(self) -> tuple[np.ndarray, np.ndarray, Diagnostics]:
        """(u1 [N/s], u2 [rad/s], Diagnostics) from the current outputs."""
        self._call("fmi2GetReal", *self._get_real)
        self._call("fmi2GetInteger", *self._get_int)
        self._call("fmi2GetBoolean", *self._get_bool)
        x = self._out_real.view.copy()
        xs, ints, bools = x.tolist(), self._out_int.view.tolist(), self._out_bool.view.tolist()
        values = self._diag_values  # in Diagnostics' field order, filled in place
        for j, i in self._real_scalars:
            values[j] = xs[i]
        for j, sl, shape in self._real_arrays:
            values[j] = x[sl] if shape is None else x[sl].reshape(shape)
        for j, i in self._int_fields:
            values[j] = ints[i]
        for j, i in self._bool_fields:
            values[j] = bool(bools[i])
        r = x[-21:]
        self.reference_sample = SimpleNamespace(I_p_G=r[0:3], I_v_G=r[3:6], d_omega_d=r[6:9],
                                                I_R_d=r[9:18].reshape(3, 3), rpy=r[18:21])
        return x[:self.m], x[self.m:self.nu], Diagnostics(*values)

    def step(self, t: float, ps: PlantState) -> tuple[np.ndarray, np.ndarray, Diagnostics]:
        """Inputs <- ps (the plant at t), fmi2DoStep(t, period), the outputs."""
        self.set_inputs(ps)
        self.do_step(t, self.period)
        return self.outputs()


class PlantFmu(FmuInstance):
    """The plant FMU in a start state (JetPlant.reset keywords), read through JetPlant's API
    (state, com, com_velocity, jet_frames) for the master's rows."""

    jet_frames_free = True  # the jet frames are FMU outputs read with the state anyway

    def __init__(self, fmu_path: str | os.PathLike[str], start: dict[str, Any], config: PlantConfig,
                 joint_names: Sequence[str], jet_names: Sequence[str], instance_name: str = "plant",
                 bounds_plant: JetPlant | None = None) -> None:
        from fmus.plant_fmu import start_values

        super().__init__(fmu_path, instance_name)
        try:
            self.initialize(start_values(start, config, joint_names, jet_names))
            self.config, self.n, self.m = config, len(joint_names), len(jet_names)
            self._in = self.vars(var_names("u1", jet_names) + var_names("u2", joint_names))
            state_names = (var_names("I_p_B", XYZ) + var_names("I_R_B", MAT3) + var_names("I_v_B", XYZ)
                           + var_names("I_omega_B", XYZ) + var_names("s", joint_names) + var_names("ds", joint_names)
                           + var_names("T", jet_names) + var_names("I_p_G", XYZ) + var_names("I_v_G", XYZ))
            for k in jet_names:
                state_names += var_names(f"jet_p_{k}", XYZ)
            for k in jet_names:
                state_names += var_names(f"jet_l_{k}", XYZ)
            self._out = self.vars(state_names)
            # the plant's own clip counters (the same attributes as JetPlant's)
            self._clip_real = self.vars(var_names("thrust_clip_max", jet_names)
                                        + var_names("joint_clip_max", joint_names))
            self._clip_int = self.vars([f"thrust_clip_count_{k}" for k in jet_names]
                                       + [f"joint_clip_count_{j}" for j in joint_names] + ["rate_saturations"])
            # an imperfect loop's outputs (read when asked): the commanded thrust, the actual thrust's counters;
            # the bounds in force from ``bounds_plant`` (a JetPlant with the same PlantConfig: they depend on it only)
            self._T_cmd = self.vars(var_names("T_cmd", jet_names))
            self._actual_int = self.vars([f"thrust_rate_limit_count_{k}" for k in jet_names]
                                         + [f"thrust_bound_clip_count_{k}" for k in jet_names])
            self._bounds_plant = bounds_plant
            self.steps = 0
            self._read()
        except BaseException:
            self.close()
            raise

    def _read(self) -> None:
        x, n, m = self.get(self._out), self.n, self.m
        i = 21 + 2 * n + m
        self._state = PlantState(t=self.steps * self.config.dt, I_p_B=x[0:3], I_R_B=x[3:12].reshape(3, 3),
                                 I_v_B=x[12:15], I_omega_B=x[15:18], s=x[18:18 + n], ds=x[18 + n:18 + 2 * n],
                                 T=x[18 + 2 * n:18 + 2 * n + m])
        self._com, self._com_v = x[i - 3:i], x[i:i + 3]
        self._jet_p, self._jet_l = x[i + 3:i + 3 + 3 * m].reshape(m, 3), x[i + 3 + 3 * m:i + 3 + 6 * m].reshape(m, 3)
        c, k = self.get(self._clip_real), self.get(self._clip_int)
        self.thrust_clip_max, self.joint_clip_max = c[:m], c[m:]
        self.thrust_clip_count, self.joint_clip_count, self.rate_saturations = k[:m], k[m:m + n], int(k[-1])

    def state(self) -> PlantState:
        """The plant state after the last step (as JetPlant.state)."""
        return self._state

    def com(self) -> np.ndarray:
        """CoM position I_p_G [m] (FMU outputs I_p_G_*)."""
        return self._com

    def com_velocity(self) -> np.ndarray:
        """CoM velocity I_v_G [m/s] (FMU outputs I_v_G_*)."""
        return self._com_v

    def jet_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """(jet positions (m, 3) [m], thrust axes (m, 3)) in I, as JetPlant.jet_frames."""
        return self._jet_p, self._jet_l

    @property
    def T_cmd(self) -> np.ndarray:
        """Commanded thrusts (m,) [N] (FMU outputs T_cmd_<jet>)."""
        return self.get(self._T_cmd)

    @property
    def thrust_rate_limit_count(self) -> np.ndarray:
        """Per jet: steps where the actual thrust's rate limit acted (cumulative)."""
        return self.get(self._actual_int)[:self.m]

    @property
    def thrust_bound_clip_count(self) -> np.ndarray:
        """Per jet: steps where the actual thrust was clipped to its bounds (cumulative)."""
        return self.get(self._actual_int)[self.m:]

    def thrust_bounds(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (T_lo, T_hi) (m,) [N] of the actual thrust at t [s] (default: now), as JetPlant.thrust_bounds."""
        if self._bounds_plant is None:
            raise ValueError("PlantFmu.thrust_bounds needs bounds_plant (a JetPlant with the same PlantConfig)")
        return self._bounds_plant.thrust_bounds(self.steps * self.config.dt if t is None else t)

    def set_state(self, state: Any, steps: int | None = None) -> None:
        """fmi2SetFMUstate, then re-read the outputs; ``steps``: physics steps at that state (for PlantState.t)."""
        super().set_state(state)
        if steps is not None:
            self.steps = steps
        self._read()

    def advance(self, u1: ArrayLike, u2: ArrayLike, t: float, h: float, n_sub: int) -> None:
        """Inputs u1, u2; fmi2DoStep(t, h) = n_sub physics steps; read the new state."""
        self.put(self._in, np.concatenate([u1, u2]))
        self.do_step(t, h)
        self.steps += n_sub
        self._read()


def run_cosim(urdf: UrdfPath, reference: Reference, params: ControllerParams, duration: float,
              plant_config: PlantConfig | None = None, initial: dict[str, Any] | None = None,
              record_links: bool | None = None, posture_schedule: bool = True, *,
              controller_fmu: str | os.PathLike[str], plant_fmu: str | os.PathLike[str] | None = None,
              coupling: str = "gauss-seidel", orientation_input: str = "matrix",
              controller_urdf: UrdfPath | None = None,
              interface: InterfaceConfig | None = None) -> Trace:
    """Fly ``reference`` with the controller FMU (and the plant FMU if ``plant_fmu``) for
    ``duration`` s; arguments as :func:`verification.loops.closed_loop.run_closed_loop`. ``record_links``
    (default: True with the in-process plant) needs the in-process plant. ``interface``
    (plant.sensors.InterfaceConfig) sits between the master's plant outputs and the controller's
    inputs (measure), and between the coupling's command and the plant's inputs (actuate);
    ``controller_urdf``: the robot of the controller FMU's model (its bundled, nominal one) when the
    plant's ``urdf`` is a perturbed robot. Imperfect loops get the rows and meta of run_closed_loop."""
    if coupling not in COUPLINGS:
        raise ValueError(f"run_cosim: coupling = {coupling!r}; expected one of {', '.join(COUPLINGS)}")
    if record_links is None:
        record_links = plant_fmu is None
    if record_links and plant_fmu is not None:
        raise ValueError("run_cosim: record_links = True needs the in-process plant (the plant FMU does not output "
                         "link poses); pass record_links=False")
    setup = loop_setup(urdf, reference, params, duration, plant_config, initial, record_links, posture_schedule,
                       controller_urdf)
    model, trace, h, n_sub = setup.model, setup.trace, setup.params.period, setup.n_sub
    imperfect = loop_imperfections(urdf, setup.plant.config, interface, controller_urdf)
    iface = Interface(interface) if imperfect is not None and interface is not None else None
    if imperfect is not None:
        trace.meta["imperfections"] = imperfect
    trace.meta.update(coupling=coupling, controller_fmu=Path(controller_fmu).name,
                      plant="in-process" if plant_fmu is None else Path(plant_fmu).name)
    joints, jets = model.joint_names, [j.name for j in model.jets]
    with ControllerFmu(controller_fmu, model, setup.params, reference, orientation_input=orientation_input,
                       posture_schedule=setup.schedule is not None) as ctrl:
        fmu_plant = None if plant_fmu is None else PlantFmu(plant_fmu, setup.start, setup.plant.config, joints, jets,
                                                            bounds_plant=setup.plant)
        plant: JetPlant | PlantFmu = setup.plant if fmu_plant is None else fmu_plant
        try:
            held = ctrl.outputs()[:2]  # the controller's outputs before its first step (u = 0)
            for k in range(setup.n_steps + 1):
                t = k * h
                ps = plant.state()
                seen = ps if iface is None else iface.measure(ps)  # what the controller FMU is given at t_k
                u1, u2, d = ctrl.step(t, seen)
                sample = ctrl.reference_sample  # the reference the FMU used at t (the same function, exactly)
                assert sample is not None  # set by every ControllerFmu.outputs
                # ω̇_d is not an FMU output: the master's own copy of the (same, analytic) reference
                sample.d_omega_d_dot = reference.sample(min(t, reference.duration)).d_omega_d_dot
                applied = (u1, u2) if coupling == "gauss-seidel" else held
                record_row(trace, t, plant, ps, sample, applied[0], applied[1], d, record_links)
                if iface is not None:
                    applied = iface.actuate(*applied)
                if imperfect is not None:
                    record_imperfect_row(trace, plant, seen, applied)
                if k < setup.n_steps:
                    try:
                        if fmu_plant is None:
                            setup.plant.advance(applied[0], applied[1], n_sub)
                        else:
                            fmu_plant.advance(applied[0], applied[1], t, h, n_sub)
                    except (PlantDiverged, FmuError) as exc:
                        if isinstance(exc, FmuError) and "plant diverged" not in str(exc):
                            raise
                        trace.meta["diverged"] = {"t": getattr(exc, "t", t + h), "reason": str(exc)}
                        break
                held = (u1, u2)
        finally:
            if fmu_plant is not None:
                fmu_plant.close()
    return finish_trace(trace)
