"""The plain-numpy evaluator: one spec on one run (:class:`_Ctx`: signals, predicates, windows,
components), the negation normal form, and ρ / the Boolean value / the witness of every node by
sliding windows."""

from __future__ import annotations

import math

import numpy as np

from .formula import _const_value
from .model import Spec
from .signals import _EvalError, _Run
from .units import BOOL, WINDOW_SLACK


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
