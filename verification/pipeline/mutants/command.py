"""``jetcub mutants``: the suite measures its own power.

    jetcub mutants [--quick] [--only NAME,...] [--out DIR] [--list] [--catalog FILE.toml]
                   [--executor local|dask] [--scheduler ADDRESS] [--jobs N] [--job-timeout S] [--retries N]

runs ``jetcub verify`` (``--quick``: ``jetcub verify --quick``) once on the unmodified code and once
per mutant of the catalog (verification/pipeline/mutants/catalog.toml), the runs in parallel on the
executor (one worker process per run; ``--jobs`` of them at a time; a re-run of the same command
on the same sources reuses the finished runs stored under DIR/.jobs). Writes DIR/mutants.json
(per mutant: killed or survived, by which requirement IDs with the measured values, its time),
DIR/report.html (the unmodified code's report with the kill-matrix section), DIR/results.json and
DIR/verdicts.json (the unmodified code's verdicts, the mutation score in their provenance), the
unmodified code's full outputs in DIR/baseline/ and each mutant's verdicts in DIR/mutants/NAME/.

``--job-timeout S``: the time limit of one suite run (default 1800 s quick, 7200 s full); a run
that exceeds it is killed with its process group and counts as killed (not measured).

Exit codes: 0 every mutant killed, 1 a mutant survived, 2 usage error (an unknown mutant, a bad
catalog, a bad option), 3 the suite did not complete on the unmodified code.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from verification.pipeline.executor import add_executor_arguments, make_executor
from verification.pipeline.mutants.catalog import (
    CATALOG,
    CatalogError,
    load_catalog,
    select,
)
from verification.pipeline.mutants.runner import (
    MutantsError,
    run_campaign,
    verify_suite,
    write_outputs,
)

EXIT_OK, EXIT_SURVIVOR, EXIT_USAGE, EXIT_ERROR = 0, 1, 2, 3


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mutants", help="seeded faults: the suite on each, the kill matrix and the mutation score")
    p.add_argument("--quick", action="store_true",
                   help="each run is `jetcub verify --quick` (default: the full verify)")
    p.add_argument("--only", metavar="NAME,...", help="only these mutants (comma-separated catalog names)")
    p.add_argument("--out", metavar="DIR", default="out/mutants", help="output directory (default out/mutants)")
    p.add_argument("--list", action="store_true", help="list the catalog (name, file, what it models) and exit")
    p.add_argument("--catalog", metavar="FILE.toml", help="another catalog (the format of "
                   "verification/pipeline/mutants/catalog.toml)")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    add_executor_arguments(p, what="suite runs (the unmodified code and one per mutant)")
    p.set_defaults(job_timeout=None)


def print_summary(doc: dict, out: Path) -> None:
    s = doc["summary"]
    p = doc["provenance"]
    print(f"jetcub mutants ({doc['suite']}): mutation score {100 * (s['score'] or 0):.1f} % — {len(s['killed'])} of "
          f"{s['total']} killed, {len(s['survived'])} survived ({p['duration_s'] / 60:.1f} min); without the BASELINE "
          f"rows {100 * (s['score_without_baseline'] or 0):.1f} %")
    for e in doc["mutants"]:
        ids = ", ".join(k["id"] for k in e["killed_by"])
        run = "" if e["run"] == "ran" else f" [{e['run']}]"
        wall = f"{e['wall_s']:.0f} s" if e.get("wall_s") is not None else "—"
        print(f"  {'KILLED' if e['killed'] else 'SURVIVED':<8} {e['name']:<32} {wall:>7}{run}  {ids[:150]}")
    if s["kills_nothing"]:
        print(f"  requirements that kill no mutant: {', '.join(s['kills_nothing'])}")
    if s["baseline_not_passing"]:
        print("  not passing on the unmodified code (cannot kill): "
              + ", ".join(f"{k} ({v})" for k, v in s["baseline_not_passing"].items()))
    print(f"wrote {out / 'mutants.json'}, {out / 'report.html'}")


def run(args: argparse.Namespace) -> int:
    try:
        catalog = load_catalog(args.catalog or CATALOG)
        mutants = select(catalog, [n.strip() for n in args.only.split(",") if n.strip()] if args.only else None)
    except (CatalogError, FileNotFoundError) as exc:
        print(f"jetcub: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.list:
        for m in mutants:
            print(f"{m.name:<32} {m.group:<13} {m.file:<28} {m.models}")
        return EXIT_OK
    if args.jobs is not None and args.jobs < 1:
        print(f"jetcub: error: --jobs = {args.jobs}; expected an integer >= 1", file=sys.stderr)
        return EXIT_USAGE
    suite = verify_suite(quick=args.quick, timeout_s=args.job_timeout)
    out = Path(args.out)

    def note(msg: str) -> None:
        if not args.no_progress:
            print(msg, file=sys.stderr)

    try:
        with make_executor(args.executor, args.scheduler, args.jobs, timeout=suite.timeout_s + 300.0,
                           retries=args.retries, out_dir=out, progress=not args.no_progress) as ex:
            # every job runs its suite on the campaign's snapshot in a subprocess, never the worker's own
            # imports: a source edited in the working tree after the start changes no result, so the
            # per-job comparison of the worker's sources with the client's is not needed
            ex.expected_versions = {}
            doc = run_campaign(mutants, suite, out, ex, note=note)
    except CatalogError as exc:
        print(f"jetcub: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except MutantsError as exc:
        print(f"jetcub: {exc}", file=sys.stderr)
        return EXIT_ERROR
    write_outputs(doc, out)
    print_summary(doc, out)
    return EXIT_SURVIVOR if doc["summary"]["survived"] else EXIT_OK
