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

from .formula import _const_value, _is_formula, _Parser, _render, _syntax_message, _SyntaxError, _typecheck
from .model import Constant, SignalDef, Spec, SpecError, SpecFile, _Locator
from .units import (
    _ANY,
    _FORMULA_FUNCS,
    _KEYWORDS,
    _SIGNAL_FUNCS,
    BOOL,
    BUILTIN_TIMES,
    CONSTANT_PACKAGES,
    FORMAT,
    META_UNITS,
    PAPER_SPECS,
    ROW_UNITS,
    _u_mul,
    _u_same,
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
        specs, seen = [], set()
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
                u = self.signal_unit(sd.node, name, out, consts, lambda n: resolve(n, stack + [name]))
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

    @staticmethod
    def signal_unit(node, self_name, sigs, consts, dep):
        """Unit of a signal expression; raises _SyntaxError on an unknown name or function."""
        k = node.kind
        if k == "num":
            return _ANY
        if k == "name":
            n = node.value
            if n in sigs and n != self_name:
                return dep(n)
            if n in consts:
                return consts[n].unit
            if n in ROW_UNITS:
                u = ROW_UNITS[n]
                return None if u is None else parse_unit(u)
            if n in BUILTIN_TIMES:
                raise _SyntaxError(f"{n} (a time of the run) is for windows only", node.pos)
            known = sorted(set(sigs) | set(consts) | set(ROW_UNITS))
            close = difflib.get_close_matches(n, known, 3)
            raise _SyntaxError(f"unknown signal {n!r}: not a declared signal, a constant or a Trace row"
                               + (f" (did you mean {', '.join(close)}?)" if close else ""), node.pos)
        if k == "index":
            return _Loader.signal_unit(node.args[0], self_name, sigs, consts, dep)
        if k == "neg":
            u = _Loader.signal_unit(node.args[0], self_name, sigs, consts, dep)
            if u == BOOL:
                raise _UnitError("a bool signal in arithmetic")
            return u
        if k in ("bin", "cmp"):
            a = _Loader.signal_unit(node.args[0], self_name, sigs, consts, dep)
            b = _Loader.signal_unit(node.args[1], self_name, sigs, consts, dep)
            if BOOL in (a, b):
                if k == "cmp" and {a, b} <= {BOOL, _ANY}:
                    return BOOL
                raise _UnitError(f"a bool signal in '{node.value}' (bool signals are +inf/-inf: test them with > 0)")
            if k == "cmp":
                _u_same(a, b, f"'{node.value}'")
                return BOOL
            if node.value in "+-":
                return _u_same(a, b, f"'{node.value}'")
            return _u_mul(a, b, node.value == "/")
        if k == "call":
            fn = node.value
            if fn not in _SIGNAL_FUNCS:
                close = difflib.get_close_matches(fn, sorted(_SIGNAL_FUNCS), 1)
                raise _SyntaxError(f"unknown function {fn!r}; expected one of {', '.join(sorted(_SIGNAL_FUNCS))}"
                                   + (f" (did you mean {close[0]!r}?)" if close else ""), node.pos)
            lo, hi = _SIGNAL_FUNCS[fn]
            if not lo <= len(node.args) <= hi:
                raise _SyntaxError(f"{fn}() takes {lo}" + (f" to {hi}" if hi != lo else "") + f" argument(s), got "
                                   f"{len(node.args)}", node.pos)
            if fn == "meta":
                for a in node.args:
                    if a.kind != "name" or a.value not in META_UNITS:
                        raise _SyntaxError(f"meta() takes meta keys, one of {', '.join(sorted(META_UNITS))}", a.pos)
                units = {META_UNITS[a.value] for a in node.args}
                if len(units) > 1:
                    raise _UnitError(f"meta() keys of different units: {sorted(map(str, units))}")
                u = units.pop()
                return None if u is None else parse_unit(u)
            if fn == "not_diverged":
                return BOOL
            if fn == "or_zero" and (node.args[0].kind != "name" or node.args[0].value not in ROW_UNITS):
                raise _SyntaxError("or_zero(row, like): the first argument is a Trace row", node.args[0].pos)
            us = [_Loader.signal_unit(a, self_name, sigs, consts, dep) for a in node.args]
            if fn == "finite":
                return BOOL
            if us[0] == BOOL:
                raise _UnitError(f"{fn}() of a bool signal")
            if fn == "wrapped" and us[0] not in (None, _ANY, (("rad", 1),)):
                raise _UnitError(f"wrapped() wraps angles [rad], got {unit_text(us[0])}")
            t0 = node.args[1] if fn == "running_rms" else None
            if t0 is not None and (us[1] not in (_ANY, (("s", 1),)) or t0.kind not in ("num", "name")
                                   or (t0.kind == "name" and t0.value not in consts)):
                raise _SyntaxError("running_rms(x, t0): t0 is a time, a number or a constant in s", t0.pos)
            if fn == "run_max":
                _u_same(us[0], us[1], "run_max(x, floor)")
            return us[0]
        raise _SyntaxError("not allowed in a signal definition", node.pos)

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
        signals = {}
        for sname, utext in table.items():
            try:
                u = parse_unit(utext)
            except _UnitError as exc:
                self.fail(tp, "signals", where, f"signal {sname}: {exc}")
            if sname in sfile.signals:
                want = sfile.signals[sname].unit
            elif sname in ROW_UNITS:
                want = None if ROW_UNITS[sname] is None else parse_unit(ROW_UNITS[sname])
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
            used = self.check_formula(node, signals, sfile)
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
                    node, sfile)

    def check_formula(self, node, signals, sfile: SpecFile) -> set:
        """Names, functions, units and windows of a formula; returns the signals it reads."""
        used: set = set()

        def term(n, in_window=False):
            k = n.kind
            if k == "num":
                return _ANY
            if k == "name":
                v = n.value
                if in_window:
                    if v in BUILTIN_TIMES:
                        return (("s", 1),)
                    if v in sfile.constants:
                        return sfile.constants[v].unit
                    raise _SyntaxError(f"a window bound is made of constants, numbers, {' and '.join(BUILTIN_TIMES)}; "
                                       f"{v!r} is not a constant", n.pos)
                if v in signals:
                    used.add(v)
                    return signals[v]
                if v in sfile.constants:
                    return sfile.constants[v].unit
                if v in BUILTIN_TIMES:
                    raise _SyntaxError(f"{v} (a time of the run) is for windows only (always[0, {v}] ...)", n.pos)
                if v in sfile.signals or v in ROW_UNITS:
                    raise _SyntaxError(f"the formula reads {v!r}, which this spec's 'signals' does not list (add "
                                       f"{v} = \"unit\")", n.pos)
                known = sorted(set(signals) | set(sfile.constants))
                close = difflib.get_close_matches(v, known, 3)
                raise _SyntaxError(f"unknown signal or constant {v!r}" +
                                   (f" (did you mean {', '.join(close)}?)" if close else
                                    f"; this spec reads {', '.join(sorted(signals))}"), n.pos)
            if k == "index":
                if in_window or n.args[0].kind != "name" or n.args[0].value not in signals:
                    raise _SyntaxError("x[i] takes a column of a signal the spec reads", n.pos)
                return term(n.args[0])
            if k == "call":
                if in_window or n.value not in _FORMULA_FUNCS:
                    raise _SyntaxError(f"function {n.value!r} is not available in a formula (only abs(); define a "
                                       "signal in [signals] for anything else)", n.pos)
                if len(n.args) != 1:
                    raise _SyntaxError("abs() takes one argument", n.pos)
                u = term(n.args[0])
                if u == BOOL:
                    raise _UnitError("abs() of a bool signal")
                return u
            if k == "neg":
                u = term(n.args[0], in_window)
                if u == BOOL:
                    raise _UnitError("a bool signal in arithmetic")
                return u
            if k == "bin":
                a, b = term(n.args[0], in_window), term(n.args[1], in_window)
                if BOOL in (a, b):
                    raise _UnitError(f"a bool signal in '{n.value}' (bool signals are +inf/-inf: test them with > 0)")
                if in_window and n.value in "*/" and not (a == _ANY or b == _ANY):
                    raise _UnitError("a window bound multiplies by numbers only")
                if n.value in "+-":
                    return _u_same(a, b, f"'{_render(n)}'")
                return _u_mul(a, b, n.value == "/")
            raise _SyntaxError("expected a value", n.pos)

        def formula(n):
            k = n.kind
            if k == "cmp":
                a, b = term(n.args[0]), term(n.args[1])
                if BOOL in (a, b):
                    other = n.args[1] if a == BOOL else n.args[0]
                    if not (a == BOOL) ^ (b == BOOL) or other.kind != "num" or other.value != 0.0:
                        raise _UnitError(f"a bool signal is tested against 0 only (flag > 0: true, flag < 0: false), "
                                         f"in '{_render(n)}'")
                    if n.value in ("<=", ">="):
                        raise _UnitError(f"test a bool signal with a strict comparison (flag > 0), in '{_render(n)}'")
                else:
                    _u_same(a, b, f"'{_render(n)}'")
            elif k in ("not", "and", "or", "implies"):
                for a in n.args:
                    formula(a)
            else:
                lo, hi, body = n.args
                if (lo is None) != (hi is None):
                    raise _SyntaxError("a window has a start and an end", n.pos)
                if lo is not None:
                    for w in (lo, hi):
                        u = term(w, in_window=True)
                        if u not in (_ANY, (("s", 1),)):
                            raise _UnitError(f"a window bound is a time in s, got {unit_text(u)} in '{_render(w)}'")
                    a, b = _const_value(lo, sfile.constants), _const_value(hi, sfile.constants)
                    if a is not None and a < 0:
                        raise _SyntaxError(f"window [{_render(lo)}, {_render(hi)}] starts at {a:g} s < 0: windows look "
                                           "forward from the run's start", lo.pos)
                    if a is not None and b is not None and a > b:
                        text = f"[{_render(lo)}, {_render(hi)}]"
                        vals = f"[{a:g}, {b:g}]"
                        raise _SyntaxError(f"empty window {text}" + (f" = {vals} s" if vals != text else " s") +
                                           ": the start is after the end", n.pos)
                formula(body)

        formula(node)
        return used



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
