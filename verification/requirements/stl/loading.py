"""Loading a spec file: every table, key, name, unit, window and formula checked, each problem a
:class:`~verification.requirements.stl.model.SpecError` naming the file, the line, the
requirement and what was expected. :func:`load_specs`, :func:`loads_specs`."""

from __future__ import annotations

import difflib
import importlib
import math
import re
import tomllib
from pathlib import Path

from verification.requirements.figures import SCENARIOS

from .checking import check_formula, signal_unit
from .formula import _is_formula, _Parser, _syntax_message, _SyntaxError, _typecheck
from .model import Constant, SignalDef, Spec, SpecError, SpecFile, _Locator
from .units import (
    _ANY,
    _KEYWORDS,
    _SIGNAL_FUNCS,
    BOOL,
    BUILTIN_TIMES,
    CONSTANT_PACKAGES,
    FORMAT,
    PAPER_SPECS,
    ROW_UNITS,
    Unit,
    _UnitError,
    parse_unit,
    unit_text,
)

_ID = re.compile(r"[A-Z0-9][A-Z0-9_\-]*")
_SPEC_NAME = re.compile(r"[a-z0-9][a-z0-9_\-]*")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_TOP_KEYS = {"format", "description", "constants", "signals", "requirement"}
_REQ_KEYS = {"id", "title", "source", "doc", "spec"}
_SPEC_KEYS = {"name", "scenarios", "signals", "formula", "figures", "source", "doc", "informational", "nonfinite"}


class _Loader:
    def __init__(self, path: Path, text: str):
        self.path, self.text = path, text
        self.loc = _Locator(text)

    def fail(self, tpath: tuple, key: str | None, where: str, message: str):
        raise SpecError(self.path, self.loc.line(tpath, key), where, message)

    def keys(self, table: dict, allowed: set, tpath: tuple, where: str, required=()):
        for k in table:
            if k not in allowed:
                close = difflib.get_close_matches(k, sorted(allowed), 1)
                self.fail(tpath, k, where, f"unknown key {k!r}" + (f" (did you mean {close[0]!r}?)" if close else "")
                          + f"; expected {', '.join(sorted(allowed))}")
        for k in required:
            if k not in table:
                self.fail(tpath, None, where, f"missing key {k!r}")

    def string(self, table, key, tpath, where, required=True, default=""):
        if key not in table:
            if required:
                self.fail(tpath, None, where, f"missing key {key!r} (a string)")
            return default
        v = table[key]
        if not isinstance(v, str) or (required and not v.strip()):
            self.fail(tpath, key, where, f"{key!r} must be a non-empty string, got {v!r}")
        return v

    # -- the file --
    def load(self) -> tuple[SpecFile, list[Spec]]:
        try:
            doc = tomllib.loads(self.text)
        except tomllib.TOMLDecodeError as exc:
            m = re.search(r"line (\d+)", str(exc))
            raise SpecError(self.path, int(m.group(1)) if m else 1, "TOML", f"not valid TOML: {exc}") from None
        self.keys(doc, _TOP_KEYS, (), "file", required=("format",))
        if doc["format"] != FORMAT:
            self.fail((), "format", "file", f"format = {doc['format']!r}; this loader reads format = {FORMAT}")
        consts = self.constants(doc.get("constants", {}))
        sigs = self.signals(doc.get("signals", {}), consts)
        sfile = SpecFile(self.path, consts, sigs, str(doc.get("description", "")))
        reqs = doc.get("requirement", [])
        if not isinstance(reqs, list) or not reqs:
            self.fail((), "requirement", "file", "no [[requirement]] table: a spec file states at least one")
        specs: list[Spec] = []
        seen: set[str] = set()
        for i, req in enumerate(reqs):
            specs += self.requirement(req, i, sfile, seen)
        return sfile, specs

    def constants(self, table) -> dict:
        tp = ("constants",)
        if not isinstance(table, dict):
            self.fail((), "constants", "[constants]", "must be a table of NAME = { from = ..., unit = ... }")
        out = {}
        for name, c in table.items():
            where = f"constant {name}"
            if not _IDENT.fullmatch(name) or name in _KEYWORDS or name in BUILTIN_TIMES:
                self.fail(tp, name, where, f"{name!r} cannot name a constant (an identifier, not a keyword, not "
                          f"{' / '.join(BUILTIN_TIMES)})")
            if not isinstance(c, dict):
                self.fail(tp, name, where, "expected { from = \"module.NAME\", unit = \"...\" } or "
                          "{ value = number, unit = \"...\" }")
            self.keys(c, {"from", "value", "unit", "doc"}, tp, where)
            if ("from" in c) == ("value" in c):
                self.fail(tp, name, where, "give exactly one of 'from' (a Python constant: its one home) and 'value'")
            if "unit" not in c:
                self.fail(tp, name, where, "missing 'unit'")
            try:
                unit = parse_unit(c["unit"])
            except _UnitError as exc:
                self.fail(tp, name, where, str(exc))
            if unit == BOOL:
                self.fail(tp, name, where, "a constant is a number, not bool")
            if "from" in c:
                value, origin = self.python_constant(c["from"], tp, name, where), c["from"]
            else:
                value, origin = c["value"], "value"
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                self.fail(tp, name, where, f"the value must be a finite real number, got {value!r}")
            out[name] = Constant(name, float(value), unit, origin, str(c.get("doc", "")))
        return out

    def python_constant(self, ref, tp, name, where):
        if not isinstance(ref, str) or not re.fullmatch(r"[A-Za-z_][\w.]*\.[A-Za-z_]\w*", ref):
            self.fail(tp, name, where, f"'from' must name a constant as \"package.module.NAME\", got {ref!r}")
        module, attr = ref.rsplit(".", 1)
        if module.split(".")[0] not in CONSTANT_PACKAGES:
            self.fail(tp, name, where, f"'from' must name a constant of the project ({', '.join(CONSTANT_PACKAGES)}), "
                      f"got {ref!r}")
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            self.fail(tp, name, where, f"cannot import {module!r} for 'from': {exc}")
        if not hasattr(mod, attr):
            close = difflib.get_close_matches(attr, [a for a in dir(mod) if a.isupper()], 1)
            self.fail(tp, name, where, f"{module} has no constant {attr!r}" +
                      (f" (did you mean {close[0]!r}?)" if close else ""))
        return getattr(mod, attr)

    def signals(self, table, consts) -> dict:
        tp = ("signals",)
        if not isinstance(table, dict):
            self.fail((), "signals", "[signals]", "must be a table of name = { from = \"...\", unit = \"...\" }")
        out = {}
        for name, s in table.items():
            where = f"signal {name}"
            if not _IDENT.fullmatch(name) or name in _KEYWORDS or name in consts or name in BUILTIN_TIMES \
                    or name in _SIGNAL_FUNCS:
                self.fail(tp, name, where, f"{name!r} cannot name a signal (an identifier that is no keyword, "
                          "constant or function)")
            if not isinstance(s, dict):
                self.fail(tp, name, where, "expected { from = \"expression\", unit = \"...\" }")
            self.keys(s, {"from", "unit", "doc", "components"}, tp, where, required=("from", "unit"))
            expr = s["from"]
            if not isinstance(expr, str):
                self.fail(tp, name, where, f"'from' must be an expression string, got {expr!r}")
            try:
                node = _Parser(expr).parse()
                _typecheck(node, signal_def=True)
            except _SyntaxError as exc:
                self.fail(tp, name, where, _syntax_message(exc, expr, "'from'"))
            try:
                unit = parse_unit(s["unit"])
            except _UnitError as exc:
                self.fail(tp, name, where, str(exc))
            comp = s.get("components")
            if comp is not None and not isinstance(comp, str):
                self.fail(tp, name, where, "'components' names the meta key of the component names (a string)")
            out[name] = SignalDef(name, expr, unit, str(s.get("doc", "")), comp, node, self.loc.line(tp, name))
        # names, dependencies (no cycles) and units, in dependency order
        done: dict = {}

        def resolve(name, stack):
            if name in done:
                return done[name]
            if name in stack:
                self.fail(tp, name, f"signal {name}", "circular definition: " + " -> ".join(stack + [name]))
            sd = out[name]
            try:
                u = signal_unit(sd.node, name, out, consts, lambda n: resolve(n, stack + [name]))
            except (_SyntaxError, _UnitError) as exc:
                msg = exc.message if isinstance(exc, _SyntaxError) else str(exc)
                pos = exc.pos if isinstance(exc, _SyntaxError) else None
                self.fail(tp, name, f"signal {name}", _syntax_message(_SyntaxError(msg, pos), sd.expr, "'from'"))
            if u not in (None, _ANY) and u != sd.unit:
                self.fail(tp, name, f"signal {name}", f"unit mismatch: 'from' = {sd.expr!r} gives {unit_text(u)}, "
                          f"'unit' says {unit_text(sd.unit)}")
            done[name] = sd.unit
            return sd.unit

        for name in out:
            resolve(name, [])
        return out

    def requirement(self, req, i, sfile: SpecFile, seen: set) -> list[Spec]:
        tp = ("requirement", i)
        if not isinstance(req, dict):
            self.fail(tp, None, f"requirement #{i + 1}", "expected a [[requirement]] table")
        rid = req.get("id", f"#{i + 1}")
        where = f"requirement {rid}"
        self.keys(req, _REQ_KEYS, tp, where, required=("id", "title", "source", "spec"))
        if not isinstance(rid, str) or not _ID.fullmatch(rid):
            self.fail(tp, "id", where, f"id {rid!r}: expected upper case letters, digits and '-' (e.g. TASK1-COM)")
        if rid in seen:
            self.fail(tp, "id", where, f"requirement {rid} is stated twice")
        seen.add(rid)
        title = self.string(req, "title", tp, where)
        source = self.string(req, "source", tp, where)
        specs = req["spec"]
        if not isinstance(specs, list) or not specs:
            self.fail(tp, "spec", where, "expected at least one [[requirement.spec]] table")
        out, names = [], set()
        for j, sp in enumerate(specs):
            spec = self.spec(sp, tp + ("spec", j), rid, title, source, sfile)
            if spec.name in names:
                self.fail(tp + ("spec", j), "name", where, f"spec name {spec.name!r} is used twice")
            names.add(spec.name)
            out.append(spec)
        return out

    def spec(self, sp, tp, rid, title, source, sfile: SpecFile) -> Spec:
        if not isinstance(sp, dict):
            self.fail(tp, None, f"requirement {rid}", "expected a [[requirement.spec]] table")
        name = sp.get("name", "?")
        where = f"requirement {rid}, spec {name!r}"
        self.keys(sp, _SPEC_KEYS, tp, where, required=("name", "scenarios", "signals", "formula"))
        if not isinstance(name, str) or not _SPEC_NAME.fullmatch(name):
            self.fail(tp, "name", where, f"name {name!r}: expected lower case letters, digits and '-'")
        scen = sp["scenarios"]
        if not isinstance(scen, list) or not scen or not all(isinstance(s, str) for s in scen):
            self.fail(tp, "scenarios", where, f"'scenarios' must be a non-empty list of {', '.join(SCENARIOS)} or "
                      "[\"*\"]")
        for s in scen:
            if s != "*" and s not in SCENARIOS:
                self.fail(tp, "scenarios", where, f"unknown scenario {s!r}; expected {', '.join(SCENARIOS)} or \"*\"")
        figures = sp.get("figures", [])
        if not isinstance(figures, list) or not all(isinstance(f, str) for f in figures):
            self.fail(tp, "figures", where, "'figures' must be a list of figure ids (strings)")
        informational = sp.get("informational", False)
        if not isinstance(informational, bool):
            self.fail(tp, "informational", where, "'informational' must be true or false")
        nonfinite = sp.get("nonfinite", "fail")
        if nonfinite not in ("fail", "error"):
            self.fail(tp, "nonfinite", where, f"'nonfinite' must be \"fail\" or \"error\", got {nonfinite!r}")
        # the signals it reads, with units
        table = sp["signals"]
        if not isinstance(table, dict) or not table:
            self.fail(tp, "signals", where, "'signals' must be a table { name = \"unit\", ... } of the signals the "
                      "formula reads")
        signals: dict[str, Unit] = {}
        for sname, utext in table.items():
            try:
                u = parse_unit(utext)
            except _UnitError as exc:
                self.fail(tp, "signals", where, f"signal {sname}: {exc}")
            if sname in sfile.signals:
                want = sfile.signals[sname].unit
            elif sname in ROW_UNITS:
                row_unit = ROW_UNITS[sname]
                want = None if row_unit is None else parse_unit(row_unit)
            else:
                known = sorted(set(sfile.signals) | set(ROW_UNITS))
                close = difflib.get_close_matches(sname, known, 3)
                self.fail(tp, "signals", where, f"unknown signal {sname!r}: not in [signals] and not a Trace row"
                          + (f" (did you mean {', '.join(close)}?)" if close else ""))
            if want is not None and want != u:
                self.fail(tp, "signals", where, f"unit mismatch: signal {sname} is {unit_text(want)}, 'signals' says "
                          f"{unit_text(u)}")
            signals[sname] = u
        formula = sp["formula"]
        if not isinstance(formula, str) or not formula.strip():
            self.fail(tp, "formula", where, "'formula' must be a non-empty string")
        try:
            node = _Parser(formula).parse()
            if not _is_formula(node):
                raise _SyntaxError("the formula is a value, not a property: compare it (e.g. x < BOUND) and say "
                                   "when (always[a, b] ...)", node.pos)
            _typecheck(node)
            used = check_formula(node, signals, sfile)
        except (_SyntaxError, _UnitError) as exc:
            if isinstance(exc, _UnitError):
                exc = _SyntaxError(str(exc))
            self.fail(tp, "formula", where, _syntax_message(exc, formula, "formula"))
        unused = sorted(set(signals) - used)
        if unused:
            self.fail(tp, "signals", where, f"'signals' lists {', '.join(unused)}, which the formula does not read")
        return Spec(f"{rid}.{name}", rid, name, title, source, tuple(scen),
                    {k: unit_text(v) for k, v in signals.items()}, formula, tuple(figures), str(sp.get("source", "")),
                    str(sp.get("doc", "")), informational, nonfinite, str(self.path), self.loc.line(tp, "formula"),
                    node=node, file=sfile)


def load_specs(path: str | Path = PAPER_SPECS) -> list[Spec]:
    """The specs of a file, each validated; raises :class:`SpecError` (file, line, requirement,
    what was expected) for a file that cannot be used."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SpecError(path, 1, "file", f"cannot read the spec file: {exc.strerror or exc}") from None
    return _Loader(path, text).load()[1]


def loads_specs(text: str, name: str = "<string>") -> list[Spec]:
    """:func:`load_specs` of a text (for tests and tools)."""
    return _Loader(Path(name), text).load()[1]
