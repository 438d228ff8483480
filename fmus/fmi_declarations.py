"""FMU variable declarations shared by jetcub's pythonfmu slaves, and their modelDescription.xml.

- **Declarations** (:class:`Group`): every variable has a description with its unit and frame, a
  unit from the model description's UnitDefinitions, and a valid causality / variability /
  initial combination (FMI 2.0 §2.2.7, table of combinations).
- **Model description** (:func:`complete_model_description`, called by the slaves' ``to_xml``): Real
  start values are written with 17 significant digits (exact round trip, pythonfmu writes 16); the
  ModelStructure lists every output with ``dependencies=""`` (outputs change only in fmi2DoStep: no
  direct feedthrough) and every ``initial="calculated"`` output in InitialUnknowns with the
  parameters it depends on (§2.2.8). Result: ``fmpy.validate_fmu`` and ``fmutool -check`` report no
  problems.

This module imports neither pythonfmu nor project code: a master may import it (and
:mod:`fmus.controller_interface`) for the variable names without loading a slave.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any
from xml.etree.ElementTree import Element, SubElement

REAL, INTEGER, BOOLEAN, STRING = "Real", "Integer", "Boolean", "String"
PARAMETER, INPUT, OUTPUT = "parameter", "input", "output"
FIXED, TUNABLE, DISCRETE, CONTINUOUS = "fixed", "tunable", "discrete", "continuous"
EXACT, CALCULATED = "exact", "calculated"

#: the Python type of a scalar value of each FMI type
PYTHON_TYPES: dict[str, type] = {REAL: float, INTEGER: int, BOOLEAN: bool, STRING: str}

#: SI base-unit exponents (FMI 2.0 §2.2.2 UnitDefinitions) of the units used by jetcub's FMUs
UNITS: dict[str, dict[str, int]] = {
    "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2}, "N/s": {"kg": 1, "m": 1, "s": -3}, "s": {"s": 1},
    "1/s": {"s": -1}, "1/s2": {"s": -2}, "kg.m2": {"kg": 1, "m": 2}, "kg.m2/s": {"kg": 1, "m": 2, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2}, "N.m/s": {"kg": 1, "m": 2, "s": -3}, "s2/N2": {"kg": -2, "m": -2, "s": 6},
    "1": {},
}

#: labels of vector components and quaternion components (x, y, z, w)
XYZ = ("x", "y", "z")
QUAT = ("x", "y", "z", "w")


def matrix_labels(n: int) -> tuple[str, ...]:
    """Row-major element labels '11', '12', ... of an n x n matrix (1-based)."""
    return tuple(f"{i}{j}" for i in range(1, n + 1) for j in range(1, n + 1))


class SlaveError(Exception):
    """A rejected FMI call: the message says what was wrong (name, value, expected)."""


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
        """The description of the group's i-th variable (``{label}`` replaced by its label)."""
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


def complete_model_description(root: Element, variables: Sequence[Any], var_group: Mapping[int, tuple[Group, int]],
                               groups: Mapping[str, Group]) -> None:
    """Add units, exact start values and bounds to pythonfmu's modelDescription ``root`` (in place)
    and replace its ModelStructure by the full one. ``variables``: pythonfmu's ScalarVariables in
    declaration order; ``var_group``: value reference -> (group, index in the group)."""
    index = {v.name: i + 1 for i, v in enumerate(variables)}  # FMI 2.0 §2.2.8: 1-based
    used = set()
    model_variables = root.find("ModelVariables")
    assert model_variables is not None, "pythonfmu's modelDescription has ModelVariables"
    for var, el in zip(variables, model_variables):
        group, i = var_group[var.value_reference]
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
        root.insert(list(root).index(_child(root, "CoSimulation")) + 1, units)
    root.remove(_child(root, "ModelStructure"))
    structure = SubElement(root, "ModelStructure")
    outputs = [v for v in variables if var_group[v.value_reference][0].causality == OUTPUT]
    if outputs:
        node = SubElement(structure, "Outputs")
        for v in outputs:  # no direct feedthrough: outputs change only in fmi2DoStep
            SubElement(node, "Unknown", index=str(index[v.name]), dependencies="")
    calculated = [v for v in outputs if var_group[v.value_reference][0].initial == CALCULATED]
    if calculated:
        node = SubElement(structure, "InitialUnknowns")
        for v in calculated:
            deps = sorted(index[name] for p in var_group[v.value_reference][0].depends
                          for name in groups[p].names)
            SubElement(node, "Unknown", index=str(index[v.name]), dependencies=" ".join(map(str, deps)))


def _child(root: Element, tag: str) -> Element:
    """The child ``tag`` of pythonfmu's modelDescription (it always writes it)."""
    el = root.find(tag)
    assert el is not None, f"pythonfmu's modelDescription has {tag}"
    return el
