"""``jetcub explore`` and ``jetcub falsify``: the search commands, on the executor.

Both searches split their budget into independent searches (verification.search.split) that run
on the campaign executor (``--executor local|dask``, ``--scheduler``, ``--jobs``, ``--job-timeout``,
``--retries``: verification.pipeline.executor.options) and merge deterministically: the same
seed gives the same cases and worst cases on one process, a pool or a Dask cluster.

  jetcub explore [--examples N] [--out DIR] [--seed S] [--horizon H] [--property P ...]
                 [--no-database] [--shards K] [executor options]
  jetcub explore replay FILE --line K
  jetcub falsify [--cases N] [--out DIR] [--seed S | --no-seed] [--horizon H] [--max-offset DEG]
                 [--scenario hover|task1|chirp] [--fmu FILE.fmu] [--shards K]
                 [--spec FILE.toml [--requirement ID ...]] [--engine hypothesis|psy-taliro]
                 [executor options]
  jetcub falsify replay FILE --line K
  jetcub falsify bundle [--out DIR] [--seed S] [--quick] [--n-explore N] [--n-falsify N] [--fmu F]

``falsify`` without ``--spec`` searches the built-in closed-loop targets (Lemma 1 margin, σ6/σ1,
σ3, overshoot) and exits 0 (the worst cases are findings, not verdicts; 3 if a search failed);
with ``--spec`` it minimises the STL robustness ρ of the requirements (default: every
requirement with a non-informational spec that applies to the scenario flown) and exits 1 when
a case violates one (ρ < 0), 3 when one could not be measured in any case, else 0. Results are
stored under ``OUT/.jobs`` (a re-run after an interruption computes only the missing searches;
``explore`` with its example database and ``--no-seed`` searches store nothing: they are not
repeatable).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from verification.pipeline.executor import OptionError, add_executor_arguments, executor_from_args

EXIT = {"pass": 0, "fail": 1, "error": 3}


def _positive(name: str, v: object, integer: bool = True) -> None:
    ok = (isinstance(v, int) and v >= 1) if integer else (isinstance(v, (int, float)) and math.isfinite(v) and v > 0)
    if v is not None and not ok:
        raise OptionError(f"{name} = {v!r}; expected {'an integer >= 1' if integer else 'a positive number'}")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add ``explore`` and ``falsify`` to the ``jetcub`` subcommands."""
    from verification.search.explore import PROPERTIES
    from verification.search.falsify import ENGINES, FULL_BUDGET, SCENARIOS

    exp = sub.add_parser("explore", help="property-based exploration of Lemma 1 and the rank conditions "
                         "(or: explore replay FILE --line K)")
    exp.add_argument("action", nargs="?", choices=("run", "replay"), help="run (default) or replay one recorded case")
    exp.add_argument("file", nargs="?", metavar="FILE", help="replay: the cases.jsonl")
    exp.add_argument("--line", type=int, help="replay: the case's line (its index)")
    exp.add_argument("--examples", type=int, default=200, help="hypothesis examples per property (default 200)")
    exp.add_argument("--out", metavar="DIR", default="out/explore")
    exp.add_argument("--seed", type=int, default=0)
    exp.add_argument("--horizon", type=float, default=2.0, help="reduced-loop horizon [s] (default 2)")
    exp.add_argument("--property", action="append", choices=PROPERTIES, help="only this property (repeatable)")
    exp.add_argument("--no-database", action="store_true",
                     help="no example database (the run depends on the seed only)")
    exp.add_argument("--shards", type=int, default=None, metavar="K",
                     help="independent searches per property (default: one per 25 examples)")
    exp.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    add_executor_arguments(exp, what="searches")

    fal = sub.add_parser("falsify", help="closed-loop falsification: the worst start attitude and gains for the "
                         "built-in targets or for STL requirements (robustness); or: falsify replay FILE --line K, "
                         "falsify bundle")
    fal.add_argument("action", nargs="?", choices=("run", "replay", "bundle"),
                     help="run (default), replay one recorded case, or bundle (exploration + falsification, as verify)")
    fal.add_argument("file", nargs="?", metavar="FILE", help="replay: the falsify_cases.jsonl")
    fal.add_argument("--line", type=int, help="replay: the case's line (its index)")
    fal.add_argument("--cases", type=int, default=FULL_BUDGET[1],
                     help=f"closed-loop runs, the budget (default {FULL_BUDGET[1]}, as jetcub verify)")
    fal.add_argument("--out", metavar="DIR", default="out/falsify")
    fal.add_argument("--seed", type=int, default=0)
    fal.add_argument("--no-seed", action="store_true", help="hypothesis' own randomness (not reproducible)")
    fal.add_argument("--horizon", type=float, default=2.0, help="simulated time per case [s] (default 2)")
    fal.add_argument("--max-offset", type=float, default=30.0, metavar="DEG",
                     help="largest initial attitude offset [deg] (default 30)")
    fal.add_argument("--scenario", choices=SCENARIOS, default="hover", help="the scenario flown (default hover)")
    fal.add_argument("--fmu", metavar="FILE.fmu", default=None, help="fly the controller FMU (default: direct call)")
    fal.add_argument("--spec", metavar="FILE.toml", default=None,
                     help="falsify STL requirements of this spec file (minimise their robustness)")
    fal.add_argument("--requirement", action="append", metavar="ID",
                     help="with --spec: the requirement to falsify (repeatable; default: every one that applies)")
    fal.add_argument("--engine", choices=ENGINES, default="hypothesis",
                     help="search engine (default hypothesis; psy-taliro: dual annealing, needs --spec)")
    fal.add_argument("--shards", type=int, default=None, metavar="K",
                     help="independent searches the budget is split into (default: one per 20 cases)")
    fal.add_argument("--quick", action="store_true", help="bundle: the quick budgets")
    fal.add_argument("--n-explore", type=int, default=None, help="bundle: explore examples per property")
    fal.add_argument("--n-falsify", type=int, default=None, help="bundle: falsification cases")
    fal.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    add_executor_arguments(fal, what="searches")


def _replay_args(args: argparse.Namespace, what: str) -> None:
    if not args.file or args.line is None:
        raise OptionError(f"{what} replay needs FILE (the cases .jsonl) and --line K")
    _positive("--line", args.line)
    if not Path(args.file).is_file():
        raise OptionError(f"{what} replay {args.file}: no such file")


def run(args: argparse.Namespace) -> int:
    """Run ``jetcub explore`` or ``jetcub falsify``; the exit code."""
    try:
        return run_explore_command(args) if args.command == "explore" else run_falsify_command(args)
    except ValueError as exc:  # a bad argument found by the searches' own checks: usage (exit 2)
        if isinstance(exc, OptionError):
            raise
        raise OptionError(str(exc)) from None


def run_explore_command(args: argparse.Namespace) -> int:
    from verification.search import explore

    if args.action == "replay":
        _replay_args(args, "explore")
        replayed = explore.replay(args.file, args.line)
        print(json.dumps(replayed, indent=1))
        return 0 if replayed["measures"]["passed"] else 1
    if args.file or args.line is not None:
        raise OptionError("FILE and --line belong to 'explore replay'")
    _positive("--examples", args.examples)
    _positive("--shards", args.shards)
    _positive("--horizon", args.horizon, integer=False)
    out = Path(args.out)
    store = None if not args.no_database else out  # with the database a search depends on it: nothing stored
    with executor_from_args(args, out_dir=store, progress=not args.no_progress) as ex:
        summary = explore.run_explore(args.examples, out, seed=args.seed, horizon=args.horizon,
                                      properties=tuple(args.property or explore.PROPERTIES),
                                      database=not args.no_database, map_fn=ex.mapper("exploration"),
                                      shards=args.shards)
    for name, p in summary["properties"].items():
        print(f"  {p['status'].upper():<5} {name:<12} {p['n_tried']} examples"
              + (f"  {p['error']}" if p.get("error") else ""))
    print(f"wrote {out / 'summary.json'}, {summary['cases']}")
    return EXIT[summary["status"]]


def run_falsify_command(args: argparse.Namespace) -> int:
    from verification.search import falsify
    from verification.search.robustness import StlTarget

    if args.action == "replay":
        _replay_args(args, "falsify")
        res = falsify.replay(args.file, args.line)
        print(json.dumps(res, indent=1))
        return 0 if res["identical_to_recorded"] else 1
    if args.file or args.line is not None:
        raise OptionError("FILE and --line belong to 'falsify replay'")
    for name in ("--cases", "--shards", "--n-explore", "--n-falsify"):
        _positive(name, getattr(args, name[2:].replace("-", "_")))
    _positive("--horizon", args.horizon, integer=False)
    if not (math.isfinite(args.max_offset) and 0.0 <= args.max_offset <= 180.0):
        raise OptionError(f"--max-offset = {args.max_offset!r}; expected a number of degrees in [0, 180]")
    if args.fmu is not None and not Path(args.fmu).is_file():
        raise OptionError(f"--fmu {args.fmu}: no such file (build it with `jetcub fmu build`)")
    if args.requirement and not args.spec:
        raise OptionError("--requirement needs --spec FILE.toml (the file the requirement is defined in)")
    seed = None if args.no_seed else args.seed
    if seed is not None and seed < 0:
        raise OptionError(f"--seed = {seed!r}; expected an integer >= 0")
    out = Path(args.out)
    if args.action == "bundle":
        if args.spec:
            raise OptionError("--spec belongs to 'falsify' (run), not to 'falsify bundle'")
        with executor_from_args(args, out_dir=out if seed is not None else None, progress=not args.no_progress) as ex:
            s = falsify.exploration_bundle(out, args.quick, seed, n_explore=args.n_explore, n_falsify=args.n_falsify,
                                           controller_fmu=args.fmu, map_fn=ex.mapper("exploration"), shards=args.shards)
        print(json.dumps(s, indent=1))
        return 0
    stl = StlTarget.from_file(args.spec, args.requirement, scenario=args.scenario) if args.spec else None
    store = out if seed is not None else None  # unseeded searches are not repeatable: nothing to reuse
    with executor_from_args(args, out_dir=store, progress=not args.no_progress) as ex:
        s = falsify.run_falsify(args.cases, out, seed, args.horizon, args.fmu, max_offset=math.radians(args.max_offset),
                                map_fn=ex.mapper("falsification"), shards=args.shards, stl=stl,
                                reference=args.scenario, engine=args.engine)
        where = ex.describe()
    details = json.loads((out / "falsify_summary.json").read_text())["details"]
    print(f"falsify: {s['examples_run']} closed-loop runs ({args.scenario}, {args.horizon:g} s) in "
          f"{len(details['shards'])} search(es) on {where}; cases in {s['observations']}")
    if stl is None:
        for w in s["worst_cases"]:
            print(f"  {w['property']:<15} worst {w['value']!r:<24} {w['target']}\n      reproduce: {w['reproduce']}")
        print(f"wrote {out / 'falsify_summary.json'}")
        return 0
    code = 0
    by = details["stl"]["by_requirement"]
    replay = {w["property"]: w["reproduce"] for w in s["worst_cases"]}
    for req in stl.requirements:
        r = by[req]
        status = "FAIL" if r["violated"] else ("ERROR" if r["min_rho"] is None and r["min_rho_text"] == "not measured"
                                                else "PASS")
        code = max(code, {"FAIL": 1, "ERROR": 3, "PASS": 0}[status])
        where_rho = (f" at case {r['min_rho_case']} ({r['min_rho_spec']}, t = {r['min_rho_t']} s)"
                     if r.get("min_rho_case") else f" ({r.get('reason', '')})")
        print(f"  {status:<5} {req:<24} min rho {r['min_rho_text']}{where_rho}; violated in {r['violated']} of "
              f"{r['cases']} cases, not measured in {r['not_measured']}")
        if req in replay:
            print(f"      reproduce: {replay[req]}")
    print(f"wrote {out / 'falsify_summary.json'}")
    return code
