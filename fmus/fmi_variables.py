"""The variables of jetcub's pythonfmu slaves: declared, read and written (FMI 2.0 §2.1.7).

:class:`VariableSlave` is the half of ``fmus.fmi_layer.Fmi2Slave`` that holds the variable values:

- **Declarations**: :meth:`VariableSlave.declare` registers a :class:`fmus.fmi_declarations.Group`
  (value references in declaration order); ``to_xml`` writes units, exact start values and the
  full ModelStructure (:func:`fmus.fmi_declarations.complete_model_description`).
- **Guarded fmi2Get*/fmi2Set***: a Python exception never reaches pythonfmu's C++ wrapper (see
  fmus.fmi_layer); a rejected set logs an error naming the variable, the value and what was
  expected, and changes nothing; outputs, fixed parameters after initialization and every
  variable after fmi2Terminate cannot be set.
- **Packed Real buffers**: from fmi2ExitInitializationMode on, the Real array inputs are views of
  one buffer (one finiteness test per step, one fancy assignment per fmi2SetReal) and so are the
  Real array outputs (one gather per fmi2GetReal).
"""

from __future__ import annotations

import json
import math
import traceback
import uuid
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Literal
from xml.etree.ElementTree import Element

import numpy as np
import pythonfmu
from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from .fmi_declarations import (
    BOOLEAN,
    CALCULATED,
    CONTINUOUS,
    DISCRETE,
    EXACT,
    FIXED,
    INPUT,
    INTEGER,
    OUTPUT,
    PARAMETER,
    PYTHON_TYPES,
    REAL,
    STRING,
    TUNABLE,
    Group,
    SlaveError,
    complete_model_description,
)

#: the phases of the co-simulation state machine (FMI 2.0 §4.2.4), see fmus.fmi_layer
INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED, FAILED = (
    "instantiated", "initialization mode", "stepping", "terminated", "failed")

_TYPES = {REAL: Real, INTEGER: Integer, BOOLEAN: Boolean, STRING: String}
_CAUSALITY = {PARAMETER: Fmi2Causality.parameter, INPUT: Fmi2Causality.input, OUTPUT: Fmi2Causality.output}
_VARIABILITY = {FIXED: Fmi2Variability.fixed, TUNABLE: Fmi2Variability.tunable,
                DISCRETE: Fmi2Variability.discrete, CONTINUOUS: Fmi2Variability.continuous}
_INITIAL = {EXACT: Fmi2Initial.exact, CALCULATED: Fmi2Initial.calculated, None: None}
#: how fmi2GetReal answers one list of Real output value references: (positions in the output
#: buffer, ((position in the list, prefix) of each scalar output))
_GetPlan = tuple[np.ndarray, tuple[tuple[int, str], ...]]


class VariableSlave(pythonfmu.Fmi2Slave):
    """pythonfmu's Fmi2Slave with declared groups, guarded fmi2Get*/fmi2Set* and packed Real buffers.

    ``phase`` is the FMI phase (set by fmus.fmi_layer.Fmi2Slave's state machine); ``dirty``: a
    parameter was set while stepping; ``preview()`` is called by the first fmi2Get* in
    initialization mode after a parameter changed.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        #: prefix -> value: a float array for a Real group with labels, else a float/int/bool/str
        self.values: dict[str, Any] = {}
        self.groups: dict[str, Group] = {}
        self._var_group: dict[int, tuple[Group, int]] = {}
        self._getters: dict[str, dict[int, Callable[[], Any]]] = {t: {} for t in _TYPES}  # type -> vr -> getter
        self._vr_of: dict[str, int] = {}
        self._inputs: np.ndarray = np.zeros(0)
        self._input_index: dict[int, int] = {}
        self._set_cache: dict[tuple[int, ...], np.ndarray] = {}
        self._input_vrs: set[int] = set()  # Real array inputs (the fast path of fmi2SetReal)
        self._input_groups: list[Group] = []
        # Real outputs (the fast path of fmi2GetReal): array groups are views of one buffer, scalar
        # groups stay Python floats in ``values``; a plan per requested list of value references
        self._outputs: np.ndarray = np.zeros(0)
        self._output_index: dict[int, int] = {}
        self._get_cache: dict[tuple[int, ...], _GetPlan | Literal[False]] = {}
        self._output_groups: list[Group] = []
        self._output_views: list[tuple[str, np.ndarray]] = []
        self.phase = INSTANTIATED
        self.dirty = False  # a tunable parameter changed since the last step
        self._preview_due = True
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
            self.values[group.prefix] = PYTHON_TYPES[group.type](group.start)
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

    def _getter(self, group: Group, i: int) -> Callable[[], Any]:
        values, prefix, cast = self.values, group.prefix, PYTHON_TYPES[group.type]
        if group.labels:
            return lambda: float(values[prefix][i])
        return lambda: cast(values[prefix])

    def _setter(self, group: Group, i: int) -> Callable[[Any], None]:
        values, prefix, cast = self.values, group.prefix, PYTHON_TYPES[group.type]
        if group.labels:
            def set_element(v: Any) -> None:
                values[prefix][i] = v
            return set_element
        return lambda v: values.__setitem__(prefix, cast(v))

    def parameter_snapshot(self) -> dict[str, Any]:
        """All parameter values (JSON-able) keyed by group prefix."""
        out: dict[str, Any] = {}
        for prefix, g in self.groups.items():
            if g.causality == PARAMETER:
                v = self.values[prefix]
                out[prefix] = [float(x) for x in v] if isinstance(v, np.ndarray) else v
        return out

    def vector(self, prefix: str) -> np.ndarray:
        """The value array of the Real group ``prefix`` (with labels)."""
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
    def _get(self, vrs: Sequence[int], kind: str) -> list[Any]:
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
            return [PYTHON_TYPES[kind]() for _ in vrs]

    def _get_plan(self, vrs: Sequence[int]) -> _GetPlan | Literal[False]:
        """(buffer positions, [(list position, prefix) of scalar outputs]) for a list of Real output
        value references, or False if one of them is not a Real output (cached too)."""
        index: list[int] = []
        scalars: list[tuple[int, str]] = []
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

    def output_positions(self, prefixes: Iterable[str]) -> np.ndarray:
        """Positions in the output buffer of the Real array output groups ``prefixes``, concatenated
        in that order: ``write_outputs(positions, values)`` sets them all at once (after
        fmi2ExitInitializationMode; each group stays the array ``values[prefix]``)."""
        return np.array([self._output_index[self._vr_of[name]] for p in prefixes for name in self.groups[p].names],
                        dtype=np.intp)

    def write_outputs(self, positions: np.ndarray, values: np.ndarray) -> None:
        """Set the output buffer at ``positions`` (from :meth:`output_positions`) to ``values``."""
        self._outputs[positions] = values

    def _set(self, vrs: Sequence[int], values: Sequence[Any], kind: str) -> None:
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

    def _check_settable(self, name: str, group: Group, value: Any) -> None:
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

    def get_real(self, vrs: Sequence[int]) -> list[float]:
        """fmi2GetReal."""
        return self._get(vrs, REAL)

    def get_integer(self, vrs: Sequence[int]) -> list[int]:
        """fmi2GetInteger."""
        return self._get(vrs, INTEGER)

    def get_boolean(self, vrs: Sequence[int]) -> list[bool]:
        """fmi2GetBoolean."""
        return self._get(vrs, BOOLEAN)

    def get_string(self, vrs: Sequence[int]) -> list[str]:
        """fmi2GetString."""
        return self._get(vrs, STRING)

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        """fmi2SetReal."""
        self._set(vrs, values, REAL)

    def set_integer(self, vrs: Sequence[int], values: Sequence[int]) -> None:
        """fmi2SetInteger."""
        self._set(vrs, values, INTEGER)

    def set_boolean(self, vrs: Sequence[int], values: Sequence[bool]) -> None:
        """fmi2SetBoolean."""
        self._set(vrs, values, BOOLEAN)

    def set_string(self, vrs: Sequence[int], values: Sequence[str]) -> None:
        """fmi2SetString."""
        self._set(vrs, values, STRING)


    # --- the packed Real buffers (from fmi2ExitInitializationMode on) ------------------------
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

    # --- hooks and the model description ----------------------------------------------------
    def preview(self) -> None:
        """Outputs during initialization mode (default: nothing to compute)."""

    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """pythonfmu's modelDescription plus units, exact start values and a full ModelStructure."""
        root = super().to_xml(model_options or {})
        complete_model_description(root, list(self.vars.values()), self._var_group, self.groups)
        return root
