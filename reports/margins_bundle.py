"""The ``margins`` section of results.json (the robustness margins, verification.pipeline.robustness):
typed records, parsing with errors that name the field, the value and what was expected, and the
JSON form. :mod:`reports.bundle` hooks it into the bundle.

``margins`` (every list may be empty)::

    {"quick": bool, "seed": int | null, "plan": str,          # what was flown, in words
     "controllers": [str], "tasks": [str],
     "axes": [{"name": str, "rid": "MARGIN-...", "title": str, "symbol": str, "unit": str,
               "hi": number,                                 # the bracket [0, hi]
               "tol": number | null,                         # the bisection tolerance (null: an integer axis)
               "values": [number] | null,                    # an integer axis's values (every one flown)
               "chains": [{"controller": str, "task": str,
                           "status": "margin" | "holds" | "fails-at-zero" | "non-monotone" | "nothing-to-keep"
                                     | "error",
                           "margin": number | null,          # largest magnitude seen to pass below the first failure
                           "first_fail": number | null,      # smallest magnitude seen to fail
                           "failing": str, "replay": str,    # what failed at first_fail, the command that replays it
                           "need": [str], "missed": [str],   # figures judged / already missed on the perfect loop
                           "samples": [{"x": number, "passed": bool | null, "ratio": number | null}]}]}],
                                                             # ratio: worst measured/bound of the judged figures
     "combined": {"n": int, "axes_per_combo": int, "passed": {controller: int},
                  "rows": [{"controller": str, "magnitudes": {axis: number}, "passed": bool | null,
                            "failing": str}]} | null,
     "faults": [{"controller": str, "jet": str, "t_fault": number, "task": str, "bounded": bool | null,
                 "bounded_until": number | null, "first_requirement": str | null, "first_figure": str | null,
                 "first_t": number | null, "first_task_figure": str | null, "first_task_t": number | null,
                 "replay": str, "error": str}]}

Units: an axis's magnitudes (hi, tol, values, margin, first_fail, x) in its ``unit``; times [s].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .validation import _Checker

CHAIN_STATUSES = ("margin", "holds", "fails-at-zero", "non-monotone", "nothing-to-keep", "error")


@dataclass(frozen=True)
class MarginSample:
    """One magnitude flown: ``x`` (axis unit), ``passed`` (None: the run raised), ``ratio`` (worst
    measured/bound over the judged figures; None when not measured)."""

    x: float
    passed: bool | None
    ratio: float | None


@dataclass(frozen=True)
class MarginChain:
    """One controller's margin on one task (see the module docstring)."""

    controller: str
    task: str
    status: str
    margin: float | None
    first_fail: float | None
    failing: str
    replay: str
    need: tuple[str, ...]
    missed: tuple[str, ...]
    samples: tuple[MarginSample, ...]


@dataclass(frozen=True)
class MarginAxis:
    """One imperfection axis: its bracket [0, hi], tolerance or values, and its chains."""

    name: str
    rid: str
    title: str
    symbol: str
    unit: str
    hi: float
    tol: float | None
    values: tuple[float, ...] | None
    chains: tuple[MarginChain, ...]


@dataclass(frozen=True)
class Margins:
    """The ``margins`` section: axes, the random combinations (a dict as in the module docstring,
    or None) and the flame-outs (dicts)."""

    quick: bool
    seed: int | None
    plan: str
    controllers: tuple[str, ...]
    tasks: tuple[str, ...]
    axes: tuple[MarginAxis, ...]
    combined: Mapping[str, Any] | None = None
    faults: tuple[Mapping[str, Any], ...] = field(default_factory=tuple)


def _strings(c: _Checker, v: Any, path: str) -> tuple[str, ...] | None:
    if not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v):
        c.bad(path, v, "a list of strings")
        return None
    return tuple(v)


def _chain(c: _Checker, d: Any, path: str, hi: float | None) -> MarginChain | None:
    d = c.obj(d, path)
    if d is None:
        return None
    n0 = len(c.problems)
    c.unknown_keys(d, {"controller", "task", "status", "margin", "first_fail", "failing", "replay", "need", "missed",
                       "samples"}, path)
    ctrl = c.string(c.key(d, "controller", path), f"{path}.controller", nonempty=True)
    task = c.string(c.key(d, "task", path), f"{path}.task", nonempty=True)
    status = c.key(d, "status", path)
    if status is not None and status not in CHAIN_STATUSES:
        c.bad(f"{path}.status", status, "one of " + ", ".join(CHAIN_STATUSES))
    margin = c.number(d.get("margin"), f"{path}.margin", allow_none=True, minimum=0.0)
    first = c.number(d.get("first_fail"), f"{path}.first_fail", allow_none=True, minimum=0.0)
    if status in ("margin", "non-monotone") and (margin is None or first is None):
        c.bad(f"{path}.margin", margin, f"a margin and a first_fail for status {status!r}")
    if margin is not None and first is not None and not margin < first:
        c.bad(f"{path}.first_fail", first, f"a magnitude above the margin {margin!r}")
    failing = c.string(d.get("failing", ""), f"{path}.failing")
    replay = c.string(d.get("replay", ""), f"{path}.replay")
    need = _strings(c, d.get("need", []), f"{path}.need")
    missed = _strings(c, d.get("missed", []), f"{path}.missed")
    samples = []
    raw = d.get("samples", [])
    if not isinstance(raw, (list, tuple)):
        c.bad(f"{path}.samples", raw, "a list of {x, passed, ratio}")
        raw = []
    for i, s in enumerate(raw):
        sp = f"{path}.samples[{i}]"
        s = c.obj(s, sp)
        if s is None:
            continue
        c.unknown_keys(s, {"x", "passed", "ratio"}, sp)
        x = c.number(c.key(s, "x", sp), f"{sp}.x", minimum=0.0)
        ok = s.get("passed")
        if ok is not None and not isinstance(ok, bool):
            c.bad(f"{sp}.passed", ok, "true, false or null (the run raised)")
        ratio = c.number(s.get("ratio"), f"{sp}.ratio", allow_none=True)
        if x is not None:
            samples.append(MarginSample(x, ok if isinstance(ok, bool) else None, ratio))
    xs = [s.x for s in samples]
    if xs != sorted(xs) or len(set(xs)) != len(xs):
        c.bad(f"{path}.samples", xs, "strictly increasing magnitudes x")
    if hi is not None and xs and max(xs) > hi * (1 + 1e-12):
        c.bad(f"{path}.samples", max(xs), f"magnitudes within the bracket [0, {hi!r}]")
    if len(c.problems) != n0:
        return None
    assert ctrl is not None and task is not None and need is not None and missed is not None  # no problem: all read
    return MarginChain(ctrl, task, status, margin, first, failing or "", replay or "", need, missed, tuple(samples))


def _axis(c: _Checker, a: Any, ap: str, ctrls: tuple[str, ...] | None,
          tasks: tuple[str, ...] | None) -> MarginAxis | None:
    """One entry of ``axes`` (its chains checked against the section's controllers and tasks)."""
    a = c.obj(a, ap)
    if a is None:
        return None
    m0 = len(c.problems)
    c.unknown_keys(a, {"name", "rid", "title", "symbol", "unit", "hi", "tol", "values", "chains"}, ap)
    name = c.string(c.key(a, "name", ap), f"{ap}.name", nonempty=True)
    rid = c.string(c.key(a, "rid", ap), f"{ap}.rid", nonempty=True)
    title = c.string(a.get("title", ""), f"{ap}.title")
    symbol = c.string(a.get("symbol", ""), f"{ap}.symbol")
    unit = c.string(a.get("unit", ""), f"{ap}.unit")
    hi = c.number(c.key(a, "hi", ap), f"{ap}.hi", minimum=0.0)
    tol = c.number(a.get("tol"), f"{ap}.tol", allow_none=True, minimum=0.0)
    values = None
    if a.get("values") is not None:
        v = c.array(a["values"], f"{ap}.values", 1)
        values = tuple(float(x) for x in v) if v is not None else None
    if tol is None and values is None:
        c.bad(f"{ap}.tol", None, "a tolerance, or the values of an integer axis")
    chains = []
    craw = a.get("chains", [])
    if not isinstance(craw, (list, tuple)):
        c.bad(f"{ap}.chains", craw, "a list of chain objects")
        craw = []
    for j, ch in enumerate(craw):
        parsed = _chain(c, ch, f"{ap}.chains[{j}]", hi)
        if parsed is not None:
            if ctrls is not None and parsed.controller not in ctrls:
                c.bad(f"{ap}.chains[{j}].controller", parsed.controller, f"one of the controllers {list(ctrls)}")
            if tasks is not None and parsed.task not in tasks:
                c.bad(f"{ap}.chains[{j}].task", parsed.task, f"one of the tasks {list(tasks)}")
            chains.append(parsed)
    if len(c.problems) != m0:
        return None
    assert name is not None and rid is not None and hi is not None  # no problem: every field was read
    return MarginAxis(name, rid, title or "", symbol or "", unit or "", hi, tol, values, tuple(chains))


def _check_combined(c: _Checker, combined: Any, cp: str) -> None:
    """Check the ``combined`` section (kept as the dict it is)."""
    cm = c.obj(combined, cp)
    if cm is None:
        return
    c.unknown_keys(cm, {"n", "axes_per_combo", "passed", "rows"}, cp)
    c.integer(c.key(cm, "n", cp), f"{cp}.n", minimum=0)
    c.integer(c.key(cm, "axes_per_combo", cp), f"{cp}.axes_per_combo", minimum=1)
    passed = c.obj(c.key(cm, "passed", cp), f"{cp}.passed") or {}
    for k, v in passed.items():
        c.integer(v, f"{cp}.passed[{k!r}]", minimum=0)
    rows = cm.get("rows", [])
    if not isinstance(rows, (list, tuple)):
        c.bad(f"{cp}.rows", rows, "a list of combination rows")
        return
    for i, r in enumerate(rows):
        rp = f"{cp}.rows[{i}]"
        r = c.obj(r, rp)
        if r is None:
            continue
        c.unknown_keys(r, {"controller", "magnitudes", "passed", "failing"}, rp)
        mags = c.obj(r.get("magnitudes", {}), f"{rp}.magnitudes") or {}
        for k, v in mags.items():
            c.number(v, f"{rp}.magnitudes[{k!r}]", minimum=0.0)
        if r.get("passed") is not None and not isinstance(r.get("passed"), bool):
            c.bad(f"{rp}.passed", r.get("passed"), "true, false or null")


def _fault(c: _Checker, f: Any, fp: str) -> dict[str, Any] | None:
    """One entry of ``faults`` (a flame-out), as the dict it is (None: not an object)."""
    f = c.obj(f, fp)
    if f is None:
        return None
    c.unknown_keys(f, {"controller", "jet", "t_fault", "task", "bounded", "bounded_until", "first_requirement",
                       "first_figure", "first_t", "first_task_figure", "first_task_t", "replay", "error"}, fp)
    c.string(c.key(f, "controller", fp), f"{fp}.controller", nonempty=True)
    c.string(c.key(f, "jet", fp), f"{fp}.jet", nonempty=True)
    c.number(c.key(f, "t_fault", fp), f"{fp}.t_fault", minimum=0.0)
    for k in ("bounded_until", "first_t", "first_task_t"):
        c.number(f.get(k), f"{fp}.{k}", allow_none=True, minimum=0.0)
    if f.get("bounded") is not None and not isinstance(f.get("bounded"), bool):
        c.bad(f"{fp}.bounded", f.get("bounded"), "true, false or null")
    return dict(f)


def parse_margins(d: Any, c: _Checker, path: str = "results.margins") -> Margins | None:
    """Validate the ``margins`` section (problems into ``c``, each naming the field)."""
    d = c.obj(d, path)
    if d is None:
        return None
    n0 = len(c.problems)
    c.unknown_keys(d, {"quick", "seed", "plan", "controllers", "tasks", "axes", "combined", "faults"}, path)
    quick = c.key(d, "quick", path)
    if quick is not None and not isinstance(quick, bool):
        c.bad(f"{path}.quick", quick, "true or false")
    seed = c.integer(d.get("seed"), f"{path}.seed", allow_none=True)
    plan = c.string(d.get("plan", ""), f"{path}.plan")
    ctrls = _strings(c, c.key(d, "controllers", path), f"{path}.controllers")
    tasks = _strings(c, c.key(d, "tasks", path), f"{path}.tasks")
    axes = []
    raw = c.key(d, "axes", path)
    if not isinstance(raw, (list, tuple)):
        c.bad(f"{path}.axes", raw, "a list of axis objects")
        raw = []
    for i, a in enumerate(raw):
        axis = _axis(c, a, f"{path}.axes[{i}]", ctrls, tasks)
        if axis is not None:
            axes.append(axis)
    combined = d.get("combined")
    if combined is not None:
        _check_combined(c, combined, f"{path}.combined")
    faults = []
    fraw = d.get("faults", [])
    if not isinstance(fraw, (list, tuple)):
        c.bad(f"{path}.faults", fraw, "a list of flame-out objects")
        fraw = []
    for i, f in enumerate(fraw):
        fault = _fault(c, f, f"{path}.faults[{i}]")
        if fault is not None:
            faults.append(fault)
    if len(c.problems) != n0:
        return None
    return Margins(bool(quick), seed, plan or "", ctrls or (), tasks or (), tuple(axes),
                   dict(combined) if isinstance(combined, Mapping) else None, tuple(faults))


def margins_to_dict(m: Margins) -> dict:
    """The JSON form of :class:`Margins` (the inverse of :func:`parse_margins`)."""
    return {"quick": m.quick, "seed": m.seed, "plan": m.plan, "controllers": list(m.controllers),
            "tasks": list(m.tasks),
            "axes": [{"name": a.name, "rid": a.rid, "title": a.title, "symbol": a.symbol, "unit": a.unit, "hi": a.hi,
                      "tol": a.tol, "values": None if a.values is None else list(a.values),
                      "chains": [{"controller": ch.controller, "task": ch.task, "status": ch.status,
                                  "margin": ch.margin, "first_fail": ch.first_fail, "failing": ch.failing,
                                  "replay": ch.replay, "need": list(ch.need), "missed": list(ch.missed),
                                  "samples": [{"x": s.x, "passed": s.passed, "ratio": s.ratio} for s in ch.samples]}
                                 for ch in a.chains]} for a in m.axes],
            "combined": None if m.combined is None else dict(m.combined), "faults": [dict(f) for f in m.faults]}
