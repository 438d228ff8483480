"""The expression language of formulas and signal definitions: tokenizer, parser (an AST of
:class:`_Node`), the formula/value type check, the canonical rendering (with constants'
values: a spec's threshold text), constant window expressions and syntax messages."""

from __future__ import annotations

import math
import re
from typing import cast

from .units import _CMP, _FLIP, _KEYWORDS, BUILTIN_TIMES, unit_text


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
    out: list[tuple[str, object, int]] = []
    i = 0
    while i < len(text):
        if text[i].isspace():
            i += 1
            continue
        m = _TOKEN.match(text, i)
        if not m:
            raise _SyntaxError(f"unexpected character {text[i]!r}", i)
        kind = cast(str, m.lastgroup)  # every alternative of _TOKEN is a named group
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
