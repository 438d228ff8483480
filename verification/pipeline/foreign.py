"""``jetcub verify --controller-fmu FILE.fmu`` and ``jetcub fmu check --interface FILE.fmu``: the
suite's requirements for a flight controller it did not build.

The FMU must honour the controller-FMU contract (docs/fmu-interface.md,
:mod:`verification.requirements.fmu_interface`); one that does not is rejected before anything
runs (:class:`NonConformingFmu`, every problem listed: the CLI's exit 2). Then, with the FMU in
the loop (:mod:`verification.loops.foreign`: the suite's DART plant, its start states, its
references, Gauss-Seidel at 0.01 s):

- the scenarios: ``hover`` (10 s; its figures in the run summaries, the report and an MCAP),
  ``task1``-``task3`` full length (every task requirement), the chirp runs of FIG2 with the FMU in
  the task-based law's place against the suite's momentum-based baselines (with the random c0,
  c1 draws when the FMU has those parameters, else one run: a fixed-gain controller is
  deterministic), the c0 x c1 grid of STABLE-RANGE (only with c0, c1 parameters) and L1-COVERAGE's
  lambda_m trade-off (only with lambda_m);
- every requirement the FMU's outputs allow; the rest are ``n/a`` with the reason
  (:func:`verification.requirements.fmu_interface.not_applicable`: the missing outputs or
  parameters named). The suite's white-box checks of its shipped law (FMU-EQUIVALENT, L1-REDUCED,
  L1-LOCAL, EQ18A-INERTIA, LINEAR-ANALYSIS, PAPER-AS-PRINTED-*, ABLATION) are n/a: they say
  nothing about another controller. PLANT-ORACLE (the suite's plant: DART vs pinocchio) is
  judged; FMU-VALID validates the given FMU (both validators). An FMU without the reference
  inputs that rejects a scenario makes that scenario's requirements n/a, naming the rejection.
  The falsification search (about the shipped law's Lemma 1) does not run.
- provenance: the FMU's file hash, generation tool, GUID (``fmu_provenance``) under
  ``controller_fmu``; the FMU is copied into ``OUT/fmus/<sha256[:12]>/`` and flown from there (the
  evidence is the file that flew; a changed FMU never reuses stored job results).

The outputs are those of ``jetcub verify`` (verification/pipeline/verify.py), the same exit codes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
import shutil
import time
from collections.abc import Callable, Collection, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from verification.pipeline.campaign import Job, fig2_gains, run_job, summarize
from verification.pipeline.executor import make_executor, saved_files_exist
from verification.pipeline.verify import LOG_NAME, VerifyRun
from verification.pipeline.verify_checks import guarded, oracle_verdict
from verification.requirements import campaigns as cc
from verification.requirements import fmu_contract as fc
from verification.requirements import fmu_interface as fi
from verification.requirements.registry import REQUIREMENTS, Verdict

if TYPE_CHECKING:
    from reports.trace import Trace
    from verification.pipeline.executor import Executor

#: the scenario of the hover run (its figures only: no requirement of the registry judges it)
HOVER = "hover"
TASK_REQUIREMENTS = ("TASK1-COM", "TASK2-COM", "TASK3-COM", "TASK-ATTITUDE", "INPUT-BOUNDS", "THRUST-LIMITS",
                     "THRUST-SATURATION", "JOINT-SATURATION", "INERTIA-DRIFT", "RANK-A-BBAR", "SV-JW",
                     "L1-CLOSED-LOOP", "L1-COVERAGE")


class NonConformingFmu(ValueError):
    """The FMU does not honour the controller-FMU contract; ``problems`` lists every departure."""

    def __init__(self, fmu_path: str | Path, problems: list[str]):
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{Path(fmu_path).name} does not conform to the controller-FMU contract "
                         f"(docs/fmu-interface.md): {len(self.problems)} problem(s)\n{lines}")


def robot_names(urdf: str | Path | None = None) -> tuple[list[str], list[str]]:
    """The robot's controlled joints and jets (the names the contract's variables carry)."""
    from controller.model import RobotModel
    from verification.robot.urdf import urdf_path

    model = RobotModel(urdf or urdf_path())
    return list(model.joint_names), [j.name for j in model.jets]


def interface_report(fmu_path: str | Path, validators: bool = True) -> dict:
    """What ``jetcub fmu check --interface`` prints: {file, problems (the contract's), validators
    ({fmpy/fmutool problems} or None), conforms, reference ('inputs' | 'parameter' | None),
    optional (row -> present), not_applicable (requirement -> reason), provenance}."""
    from verification.requirements.fmu_checks import check_fmu

    path = Path(fmu_path)
    J, K = robot_names()
    problems = fi.check_interface(path, J, K)
    out: dict[str, Any] = {"file": str(path), "problems": problems, "validators": None, "conforms": not problems,
           "reference": None, "optional": {}, "not_applicable": {}, "provenance": None}
    if validators and path.is_file():
        out["validators"] = check_fmu(path)
        out["conforms"] = out["conforms"] and not out["validators"]
    try:
        out["optional"] = fi.available_optional(path, J, K)
        out["not_applicable"] = fi.not_applicable(path, True, J, K)
        out["reference"] = "inputs" if fi.has_reference_inputs(path) else (
            "parameter" if not any("reference" in p for p in problems) else None)
        out["provenance"] = fi.fmu_provenance(path)
    except ValueError:  # the modelDescription cannot be read: the problems say why
        pass
    return out


def print_interface(rep: dict) -> None:
    """The report of :func:`interface_report`, for the terminal."""
    name = Path(rep["file"]).name
    n = len(rep["problems"])
    print(f"{name}: {'conforms to' if not n else f'{n} problem(s) with'} the controller-FMU contract "
          "(docs/fmu-interface.md)")
    for p in rep["problems"]:
        print(f"  - {p}")
    if rep["validators"] is not None:
        v = rep["validators"]
        print(f"FMI 2.0 validators (fmpy validate_fmu, fmutool -check): {len(v) or 'no'} problem(s)")
        for p in v:
            print(f"  - {p}")
    if rep["provenance"]:
        p = rep["provenance"]
        print(f"modelName {p['modelName']}, GUID {p['guid']}, generated by {p['generationTool']}, "
              f"sha256 {p['sha256']}")
    if rep["reference"] == "inputs":
        print("scenario: the reference inputs (the suite feeds its reference at every step: every scenario)")
    elif rep["reference"] == "parameter":
        print(f"scenario: the parameter 'reference' (the suite sets it to {', '.join(fc.BUILT_IN_REFERENCES)}; "
              "a scenario the FMU rejects makes its requirements n/a)")
    if rep["optional"]:
        have = [r for r, ok in rep["optional"].items() if ok]
        lack = [r for r, ok in rep["optional"].items() if not ok]
        print(f"optional output rows present ({len(have)}): {', '.join(have) or 'none'}")
        print(f"optional output rows absent ({len(lack)}): {', '.join(lack) or 'none'}")
    if rep["not_applicable"]:
        print(f"requirements n/a for this FMU ({len(rep['not_applicable'])} of {len(REQUIREMENTS)}):")
        for rid, why in rep["not_applicable"].items():
            print(f"  {rid:<23} {why}")


# --- the jobs -------------------------------------------------------------------------------------

def run_foreign_job(job: Job) -> dict:
    """One run of a controller FMU of the contract (verification.pipeline.campaign.run_job's
    ``job.foreign`` branch): its summary, or ``{"rejected": why}`` when the FMU rejected the scenario."""
    from controller.references import make_reference
    from plant.dart_plant import PlantConfig
    from verification.loops.foreign import ScenarioRejected, run_foreign
    from verification.requirements.figures import DURATIONS
    from verification.robot.urdf import urdf_path

    if job.controller_fmu is None:
        raise ValueError(f"{job.group} {job.key}: a foreign job flies a controller FMU (Job.controller_fmu)")
    duration = DURATIONS[job.scenario] if job.duration is None else job.duration
    t0 = time.perf_counter()
    try:
        trace = run_foreign(urdf_path(), make_reference(job.scenario), duration, PlantConfig(joint_mode=job.joint_mode),
                            record_links=job.record_links, controller_fmu=job.controller_fmu,
                            parameters=dict(job.gains))
    except ScenarioRejected as exc:
        return {"group": job.group, "key": job.key, "scenario": job.scenario, "controller": job.label or job.controller,
                "gains": job.gains, "rejected": str(exc)}
    return summarize(trace, job, time.perf_counter() - t0)


def plan_foreign(out_dir: Path, quick: bool, seed: int, fmu: Path, label: str, parameters: Collection[str]
                 ) -> list[Job]:
    """Every job of a --controller-fmu run (module docstring); ``parameters``: the FMU's parameter names."""
    from controller.paper import FIG2_EXPERIMENTS
    from verification.pipeline.campaign import LAMBDA_M_TRADEOFF, QUICK, STABLE_C0, STABLE_C1

    out_dir, fmu_file = Path(out_dir), str(fmu)

    def mine(group: str, key: str, scenario: str, duration: float | None = None, gains: dict | None = None,
             **kw: Any) -> Job:
        return Job(group, key, scenario, label, duration, dict(gains or {}), controller_fmu=fmu_file, label=label,
                   foreign=True, **kw)

    jobs = [mine("hover", HOVER, HOVER, save=str(out_dir / "traces" / f"{HOVER}.npz"), record_links=True)]
    jobs += [mine("task", n, n, save=str(out_dir / "traces" / f"{n}.npz"), record_links=True)
             for n in ("task1", "task2", "task3")]
    gains = "c0" in parameters and "c1" in parameters
    n_fig2, chirp_len = (QUICK["fig2_runs"], QUICK["chirp"]) if quick else (FIG2_EXPERIMENTS, None)
    for i, g in enumerate(fig2_gains(seed, n_fig2)):
        if gains or i == 0:  # a controller without c0, c1: one (deterministic) run; the first one's Trace for
            # REFERENCES (traces/chirp.npz, as in jetcub's own run)
            jobs.append(mine("fig2", f"{label}/{i}", "chirp", chirp_len,
                             {"c0": g["c0"], "c1": g["c1"]} if gains else {},
                             save=str(out_dir / "traces" / "chirp.npz") if i == 0 else None))
        for base, (kind, extra) in cc.FIG2_CONTROLLERS.items():
            if base != cc.SUBJECT:
                jobs.append(Job("fig2", f"{base}/{i}", "chirp", kind, chirp_len, dict({"c2": g["c2"]}, **extra),
                                label=base))
    if gains:
        c0s, c1s = ((30.0, 75.0, 150.0), (30.0, 75.0, 150.0)) if quick else (STABLE_C0, STABLE_C1)
        for c0 in c0s:
            for c1 in c1s:
                jobs.append(mine("stable", f"{label}/{c0:g}/{c1:g}", "chirp", QUICK["stable"] if quick else None,
                                 {"c0": c0, "c1": c1}))
    if "lambda_m" in parameters and gains:
        for lm in LAMBDA_M_TRADEOFF:
            jobs.append(mine("tradeoff", f"task1/lambda_m={lm:g}", "task1", QUICK["printed"] if quick else None,
                             {"lambda_m": lm}))
    return jobs


def _cost(job: Job) -> float:
    from verification.requirements.figures import DURATIONS

    return job.duration or DURATIONS[job.scenario]


def _na(rid: str, reason: str) -> Verdict:
    return Verdict(rid, "n/a", f"not applicable: {reason}", reason=reason)


_NO_ROW = re.compile(r"^the Trace has no row '([^']+)'$")


def _stl_unreadable(v: Verdict, absent: dict[str, str]) -> Verdict:
    """A task verdict whose STL cross-check is an error only because specs read rows the FMU does not
    output (``absent``: row -> its outputs): the Python figures' verdict (they count a missing QP
    tolerance as 0 and leave a missing qp_status out, docs/fmu-interface.md), the unreadable specs
    named. Any other STL error stays an error."""
    d = v.details or {}
    py = d.get("python_status")
    errs = [r for r in d.get("stl") or [] if r.get("status") == "error"]
    if v.status != "error" or d.get("stl_status") != "error" or py not in ("pass", "fail", "info") or not errs:
        return v
    rows: list[str] = []
    for r in errs:
        m = _NO_ROW.match(str(r.get("reason", "")))
        if m is None or m.group(1) not in absent:
            return v
        rows.append(m.group(1))
    specs = sorted({str(r.get("spec", "?")) for r in errs})
    outputs = ", ".join(dict.fromkeys(absent[r] for r in rows))
    note = (f"; STL specs {', '.join(specs)} not evaluated: they read rows the controller FMU does not output "
            f"({outputs}) — judged by the Python figures")
    return dataclasses.replace(v, status=py, reason="", measured=f"{v.measured}{note}")


class ForeignVerifyRun(VerifyRun):
    """A ``jetcub verify`` run (verification.pipeline.verify.VerifyRun) for the controller FMU
    ``fmu``: the stages the module docstring lists."""

    def __init__(self, out: Path, quick: bool, jobs: int, seed: int, progress: bool, executor: Executor | None,
                 fmu: str | Path):
        super().__init__(out, quick, jobs, seed, progress, executor)
        self.source = Path(fmu)
        self.use_fmu = True
        self.rejected: dict[str, str] = {}

    # --- the stages ------------------------------------------------------------------------
    def fmus(self) -> str:
        """The FMU copied into OUT/fmus/<sha>/; FMU-VALID (both validators on it), FMU-EQUIVALENT n/a."""
        from reports.atomic import atomic_path
        from verification.requirements.fmu_checks import check_fmu

        self.prog.note(f"checking the controller FMU {self.source.name}")
        sha = hashlib.sha256(self.source.read_bytes()).hexdigest()
        self.fmu = self.out / "fmus" / sha[:12] / self.source.name
        if not self.fmu.is_file() or hashlib.sha256(self.fmu.read_bytes()).hexdigest() != sha:
            self.fmu.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(self.fmu) as tmp:
                shutil.copyfile(self.source, tmp)
        from verification.loops.foreign import fmu_label

        self.label = fmu_label(self.fmu)
        J, K = robot_names()
        self.na = fi.not_applicable(self.fmu, True, J, K)
        from fmpy import read_model_description

        md = read_model_description(str(self.fmu), validate=False)
        self.parameters = {v.name for v in md.modelVariables if v.causality == "parameter"}
        rel = str(self.fmu.relative_to(self.out))
        self.fmu_info[self.fmu.name] = {"path": rel, "sha256": sha, "problems": []}
        self.verdicts += guarded(("FMU-VALID",), self._valid, check_fmu, rel)
        self.verdicts.append(_na("FMU-EQUIVALENT", self.na["FMU-EQUIVALENT"]))
        return str(self.fmu)

    def _valid(self, check_fmu: Callable[[Path], list[str]], rel: str) -> Verdict:
        problems = check_fmu(self.fmu)
        self.fmu_info[self.fmu.name]["problems"] = problems
        return Verdict("FMU-VALID", "pass" if not problems else "fail",
                       f"{len(problems)} problem(s) in {self.fmu.name} by fmpy validate_fmu and fmutool -check; 0 "
                       "departures from the controller-FMU contract (docs/fmu-interface.md)", float(len(problems)),
                       [(self.fmu.name, p, "no problem") for p in problems], len(problems), [rel],
                       {"problems": {self.fmu.name: problems}, "contract_problems": []})

    def campaign(self, controller_fmu: str | Path | None) -> None:
        if controller_fmu is None:
            raise ValueError("a --controller-fmu run needs its controller FMU (the fmus stage returns it)")
        job_list = plan_foreign(self.out, self.quick, self.seed, Path(controller_fmu), self.label, self.parameters)
        executor = self._executor()
        self.prog.note(f"{len(job_list)} closed-loop runs ({self.label} in the loop) on {executor.describe()}")
        self.results = executor.map(run_job, job_list, cost=_cost, reusable=saved_files_exist,
                                    label="closed-loop runs")
        self.rejected = {r["scenario"]: r["rejected"] for r in self.results if "rejected" in r}
        for why in dict.fromkeys(self.rejected.values()):
            self.prog.note(why)

    def task_verdicts(self) -> dict[str, Trace]:
        from reports.trace import Trace

        hover = [r for r in self.results if r["group"] == "hover"]
        rejected = [r for r in self.results if "rejected" in r]
        self.results = [r for r in self.results if "rejected" not in r and r["group"] != "hover"]
        n0 = len(self.verdicts)
        traces = super().task_verdicts()
        absent = {row: out for tr in traces.values() for row, out in (tr.meta.get("absent_rows") or {}).items()}
        self.verdicts[n0:] = [_stl_unreadable(v, absent) for v in self.verdicts[n0:]]
        self._apply_na(n0, TASK_REQUIREMENTS)
        self.results += hover + rejected
        for r in hover:  # the hover run: in the report, an MCAP and the summaries, judged by no requirement
            if "trace" in r and "error" not in r:
                self.tasks[HOVER], self.traces[HOVER] = r, Trace.load(r["trace"])
                self.evidence[HOVER] = [str(Path(r["trace"]).relative_to(self.out))]
        return traces

    def _reasons(self, rids: Iterable[str]) -> dict[str, str]:
        """{requirement: why n/a}: the contract's (not_applicable) and the scenarios the FMU rejected."""
        out = {rid: self.na[rid] for rid in rids if rid in self.na}
        for rid in rids:
            need = fc.REQUIREMENT_NEEDS[rid]
            hit = [self.rejected[s] for s in need.scenarios if s in self.rejected]
            if hit and rid not in out:
                out[rid] = "; ".join(dict.fromkeys(hit))
        return out

    def _apply_na(self, n0: int, rids: Iterable[str]) -> None:
        """The verdicts from index n0 on whose requirement is n/a for this FMU, replaced by n/a."""
        why = self._reasons(rids)
        self.verdicts[n0:] = [_na(v.id, why[v.id]) if v.id in why else v for v in self.verdicts[n0:]]
        have = {v.id for v in self.verdicts}
        self.verdicts += [_na(rid, r) for rid, r in why.items() if rid not in have]

    def campaign_verdicts(self) -> None:
        n0 = len(self.verdicts)
        why = self._reasons(("FIG2-COMPARISON", "STABLE-RANGE"))
        if "FIG2-COMPARISON" not in why:
            fig2 = self.bundle_extra["fig2_summary"] = cc.fig2_summary(self.results, self.label)
            self.verdicts += guarded(("FIG2-COMPARISON",), cc.check_fig2, fig2)
        if "STABLE-RANGE" not in why:
            stable = self.bundle_extra["stable_summary"] = cc.stable_summary(self.results, self.label)
            self.verdicts += guarded(("STABLE-RANGE",), cc.check_stable, stable)
        self._apply_na(n0, ("FIG2-COMPARISON", "STABLE-RANGE", "PAPER-AS-PRINTED-TASK1", "PAPER-AS-PRINTED-TASK2",
                            "PAPER-AS-PRINTED-TASK3", "ABLATION"))
        self.bundle_extra["ablation"] = {}

    def analysis_verdicts(self) -> None:
        self.prog.note("plant oracle (the suite's white-box checks of its own law are n/a)")
        n0 = len(self.verdicts)
        self.verdicts += guarded(("PLANT-ORACLE",), oracle_verdict, 5 if self.quick else 20, self.seed)
        self._apply_na(n0, ("L1-REDUCED", "L1-LOCAL", "EQ18A-INERTIA", "LINEAR-ANALYSIS", "PLANT-ORACLE"))

    def exploration(self) -> None:
        """The falsification search is about the shipped law (its Lemma 1 margin): not run."""

    def not_applicable_rest(self) -> None:
        """Every other requirement the contract says is n/a for this FMU (e.g. the robustness sweeps of
        jetcub's own controllers): n/a, the reason given. (One it does not: error, "no check produced a
        result", as in every run.)"""
        have = {v.id for v in self.verdicts}
        self.verdicts += [_na(r.id, self.na[r.id]) for r in REQUIREMENTS if r.id not in have and r.id in self.na]

    def provenance(self) -> dict:
        p = super().provenance()
        p.update(tasks_via_fmu=True, foreign_controller=True,
                 controller_fmu=dict(fi.fmu_provenance(self.fmu), path=str(self.fmu.relative_to(self.out))))
        return p


def check_conforms(fmu_path: str | Path) -> None:
    """Raise :class:`NonConformingFmu` (every problem listed) unless the FMU honours the contract;
    a missing file is one problem."""
    J, K = robot_names()
    problems = fi.check_interface(fmu_path, J, K)
    if problems:
        raise NonConformingFmu(fmu_path, problems)


def run_verify_foreign(fmu_path: str | Path, out_dir: str | Path, quick: bool = False, jobs: int = 2,
                       seed: int = 20261213, progress: bool = True, junit: str | Path | None = None,
                       executor: Executor | None = None, specs: Iterable[str | Path] = ()) -> dict:
    """``jetcub verify --controller-fmu FILE``: the verdicts document (verify.run_verify's outputs).
    Raises :class:`NonConformingFmu` before anything is written when the FMU departs from the
    contract. ``executor``, ``specs``: as verify.run_verify."""
    from verification.requirements import stl_verdicts

    check_conforms(fmu_path)
    user_specs, sources = stl_verdicts.read_spec_files(specs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / LOG_NAME).unlink(missing_ok=True)
    own = executor is None
    executor = make_executor("local", jobs=jobs, out_dir=out, progress=progress) if executor is None else executor
    run = ForeignVerifyRun(out, quick, jobs, seed, progress, executor, fmu_path)
    run.user_specs, run.spec_sources = user_specs, sources
    try:
        cfmu = run.timed("fmus", run.fmus)
        run.timed("campaign", run.campaign, cfmu)
        run.timed("task verdicts", run.task_verdicts)
        run.timed("campaign verdicts", run.campaign_verdicts)
        run.timed("analyses", run.analysis_verdicts)
        run.not_applicable_rest()
        return run.timed("documents", run.write_all, junit)
    except BaseException as exc:
        run.crashed(exc)
        raise
    finally:
        if own:
            executor.close()


def hover_summary(out_dir: str | Path) -> str | None:
    """One line on the hover run of a --controller-fmu run (OUT/campaign.json), or None."""
    import json

    path = Path(out_dir) / "campaign.json"
    if not path.is_file():
        return None
    runs = [r for r in json.loads(path.read_text()).get("runs", []) if r.get("group") == "hover"]
    if not runs:
        return None
    r = runs[0]
    if "error" in r or "rejected" in r:
        return f"hover: not flown — {r.get('error') or r.get('rejected')}"
    figs = {f["id"]: f for f in r["figures"]}
    failed = [f["id"] for f in r["figures"] if f["status"] in ("fail", "error")]
    com, rot = figs.get("HOVER-COM", {}).get("measured"), figs.get("HOVER-ROT-RMS", {}).get("measured")
    verdict = "FAIL " + ", ".join(failed) if failed else "PASS"
    return (f"hover ({r['simulated_s']:.0f} s, not a registry requirement): {verdict}"
            f" — CoM error max {1e3 * com:.3g} mm, rotation RMS {np.degrees(rot):.3g}°"
            if com is not None and rot is not None else f"hover: {verdict}")
