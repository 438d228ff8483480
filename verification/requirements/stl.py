"""Requirements as Signal Temporal Logic (STL): spec files, derived signals, two independent
evaluators (rtamt's discrete-time offline monitor and plain numpy) and the running robustness.

Spec files
----------
A spec file is TOML (the suite's own: ``verification/specs/paper.toml``; a user's: any path, see
``verification/specs/example_user.toml``)::

    format = 1
    [constants]      # every number a formula uses, by name
    COM_BOUND = { from = "controller.paper.COM_ERROR_BOUND", unit = "m" }   # the Python constant
    MY_BOUND  = { value = 0.01, unit = "m", doc = "a user's own number" }   # (user specs only)
    [signals]        # derived signals: an expression over Trace rows, with its unit
    com_error_norm = { from = "norm(com_error)", unit = "m", doc = "CoM error norm" }
    [[requirement]]
    id = "TASK1-COM"
    title = "..."
    source = "Sec. IV C, Fig. 7"
      [[requirement.spec]]
      name = "throughout"
      scenarios = ["task1"]                      # or ["*"]: every run
      signals = { com_error_norm = "m" }         # what the formula reads, with units
      formula = "always[0, T] (com_error_norm < COM_BOUND)"
      figures = ["TASK1-COM"]                    # the Python figures it reproduces (optional)
      # optional: source (of this clause), doc, informational = true, nonfinite = "error"

Constants have ONE home. ``from`` names a constant of the project's Python packages
(``controller.paper`` for the paper's values, ``verification.requirements.figures`` / ``requirements`` for
ours); the loader imports it, so a formula reads the very number the Python checks use.
No threshold is written as prose: :attr:`Spec.threshold` is rendered from the formula with the
resolved values. Built-in times (windows only): ``T`` = the run's planned duration
(meta ``duration_s``), ``T_END`` = the time of its last sample [s].

Formulas: ``always[a, b] φ``, ``eventually[a, b] φ`` (a, b in s from the run's first sample,
expressions of constants; no window = the rest of the run), ``not``, ``and``, ``or``, ``->``
(or ``implies``); predicates ``e1 < e2``, ``<=``, ``>``, ``>=`` over signals, constants and
numbers with ``+ - * /``, unary ``-``, ``abs()`` and ``x[i]`` (a column). ``not``, ``always``
and ``eventually`` bind tighter than ``and`` / ``or`` / ``->``: parenthesise. Temporal operators
may be nested. Units are checked: both sides of a predicate, of ``+`` and ``-`` carry the same
unit, windows are in s; a bare number takes the unit of what it is compared with or added to.

Signal expressions (``[signals] from``): Trace rows (units from :data:`ROW_UNITS`), other
signals, constants, numbers, ``+ - * /``, comparisons (giving a bool signal), ``x[i]`` and
``norm(x)`` (per-row Euclidean norm), ``abs(x)``, ``wrapped(x)`` (angles to (−π, π], as
verification.requirements.figures), ``running_rms(x, t0)`` (RMS of x over t0 <= t_k <= t; NaN before t0),
``run_max(x, floor)`` (largest value over the run and all components, NaN ignored, at least
floor), ``nan_to_zero(x)``, ``finite(x, ...)`` (bool: every component finite), ``meta(key)`` /
``meta(key, fallback_key)`` (a per-run value from the Trace meta, :data:`META_UNITS`),
``not_diverged()`` (bool: false from the meta's divergence time on).

Semantics (discrete time, one sample per control step)
------------------------------------------------------
- ``always[a, b] φ`` holds at t when φ holds at every sample t_k with t + a <= t_k <= t + b (a
  slack of 1e-6 of a period), ``eventually`` when at one. Beyond the run's last sample there are
  no samples: an ``always`` over them is vacuous (ρ = +∞), an ``eventually`` false (ρ = −∞) —
  rtamt's offline semantics. The formula is judged at the first sample.
- Robustness ρ (the signed margin, in the unit of the predicate that attains it): ``e1 < e2``
  and ``e1 <= e2`` give e2 − e1, ``>``/``>=`` e1 − e2; not: −ρ; and / always: min; or /
  eventually: max; a -> b = (not a) or b. :attr:`SpecResult.t_worst` is the sample that attains it.
- Strictness: the status is the Boolean semantics, ``<``/``>`` strict, ``<=``/``>=`` not. So
  ρ > 0 passes, ρ < 0 fails, and ρ = 0 passes exactly when the predicate that attains it is
  non-strict (a bound reached, not exceeded) — the Python figures' own strictness.
- A vector signal (a row with columns) makes the formula hold for every component: the spec is
  the conjunction over components; ρ is the worst component's (named by jet or joint).
- bool signals are +∞ (true) / −∞ (false): ``flag > 0`` has ρ = ±∞, and as the premise of
  ``->`` it excuses exactly the samples where it is false (``(qp_solved > 0) -> ...``).
- Non-finite values (NaN, ±∞ of a non-bool signal) violate every predicate they enter, whatever
  negations surround it (ρ = −∞ there). With ``nonfinite = "error"`` any non-finite value of a
  signal the spec reads makes the spec an error (not measurable).
- Never a pass on nothing: a window with no sample in the run (beyond its end, or empty because
  of the run's T) is an error (not simulated) — or a fail if the run diverged before it; a missing
  Trace row or meta key is an error. A window the run covers in part is judged on the samples it
  has (as the Python figures); the reason says so.
- RMS is not a pointwise property. The figure "RMS <= bound" is the derived signal
  ``running_rms`` at the end of the run: ``always[T_END, T_END] (x_rms <= BOUND)``, exactly the
  Python figure's number. paper.toml adds the pointwise form as an informational spec (ours).

Evaluation: :func:`evaluate` runs both evaluators and cross-checks them (rtamt's ρ must equal
numpy's to 1e-12 relative, or the result is an error); the status comes from the numpy Boolean
semantics and agrees with the sign of ρ. :func:`running_robustness` is the robustness on every
prefix of the run (the value a monitor fed sample by sample has at t_k: an ``always`` not yet
seen is +∞), ending at the offline ρ; :func:`rtamt_online` is rtamt's own online monitor.

An informational spec (``informational = true``) has status ``info`` (its outcome in
``satisfied``) and does not count for its requirement (:func:`requirement_status`); a spec
whose scenarios do not include the trace's is ``n/a``.

API: :func:`load_specs` (path) -> list[:class:`Spec`]; :func:`evaluate` (spec, trace) ->
:class:`SpecResult` (``as_dict()`` is JSON-able); :func:`evaluate_all`;
:func:`running_robustness` (spec, trace) -> (t, ρ) and :func:`running_robustness_all`;
:func:`by_requirement`, :func:`requirement_status`; :func:`numpy_robustness`,
:func:`rtamt_robustness`, :func:`rtamt_online` (each evaluator alone). A bad file raises
:class:`SpecError` naming the file, the line, the requirement and what was expected.
``python -m verification.requirements.stl FILE [TRACE.npz ...]`` checks a file and evaluates it on saved Traces.
"""

from __future__ import annotations

import difflib
import importlib
import math
import re
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from verification.requirements.figures import MAX_VIOLATIONS, SCENARIOS, wrapped

SPEC_DIR = Path(__file__).with_name("specs")
PAPER_SPECS = SPEC_DIR / "paper.toml"
FORMAT = 1
#: rtamt's ρ and numpy's must agree to this (relative to max(1, |ρ|))
AGREEMENT_TOL = 1e-12
#: slack of a window's ends, as a fraction of the sample period
WINDOW_SLACK = 1e-6
#: packages a constant's ``from`` may name (the project's own)
CONSTANT_PACKAGES = ("controller", "verification")
STATUSES = ("pass", "fail", "info", "error", "n/a")
BUILTIN_TIMES = ("T", "T_END")

# --- units -----------------------------------------------------------------------------------------

_BASE_UNITS = ("kg", "m", "s", "N", "rad")
BOOL = "bool"
_ANY = "*"  # a bare number: adopts the unit of what it is added to or compared with

#: units of the Trace rows (reports.trace.Trace); None: mixed or not stated (declare it)
ROW_UNITS: dict[str, str | None] = {
    "t": "s", "I_p_B": "m", "I_v_B": "m/s", "I_omega_B": "rad/s", "I_R_B": "1", "I_R_d": "1", "rpy": "rad",
    "rpy_ref": "rad", "I_p_G": "m", "I_v_G": "m/s", "I_p_G_ref": "m", "I_v_G_ref": "m/s", "com_error": "m",
    "rot_error": "rad", "omega_d": "rad/s", "omega_d_dot": "rad/s^2", "s": "rad", "ds": "rad/s", "T": "N",
    "u1": "N/s", "u2": "rad/s", "u1_qp": "N/s", "u2_qp": "rad/s", "u1_qp_tol": "N/s", "u2_qp_tol": "rad/s",
    "jet_p": "m", "jet_l": "1", "qp_status": "1", "qp_iterations": "1", "qp_solve_time_s": "s",
    "residual": None, "eq20_residual": None, "eq20_residual_w": None, "eq20_residual_w_held": None,
    "sv_A_B": None, "sv_Jw": None, "V": None, "V1": None, "V2": None, "V3": None, "V_plus": None,
    "V3_plus": None, "Vdot": None, "Vdot_closed": None, "Vdot_closed_plus": None, "Vm": None,
    "h_tilde_w": "kg m^2/s", "h_tilde_w_dot": "kg m^2/s^2", "skv": "1", "eq15_residual": "kg m^2/s",
    "eq15_residual_plus": "kg m^2/s", "inertia_drift": "kg m^2", "G_B_I": "kg m^2", "G_B_I0": "kg m^2",
    "G_B_h_w": "kg m^2/s", "G_B_h_w_dot": "kg m^2/s^2", "hddot_star": None, "bounds_active": BOOL,
    "assumptions_hold": BOOL, "plant_thrust_clips": "1", "plant_thrust_clip_max": "N", "plant_joint_clips": "1",
    "plant_joint_clip_max": "rad/s", "plant_rate_saturations": "1", "link_p": "m", "link_q": "1",
}
#: units of the Trace meta values ``meta(key)`` may read
META_UNITS: dict[str, str | None] = {
    "duration_s": "s", "period_s": "s", "dt_s": "s", "T_max": "N", "T_min": "N", "plant_T_max": "N",
    "plant_T_min": "N", "trim_T": "N", "u1_max": "N/s", "u2_max": "rad/s", "s_lower": "rad", "s_upper": "rad",
    "joint_limit_margin": "rad", "c0": None, "c1": None, "c2": None,
}
#: signal functions: name -> (min args, max args)
_SIGNAL_FUNCS = {"norm": (1, 1), "abs": (1, 1), "wrapped": (1, 1), "running_rms": (2, 2), "run_max": (2, 2),
                 "nan_to_zero": (1, 1), "finite": (1, 32), "meta": (1, 2), "not_diverged": (0, 0)}
_FORMULA_FUNCS = {"abs": (1, 1)}
_KEYWORDS = {"always", "eventually", "and", "or", "not", "implies"}
_CMP = ("<", "<=", ">", ">=")
_FLIP = {"<": ">=", "<=": ">", ">": "<=", ">=": "<"}


class _UnitError(Exception):
    pass


def parse_unit(text: str):
    """A unit string ("m", "N/s", "kg m^2/s", "1", "bool") as a canonical tuple of (base, exponent)
    (or BOOL). Raises _UnitError naming what is wrong."""
    if not isinstance(text, str):
        raise _UnitError(f"a unit is a string such as \"m\" or \"N/s\", got {text!r}")
    s = text.strip()
    if s in ("", "1"):
        return ()
    if s == BOOL:
        return BOOL
    exps: dict[str, int] = {}
    toks = re.findall(r"[A-Za-z]+|\^-?\d+|[²³]|/|\*|·|\S", s)
    sign, i, expect_factor = 1, 0, True
    while i < len(toks):
        tok = toks[i]
        if tok in ("/", "*", "·"):
            if expect_factor and tok == "/" and i == 0:
                raise _UnitError(f"unit {text!r}: starts with '/'")
            sign = -1 if tok == "/" else 1
            expect_factor = True
            i += 1
            continue
        if not re.fullmatch(r"[A-Za-z]+", tok):
            raise _UnitError(f"unit {text!r}: unexpected {tok!r}")
        if tok not in _BASE_UNITS:
            hint = " (angles are rad in the Trace: write degrees only in prose)" if tok in ("deg", "degree") else ""
            raise _UnitError(f"unit {text!r}: unknown unit {tok!r}; expected products of {', '.join(_BASE_UNITS)} "
                             f"(e.g. \"N/s\", \"kg m^2/s\"), \"1\" or \"bool\"{hint}")
        e = 1
        if i + 1 < len(toks) and (toks[i + 1].startswith("^") or toks[i + 1] in "²³"):
            nxt = toks[i + 1]
            e = 2 if nxt == "²" else 3 if nxt == "³" else int(nxt[1:])
            i += 1
        exps[tok] = exps.get(tok, 0) + sign * e
        sign, expect_factor = 1, False
        i += 1
    return tuple((b, exps[b]) for b in _BASE_UNITS if exps.get(b, 0) != 0)


def unit_text(u) -> str:
    if u is None:
        return "unknown"
    if u == BOOL:
        return BOOL
    if u == _ANY:
        return "a bare number"
    if not u:
        return "1"
    pos = " ".join(b if e == 1 else f"{b}^{e}" for b, e in u if e > 0) or "1"
    neg = [b if e == -1 else f"{b}^{-e}" for b, e in u if e < 0]
    return pos + "".join("/" + n for n in neg)


def _u_same(a, b, what: str):
    """Unit of a + b, a - b or of a comparison's sides."""
    if a == _ANY:
        return b
    if b == _ANY or a is None:
        return a
    if b is None:
        return b
    if a != b:
        raise _UnitError(f"unit mismatch in {what}: {unit_text(a)} vs {unit_text(b)}")
    return a


def _u_mul(a, b, div: bool):
    if a == _ANY and b == _ANY:
        return _ANY
    a = () if a == _ANY else a
    b = () if b == _ANY else b
    if a is None or b is None:
        return None
    exps = dict(a)
    for base, e in b:
        exps[base] = exps.get(base, 0) + (-e if div else e)
    return tuple((x, exps[x]) for x in _BASE_UNITS if exps.get(x, 0) != 0)


# --- expressions: tokenizer, parser, type check ------------------------------------------------------

class _SyntaxError(Exception):
    def __init__(self, message: str, pos: int | None = None):
        super().__init__(message)
        self.message, self.pos = message, pos


class _Node:
    """kind: num, name, index, call, neg, bin, cmp, not, and, or, implies, always, eventually;
    value: the number / name / operator / column / function; args: the children (a temporal node:
    (lo, hi, body), lo and hi None without a window)."""

    __slots__ = ("args", "kind", "pos", "value")

    def __init__(self, kind, pos, args=(), value=None):
        self.kind, self.pos, self.args, self.value = kind, pos, tuple(args), value

    def walk(self):
        yield self
        for a in self.args:
            if a is not None:
                yield from a.walk()


_TOKEN = re.compile(r"(?P<num>(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)|"
                    r"(?P<op><=|>=|==|!=|->|[-+*/<>()\[\],])")


def _tokenize(text: str) -> list[tuple[str, object, int]]:
    out, i = [], 0
    while i < len(text):
        if text[i].isspace():
            i += 1
            continue
        m = _TOKEN.match(text, i)
        if not m:
            raise _SyntaxError(f"unexpected character {text[i]!r}", i)
        kind = m.lastgroup
        val = float(m.group()) if kind == "num" else m.group()
        out.append((kind, val, i))
        i = m.end()
    out.append(("end", None, len(text)))
    return out


class _Parser:
    def __init__(self, text: str):
        self.text, self.toks, self.i = text, _tokenize(text), 0

    def peek(self):
        return self.toks[self.i]

    def take(self):
        tok = self.toks[self.i]
        self.i += 1
        return tok

    def is_op(self, *ops) -> bool:
        k, v, _ = self.peek()
        return k == "op" and v in ops

    def is_word(self, *words) -> bool:
        k, v, _ = self.peek()
        return k == "name" and v in words

    def expect(self, op: str, what: str):
        k, v, p = self.peek()
        if k == "op" and v == op:
            return self.take()
        found = "the end" if k == "end" else repr(v if k != "num" else self.text[p:].split()[0])
        raise _SyntaxError(f"expected {op!r} {what}, found {found}", p)

    def parse(self) -> _Node:
        node = self.implies()
        k, v, p = self.peek()
        if k != "end":
            raise _SyntaxError(f"unexpected {v!r} after a complete expression (a missing 'and' / 'or', or a "
                               "parenthesis?)", p)
        return node

    def implies(self):
        left = self.or_()
        if self.is_op("->") or self.is_word("implies"):
            pos = self.take()[2]
            return _Node("implies", pos, (left, self.implies()))
        return left

    def or_(self):
        left = self.and_()
        while self.is_word("or"):
            pos = self.take()[2]
            left = _Node("or", pos, (left, self.and_()))
        return left

    def and_(self):
        left = self.unary()
        while self.is_word("and"):
            pos = self.take()[2]
            left = _Node("and", pos, (left, self.unary()))
        return left

    def unary(self):
        if self.is_word("not"):
            pos = self.take()[2]
            return _Node("not", pos, (self.unary(),))
        if self.is_word("always", "eventually"):
            _, word, pos = self.take()
            lo = hi = None
            if self.is_op("["):
                self.take()
                lo = self.add()
                self.expect(",", "between the window's start and end (always[a, b])")
                hi = self.add()
                self.expect("]", "closing the window")
            k, _, p = self.peek()
            if k == "end":
                raise _SyntaxError(f"'{word}' needs a formula after it", p)
            return _Node(word, pos, (lo, hi, self.unary()))
        return self.cmp()

    def cmp(self):
        left = self.add()
        k, v, p = self.peek()
        if k == "op" and v in _CMP + ("==", "!="):
            self.take()
            right = self.add()
            if self.peek()[0] == "op" and self.peek()[1] in _CMP + ("==", "!="):
                raise _SyntaxError("chained comparison: write (a < b) and (b < c)", self.peek()[2])
            return _Node("cmp", p, (left, right), v)
        return left

    def add(self):
        left = self.mul()
        while self.is_op("+", "-"):
            _, op, pos = self.take()
            left = _Node("bin", pos, (left, self.mul()), op)
        return left

    def mul(self):
        left = self.neg()
        while self.is_op("*", "/"):
            _, op, pos = self.take()
            left = _Node("bin", pos, (left, self.neg()), op)
        return left

    def neg(self):
        if self.is_op("-"):
            pos = self.take()[2]
            return _Node("neg", pos, (self.neg(),))
        return self.postfix()

    def postfix(self):
        node = self.primary()
        while self.is_op("["):
            pos = self.take()[2]
            sign = 1
            if self.is_op("-"):
                self.take()
                sign = -1
            k, v, p = self.peek()
            if k != "num" or not float(v).is_integer():
                raise _SyntaxError("a column index is an integer, e.g. x[1] or x[-1]", p)
            self.take()
            self.expect("]", "closing the column index")
            node = _Node("index", pos, (node,), sign * int(v))
        return node

    def primary(self):
        k, v, p = self.take()
        if k == "num":
            return _Node("num", p, value=float(v))
        if k == "name":
            if v in _KEYWORDS:
                raise _SyntaxError(f"expected a signal, a constant, a number or '(', found the keyword {v!r}", p)
            if self.is_op("("):
                self.take()
                args = []
                if not self.is_op(")"):
                    args.append(self.implies())
                    while self.is_op(","):
                        self.take()
                        args.append(self.implies())
                self.expect(")", f"closing {v}(...)")
                return _Node("call", p, args, v)
            return _Node("name", p, value=v)
        if k == "op" and v == "(":
            node = self.implies()
            self.expect(")", "closing the parenthesis")
            return node
        if k == "end":
            raise _SyntaxError("the expression ends too early", p)
        raise _SyntaxError(f"expected a signal, a constant, a number or '(', found {v!r}", p)


_FORMULA_KINDS = ("cmp", "not", "and", "or", "implies", "always", "eventually")


def _is_formula(node: _Node) -> bool:
    return node.kind in _FORMULA_KINDS


def _typecheck(node: _Node, signal_def: bool = False) -> None:
    """Formulas where formulas belong (and, or, not, ->, temporal bodies), values where values
    belong (comparisons, arithmetic, function arguments)."""
    k = node.kind
    if k in ("not", "and", "or", "implies"):
        if signal_def:
            raise _SyntaxError(f"'{k if k != 'implies' else '->'}' in a signal definition: signals are values "
                               "(use it in the formula)", node.pos)
        for a in node.args:
            if not _is_formula(a):
                raise _SyntaxError(f"'{k if k != 'implies' else '->'}' needs formulas (such as x < c) on both sides, "
                                   "found a value", a.pos)
            _typecheck(a)
    elif k in ("always", "eventually"):
        if signal_def:
            raise _SyntaxError(f"'{k}' in a signal definition: signals take no temporal operators", node.pos)
        lo, hi, body = node.args
        for w in (lo, hi):
            if w is not None:
                if _is_formula(w):
                    raise _SyntaxError("a window bound is a time (a constant expression in s)", w.pos)
                _typecheck(w)
        if not _is_formula(body):
            raise _SyntaxError(f"'{k}' needs a formula (such as x < c) after it, found a value", body.pos)
        _typecheck(body)
    elif k == "cmp":
        if node.value in ("==", "!=") and not signal_def:
            raise _SyntaxError(f"'{node.value}' has no useful robustness in a formula: define a bool signal "
                               "(e.g. qp_solved = \"qp_status == 0\") and test it with > 0", node.pos)
        for a in node.args:
            if _is_formula(a):
                raise _SyntaxError(f"'{node.value}' compares values, found a formula", a.pos)
            _typecheck(a, signal_def)
    else:
        for a in node.args:
            if _is_formula(a) and not (signal_def and k == "call"):
                raise _SyntaxError("expected a value here, found a formula", a.pos)
            _typecheck(a, signal_def)


def _render(node: _Node, consts: dict | None = None, flip: bool = False) -> str:
    """Canonical text of a node (with ``consts`` values annotated)."""
    k = node.kind
    if k == "num":
        return f"{node.value:g}"
    if k == "name":
        if consts and node.value in consts:
            c = consts[node.value]
            return f"{node.value} ({_quantity(c.value, c.unit)})"
        return node.value
    if k == "index":
        return f"{_render(node.args[0], consts)}[{node.value}]"
    if k == "call":
        return f"{node.value}({', '.join(_render(a, consts) for a in node.args)})"
    if k == "neg":
        return f"-{_wrap(node.args[0], consts)}"
    if k == "bin":
        return f"{_wrap(node.args[0], consts)} {node.value} {_wrap(node.args[1], consts)}"
    if k == "cmp":
        op = _FLIP[node.value] if flip else node.value
        return f"{_render(node.args[0], consts)} {op} {_render(node.args[1], consts)}"
    if k == "not":
        return f"not ({_render(node.args[0], consts)})"
    if k in ("and", "or"):
        return f"({_render(node.args[0], consts)}) {k} ({_render(node.args[1], consts)})"
    if k == "implies":
        return f"({_render(node.args[0], consts)}) -> ({_render(node.args[1], consts)})"
    lo, hi, body = node.args
    win = "" if lo is None else f"[{_render(lo, consts)}, {_render(hi, consts)}]"
    return f"{k}{win} ({_render(body, consts)})"


def _wrap(node, consts):
    text = _render(node, consts)
    return f"({text})" if node.kind == "bin" else text


def _quantity(value: float, unit) -> str:
    text = f"{value:.6g} {unit_text(unit)}" if unit not in ((), None) else f"{value:.6g}"
    if unit == (("rad", 1),):
        text += f" = {math.degrees(value):.6g}°"
    elif unit == (("s", -1), ("rad", 1)):
        text += f" = {math.degrees(value):.6g}°/s"
    return text


# --- spec file model -------------------------------------------------------------------------------

class SpecError(ValueError):
    """A spec file that cannot be used: ``path``, ``line`` (1-based), ``where`` (the requirement /
    spec / key) and ``message`` (what is wrong and what was expected)."""

    def __init__(self, path, line: int, where: str, message: str):
        self.path, self.line, self.where, self.message = str(path), int(line), where, message
        super().__init__(f"{self.path}, line {self.line}: {where}: {message}")


@dataclass(frozen=True)
class Constant:
    """A named number: ``value`` [unit], from ``origin`` (``module.NAME``, or "value" for a
    literal in a user's file)."""

    name: str
    value: float
    unit: tuple
    origin: str
    doc: str = ""


@dataclass(frozen=True, eq=False)
class SignalDef:
    """A derived signal: ``name`` = ``expr`` [unit]; ``components``: the meta key naming its
    components (default: jet / joint names by width)."""

    name: str
    expr: str
    unit: object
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
    node: _Node = field(default=None, repr=False)
    file: SpecFile = field(default=None, repr=False)

    def applies_to(self, scenario) -> bool:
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


def _const_value(node, consts, times: dict | None = None):
    """Value of a constant window expression; None if it needs a run's time and ``times`` is None."""
    k = node.kind
    if k == "num":
        return node.value
    if k == "name":
        if node.value in BUILTIN_TIMES:
            return None if times is None else times[node.value]
        return consts[node.value].value
    if k == "neg":
        v = _const_value(node.args[0], consts, times)
        return None if v is None else 0.0 - v
    if k == "bin":
        a, b = _const_value(node.args[0], consts, times), _const_value(node.args[1], consts, times)
        if a is None or b is None:
            return None
        return {"+": a + b, "-": a - b, "*": a * b, "/": a / b if b else math.inf}[node.value]
    return None


def _syntax_message(exc: _SyntaxError, text: str, what: str) -> str:
    if exc.pos is None:
        return f"{exc.message}: {what} {text!r}"
    return f"{exc.message} (column {exc.pos + 1} of the {what}: {text[:exc.pos]}»{text[exc.pos:]})"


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


# --- evaluation: the run, derived signals ----------------------------------------------------------

class _EvalError(Exception):
    """The spec cannot be measured on this Trace (status error)."""


class _NoSample(Exception):
    """A window with no sample (error, or fail if the run diverged before it)."""

    def __init__(self, what: str, t0: float):
        super().__init__(what)
        self.what, self.t0 = what, t0


class _Run:
    """A Trace prepared for evaluation: times, the sample period, T and T_END, derived signals
    (cached across the specs of one run)."""

    def __init__(self, trace):
        self.trace = trace
        self.meta = dict(trace.meta)
        if "t" not in trace.rows:
            raise _EvalError("the Trace has no row 't'")
        t = np.asarray(trace["t"], dtype=float)
        if t.ndim != 1 or t.size == 0:
            raise _EvalError("the Trace is empty (no samples)")
        if not np.all(np.isfinite(t)):
            raise _EvalError("the Trace's times are not finite")
        self.t, self.N = t, int(t.size)
        if self.N > 1:
            d = np.diff(t)
            h = float((t[-1] - t[0]) / (self.N - 1))
            if h <= 0 or np.max(np.abs(d - h)) > 1e-6 * h:
                raise _EvalError(f"the Trace is not uniformly sampled (steps {d.min():.6g} .. {d.max():.6g} s): "
                                 "discrete-time STL needs one sample per period")
            self.h = h
        else:
            self.h = float(self.meta.get("period_s", 1.0))
        self.t0 = float(t[0])
        self.T_END = float(t[-1]) - self.t0
        self.T = float(self.meta.get("duration_s", t[-1])) - self.t0
        div = self.meta.get("diverged")
        self.diverged = div if isinstance(div, dict) else None
        self.cache: dict = {}

    @property
    def times(self) -> dict:
        return {"T": self.T, "T_END": self.T_END}

    def row(self, name: str) -> np.ndarray:
        if name not in self.trace.rows:
            raise _EvalError(f"the Trace has no row {name!r}")
        x = np.asarray(self.trace[name])
        if x.shape[:1] != (self.N,):
            raise _EvalError(f"row {name!r} has {x.shape[0] if x.ndim else 0} samples, the Trace {self.N}")
        if x.dtype == bool:
            return np.where(x, np.inf, -np.inf)
        try:
            return x.astype(float)
        except (TypeError, ValueError):
            raise _EvalError(f"row {name!r} is not numeric") from None

    def signal(self, name: str, sfile: SpecFile) -> np.ndarray:
        """The value of a spec signal (declared or a row), shape (N,) or (N, m)."""
        key = (id(sfile), name)
        if key not in self.cache:
            if name in sfile.signals:
                with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                    val = _sig_eval(sfile.signals[name].node, self, sfile, name)
                val = np.asarray(val, dtype=float)
                if val.ndim == 0 or val.shape[:1] != (self.N,):
                    val = np.broadcast_to(val, (self.N,) + val.shape).copy() if val.ndim <= 1 else val
            else:
                val = self.row(name)
            self.cache[key] = val
        return self.cache[key]

    def component_names(self, width: int, sd: SignalDef | None) -> list[str]:
        for key in ([sd.components] if sd is not None and sd.components else []) + ["jet_names", "joint_names"]:
            names = self.meta.get(key)
            if isinstance(names, list) and len(names) == width:
                return [str(n) for n in names]
        return [f"[{i}]" for i in range(width)]


def _sig_eval(node, run: _Run, sfile: SpecFile, self_name: str):
    k = node.kind
    if k == "num":
        return np.float64(node.value)
    if k == "name":
        n = node.value
        if n in sfile.signals and n != self_name:
            return run.signal(n, sfile)
        if n in sfile.constants:
            return np.float64(sfile.constants[n].value)
        return run.row(n)
    if k == "index":
        x = _sig_eval(node.args[0], run, sfile, self_name)
        if np.ndim(x) < 2:
            raise _EvalError(f"{_render(node)}: the signal has no columns")
        if not -x.shape[1] <= node.value < x.shape[1]:
            raise _EvalError(f"{_render(node)}: the signal has {x.shape[1]} columns")
        return x[:, node.value]
    if k == "neg":
        return 0.0 - _sig_eval(node.args[0], run, sfile, self_name)
    if k in ("bin", "cmp"):
        a = _sig_eval(node.args[0], run, sfile, self_name)
        b = _sig_eval(node.args[1], run, sfile, self_name)
        try:
            if k == "bin":
                return {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide}[node.value](a, b)
            res = {"<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal, "==": np.equal,
                   "!=": np.not_equal}[node.value](a, b)
        except ValueError as exc:
            raise _EvalError(f"{_render(node)}: shapes do not match ({exc})") from None
        return np.where(res, np.inf, -np.inf)
    fn = node.value
    if fn == "meta":
        for a in node.args:
            if a.value in run.meta and run.meta[a.value] is not None:
                try:
                    return np.asarray(run.meta[a.value], dtype=float)
                except (TypeError, ValueError):
                    raise _EvalError(f"meta {a.value!r} is not numeric") from None
        raise _EvalError(f"the Trace meta has no {' or '.join(repr(a.value) for a in node.args)}")
    if fn == "not_diverged":
        if run.diverged is None:
            return np.full(run.N, np.inf)
        return np.where(run.t < float(run.diverged.get("t", -np.inf)), np.inf, -np.inf)
    args = [_sig_eval(a, run, sfile, self_name) for a in node.args]
    x = args[0]
    if fn == "norm":
        x = np.asarray(x)
        if x.ndim == 1:
            return np.abs(x)
        return np.linalg.norm(x if x.ndim == 2 else x.reshape(run.N, -1), axis=1)
    if fn == "abs":
        return np.abs(x)
    if fn == "wrapped":
        return wrapped(x)
    if fn == "nan_to_zero":
        return np.nan_to_num(x, nan=0.0)
    if fn == "finite":
        ok = np.ones(run.N, dtype=bool)
        for a in args:
            a = np.asarray(a, dtype=float)
            ok &= np.all(np.isfinite(a.reshape(run.N, -1)), axis=1) if a.ndim else bool(np.isfinite(a))
        return np.where(ok, np.inf, -np.inf)
    if fn == "run_max":
        return np.float64(np.nanmax(np.asarray(x, dtype=float), initial=float(args[1]))) \
            if np.any(~np.isnan(x)) else np.float64(args[1])
    if fn == "running_rms":
        t0 = float(args[1])
        m = run.t >= run.t0 + t0
        if not m.any():
            raise _NoSample(f"running_rms from t = {t0:g} s", t0)
        i0 = int(np.argmax(m))
        x = np.asarray(x, dtype=float)
        out = np.full(x.shape, np.nan)
        for k in range(i0, run.N):  # the mean over exactly the samples the Python figure averages
            out[k] = np.sqrt(np.mean(x[i0:k + 1] ** 2, axis=0))
        return out
    raise _EvalError(f"unknown function {fn!r}")


# --- evaluation: windows, negation normal form, numpy --------------------------------------------

class _Ctx:
    """One spec on one run: signal arrays (N, m), predicates (id -> arrays), resolved windows,
    components."""

    def __init__(self, spec: Spec, run: _Run):
        self.spec, self.run, self.N = spec, run, run.N
        sigs = {}
        for name in spec.signals:
            v = np.asarray(run.signal(name, spec.file), dtype=float)
            if v.ndim > 2:
                raise _EvalError(f"signal {name!r} has shape {v.shape[1:]} per sample: index or reduce it in [signals]")
            sigs[name] = v
        widths = {n: (1 if v.ndim == 1 else v.shape[1]) for n, v in sigs.items()}
        # a signal read only through x[i] does not set the width
        bare = {n.value for n in spec.node.walk() if n.kind == "name"} - self._indexed_only(spec.node)
        vec = {n: w for n, w in widths.items() if w > 1 and n in bare}
        if len(set(vec.values())) > 1:
            raise _EvalError("signals of different widths in one formula: " +
                             ", ".join(f"{n} ({w})" for n, w in sorted(vec.items())))
        self.m = max(vec.values(), default=1)
        wide = next((n for n, w in vec.items()), None)
        self.components = run.component_names(self.m, spec.file.signals.get(wide)) if self.m > 1 else [None]
        self.sigs = sigs
        self.bool_sigs = {n for n in sigs if spec.signals[n] == BOOL}
        self.windows: dict = {}
        self.preds: dict = {}      # id(cmp node) -> dict(lhs, rhs, rho, sat, fin, node)
        self.pred_ids: dict = {}   # id(cmp node) -> small int
        self.partial: list = []
        self.empty: list = []

    @staticmethod
    def _indexed_only(node) -> set:
        idx = {n.args[0].value for n in node.walk() if n.kind == "index"}
        bare = set()

        def visit(n, under_index=False):
            if n.kind == "name" and not under_index:
                bare.add(n.value)
            for a in n.args:
                if a is not None:
                    visit(a, n.kind == "index")

        visit(node)
        return idx - bare

    def leaf(self, node) -> np.ndarray:
        """A signal leaf as (N, m) or (N, 1)."""
        if node.kind == "index":
            v = self.sigs[node.args[0].value]
            return v[:, node.value][:, None]
        v = self.sigs[node.value]
        return v[:, None] if v.ndim == 1 else v

    def term(self, node):
        k = node.kind
        if k == "num":
            return node.value
        if k == "name":
            if node.value in self.sigs:
                return self.leaf(node)
            return self.spec.file.constants[node.value].value
        if k == "index":
            return self.leaf(node)
        if k == "neg":
            return 0.0 - self.term(node.args[0])
        if k == "call":
            return np.abs(self.term(node.args[0]))
        a, b = self.term(node.args[0]), self.term(node.args[1])
        return {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide}[node.value](a, b)

    def leaves(self, node) -> list:
        """The signal leaves of a predicate: signals and columns x[i] (not the x inside x[i])."""
        if node.kind == "index":
            return [node]
        if node.kind == "name":
            return [node] if node.value in self.sigs else []
        return [lf for a in node.args if a is not None for lf in self.leaves(a)]

    def pred(self, node) -> dict:
        key = id(node)
        if key not in self.preds:
            with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                self._add_pred(node)
        return self.preds[key]

    def _add_pred(self, node) -> None:
        key = id(node)
        shape = (self.N, self.m)
        lhs = np.broadcast_to(np.asarray(self.term(node.args[0]), dtype=float), shape)
        rhs = np.broadcast_to(np.asarray(self.term(node.args[1]), dtype=float), shape)
        fin = np.ones(shape, dtype=bool)
        for lf in self.leaves(node):
            name = lf.value if lf.kind == "name" else lf.args[0].value
            if name not in self.bool_sigs:
                fin &= np.broadcast_to(np.isfinite(self.leaf(lf)), shape)
        op = node.value
        rho = rhs - lhs if op in ("<", "<=") else lhs - rhs
        sat = {"<": lhs < rhs, "<=": lhs <= rhs, ">": lhs > rhs, ">=": lhs >= rhs}[op]
        self.pred_ids[key] = len(self.pred_ids)
        self.preds[key] = {"node": node, "lhs": lhs, "rhs": rhs, "rho": rho, "sat": sat, "fin": fin,
                           "unit": self.pred_unit(node)}

    def pred_unit(self, node) -> str:
        for side in node.args:
            for n in side.walk():
                if n.kind == "name" and n.value in self.spec.signals:
                    return self.spec.signals[n.value]
        return ""

    def window(self, node, times: dict | None = None) -> tuple[int, int, float, float]:
        """(first, last) sample offsets of a temporal node's window, and its ends in s."""
        times = times or self.run.times
        key = (id(node), times["T_END"])
        if key not in self.windows:
            lo, hi, _ = node.args
            if lo is None:  # no window: the rest of the run
                self.windows[key] = (0, self.run.N - 1, 0.0, math.inf)
                return self.windows[key]
            a = _const_value(lo, self.spec.file.constants, times)
            b = _const_value(hi, self.spec.file.constants, times)
            h = self.run.h
            ja = math.ceil(a / h - WINDOW_SLACK)
            jb = math.floor(b / h + WINDOW_SLACK) if math.isfinite(b) else self.run.N - 1
            self.windows[key] = (max(ja, 0), jb, a, b)
        return self.windows[key]


# NNF: ("P", cmp node, flipped) | ("AND"/"OR", children) | ("ALW"/"EVE", temporal node, child)

def _nnf(node, neg: bool = False):
    k = node.kind
    if k == "cmp":
        return ("P", node, neg)
    if k == "not":
        return _nnf(node.args[0], not neg)
    if k in ("and", "or"):
        kind = {"and": "AND", "or": "OR"}[k] if not neg else {"and": "OR", "or": "AND"}[k]
        return (kind, tuple(_nnf(a, neg) for a in node.args))
    if k == "implies":
        left, right = _nnf(node.args[0], not neg), _nnf(node.args[1], neg)
        return ("AND" if neg else "OR", (left, right))
    kind = {"always": "ALW", "eventually": "EVE"}[k]
    if neg:
        kind = {"ALW": "EVE", "EVE": "ALW"}[kind]
    return (kind, node, _nnf(node.args[2], neg))


def _flat(nnf):
    """Flatten nested AND / OR."""
    if nnf[0] in ("AND", "OR"):
        kids = []
        for c in nnf[1]:
            c = _flat(c)
            kids += list(c[1]) if c[0] == nnf[0] else [c]
        return (nnf[0], tuple(kids))
    if nnf[0] in ("ALW", "EVE"):
        return (nnf[0], nnf[1], _flat(nnf[2]))
    return nnf


def _temporal_depth(nnf) -> int:
    if nnf[0] == "P":
        return 0
    if nnf[0] in ("AND", "OR"):
        return max(_temporal_depth(c) for c in nnf[1])
    return 1 + _temporal_depth(nnf[2])


_REDUCE_CHUNK = 4_000_000  # elements per sliding-window block


def _np_eval(nnf, ctx: _Ctx, lo: int, hi: int, n_avail: int | None = None, times: dict | None = None):
    """ρ, Boolean value and witness (sample, predicate) of an NNF node at the samples lo..hi,
    each (hi − lo + 1, m); ``n_avail``: samples that exist (a prefix of the run)."""
    N = ctx.N if n_avail is None else n_avail
    n, m = hi - lo + 1, ctx.m
    kind = nnf[0]
    if kind == "P":
        p = ctx.pred(nnf[1])
        flip = nnf[2]
        rho = p["rho"][lo:hi + 1]
        sat = p["sat"][lo:hi + 1]
        if flip:
            rho, sat = 0.0 - rho, ~sat
        fin = p["fin"][lo:hi + 1]
        rho = np.where(fin, rho, -np.inf)
        sat = sat & fin
        wt = np.broadcast_to(np.arange(lo, hi + 1)[:, None], (n, m))
        wp = np.full((n, m), ctx.pred_ids[id(nnf[1])])
        return rho, sat, wt, wp
    if kind in ("AND", "OR"):
        parts = [_np_eval(c, ctx, lo, hi, n_avail, times) for c in nnf[1]]
        rho = np.stack([p[0] for p in parts])
        pick = np.argmin(rho, axis=0) if kind == "AND" else np.argmax(rho, axis=0)
        def take(i):
            return np.take_along_axis(np.stack([p[i] for p in parts]), pick[None], 0)[0]

        sat = np.all([p[1] for p in parts], axis=0) if kind == "AND" else np.any([p[1] for p in parts], axis=0)
        return take(0), sat, take(2), take(3)
    # ALW / EVE
    node, child = nnf[1], nnf[2]
    ja, jb, a, b = ctx.window(node, times)
    always = kind == "ALW"
    pad_rho, pad_sat = (np.inf, True) if always else (-np.inf, False)
    c_lo, c_hi = lo + ja, min(hi + jb, N - 1)
    if ja > jb or c_lo > N - 1:
        if n_avail is None:
            ctx.empty.append((node, a, b))
        return (np.full((n, m), pad_rho), np.full((n, m), pad_sat), np.full((n, m), -1), np.full((n, m), -1))
    if n_avail is None and lo == 0 and math.isfinite(b) and ctx.run.t0 + b > ctx.run.t[-1] + WINDOW_SLACK * ctx.run.h:
        ctx.partial.append((node, a, b))
    rho_c, sat_c, wt_c, wp_c = _np_eval(child, ctx, c_lo, c_hi, n_avail, times)
    w = jb - ja + 1
    need = (n - 1) + w
    have = c_hi - c_lo + 1
    if need > have:
        padn = need - have
        rho_c = np.concatenate([rho_c, np.full((padn, m), pad_rho)])
        sat_c = np.concatenate([sat_c, np.full((padn, m), pad_sat)])
        wt_c = np.concatenate([wt_c, np.full((padn, m), -1)])
        wp_c = np.concatenate([wp_c, np.full((padn, m), -1)])
    else:
        rho_c, sat_c, wt_c, wp_c = rho_c[:need], sat_c[:need], wt_c[:need], wp_c[:need]
    out = [np.empty((n, m)), np.empty((n, m), dtype=bool), np.empty((n, m), dtype=int), np.empty((n, m), dtype=int)]
    step = max(1, _REDUCE_CHUNK // max(1, w * m))
    for s0 in range(0, n, step):
        s1 = min(n, s0 + step)
        win = [np.lib.stride_tricks.sliding_window_view(x[s0:s1 - 1 + w], w, axis=0) for x in
               (rho_c, sat_c, wt_c, wp_c)]
        idx = np.argmin(win[0], axis=-1) if always else np.argmax(win[0], axis=-1)
        out[0][s0:s1] = np.take_along_axis(win[0], idx[..., None], -1)[..., 0]
        out[1][s0:s1] = np.all(win[1], axis=-1) if always else np.any(win[1], axis=-1)
        out[2][s0:s1] = np.take_along_axis(win[2], idx[..., None], -1)[..., 0]
        out[3][s0:s1] = np.take_along_axis(win[3], idx[..., None], -1)[..., 0]
    return tuple(out)


# --- evaluation: rtamt ---------------------------------------------------------------------------------

def _rt_num(v: float) -> str:
    v = float(v)
    if not math.isfinite(v):
        raise _EvalError(f"a non-finite constant {v} cannot be handed to rtamt")
    return repr(v) if v >= 0 else f"(0.0 - {-v!r})"


class _RtamtText:
    """The formula as rtamt text, per component: fully parenthesised (rtamt reads 'x/4' as a name),
    windows in samples, constants as numbers, variables s_<signal>[_<component>]; predicates whose
    operands are not finite somewhere get a guard variable (±inf) that makes them violated there."""

    def __init__(self, ctx: _Ctx, online: bool = False):
        self.ctx, self.online = ctx, online
        self.data: dict = {}

    def var(self, leaf, comp: int) -> str:
        ctx = self.ctx
        if leaf.kind == "index":
            name, col = leaf.args[0].value, leaf.value % ctx.sigs[leaf.args[0].value].shape[1]
            key = f"s_{name}_c{col}"
            vals = ctx.sigs[name][:, col]
        else:
            name = leaf.value
            v = ctx.sigs[name]
            if v.ndim == 1 or v.shape[1] == 1:
                key, vals = f"s_{name}", v.reshape(ctx.N)
            else:
                key, vals = f"s_{name}_{comp}", v[:, comp]
        if key not in self.data:
            if name in ctx.bool_sigs:
                self.data[key] = vals.tolist()
            else:
                self.data[key] = np.where(np.isfinite(vals), vals, 0.0).tolist()
        return key

    def term(self, node, comp) -> str:
        k = node.kind
        if k == "num":
            return _rt_num(node.value)
        if k == "name":
            if node.value in self.ctx.sigs:
                return self.var(node, comp)
            return _rt_num(self.ctx.spec.file.constants[node.value].value)
        if k == "index":
            return self.var(node, comp)
        if k == "neg":
            return f"(0.0 - ({self.term(node.args[0], comp)}))"
        if k == "call":
            return f"abs({self.term(node.args[0], comp)})"
        return f"(({self.term(node.args[0], comp)}) {node.value} ({self.term(node.args[1], comp)}))"

    def formula(self, node, comp, positive=True) -> str:
        k = node.kind
        if k == "cmp":
            base = f"({self.term(node.args[0], comp)}) {node.value} ({self.term(node.args[1], comp)})"
            p = self.ctx.pred(node)
            fin = p["fin"][:, comp]
            if not fin.all():
                g = f"f_{self.ctx.pred_ids[id(node)]}_{comp}"
                self.data[g] = np.where(fin, np.inf, -np.inf).tolist()
                return f"(({base}) and ({g} > 0.0))" if positive else f"(({base}) or ({g} < 0.0))"
            return f"({base})"
        if k == "not":
            return f"(not {self.formula(node.args[0], comp, not positive)})"
        if k in ("and", "or"):
            return f"({self.formula(node.args[0], comp, positive)} {k} {self.formula(node.args[1], comp, positive)})"
        if k == "implies":
            return f"({self.formula(node.args[0], comp, not positive)} -> {self.formula(node.args[1], comp, positive)})"
        ja, jb, _, _ = self.ctx.window(node)
        body = self.formula(node.args[2], comp, positive)
        last = self.ctx.N - 1
        if not self.online and ja == 0 and jb >= last:
            return f"({k} {body})"  # [0, beyond the end] = the untimed operator (and O(N) in rtamt)
        return f"({k}[{ja}:{max(ja, min(jb, last))}] {body})"

    def text(self) -> str:
        """The conjunction over components; a top-level conjunct that reads no vector signal is
        the same for every component and is stated once."""
        conjuncts, stack = [], [self.ctx.spec.node]
        while stack:
            n = stack.pop(0)
            if n.kind == "and":
                stack[:0] = list(n.args)
            else:
                conjuncts.append(n)
        parts: list[str] = []
        for c in range(self.ctx.m):
            for n in conjuncts:
                text = self.formula(n, c)
                if text not in parts:
                    parts.append(text)
        return " and ".join(parts)


def _rtamt_spec(ctx: _Ctx, online: bool):
    import rtamt

    rt = _RtamtText(ctx, online)
    text = rt.text()
    spec = rtamt.StlDiscreteTimeOnlineSpecification() if online else rtamt.StlDiscreteTimeOfflineSpecification()
    for name in rt.data:
        spec.declare_var(name, "float")
    spec.spec = text
    try:
        spec.parse()
        if online:
            spec.pastify()
    except Exception as exc:  # noqa: BLE001 - rtamt raises plain Exceptions: a formula it cannot read
        raise _EvalError(f"rtamt cannot parse the formula ({exc})") from None
    return spec, text, rt.data


def _rtamt_offline(ctx: _Ctx) -> tuple[float, str]:
    spec, text, data = _rtamt_spec(ctx, online=False)
    dataset = {"time": list(range(ctx.N)), **{k: list(v) for k, v in data.items()}}
    try:
        out = spec.evaluate(dataset)
    except Exception as exc:  # noqa: BLE001 - rtamt's own failures become an error verdict
        raise _EvalError(f"rtamt failed to evaluate the formula ({exc})") from None
    return float(out[0][1]), text


# --- results ---------------------------------------------------------------------------------------------

@dataclass
class SpecResult:
    """A spec on one Trace. ``status`` pass / fail / info (an informational spec) / error / n/a;
    ``robustness`` ρ (rtamt's; NaN if not measured) in ``unit`` (of the predicate attaining it),
    ``robustness_numpy`` the independent value, ``satisfied`` the Boolean semantics, ``t_worst`` /
    ``component`` where ρ is attained; ``violations``: samples where the property's body is
    violated (the first MAX_VIOLATIONS: t, component, robustness, predicate, value, bound; the
    count is complete); ``reason`` for error / fail on no sample / partial coverage; ``seconds``
    the evaluation's wall time."""

    spec: str
    requirement: str
    scenario: str | None
    status: str
    robustness: float = math.nan
    robustness_numpy: float = math.nan
    unit: str = ""
    satisfied: bool | None = None
    t_worst: float | None = None
    component: str | None = None
    reason: str = ""
    violations: list = field(default_factory=list)
    n_violations: int = 0
    threshold: str = ""
    informational: bool = False
    rtamt_formula: str = ""
    seconds: float = 0.0

    @property
    def passed(self) -> bool:
        return self.status in ("pass", "info")

    def as_dict(self) -> dict:
        def fin(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {"spec": self.spec, "requirement": self.requirement, "scenario": self.scenario,
                "status": self.status, "robustness": fin(self.robustness),
                "robustness_text": _rho_text(self.robustness, self.unit), "unit": self.unit,
                "satisfied": self.satisfied, "t_worst": self.t_worst, "component": self.component,
                "reason": self.reason, "n_violations": self.n_violations,
                "violations": [{k: (fin(v) if isinstance(v, float) else v) for k, v in d.items()}
                               for d in self.violations],
                "threshold": self.threshold, "informational": self.informational}


def _rho_text(rho: float, unit: str) -> str:
    if math.isnan(rho):
        return "not measured"
    if math.isinf(rho):
        return "+inf (nothing constrains it)" if rho > 0 else "-inf (a Boolean or non-finite violation)"
    return f"{rho:+.6g} {unit}".rstrip()


def _agree(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= AGREEMENT_TOL * max(1.0, abs(a), abs(b))


def _violations(nnf, ctx: _Ctx) -> tuple[list, int]:
    """Samples (and components) where the top-level property's body is violated: for an
    ``always`` each sample of its window where its body is false, for a conjunction those of its
    parts, else the formula's own worst sample. The first MAX_VIOLATIONS by time (t, component,
    robustness and, for a propositional body, the predicate attaining it with its two sides),
    and the complete count."""
    found: list = []  # arrays (sample, component, robustness, witness sample, witness predicate)

    def visit(nnf, lo):
        kind = nnf[0]
        rho, sat, wt, wp = _np_eval(nnf, ctx, lo, lo)
        if sat.all():
            return
        if kind == "AND":
            for ch in nnf[1]:
                visit(ch, lo)
            return
        if kind == "ALW":
            ja, jb, _, _ = ctx.window(nnf[1])
            c_lo, c_hi = lo + ja, min(lo + jb, ctx.N - 1)
            if c_lo <= c_hi:
                r, s, t, p = _np_eval(nnf[2], ctx, c_lo, c_hi)
                jj, cc = np.nonzero(~s)
                found.append((c_lo + jj, cc, r[jj, cc], t[jj, cc], p[jj, cc]))
            return
        cc = np.flatnonzero(~sat[0])
        found.append((wt[0, cc], cc, rho[0, cc], wt[0, cc], wp[0, cc]))

    visit(nnf, 0)
    if not found:
        return [], 0
    j, c, r, w, p = (np.concatenate(x) for x in zip(*found))
    order = np.lexsort((c, np.where(j >= 0, j, ctx.N)))[:MAX_VIOLATIONS]
    by_id = {ctx.pred_ids[k]: v for k, v in ctx.preds.items()}
    out = []
    for i in order:
        d = {"t": float(ctx.run.t[j[i]]) if j[i] >= 0 else None, "component": ctx.components[c[i]],
             "robustness": float(r[i])}
        if p[i] >= 0 and w[i] == j[i]:
            pred = by_id[int(p[i])]
            d.update(predicate=_render(pred["node"]), value=float(pred["lhs"][j[i], c[i]]),
                     bound=float(pred["rhs"][j[i], c[i]]))
        out.append(d)
    return out, int(j.size)


def _window_text(a: float, b: float) -> str:
    return f"[{a:g}, {'∞' if math.isinf(b) else f'{b:g}'}] s"


def _no_sample(res: SpecResult, run: _Run, what: str) -> SpecResult:
    end = float(run.t[-1])
    if run.diverged is not None:
        res.status = "fail"
        res.reason = f"the run diverged at t = {float(run.diverged.get('t', end)):.2f} s, before {what}"
    else:
        res.status = "error"
        res.reason = f"{what} not simulated: the run ends at t = {end:.2f} s"
    return res


def evaluate(spec: Spec, trace, _run: _Run | None = None) -> SpecResult:
    """``spec`` on ``trace`` (reports.trace.Trace): rtamt's offline ρ, numpy's ρ and Boolean value,
    the status (see the module docstring), where ρ is attained, the violations."""
    t_start = time.perf_counter()
    scenario = trace.meta.get("scenario")
    res = SpecResult(spec.id, spec.requirement, scenario, "error", informational=spec.informational)
    try:
        res.threshold = spec.threshold
        if not spec.applies_to(scenario):
            res.status, res.reason = "n/a", f"applies to {', '.join(spec.scenarios)}, not to {scenario!r}"
            return res
        run = _run or _Run(trace)
        ctx = _Ctx(spec, run)
        if spec.nonfinite == "error":
            bad = [n for n, v in ctx.sigs.items() if n not in ctx.bool_sigs and not np.all(np.isfinite(v))]
            if bad:
                k = int(np.argmax(~np.all(np.isfinite(ctx.sigs[bad[0]].reshape(run.N, -1)), axis=1)))
                res.reason = (f"non-finite values in {', '.join(bad)} (first at t = {float(run.t[k]):.3f} s): not "
                              "measurable")
                return res
        nnf = _flat(_nnf(spec.node))
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            rho, sat, wt, wp = _np_eval(nnf, ctx, 0, 0)
        if ctx.empty:
            node, a, b = ctx.empty[0]
            return _no_sample(res, run, f"the window {_window_text(a, b)} of '{_render(node)}'")
        c = int(np.argmin(rho[0]))
        res.robustness_numpy = float(rho[0, c])
        res.satisfied = bool(sat[0].all())
        res.component = ctx.components[c]
        # where ρ is attained (a −inf too: the first NaN or Boolean violation); none for +inf
        res.t_worst = float(run.t[wt[0, c]]) if wt[0, c] >= 0 and res.robustness_numpy != math.inf else None
        if wp[0, c] >= 0:
            node = next(p["node"] for k, p in ctx.preds.items() if ctx.pred_ids[k] == wp[0, c])
            res.unit = ctx.preds[id(node)]["unit"]
        res.robustness, res.rtamt_formula = _rtamt_offline(ctx)
        if not _agree(res.robustness, res.robustness_numpy):
            res.reason = (f"rtamt's robustness {res.robustness!r} and the numpy evaluation's {res.robustness_numpy!r} "
                          "disagree")
            return res
        if (res.robustness > 0 and not res.satisfied) or (res.robustness < 0 and res.satisfied):
            res.reason = f"robustness {res.robustness!r} and the Boolean value {res.satisfied} disagree"
            return res
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            res.violations, res.n_violations = _violations(nnf, ctx)
        if spec.informational:
            res.status = "info"
        else:
            res.status = "pass" if res.satisfied else "fail"
        if ctx.partial:
            node, a, b = ctx.partial[0]
            why = "the run diverged" if run.diverged is not None else "the run ends there"
            res.reason = (f"window {_window_text(a, b)} covered up to t = {float(run.t[-1]):.2f} s ({why}): judged "
                          "on the samples it has")
        return res
    except _NoSample as exc:
        return _no_sample(res, _run or _Run(trace), exc.what)
    except _EvalError as exc:
        res.status, res.reason = "error", str(exc)
        return res
    except Exception as exc:  # noqa: BLE001 - never a crash of the caller: an error verdict saying what raised
        res.status, res.reason = "error", f"the evaluation raised {type(exc).__name__}: {exc}"
        return res
    finally:
        res.seconds = time.perf_counter() - t_start


def evaluate_all(specs: list[Spec], trace) -> list[SpecResult]:
    """Every spec that applies to the trace's scenario (derived signals computed once)."""
    try:
        run = _Run(trace)
    except _EvalError:
        run = None
    return [evaluate(s, trace, run) for s in specs if s.applies_to(trace.meta.get("scenario"))]


def by_requirement(results: list[SpecResult]) -> dict[str, list[SpecResult]]:
    out: dict = {}
    for r in results:
        out.setdefault(r.requirement, []).append(r)
    return out


def requirement_status(results: list[SpecResult]) -> str:
    """A requirement's status from its specs' results (informational ones and n/a left out):
    error if any is an error, else fail if any fails, else pass; error if none was judged."""
    parts = [r.status for r in results if not r.informational and r.status != "n/a"]
    if not parts or "error" in parts:
        return "error"
    return "fail" if "fail" in parts else "pass"


# --- numpy and rtamt robustness on their own, the running robustness ------------------------------------

def numpy_robustness(spec: Spec, trace) -> float:
    """ρ of the plain-numpy evaluator alone (NaN if the spec cannot be measured)."""
    try:
        ctx = _Ctx(spec, _Run(trace))
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            rho = _np_eval(_flat(_nnf(spec.node)), ctx, 0, 0)[0]
        return math.nan if ctx.empty else float(rho[0].min())
    except (_EvalError, _NoSample):
        return math.nan


def rtamt_robustness(spec: Spec, trace) -> float:
    """ρ of rtamt's discrete-time offline monitor alone."""
    try:
        return _rtamt_offline(_Ctx(spec, _Run(trace)))[0]
    except (_EvalError, _NoSample):
        return math.nan


def running_robustness(spec: Spec, trace, _run: _Run | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(t, ρ_k): ρ of the spec on the run's first k + 1 samples, for every k — what a monitor fed
    sample by sample knows at t_k (samples not yet seen: an ``always`` over them is vacuous, an
    ``eventually`` not yet met, as rtamt's offline semantics; T_END = t_k). For ``always[0, T] φ``
    it is the running minimum of φ's margin; it ends at the offline ρ. Derived signals are the
    whole run's (a non-causal one such as run_max keeps its whole-run value). NaN if the spec
    cannot be measured or its window has no sample."""
    run = _run or _Run(trace)
    t = run.t.copy()
    try:
        ctx = _Ctx(spec, run)
    except (_EvalError, _NoSample):
        return t, np.full(run.N, np.nan)
    nnf = _flat(_nnf(spec.node))
    out = np.empty(run.N)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        _np_eval(nnf, ctx, 0, 0)
        if ctx.empty:
            return t, np.full(run.N, np.nan)
        if _temporal_depth(nnf) <= 1:
            out[:] = _prefix_series(nnf, ctx).min(axis=1)
        else:  # nested temporal operators: evaluate every prefix (O(N²))
            for k in range(run.N):
                times = {"T": run.T, "T_END": float(run.t[k]) - run.t0}
                out[k] = _np_eval(nnf, ctx, 0, 0, n_avail=k + 1, times=times)[0][0].min()
    return t, out


def running_robustness_all(specs: list[Spec], trace) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(t, {spec id: ρ_k}) for every spec that applies to the trace (one series per spec: the
    specs of one requirement may have different units)."""
    run = _Run(trace)
    out = {s.id: running_robustness(s, trace, run)[1] for s in specs if s.applies_to(trace.meta.get("scenario"))}
    return run.t.copy(), out


def _prefix_series(nnf, ctx: _Ctx) -> np.ndarray:
    """(N, m): the value at the first sample of an NNF node without nested temporal operators,
    on every prefix."""
    N = ctx.N
    kind = nnf[0]
    if kind == "P":
        return np.broadcast_to(_np_eval(nnf, ctx, 0, 0)[0], (N, ctx.m))
    if kind in ("AND", "OR"):
        parts = np.stack([_prefix_series(c, ctx) for c in nnf[1]])
        return parts.min(axis=0) if kind == "AND" else parts.max(axis=0)
    node, child = nnf[1], nnf[2]
    always = kind == "ALW"
    pad = np.inf if always else -np.inf
    vals = _np_eval(child, ctx, 0, N - 1)[0]  # the (propositional) body at every sample
    acc = np.minimum if always else np.maximum
    out = np.full((N, ctx.m), pad)
    uses_end = any(n.kind == "name" and n.value == "T_END" for w in node.args[:2] if w is not None for n in w.walk())
    if not uses_end:
        ja, jb, _, _ = ctx.window(node)
        if ja <= jb and ja <= N - 1:
            run_acc = acc.accumulate(vals[ja:min(jb, N - 1) + 1], axis=0)
            for_k = np.arange(ja, N)
            out[ja:] = run_acc[np.minimum(for_k, min(jb, N - 1)) - ja]
        return out
    for k in range(N):
        ja, jb, _, _ = ctx.window(node, {"T": ctx.run.T, "T_END": float(ctx.run.t[k]) - ctx.run.t0})
        jb = min(jb, k)
        if ja <= jb:
            seg = vals[ja:jb + 1]
            out[k] = seg.min(axis=0) if always else seg.max(axis=0)
    return out


def rtamt_online(spec: Spec, trace) -> tuple[np.ndarray, np.ndarray]:
    """(t, ρ_k) from rtamt's own online monitor (the formula pastified, fed one sample at a time):
    at t_k rtamt reports the formula's robustness at t_k − H, H = its horizon (the end of its last
    window); it equals the offline ρ at t = H, and for ``always[0, T] φ`` it is the running
    minimum, i.e. :func:`running_robustness`. Windows must be bounded. Slow (O(N·window) in Python)."""
    run = _Run(trace)
    ctx = _Ctx(spec, run)
    spec_rt, _, data = _rtamt_spec(ctx, online=True)
    out = np.empty(run.N)
    for k in range(run.N):
        out[k] = spec_rt.update(k, [(name, vals[k]) for name, vals in data.items()])
    return run.t.copy(), out


# --- command line: check a file, evaluate saved traces --------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    """``python -m verification.requirements.stl SPEC.toml [TRACE.npz ...]``: validate the file (exit 2 with the
    error), list its specs, and evaluate them on the given Traces (exit 1 if one fails or errs)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(main.__doc__)
        return 0 if argv else 2
    try:
        specs = load_specs(argv[0])
    except SpecError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from reports.trace import Trace

    if len(argv) == 1:
        for s in specs:
            print(f"{s.id:32s} {','.join(s.scenarios):20s} {s.threshold}")
        return 0
    code = 0
    for path in argv[1:]:
        try:
            trace = Trace.load(path)
        except (OSError, ValueError, KeyError) as exc:
            print(f"error: cannot read the Trace {path}: {exc}", file=sys.stderr)
            return 2
        for r in evaluate_all(specs, trace):
            print(f"{path}: {r.spec:32s} {r.status:5s} ρ = {_rho_text(r.robustness, r.unit)}"
                  + (f" at t = {r.t_worst:.2f} s" if r.t_worst is not None else "")
                  + (f" ({r.component})" if r.component else "") + (f" — {r.reason}" if r.reason else ""))
            code = max(code, 1 if r.status in ("fail", "error") else 0)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
