"""A small suite for the mutant machinery's own tests: a few requirements measured on short runs.

    python -m verification.pipeline.mutants.subset --out DIR --run task1:1.0 --requirements TASK1-COM,SV-JW

flies each ``--run SCENARIO:SECONDS`` (task-based controller, direct call, in this process), then
measures the requested requirements with the suite's own checks on what was flown and writes
``DIR/verdicts.json`` holding those verdicts only (nothing else is registered as missing). A
requirement that needs a run that was not flown is an ``error``, as in ``jetcub verify``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

#: the requirements this suite can measure (on any subset of the scenarios)
SUPPORTED = ("TASK1-COM", "TASK2-COM", "TASK3-COM", "RANK-A-BBAR", "SV-JW", "L1-CLOSED-LOOP", "REFERENCES")


def run_subset(out: str | Path, runs: dict[str, float], requirements: list[str]) -> dict:
    """Fly ``runs`` {scenario: seconds}, measure ``requirements`` (SUPPORTED), write
    ``out/verdicts.json``; returns the document."""
    from reports.trace import Trace
    from verification.pipeline.campaign import Job, run_job
    from verification.pipeline.verify_outputs import _packages, suite_version, write_json
    from verification.requirements import references
    from verification.requirements import tasks as checks
    from verification.requirements.registry import error, verdicts_document

    bad = [r for r in requirements if r not in SUPPORTED]
    if bad:
        raise ValueError(f"subset: requirements {bad} are not supported; expected some of {SUPPORTED}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = {name: run_job(Job("subset", name, name, duration=float(d), save=str(out / f"{name}.npz")))
               for name, d in runs.items()}
    ran = {n: r for n, r in results.items() if "error" not in r}
    traces = {n: Trace.load(r["trace"]) for n, r in ran.items()}
    evidence = {n: [f"{n}.npz"] for n in ran}
    verdicts = []
    for rid in requirements:
        try:
            if rid.startswith("TASK"):
                verdicts += [v for v in checks.check_task_com(ran, evidence) if v.id == rid]
            elif rid in ("RANK-A-BBAR", "SV-JW"):
                verdicts += [v for v in checks.check_rank_and_sv(traces, evidence) if v.id == rid]
            elif rid == "L1-CLOSED-LOOP":
                verdicts.append(checks.check_l1_closed_loop(traces, evidence))
            else:
                verdicts.append(references.check_references(traces, evidence,
                                                            tuple(s for s in references.CHECKS if s in traces)))
        except Exception as exc:  # noqa: BLE001 - the verdict carries the error
            verdicts.append(error(rid, f"the check raised {type(exc).__name__}: {exc}"))
    prov = {"git_commit": "unknown", "packages": _packages(), "fmu_sha256": {}, "seed": None,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "duration_s": time.perf_counter() - t0,
            "suite": "subset", "runs": dict(runs),
            "run_errors": {n: r["error"] for n, r in results.items() if "error" in r}}
    doc = verdicts_document(verdicts, prov, suite_version(), registered=False)
    write_json(out / "verdicts.json", doc)
    return doc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m verification.pipeline.mutants.subset")
    p.add_argument("--out", required=True)
    p.add_argument("--run", action="append", required=True, metavar="SCENARIO:SECONDS")
    p.add_argument("--requirements", required=True, help="comma-separated requirement IDs")
    args = p.parse_args(argv)
    runs = {}
    for r in args.run:
        name, _, secs = r.partition(":")
        runs[name] = float(secs)
    doc = run_subset(args.out, runs, [r for r in args.requirements.split(",") if r])
    return doc["exit_code"]


if __name__ == "__main__":
    sys.exit(main())
