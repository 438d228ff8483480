"""The checker of jetcub's controller-FMU contract.

Any FMI 2.0 co-simulation FMU that declares the variables of the contract
(:mod:`verification.requirements.fmu_contract`: its tables, as data) can be flown by the suite
against the DART plant (docs/fmu-interface.md is the prose of these two modules: keep them together).


``check_interface(fmu, joint_names, jet_names)`` lists every problem (empty = conforming);
``available_optional(fmu)`` says which optional rows the FMU fills; ``has_reference_inputs(fmu)``
whether the suite feeds it the reference; ``not_applicable(fmu)`` which requirements cannot be
judged for it and why; ``fmu_provenance(fmu)`` identifies the file.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from verification.requirements.fmu_contract import (
    BUILT_IN_REFERENCES,
    INPUT,
    OPTIONAL_INPUTS,
    OPTIONAL_OUTPUTS,
    OUTPUT,
    PARAMETER,
    PARAMETERS,
    REAL,
    REFERENCE_INPUTS,
    REQUIRED_INPUTS,
    REQUIRED_OUTPUTS,
    REQUIREMENT_NEEDS,
    ROW_OUTPUTS,
    STEP_SIZE,
    STRING,
    TIME_TOL,
    UNITS,
    Spec,
)

if TYPE_CHECKING:
    from fmpy.model_description import ModelDescription

_BASE = ("kg", "m", "rad", "s", "A", "K", "mol", "cd")  # the order units are written in

_INPUT_VARIABILITY = ("continuous", "discrete")
_OUTPUT_VARIABILITY = ("continuous", "discrete")
_PARAMETER_VARIABILITY = ("fixed", "tunable")


# --- reading a model description ------------------------------------------------------------------
def _read(fmu_path: str | Path) -> tuple[ModelDescription | None, list[str]]:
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
        start: Any = getattr(period, "start", None)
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


def check_interface(fmu_path: str | Path, joint_names: Iterable[str], jet_names: Iterable[str]) -> list[str]:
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


def has_reference_inputs(fmu_path: str | Path) -> bool:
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


def available_optional(fmu_path: str | Path, joint_names: Iterable[str] | None = None,
                       jet_names: Iterable[str] | None = None) -> dict[str, bool]:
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


def missing_outputs(available: dict[str, bool], rows: Iterable[str]) -> list[str]:
    """The output patterns (e.g. 'qp_u1_<jet>') of the ``rows`` the FMU does not fill, without a
    master fallback, each once."""
    out = []
    for row in rows:
        spec = ROW_OUTPUTS[row]
        if not available.get(row, False) and not spec.fallback and spec.pattern not in out:
            out.append(spec.pattern)
    return out


def not_applicable(fmu_path: str | Path, foreign: bool = True, joint_names: Iterable[str] | None = None,
                   jet_names: Iterable[str] | None = None) -> dict[str, str]:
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


def fmu_provenance(fmu_path: str | Path) -> dict:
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
