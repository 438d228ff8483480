"""One FMU instance driven through fmpy's FMU2Slave (the FMI 2.0 co-simulation calls the masters of
:mod:`verification.loops.cosim` and :mod:`verification.loops.foreign` make): extraction to a
temporary directory, the FMU's log collected into every :class:`FmuError`, reusable value
buffers, the FMU state calls; and the naming of the FMU variables (``var_names``, XYZ, QUAT, MAT3).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

import numpy as np
from numpy.typing import ArrayLike

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


class FmuError(RuntimeError):
    """An FMI call returned a status >= fmi2Discard; the message holds what the FMU logged."""

    def __init__(self, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class FmuVars:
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

    def __init__(self, fmu_path: str | os.PathLike[str], instance_name: str = "instance") -> None:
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
        self.fmu: Any | None = None  # fmpy.fmi2.FMU2Slave; None once closed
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

    def _slave(self) -> Any:
        """The FMU2Slave; an FmuError once the instance is closed."""
        if self.fmu is None:
            raise FmuError(f"{self.path.name}: the FMU instance is closed")
        return self.fmu

    def _on_log(self, env: object, instance: object, status: int, category: object, message: bytes) -> None:
        # jetcub's FMUs log printf formats without arguments ('%' doubled, FMI 2.0 §2.1.5)
        self.messages.append((STATUS[status] if 0 <= status < len(STATUS) else str(status),
                              message.decode("utf-8", "replace").replace("%%", "%")))

    def _call(self, what: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        n0 = len(self.messages)
        try:
            return fn(*args, **kwargs)
        except Exception as exc:  # fmpy raises FMICallException (or Exception) on status > fmi2Warning
            logged = "; ".join(f"[{s}] {m}" for s, m in self.messages[n0:]) or "(nothing logged)"
            raise FmuError(f"{self.path.name}: {what} failed ({exc}): {logged}", getattr(exc, "status", None)) from None

    def vars(self, names: Sequence[str]) -> FmuVars:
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
        return FmuVars(kind, (fmi2ValueReference * n)(*[self.variables[x].valueReference for x in names]), buf, n,
                     np.frombuffer(buf, dtype=np.float64 if kind == "Real" else np.intc))

    def get(self, v: FmuVars) -> np.ndarray:
        """The current values of ``v`` (one fmi2Get call): float for Real, int for Integer and Boolean."""
        fmu = self._slave()
        fn = getattr(fmu, f"fmi2Get{v.kind}")
        self._call(f"fmi2Get{v.kind}", fn, fmu.component, v.vr, v.n, v.buf)
        return v.view.astype(float if v.kind == "Real" else int)

    def put(self, v: FmuVars, values: ArrayLike) -> None:
        """Set the variables of ``v`` to ``values`` (one fmi2Set call)."""
        v.view[:] = values
        fmu = self._slave()
        fn = getattr(fmu, f"fmi2Set{v.kind}")
        self._call(f"fmi2Set{v.kind}", fn, fmu.component, v.vr, v.n, v.buf)

    def set_values(self, values: Mapping[str, Any]) -> None:
        """Set variables by name (any type; strings too)."""
        fmu = self._slave()
        for name, value in values.items():
            var = self.variables.get(name)
            if var is None:
                raise ValueError(f"{self.path.name} has no variable '{name}'")
            fn = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
                  "String": fmu.setString}[var.type]
            self._call(f"fmi2Set{var.type}({name} = {value!r})", fn, [var.valueReference], [value])

    def get_value(self, name: str) -> Any:
        """The value of one variable by name (float, int, bool or str)."""
        var = self.variables[name]
        fmu = self._slave()
        fn = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean,
              "String": fmu.getString}[var.type]
        value = self._call(f"fmi2Get{var.type}({name})", fn, [var.valueReference])[0]
        return value.decode("utf-8") if isinstance(value, bytes) else value

    def initialize(self, values: Mapping[str, Any] | None = None, start_time: float = 0.0) -> None:
        """fmi2SetupExperiment, the start values (parameters), fmi2Enter/ExitInitializationMode."""
        fmu = self._slave()
        self._call("fmi2SetupExperiment", fmu.setupExperiment, startTime=start_time)
        if values:
            self.set_values(values)
        self._call("fmi2EnterInitializationMode", fmu.enterInitializationMode)
        self._call("fmi2ExitInitializationMode", fmu.exitInitializationMode)

    def do_step(self, t: float, h: float) -> None:
        """fmi2DoStep from t [s] over h [s]."""
        self._call(f"fmi2DoStep({t!r}, {h!r})", self._slave().doStep, t, h)

    # FMU state (FMI 2.0 §2.1.8)
    def get_state(self) -> Any:
        """fmi2GetFMUstate: an opaque handle (free it with :meth:`free_state`)."""
        return self._call("fmi2GetFMUstate", self._slave().getFMUstate)

    def set_state(self, state: Any) -> None:
        """fmi2SetFMUstate."""
        self._call("fmi2SetFMUstate", self._slave().setFMUstate, state)

    def free_state(self, state: Any) -> None:
        """fmi2FreeFMUstate."""
        self._call("fmi2FreeFMUstate", self._slave().freeFMUstate, state)

    def serialize(self, state: Any) -> bytes:
        """fmi2SerializeFMUstate."""
        return bytes(self._call("fmi2SerializeFMUstate", self._slave().serializeFMUstate, state))

    def deserialize(self, data: bytes) -> Any:
        """fmi2DeSerializeFMUstate: a state handle."""
        return self._call("fmi2DeSerializeFMUstate", self._slave().deSerializeFMUstate, data)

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

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def var_names(prefix: str, labels: Iterable[str]) -> list[str]:
    """FMU variable names f"{prefix}_{label}" (the naming of fmus.fmi_declarations.Group)."""
    return [f"{prefix}_{x}" for x in labels]


XYZ, QUAT = ("x", "y", "z"), ("x", "y", "z", "w")
MAT3 = tuple(f"{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
