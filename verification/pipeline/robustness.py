"""The robustness campaign (``jetcub robustness`` and a section of ``jetcub verify``): per
imperfection axis and controller, the margin of each task (verification.search.margins), a small
random-combination campaign, and the flame-out runs; the MARGIN-<AXIS>, MARGIN-COMBINED and
FAULT-FLAMEOUT rows (status info: findings, not targets; error when a run they need raised).

Every run is a job of the executor (verification.pipeline.executor: ``--executor local|dask``),
run in rounds: (0) each controller's perfect-loop run of each task — what it meets there is what
it must keep — and the flame-outs; (1) every search's grid; (2...) the bisection steps of every
search at once; (last) the random combinations, drawn from the margins found. Identical runs are
flown once. Deterministic: the searches are, and every noise has the campaign's seed.

The plans (verification.pipeline.robustness_plan: :data:`FULL`, :data:`QUICK`) state what is
flown; the rows and the other renderings of the campaign's document are in
verification.pipeline.robustness_rows. The random combinations: ``combos`` draws, each of
``combo_axes`` distinct axes with the magnitude u × (that controller's smallest margin of the axis
over the tasks), u ~ U(0, 1) from ``numpy.random.default_rng(seed)`` (an
integer axis: the integer below), the same draws for both controllers, the noise seeded with
seed + draw; a draw passes when every task meets its figures. The question it answers: do
imperfections that each task tolerates alone still pass together?
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from verification.loops.imperfections import AXES, BY_NAME, FLAMEOUT
from verification.pipeline.robustness_plan import DEFAULT_SEED, FULL, QUICK, TASK_NAMES, RobustnessPlan
from verification.pipeline.robustness_rows import (
    _finite,
    margin_verdicts,
    margins_bundle,
    margins_table,
    write_robustness,
)
from verification.requirements.registry import Verdict, error
from verification.search.margins import (
    TASK_FIGURES,
    failing_text,
    figure_value,
    judge,
    make_job,
    replay_command,
    required_figures,
    run_margin_job,
    run_searches,
)

if TYPE_CHECKING:
    import argparse

    from verification.pipeline.executor import Executor
    from verification.search.margins import MarginJob

# --- the campaign ---------------------------------------------------------------------------------

@dataclass
class _Runs:
    """Every run of the campaign (job -> result), flown through ``executor`` (None: this process)."""

    executor: Executor | None = None
    results: dict = field(default_factory=dict)
    log: Callable[[str], None] | None = None

    def fly(self, jobs: list, label: str) -> list[dict]:
        todo = list(dict.fromkeys(j for j in jobs if j not in self.results))
        if todo:
            if self.log:
                self.log(f"robustness: {label}: {len(todo)} run(s)")

            def cost(j: MarginJob) -> float:
                return (j.duration or 20.0) / (4.0 if j.stop_on else 1.0)

            if self.executor is None:
                out = [run_margin_job(j) for j in todo]
            else:
                out = self.executor.map(run_margin_job, todo, cost=cost, label=f"robustness {label}")
            self.results.update(zip(todo, out))
        return [self.results[j] for j in jobs]


def run_robustness(plan: RobustnessPlan = FULL, seed: int = DEFAULT_SEED, executor: Executor | None = None,
                   log: Callable[[str], None] | None = None) -> dict:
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
        axis = BY_NAME[a]
        chains = {}
        for c in ctrls:
            for t in tasks:
                chains[f"{c}/{t}"] = _chain(plan, a, c, t, nominal[(c, t)], need[(c, t)], found.get((a, c, t)),
                                            searches.get((a, c, t)), job_of)
        axes[a] = {"hi": hi, "tol": None if axis.values is not None else tol,
                   "values": list(axis.values) if axis.values is not None else None, "chains": chains}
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
            ms: list[float | None] = []
            for t in plan.tasks:
                ch = axes[a]["chains"][f"{c}/{t}"]
                if ch["status"] in ("error",):
                    ms.append(None)
                elif ch["status"] == "nothing-to-keep":
                    continue
                else:
                    ms.append(ch.get("margin") or 0.0)
            known = [m for m in ms if m is not None]
            margin[(a, c)] = None if not ms or len(known) < len(ms) else min(known)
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


def guarded_margin_verdicts(plan: RobustnessPlan, seed: int, executor: Executor | None = None,
                            log: Callable[[str], None] | None = None) -> tuple[list[Verdict], dict | None]:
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


__all__ = ["guarded_margin_verdicts", "run_robustness"]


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


def loop_urdf(job: MarginJob) -> Path:
    """The robot URDF the plant of ``job``'s loop flies (its imperfection's model)."""
    from verification.loops.imperfections import loop_config

    return loop_config(dict(job.imperfection), job.seed).urdf


def write_campaign(out_dir: Path, doc: dict, verdicts: list[Verdict]) -> list[Path]:
    """``jetcub robustness``'s files: margins.json, margins.md, verdicts.json (these rows only),
    results.json (the bundle's margins section) and report.html."""
    import json

    from reports.atomic import atomic_write_text
    from verification.pipeline.verify_outputs import _git_commit, _packages, suite_version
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


def cli_robustness(args: argparse.Namespace) -> int:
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
