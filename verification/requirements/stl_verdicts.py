"""The STL specs as verdicts.

- In the worker (:func:`evaluate_run`, called by verification.pipeline.campaign.summarize for the
  task runs): every spec of the suite's file (``specs/paper.toml``) and of the user's files
  (``jetcub verify --spec``) on the run's Trace, as JSON-able results.
- :func:`merge`: the requirements the suite's file states (registry.STL_REQUIREMENTS) are judged
  by the STL evaluation; the Python figures' verdict (verification.requirements.tasks) stays as
  the cross-check and gives the measured sentence. Where the two statuses differ the verdict is
  ``error`` naming both (one of the two evaluations is wrong, so neither is trusted). Every
  verdict gets its ``robustness`` (the worst spec across the tasks, stl.robustness_summary).
- :func:`spec_verdicts`: verdicts from the STL results alone — a user's requirements in
  ``jetcub verify``, every requirement in ``jetcub monitor`` — with a measured sentence written
  from the results.
- :func:`read_spec_files`: the user's files, validated, their ids checked against the suite's and
  each other (:class:`~verification.requirements.stl.SpecError` naming file, line, requirement).

Never a pass on nothing: a run whose summary has no STL results, a spec applying to no run, an
empty window or a missing row is ``error``; a row the controller under test does not output
(Trace meta ``absent_rows``) makes a spec ``n/a``, and a requirement whose every spec is n/a is
n/a — what the Python figures say for a controller FMU without that output.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from verification.requirements import registry, stl
from verification.requirements.registry import MAX_LISTED, Requirement, Verdict, error
from verification.requirements.stl.results import _rho_text

if TYPE_CHECKING:
    from reports.trace import Trace

SUITE_SPECS = registry.SUITE_SPECS
_SUITE_FILE = stl.PAPER_SPECS.resolve()


# --- the user's spec files --------------------------------------------------------------------------

def _id_line(text: str, rid: str) -> int:
    m = re.search(rf'^\s*id\s*=\s*"{re.escape(rid)}"', text, re.MULTILINE)
    return text[:m.start()].count("\n") + 1 if m else 1


def read_spec_files(paths: Iterable[str | Path], reserved: bool = True
                    ) -> tuple[list[stl.Spec], tuple[tuple[str, str], ...]]:
    """(specs, sources) of the user's spec files: each file read once and validated (raises
    :class:`stl.SpecError` naming the file, the line, the requirement and what was expected);
    ``sources`` = ((path, text), ...) for the workers. A requirement id may appear in one file
    only; with ``reserved`` (jetcub verify) none may be one of the suite's requirements, and the
    suite's own file is refused (its specs are evaluated anyway). Without (jetcub monitor) the
    suite's ids are allowed from the suite's own file only."""
    specs: list[stl.Spec] = []
    sources: list[tuple[str, str]] = []
    owner: dict[str, str] = {}
    for path in paths:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise stl.SpecError(path, 1, "file", f"cannot read the spec file: {exc.strerror or exc}") from None
        mine = stl.loads_specs(text, str(path))
        suite_file = path.resolve() == _SUITE_FILE
        for rid in dict.fromkeys(s.requirement for s in mine):
            if rid in owner:
                raise stl.SpecError(path, _id_line(text, rid), f"requirement {rid}",
                                    f"requirement {rid} is also stated in {owner[rid]}: an id names one requirement")
            if rid in registry.BY_ID and (reserved or not suite_file):
                what = ("jetcub verify evaluates the suite's spec file anyway: pass only your own files"
                        if suite_file else "give your requirement another id (e.g. USER-...)")
                raise stl.SpecError(path, _id_line(text, rid), f"requirement {rid}",
                                    f"{rid} is one of the suite's own requirements; {what}")
            owner[rid] = str(path)
        specs += mine
        sources.append((str(path), text))
    return specs, tuple(sources)


@functools.lru_cache(maxsize=8)
def _specs_of(sources: tuple[tuple[str, str], ...]) -> tuple[stl.Spec, ...]:
    return tuple(s for name, text in sources for s in stl.loads_specs(text, name))


def run_requirements(specs: list[stl.Spec]) -> dict[str, Requirement | None]:
    """Requirement id -> the run's own Requirement (title, source and threshold from its specs),
    or None for one of the suite's (the registry's entry)."""
    out: dict = {}
    for rid, group in stl.requirement_groups(specs).items():
        if rid in registry.BY_ID:
            out[rid] = None
            continue
        judged = [s for s in group if not s.informational] or group
        threshold = "; ".join(f"{s.name}: {s.threshold}" for s in judged) if len(judged) > 1 else judged[0].threshold
        out[rid] = registry.extra_requirement(rid, group[0].title, group[0].source, threshold)
    return out


# --- in the worker ------------------------------------------------------------------------------------

def evaluate_run(trace: Trace, sources: tuple[tuple[str, str], ...] = ()) -> list[dict]:
    """The suite's specs and the user's (``sources``: (path, text) pairs) on one run, as
    JSON-able results (stl.SpecResult.as_dict; rebuilt by SpecResult.from_dict)."""
    specs = list(SUITE_SPECS) + list(_specs_of(tuple(sources)))
    return [r.as_dict() for r in stl.evaluate_all(specs, trace)]


# --- results per run ------------------------------------------------------------------------------------

def results_of(tasks: dict) -> tuple[dict[str, list[stl.SpecResult]], dict[str, str]]:
    """({task: its STL results}, {task: why it has none}) from the run summaries."""
    out, missing = {}, {}
    for name, res in tasks.items():
        if "stl" not in res:
            missing[name] = f"{name}'s run summary has no STL results"
            continue
        out[name] = [stl.SpecResult.from_dict(d) for d in res["stl"]]
    return out, missing


def _judging(specs: list[stl.Spec], rid: str, runs) -> list[str]:
    """The runs (by scenario name) that a requirement's specs apply to."""
    mine = [s for s in specs if s.requirement == rid]
    return [n for n in runs if any(s.applies_to(n) for s in mine)]


def _collect(rid: str, specs, results: dict, missing: dict, expected) -> tuple[list, list[str]]:
    rs, problems = [], []
    for n in _judging(specs, rid, expected):
        if n in missing:
            problems.append(missing[n])
        elif n not in results:
            problems.append(f"{n} was not run")
        else:
            rs += [r for r in results[n] if r.requirement == rid]
    return rs, problems


def _status(rs: list[stl.SpecResult], problems: list[str], informational_only: bool) -> tuple[str, str]:
    """(status, reason) of a requirement from its results across the runs."""
    if problems:
        return "error", "; ".join(problems)
    errs = [f"{r.scenario} {r.spec}: {r.reason}" for r in rs if r.status == "error"]
    if informational_only:
        if not rs:
            return "error", "no spec applies to the runs"
        return ("error", "; ".join(errs)) if errs else ("info", "")
    st = stl.requirement_status(rs)
    if st == "error":
        return st, "; ".join(errs) or "no spec applies to the runs (every one is n/a or informational)"
    if st == "n/a":
        return st, "; ".join(dict.fromkeys(r.reason for r in rs if r.status == "n/a"))
    return st, ""


def _stl_details(rs: list[stl.SpecResult]) -> list[dict]:
    return [{k: v for k, v in r.as_dict().items() if k != "threshold"} for r in rs]


# --- verdicts -----------------------------------------------------------------------------------------

def merge(verdicts: list[Verdict], tasks: dict, expected: Sequence[str] = ("task1", "task2", "task3")
          ) -> list[Verdict]:
    """The verdicts with the STL evaluation made authoritative for the requirements the suite's
    spec file states (the Python figures' status is the cross-check: a difference is an error),
    and the ``robustness`` of each. ``tasks``: the run summaries (with their ``stl`` results);
    ``expected``: the tasks a complete run has."""
    results, missing = results_of(tasks)
    out = []
    for v in verdicts:
        if v.id not in registry.STL_REQUIREMENTS:
            out.append(v)
            continue
        rs, problems = _collect(v.id, SUITE_SPECS, results, missing, expected)
        st, why = _status(rs, problems, False)
        details = dict(v.details, stl=_stl_details(rs), stl_status=st, python_status=v.status)
        status, reason = st, v.reason
        if st != v.status:
            status = "error"
            reason = (f"the STL evaluation says {st}" + (f" ({why})" if why else "") +
                      f", the Python figures say {v.status}" + (f" ({v.reason})" if v.reason else "") +
                      ": one of them is wrong")
        elif st == "error" and not reason:
            reason = why
        out.append(dataclasses.replace(v, status=status, reason=reason, details=details,
                                       robustness=stl.robustness_summary(rs)))
    return out


def _rho(r: stl.SpecResult) -> str:
    if r.status == "n/a":
        return "n/a"
    if math.isnan(r.robustness):
        return f"{r.status}, not measured ({r.reason})"
    at = f" at t = {r.t_worst:.2f} s" if r.t_worst is not None else ""
    comp = f" ({r.component})" if r.component else ""
    return f"{r.status}, ρ = {_rho_text(r.robustness, r.unit)}{at}{comp}"


def spec_verdicts(specs: list[stl.Spec], tasks: dict, evidence: dict | None = None,
                  expected: Sequence[str] = ("task1", "task2", "task3"), unmatched: str = "error") -> list[Verdict]:
    """One verdict per requirement of ``specs`` from the STL results alone (the user's
    requirements in jetcub verify; every requirement in jetcub monitor). ``tasks``: run
    summaries with their ``stl`` results; ``expected``: the runs there should be; ``unmatched``:
    the status of a requirement whose specs apply to none of them ("error": jetcub verify was
    asked to judge it; "n/a": a recording of another scenario, jetcub monitor)."""
    results, missing = results_of(tasks)
    evidence = evidence or {}
    out = []
    for rid, req in run_requirements(specs).items():
        group = [s for s in specs if s.requirement == rid]
        runs = _judging(specs, rid, expected)
        if not runs:
            scen = sorted({x for s in group for x in s.scenarios})
            why = f"its specs apply to {', '.join(scen)}; the runs here are {', '.join(expected)}: nothing to judge"
            out.append(error(rid, why, requirement=req) if unmatched == "error" else
                       Verdict(rid, "n/a", f"not applicable: {why}", reason=why, requirement=req))
            continue
        rs, problems = _collect(rid, specs, results, missing, expected)
        info_only = all(s.informational for s in group)
        status, reason = _status(rs, problems, info_only)
        judged = [r for r in rs if r.status != "n/a"]
        measured = "; ".join(f"{r.scenario} {r.spec.split('.', 1)[1]}: {_rho(r)}" for r in judged) or reason
        viol = [(r.scenario, r.spec, v.get("t"), v.get("value"), v.get("bound")) for r in judged
                for v in r.violations]
        finite = [r.robustness for r in judged if not r.informational and math.isfinite(r.robustness)]
        out.append(Verdict(rid, status, measured, min(finite) if finite else None, viol[:MAX_LISTED],
                           sum(r.n_violations for r in judged), sorted({p for n in runs for p in evidence.get(n, [])}),
                           {"stl": _stl_details(rs)}, reason, stl.robustness_summary(rs), req))
    return out
