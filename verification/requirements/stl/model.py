"""The spec file model: :class:`SpecError` (file, line, requirement, what was expected),
:class:`Constant`, :class:`SignalDef`, :class:`SpecFile`, :class:`Spec`, and the line locator of
a TOML text (tomllib gives no line numbers)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from .formula import _Node, _render
from .units import ROW_UNITS, Unit, unit_text


class SpecError(ValueError):
    """A spec file that cannot be used: ``path``, ``line`` (1-based), ``where`` (the requirement /
    spec / key) and ``message`` (what is wrong and what was expected)."""

    def __init__(self, path: str | Path, line: int, where: str, message: str):
        self.path, self.line, self.where, self.message = str(path), int(line), where, message
        super().__init__(f"{self.path}, line {self.line}: {where}: {message}")


@dataclass(frozen=True)
class Constant:
    """A named number: ``value`` [unit], from ``origin`` (``module.NAME``, or "value" for a
    literal in a user's file)."""

    name: str
    value: float
    unit: Unit
    origin: str
    doc: str = ""


@dataclass(frozen=True, eq=False)
class SignalDef:
    """A derived signal: ``name`` = ``expr`` [unit]; ``components``: the meta key naming its
    components (default: jet / joint names by width)."""

    name: str
    expr: str
    unit: Unit
    doc: str
    components: str | None
    node: _Node = field(repr=False)
    line: int = 0


@dataclass(frozen=True, eq=False)
class SpecFile:
    path: Path
    constants: dict
    signals: dict
    description: str = ""


@dataclass(frozen=True, eq=False)
class Spec:
    """One formula of one requirement: ``id`` = "<requirement>.<name>"; ``signals`` the signals it
    reads with their declared units; ``figures`` the Python figures (verification.requirements.figures) it
    reproduces; ``informational``: reported, not part of the requirement's verdict (status info);
    ``nonfinite``: "fail" (a NaN violates) or "error" (a NaN makes it unmeasurable)."""

    id: str
    requirement: str
    name: str
    title: str
    source: str
    scenarios: tuple
    signals: dict
    formula: str
    figures: tuple = ()
    clause_source: str = ""
    doc: str = ""
    informational: bool = False
    nonfinite: str = "fail"
    path: str = ""
    line: int = 0
    #: the parsed formula and the file it was read from (keyword-only: they follow fields with defaults)
    node: _Node = field(kw_only=True, repr=False)
    file: SpecFile = field(kw_only=True, repr=False)

    def applies_to(self, scenario: str | None) -> bool:
        return "*" in self.scenarios or scenario in self.scenarios

    @property
    def constants(self) -> dict:
        """The constants the formula reads (name -> Constant)."""
        names = {n.value for n in self.node.walk() if n.kind == "name"}
        return {k: c for k, c in self.file.constants.items() if k in names}

    @property
    def reads(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(Trace rows, meta keys) the spec needs, through its derived signals: what a monitor
        must rebuild from a recording ("t" always)."""
        rows, meta, seen = {"t"}, set(), set()

        def visit(node, self_name=None):
            for n in node.walk():
                if n.kind == "call" and n.value == "meta":
                    meta.update(a.value for a in n.args)
                elif n.kind == "call" and n.value == "not_diverged":
                    meta.add("diverged")
                elif n.kind == "name" and n.value in self.file.signals and n.value != self_name:
                    if n.value not in seen:
                        seen.add(n.value)
                        visit(self.file.signals[n.value].node, n.value)
                elif n.kind == "name" and n.value in ROW_UNITS and n.value not in self.file.constants and \
                        not any(a.kind == "call" and a.value == "meta" and n in a.args for a in node.walk()):
                    rows.add(n.value)

        for name in self.signals:
            if name in self.file.signals:
                seen.add(name)
                visit(self.file.signals[name].node, name)
            else:
                rows.add(name)
        meta.add("duration_s")
        return tuple(sorted(rows)), tuple(sorted(meta))

    @property
    def threshold(self) -> str:
        """The formula with every constant's value and unit: the threshold text, never typed."""
        return _render(self.node, self.constants)

    def as_dict(self) -> dict:
        return {"id": self.id, "requirement": self.requirement, "name": self.name, "title": self.title,
                "source": self.clause_source or self.source, "scenarios": list(self.scenarios),
                "signals": dict(self.signals), "formula": self.formula, "threshold": self.threshold,
                "figures": list(self.figures), "informational": self.informational,
                "constants": {k: {"value": c.value, "unit": unit_text(c.unit), "from": c.origin}
                              for k, c in self.constants.items()}}


class _Locator:
    """Line numbers of tables and keys in a TOML text (tomllib gives none)."""

    def __init__(self, text: str):
        self.keys: dict = {}
        self.headers: dict = {(): 1}
        counters: dict = {}
        path: tuple = ()
        for n, raw in enumerate(text.splitlines(), 1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            m = re.match(r"\[\[\s*([A-Za-z0-9_.\-]+)\s*\]\]", line)
            if m:
                parts = m.group(1).split(".")
                key = self._resolve(parts[:-1], counters) + (parts[-1],)
                counters[key] = counters.get(key, -1) + 1
                path = key + (counters[key],)
                self.headers[path] = n
                continue
            m = re.match(r"\[\s*([A-Za-z0-9_.\-]+)\s*\]", line)
            if m:
                path = self._resolve(m.group(1).split("."), counters)
                self.headers[path] = n
                continue
            m = re.match(r"(\"[^\"]*\"|[A-Za-z0-9_\-]+)\s*=", line)
            if m:
                self.keys.setdefault((path, m.group(1).strip('"')), n)

    @staticmethod
    def _resolve(parts, counters) -> tuple:
        p: tuple = ()
        for part in parts:
            p = p + (part,)
            if p in counters:
                p = p + (counters[p],)
        return p

    def line(self, path: tuple, key: str | None = None) -> int:
        if key is not None and (path, key) in self.keys:
            return self.keys[(path, key)]
        while path:
            if path in self.headers:
                return self.headers[path]
            path = path[:-1]
        return 1
