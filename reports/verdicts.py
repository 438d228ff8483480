"""The verdicts: ``verdicts.json``, its typed records and its validation (errors name the field, the
value and what was expected — all problems at once: :class:`~reports.validation.SchemaError`).

``verdicts.json`` (written by ``jetcub verify``; :class:`Verdicts`)::

    {"suite_version": str, "passed": bool, "exit_code": 0 | 1 | 3,          # exit_code, summary, outputs_failed:
     "summary": {status: count}, "outputs_failed": [str, ...],              # optional
     "requirements": [{"id": str, "title": str, "source": str, "threshold": JSON, "measured": JSON,
                       "value": number | null, "status": "pass" | "fail" | "info" | "error" | "n/a",
                       "reason": str (optional: why error / n/a), "evidence": [path, ...],
                       "robustness": null | {"value": number | null, "unit": str, "t": number | null,
                                             "spec": str, "task": str | null, "text": str}   # optional
                      }, ...],
     "provenance": {"git_commit": str, "packages": {name: version} | [str, ...],
                    "fmu_sha256": {fmu: hex}, "seed": int | null, "started": str, "duration_s": number,
                    ... further keys (quick, workers, ...) kept as given}}

``passed`` is true exactly when no requirement is ``fail`` or ``error`` and no output failed; then
``exit_code`` is 0 (1: a requirement failed; 3: an error or a failed output).

``robustness`` (requirements stated as STL specs; null or absent where none is): the worst spec
of the requirement across the runs — ``value`` its robustness ρ in ``unit`` (null when ρ is ±inf,
a Boolean verdict, or not measured; ``text`` says which), ``t`` [s] when it is attained, ``spec``
its id, ``task`` the run. A passing verdict has ρ >= 0, a failing one ρ <= 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .validation import SchemaError, _Checker, _json_able, _read_json

STATUSES = ("pass", "fail", "info", "error", "n/a")


@dataclass(frozen=True)
class VerdictRecord:
    """One row of verdicts.json as written and read back (the pipeline's own result type is
    :class:`verification.requirements.registry.Verdict`, with its details; this record is what it
    publishes): ``id`` (e.g. ``TASK1-COM``), one-line ``title``, paper ``source``,
    ``threshold`` and ``measured`` (any JSON value, shown as given), ``status`` pass|fail|info,
    ``evidence``: paths (relative to the output folder, or absolute) of the files that show it."""

    id: str
    title: str
    source: str
    threshold: Any
    measured: Any
    status: str
    evidence: tuple[str, ...] = ()
    value: float | None = None
    reason: str = ""
    robustness: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class Provenance:
    """Where the verdicts come from: git commit, package versions, FMU checksums (sha256 hex),
    random seed, start time (ISO 8601 text as written) and run duration [s]."""

    git_commit: str
    packages: Mapping[str, str] | tuple[str, ...]
    fmu_sha256: Mapping[str, str]
    seed: int | None
    started: str
    duration_s: float
    extra: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Verdicts:
    """``verdicts.json``. :meth:`to_dict` gives back the JSON form."""

    suite_version: str
    passed: bool
    requirements: tuple[VerdictRecord, ...]
    provenance: Provenance
    outputs_failed: tuple[str, ...] = ()

    @property
    def exit_code(self) -> int:
        statuses = {r.status for r in self.requirements}
        return 3 if "error" in statuses or self.outputs_failed else (1 if "fail" in statuses else 0)

    def to_dict(self) -> dict:
        p = self.provenance
        reqs = []
        for r in self.requirements:
            d = {"id": r.id, "title": r.title, "source": r.source, "threshold": r.threshold, "measured": r.measured,
                 "value": r.value, "status": r.status, "evidence": list(r.evidence)}
            if r.reason:
                d["reason"] = r.reason
            if r.robustness is not None:
                d["robustness"] = dict(r.robustness)
            reqs.append(d)
        return {
            "suite_version": self.suite_version, "passed": self.passed, "exit_code": self.exit_code,
            "summary": {s: sum(r.status == s for r in self.requirements) for s in STATUSES},
            "outputs_failed": list(self.outputs_failed), "requirements": reqs,
            "provenance": {"git_commit": p.git_commit,
                           "packages": dict(p.packages) if isinstance(p.packages, Mapping) else list(p.packages),
                           "fmu_sha256": dict(p.fmu_sha256), "seed": p.seed, "started": p.started,
                           "duration_s": p.duration_s, **dict(p.extra)},
        }


# --------------------------------------------------------------------------------------------
# verdicts
# --------------------------------------------------------------------------------------------

def _parse_verdicts(d: Any, c: _Checker, path: str = "verdicts") -> Verdicts | None:
    d = c.obj(d, path)
    if d is None:
        return None
    c.unknown_keys(d, {"suite_version", "passed", "requirements", "provenance", "exit_code", "summary",
                       "outputs_failed"}, path)
    of = d.get("outputs_failed", [])
    if not isinstance(of, (list, tuple)) or not all(isinstance(x, str) for x in of):
        c.bad(f"{path}.outputs_failed", of, "a list of strings")
        of = []
    suite = c.string(c.key(d, "suite_version", path), f"{path}.suite_version", nonempty=True)
    passed = c.key(d, "passed", path)
    if passed is not None and not isinstance(passed, bool):
        c.bad(f"{path}.passed", passed, "true or false")
        passed = None
    reqs_raw = c.key(d, "requirements", path)
    reqs: list[VerdictRecord] = []
    if reqs_raw is not None and not isinstance(reqs_raw, (list, tuple)):
        c.bad(f"{path}.requirements", reqs_raw, "a list of requirement objects")
    elif reqs_raw is not None:
        seen: set[str] = set()
        for i, r in enumerate(reqs_raw):
            verdict = _parse_verdict(r, c, path, i, seen)
            if verdict is not None:
                reqs.append(verdict)
    prov = _parse_provenance(c.key(d, "provenance", path), c, f"{path}.provenance") if "provenance" in d else None
    if passed is not None and reqs_raw is not None and len(reqs) == len(reqs_raw or []):
        failed = [r.id for r in reqs if r.status in ("fail", "error")]
        if passed and (failed or of):
            c.problems.append(f"{path}.passed: is true but requirement(s) {', '.join(failed) or '-'} have status "
                              f"'fail' or 'error' / outputs failed: {list(of)}")
        if not passed and not failed and not of:
            c.problems.append(f"{path}.passed: is false but no requirement has status 'fail' or 'error' and no "
                              "output failed")
    if c.problems or suite is None or passed is None or prov is None:
        return None
    v = Verdicts(suite, passed, tuple(reqs), prov, tuple(of))
    if "exit_code" in d and d["exit_code"] != v.exit_code:
        c.bad(f"{path}.exit_code", d["exit_code"], f"{v.exit_code} (from the statuses and outputs_failed)")
        return None
    return v


def _parse_verdict(r: Any, c: _Checker, path: str, i: int, seen: set[str]) -> VerdictRecord | None:
    """Entry ``i`` of ``requirements`` (``seen``: the ids before it, for duplicates)."""
    rp = f"{path}.requirements[{i}]"
    r = c.obj(r, rp)
    if r is None:
        return None
    c.unknown_keys(r, {"id", "title", "source", "threshold", "measured", "value", "status", "reason",
                       "evidence", "robustness"}, rp)
    rid = c.string(c.key(r, "id", rp), f"{rp}.id", nonempty=True)
    if rid is not None:
        rp = f"{path}.requirements[{i}] ({rid})"
        if rid in seen:
            c.problems.append(f"{rp}.id: duplicate requirement id {rid!r}")
        seen.add(rid)
    title = c.string(c.key(r, "title", rp), f"{rp}.title")
    source = c.string(c.key(r, "source", rp), f"{rp}.source")
    thr, meas = c.key(r, "threshold", rp), c.key(r, "measured", rp)
    for name, v in (("threshold", thr), ("measured", meas)):
        if not _json_able(v):
            c.bad(f"{rp}.{name}", v, "a JSON value (number, string, bool, null, list, object; no NaN)")
    status = c.key(r, "status", rp)
    if status is not None and status not in STATUSES:
        c.bad(f"{rp}.status", status, "one of " + ", ".join(repr(s) for s in STATUSES))
        status = None
    ev = c.key(r, "evidence", rp)
    evidence: tuple[str, ...] = ()
    if ev is not None:
        if not isinstance(ev, (list, tuple)) or not all(isinstance(e, str) and e for e in ev):
            c.bad(f"{rp}.evidence", ev, "a list of file paths (strings)")
        else:
            evidence = tuple(ev)
    value = c.number(r.get("value"), f"{rp}.value", allow_none=True)
    reason = c.string(r.get("reason", ""), f"{rp}.reason") or ""
    if status in ("error", "n/a") and not reason:
        c.problems.append(f"{rp}.reason: missing (required when status is {status!r})")
    rob = _parse_robustness(r.get("robustness"), c, f"{rp}.robustness", status)
    if rid is None or title is None or source is None or status is None:
        return None
    return VerdictRecord(rid, title, source, thr, meas, status, evidence, value, reason, rob)


def _parse_robustness(d: Any, c: _Checker, path: str, status: str | None) -> dict | None:
    """A requirement's ``robustness`` (module docstring): null, or the worst spec's ρ."""
    if d is None:
        return None
    d = c.obj(d, path)
    if d is None:
        return None
    c.unknown_keys(d, {"value", "unit", "t", "spec", "task", "text"}, path)
    n = len(c.problems)
    value = c.number(c.key(d, "value", path), f"{path}.value", allow_none=True)
    c.string(c.key(d, "unit", path), f"{path}.unit")
    c.number(c.key(d, "t", path), f"{path}.t", allow_none=True)
    c.string(c.key(d, "spec", path), f"{path}.spec", nonempty=True)
    c.string(c.key(d, "task", path), f"{path}.task", allow_none=True)
    c.string(d.get("text", ""), f"{path}.text")
    if value is not None and ((status == "pass" and value < 0) or (status == "fail" and value > 0)):
        c.bad(f"{path}.value", value, f"{'>= 0' if status == 'pass' else '<= 0'} for a verdict with status {status!r} "
              "(the worst spec's robustness has the sign of its verdict)")
    return dict(d) if len(c.problems) == n else None


def _parse_provenance(d: Any, c: _Checker, path: str) -> Provenance | None:
    d = c.obj(d, path)
    if d is None:
        return None
    known = {"git_commit", "packages", "fmu_sha256", "seed", "started", "duration_s"}
    extra = {k: v for k, v in d.items() if k not in known}
    for k, v in extra.items():
        if not _json_able(v):
            c.bad(f"{path}.{k}", v, "a JSON value")
    commit = c.string(c.key(d, "git_commit", path), f"{path}.git_commit")
    pk = c.key(d, "packages", path)
    packages: dict[str, str] | tuple[str, ...] | None = None
    if isinstance(pk, Mapping) and all(isinstance(k, str) and isinstance(v, str) for k, v in pk.items()):
        packages = dict(pk)
    elif isinstance(pk, (list, tuple)) and all(isinstance(x, str) for x in pk):
        packages = tuple(pk)
    elif pk is not None:
        c.bad(f"{path}.packages", pk, "an object {name: version string} or a list of strings")
    fs = c.key(d, "fmu_sha256", path)
    fmu = None
    if isinstance(fs, Mapping) and all(isinstance(k, str) and isinstance(v, str) for k, v in fs.items()):
        fmu = dict(fs)
    elif fs is not None:
        c.bad(f"{path}.fmu_sha256", fs, "an object {fmu name: sha256 hex string}")
    seed = c.integer(c.key(d, "seed", path), f"{path}.seed", allow_none=True) if "seed" in d else None
    if "seed" not in d:
        c.problems.append(f"{path}.seed: missing (required; null when no randomness was used)")
    started = c.string(c.key(d, "started", path), f"{path}.started")
    dur = c.number(c.key(d, "duration_s", path), f"{path}.duration_s", minimum=0.0)
    if commit is None or packages is None or fmu is None or started is None or dur is None:
        return None
    return Provenance(commit, packages, fmu, seed, started, dur, extra)


def verdicts_problems(d: Any) -> list[str]:
    """Every problem of a verdicts dict (empty list: valid)."""
    c = _Checker()
    _parse_verdicts(d, c)
    return c.problems


def validate_verdicts(d: Any) -> Verdicts:
    """The verdicts dict as :class:`Verdicts`; raises :class:`SchemaError` listing every problem."""
    if isinstance(d, Verdicts):
        return d
    c = _Checker()
    v = _parse_verdicts(d, c)
    if c.problems or v is None:
        raise SchemaError("verdicts", c.problems or ["verdicts: could not be read"])
    return v


def load_verdicts(path: str | Path) -> Verdicts:
    """Read and validate ``verdicts.json``."""
    return validate_verdicts(_read_json(Path(path), "verdicts"))
