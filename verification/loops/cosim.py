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

Orientation: the master feeds the controller's I_R_B (matrix) input by default, which makes the
Gauss-Seidel run bit-identical to run_closed_loop; ``orientation_input="quaternion"`` feeds
I_q_B instead (a 1e-16 rounding of I_R_B per step, which the loop amplifies).
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from controller.frames import R_to_quat_xyzw
from controller.laws import Diagnostics
from controller.params import ControllerParams
from fmus.controller_fmu import DIAGNOSTICS, diagnostic_labels, parameter_values
from plant.dart_plant import PlantConfig, PlantDiverged, PlantState
from plant.sensors import Interface
from reports.trace import Trace
from verification.loops.closed_loop import (
    finish_trace,
    loop_imperfections,
    loop_setup,
    record_imperfect_row,
    record_row,
)

COUPLINGS = ("gauss-seidel", "jacobi")
STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


class FmuError(RuntimeError):
    """An FMI call returned a status >= fmi2Discard; the message holds what the FMU logged."""

    def __init__(self, message: str, status: int | None = None):
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class _Vars:
    """Value references of a list of variables of one type, with a reusable ctypes buffer and a
    numpy view of it."""

    kind: str
    vr: object
    buf: object
    n: int
    view: np.ndarray


class FmuInstance:
    """One FMU instance through fmpy's FMU2Slave: extracted to its own temporary directory,
    FMU log messages collected in ``messages`` (and put into every FmuError)."""

    def __init__(self, fmu_path, instance_name: str = "instance"):
        from fmpy import calloc, extract, free, read_model_description
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self.path = Path(fmu_path)
        if not self.path.is_file():
            raise ValueError(f"FMU '{self.path}' does not exist; expected a file built by fmus.build.build_all")
        self.md = read_model_description(str(self.path))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[tuple[str, str]] = []
        self._dir = tempfile.mkdtemp(prefix=f"jetcub_{self.md.coSimulation.modelIdentifier}_")
        self.fmu = None
        try:
            extract(str(self.path), self._dir)
            self._logger = fmi2CallbackLoggerTYPE(self._on_log)
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = self._logger
            self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            # no fmpy.logging.addLoggerProxy: it keeps ONE logger per process (the last registered)
            self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                                 modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
            self._call("fmi2Instantiate", self.fmu.instantiate, callbacks=self._callbacks)
        except BaseException:
            self.close()
            raise

    def _on_log(self, env, instance, status, category, message) -> None:
        # jetcub's FMUs log printf formats without arguments ('%' doubled, FMI 2.0 §2.1.5)
        self.messages.append((STATUS[status] if 0 <= status < len(STATUS) else str(status),
                              message.decode("utf-8", "replace").replace("%%", "%")))

    def _call(self, what: str, fn, *args, **kwargs):
        n0 = len(self.messages)
        try:
            return fn(*args, **kwargs)
        except Exception as exc:  # fmpy raises FMICallException (or Exception) on status > fmi2Warning
            logged = "; ".join(f"[{s}] {m}" for s, m in self.messages[n0:]) or "(nothing logged)"
            raise FmuError(f"{self.path.name}: {what} failed ({exc}): {logged}", getattr(exc, "status", None)) from None

    def vars(self, names) -> _Vars:
        """A reusable handle on the variables ``names`` (all of one type)."""
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

        missing = [n for n in names if n not in self.variables]
        if missing:
            raise ValueError(f"{self.path.name} has no variables {missing}")
        kinds = {self.variables[n].type for n in names}
        if len(kinds) != 1:
            raise ValueError(f"variables {list(names)} have several types {sorted(kinds)}")
        kind = kinds.pop()
        ctype = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}[kind]
        n = len(names)
        buf = (ctype * n)()
        return _Vars(kind, (fmi2ValueReference * n)(*[self.variables[x].valueReference for x in names]), buf, n,
                     np.frombuffer(buf, dtype=np.float64 if kind == "Real" else np.intc))

    def get(self, v: _Vars) -> np.ndarray:
        fn = getattr(self.fmu, f"fmi2Get{v.kind}")
        self._call(f"fmi2Get{v.kind}", fn, self.fmu.component, v.vr, v.n, v.buf)
        return v.view.astype(float if v.kind == "Real" else int)

    def put(self, v: _Vars, values) -> None:
        v.view[:] = values
        fn = getattr(self.fmu, f"fmi2Set{v.kind}")
        self._call(f"fmi2Set{v.kind}", fn, self.fmu.component, v.vr, v.n, v.buf)

    def set_values(self, values: dict) -> None:
        """Set variables by name (any type; strings too)."""
        for name, value in values.items():
            var = self.variables.get(name)
            if var is None:
                raise ValueError(f"{self.path.name} has no variable '{name}'")
            fn = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
                  "String": self.fmu.setString}[var.type]
            self._call(f"fmi2Set{var.type}({name} = {value!r})", fn, [var.valueReference], [value])

    def get_value(self, name: str):
        var = self.variables[name]
        fn = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean,
              "String": self.fmu.getString}[var.type]
        value = self._call(f"fmi2Get{var.type}({name})", fn, [var.valueReference])[0]
        return value.decode("utf-8") if isinstance(value, bytes) else value

    def initialize(self, values: dict | None = None, start_time: float = 0.0) -> None:
        """fmi2SetupExperiment, the start values (parameters), fmi2Enter/ExitInitializationMode."""
        self._call("fmi2SetupExperiment", self.fmu.setupExperiment, startTime=start_time)
        if values:
            self.set_values(values)
        self._call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)
        self._call("fmi2ExitInitializationMode", self.fmu.exitInitializationMode)

    def do_step(self, t: float, h: float) -> None:
        self._call(f"fmi2DoStep({t!r}, {h!r})", self.fmu.doStep, t, h)

    # FMU state (FMI 2.0 §2.1.8)
    def get_state(self):
        return self._call("fmi2GetFMUstate", self.fmu.getFMUstate)

    def set_state(self, state) -> None:
        self._call("fmi2SetFMUstate", self.fmu.setFMUstate, state)

    def free_state(self, state) -> None:
        self._call("fmi2FreeFMUstate", self.fmu.freeFMUstate, state)

    def serialize(self, state) -> bytes:
        return bytes(self._call("fmi2SerializeFMUstate", self.fmu.serializeFMUstate, state))

    def deserialize(self, data: bytes):
        return self._call("fmi2DeSerializeFMUstate", self.fmu.deSerializeFMUstate, data)

    def close(self) -> None:
        """fmi2Terminate (if possible), fmi2FreeInstance, remove the extracted files."""
        if self.fmu is not None and getattr(self.fmu, "component", None) is not None:
            try:
                self.fmu.terminate()
            except Exception:  # noqa: BLE001 - freeing is what matters
                pass
            self.fmu.freeInstance()
            self.fmu = None
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def var_names(prefix: str, labels) -> list[str]:
    """FMU variable names f"{prefix}_{label}" (the naming of fmus.fmi_layer.Group)."""
    return [f"{prefix}_{x}" for x in labels]


XYZ, QUAT = ("x", "y", "z"), ("x", "y", "z", "w")
MAT3 = tuple(f"{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))


def controller_parameters(model, params: ControllerParams, reference, orientation_input: str = "matrix",
                          posture_schedule: bool = False) -> dict:
    """The controller FMU's parameter values {name: value} for a FlightController(model, params)
    flying ``reference`` (a controller.references.Reference: name, I_p_G0, rpy0)."""

    values = parameter_values(params, model)
    values.update(reference=reference.name, ref_default_rpy0=False, orientation_input=orientation_input,
                  posture_schedule=bool(posture_schedule))
    values.update(zip(var_names("ref_I_p_G0", XYZ), map(float, reference.I_p_G0)))
    values.update(zip(var_names("ref_rpy0", ("roll", "pitch", "yaw")), map(float, reference.rpy0)))
    return values


class ControllerFmu(FmuInstance):
    """The controller FMU configured like a FlightController(model, params) on ``reference``;
    ``extra``: further parameter values (override)."""

    def __init__(self, fmu_path, model, params: ControllerParams, reference, *, orientation_input: str = "matrix",
                 posture_schedule: bool = False, instance_name: str = "controller", extra: dict | None = None):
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
            # the diagnostics: one output group per Diagnostics field (fmus.controller_fmu.DIAGNOSTICS)
            diag = [(f, prefix, diagnostic_labels(labels, J, K), t, *rest)
                    for f, prefix, labels, t, *rest in DIAGNOSTICS]
            self._diag = {t: [e for e in diag if e[3] == t] for t in ("Real", "Integer", "Boolean")}
            names = {t: [n for e in entries for n in (var_names(e[1], e[2]) if e[2] else [e[1]])]
                     for t, entries in self._diag.items()}
            ref = (var_names("ref_I_p_G", XYZ) + var_names("ref_I_v_G", XYZ) + var_names("ref_d_omega_d", XYZ)
                   + var_names("ref_I_R_d", MAT3) + var_names("ref_rpy", ("roll", "pitch", "yaw")))
            self._out_real = self.vars(var_names("u1", K) + var_names("u2", J) + names["Real"] + ref)
            self.reference_sample = None  # the reference the last step used (from the FMU's ref_* outputs)
            self._out_int = self.vars(names["Integer"])
            self._out_bool = self.vars(names["Boolean"])
            self.m, self.nu = len(K), len(K) + len(J)
            # how to read each Diagnostics field: Real scalars (field, position), Real arrays (field,
            # slice, 2-D shape or None), Integer and Boolean scalars (field, position), from one fmi2Get* per type
            self._real_scalars, self._real_arrays, self._int_fields, self._bool_fields = [], [], [], []
            offsets = {"Real": self.nu, "Integer": 0, "Boolean": 0}
            for field, _, labels, t, *_ in diag:
                n, i = max(len(labels), 1), offsets[t]
                if t == "Real" and labels:
                    self._real_arrays.append((field, slice(i, i + n), (3, 3) if field in ("G_B_I0", "G_B_I") else None))
                else:
                    {"Real": self._real_scalars, "Integer": self._int_fields, "Boolean": self._bool_fields}[t].append(
                        (field, i))
                offsets[t] += n
            # fields by their position in Diagnostics (positional construction); qp_status_text is no output
            order = {name: j for j, name in enumerate(Diagnostics.__dataclass_fields__)}
            self._diag_values = [None] * len(order)
            self._diag_values[order["qp_status_text"]] = "(FMU)"
            self._real_scalars = [(order[fl], i) for fl, i in self._real_scalars]
            self._real_arrays = [(order[fl], sl, shape) for fl, sl, shape in self._real_arrays]
            self._int_fields = [(order[fl], i) for fl, i in self._int_fields]
            self._bool_fields = [(order[fl], i) for fl, i in self._bool_fields]
            f = self.fmu
            self._get_real = (f.fmi2GetReal, f.component, self._out_real.vr, self._out_real.n, self._out_real.buf)
            self._get_int = (f.fmi2GetInteger, f.component, self._out_int.vr, self._out_int.n, self._out_int.buf)
            self._get_bool = (f.fmi2GetBoolean, f.component, self._out_bool.vr, self._out_bool.n, self._out_bool.buf)
            self._set_real = (f.fmi2SetReal, f.component, self._in.vr, self._in.n, self._in.buf)
        except BaseException:
            self.close()
            raise

    def set_inputs(self, ps: PlantState) -> None:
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

    def __init__(self, fmu_path, start: dict, config: PlantConfig, joint_names, jet_names,
                 instance_name: str = "plant", bounds_plant=None):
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
        return self._state

    def com(self) -> np.ndarray:
        return self._com

    def com_velocity(self) -> np.ndarray:
        return self._com_v

    def jet_frames(self) -> tuple[np.ndarray, np.ndarray]:
        return self._jet_p, self._jet_l

    @property
    def T_cmd(self) -> np.ndarray:
        """Commanded thrusts (m,) [N] (FMU outputs T_cmd_<jet>)."""
        return self.get(self._T_cmd)

    @property
    def thrust_rate_limit_count(self) -> np.ndarray:
        return self.get(self._actual_int)[:self.m]

    @property
    def thrust_bound_clip_count(self) -> np.ndarray:
        return self.get(self._actual_int)[self.m:]

    def thrust_bounds(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (T_lo, T_hi) (m,) [N] of the actual thrust at t [s] (default: now), as JetPlant.thrust_bounds."""
        if self._bounds_plant is None:
            raise ValueError("PlantFmu.thrust_bounds needs bounds_plant (a JetPlant with the same PlantConfig)")
        return self._bounds_plant.thrust_bounds(self.steps * self.config.dt if t is None else t)

    def set_state(self, state, steps: int | None = None) -> None:
        """fmi2SetFMUstate, then re-read the outputs; ``steps``: physics steps at that state (for PlantState.t)."""
        super().set_state(state)
        if steps is not None:
            self.steps = steps
        self._read()

    def advance(self, u1, u2, t: float, h: float, n_sub: int) -> None:
        """Inputs u1, u2; fmi2DoStep(t, h) = n_sub physics steps; read the new state."""
        self.put(self._in, np.concatenate([u1, u2]))
        self.do_step(t, h)
        self.steps += n_sub
        self._read()


def run_cosim(urdf, reference, params: ControllerParams, duration: float, plant_config: PlantConfig | None = None,
              initial: dict | None = None, record_links: bool | None = None, posture_schedule: bool = True, *,
              controller_fmu, plant_fmu=None, coupling: str = "gauss-seidel",
              orientation_input: str = "matrix", controller_urdf=None, interface=None) -> Trace:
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
        plant = setup.plant if plant_fmu is None else PlantFmu(plant_fmu, setup.start, setup.plant.config, joints, jets,
                                                               bounds_plant=setup.plant)
        try:
            held = ctrl.outputs()[:2]  # the controller's outputs before its first step (u = 0)
            for k in range(setup.n_steps + 1):
                t = k * h
                ps = plant.state()
                seen = ps if iface is None else iface.measure(ps)  # what the controller FMU is given at t_k
                u1, u2, d = ctrl.step(t, seen)
                sample = ctrl.reference_sample  # the reference the FMU used at t (the same function, exactly)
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
                        if plant_fmu is None:
                            plant.advance(applied[0], applied[1], n_sub)
                        else:
                            plant.advance(applied[0], applied[1], t, h, n_sub)
                    except (PlantDiverged, FmuError) as exc:
                        if isinstance(exc, FmuError) and "plant diverged" not in str(exc):
                            raise
                        trace.meta["diverged"] = {"t": getattr(exc, "t", t + h), "reason": str(exc)}
                        break
                held = (u1, u2)
        finally:
            if plant_fmu is not None:
                plant.close()
    return finish_trace(trace)
