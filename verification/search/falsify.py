"""Closed-loop falsification: search for the initial attitude and gains that
bring the flying robot closest to breaking Lemma 1 and the rank conditions.

One case (its inputs, the loop it flies, its measures and the targets): verification.search.falsify_case;
the search of one shard (:class:`FalsifyShard`, the hypothesis and psy-taliro engines):
verification.search.falsify_search. This module plans the shards, merges their cases and worst
cases and writes the files.

Every case is a line of ``<out>/falsify_cases.jsonl`` (index, inputs, measures, the command
that replays it); the worst case of each target is flown again with every link recorded and saved
as a Trace, ``<out>/falsify_worst_<slug>.npz`` (slug: lemma1, rank, sv3, bounded, rho-<id>; the
file stem is the trace label in the report bundle). :func:`run_falsify` returns the report's
``exploration`` schema (reports.bundle_sections.Exploration). :func:`exploration_bundle` runs the
reduced-loop exploration (verification.search.explore) and this search and writes both as
``<out>/exploration.json``.

Split searches (verification.search.split): the budget ``n`` (closed-loop runs) is divided among
``shards`` independent hypothesis searches (default ceil(n / SHARD_CASES)), shard i seeded with
``split.shard_seed(seed, i)``; they run through ``map_fn`` (in this process by default, an
executor's ``mapper`` on a pool or a Dask cluster) and merge in shard order, so the cases, their
line numbers and the worst cases depend on (n, seed, shards) only, not on where they ran.

Found with 60 cases, seed 0, one search (direct loop, 48 s): Lemma 1 margin 1.2e-13 (at zero
offset: rounding; no increase anywhere else the premises hold, which is in 27 of 60 cases); min
σ_6/σ_1 = 0.0099 (26.6°), min σ_3 = 0.479 (30°); 17 of 60 runs unbounded — the robot tumbles
(overshoot up to 153°) from 26.6°–30° offsets; 6 of 60 runs have an OSQP failure (iteration
limit), one from a 1.8° tilt. A grid over 24 horizontal axes found tumbling from 15° about
(±1, −1, 0)/√2 too. tests/verification/test_closed_loop_properties.py pins both findings.

Commands (``jetcub`` is the one command line; printed into the summaries with absolute paths and
this interpreter as ``python -m verification.cli``)::

    jetcub falsify [--cases N] [--out DIR] [--seed S] [--horizon H] [--fmu F] [--shards K]
                   [--spec FILE.toml [--requirement ID ...] [--scenario hover|task1|chirp]]
                   [--executor local|dask] [--scheduler ADDRESS] [--jobs N] ...
    jetcub falsify replay DIR/falsify_cases.jsonl --line K   # one case, bit for bit
    jetcub falsify bundle --out DIR [--seed S] [--quick]      # exploration + falsification
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from reports.atomic import atomic_write_text
from verification.search.explore import python_command, read_case_line
from verification.search.falsify_case import MAX_OFFSET, evaluate_case
from verification.search.falsify_search import FalsifyShard, falsify_shard, measure, target_table
from verification.search.robustness import StlTarget, rho_value
from verification.search.split import MapFn, check_shards, serial_map, shard_seed, shard_sizes

if TYPE_CHECKING:
    from reports.trace import Trace
    from verification.search.explore import ExploreShard

#: a controller FMU file
FmuPath = str | os.PathLike[str]

#: budgets of :func:`exploration_bundle`: (reduced-loop explore examples per property, falsify examples)
QUICK_BUDGET = (8, 12)
FULL_BUDGET = (40, 60)
#: closed-loop runs per shard when the caller does not choose the split (the budget alone decides it)
SHARD_CASES = 20
#: scenarios a case can fly: those that start level at the home posture (the offset perturbs that start)
SCENARIOS = ("hover", "task1", "chirp")
#: search engines: hypothesis (every target at once) or psy-taliro's dual annealing (one cost: min ρ)
ENGINES = ("hypothesis", "psy-taliro")


# ---------------------------------------------------------------------------------------------
# The search, split into shards
# ---------------------------------------------------------------------------------------------


def _better(sense: str, value: float | None, best: float | None) -> bool:
    if value is None:
        return False
    if best is None:
        return True
    return value > best if sense == "max" else value < best


def plan_falsify(n_cases: int, seed: int | None = 0, horizon: float = 2.0, controller_fmu: FmuPath | None = None,
                 max_offset: float = MAX_OFFSET, *, shards: int | None = None, stl: StlTarget | None = None,
                 reference: str = "hover", engine: str = "hypothesis") -> list[FalsifyShard]:
    """The shards of a falsification of ``n_cases`` closed-loop runs (see the module docstring);
    raises ValueError naming a bad argument."""
    if not isinstance(n_cases, int) or isinstance(n_cases, bool) or n_cases < 1:
        raise ValueError(f"run_falsify: n_examples = {n_cases!r}; expected >= 1")
    if not 0.0 <= max_offset <= math.pi:
        raise ValueError(f"run_falsify: max_offset = {max_offset!r}; expected a value in [0, pi] rad")
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"--horizon = {horizon!r}; expected a positive number of seconds")
    if reference not in SCENARIOS:
        raise ValueError(f"--scenario {reference!r}; expected one of {', '.join(SCENARIOS)} (a level start at the home "
                         "posture)")
    if engine not in ENGINES:
        raise ValueError(f"--engine {engine!r}; expected one of {', '.join(ENGINES)}")
    if engine == "psy-taliro" and stl is None:
        raise ValueError("--engine psy-taliro minimises one cost, the STL robustness: it needs --spec")
    k = check_shards(shards, n_cases, SHARD_CASES)
    fmu = None if controller_fmu is None else str(Path(controller_fmu).resolve())
    return [FalsifyShard(i, k, shard_seed(seed, i), n, float(horizon), fmu, float(max_offset), reference, stl, engine)
            for i, n in enumerate(shard_sizes(n_cases, k))]


def run_shard(shard: FalsifyShard | ExploreShard) -> dict:
    """Run one shard of either search (a falsification or an exploration shard): the function the
    executors map."""
    if isinstance(shard, FalsifyShard):
        return falsify_shard(shard)
    from verification.search.explore import explore_shard

    return explore_shard(shard)


def fly_worst(job: tuple[dict, StlTarget | None]) -> tuple[dict, Trace]:
    """(measures, Trace with every link) of one case: ``job`` = (inputs, StlTarget or None)."""
    inputs, stl = job
    return evaluate_case(inputs, record_links=True, stl=stl)


def _replay_command(cases_path: Path, line: int) -> str:
    return python_command("-m", "verification.cli", "falsify", "replay", cases_path, "--line", line)


def _run_command(plan: list[FalsifyShard], out: Path, seed: int | None) -> str:
    s = plan[0]
    args: list[object] = ["-m", "verification.cli", "falsify", "--cases", sum(x.n_cases for x in plan), "--out", out,
            "--horizon", repr(s.horizon), "--shards", s.n_shards]
    args += ["--seed", seed] if seed is not None else ["--no-seed"]
    if s.max_offset != MAX_OFFSET:
        args += ["--max-offset", repr(math.degrees(s.max_offset))]
    if s.reference != "hover":
        args += ["--scenario", s.reference]
    if s.controller_fmu is not None:
        args += ["--fmu", s.controller_fmu]
    if s.stl is not None:
        args += ["--spec", s.stl.spec] + [a for r in s.stl.requirements for a in ("--requirement", r)]
    if s.engine != "hypothesis":
        args += ["--engine", s.engine]
    return python_command(*args)


def merge_falsify(out_dir: str | Path, plan: list[FalsifyShard], results: list[dict], seed: int | None, *,
                  map_fn: MapFn | None = None, quick: bool = False, t0: float | None = None) -> dict:
    """Merge the shards' results (in shard order; a worst case is replaced only by a strictly worse
    one), write ``falsify_cases.jsonl``, fly the worst cases again with every link (through
    ``map_fn``) and save their Traces, write ``falsify_summary.json``; return the summary."""
    map_fn = map_fn or serial_map
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cases_path = out / "falsify_cases.jsonl"
    stl = plan[0].stl
    targets = target_table(stl)
    records: list[dict[str, Any]] = []
    for shard, res in zip(plan, results):
        for r in res["records"]:
            k = len(records) + 1
            rec = dict(index=k, inputs=r["inputs"], measures=r["measures"], shard=shard.index,
                       command=_replay_command(cases_path, k))
            if stl is not None:
                rec["stl"] = {"spec": stl.spec, "requirements": list(stl.requirements)}
            records.append(rec)
    atomic_write_text(cases_path, "".join(json.dumps(r) + "\n" for r in records))
    worst: dict[str, dict[str, Any]] = {}
    for rec in records:
        for key, (_, _, sense, _, _) in targets.items():
            if _better(sense, measure(rec["measures"], key), worst.get(key, {}).get("value")):
                worst[key] = dict(value=measure(rec["measures"], key), rec=rec)
    for old in out.glob("falsify_worst_*.npz"):
        old.unlink()
    lines = sorted({w["rec"]["index"] for w in worst.values()})
    flown = dict(zip(lines, map_fn(fly_worst, [(records[i - 1]["inputs"], stl) for i in lines])))
    worst_cases, identical = [], {}
    for key, (prop, text, _, slug, _) in targets.items():
        w = worst.get(key)
        if w is None:
            continue
        rec, label = w["rec"], f"falsify_worst_{slug}"
        measures, trace = flown[rec["index"]]
        identical[label] = measures == rec["measures"]
        trace.meta["falsify_target"] = key
        trace.save(out / f"{label}.npz")
        value = w["value"] if w["value"] is None or math.isfinite(w["value"]) else None
        worst_cases.append(dict(property=prop, target=text, value=value, inputs=rec["inputs"],
                                reproduce=rec["command"], trace=label))
    engine = plan[0].engine
    profile = (f"falsify{'-quick' if quick else ''} ({engine}, {len(records)} cases in {len(plan)} search(es), "
               + ("no example database, generate+target)" if engine == "hypothesis" else "dual annealing)"))
    summary = dict(examples_run=len(records), profile=profile, seed=seed, command=_run_command(plan, out, seed),
                   observations=str(cases_path), worst_cases=worst_cases)
    ms = [r["measures"] for r in records]
    stats = dict(duration_s=None if t0 is None else time.time() - t0, horizon_s=plan[0].horizon,
                 max_offset_deg=math.degrees(plan[0].max_offset), scenario=plan[0].reference,
                 loop="direct" if plan[0].controller_fmu is None else "fmu", engine=engine,
                 shards=[dict(index=s.index, seed=s.seed, cases=s.n_cases, seconds=r.get("seconds"))
                         for s, r in zip(plan, results)],
                 violations={k: sum(m[k] is False for m in ms) for k in ("bounded", "qp_ok", "lemma1_ok", "rank_ok",
                                                                           "sv_ok")},
                 unmeasured={k: sum(m[k] is None for m in ms) for k in ("lemma1_ok",)},
                 cases_with_holding_steps=sum(m["n_hold"] > 0 for m in ms),
                 trace_files={wc["trace"]: f"{wc['trace']}.npz" for wc in worst_cases},
                 worst_replayed_identically=identical)
    if stl is not None:
        stats["stl"] = dict(stl.describe(),
                            by_requirement={r: requirement_summary(records, r) for r in stl.requirements})
    atomic_write_text(out / "falsify_summary.json", json.dumps(dict(summary, details=stats), indent=1))
    return summary


def requirement_summary(records: list[dict], req: str) -> dict:
    """Over the cases: how many violate / pass / could not measure STL requirement ``req``, and the
    lowest ρ (its case and the clause attaining it)."""
    ms = [(r["index"], r["measures"]["stl"][req]) for r in records]
    rated = [(rho_value(m), i, m) for i, m in ms if rho_value(m) is not None]
    out = dict(cases=len(ms), violated=sum(m["status"] == "fail" for _, m in ms),
               passed=sum(m["status"] == "pass" for _, m in ms),
               not_measured=sum(m["status"] == "error" for _, m in ms))
    if rated:
        _, i, m = min(rated, key=lambda x: (x[0], x[1]))
        out.update(min_rho=m["rho"], min_rho_text=m["rho_text"], min_rho_case=i, min_rho_spec=m["spec"],
                   min_rho_t=m["t_worst"], min_rho_component=m["component"])
    else:
        errs = [m["reason"] for _, m in ms if m.get("reason")]
        out.update(min_rho=None, min_rho_text="not measured", reason=errs[0] if errs else "no case")
    return out


def run_falsify(n_examples: int, out_dir: str | Path, seed: int | None = 0, horizon: float = 2.0,
                controller_fmu: FmuPath | None = None,
                quick: bool = False, max_offset: float = MAX_OFFSET, *, map_fn: MapFn | None = None,
                shards: int | None = None, stl: StlTarget | None = None, reference: str = "hover",
                engine: str = "hypothesis") -> dict:
    """Search ``n_examples`` closed-loop runs (offset axis, angle ≤ ``max_offset`` [rad], c0, c1) in
    ``shards`` independent searches run through ``map_fn`` (default: one after the other in this
    process), with ``target()`` on each target (TARGETS, or ρ of ``stl``'s requirements); write
    ``falsify_cases.jsonl``, the worst cases' Traces and ``falsify_summary.json`` (with counts)
    under ``out_dir``; return the exploration summary (reports.bundle_sections ``Exploration`` form).
    ``seed`` (None: hypothesis' own randomness) fixes the search: no example database is used, so
    a rerun with the same seed and shards gives the same cases on any executor. ``quick`` only
    names the profile (the budget is ``n_examples``)."""
    t0 = time.time()
    plan = plan_falsify(n_examples, seed, horizon, controller_fmu, max_offset, shards=shards, stl=stl,
                        reference=reference, engine=engine)
    results = (map_fn or serial_map)(run_shard, plan)
    return merge_falsify(out_dir, plan, results, seed, map_fn=map_fn, quick=quick, t0=t0)


def replay(cases_path: str | Path, line: int, record_links: bool = True) -> dict:
    """Re-run the case on line ``line`` (1-based, its ``index``) of a falsify_cases.jsonl (with the
    STL requirements it was measured on: the spec file named in the record)."""
    rec = read_case_line(cases_path, line)
    stl = None
    if rec.get("stl"):
        stl = StlTarget.from_file(rec["stl"]["spec"], rec["stl"]["requirements"])
    measures, _ = evaluate_case(rec["inputs"], record_links, stl=stl)
    return dict(index=rec["index"], inputs=rec["inputs"], measures=measures,
                identical_to_recorded=measures == rec["measures"])


# ---------------------------------------------------------------------------------------------
# Both explorations, one summary
# ---------------------------------------------------------------------------------------------


def exploration_bundle(out_dir: str | Path, quick: bool, seed: int | None = 0, *, jobs: int | None = None,
                       n_explore: int | None = None, n_falsify: int | None = None,
                       controller_fmu: FmuPath | None = None,
                       map_fn: MapFn | None = None, shards: int | None = None) -> dict:
    """The reduced-loop exploration (verification.search.explore: L1-REDUCED and the rank conditions at
    random states, in ``out_dir/explore``) and the closed-loop falsification (:func:`run_falsify`,
    files in ``out_dir``), their worst cases merged into one reports.bundle_sections ``Exploration`` dict,
    written atomically to ``out_dir/exploration.json`` and returned.

    Budgets: QUICK_BUDGET when ``quick``, FULL_BUDGET otherwise; ``n_explore`` (per property) and
    ``n_falsify`` override them. Every shard of both searches goes to ``map_fn`` in one call, so
    they run side by side on an executor (default: in this process); ``shards`` fixes the
    falsification's split (default from its budget); ``jobs`` is ignored (the executor decides).
    No example database: the same seed gives the same cases. The worst cases' ``trace`` labels
    name ``out_dir/<label>.npz`` (see :func:`exploration_traces`). ``observations`` is a path
    relative to ``out_dir`` (where exploration.json and the report's results.json live) of a
    JSONL joining both case files (each line with its ``source``)."""
    from verification.search.explore import merge_explore, plan_explore

    t0 = time.time()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    ne, nf = QUICK_BUDGET if quick else FULL_BUDGET
    ne, nf = n_explore or ne, n_falsify or nf
    explore_dir = out / "explore"
    ex_plan = plan_explore(ne, seed, database=None)
    fal_plan = plan_falsify(nf, seed, controller_fmu=controller_fmu, shards=shards)
    results = (map_fn or serial_map)(run_shard, ex_plan + fal_plan)
    ex = merge_explore(explore_dir, ex_plan, results[:len(ex_plan)], ne, seed)
    fal = merge_falsify(out, fal_plan, results[len(ex_plan):], seed, map_fn=map_fn, quick=quick, t0=t0)
    from verification.search.explore import worst_cases as explore_worst

    ex_worst = explore_worst(ex)
    obs = out / "exploration_cases.jsonl"
    text = []
    for source, path in (("explore", Path(ex["cases"])), ("falsify", Path(fal["observations"]))):
        for line in path.read_text().splitlines():
            text.append(json.dumps(dict(json.loads(line), source=source)))
    atomic_write_text(obs, "\n".join(text) + "\n")
    args: list[object] = ["-m", "verification.cli", "falsify", "bundle", "--out", out]
    args += ["--seed", seed] if seed is not None else ["--no-seed"]
    if quick:
        args.append("--quick")
    if n_explore:
        args += ["--n-explore", n_explore]
    if n_falsify:
        args += ["--n-falsify", n_falsify]
    if shards:
        args += ["--shards", shards]
    if controller_fmu is not None:
        args += ["--fmu", Path(controller_fmu).resolve()]
    n_ex = sum(p["n_tried"] for p in ex["properties"].values())
    summary = dict(examples_run=n_ex + fal["examples_run"],
                   profile=f"explore ({ne} examples/property, reduced loop + states near home) + {fal['profile']}",
                   seed=seed, command=python_command(*args), observations=str(obs.relative_to(out)),
                   worst_cases=ex_worst + fal["worst_cases"])
    atomic_write_text(out / "exploration.json", json.dumps(summary, indent=1))
    return summary


def exploration_traces(out_dir: str | Path) -> dict[str, str]:
    """{trace label: file name relative to ``out_dir``} of the worst cases' Traces named in
    ``out_dir/exploration.json`` (for the results bundle's ``traces``)."""
    out = Path(out_dir)
    s = json.loads((out / "exploration.json").read_text())
    labels = {w["trace"] for w in s["worst_cases"] if w.get("trace")}
    return {lab: f"{lab}.npz" for lab in sorted(labels) if (out / f"{lab}.npz").is_file()}
