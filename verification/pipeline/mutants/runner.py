"""Run a suite on the unmodified code and on every mutant; classify each mutant; the kill matrix.

How one run is isolated (:func:`run_mutant`):

1. the packages (controller/, plant/, fmus/, verification/, reports/) are copied from one
   pristine SNAPSHOT (taken once per campaign, :func:`snapshot_sources`, so the baseline and every
   mutant see the same sources even while the working tree changes) into a fresh temporary folder,
   and the mutant is applied there (:func:`verification.pipeline.mutants.catalog.apply`);
2. the suite runs in a subprocess of this interpreter with that folder first on ``PYTHONPATH``
   (ahead of the editable install), as its working directory, and with ``JETCUB_CACHE`` set to a
   cache of its own: a mutated generator, model or trim writes no URDF or trimmed posture where
   the unmodified code or another mutant would read it. Before the suite, the subprocess's
   import locations are checked to be inside the copy (else the run is an ``error``, not a
   result). The FMUs the suite builds bundle the copy's sources (fmus/build.py bundles the files
   next to itself), so a mutant reaches inside the FMU too;
3. the suite writes its verdicts.json into the run's output folder; everything but the files in
   ``Suite.keep`` is deleted afterwards (traces, MCAPs, FMUs of ~40 runs would take gigabytes);
   the temporary copy is removed. A suite that does not finish within ``Suite.timeout_s`` is
   killed with its whole process group.

Kill criterion (:func:`classify`): a mutant is KILLED when a requirement that passes on the
unmodified code (the baseline run) fails or errors on the mutant; the requirement IDs that do
it, with the mutant's measured values, are recorded. A run that crashed or timed out counts as
killed by every requirement that passed on the baseline (status ``error``: not measured). An
informational row never kills. A requirement that does not pass on the unmodified code cannot
kill anything (its status is listed in ``baseline_not_passing``).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from verification.pipeline.mutants.catalog import PACKAGES, SOURCE_ROOT, Mutant, apply

if TYPE_CHECKING:
    from verification.pipeline.executor import Executor

BASELINE = "baseline"
#: what a suite run keeps in its output folder
KEEP = ("verdicts.json", "requirement_details.json", "verify.log", "suite.log")
_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "build", ".jobs", ".hypothesis", "*.fmu", "*.so")
_CHECK_IMPORTS = ("import importlib.util, json, sys; "
                  "print(json.dumps({p: importlib.util.find_spec(p).origin for p in sys.argv[1:]}))")


@dataclass(frozen=True)
class Suite:
    """A suite to run per mutant: ``name``; ``argv`` = the arguments of ``python`` (``{out}`` is
    replaced by the run's output folder), which must leave ``{out}/verdicts.json``; the time limit
    of one run [s]; ``quick`` (which baseline file the suite compares against, informational)."""

    name: str
    argv: tuple[str, ...]
    timeout_s: float
    quick: bool = True


def verify_suite(quick: bool = True, timeout_s: float | None = None, seed: int | None = None) -> Suite:
    """``jetcub verify [--quick]`` with one worker process (the campaign runs the mutants in
    parallel instead)."""
    argv = ["-m", "verification.cli", "verify", "--no-progress", "--jobs", "1", "--out", "{out}"]
    if quick:
        argv.insert(3, "--quick")
    if seed is not None:
        argv += ["--seed", str(seed)]
    return Suite("jetcub verify --quick" if quick else "jetcub verify", tuple(argv),
                 float(timeout_s or (1800.0 if quick else 7200.0)), quick)


@dataclass(frozen=True)
class MutantRun:
    """One job of the campaign: the suite on the snapshot with ``mutant`` applied (None: the
    unmodified code, name ``baseline``); outputs kept in ``out_dir``."""

    name: str
    mutant: Mutant | None
    suite: Suite
    snapshot: str
    out_dir: str
    extra_env: tuple[tuple[str, str], ...] = field(default=())


def snapshot_sources(dest: str | Path, root: str | Path = SOURCE_ROOT) -> Path:
    """Copy the packages under ``root`` into ``dest`` (created): the sources every run of a
    campaign copies from. Caches, builds and compiled files are left out."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    for pkg in PACKAGES:
        shutil.copytree(Path(root) / pkg, dest / pkg, ignore=_IGNORE, dirs_exist_ok=False)
    return dest


def source_digest(root: str | Path) -> str:
    """SHA-256 over the relative paths and bytes of every file under ``root`` (sorted)."""
    h = hashlib.sha256()
    for p in sorted(Path(root).rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def _prune(out: Path) -> None:
    for p in out.iterdir():
        if p.name in KEEP:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


def _env(copy: Path, cache: Path, extra: tuple[tuple[str, str], ...]) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["JETCUB_CACHE"] = str(cache)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env.update(dict(extra))
    return env


def _run_group(argv: list[str], cwd: Path, env: dict, log: Path, timeout_s: float) -> tuple[int | None, float]:
    """Run ``python argv`` in its own process group, output to ``log``; (exit code or None on
    timeout, wall time [s]). On timeout the whole group is killed."""
    t0 = time.perf_counter()
    with open(log, "ab") as out:
        proc = subprocess.Popen([sys.executable, *argv], cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            rc = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
            rc = None
        except BaseException:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
            raise
        finally:  # the suite's own workers must not outlive it (a crashed suite may leave some)
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
    return rc, time.perf_counter() - t0


def prepare_copy(snapshot: str | Path, mutant: Mutant | None, dest: str | Path) -> Path:
    """A copy of ``snapshot`` in ``dest`` with ``mutant`` applied (None: unmodified)."""
    dest = Path(dest)
    for pkg in PACKAGES:
        shutil.copytree(Path(snapshot) / pkg, dest / pkg, ignore=_IGNORE)
    if mutant is not None:
        apply(mutant, dest)
    return dest


def check_imports(copy: Path, env: dict) -> list[str]:
    """Problems if the subprocess would import a package from anywhere but ``copy``."""
    res = subprocess.run([sys.executable, "-c", _CHECK_IMPORTS, *PACKAGES], cwd=copy, env=env, capture_output=True,
                         text=True, timeout=120, check=False)
    if res.returncode != 0:
        return [f"the import check failed: {res.stderr.strip()[-500:]}"]
    origins = json.loads(res.stdout)
    return [f"{p} is imported from {o}, not from the copy {copy}" for p, o in origins.items()
            if not o or not Path(o).resolve().is_relative_to(copy.resolve())]


def read_verdicts(path: Path) -> dict | None:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get("requirements"), list):
        return None
    return doc


def run_mutant(job: MutantRun, prune: bool | None = None) -> dict:
    """Run ``job.suite`` on the snapshot with ``job.mutant`` applied (module docstring). Returns
    {name, status (ran | timeout | crashed | setup-failed), exit_code, wall_s, verdicts: {id:
    {status, measured, value}}, log (the output's tail), out_dir}. ``prune`` (default: for a
    mutant, not for the baseline) deletes every output but KEEP."""
    out = Path(job.out_dir)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    log = out / "suite.log"
    base = {"name": job.name, "mutant": job.mutant.as_dict() if job.mutant else None, "suite": job.suite.name,
            "out_dir": str(out), "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
    tmp = Path(tempfile.mkdtemp(prefix=f"jetcub-mutant-{job.name}-"))
    try:
        try:
            copy = prepare_copy(job.snapshot, job.mutant, tmp / "src")
        except Exception as exc:  # noqa: BLE001 - reported: the mutant could not be applied
            return {**base, "status": "setup-failed", "exit_code": None, "wall_s": 0.0, "verdicts": {},
                    "log": f"{type(exc).__name__}: {exc}"}
        (tmp / "cache").mkdir()
        env = _env(copy, tmp / "cache", job.extra_env)
        problems = check_imports(copy, env)
        if problems:
            return {**base, "status": "setup-failed", "exit_code": None, "wall_s": 0.0, "verdicts": {},
                    "log": "; ".join(problems)}
        argv = [a.replace("{out}", str(out)) for a in job.suite.argv]
        rc, wall = _run_group(argv, copy, env, log, job.suite.timeout_s)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    doc = read_verdicts(out / "verdicts.json")
    if (job.mutant is not None) if prune is None else prune:
        _prune(out)
    try:
        tail = log.read_text(encoding="utf-8", errors="replace")[-4000:]
    except OSError:
        tail = ""
    status = "timeout" if rc is None else ("ran" if doc is not None else "crashed")
    verdicts = {} if doc is None else {
        r["id"]: {"status": r.get("status"), "measured": r.get("measured"), "value": r.get("value")}
        for r in doc["requirements"] if isinstance(r, dict) and "id" in r}
    return {**base, "status": status, "exit_code": rc, "wall_s": wall, "verdicts": verdicts, "log": tail,
            "provenance": (doc or {}).get("provenance", {})}


def classify(baseline: dict, result: dict) -> dict:
    """The mutant's entry of mutants.json: ``killed`` (bool), ``killed_by`` [{id, status,
    measured, value, baseline_measured, baseline_value}], ``statuses`` {id: status on the mutant}
    (module docstring: the kill criterion)."""
    passing = {rid: v for rid, v in baseline["verdicts"].items() if v["status"] == "pass"}
    statuses, killed_by = {}, []
    for rid, b in passing.items():
        v = result["verdicts"].get(rid)
        if result["status"] != "ran" or v is None:
            why = {"timeout": f"the suite did not finish within its time limit ({result.get('wall_s', 0):.0f} s)",
                   "crashed": "the suite crashed (no verdicts.json)",
                   "setup-failed": "the mutant could not be set up"}.get(result["status"], "no verdict")
            v = {"status": "error", "measured": f"not measured: {why}", "value": None}
        statuses[rid] = v["status"]
        if v["status"] in ("fail", "error"):
            killed_by.append({"id": rid, "status": v["status"], "measured": v["measured"], "value": v["value"],
                              "baseline_measured": b["measured"], "baseline_value": b["value"]})
    m = result.get("mutant") or {}
    return {"name": result["name"], "group": m.get("group", ""), "file": m.get("file", ""),
            "models": m.get("models", ""), "run": result["status"], "killed": bool(killed_by),
            "killed_by": killed_by, "statuses": statuses, "wall_s": result.get("wall_s"),
            "exit_code": result.get("exit_code"),
            "log": result["log"] if result["status"] != "ran" else ""}


def kill_matrix(baseline: dict, entries: list[dict]) -> dict:
    """Summary over the classified mutants: the requirements passing on the baseline (the matrix's
    columns, registry order as in the baseline's verdicts), per requirement the mutants it kills,
    the requirements that kill nothing, the survivors and the mutation score killed/total."""
    columns = [rid for rid, v in baseline["verdicts"].items() if v["status"] == "pass"]
    kills = {rid: [e["name"] for e in entries if any(k["id"] == rid for k in e["killed_by"])] for rid in columns}
    killed = [e["name"] for e in entries if e["killed"]]
    only_baseline = [e["name"] for e in entries if e["killed"] and
                     all(k["id"].startswith("BASELINE-") for k in e["killed_by"])]
    n = len(entries)
    return {"requirements": columns, "kills": kills, "kills_nothing": [r for r in columns if not kills[r]],
            "killed": killed, "survived": [e["name"] for e in entries if not e["killed"]],
            "killed_only_by_baseline": only_baseline, "total": n,
            "score": (len(killed) / n) if n else None,
            "score_without_baseline": ((len(killed) - len(only_baseline)) / n) if n else None,
            "baseline_not_passing": {rid: v["status"] for rid, v in baseline["verdicts"].items()
                                     if v["status"] != "pass"}}


def subset_suite(runs: dict[str, float], requirements: Sequence[str], timeout_s: float = 600.0) -> Suite:
    """The small suite of :mod:`verification.pipeline.mutants.subset`: ``requirements`` measured
    on the short ``runs`` {scenario: seconds} (for the machinery's own tests)."""
    argv = ["-m", "verification.pipeline.mutants.subset", "--out", "{out}", "--requirements", ",".join(requirements)]
    for name, secs in runs.items():
        argv += ["--run", f"{name}:{secs:g}"]
    label = ", ".join(requirements) + " on " + ", ".join(f"{n} {s:g} s" for n, s in runs.items())
    return Suite(f"subset ({label})", tuple(argv), float(timeout_s), True)


def plan_campaign(mutants: list[Mutant], suite: Suite, out_dir: str | Path, snapshot: str | Path) -> list[MutantRun]:
    """The baseline run (the unmodified snapshot, outputs in ``out_dir/baseline``, kept whole) and
    one run per mutant (``out_dir/mutants/<name>``, pruned)."""
    out = Path(out_dir)
    jobs = [MutantRun(BASELINE, None, suite, str(snapshot), str(out / BASELINE))]
    jobs += [MutantRun(m.name, m, suite, str(snapshot), str(out / "mutants" / m.name)) for m in mutants]
    return jobs


def job_keys(jobs: list[MutantRun], snapshot_digest: str) -> list[str]:
    """Stable store keys: the suite, the mutant's fields and the snapshot's content (not its
    temporary path), so a re-run of the same campaign on the same sources reuses finished runs."""
    out = []
    for j in jobs:
        m = json.dumps(j.mutant.as_dict() if j.mutant else None, sort_keys=True)
        out.append(hashlib.sha256("\0".join([j.suite.name, " ".join(j.suite.argv), j.name, m, snapshot_digest,
                                             j.out_dir]).encode()).hexdigest()[:32])
    return out



class MutantsError(RuntimeError):
    """The campaign could not produce a kill matrix (the unmodified code's run did not complete)."""


def _kept(job: MutantRun, result) -> bool:
    """A stored result is reused only while the run's kept verdicts are still on disk."""
    return isinstance(result, dict) and "error" not in result and Path(job.out_dir, "verdicts.json").is_file() \
        == (result.get("status") == "ran")


def _as_result(job: MutantRun, r) -> dict:
    """An executor error result (the job raised, timed out, or killed its worker) as a crashed run."""
    if isinstance(r, dict) and "verdicts" in r:
        return r
    msg = r.get("error", repr(r)) if isinstance(r, dict) else repr(r)
    return {"name": job.name, "mutant": job.mutant.as_dict() if job.mutant else None, "suite": job.suite.name,
            "out_dir": job.out_dir, "status": "crashed", "exit_code": None, "wall_s": None, "verdicts": {},
            "log": f"the executor reported: {msg}"}


def run_campaign(mutants: list[Mutant], suite: Suite, out_dir: str | Path, executor: Executor,
                 root: str | Path = SOURCE_ROOT, note: Callable[[str], None] | None = None) -> dict:
    """The baseline run and one run per mutant on ``executor`` (its ``map``), from one snapshot of
    the packages under ``root``; the mutants.json document (not written: :func:`write_outputs`).
    Raises CatalogError when a mutant does not apply to the snapshot, MutantsError when the
    baseline run did not complete."""
    from verification.pipeline.mutants.catalog import CatalogError, check_catalog

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="jetcub-snapshot-"))
    try:
        snapshot = snapshot_sources(tmp / "src", root)
        problems = check_catalog(mutants, snapshot)
        if problems:
            raise CatalogError("\n".join(problems))
        digest = source_digest(snapshot)
        jobs = plan_campaign(mutants, suite, out, snapshot)
        if note:
            note(f"{len(mutants)} mutant(s) and the unmodified code, each running {suite.name} "
                 f"on {executor.describe()}")
        raw = executor.map(run_mutant, jobs, keys=[f"{j.name}@{k}" for j, k in zip(jobs, job_keys(jobs, digest))],
                           reusable=_kept, label="mutants")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    results = [_as_result(j, r) for j, r in zip(jobs, raw)]
    baseline, runs = results[0], results[1:]
    if baseline["status"] != "ran":
        raise MutantsError(f"the suite did not complete on the unmodified code ({baseline['status']}); see "
                           f"{Path(baseline['out_dir']) / 'suite.log'}:\n{baseline.get('log', '')[-2000:]}")
    entries = [classify(baseline, r) for r in runs]
    matrix = kill_matrix(baseline, entries)
    wall = time.perf_counter() - t0
    score = matrix["score"]
    return {
        "schema": "jetcub-mutants/1", "suite": suite.name, "suite_argv": list(suite.argv),
        "summary": matrix,
        "baseline": {"out_dir": (str(Path(baseline["out_dir"]).relative_to(out))
                                 if Path(baseline["out_dir"]).is_relative_to(out) else baseline["out_dir"]),
                     "wall_s": baseline["wall_s"], "exit_code": baseline["exit_code"],
                     "verdicts": baseline["verdicts"]},
        "mutants": entries,
        "provenance": {"started": started, "duration_s": wall, "mutation_score": score,
                       "mutation_score_without_baseline": matrix["score_without_baseline"],
                       "killed": len(matrix["killed"]), "total": matrix["total"], "sources_sha256": digest,
                       "suite_provenance": baseline.get("provenance", {}),
                       "executor": executor.provenance() if hasattr(executor, "provenance") else None},
    }


def matrix_section(doc: dict) -> dict:
    """The results-bundle ``mutants`` section (reports/mutants.py) of a mutants.json document."""
    s = doc["summary"]
    cols = s["requirements"]
    rows = [{"name": e["name"], "group": e["group"], "file": e["file"], "models": e["models"], "killed": e["killed"],
             "run": e["run"], "wall_s": e["wall_s"], "statuses": {c: e["statuses"].get(c, "error") for c in cols},
             "killed_by": [{"id": k["id"], "status": k["status"], "measured": str(k["measured"] or "")}
                           for k in e["killed_by"]]} for e in doc["mutants"]]
    return {"suite": doc["suite"], "score": s["score"], "score_without_baseline": s["score_without_baseline"],
            "requirements": cols, "kills_nothing": s["kills_nothing"], "wall_s": doc["provenance"]["duration_s"],
            "rows": rows}


def write_outputs(doc: dict, out_dir: str | Path) -> dict[str, Path]:
    """``out_dir/mutants.json`` and — from the baseline run's results — ``out_dir/verdicts.json``
    (the unmodified code's verdicts, the mutation score in their provenance), ``results.json`` and
    ``report.html`` with the kill-matrix section (``jetcub report out_dir`` re-renders it).
    Every file written atomically."""
    import dataclasses

    from reports.bundle import load_bundle, write_results
    from reports.html import render_report
    from reports.mutants import parse_mutants
    from reports.validation import SchemaError, _Checker
    from verification.pipeline.verify_outputs import write_json

    out = Path(out_dir)
    paths = {"mutants.json": out / "mutants.json"}
    write_json(paths["mutants.json"], doc)
    base = out / doc["baseline"]["out_dir"]
    if not (base / "results.json").is_file():
        return paths
    c = _Checker()
    km = parse_mutants(matrix_section(doc), c)
    if km is None:
        raise SchemaError("mutants", c.problems)
    bundle = load_bundle(base / "results.json")
    prefix = Path(doc["baseline"]["out_dir"])
    prov = bundle.verdicts.provenance
    extra = {**dict(prov.extra), "mutation_score": doc["provenance"]["mutation_score"],
             "mutation_score_without_baseline": doc["provenance"]["mutation_score_without_baseline"],
             "mutants": "mutants.json", "mutants_suite": doc["suite"],
             "mutants_duration_s": doc["provenance"]["duration_s"]}
    reqs = tuple(dataclasses.replace(r, evidence=tuple(e if Path(e).is_absolute() else (prefix / e).as_posix()
                                                        for e in r.evidence)) for r in bundle.verdicts.requirements)
    verdicts = dataclasses.replace(bundle.verdicts, requirements=reqs,
                                   provenance=dataclasses.replace(prov, extra=extra))
    fmus = None if bundle.fmu_validation is None else tuple(
        dataclasses.replace(f, path=(prefix / f.path).as_posix()) for f in bundle.fmu_validation)
    exploration = bundle.exploration
    if exploration is not None and exploration.observations:
        exploration = dataclasses.replace(exploration, observations=(prefix / exploration.observations).as_posix())
    bundle = dataclasses.replace(bundle, verdicts=verdicts,
                                 mcap={k: (prefix / v).as_posix() for k, v in bundle.mcap.items()},
                                 fmu_validation=fmus, exploration=exploration, mutants=km)
    paths["results.json"] = write_results(bundle, out)
    paths["verdicts.json"] = out / "verdicts.json"
    paths["report.html"] = render_report(load_bundle(out / "results.json"), out)
    return paths


def run_in_copy(snapshot: str | Path, mutant: Mutant | None, argv: list[str], log: str | Path, timeout_s: float,
                seed_cache: str | Path | None = None, cache_dir: str | Path | None = None) -> int | None:
    """``python argv`` in a fresh copy of ``snapshot`` with ``mutant`` applied, isolated as a
    campaign run is (module docstring). The robot cache: ``cache_dir`` if given (kept), else a
    fresh one prefilled from ``seed_cache`` (only for sources the mutant cannot change). Its exit
    code, None on timeout; RuntimeError if the copy would not be what is imported."""
    tmp = Path(tempfile.mkdtemp(prefix=f"jetcub-copy-{mutant.name if mutant else BASELINE}-"))
    try:
        copy = prepare_copy(snapshot, mutant, tmp / "src")
        cache = Path(cache_dir) if cache_dir is not None else tmp / "cache"
        if cache_dir is None and seed_cache is not None and Path(seed_cache).is_dir():
            shutil.copytree(seed_cache, cache)
        cache.mkdir(parents=True, exist_ok=True)
        env = _env(copy, cache, ())
        problems = check_imports(copy, env)
        if problems:
            raise RuntimeError("; ".join(problems))
        rc, _ = _run_group(list(argv), copy, env, Path(log), timeout_s)
        return rc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
