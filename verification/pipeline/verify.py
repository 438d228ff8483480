"""``jetcub verify``: compute every requirement, write the evidence and the verdicts.

Output directory layout (every file written to a temporary name and renamed):

  verdicts.json       the verdicts (reports/verdicts.py), with ``summary`` counts and ``exit_code``
  requirement_details.json  per requirement: violations (time, value, bound) and the measured details
  results.json        the bundle the report renders (traces, Fig. 2, stable range, exploration, FMUs)
  campaign.json       every run's summary
  traces/<task>.npz   the full Trace of each task
  <task>.mcap         one Foxglove MCAP per task run (reports/mcap_writer.py), /verdicts included, and the
                      channels of docs/mcap-schema.md: /qp/solution, /plant/clips, /robustness/<spec id>
  report.html         the self-contained report (reports/html.py)
  junit.xml           the requirements as JUnit test cases (with --junit)
  verify.log          written when the run stopped on an exception: its traceback

Every stage is guarded: a check that raises gives its requirements status ``error`` (with the
exception as the reason), an evidence file that cannot be written is listed in
``outputs_failed``, and an exception outside any stage still leaves verdicts.json with
everything measured so far (the rest ``error``) before it propagates.

Exit code (CLI): 0 every requirement passes, 1 one fails, 2 usage/configuration error,
3 any ``error`` or an output that could not be written.
"""

from __future__ import annotations

import datetime as _dt
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controller import numerics
from reports.atomic import atomic_write_text
from verification.pipeline.campaign import plan, run_job
from verification.pipeline.executor import ExecutorError, make_executor, saved_files_exist
from verification.pipeline.verify_checks import (
    _coverage,
    guarded,
    linear_verdict,
    oracle_verdict,
    reduced_loop_verdicts,
    stl_merged,
    stl_user_verdicts,
)
from verification.pipeline.verify_outputs import (
    _git_commit,
    _packages,
    fig2_bundle,
    mcap_channels,
    stable_bundle,
    suite_version,
    write_json,
    write_junit,
)
from verification.requirements import baselines, references, stl_verdicts
from verification.requirements import campaigns as cc
from verification.requirements import tasks as checks
from verification.requirements.registry import (
    REQUIREMENTS,
    Verdict,
    error,
    verdicts_document,
)

if TYPE_CHECKING:
    from reports.trace import Trace
    from verification.pipeline.campaign import Job
    from verification.pipeline.executor import Executor
    from verification.requirements.stl import Spec

LOG_NAME = "verify.log"


class Progress:
    """One-line progress on stderr (a bar when stderr is a terminal, plain lines otherwise)."""

    def __init__(self, enabled: bool = True):
        self.enabled, self.t0 = enabled, time.perf_counter()
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int, what: str) -> None:
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        if self.tty:
            w = 30
            bar = "#" * int(w * done / total) + "-" * (w - int(w * done / total))
            sys.stderr.write(f"\r[{bar}] {done}/{total} {el:6.0f} s  {what[:40]:<40}")
            if done == total:
                sys.stderr.write("\n")
        else:
            sys.stderr.write(f"[{done}/{total}] {el:.0f} s {what}\n")
        sys.stderr.flush()

    def note(self, msg: str) -> None:
        if self.enabled:
            sys.stderr.write(("\n" if self.tty else "") + f"[{time.perf_counter() - self.t0:.0f} s] {msg}\n")
            sys.stderr.flush()


class VerifyRun:
    """The state of one ``jetcub verify`` run: what has been measured so far and the outputs."""

    def __init__(self, out: Path, quick: bool, jobs: int, seed: int, progress: bool, executor: Executor | None = None):
        self.out, self.quick, self.jobs, self.seed = out, quick, jobs, seed
        self.executor = executor  # every campaign of the run (verification.pipeline.executor)
        self.prog = Progress(progress)
        self.started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        self.t0 = time.perf_counter()
        self.verdicts: list[Verdict] = []
        self.outputs_failed: list[str] = []
        self.fmu_info: dict = {}
        self.results: list[dict] = []
        self.bundle_extra: dict = {}
        self.use_fmu = False
        #: the user's STL specs (--spec): Spec list, (path, text)
        self.user_specs: list[Spec] = []
        self.spec_sources: tuple[tuple[str, str], ...] = ()
        self.stage_seconds: dict[str, float] = {}

    def _executor(self) -> Executor:
        """The run's executor (every campaign stage needs one)."""
        if self.executor is None:
            raise ExecutorError("this verify run has no executor (verification.pipeline.executor): pass one")
        return self.executor

    # --- the stages ------------------------------------------------------------------------
    def fmus(self) -> str | None:
        """FMU-VALID, FMU-EQUIVALENT; the controller FMU's path if the tasks can fly with it."""
        self.prog.note("building and checking the FMUs")
        from verification.requirements import fmu_checks as fmu_check
        vs = guarded(("FMU-VALID", "FMU-EQUIVALENT"), fmu_check.verdicts, self.out, self.quick, self.fmu_info)
        self.verdicts += vs
        self.verdicts += guarded(("FMU-STATE",), fmu_check.state_verdict, self.out, self.quick)
        cfmu = fmu_check.controller_fmu_path(self.out)
        self.use_fmu = cfmu.is_file() and all(v.status == "pass" for v in vs)
        if not self.use_fmu:
            self.prog.note("the controller FMU is not usable: the tasks fly with the direct call (see FMU-VALID, "
                           "FMU-EQUIVALENT)")
        return str(cfmu) if self.use_fmu else None

    def campaign(self, controller_fmu: str | None) -> None:
        job_list = plan(self.out, self.quick, self.seed, controller_fmu, specs=self.spec_sources)
        executor = self._executor()
        self.prog.note(f"{len(job_list)} closed-loop runs on {executor.describe()}")
        self.results = executor.map(run_job, job_list, cost=_job_cost, reusable=saved_files_exist,
                                    label="closed-loop runs")

    def task_verdicts(self) -> dict[str, Trace]:
        from reports.trace import Trace

        tasks = {r["key"]: r for r in self.results if r["group"] == "task" and "error" not in r}
        failed = {r["key"]: r["error"] for r in self.results if r["group"] == "task" and "error" in r}
        for name, msg in failed.items():
            self.prog.note(f"{name} raised: {msg}")
        traces = {n: Trace.load(r["trace"]) for n, r in tasks.items() if r.get("trace")}
        evidence = {n: [str(Path(r["trace"]).relative_to(self.out))] for n, r in tasks.items() if r.get("trace")}
        self.verdicts += guarded(("REFERENCES",), references.verify_references, traces, evidence, self.results,
                                 self.out)
        if failed:  # a task that raised: its verdicts are errors, with the reason
            why = "; ".join(f"{n}: {m}" for n, m in failed.items())
            for rid in ("TASK1-COM", "TASK2-COM", "TASK3-COM", "TASK-ATTITUDE", "INPUT-BOUNDS", "THRUST-LIMITS",
                        "THRUST-SATURATION", "JOINT-SATURATION", "INERTIA-DRIFT", "RANK-A-BBAR", "SV-JW",
                        "L1-CLOSED-LOOP", "L1-COVERAGE"):
                self.verdicts.append(error(rid, f"a task run raised — {why}"))
            self.verdicts += [error(rid, f"a task run raised — {why}", requirement=req) for rid, req in
                              stl_verdicts.run_requirements(self.user_specs).items()]
            self.tasks, self.traces, self.evidence = tasks, traces, evidence
            return traces
        v, n0 = self.verdicts, len(self.verdicts)
        v += guarded(("TASK1-COM", "TASK2-COM", "TASK3-COM"), checks.check_task_com, tasks, evidence)
        v += guarded(("TASK-ATTITUDE",), checks.check_task_attitude, tasks, evidence)
        v += guarded(("INPUT-BOUNDS",), checks.check_input_bounds, tasks, evidence)
        v += guarded(("THRUST-LIMITS",), checks.check_thrust_limits, tasks, evidence)
        v += guarded(("THRUST-SATURATION",), checks.check_thrust_saturation, traces, evidence)
        v += guarded(("JOINT-SATURATION",), checks.check_joint_saturation, traces, evidence)
        v += guarded(("INERTIA-DRIFT",), checks.check_inertia_drift, traces, evidence)
        v += guarded(("RANK-A-BBAR", "SV-JW"), checks.check_rank_and_sv, traces, evidence)
        v += guarded(("L1-CLOSED-LOOP",), checks.check_l1_closed_loop, traces, evidence)
        v += guarded(("L1-COVERAGE",), _coverage, traces, evidence, self.results, tasks.get("task1"))
        self.verdicts[n0:] = stl_merged(self.verdicts[n0:], tasks)  # the STL specs judge what they state
        self.verdicts += stl_user_verdicts(self.user_specs, tasks, evidence)
        self.tasks, self.traces, self.evidence = tasks, traces, evidence
        return traces

    def campaign_verdicts(self) -> None:
        fig2 = self.bundle_extra["fig2_summary"] = cc.fig2_summary(self.results)
        stable = self.bundle_extra["stable_summary"] = cc.stable_summary(self.results)
        self.verdicts += guarded(("FIG2-COMPARISON",), cc.check_fig2, fig2)
        self.verdicts += guarded(("STABLE-RANGE",), cc.check_stable, stable)
        self.verdicts += guarded(("PAPER-AS-PRINTED-TASK1", "PAPER-AS-PRINTED-TASK2", "PAPER-AS-PRINTED-TASK3"),
                                 cc.check_paper_as_printed, self.results)
        self.verdicts += guarded(("ABLATION",), cc.check_ablation, self.results)
        self.bundle_extra["ablation"] = cc.ablation_table(self.results)

    def analysis_verdicts(self) -> None:
        self.prog.note("reduced-loop Lemma 1 checks, linear analysis, oracle")
        rng = np.random.default_rng(self.seed)
        self.verdicts += reduced_loop_verdicts(rng, self.quick, self.jobs, self.traces.get("task1"), self.executor)
        self.verdicts += guarded(("LINEAR-ANALYSIS",), linear_verdict)
        self.verdicts += guarded(("PLANT-ORACLE",), oracle_verdict, 5 if self.quick else 20, self.seed)

    def exploration(self) -> None:
        self.prog.note("property-based exploration and closed-loop falsification")
        try:
            from verification.search import falsify
            self.bundle_extra["exploration"] = falsify.exploration_bundle(
                self.out, self.quick, self.seed, map_fn=self._executor().mapper("exploration"))
            self.bundle_extra["exploration_traces"] = falsify.exploration_traces(self.out)
        except ExecutorError:
            raise
        except Exception as exc:  # noqa: BLE001 - an output that failed: exit 3
            self._output_failed("exploration.json", exc)

    def margins(self) -> None:
        """MARGIN-<AXIS>, MARGIN-COMBINED, FAULT-FLAMEOUT (verification.pipeline.robustness: the quick
        plan with --quick, else the full one) on this run's executor; DIR/margins.json."""
        from verification.pipeline import robustness
        from verification.pipeline.robustness_plan import FULL, QUICK
        from verification.pipeline.robustness_rows import margins_bundle

        plan = QUICK if self.quick else FULL
        self.prog.note(f"robustness margins: {plan.describe()}")
        vs, doc = robustness.guarded_margin_verdicts(plan, self.seed, self.executor)
        self.verdicts += vs
        if doc is not None:
            self.bundle_extra["margins"] = margins_bundle(doc)
            try:
                write_json(self.out / "margins.json", doc)
            except Exception as exc:  # noqa: BLE001 - an output that failed: exit 3
                self._output_failed("margins.json", exc)

    def _output_failed(self, name: str, exc: BaseException) -> None:
        self.outputs_failed.append(f"{name}: {type(exc).__name__}: {exc}")
        self.prog.note(f"writing {name} failed: {type(exc).__name__}: {exc}")

    # --- the documents ---------------------------------------------------------------------
    def timed(self, stage: str, fn: Callable[..., Any], *args: Any) -> Any:
        """Run a stage and record its wall time [s] (provenance stage_seconds)."""
        t0 = time.perf_counter()
        try:
            return fn(*args)
        finally:
            self.stage_seconds[stage] = round(time.perf_counter() - t0, 3)

    def provenance(self) -> dict:
        return {"git_commit": _git_commit(), "packages": _packages(),
                "fmu_sha256": {k: v.get("sha256") for k, v in self.fmu_info.items()}, "seed": self.seed,
                "started": self.started, "duration_s": time.perf_counter() - self.t0, "quick": self.quick,
                "executor": self.executor.provenance() if self.executor is not None else None,
                "workers": self.jobs, "tasks_via_fmu": self.use_fmu, "stage_seconds": dict(self.stage_seconds),
                "user_specs": [path for path, _ in self.spec_sources],
                "stl_evaluation_s": sum(r.get("stl_s", 0.0) for r in getattr(self, "tasks", {}).values()),
                "numerics": numerics.fingerprint()}

    def document(self) -> dict:
        for v in self.verdicts:
            if "requirement_details.json" not in v.evidence:
                v.evidence = list(v.evidence) + ["requirement_details.json"]
        return verdicts_document(self.verdicts, self.provenance(), suite_version(), self.outputs_failed)

    def write_verdicts(self) -> dict:
        doc = self.document()
        write_json(self.out / "verdicts.json", doc)
        return doc

    def write_all(self, junit: str | Path | None) -> dict:
        out = self.out
        doc = self.write_verdicts()
        write_json(out / "requirement_details.json", {"requirements": [v.details_dict() for v in self.verdicts],
                                                      "run": {"quick": self.quick, "workers": self.jobs,
                                                              "tasks_via_fmu": self.use_fmu}})
        tasks = getattr(self, "tasks", {})
        mcaps = self.write_mcaps(doc)
        bundle: dict[str, Any] = {
            "schema": "jetcub-results/1", "verdicts": "verdicts.json",
            "traces": {n: str(Path(r["trace"]).relative_to(out)) for n, r in tasks.items() if r.get("trace")},
            "mcap": mcaps, "fig2": fig2_bundle(self.results, self.bundle_extra.get("fig2_summary")),
            "stable_range": stable_bundle(self.bundle_extra["stable_summary"]) if "stable_summary" in self.bundle_extra
            else None,
            "fmu_validation": {k: {"path": v.get("path", ""), "sha256": v.get("sha256"),
                                   "problems": v.get("problems", [])} for k, v in self.fmu_info.items()},
        }
        bundle = {k: v for k, v in bundle.items() if v is not None}
        if "exploration" in self.bundle_extra:
            bundle["exploration"] = self.bundle_extra["exploration"]
            bundle["traces"].update(self.bundle_extra.get("exploration_traces", {}))
        if "margins" in self.bundle_extra:
            bundle["margins"] = self.bundle_extra["margins"]
        write_json(out / "results.json", bundle)
        write_json(out / "campaign.json", {k: self.bundle_extra.get(k) for k in ("fig2_summary", "stable_summary",
                                                                                  "ablation")}
                   | {"runs": [{k: v for k, v in r.items() if k not in ("t", "rot_error")} for r in self.results]})
        try:
            from reports.render import render_from_dir

            render_from_dir(out)
        except Exception as exc:  # noqa: BLE001
            self._output_failed("report.html", exc)
        if junit:
            try:
                write_junit(self.document(), Path(junit))
            except Exception as exc:  # noqa: BLE001
                self._output_failed(str(junit), exc)
        return self.write_verdicts()  # again: the outputs written after the first one may have failed

    def write_mcaps(self, doc: dict) -> dict:
        """One MCAP per task Trace, /verdicts included."""
        mcaps: dict[str, str] = {}
        if not getattr(self, "traces", None):
            return mcaps
        try:
            from reports.mcap_writer import write_mcap
            from verification.robot.urdf import urdf_path

            urdf = urdf_path()
        except Exception as exc:  # noqa: BLE001
            self._output_failed("*.mcap", exc)
            return mcaps
        for name, tr in self.traces.items():
            try:
                p = write_mcap(tr, self.out / f"{name}.mcap", verdicts=doc, urdf_path=urdf,
                               extra=mcap_channels(tr, self.user_specs))
                mcaps[name] = p.name
            except Exception as exc:  # noqa: BLE001
                self._output_failed(f"{name}.mcap", exc)
        return mcaps

    def crashed(self, exc: BaseException) -> None:
        """An exception outside every stage: keep what was measured (the rest becomes error via
        verdicts_document), write verdicts.json and the traceback to verify.log."""
        reason = f"the run stopped: {type(exc).__name__}: {exc}"
        seen = {v.id for v in self.verdicts}
        self.verdicts += [error(r.id, reason) for r in REQUIREMENTS if r.id not in seen]
        self.verdicts += [error(rid, reason, requirement=req) for rid, req in
                          stl_verdicts.run_requirements(self.user_specs).items() if rid not in seen]
        try:
            atomic_write_text(self.out / LOG_NAME, traceback.format_exc())
            self.write_verdicts()
        except Exception:  # noqa: BLE001 - the original exception is what the user must see
            pass


def run_verify(out_dir: str | Path, quick: bool = False, jobs: int = 2, seed: int = 20261213,
               progress: bool = True, junit: str | Path | None = None, specs: Iterable[str | Path] = (),
               executor: Executor | None = None, update_baseline: bool = False) -> dict:
    """Compute every requirement; write the files above; return the verdicts document (its
    ``exit_code`` is the CLI's). ``specs``: the user's STL spec files (their requirements become
    rows of their own; a bad file raises stl.SpecError before anything runs). An exception that
    escapes every guard is re-raised after verdicts.json and verify.log are written. ``executor``
    (verification.pipeline.executor) runs every campaign, its results stored under ``OUT/.jobs`` (a
    re-run reuses them); default: a local pool of ``jobs`` processes storing there. ``update_baseline``:
    rewrite verification/baselines/<mode>.json from this run first (requirements/baselines.py)."""
    user_specs, sources = stl_verdicts.read_spec_files(specs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / LOG_NAME).unlink(missing_ok=True)
    own = executor is None
    executor = make_executor("local", jobs=jobs, out_dir=out, progress=progress) if executor is None else executor
    run = VerifyRun(out, quick, jobs, seed, progress, executor)
    run.user_specs, run.spec_sources = user_specs, sources
    try:
        cfmu = run.timed("fmus", run.fmus)
        run.timed("campaign", run.campaign, cfmu)
        run.timed("task verdicts", run.task_verdicts)
        run.timed("campaign verdicts", run.campaign_verdicts)
        run.timed("analyses", run.analysis_verdicts)
        run.verdicts += run.timed("baseline", guarded, tuple(baselines.BASELINE_GROUPS), baselines.verify_stage, run,
                                  update_baseline)
        run.timed("exploration", run.exploration)
        run.timed("margins", run.margins)
        return run.timed("documents", run.write_all, junit)
    except BaseException as exc:
        run.crashed(exc)
        raise
    finally:
        if own:
            executor.close()


def _job_cost(job: Job) -> float:
    """A closed-loop job's simulated time [s]: the longest go first (a better packing)."""
    from verification.requirements.figures import DURATIONS

    return job.duration or DURATIONS[job.scenario]


__all__ = ["run_verify", "REQUIREMENTS"]
