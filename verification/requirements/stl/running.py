"""Each evaluator alone (:func:`numpy_robustness`, :func:`rtamt_robustness`) and the running
robustness: ρ on every prefix of the run (:func:`running_robustness`), rtamt's own online
monitor (:func:`rtamt_online`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .model import Spec
from .numpy_eval import _Ctx, _flat, _nnf, _np_eval, _temporal_depth
from .rtamt_eval import _rtamt_offline, _rtamt_spec
from .signals import _EvalError, _NoSample, _Run
from .units import BOOL

if TYPE_CHECKING:
    from reports.trace import Trace


def numpy_robustness(spec: Spec, trace: Trace) -> float:
    """ρ of the plain-numpy evaluator alone (NaN if the spec cannot be measured)."""
    try:
        ctx = _Ctx(spec, _Run(trace))
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            rho = _np_eval(_flat(_nnf(spec.node)), ctx, 0, 0)[0]
        return math.nan if ctx.empty else float(rho[0].min())
    except (_EvalError, _NoSample):
        return math.nan


def rtamt_robustness(spec: Spec, trace: Trace) -> float:
    """ρ of rtamt's discrete-time offline monitor alone."""
    try:
        return _rtamt_offline(_Ctx(spec, _Run(trace)))[0]
    except (_EvalError, _NoSample):
        return math.nan


def running_robustness(spec: Spec, trace: Trace, _run: _Run | None = None) -> tuple[np.ndarray, np.ndarray]:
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


def running_robustness_all(specs: list[Spec], trace: Trace) -> tuple[np.ndarray, dict[str, np.ndarray]]:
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


def rtamt_online(spec: Spec, trace: Trace) -> tuple[np.ndarray, np.ndarray]:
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


def _series_unit(spec: Spec) -> str:
    """The unit of a spec's ρ series: the unit its non-bool signals share ("" if they differ)."""
    units = {u for u in spec.signals.values() if u != BOOL}
    return units.pop() if len(units) == 1 else ""


def robustness_channels(specs: list[Spec], trace: Trace) -> dict[str, tuple[dict, np.ndarray, list[dict]]]:
    """The running robustness of every spec that applies to the trace, as MCAP JSON channels for
    reports.mcap_writer.write_mcap's ``extra``: {"/robustness/<spec id>": (JSON schema, t [s],
    messages)}; a message is {rho: ρ on the samples up to t (null where ±inf or not measured),
    rho_inf: "+inf" / "-inf" / null} (write_mcap adds t)."""
    from .results import _inf_text

    try:
        run = _Run(trace)
    except _EvalError:
        return {}
    out = {}
    for spec in specs:
        if not spec.applies_to(trace.meta.get("scenario")):
            continue
        t, rho = running_robustness(spec, trace, run)
        unit = _series_unit(spec)
        schema = {"title": "jetcub.Robustness", "type": "object",
                  "description": f"running STL robustness of {spec.id} ({spec.title}): {spec.threshold}",
                  "properties": {
                      "t": {"type": "number", "description": "simulation time [s] of this control step"},
                      "rho": {"type": ["number", "null"],
                              "description": f"robustness of the spec on the samples up to t [{unit or 'mixed'}] "
                                             "(> 0 holds so far, < 0 violated; null: infinite, see rho_inf, or not "
                                             "measured)"},
                      "rho_inf": {"type": ["string", "null"], "enum": ["+inf", "-inf", None],
                                  "description": "+inf: nothing constrains it yet, -inf: a Boolean or non-finite "
                                                 "violation; null: rho is finite or not measured"}},
                  "required": ["t", "rho", "rho_inf"]}
        msgs = [{"rho": float(x) if math.isfinite(x) else None, "rho_inf": _inf_text(float(x))} for x in rho]
        out[f"/robustness/{spec.id}"] = (schema, t, msgs)
    return out
