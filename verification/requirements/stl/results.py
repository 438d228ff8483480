""":class:`SpecResult` and :func:`evaluate` (both evaluators, cross-checked; the status; where ρ
is attained; the violations), :func:`evaluate_all`, grouping by requirement and a
requirement's status."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from verification.requirements.figures import MAX_VIOLATIONS

from .formula import _render
from .model import Spec
from .numpy_eval import _Ctx, _flat, _nnf, _np_eval
from .rtamt_eval import _rtamt_offline
from .signals import _Absent, _EvalError, _NoSample, _Run
from .units import AGREEMENT_TOL

if TYPE_CHECKING:
    from reports.trace import Trace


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
                "threshold": self.threshold, "informational": self.informational,
                "robustness_inf": _inf_text(self.robustness), "seconds": self.seconds}

    @classmethod
    def from_dict(cls, d: dict) -> SpecResult:
        """The result back from :meth:`as_dict` (e.g. a worker's JSON summary): ρ = ±inf from
        ``robustness_inf``, NaN where it was not measured; the violations as written."""
        rho = d.get("robustness")
        inf = d.get("robustness_inf")
        rho = float(rho) if rho is not None else (math.inf if inf == "+inf" else -math.inf if inf == "-inf"
                                                  else math.nan)
        return cls(d["spec"], d["requirement"], d.get("scenario"), d["status"], rho, rho, d.get("unit", ""),
                   d.get("satisfied"), d.get("t_worst"), d.get("component"), d.get("reason", ""),
                   list(d.get("violations", [])), int(d.get("n_violations", 0)), d.get("threshold", ""),
                   bool(d.get("informational", False)), "", float(d.get("seconds", 0.0)))


def _inf_text(rho: float) -> str | None:
    """"+inf" / "-inf" for an infinite ρ (JSON has no infinity), else None."""
    return None if not math.isinf(rho) else ("+inf" if rho > 0 else "-inf")


def _rho_text(rho: float, unit: str) -> str:
    if math.isnan(rho):
        return "not measured"
    if math.isinf(rho):
        return "+inf (nothing constrains it)" if rho > 0 else "-inf (a Boolean or non-finite violation)"
    return f"{rho:+.6g} {unit if unit != '1' else ''}".rstrip()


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


def evaluate(spec: Spec, trace: Trace, _run: _Run | None = None) -> SpecResult:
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
    except _Absent as exc:
        res.status, res.reason = "n/a", str(exc)
        return res
    except _EvalError as exc:
        res.status, res.reason = "error", str(exc)
        return res
    except Exception as exc:  # noqa: BLE001 - never a crash of the caller: an error verdict saying what raised
        res.status, res.reason = "error", f"the evaluation raised {type(exc).__name__}: {exc}"
        return res
    finally:
        res.seconds = time.perf_counter() - t_start


def evaluate_all(specs: list[Spec], trace: Trace) -> list[SpecResult]:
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
    error if any is an error, else fail if any fails, else pass; n/a if every one is n/a (e.g.
    the controller under test does not output what they read); error if none was judged."""
    parts = [r.status for r in results if not r.informational and r.status != "n/a"]
    if not parts and any(not r.informational and r.status == "n/a" for r in results):
        return "n/a"
    if not parts or "error" in parts:
        return "error"
    return "fail" if "fail" in parts else "pass"


# --- the suite's view: a requirement's specs, its threshold text, its worst spec -------------------------

def requirement_groups(specs: list[Spec]) -> dict[str, list[Spec]]:
    """Requirement id -> its specs, in the order of the file(s)."""
    out: dict = {}
    for s in specs:
        out.setdefault(s.requirement, []).append(s)
    return out


def requirement_threshold(specs: list[Spec], requirement: str) -> str:
    """The threshold text of a requirement, rendered from its specs' formulas and constants (the
    informational ones left out): "name: formula (values); ..." — the registry's prose for every
    requirement a spec file states, so no number is typed twice. KeyError if none states it."""
    mine = [s for s in specs if s.requirement == requirement and not s.informational]
    if not mine:
        raise KeyError(f"no spec states requirement {requirement!r} (informational specs do not count)")
    if len(mine) == 1:
        return mine[0].threshold
    return "; ".join(f"{s.name}: {s.threshold}" for s in mine)


_SEVERITY = {"error": 0, "fail": 1, "pass": 2}


def _worst_key(r: SpecResult):
    rho = r.robustness
    return (_SEVERITY.get(r.status, 3), -math.inf if math.isnan(rho) else rho, r.scenario or "", r.spec)


def robustness_summary(results: list[SpecResult], task_of: Callable[[SpecResult], str] | None = None
                       ) -> dict | None:
    """The ``robustness`` field of a requirement's verdict: its worst spec across the runs —
    the worst status first (error, fail, pass), then the smallest ρ (the specs of one requirement
    may differ in unit: ρ is compared as a number, the unit given) — as {value (ρ, null if ±inf
    or not measured), unit, t (when ρ is attained, or null), spec, task, text (ρ with its unit,
    "+inf" / "-inf" spelled out, or why it was not measured)}. None when no spec was judged
    (informational and n/a results do not count). ``task_of(result)`` names the run (default:
    its scenario)."""
    judged = [r for r in results if not r.informational and r.status in _SEVERITY]
    if not judged:
        return None
    w = min(judged, key=_worst_key)
    value = w.robustness if math.isfinite(w.robustness) else None
    text = _rho_text(w.robustness, w.unit) if not math.isnan(w.robustness) else f"not measured: {w.reason}"
    return {"value": value, "unit": w.unit, "t": w.t_worst, "spec": w.spec,
            "task": task_of(w) if task_of is not None else w.scenario, "text": text}
