"""The FMI 2.0 co-simulation layer shared by jetcub's pythonfmu slaves (controller and plant).

pythonfmu 0.7 provides the FMI C API and forwards every call to a Python ``Fmi2Slave``. This
module adds, in one place, what its defaults lack:

- **Declarations** (:class:`Group`): every variable has a description with its unit and frame, a
  unit from the model description's UnitDefinitions, and a valid causality / variability /
  initial combination (FMI 2.0 §2.2.7, table of combinations); Real start values are written with
  17 significant digits (exact round trip, pythonfmu writes 16); the ModelStructure lists every
  output with ``dependencies=""`` (outputs change only in fmi2DoStep: no direct feedthrough) and
  every ``initial="calculated"`` output in InitialUnknowns with the parameters it depends on
  (§2.2.8). Result: ``fmpy.validate_fmu`` and ``fmutool -check`` report no problems.
- **Guarded calls**: a Python exception never reaches pythonfmu's C++ wrapper, which would turn
  it into fmi2Fatal *and* release the instance's Python objects (a later call then uses freed
  memory). A rejected call logs an error message naming the variable, the value and what was
  expected, and changes nothing. The status shim built with the FMU (``fmus/fmi2_status_shim.c``)
  returns fmi2Error for every call that logged an error (FMI 2.0 §2.1.3: "the FMU encountered an
  error"); pythonfmu alone would return fmi2Discard from such an fmi2DoStep and fmi2OK from a set.
- **Time**: fmi2DoStep checks ``currentCommunicationPoint`` against start time + n quanta (the
  Modelica Reference-FMUs do the same) and ``communicationStepSize`` against the quantum (the
  control period, or a multiple of the physics step), within :data:`TIME_TOL` (FMI 2.0 §4.2.2).
- **FMU state** (FMI 2.0 §2.1.8, fmi2GetFMUstate/SetFMUstate/SerializeFMUstate): every variable
  value, the FMI phase, the time base and the slave's own internal state (``save_state`` /
  ``load_state``), as JSON with exact floats.
- **Phases** of the co-simulation state machine (FMI 2.0 §4.2.4): instantiated -> initialization
  mode -> stepping (slaveInitialized) -> terminated; ``failed`` after an initialization error.

The class is named ``Fmi2Slave`` on purpose: pythonfmu's C++ loader finds the model class in the
slave script with the regular expression ``^class (\\w+)\\(\\s*Fmi2Slave\\s*\\):``, so a slave
script binds this class to the name ``Fmi2Slave`` and declares ``class JetcubX(Fmi2Slave):``.
"""

from __future__ import annotations

import json
import math
import traceback
import uuid
from dataclasses import dataclass
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

import numpy as np
import pythonfmu
from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

REAL, INTEGER, BOOLEAN, STRING = "Real", "Integer", "Boolean", "String"
PARAMETER, INPUT, OUTPUT = "parameter", "input", "output"
FIXED, TUNABLE, DISCRETE, CONTINUOUS = "fixed", "tunable", "discrete", "continuous"
EXACT, CALCULATED = "exact", "calculated"

#: tolerance on communication points and step sizes [s]: 1 ns, the time resolution of libcosim
TIME_TOL = 1e-9

INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED, FAILED = (
    "instantiated", "initialization mode", "stepping", "terminated", "failed")

#: SI base-unit exponents (FMI 2.0 §2.2.2 UnitDefinitions) of the units used by jetcub's FMUs
UNITS: dict[str, dict[str, int]] = {
    "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2}, "N/s": {"kg": 1, "m": 1, "s": -3}, "s": {"s": 1},
    "1/s": {"s": -1}, "1/s2": {"s": -2}, "kg.m2": {"kg": 1, "m": 2}, "kg.m2/s": {"kg": 1, "m": 2, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2}, "N.m/s": {"kg": 1, "m": 2, "s": -3}, "s2/N2": {"kg": -2, "m": -2, "s": 6},
    "1": {},
}

_TYPES = {REAL: Real, INTEGER: Integer, BOOLEAN: Boolean, STRING: String}
_PY = {REAL: float, INTEGER: int, BOOLEAN: bool, STRING: str}
_CAUSALITY = {PARAMETER: Fmi2Causality.parameter, INPUT: Fmi2Causality.input, OUTPUT: Fmi2Causality.output}
_VARIABILITY = {FIXED: Fmi2Variability.fixed, TUNABLE: Fmi2Variability.tunable,
                DISCRETE: Fmi2Variability.discrete, CONTINUOUS: Fmi2Variability.continuous}
_INITIAL = {EXACT: Fmi2Initial.exact, CALCULATED: Fmi2Initial.calculated, None: None}


@dataclass(frozen=True)
class Group:
    """A block of scalar FMU variables named ``f"{prefix}_{label}"`` (or ``prefix`` if no labels).

    Values live in ``slave.values[prefix]``: a float array for Real groups with labels, else a
    scalar. ``description`` may contain ``{label}``; it must give the unit and the frame.
    ``start``: default value(s). ``choices``: allowed String values. ``depends``: for
    ``initial="calculated"`` outputs, the parameter prefixes they are computed from.
    """

    prefix: str
    labels: tuple[str, ...]
    type: str
    causality: str
    variability: str
    description: str
    unit: str | None = None
    start: object = 0.0
    initial: str | None = None
    choices: tuple[str, ...] | None = None
    depends: tuple[str, ...] = ()
    min: float | None = None
    max: float | None = None

    def __post_init__(self) -> None:
        if self.unit is not None and self.unit not in UNITS:
            raise ValueError(f"Group '{self.prefix}': unit {self.unit!r} is not in UNITS")
        if self.labels and self.type != REAL:
            raise ValueError(f"Group '{self.prefix}': only Real groups have labels")

    def describe(self, i: int) -> str:
        return self.description.replace("{label}", self.labels[i]) if self.labels else self.description

    @property
    def names(self) -> list[str]:
        return [f"{self.prefix}_{label}" for label in self.labels] if self.labels else [self.prefix]


def xml_double(v: float) -> str:
    """An xs:double literal that reads back to exactly ``v`` (17 significant digits via repr)."""
    v = float(v)
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "INF" if v > 0 else "-INF"
    return repr(v)


class SlaveError(Exception):
    """A rejected FMI call: the message says what was wrong (name, value, expected)."""


class Fmi2Slave(pythonfmu.Fmi2Slave):
    """pythonfmu's Fmi2Slave with declared groups, guarded calls, checked time and full state.

    Subclasses declare their groups in ``__init__`` with :meth:`declare`, set ``self.quantum``
    (the time step [s] every communication step must be a multiple of; ``self.single_quantum``:
    exactly one quantum per step) and implement:

    - ``initialize()``: at fmi2ExitInitializationMode: build the model from the parameters and
      compute the initial outputs; raise to reject (the message is logged);
    - ``preview()`` (optional): outputs in initialization mode after a parameter changed;
    - ``apply_tunables()``: a tunable parameter changed since the last step;
    - ``step(n_quanta)``: one communication step from the current inputs; it must either commit
      all its results or raise leaving the instance unchanged;
    - ``save_state() -> dict`` / ``load_state(dict)``: the internal state (JSON-able).
    """

    quantum: float = 0.0
    single_quantum: bool = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.values: dict[str, object] = {}
        self.groups: dict[str, Group] = {}
        self._var_group: dict[int, tuple[Group, int]] = {}
        self._getters: dict[str, dict[int, object]] = {t: {} for t in _TYPES}  # type -> vr -> getter
        self._vr_of: dict[str, int] = {}
        self._inputs, self._input_index, self._set_cache = np.zeros(0), {}, {}
        self._input_vrs: set[int] = set()  # Real array inputs (the fast path of fmi2SetReal)
        self._input_groups: list[Group] = []
        # Real outputs (the fast path of fmi2GetReal): array groups are views of one buffer, scalar
        # groups stay Python floats in ``values``; a plan per requested list of value references
        self._outputs, self._output_index, self._get_cache = np.zeros(0), {}, {}
        self._output_groups: list[Group] = []
        self._output_views: list[tuple[str, np.ndarray]] = []
        self.phase = INSTANTIATED
        self.t0 = 0.0
        self.n = 0  # quanta stepped since t0
        self.dirty = False  # a tunable parameter changed since the last step
        self._preview_due = True
        self.failure: str | None = None
        meta = Path(self.resources or ".") / "jetcub_bundle.json"
        if meta.is_file():  # deterministic GUID: the build's hash of the bundled sources and URDF
            sha = json.loads(meta.read_text())["sha256"]
            self.guid = uuid.uuid5(uuid.NAMESPACE_URL, f"jetcub:{type(self).__name__}:{sha}")

    def resource(self, name: str) -> Path:
        """A file bundled in the FMU's resources folder (FileNotFoundError naming it if missing)."""
        path = Path(self.resources or ".") / name
        if not path.is_file():
            raise FileNotFoundError(f"{type(self).__name__}: {path} is missing; expected it in the FMU resources")
        return path

    # --- declarations ---------------------------------------------------------------------
    def declare(self, group: Group) -> None:
        """Register the group's variables (value references in declaration order)."""
        if group.prefix in self.groups:
            raise ValueError(f"group '{group.prefix}' declared twice")
        self.groups[group.prefix] = group
        if group.labels:
            start = np.broadcast_to(np.asarray(group.start, dtype=float), (len(group.labels),)).copy()
            self.values[group.prefix] = start
        else:
            self.values[group.prefix] = _PY[group.type](group.start)
        cls = _TYPES[group.type]
        initial = group.initial
        if group.causality == PARAMETER:
            initial = EXACT
        elif group.causality == INPUT:
            initial = None  # FMI 2.0 §2.2.7: no initial attribute on inputs
        for i, name in enumerate(group.names):
            var = cls(name, causality=_CAUSALITY[group.causality], variability=_VARIABILITY[group.variability],
                      initial=_INITIAL[initial], description=group.describe(i),
                      getter=self._getter(group, i), setter=self._setter(group, i))
            self.register_variable(var, nested=False)
            self._var_group[var.value_reference] = (group, i)
            self._getters[group.type][var.value_reference] = var.getter
            self._vr_of[name] = var.value_reference
            if group.labels and group.causality == INPUT:
                self._input_vrs.add(var.value_reference)
        if group.causality == INPUT and group.type == REAL:
            self._input_groups.append(group)
        if group.causality == OUTPUT and group.type == REAL:
            self._output_groups.append(group)

    def _getter(self, group: Group, i: int):
        values, prefix, cast = self.values, group.prefix, _PY[group.type]
        if group.labels:
            return lambda: float(values[prefix][i])
        return lambda: cast(values[prefix])

    def _setter(self, group: Group, i: int):
        values, prefix, cast = self.values, group.prefix, _PY[group.type]
        if group.labels:
            def set_element(v):
                values[prefix][i] = v
            return set_element
        return lambda v: values.__setitem__(prefix, cast(v))

    def vector(self, prefix: str) -> np.ndarray:
        return self.values[prefix]

    # --- logging --------------------------------------------------------------------------
    def error(self, message: str) -> None:
        """Log ``message`` with status fmi2Error (the status shim then returns fmi2Error).
        '%' is doubled: FMI 2.0 §2.1.5 logger messages are printf formats."""
        self.log(message.replace("%", "%%"), Fmi2Status.error, "logStatusError")

    def _guard(self, what: str, exc: BaseException) -> None:
        if isinstance(exc, (SlaveError, ValueError)):
            self.error(f"{what}: {exc}")
        else:  # a bug: say where
            tb = traceback.extract_tb(exc.__traceback__)[-1]
            self.error(f"{what}: internal error {type(exc).__name__}: {exc} ({tb.filename}:{tb.lineno})")

    # --- fmi2Get*/fmi2Set* (FMI 2.0 §2.1.7) ------------------------------------------------
    def _get(self, vrs, kind: str):
        try:
            if self.phase == INITIALIZATION and self._preview_due:
                self._preview_due = False
                self.preview()
            if kind == REAL and self._output_index:  # fast path: Real outputs (packed)
                key = tuple(vrs)
                plan = self._get_cache.get(key)
                if plan is None:
                    plan = self._get_cache[key] = self._get_plan(vrs)
                if plan:
                    index, scalars = plan
                    out = self._outputs.take(index).tolist()
                    values = self.values
                    for i, prefix in scalars:
                        out[i] = float(values[prefix])
                    return out
            try:  # every reference is a variable of this type
                return [g() for g in map(self._getters[kind].__getitem__, vrs)]
            except KeyError:
                pass  # an unknown reference or another type: the checked path below reports it
            out = []
            for vr in vrs:
                var = self.vars.get(vr)
                if var is None or not isinstance(var, _TYPES[kind]):
                    raise SlaveError(f"valueReference {vr} is not a {kind} variable of this FMU")
                out.append(var.getter())
            return out
        except Exception as exc:  # noqa: BLE001 - never let an exception reach pythonfmu
            self._guard(f"fmi2Get{kind}", exc)
            return [_PY[kind]() for _ in vrs]

    def _get_plan(self, vrs):
        """(buffer positions, [(list position, prefix) of scalar outputs]) for a list of Real output
        value references, or False if one of them is not a Real output."""
        index, scalars = [], []
        for i, vr in enumerate(vrs):
            pos = self._output_index.get(vr)
            if pos is None:
                group_i = self._var_group.get(vr)
                if group_i is None or group_i[0].causality != OUTPUT or group_i[0].type != REAL:
                    return False
                scalars.append((i, group_i[0].prefix))
                pos = 0
            index.append(pos)
        return np.array(index, dtype=np.intp), tuple(scalars)

    def output_positions(self, prefixes) -> np.ndarray:
        """Positions in the output buffer of the Real array output groups ``prefixes``, concatenated
        in that order: ``write_outputs(positions, values)`` sets them all at once (after
        fmi2ExitInitializationMode; each group stays the array ``values[prefix]``)."""
        return np.array([self._output_index[self._vr_of[name]] for p in prefixes for name in self.groups[p].names],
                        dtype=np.intp)

    def write_outputs(self, positions: np.ndarray, values: np.ndarray) -> None:
        self._outputs[positions] = values

    def _set(self, vrs, values, kind: str) -> None:
        if kind == REAL and self.phase == STEPPING:  # fast path: Real inputs (checked in fmi2DoStep)
            key = tuple(vrs)
            index = self._set_cache.get(key)
            if index is None and all(vr in self._input_vrs for vr in vrs):
                index = self._set_cache[key] = np.array([self._input_index[vr] for vr in vrs], dtype=np.intp)
            if index is not None:
                self._inputs[index] = values
                return
        for vr, value in zip(vrs, values):
            try:
                var = self.vars.get(vr)
                if var is None or not isinstance(var, _TYPES[kind]):
                    raise SlaveError(f"valueReference {vr} is not a {kind} variable of this FMU")
                group, _ = self._var_group[vr]
                self._check_settable(var.name, group, value)
                var.setter(value)
                if group.causality == PARAMETER:
                    self._preview_due = True
                    if self.phase == STEPPING:
                        self.dirty = True
            except Exception as exc:  # noqa: BLE001
                self._guard(f"fmi2Set{kind}", exc)

    def _check_settable(self, name: str, group: Group, value) -> None:
        if group.causality == OUTPUT:
            raise SlaveError(f"'{name}' is an output; it cannot be set (FMI 2.0 §2.2.7)")
        if self.phase in (TERMINATED,):
            raise SlaveError(f"'{name}' cannot be set after fmi2Terminate")
        if group.causality == PARAMETER and group.variability == FIXED and self.phase == STEPPING:
            raise SlaveError(f"parameter '{name}' is fixed: it can be set only before fmi2ExitInitializationMode "
                             f"(FMI 2.0 §2.2.7, variability=\"fixed\")")
        if group.type == REAL and group.causality == PARAMETER and not math.isfinite(value):
            raise SlaveError(f"parameter '{name}' = {value!r}; expected a finite number"
                             + (f" [{group.unit}]" if group.unit else ""))
        if group.choices is not None and value not in group.choices:
            raise SlaveError(f"parameter '{name}' = {value!r}; expected one of {', '.join(group.choices)}")

    def get_real(self, vrs):
        return self._get(vrs, REAL)

    def get_integer(self, vrs):
        return self._get(vrs, INTEGER)

    def get_boolean(self, vrs):
        return self._get(vrs, BOOLEAN)

    def get_string(self, vrs):
        return self._get(vrs, STRING)

    def set_real(self, vrs, values):
        self._set(vrs, values, REAL)

    def set_integer(self, vrs, values):
        self._set(vrs, values, INTEGER)

    def set_boolean(self, vrs, values):
        self._set(vrs, values, BOOLEAN)

    def set_string(self, vrs, values):
        self._set(vrs, values, STRING)

    # --- the state machine (FMI 2.0 §4.2.4) ------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            if not math.isfinite(start_time):
                raise SlaveError(f"startTime = {start_time!r}; expected a finite time [s]")
            self.t0 = float(start_time)
        except Exception as exc:  # noqa: BLE001
            self._guard("fmi2SetupExperiment", exc)

    def enter_initialization_mode(self):
        self.phase = INITIALIZATION
        self._preview_due = True

    def exit_initialization_mode(self):
        try:
            self._pack_inputs()
            self._pack_outputs()
            self.initialize()
            self._keep_outputs_packed()
            self.n, self.dirty, self.failure = 0, False, None
            self.phase = STEPPING
        except Exception as exc:  # noqa: BLE001
            self.phase, self.failure = FAILED, str(exc)
            self._guard("fmi2ExitInitializationMode", exc)

    def terminate(self):
        self.phase = TERMINATED

    def do_step(self, current_time, step_size):
        """FMI 2.0 §4.2.2 fmi2DoStep: check the call, then ``step``; False (logged) = rejected."""
        try:
            n_quanta = self._check_step(current_time, step_size)
            self.check_inputs()
            if self.dirty:
                self.apply_tunables()
                self.dirty = False
            self.step(n_quanta)
            self._keep_outputs_packed()
            self.n += n_quanta
            return True
        except Exception as exc:  # noqa: BLE001
            self._guard(f"fmi2DoStep(currentCommunicationPoint={current_time!r}, communicationStepSize={step_size!r})",
                        exc)
            return False

    def _check_step(self, t: float, h: float) -> int:
        if self.phase != STEPPING:
            why = f" ({self.failure})" if self.phase == FAILED else ""
            raise SlaveError(f"called in state '{self.phase}'{why}; expected after a successful "
                             f"fmi2ExitInitializationMode")
        q = self.quantum
        m = round(h / q) if math.isfinite(h) else 0
        if m < 1 or abs(h - m * q) > TIME_TOL or (self.single_quantum and m != 1):
            expected = f"{q!r} s" if self.single_quantum else f"a positive integer multiple of {q!r} s"
            raise SlaveError(f"communicationStepSize = {h!r} s; expected {expected}")
        t_expected = self.t0 + self.n * q
        if not math.isfinite(t) or abs(t - t_expected) > TIME_TOL:
            raise SlaveError(f"currentCommunicationPoint = {t!r} s drifted from the expected {t_expected!r} s "
                             f"(start time {self.t0!r} s + {self.n} steps of {q!r} s, tolerance {TIME_TOL} s)")
        return m

    def _pack_inputs(self) -> None:
        """All Real array inputs in one buffer (values[prefix] become views of it): one finiteness
        test per step and one fancy assignment per fmi2SetReal."""
        sizes = [len(g.labels) for g in self._input_groups]
        buf = np.concatenate([self.values[g.prefix] for g in self._input_groups]) if sizes else np.zeros(0)
        offset, self._input_index = 0, {}
        for g, n in zip(self._input_groups, sizes):
            self.values[g.prefix] = buf[offset:offset + n]
            for i, name in enumerate(g.names):
                self._input_index[self._vr_of[name]] = offset + i
            offset += n
        self._inputs, self._set_cache = buf, {}

    def _pack_outputs(self) -> None:
        """All Real array outputs in one buffer (values[prefix] become views of it): fmi2GetReal
        answers with one gather; scalar Real outputs are read from ``values``."""
        groups = [g for g in self._output_groups if g.labels]
        buf = np.concatenate([self.values[g.prefix] for g in groups]) if groups else np.zeros(0)
        offset, self._output_index, self._output_views = 0, {}, []
        for g in groups:
            n = len(g.labels)
            self.values[g.prefix] = view = buf[offset:offset + n]
            self._output_views.append((g.prefix, view))
            for i, name in enumerate(g.names):
                self._output_index[self._vr_of[name]] = offset + i
            offset += n
        self._outputs, self._get_cache = buf, {}

    def _keep_outputs_packed(self) -> None:
        """A hook that replaced an output array (instead of writing into it) gets it copied into
        the buffer, and the view back."""
        values = self.values
        for prefix, view in self._output_views:
            if values[prefix] is not view:
                view[:] = values[prefix]
                values[prefix] = view

    def check_inputs(self) -> None:
        """Every Real input finite; the message names the input, its value and unit."""
        if np.isfinite(self._inputs).all():
            return
        for g in self._input_groups:
            bad = np.flatnonzero(~np.isfinite(self.values[g.prefix]))
            if bad.size:
                i, unit = int(bad[0]), f" [{g.unit}]" if g.unit else ""
                raise SlaveError(f"input '{g.names[i]}' = {float(self.values[g.prefix][i])!r}; expected a finite "
                                 f"number{unit}")

    # --- hooks ------------------------------------------------------------------------------
    def initialize(self) -> None:
        raise NotImplementedError

    def preview(self) -> None:
        """Outputs during initialization mode (default: nothing to compute)."""

    def apply_tunables(self) -> None:
        raise NotImplementedError

    def step(self, n_quanta: int) -> None:
        raise NotImplementedError

    def save_state(self) -> dict:
        raise NotImplementedError

    def load_state(self, state: dict) -> None:
        raise NotImplementedError

    # --- FMU state (FMI 2.0 §2.1.8) ---------------------------------------------------------
    def _get_fmu_state(self):
        try:
            values = {}
            for prefix, v in self.values.items():
                values[prefix] = [float(x) for x in v] if isinstance(v, np.ndarray) else v
            return {"format": "jetcub-fmu-state-1", "model": type(self).__name__, "phase": self.phase,
                    "t0": self.t0, "n": self.n, "dirty": self.dirty, "failure": self.failure,
                    "values": values, "slave": self.save_state() if self.phase == STEPPING else None}
        except Exception as exc:  # noqa: BLE001
            self._guard("fmi2GetFMUstate", exc)
            return {"format": "invalid", "reason": str(exc)}

    def _set_fmu_state(self, state):
        try:
            if not isinstance(state, dict) or state.get("format") != "jetcub-fmu-state-1":
                reason = state.get("reason", "") if isinstance(state, dict) else ""
                raise SlaveError(f"not a jetcub FMU state {reason}".rstrip())
            if state.get("model") != type(self).__name__:
                raise SlaveError(f"the state is of model {state.get('model')!r}; expected {type(self).__name__!r}")
            for prefix, v in state["values"].items():
                g = self.groups.get(prefix)
                if g is None:
                    raise SlaveError(f"the state has an unknown variable group '{prefix}'")
                if g.labels:
                    arr = np.asarray(v, dtype=float)
                    if arr.shape != (len(g.labels),):
                        raise SlaveError(f"the state has {arr.size} values for '{prefix}'; expected {len(g.labels)}")
            if self._input_groups and self._inputs.size == 0:
                self._pack_inputs()
            if self._output_groups and not self._output_views:
                self._pack_outputs()
            for prefix, v in state["values"].items():
                g = self.groups[prefix]
                if g.labels:
                    self.values[prefix][:] = v  # in place: input groups are views of one buffer
                else:
                    self.values[prefix] = _PY[g.type](v)
            self.phase, self.t0, self.n = state["phase"], float(state["t0"]), int(state["n"])
            self.dirty, self.failure = bool(state["dirty"]), state["failure"]
            if self.phase == STEPPING:
                self.load_state(state["slave"])
            self._keep_outputs_packed()
        except Exception as exc:  # noqa: BLE001
            self._guard("fmi2SetFMUstate", exc)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return json.dumps(state, allow_nan=True).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        try:
            return json.loads(state.decode("utf-8"))
        except Exception as exc:  # noqa: BLE001 - reported by _set_fmu_state
            return {"format": "invalid", "reason": f"(fmi2DeSerializeFMUstate: {type(exc).__name__}: {exc})"}

    # --- the model description --------------------------------------------------------------
    def to_xml(self, model_options=None):
        """pythonfmu's modelDescription plus units, exact start values and a full ModelStructure."""
        root = super().to_xml(model_options or {})
        index = {v.name: i + 1 for i, v in enumerate(self.vars.values())}  # FMI 2.0 §2.2.8: 1-based
        used = set()
        for var, el in zip(self.vars.values(), root.find("ModelVariables")):
            group, i = self._var_group[var.value_reference]
            type_el = el[0]
            if group.type == REAL:
                if "start" in type_el.attrib:
                    type_el.set("start", xml_double(var.getter()))
                if group.unit is not None:
                    type_el.set("unit", group.unit)
                    used.add(group.unit)
                if group.min is not None:
                    type_el.set("min", xml_double(group.min))
                if group.max is not None:
                    type_el.set("max", xml_double(group.max))
        if used:
            units = Element("UnitDefinitions")
            for name in sorted(used):
                SubElement(SubElement(units, "Unit", name=name), "BaseUnit",
                           {k: str(e) for k, e in UNITS[name].items()})
            root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
        root.remove(root.find("ModelStructure"))
        structure = SubElement(root, "ModelStructure")
        outputs = [v for v in self.vars.values() if self._var_group[v.value_reference][0].causality == OUTPUT]
        if outputs:
            node = SubElement(structure, "Outputs")
            for v in outputs:  # no direct feedthrough: outputs change only in fmi2DoStep
                SubElement(node, "Unknown", index=str(index[v.name]), dependencies="")
        calculated = [v for v in outputs if self._var_group[v.value_reference][0].initial == CALCULATED]
        if calculated:
            node = SubElement(structure, "InitialUnknowns")
            for v in calculated:
                deps = sorted(index[name] for p in self._var_group[v.value_reference][0].depends
                              for name in self.groups[p].names)
                SubElement(node, "Unknown", index=str(index[v.name]), dependencies=" ".join(map(str, deps)))
        return root
