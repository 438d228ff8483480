"""The robustness campaign (``jetcub robustness`` and a section of ``jetcub verify``): per
imperfection axis and controller, the margin of each task (verification.search.margins), a small
random-combination campaign, and the flame-out runs; the MARGIN-<AXIS>, MARGIN-COMBINED and
FAULT-FLAMEOUT rows (status info: findings, not targets; error when a run they need raised).

Every run is a job of the executor (verification.pipeline.executor: ``--executor local|dask``),
run in rounds: (0) each controller's perfect-loop run of each task — what it meets there is what
it must keep — and the flame-outs; (1) every search's grid; (2...) the bisection steps of every
search at once; (last) the random combinations, drawn from the margins found. Identical runs are
flown once. Deterministic: the searches are, and every noise has the campaign's seed.

The plans (:data:`FULL`, :data:`QUICK`) state what is flown. The random combinations: ``combos``
draws, each of ``combo_axes`` distinct axes with the magnitude u × (that controller's smallest
margin of the axis over the tasks), u ~ U(0, 1) from ``numpy.random.default_rng(seed)`` (an
integer axis: the integer below), the same draws for both controllers, the noise seeded with
seed + draw; a draw passes when every task meets its figures. The question it answers: do
imperfections that each task tolerates alone still pass together?
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from verification.loops.imperfections import AXES, BY_NAME, FLAMEOUT
from verification.requirements.registry import Verdict, error
from verification.search.margins import (
    STABLE,
    TASK_FIGURES,
    MarginSearch,
    failing_text,
    figure_value,
    judge,
    make_job,
    replay_command,
    required_figures,
    run_margin_job,
    run_searches,
)

CONTROLLERS = ("task-based", "momentum-based")
TASKS = ("task1", "task2", "task3")
TASK_NAMES = {"task1": "Task 1", "task2": "Task 2", "task3": "Task 3"}
JETS = ("left_arm", "right_arm", "left_foot", "right_foot")
DEFAULT_SEED = 20261213


@dataclass(frozen=True)
class RobustnessPlan:
    """What a robustness campaign flies: ``axes`` (names of verification.loops.imperfections.AXES),
    ``controllers``, ``tasks``, ``duration`` [s] of every run (None: each task's full length),
    ``grid`` (intervals of each search's grid), ``quick`` (the axes' quick brackets),
    ``combos`` / ``combo_axes`` (the random combinations), the flame-outs: ``fault_jets`` at
    ``fault_t`` [s] in ``fault_task``; ``brackets``: {axis: (hi, tol)} replacing an axis's own."""

    axes: tuple[str, ...] = tuple(a.name for a in AXES)
    controllers: tuple[str, ...] = CONTROLLERS
    tasks: tuple[str, ...] = TASKS
    duration: float | None = None
    grid: int = 3
    quick: bool = False
    combos: int = 12
    combo_axes: int = 3
    fault_jets: tuple[str, ...] = JETS
    fault_t: float = 5.0
    fault_task: str = "task1"
    brackets: tuple = ()  # ((axis, (hi, tol)), ...): a dict's items, frozen

    def __post_init__(self) -> None:
        if isinstance(self.brackets, dict):
            object.__setattr__(self, "brackets", tuple(sorted(self.brackets.items())))
        bad = [a for a in self.axes if a not in BY_NAME]
        if bad:
            raise ValueError(f"RobustnessPlan: axes {bad} unknown; expected some of {', '.join(BY_NAME)}")
        bad = [c for c in self.controllers if c not in CONTROLLERS]
        if bad:
            raise ValueError(f"RobustnessPlan: controllers {bad}; expected some of {CONTROLLERS}")
        bad = [t for t in self.tasks + (self.fault_task,) if t not in TASKS]
        if bad:
            raise ValueError(f"RobustnessPlan: tasks {bad}; expected some of {TASKS}")
        if self.combo_axes < 1 or self.combos < 0:
            raise ValueError("RobustnessPlan: combos >= 0 and combo_axes >= 1 expected")

    def bracket(self, axis: str) -> tuple[float, float]:
        """(hi, tol) of ``axis`` in this plan."""
        a = BY_NAME[axis]
        if axis in dict(self.brackets):
            return tuple(float(x) for x in dict(self.brackets)[axis])
        if self.quick:
            return (a.quick_hi if a.quick_hi is not None else a.hi), (a.quick_tol if a.quick_tol is not None else a.tol)
        return a.hi, a.tol

    def search(self, axis: str) -> MarginSearch:
        a = BY_NAME[axis]
        hi, tol = self.bracket(axis)
        return MarginSearch(hi, tol, self.grid, a.values)

    def describe(self) -> str:
        length = "full length" if self.duration is None else f"the first {self.duration:g} s"
        return (f"{len(self.axes)} axes × {len(self.controllers)} controllers × {len(self.tasks)} tasks "
                f"({', '.join(self.tasks)}, {length}); grid of {self.grid} interval(s) then bisection; "
                f"{self.combos} random combinations of {self.combo_axes} axes; flame-out of "
                f"{', '.join(self.fault_jets) or 'no jet'} at t = {self.fault_t:g} s in {self.fault_task}")


#: ``jetcub robustness``: every axis, both controllers, Tasks 1-3 full length
FULL = RobustnessPlan()
#: the section of ``jetcub verify --quick`` (and ``jetcub robustness --quick``): three axes, Task 1's
#: first 5 s, the quick brackets (no grid: the bracket's ends, then the bisection), one flame-out
QUICK = RobustnessPlan(axes=("jet-lag", "meas-delay", "mass"), tasks=("task1",), duration=5.0, grid=1, quick=True,
                       combos=0,
                       fault_jets=("left_arm",), fault_t=2.5)


# --- the campaign ---------------------------------------------------------------------------------

@dataclass
class _Runs:
    """Every run of the campaign (job -> result), flown through ``executor`` (None: this process)."""

    executor: object = None
    results: dict = field(default_factory=dict)
    log: object = None

    def fly(self, jobs: list, label: str) -> list[dict]:
        todo = list(dict.fromkeys(j for j in jobs if j not in self.results))
        if todo:
            if self.log:
                self.log(f"robustness: {label}: {len(todo)} run(s)")

            def cost(j):
                return (j.duration or 20.0) / (4.0 if j.stop_on else 1.0)

            if self.executor is None:
                out = [run_margin_job(j) for j in todo]
            else:
                out = self.executor.map(run_margin_job, todo, cost=cost, label=f"robustness {label}")
            self.results.update(zip(todo, out))
        return [self.results[j] for j in jobs]


def run_robustness(plan: RobustnessPlan = FULL, seed: int = DEFAULT_SEED, executor=None, log=None) -> dict:
    """Fly ``plan`` (on ``executor``, an verification.pipeline.executor Executor, or in this process);
    the campaign's result document (JSON-able; :func:`margin_verdicts` makes the rows of it)."""
    t0 = time.perf_counter()
    runs = _Runs(executor, log=log)
    ctrls, tasks = plan.controllers, plan.tasks
    nominal_jobs = {(c, t): make_job(t, c, {}, plan.duration, seed, "nominal", f"{c}/{t}")
                    for c in ctrls for t in tasks}
    fault_jobs = {(c, j): make_job(plan.fault_task, c, {FLAMEOUT: (j, plan.fault_t)}, plan.duration, seed, "fault",
                                   f"{c}/{j}") for c in ctrls for j in plan.fault_jets}
    first = runs.fly(list(nominal_jobs.values()) + list(fault_jobs.values()), "perfect loop and flame-outs")
    nominal = dict(zip(nominal_jobs, first[:len(nominal_jobs)]))
    need = {}
    for key, res in nominal.items():
        need[key] = ((), ()) if "error" in res else required_figures(res)
    # the searches: one per (axis, controller, task) whose perfect-loop run has something to keep
    searches = {(a, c, t): plan.search(a) for a in plan.axes for c in ctrls for t in tasks
                if "error" not in nominal[(c, t)] and need[(c, t)][0]}

    def job_of(a, c, t, x):
        return make_job(t, c, {a: x}, plan.duration, seed, "margin", f"{a}/{c}/{t}", stop_on=need[(c, t)][0])

    def evaluate(ask):
        jobs = [None if x == 0 else job_of(a, c, t, x) for (a, c, t), x in ask]
        flown = runs.fly([j for j in jobs if j is not None], "margin searches")
        it = iter(flown)
        out = []
        for ((_a, c, t), _x), j in zip(ask, jobs):
            res = nominal[(c, t)] if j is None else next(it)
            ok, info = judge(res, need[(c, t)][0])
            info = dict(info, figures={f["id"]: f["measured"] for f in res.get("figures", [])
                                       if f["id"] in TASK_FIGURES[t]})
            out.append((ok, info))
        return out

    found = run_searches(searches, evaluate)
    axes = {}
    for a in plan.axes:
        hi, tol = plan.bracket(a)
        chains = {}
        for c in ctrls:
            for t in tasks:
                chains[f"{c}/{t}"] = _chain(plan, a, c, t, nominal[(c, t)], need[(c, t)], found.get((a, c, t)),
                                            searches.get((a, c, t)), job_of)
        axes[a] = {"hi": hi, "tol": None if BY_NAME[a].values is not None else tol,
                   "values": list(BY_NAME[a].values) if BY_NAME[a].values is not None else None, "chains": chains}
    combined = _combinations(plan, seed, axes, need, nominal, runs) if plan.combos else None
    faults = [_fault(plan, c, j, fault_jobs[(c, j)], runs.results[fault_jobs[(c, j)]], nominal[(c, plan.fault_task)]
                     if (c, plan.fault_task) in nominal else None) for c in ctrls for j in plan.fault_jets]
    return {"format": "jetcub-robustness/1", "plan": _plan_dict(plan), "seed": seed,
            "wall_s": time.perf_counter() - t0, "runs": len(runs.results),
            "cpu_s": sum(r.get("cpu_s") or 0.0 for r in runs.results.values()),
            "nominal": {f"{c}/{t}": {"need": list(need[(c, t)][0]), "missed": list(need[(c, t)][1]),
                                     "error": nominal[(c, t)].get("error"),
                                     "figures": {f["id"]: f["measured"] for f in nominal[(c, t)].get("figures", [])
                                                 if f["id"] in TASK_FIGURES[t]}}
                        for c in ctrls for t in tasks},
            "axes": axes, "combined": combined, "faults": faults}


def _plan_dict(plan: RobustnessPlan) -> dict:
    d = asdict(plan)
    d["describe"] = plan.describe()
    return d


def _chain(plan, a, c, t, nominal, need, result, search, job_of) -> dict:
    """One (axis, controller, task) margin, JSON-able: status, margin, first failure, what failed
    just past the margin and its replay command, every magnitude seen."""
    out = {"controller": c, "task": t, "need": list(need[0]), "missed": list(need[1])}
    if "error" in nominal:
        return dict(out, status="error", error=f"the perfect-loop run raised: {nominal['error']}", samples=[])
    if result is None:
        return dict(out, status="nothing-to-keep", samples=[],
                    error=f"the perfect loop meets none of {sorted(TASK_FIGURES[t])} and is not stable")
    infos = {x: info for x, (ok, info) in search.seen.items()}
    samples = [{"x": x, "passed": ok, "ratio": (infos[x] or {}).get("ratio"),
                "failing": failing_text(infos[x] or {}) if ok is not True else "",
                "stopped_at": (infos[x] or {}).get("stopped_at")} for x, ok in result["samples"]]
    out.update(status=result["status"], margin=result["margin"], first_fail=result["first_fail"],
               width=result["width"], passes_above=result["passes_above"], samples=samples)
    if result["status"] == "error":
        err = result["error"] or {}
        info = err.get("info") or {}
        out["error"] = (f"the run at {BY_NAME[a].fmt(err['magnitude'])} raised: {info.get('error', info)}"
                        if err.get("magnitude") is not None else str(info))
        out["replay"] = info.get("replay") if isinstance(info, dict) else None
    if result["first_fail"] is not None:
        info = infos[result["first_fail"]] or {}
        out["failing"] = failing_text(info)
        out["replay"] = replay_command(replace(job_of(a, c, t, result["first_fail"]), stop_on=()))
    return out


def _combinations(plan, seed, axes, need, nominal, runs) -> dict:
    """The random-combination campaign (module docstring)."""
    rng = np.random.default_rng(seed)
    names = list(plan.axes)
    k = min(plan.combo_axes, len(names))
    draws = []
    for _ in range(plan.combos):
        chosen = sorted(rng.choice(len(names), size=k, replace=False).tolist())
        draws.append({names[i]: float(rng.uniform()) for i in chosen})
    margin = {}  # (axis, controller) -> the smallest margin over the tasks (None: none)
    for a in names:
        for c in plan.controllers:
            ms = []
            for t in plan.tasks:
                ch = axes[a]["chains"][f"{c}/{t}"]
                if ch["status"] in ("error",):
                    ms.append(None)
                elif ch["status"] == "nothing-to-keep":
                    continue
                else:
                    ms.append(ch.get("margin") or 0.0)
            margin[(a, c)] = None if not ms or any(m is None for m in ms) else min(ms)
    rows, jobs = [], []
    for i, u in enumerate(draws):
        for c in plan.controllers:
            mags = {}
            for a, ui in u.items():
                m = margin[(a, c)]
                if m is None:
                    continue
                vals = BY_NAME[a].values
                mags[a] = float(min(int(m), math.floor(ui * (int(m) + 1)))) if vals is not None else ui * m
            js = [make_job(t, c, mags, plan.duration, seed + 1 + i, "combined", f"{i}/{c}/{t}",
                           stop_on=need[(c, t)][0]) for t in plan.tasks if need[(c, t)][0]]
            rows.append({"draw": i, "controller": c, "magnitudes": mags, "u": u, "jobs": js})
            jobs += js
    flown = dict(zip(jobs, runs.fly(jobs, "random combinations")))
    passed = {c: 0 for c in plan.controllers}
    out_rows = []
    for r in rows:
        verdicts = []
        for j in r["jobs"]:
            ok, info = judge(flown[j], need[(r["controller"], j.scenario)][0])
            verdicts.append((j, ok, info))
        ok = None if any(v is None for _, v, _ in verdicts) else all(v for _, v, _ in verdicts)
        if ok:
            passed[r["controller"]] += 1
        bad = [(j, info) for j, v, info in verdicts if v is not True]
        out_rows.append({"draw": r["draw"], "controller": r["controller"], "magnitudes": r["magnitudes"],
                         "u": r["u"], "passed": ok,
                         "failing": "; ".join(f"{TASK_NAMES[j.scenario]}: {failing_text(info)}" for j, info in bad),
                         "replay": replay_command(replace(bad[0][0], stop_on=())) if bad else None})
    return {"n": plan.combos, "axes_per_combo": k, "passed": passed, "rows": out_rows,
            "margins_used": {f"{a}/{c}": m for (a, c), m in margin.items()}}


def _fault(plan, c, jet, job, res, nominal) -> dict:
    """A flame-out finding: bounded or not, for how long after the fault, the first requirement
    to fail (and the first of the task's own figures), and whether it failed on the perfect loop too."""
    out = {"controller": c, "jet": jet, "t_fault": plan.fault_t, "task": plan.fault_task,
           "replay": replay_command(job)}
    if "error" in res:
        return dict(out, error=res["error"])
    nominal_fail = {f["id"] for f in (nominal or {}).get("figures", []) if f["status"] == "fail"}
    fails = sorted((f["first_t"], f["id"], f) for f in res["figures"]
                   if f["status"] == "fail" and f["first_t"] is not None and f["id"] not in nominal_fail)
    task_fails = [x for x in fails if x[1] in TASK_FIGURES[plan.fault_task]]
    end = res["simulated_s"]
    bounded_until = res["bounded_until"]
    # outside the bounds before the fault (the momentum-based baseline does not track Task 1's
    # spinning attitude: its rotation error passes 90° on the perfect loop too): not judgeable
    before = bounded_until is not None and bounded_until < plan.fault_t
    out.update(bounded=None if before else bounded_until is None, bounded_until=bounded_until,
               bounded_for_s=None if before else
               (bounded_until - plan.fault_t) if bounded_until is not None else end - plan.fault_t,
               simulated_s=end, diverged=res["diverged"] is not None)
    if fails:
        t_first, fid, f = fails[0]
        out.update(first_figure=fid, first_requirement=f["requirement"], first_t=t_first,
                   first_text=(f"{fid} {figure_value(f['measured'], f['unit'])} "
                               f"vs {figure_value(f['bound'], f['unit'])}"))
    if task_fails:
        t_first, fid, f = task_fails[0]
        out.update(first_task_figure=fid, first_task_requirement=f["requirement"], first_task_t=t_first)
    out["already_failing"] = sorted(nominal_fail)
    return out


# --- the rows -------------------------------------------------------------------------------------

def _chain_text(ax, ch: dict) -> str:
    s = ch["status"]
    if s == "margin" and ch["margin"] == 0:
        return f"fails already at {ax.fmt(ch['first_fail'])} (margin below the tolerance)"
    if s == "margin":
        return f"up to {ax.fmt(ch['margin'])}"
    if s == "holds":
        return f"≥ {ax.fmt(ch['margin'])} (holds over the bracket)"
    if s == "fails-at-zero":
        return f"fails at the first magnitude tried, {ax.fmt(ch['first_fail'])}"
    if s == "non-monotone":
        again = ", ".join(ax.fmt(x).split(" = ")[1] for x in ch["passes_above"])
        return f"first fails at {ax.fmt(ch['first_fail'])} (passes up to {ax.fmt(ch['margin']).split(' = ')[1]}) " \
               f"but passes again at {again}: NOT MONOTONE"
    if s == "nothing-to-keep":
        return "nothing to keep (fails its figures without imperfection)"
    return "error"


def _judged_on(c: str, t: str, ch: dict) -> str:
    if not ch.get("missed") and STABLE in ch.get("need", []):
        return ""
    kept = [x for x in ch.get("need", []) if x != STABLE]
    lost = list(ch.get("missed", [])) + ([] if STABLE in ch.get("need", []) else ["stability"])
    return f"{c} {TASK_NAMES[t]} judged on {', '.join(kept) or 'nothing'} only: it misses {', '.join(lost)} " \
           "without imperfection"


def axis_verdict(axis: str, doc: dict) -> Verdict:
    """The MARGIN-<AXIS> row of one axis of a campaign document."""
    ax = BY_NAME[axis]
    d = doc["axes"][axis]
    chains = d["chains"]
    parts, notes, errs, values = [], [], [], []
    for c in doc["plan"]["controllers"]:
        items = []
        for t in doc["plan"]["tasks"]:
            ch = chains[f"{c}/{t}"]
            items.append(f"{TASK_NAMES[t]} {_chain_text(ax, ch)}")
            if ch["status"] == "error":
                errs.append(f"{c} {TASK_NAMES[t]}: {ch.get('error')}")
            elif ch.get("margin") is not None:
                values.append(ch["margin"])
            elif ch["status"] == "fails-at-zero":
                values.append(0.0)
            jo = _judged_on(c, t, ch)
            if jo and jo not in notes:
                notes.append(jo)
        parts.append(f"{c}: " + "; ".join(items))
    bracket = f"bracket {ax.symbol} ∈ [0, {d['hi']:g}] {ax.unit}".rstrip() + (
        f", tolerance {d['tol']:g} {ax.unit}".rstrip() if d["tol"] is not None else ", every value flown")
    text = " | ".join(parts) + f" ({bracket})"
    # the failing figure just past the tightest margin, and its replay command
    tight = [ch for ch in chains.values() if ch.get("first_fail") is not None]
    if tight:
        ch = min(tight, key=lambda x: (x["first_fail"], x["controller"], x["task"]))
        text += (f". Just past the tightest margin ({ch['controller']}, {TASK_NAMES[ch['task']]}, "
                 f"{ax.fmt(ch['first_fail'])}): {ch.get('failing') or 'failed'} — replay: {ch.get('replay')}")
    if notes:
        text += ". " + "; ".join(notes)
    details = {"axis": axis, "title": ax.title, "unit": ax.unit, "symbol": ax.symbol, **d,
               "plan": doc["plan"]["describe"]}
    if errs:
        return Verdict(ax.rid, "error", "not measured: " + "; ".join(errs) + " | " + text, None, details=details,
                       reason="; ".join(errs))
    return Verdict(ax.rid, "info", text, min(values) if values else None, details=details)


def combined_verdict(doc: dict) -> Verdict:
    rid = "MARGIN-COMBINED"
    cm = doc.get("combined")
    if not cm:
        return Verdict(rid, "n/a", "not measured: this plan flies no random combination", reason="no combination "
                       "planned (jetcub robustness flies them)")
    rows = cm["rows"]
    errs = [r for r in rows if r["passed"] is None]
    per = []
    for c in doc["plan"]["controllers"]:
        mine = [r for r in rows if r["controller"] == c]
        per.append(f"{c} {cm['passed'][c]}/{len(mine)}")
    fails = [r for r in rows if r["passed"] is False]
    text = (f"random combinations of {cm['axes_per_combo']} axes, each magnitude within that axis's own smallest "
            f"margin (u × margin, u ~ U(0, 1), seed {doc['seed']}), meeting every task's figures: " + ", ".join(per))
    if fails:
        r = fails[0]
        mags = ", ".join(f"{BY_NAME[a].fmt(x)}" for a, x in r["magnitudes"].items())
        text += f"; e.g. {r['controller']} fails with {mags}: {r['failing']} — replay: {r['replay']}"
    value = cm["passed"].get("task-based", 0) / max(1, sum(r["controller"] == "task-based" for r in rows))
    if errs:
        why = f"{len(errs)} combination(s) could not be judged (a run raised)"
        return Verdict(rid, "error", f"not measured: {why} | {text}", None, details=cm, reason=why)
    return Verdict(rid, "info", text, value, details=cm)


def fault_verdict(doc: dict) -> Verdict:
    rid = "FAULT-FLAMEOUT"
    fs = doc.get("faults") or []
    if not fs:
        return Verdict(rid, "n/a", "not measured: this plan flies no flame-out", reason="no flame-out planned")
    errs = [f for f in fs if f.get("error")]
    parts = []
    for c in doc["plan"]["controllers"]:
        items = []
        for f in (x for x in fs if x["controller"] == c and not x.get("error")):
            b = (f"not judged: outside the bounds already at t = {f['bounded_until']:.2f} s, before the fault"
                 if f["bounded"] is None else
                 f"bounded to the end ({f['bounded_for_s']:.1f} s after the fault)" if f["bounded"] else
                 f"bounded for {f['bounded_for_s']:.2f} s (leaves the bounds at t = {f['bounded_until']:.2f} s)")
            first = (f"first to fail {f['first_requirement']} ({f['first_figure']} at t = {f['first_t']:.2f} s)"
                     if f.get("first_figure") else "no requirement fails")
            task = (f", first task figure {f['first_task_figure']} at t = {f['first_task_t']:.2f} s"
                    if f.get("first_task_figure") and f.get("first_task_figure") != f.get("first_figure") else "")
            items.append(f"{f['jet']}: {b}; {first}{task}")
        parts.append(f"{c}: " + "; ".join(items))
    f0 = fs[0]
    text = (f"flame-out (T_max -> 0 N, the controller not told) at t = {f0['t_fault']:g} s in {TASK_NAMES[f0['task']]}"
            f" — " + " | ".join(parts) + "; bounded = rotation error < 90° and CoM error < 1 m")
    details = {"faults": fs}
    if errs:
        why = "; ".join(f"{f['controller']} {f['jet']}: {f['error']}" for f in errs)
        return Verdict(rid, "error", f"not measured: {why} | {text}", None, details=details, reason=why)
    bounded = [f for f in fs if f["bounded"]]
    return Verdict(rid, "info", text, float(len(bounded)), details=details)


def margin_verdicts(doc: dict) -> list[Verdict]:
    """The rows of a campaign document: one MARGIN-<AXIS> per axis (n/a for the axes the plan does
    not fly), MARGIN-COMBINED, FAULT-FLAMEOUT."""
    out = []
    for ax in AXES:
        if ax.name in doc["axes"]:
            out.append(axis_verdict(ax.name, doc))
        else:
            out.append(Verdict(ax.rid, "n/a", "not measured in this plan", reason=f"not flown by this plan "
                               f"({doc['plan']['describe']}); `jetcub robustness` flies every axis"))
    return out + [combined_verdict(doc), fault_verdict(doc)]


def guarded_margin_verdicts(plan: RobustnessPlan, seed: int, executor=None,
                            log=None) -> tuple[list[Verdict], dict | None]:
    """Run the campaign and make its rows; a campaign that raised makes every row an error."""
    import traceback

    from verification.requirements.registry import BY_ID

    rids = [a.rid for a in AXES] + ["MARGIN-COMBINED", "FAULT-FLAMEOUT"]
    try:
        doc = run_robustness(plan, seed, executor, log)
    except Exception as exc:  # noqa: BLE001 - the rows carry it
        tb = traceback.format_exc()
        return [error(r, f"the robustness campaign raised {type(exc).__name__}: {exc}", {"traceback": tb})
                for r in rids if r in BY_ID], None
    try:
        return margin_verdicts(doc), doc
    except Exception as exc:  # noqa: BLE001
        tb = traceback.format_exc()
        return [error(r, f"the margin rows raised {type(exc).__name__}: {exc}", {"traceback": tb})
                for r in rids if r in BY_ID], doc


# --- the results bundle's margins section ----------------------------------------------------------

def margins_bundle(doc: dict) -> dict:
    """The ``margins`` section of results.json (reports.bundle): per axis the chains' margins and
    samples (magnitude, passed, worst figure/bound ratio), the combinations, the flame-outs."""
    axes = []
    for name, d in doc["axes"].items():
        ax = BY_NAME[name]
        chains = []
        for ch in d["chains"].values():
            chains.append({"controller": ch["controller"], "task": ch["task"], "status": ch["status"],
                           "margin": ch.get("margin"), "first_fail": ch.get("first_fail"),
                           "failing": ch.get("failing") or ch.get("error") or "", "replay": ch.get("replay") or "",
                           "need": ch["need"], "missed": ch["missed"],
                           "samples": [{"x": s["x"], "passed": s["passed"], "ratio": s["ratio"]}
                                       for s in ch["samples"]]})
        axes.append({"name": name, "rid": ax.rid, "title": ax.title, "symbol": ax.symbol, "unit": ax.unit,
                     "hi": d["hi"], "tol": d["tol"], "values": d["values"], "chains": chains})
    out = {"quick": bool(doc["plan"]["quick"]), "seed": doc["seed"], "plan": doc["plan"]["describe"],
           "controllers": list(doc["plan"]["controllers"]), "tasks": list(doc["plan"]["tasks"]), "axes": axes}
    cm = doc.get("combined")
    if cm:
        out["combined"] = {"n": cm["n"], "axes_per_combo": cm["axes_per_combo"], "passed": cm["passed"],
                           "rows": [{"controller": r["controller"], "magnitudes": r["magnitudes"],
                                     "passed": r["passed"], "failing": r["failing"]} for r in cm["rows"]]}
    out["faults"] = [{k: f.get(k) for k in ("controller", "jet", "t_fault", "task", "bounded", "bounded_until",
                                            "first_requirement", "first_figure", "first_t", "first_task_figure",
                                            "first_task_t", "replay")} | {"error": f.get("error") or ""}
                     for f in doc.get("faults") or []]
    return out


def write_robustness(out_dir: Path, doc: dict, verdicts: list[Verdict]) -> list[Path]:
    """DIR/margins.json (the campaign document) and DIR/margins.md (the rows as a table), atomically."""
    import json

    from reports.atomic import atomic_write_text

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    p1 = out_dir / "margins.json"
    atomic_write_text(p1, json.dumps(_finite(doc), indent=1, allow_nan=False) + "\n")
    p2 = out_dir / "margins.md"
    atomic_write_text(p2, margins_table(doc) + "\n" + "\n".join(
        f"- **{v.id}** ({v.status}): {v.measured}" for v in verdicts) + "\n")
    return [p1, p2]


def margins_table(doc: dict) -> str:
    """The margins as a Markdown table: one row per axis, one column per controller and task."""
    cols = [(c, t) for c in doc["plan"]["controllers"] for t in doc["plan"]["tasks"]]
    head = "| axis (bracket) | " + " | ".join(f"{c} {TASK_NAMES[t]}" for c, t in cols) + " |"
    lines = [head, "|" + "---|" * (len(cols) + 1)]
    for name, d in doc["axes"].items():
        ax = BY_NAME[name]
        cells = []
        for c, t in cols:
            ch = d["chains"][f"{c}/{t}"]
            # the chosen lambda is called at once, in this iteration: no late binding of ax, ch
            v = {"margin": lambda: ax.fmt(ch["margin"]).split(" = ")[1],  # noqa: B023
                 "holds": lambda: "≥ " + ax.fmt(ch["margin"]).split(" = ")[1],  # noqa: B023
                 "fails-at-zero": lambda: "< " + ax.fmt(ch["first_fail"]).split(" = ")[1],  # noqa: B023
                 "non-monotone": lambda: ax.fmt(ch["margin"]).split(" = ")[1] + " (not monotone)",  # noqa: B023
                 "nothing-to-keep": lambda: "—"}.get(ch["status"], lambda: "error")()
            cells.append(v)
        rng = f"[0, {d['hi']:g}]" if d["values"] is None else "{" + ", ".join(f"{x:g}" for x in d["values"]) + "}"
        lines.append(f"| {ax.title}, {ax.symbol} {rng} {ax.unit} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _finite(o):
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


__all__ = ["FULL", "QUICK", "RobustnessPlan", "axis_verdict", "combined_verdict", "fault_verdict",
           "guarded_margin_verdicts", "margin_verdicts", "margins_bundle", "margins_table", "run_robustness",
           "write_robustness"]


# --- jetcub robustness ----------------------------------------------------------------------------

def replay(spec: str, task: str, controller: str, duration: float | None, seed: int, out_dir: Path) -> dict:
    """``jetcub robustness --replay``: fly one imperfect run to its end (no early stop) and write
    DIR/replay.npz (the Trace), DIR/replay.mcap and DIR/replay.json (its figures); its summary."""
    import json

    from reports.atomic import atomic_write_text
    from verification.loops.imperfections import parse_spec
    from verification.search.margins import fly, summarize_run

    job = make_job(task, controller, parse_spec(spec), duration, seed, "replay", spec)
    t0 = time.perf_counter()
    trace = fly(job, record_links=True, full=True)
    res = summarize_run(trace)
    res.update(imperfection=job.spec, task=task, controller=controller, seed=seed, wall_s=time.perf_counter() - t0,
               command=replay_command(job))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    trace.meta["figures"] = res["figures"]
    trace.save(out_dir / "replay.npz")
    res["trace"] = str(out_dir / "replay.npz")
    try:
        from reports.mcap_writer import write_mcap

        res["mcap"] = str(write_mcap(trace, out_dir / "replay.mcap", urdf_path=loop_urdf(job)))
    except Exception as exc:  # noqa: BLE001 - the Trace is the evidence; say why the MCAP is missing
        res["mcap_error"] = f"{type(exc).__name__}: {exc}"
    atomic_write_text(out_dir / "replay.json", json.dumps(_finite(res), indent=1, allow_nan=False) + "\n")
    return res


def loop_urdf(job):
    from verification.loops.imperfections import loop_config

    return loop_config(dict(job.imperfection), job.seed).urdf


def write_campaign(out_dir: Path, doc: dict, verdicts: list[Verdict]) -> list[Path]:
    """``jetcub robustness``'s files: margins.json, margins.md, verdicts.json (these rows only),
    results.json (the bundle's margins section) and report.html."""
    import json

    from reports.atomic import atomic_write_text
    from verification.pipeline.verify import _git_commit, _packages, suite_version
    from verification.requirements.registry import verdicts_document

    out_dir = Path(out_dir)
    paths = write_robustness(out_dir, doc, verdicts)
    prov = {"git_commit": _git_commit(), "packages": _packages(), "fmu_sha256": {}, "seed": doc["seed"],
            "started": doc.get("started", ""), "duration_s": doc["wall_s"], "quick": doc["plan"]["quick"]}
    vdoc = verdicts_document(verdicts, prov, suite_version(), registered=False)
    atomic_write_text(out_dir / "verdicts.json", json.dumps(_finite(vdoc), indent=1, allow_nan=False) + "\n")
    atomic_write_text(out_dir / "results.json", json.dumps(_finite({"schema": "jetcub-results/1",
                                                                     "verdicts": "verdicts.json",
                                                                     "margins": margins_bundle(doc)}),
                                                           allow_nan=False) + "\n")
    paths += [out_dir / "verdicts.json", out_dir / "results.json"]
    from reports.render import render_from_dir

    paths.append(render_from_dir(out_dir))
    return paths


def cli_robustness(args) -> int:
    """``jetcub robustness`` (the parsed command line of verification.cli); its exit code: 0 the
    rows were measured (they are findings), 3 a row is an error; a replay: 0 its run meets its
    figures, 1 it does not, 3 a figure could not be measured."""
    import datetime as _dt
    import sys

    out = Path(args.out)
    if args.replay is not None:
        res = replay(args.replay, args.task, args.controller, args.duration, args.seed, out)
        statuses = [f["status"] for f in res["figures"]]
        print(f"replay {res['imperfection'] or '(no imperfection)'}: {args.task}, {args.controller}, "
              f"{res['simulated_s']:.2f} s simulated in {res['wall_s']:.1f} s; stable: {res['stable']}"
              + ("" if res["stable"] else f" ({res['stable_why']})"))
        for f in res["figures"]:
            first = f" (first failed at t = {f['first_t']:.2f} s)" if f.get("first_t") is not None else ""
            print(f"  {f['status'].upper():<5} {f['id']:<20} {figure_value(f['measured'], f['unit']):>12} "
                  f"bound {figure_value(f['bound'], f['unit'])}{first}")
        print(f"wrote {res['trace']}" + (f", {res['mcap']}" if res.get("mcap") else "") + f", {out / 'replay.json'}")
        return 3 if "error" in statuses else (1 if "fail" in statuses else 0)
    from verification.pipeline.executor import executor_from_args

    plan = QUICK if args.quick else FULL
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    progress = not args.no_progress
    log = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else None
    with executor_from_args(args, out_dir=out, progress=progress) as ex:
        doc = run_robustness(plan, args.seed, ex, log)
    doc["started"] = started
    verdicts = margin_verdicts(doc)
    paths = write_campaign(out, doc, verdicts)
    print(margins_table(doc))
    for v in verdicts:
        print(f"  {v.status.upper():<5} {v.id:<20} {v.measured}")
    print(f"{doc['runs']} runs in {doc['wall_s']:.0f} s ({doc['cpu_s']:.0f} CPU-seconds in the runs); wrote "
          + ", ".join(str(p) for p in paths))
    return 3 if any(v.status == "error" for v in verdicts) else 0
