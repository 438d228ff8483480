"""The FMI 2.0 co-simulation layer shared by jetcub's pythonfmu slaves (controller and plant).

pythonfmu 0.7 provides the FMI C API and forwards every call to a Python ``Fmi2Slave``. This
module adds, in one place, what its defaults lack:

- **Declarations** (:class:`fmus.fmi_declarations.Group`, declared with :meth:`Fmi2Slave.declare`):
  units, frames, valid causality / variability / initial combinations, exact start values and a
  full ModelStructure in the model description (:mod:`fmus.fmi_declarations`); the values, read
  and written by fmi2Get*/fmi2Set* (:mod:`fmus.fmi_variables`, the base class).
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
from dataclasses import fields
from typing import Any, TypeVar

import numpy as np

from .fmi_declarations import PYTHON_TYPES, SlaveError
from .fmi_variables import FAILED, INITIALIZATION, STEPPING, TERMINATED, VariableSlave

#: tolerance on communication points and step sizes [s]: 1 ns, the time resolution of libcosim
TIME_TOL = 1e-9
#: the ``format`` of a jetcub FMU state
STATE_FORMAT = "jetcub-fmu-state-1"

T = TypeVar("T")


class Fmi2Slave(VariableSlave):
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

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.t0 = 0.0
        self.n = 0  # quanta stepped since t0
        self.failure: str | None = None

    # --- the state machine (FMI 2.0 §4.2.4) ------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        """fmi2SetupExperiment: the start time (the stop time and tolerance are not used)."""
        try:
            if not math.isfinite(start_time):
                raise SlaveError(f"startTime = {start_time!r}; expected a finite time [s]")
            self.t0 = float(start_time)
        except Exception as exc:  # noqa: BLE001
            self._guard("fmi2SetupExperiment", exc)

    def enter_initialization_mode(self) -> None:
        """fmi2EnterInitializationMode."""
        self.phase = INITIALIZATION
        self._preview_due = True

    def exit_initialization_mode(self) -> None:
        """fmi2ExitInitializationMode: pack the buffers and ``initialize``; ``failed`` if it raised."""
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

    def terminate(self) -> None:
        """fmi2Terminate."""
        self.phase = TERMINATED

    def do_step(self, current_time: float, step_size: float) -> bool:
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


    # --- hooks ------------------------------------------------------------------------------
    def initialize(self) -> None:
        """Build the model from the parameters and compute the initial outputs (raise to reject)."""
        raise NotImplementedError


    def apply_tunables(self) -> None:
        """Take the tunable parameters changed since the last step into account."""
        raise NotImplementedError

    def step(self, n_quanta: int) -> None:
        """One communication step of ``n_quanta`` quanta: commit all results or raise, changing nothing."""
        raise NotImplementedError

    def save_state(self) -> dict[str, Any]:
        """The slave's internal state (JSON-able)."""
        raise NotImplementedError

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore the internal state ``save_state`` returned."""
        raise NotImplementedError


    # --- FMU state (FMI 2.0 §2.1.8) ---------------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        try:
            values: dict[str, Any] = {}
            for prefix, v in self.values.items():
                values[prefix] = [float(x) for x in v] if isinstance(v, np.ndarray) else v
            return {"format": STATE_FORMAT, "model": type(self).__name__, "phase": self.phase,
                    "t0": self.t0, "n": self.n, "dirty": self.dirty, "failure": self.failure,
                    "values": values, "slave": self.save_state() if self.phase == STEPPING else None}
        except Exception as exc:  # noqa: BLE001
            self._guard("fmi2GetFMUstate", exc)
            return {"format": "invalid", "reason": str(exc)}

    def _set_fmu_state(self, state: Any) -> None:
        try:
            if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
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
                    self.values[prefix] = PYTHON_TYPES[g.type](v)
            self.phase, self.t0, self.n = state["phase"], float(state["t0"]), int(state["n"])
            self.dirty, self.failure = bool(state["dirty"]), state["failure"]
            if self.phase == STEPPING:
                self.load_state(state["slave"])
            self._keep_outputs_packed()
        except Exception as exc:  # noqa: BLE001
            self._guard("fmi2SetFMUstate", exc)

    @staticmethod
    def _fmu_state_to_bytes(state: Any) -> bytes:
        return json.dumps(state, allow_nan=True).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> Any:
        try:
            return json.loads(state.decode("utf-8"))
        except Exception as exc:  # noqa: BLE001 - reported by _set_fmu_state
            return {"format": "invalid", "reason": f"(fmi2DeSerializeFMUstate: {type(exc).__name__}: {exc})"}


# --- a slave's internal state: dataclasses of arrays / None / numbers as JSON ---------------------
def encode_dataclass(obj: Any) -> dict[str, Any]:
    """A dataclass of arrays / None / numbers as JSON-able data (exact floats)."""
    out: dict[str, Any] = {}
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


def encode_value(v: Any) -> Any:
    """An array (as {"array": floats, "shape": ...}), a numpy scalar or a JSON value as JSON-able data."""
    if isinstance(v, np.ndarray):
        return {"array": [float(x) for x in v.ravel()], "shape": list(v.shape)}
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def decode_value(v: Any) -> Any:
    """Inverse of :func:`encode_value` (numpy scalars come back as Python numbers)."""
    return np.array(v["array"], dtype=float).reshape(v["shape"]) if isinstance(v, dict) else v


def decode_dataclass(cls: type[T], data: dict[str, Any]) -> T:
    """Inverse of :func:`encode_dataclass`."""
    names = {f.name for f in fields(cls)}  # type: ignore[arg-type]  # cls is a dataclass
    if set(data) != names:
        raise SlaveError(f"state fields {sorted(data)}; expected {sorted(names)}")
    return cls(**{k: decode_value(v) for k, v in data.items()})
