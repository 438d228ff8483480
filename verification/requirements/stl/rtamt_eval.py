"""The rtamt evaluator: the formula as rtamt text per component (windows in samples, constants as
numbers, guards for non-finite operands), rtamt's discrete-time offline and online monitors."""

from __future__ import annotations

import math

import numpy as np

from .numpy_eval import _Ctx
from .signals import _EvalError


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
