"""The spec loader's checks of expressions: the unit of a signal definition (:func:`signal_unit`)
and the names, functions, units and windows of a formula (:func:`check_formula`). A problem is a
``_SyntaxError`` (with its column) or a ``_UnitError``; the loader turns it into a SpecError naming
the file, the line and the requirement."""

from __future__ import annotations

import difflib
from collections.abc import Callable

from .formula import _const_value, _Node, _render, _SyntaxError
from .model import Constant, SignalDef, SpecFile
from .units import (
    _ANY,
    _FORMULA_FUNCS,
    _SIGNAL_FUNCS,
    BOOL,
    BUILTIN_TIMES,
    META_UNITS,
    ROW_UNITS,
    Unit,
    _u_mul,
    _u_same,
    _UnitError,
    parse_unit,
    unit_text,
)


def signal_unit(node: _Node, self_name: str, sigs: dict[str, SignalDef], consts: dict[str, Constant],
                dep: Callable[[str], Unit]) -> Unit:
    """Unit of a signal expression (``dep(name)``: the unit of another signal it reads); raises
    _SyntaxError on an unknown name or function, _UnitError on a unit mismatch."""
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
            row_unit = ROW_UNITS[n]
            return None if row_unit is None else parse_unit(row_unit)
        if n in BUILTIN_TIMES:
            raise _SyntaxError(f"{n} (a time of the run) is for windows only", node.pos)
        known = sorted(set(sigs) | set(consts) | set(ROW_UNITS))
        close = difflib.get_close_matches(n, known, 3)
        raise _SyntaxError(f"unknown signal {n!r}: not a declared signal, a constant or a Trace row"
                           + (f" (did you mean {', '.join(close)}?)" if close else ""), node.pos)
    if k == "index":
        return signal_unit(node.args[0], self_name, sigs, consts, dep)
    if k == "neg":
        u = signal_unit(node.args[0], self_name, sigs, consts, dep)
        if u == BOOL:
            raise _UnitError("a bool signal in arithmetic")
        return u
    if k in ("bin", "cmp"):
        a = signal_unit(node.args[0], self_name, sigs, consts, dep)
        b = signal_unit(node.args[1], self_name, sigs, consts, dep)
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
        return _call_unit(node, self_name, sigs, consts, dep)
    raise _SyntaxError("not allowed in a signal definition", node.pos)


def _call_unit(node: _Node, self_name: str, sigs: dict[str, SignalDef], consts: dict[str, Constant],
               dep: Callable[[str], Unit]) -> Unit:
    """Unit of a signal function's call (:func:`signal_unit` of a ``call`` node)."""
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
    us = [signal_unit(a, self_name, sigs, consts, dep) for a in node.args]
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


def check_formula(node: _Node, signals: dict[str, Unit], sfile: SpecFile) -> set[str]:
    """Names, functions, units and windows of a formula (``signals``: the spec's, name -> unit);
    returns the signals it reads."""
    check = _FormulaCheck(signals, sfile)
    check.formula(node)
    return check.used


class _FormulaCheck:
    """:func:`check_formula`'s walk over one formula: ``used`` collects the signals it reads."""

    def __init__(self, signals: dict[str, Unit], sfile: SpecFile):
        self.signals, self.sfile = signals, sfile
        self.used: set[str] = set()

    def name(self, n: _Node, in_window: bool) -> Unit:
        """Unit of a name: a signal the spec reads or a constant (in a window: a constant or a time
        of the run)."""
        signals, sfile = self.signals, self.sfile
        v = n.value
        if in_window:
            if v in BUILTIN_TIMES:
                return (("s", 1),)
            if v in sfile.constants:
                return sfile.constants[v].unit
            raise _SyntaxError(f"a window bound is made of constants, numbers, {' and '.join(BUILTIN_TIMES)}; "
                               f"{v!r} is not a constant", n.pos)
        if v in signals:
            self.used.add(v)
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

    def term(self, n: _Node, in_window: bool = False) -> Unit:
        """Unit of a value of the formula (of a window bound with ``in_window``)."""
        k = n.kind
        if k == "num":
            return _ANY
        if k == "name":
            return self.name(n, in_window)
        if k == "index":
            if in_window or n.args[0].kind != "name" or n.args[0].value not in self.signals:
                raise _SyntaxError("x[i] takes a column of a signal the spec reads", n.pos)
            return self.term(n.args[0])
        if k == "call":
            if in_window or n.value not in _FORMULA_FUNCS:
                raise _SyntaxError(f"function {n.value!r} is not available in a formula (only abs(); define a "
                                   "signal in [signals] for anything else)", n.pos)
            if len(n.args) != 1:
                raise _SyntaxError("abs() takes one argument", n.pos)
            u = self.term(n.args[0])
            if u == BOOL:
                raise _UnitError("abs() of a bool signal")
            return u
        if k == "neg":
            u = self.term(n.args[0], in_window)
            if u == BOOL:
                raise _UnitError("a bool signal in arithmetic")
            return u
        if k == "bin":
            a, b = self.term(n.args[0], in_window), self.term(n.args[1], in_window)
            if BOOL in (a, b):
                raise _UnitError(f"a bool signal in '{n.value}' (bool signals are +inf/-inf: test them with > 0)")
            if in_window and n.value in "*/" and not (a == _ANY or b == _ANY):
                raise _UnitError("a window bound multiplies by numbers only")
            if n.value in "+-":
                return _u_same(a, b, f"'{_render(n)}'")
            return _u_mul(a, b, n.value == "/")
        raise _SyntaxError("expected a value", n.pos)

    def formula(self, n: _Node) -> None:
        """A (sub)formula: comparisons of values of one unit (a bool signal against 0), windows."""
        k = n.kind
        if k == "cmp":
            a, b = self.term(n.args[0]), self.term(n.args[1])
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
                self.formula(a)
        else:
            lo, hi, body = n.args
            if (lo is None) != (hi is None):
                raise _SyntaxError("a window has a start and an end", n.pos)
            if lo is not None:
                self.window(n, lo, hi)
            self.formula(body)

    def window(self, n: _Node, lo: _Node, hi: _Node) -> None:
        """The window [lo, hi] of the temporal node ``n``: times in s, starting at >= 0, not empty."""
        for w in (lo, hi):
            u = self.term(w, in_window=True)
            if u not in (_ANY, (("s", 1),)):
                raise _UnitError(f"a window bound is a time in s, got {unit_text(u)} in '{_render(w)}'")
        a, b = _const_value(lo, self.sfile.constants), _const_value(hi, self.sfile.constants)
        if a is not None and a < 0:
            raise _SyntaxError(f"window [{_render(lo)}, {_render(hi)}] starts at {a:g} s < 0: windows look "
                               "forward from the run's start", lo.pos)
        if a is not None and b is not None and a > b:
            text = f"[{_render(lo)}, {_render(hi)}]"
            vals = f"[{a:g}, {b:g}]"
            raise _SyntaxError(f"empty window {text}" + (f" = {vals} s" if vals != text else " s") +
                               ": the start is after the end", n.pos)
