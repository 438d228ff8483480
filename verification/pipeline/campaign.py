"""Simulation jobs behind ``jetcub verify``: the paper's tasks, Fig. 2's chirp runs, the stable-gain
scan, the paper-as-printed runs, the ablation and the λ_m trade-off, run in a process pool (one
job = one closed-loop run, picklable in and out).

Each job returns a small JSON-able summary (figures, the series the report plots, thinned);
the task runs also save their full Trace (.npz) for the report, the MCAP and the checks. A job
that raises returns ``{"error": "...", "traceback": "..."}`` with its group and key: the verdicts
that need it become ``error``, nothing is dropped. All randomness comes from one seed: FIG2's
gains are drawn from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
import os
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from controller.paper import FIG2_EXPERIMENTS, STABLE_RANGES
from verification.requirements.campaigns import FIG2_CONTROLLERS, STABLE_COM_MAX, STABLE_ROT_MAX, STABLE_ROT_STRICT

if TYPE_CHECKING:
    from reports.trace import Trace
    from verification.pipeline.executor import CampaignProgress, Executor

#: STABLE-RANGE grids, extending past the paper's ranges (30 < c0, c1 < 75; 20 < c2 < 60)
STABLE_C0 = (10.0, 20.0, 30.0, 45.0, 60.0, 75.0, 100.0, 150.0)
STABLE_C1 = (10.0, 20.0, 30.0, 45.0, 60.0, 75.0, 100.0, 150.0)
STABLE_C2 = (5.0, 10.0, 20.0, 30.0, 45.0, 60.0, 80.0, 120.0)
#: λ_m of the L1-COVERAGE trade-off (the default is 50)
LAMBDA_M_TRADEOFF = (500.0, 5000.0)
THIN = 5  # keep every THIN-th control step in the plotted series


class QuickPlan(TypedDict):
    """The quick campaigns' sizes: FIG2's runs, horizons [s], the ablation's tasks."""

    fig2_runs: int
    chirp: float
    stable: float
    printed: float
    ablation_tasks: tuple[str, ...]


#: quick horizons [s]: the tasks fly full length (every figure's window is simulated)
QUICK: QuickPlan = {"fig2_runs": 3, "chirp": 10.0, "stable": 4.0, "printed": 4.0, "ablation_tasks": ("task1",)}


@dataclass(frozen=True)
class Job:
    """One closed-loop run: scenario, controller kind, ControllerParams fields (``gains``), duration
    [s]; ``save`` = trace path; ``label`` = the controller's name in summaries (FIG2 variants)."""

    group: str
    key: str
    scenario: str
    controller: str = "task-based"
    duration: float | None = None
    gains: dict = field(default_factory=dict)
    joint_mode: str = "ideal"
    save: str | None = None
    record_links: bool = False
    controller_fmu: str | None = None  # fly with this controller FMU in the loop (fmpy master), else direct
    label: str | None = None
    #: the user's STL spec files evaluated on a task run besides the suite's: ((path, text), ...)
    specs: tuple = ()
    #: ``controller_fmu`` is a controller FMU of the contract (docs/fmu-interface.md), flown by
    #: verification.loops.foreign; ``gains`` are then its parameters (e.g. c0, c1)
    foreign: bool = False


def run_job(job: Job) -> dict:
    """Run one job in this process (also the pool's worker function); an exception becomes an
    ``error`` result."""
    try:
        return _run_job(job)
    except Exception as exc:  # noqa: BLE001 - reported in the result, the verdicts that need it are errors
        return {"group": job.group, "key": job.key, "scenario": job.scenario, "controller": job.label or job.controller,
                "gains": job.gains, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


def _run_job(job: Job) -> dict:
    from controller.params import ControllerParams
    from controller.references import make_reference
    from plant.dart_plant import PlantConfig
    from verification.loops.closed_loop import run_closed_loop
    from verification.requirements.figures import DURATIONS
    from verification.robot.urdf import urdf_path

    if job.foreign:
        from verification.pipeline.foreign import run_foreign_job

        return run_foreign_job(job)
    duration = DURATIONS[job.scenario] if job.duration is None else job.duration
    params = ControllerParams(kind=job.controller, **job.gains)
    t0 = time.perf_counter()
    ref = make_reference(job.scenario)
    if job.controller_fmu:
        from verification.loops.cosim import run_cosim

        trace = run_cosim(urdf_path(), ref, params, duration, PlantConfig(joint_mode=job.joint_mode),
                          record_links=job.record_links, controller_fmu=job.controller_fmu)
    else:
        trace = run_closed_loop(urdf_path(), ref, params, duration, PlantConfig(joint_mode=job.joint_mode),
                                record_links=job.record_links)
    return summarize(trace, job, time.perf_counter() - t0)


def summarize(trace: Trace, job: Job, wall: float = math.nan) -> dict:
    """The JSON-able summary of one run's Trace (what run_job returns): its figures, stability,
    Lemma 1 coverage, the thinned rotation-error series, for a task run the STL results of the
    suite's and ``job.specs``' specs (``stl``, with the evaluation's wall time ``stl_s``); saves the
    Trace to ``job.save``."""
    from verification.lemma1 import sampled as lemma1_loop
    from verification.requirements.figures import scenario_figures

    duration = float(trace.meta["duration_s"])
    lemma1_loop.annotate(trace)
    trace.meta.update(job_group=job.group, job_key=job.key, gains=job.gains)
    figs = scenario_figures(trace)
    t = trace["t"]
    rot = np.asarray(trace["rot_error"], dtype=float)
    com = np.linalg.norm(np.asarray(trace["com_error"], dtype=float), axis=1)
    diverged = trace.meta.get("diverged")
    qp_fail = int(np.sum(np.asarray(trace["qp_status"]) != 0)) if "qp_status" in trace.rows else 0
    finite = bool(np.all(np.isfinite(rot)) and np.all(np.isfinite(com)))
    complete = diverged is None and qp_fail == 0 and finite and len(t) > 0 and t[-1] >= duration - 1e-9
    rot_max = float(np.max(rot)) if finite else None
    out = {
        "group": job.group, "key": job.key, "scenario": job.scenario, "controller": job.label or job.controller,
        "gains": job.gains, "duration_s": duration, "simulated_s": float(t[-1]) if len(t) else 0.0,
        "wall_s": wall, "diverged": diverged, "qp_failures": qp_fail,
        "stable": bool(complete and rot_max is not None and rot_max < STABLE_ROT_MAX
                       and float(np.max(com)) < STABLE_COM_MAX),
        "stable_strict": bool(complete and rot_max is not None and rot_max < STABLE_ROT_STRICT
                              and float(np.max(com)) < STABLE_COM_MAX),
        "rot_error_max": rot_max, "com_error_max": float(np.max(com)) if finite else None,
        "first_tumble_t": _first(t, rot >= STABLE_ROT_MAX), "first_com_1m_t": _first(t, com >= STABLE_COM_MAX),
        "figures": [f.as_dict() for f in figs],
        "t": t[::THIN].tolist(), "rot_error": np.nan_to_num(rot[::THIN], nan=-1.0).tolist(),
    }
    if job.group == "task":  # the STL requirements, evaluated here in the worker (~1 s per task)
        from verification.requirements.stl_verdicts import evaluate_run

        t_stl = time.perf_counter()
        out["stl"] = evaluate_run(trace, job.specs)
        out["stl_s"] = time.perf_counter() - t_stl
    if (job.controller == "task-based" or job.foreign and trace.meta.get("c0") is not None
            and trace.meta.get("c1") is not None) and not lemma1_loop.missing_rows(trace):
        s = lemma1_loop.summary(trace)
        out["lemma1"] = {k: s[k] for k in ("checked", "informative", "coverage", "violations")}
    if job.save:
        trace.meta["figures"] = out["figures"]
        trace.save(job.save)
        out["trace"] = job.save
    return out


def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    i = np.flatnonzero(mask)
    return float(t[i[0]]) if i.size else None


def fig2_gains(seed: int, n: int) -> list[dict]:
    """The n gain draws of FIG2 (fixed seed): c0, c1 ~ U(30, 75), c2 ~ U(20, 60) (Sec. IV B)."""
    rng = np.random.default_rng(seed)
    return [{k: float(rng.uniform(*STABLE_RANGES[k])) for k in ("c0", "c1", "c2")} for _ in range(n)]


def plan(out_dir: Path, quick: bool, seed: int, controller_fmu: str | None = None, specs: tuple = ()) -> list[Job]:
    """Every job of a verify run: tasks 1-3 (task-based, full length, with the controller FMU in
    the loop when ``controller_fmu``; ``specs``: the user's spec files evaluated on them), FIG2
    (three controllers), STABLE-RANGE, the paper as printed and the ablation (direct calls), and
    the λ_m trade-off. ``quick`` trims every campaign but the tasks (QUICK)."""
    from controller.params import PAPER_AS_PRINTED, PRINTED_OPTIONS

    out_dir = Path(out_dir)
    jobs = [Job("task", name, name, save=str(out_dir / "traces" / f"{name}.npz"), record_links=True,
                controller_fmu=controller_fmu, specs=tuple(specs)) for name in ("task1", "task2", "task3")]
    n_fig2, chirp_len = (QUICK["fig2_runs"], QUICK["chirp"]) if quick else (FIG2_EXPERIMENTS, None)
    for i, g in enumerate(fig2_gains(seed, n_fig2)):
        for label, (kind, extra) in FIG2_CONTROLLERS.items():
            gains = {"c0": g["c0"], "c1": g["c1"]} if kind == "task-based" else {"c2": g["c2"]}
            # REFERENCES
            chirp_trace = str(out_dir / "traces" / "chirp.npz") if i == 0 and label == "task-based" else None
            jobs.append(Job("fig2", f"{label}/{i}", "chirp", kind, chirp_len, dict(gains, **extra), label=label,
                            save=chirp_trace))
    c0s, c1s, c2s = ((30.0, 75.0, 150.0), (30.0, 75.0, 150.0), (20.0, 60.0, 120.0)) if quick else \
        (STABLE_C0, STABLE_C1, STABLE_C2)
    scan_len = QUICK["stable"] if quick else None
    for c0 in c0s:
        for c1 in c1s:
            jobs.append(Job("stable", f"task-based/{c0:g}/{c1:g}", "chirp", "task-based", scan_len,
                            {"c0": c0, "c1": c1}))
    for c2 in c2s:
        jobs.append(Job("stable", f"momentum-based/{c2:g}", "chirp", "momentum-based", scan_len, {"c2": c2}))
    printed_len = QUICK["printed"] if quick else None
    for name in ("task1", "task2", "task3"):
        jobs.append(Job("printed", name, name, "task-based", printed_len, dict(PAPER_AS_PRINTED)))
    for name in (QUICK["ablation_tasks"] if quick else ("task1", "task2", "task3")):
        for opt, fields in PRINTED_OPTIONS.items():
            jobs.append(Job("ablation", f"{name}/{opt}", name, "task-based", printed_len, dict(fields)))
    for lm in LAMBDA_M_TRADEOFF:
        jobs.append(Job("tradeoff", f"task1/lambda_m={lm:g}", "task1", "task-based", printed_len, {"lambda_m": lm}))
    return jobs


def run_jobs(jobs: list[Job], n_workers: int, progress: Callable[[int, int, Job | None], Any] | None = None,
             executor: Executor | None = None) -> list[dict]:
    """Run jobs on ``executor`` (verification.pipeline.executor; default: a local pool of
    ``n_workers`` processes, 1 = this process); results in job order. Longest jobs first for a
    better packing; ``progress(done, total, job)`` after each."""
    from verification.pipeline.executor import make_executor
    from verification.requirements.figures import DURATIONS

    by_label = {f"{j.group} {j.key}": j for j in jobs}

    def report(p: CampaignProgress) -> None:
        if progress and p.last is not None and not p.finished:
            progress(p.done, p.total, by_label.get(p.last))

    own = executor is None
    ex = make_executor("local", jobs=max(1, n_workers)) if executor is None else executor
    try:
        return ex.map(run_job, jobs, progress=report if progress else None,
                      cost=lambda j: j.duration or DURATIONS[j.scenario], label="closed-loop runs")
    finally:
        if own:
            ex.close()


def default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, 8))

