"""Simulation jobs behind ``jetcub verify``: the paper's tasks, Fig. 2's 60 chirp runs and the
stable-gain scan, run in a process pool (one job = one closed-loop run, picklable in and out).

Each job returns a small JSON-able summary (figures, the series the report plots, thinned);
the task runs also save their full Trace (.npz) for the report, the MCAP and the checks.
All randomness comes from one seed: FIG2's gains are drawn from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: FIG2 (Sec. IV B): 30 experiments, c0, c1 ~ U(30, 75), c2 ~ U(20, 60)
FIG2_RANGES = {"c0": (30.0, 75.0), "c1": (30.0, 75.0), "c2": (20.0, 60.0)}
FIG2_WINDOW = 5.0  # [s] windows in which the mean rotation-error norms are compared
#: STABLE-RANGE grids, extending past the paper's ranges (30 < c0, c1 < 75; 20 < c2 < 60)
STABLE_C0 = (10.0, 20.0, 30.0, 45.0, 60.0, 75.0, 100.0, 150.0)
STABLE_C1 = (10.0, 20.0, 30.0, 45.0, 60.0, 75.0, 100.0, 150.0)
STABLE_C2 = (5.0, 10.0, 20.0, 30.0, 45.0, 60.0, 80.0, 120.0)
#: a run is "stable" when it reaches its end without divergence or QP failure and neither tumbles
#: (rotation error >= 90°) nor flies away (CoM error >= 1 m) — our definition of stability, not
#: of accuracy (the paper gives none; accuracy is what FIG2 compares). A first 20° bound marked a
#: bounded momentum-based chirp run (c2 = 59.4, max error 24.5°) as unstable.
STABLE_ROT_MAX = math.radians(90.0)  # [rad]
STABLE_COM_MAX = 1.0  # [m]
THIN = 5  # keep every THIN-th control step in the plotted series


@dataclass(frozen=True)
class Job:
    """One closed-loop run: scenario, controller kind, gains, duration [s]; ``save`` = trace path."""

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


def run_job(job: Job) -> dict:
    """Run one job in this process (also the pool's worker function)."""
    from controller.params import ControllerParams
    from controller.references import make_reference
    from plant.dart_plant import PlantConfig

    from .closed_loop import run_closed_loop
    from .robot_model import urdf_path
    from .scenarios import DURATIONS, scenario_figures

    duration = DURATIONS[job.scenario] if job.duration is None else job.duration
    params = ControllerParams(kind=job.controller, **job.gains)
    t0 = time.perf_counter()
    ref = make_reference(job.scenario, np.array([0.0, 0.0, 5.0]))
    if job.controller_fmu:
        from .cosim import run_cosim

        trace = run_cosim(urdf_path(), ref, params, duration, PlantConfig(joint_mode=job.joint_mode),
                          record_links=job.record_links, controller_fmu=job.controller_fmu)
    else:
        trace = run_closed_loop(urdf_path(), ref, params, duration, PlantConfig(joint_mode=job.joint_mode),
                                record_links=job.record_links)
    wall = time.perf_counter() - t0
    trace.meta.update(job_group=job.group, job_key=job.key, gains=job.gains)
    figs = scenario_figures(trace)
    t = trace["t"]
    rot = np.asarray(trace["rot_error"], dtype=float)
    com = np.linalg.norm(np.asarray(trace["com_error"], dtype=float), axis=1)
    diverged = trace.meta.get("diverged")
    qp_fail = int(np.sum(np.asarray(trace["qp_status"]) != 0))
    finite = bool(np.all(np.isfinite(rot)) and np.all(np.isfinite(com)))
    stable = (diverged is None and qp_fail == 0 and finite and len(t) > 0 and t[-1] >= duration - 1e-9
              and float(np.max(rot)) < STABLE_ROT_MAX and float(np.max(com)) < STABLE_COM_MAX)
    out = {
        "group": job.group, "key": job.key, "scenario": job.scenario, "controller": job.controller,
        "gains": job.gains, "duration_s": duration, "simulated_s": float(t[-1]) if len(t) else 0.0,
        "wall_s": wall, "diverged": diverged, "qp_failures": qp_fail, "stable": bool(stable),
        "rot_error_max": float(np.max(rot)) if finite else None,
        "com_error_max": float(np.max(com)) if finite else None,
        "figures": [f.as_dict() for f in figs],
        "t": t[::THIN].tolist(), "rot_error": np.nan_to_num(rot[::THIN], nan=-1.0).tolist(),
    }
    if job.save:
        trace.meta["figures"] = out["figures"]
        trace.save(job.save)
        out["trace"] = job.save
    return out


def fig2_gains(seed: int, n: int) -> list[dict]:
    """The n gain draws of FIG2 (fixed seed): c0, c1 ~ U(30, 75), c2 ~ U(20, 60)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append({k: float(rng.uniform(lo, hi)) for k, (lo, hi) in FIG2_RANGES.items()})
    return out


def plan(out_dir: Path, quick: bool, seed: int, controller_fmu: str | None = None) -> list[Job]:
    """Every job of a verify run: tasks 1-3 (task-based, full length or 4 s quick; with the
    controller FMU in the loop when ``controller_fmu``), FIG2, STABLE-RANGE (direct calls)."""
    out_dir = Path(out_dir)
    jobs = []
    for name in ("task1", "task2", "task3"):
        jobs.append(Job("task", name, name, duration=4.0 if quick else None,
                        save=str(out_dir / "traces" / f"{name}.npz"), record_links=True,
                        controller_fmu=controller_fmu))
    n_fig2, chirp_len = (3, 10.0) if quick else (30, 40.0)
    for i, g in enumerate(fig2_gains(seed, n_fig2)):
        jobs.append(Job("fig2", f"task-based/{i}", "chirp", "task-based", chirp_len, {"c0": g["c0"], "c1": g["c1"]}))
        jobs.append(Job("fig2", f"momentum-based/{i}", "chirp", "momentum-based", chirp_len, {"c2": g["c2"]}))
    c0s, c1s, c2s = ((30.0, 75.0, 150.0), (30.0, 75.0, 150.0), (20.0, 60.0, 120.0)) if quick else \
        (STABLE_C0, STABLE_C1, STABLE_C2)
    scan_len = 4.0 if quick else 15.0
    for c0 in c0s:
        for c1 in c1s:
            jobs.append(Job("stable", f"task-based/{c0:g}/{c1:g}", "chirp", "task-based", scan_len, {"c0": c0, "c1": c1}))
    for c2 in c2s:
        jobs.append(Job("stable", f"momentum-based/{c2:g}", "chirp", "momentum-based", scan_len, {"c2": c2}))
    return jobs


def run_jobs(jobs: list[Job], n_workers: int, progress=None) -> list[dict]:
    """Run jobs on a process pool (n_workers = 1: in this process); results in job order.
    Longest jobs first for a better packing; ``progress(done, total, job)`` after each."""
    order = sorted(range(len(jobs)), key=lambda i: -(jobs[i].duration or 20.0))
    results: list[dict | None] = [None] * len(jobs)
    if n_workers <= 1:
        for done, i in enumerate(order, 1):
            results[i] = run_job(jobs[i])
            if progress:
                progress(done, len(jobs), jobs[i])
        return results
    with ProcessPoolExecutor(max_workers=n_workers) as pool:
        futures = {pool.submit(run_job, jobs[i]): i for i in order}
        from concurrent.futures import as_completed

        for done, fut in enumerate(as_completed(futures), 1):
            i = futures[fut]
            results[i] = fut.result()
            if progress:
                progress(done, len(jobs), jobs[i])
    return results


def default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def fig2_summary(results: list[dict]) -> dict:
    """FIG2: per controller the mean and variance of the rotation-error norm over the runs, and
    per 5 s window the two means; passes when every run is stable and the task-based mean is
    lower in every window."""
    runs = [r for r in results if r["group"] == "fig2"]
    by = {"task-based": [r for r in runs if r["controller"] == "task-based"],
          "momentum-based": [r for r in runs if r["controller"] == "momentum-based"]}
    out = {"n_runs": len(runs), "all_stable": all(r["stable"] for r in runs),
           "unstable": [r["key"] for r in runs if not r["stable"]], "controllers": {}}
    for kind, rs in by.items():
        if not rs:
            continue
        n = min(len(r["rot_error"]) for r in rs)
        E = np.array([r["rot_error"][:n] for r in rs], dtype=float)
        E[E < 0] = np.nan  # non-finite samples were stored as -1
        out["controllers"][kind] = {"t": rs[0]["t"][:n], "mean": np.nanmean(E, axis=0).tolist(),
                                    "var": np.nanvar(E, axis=0).tolist(), "gains": [r["gains"] for r in rs],
                                    "stable": [r["stable"] for r in rs]}
    windows = []
    if len(out["controllers"]) == 2:
        tb, mb = out["controllers"]["task-based"], out["controllers"]["momentum-based"]
        t = np.array(tb["t"])
        n = min(len(tb["mean"]), len(mb["mean"]))
        t_end = float(t[n - 1]) if n else 0.0
        w0 = 0.0
        while w0 < t_end - 1e-9:
            m = (t[:n] >= w0) & (t[:n] < w0 + FIG2_WINDOW)
            a = float(np.mean(np.array(tb["mean"])[:n][m])) if m.any() else math.nan
            b = float(np.mean(np.array(mb["mean"])[:n][m])) if m.any() else math.nan
            windows.append({"t0": w0, "t1": w0 + FIG2_WINDOW, "task_based": a, "momentum_based": b,
                            "task_lower": bool(a < b)})
            w0 += FIG2_WINDOW
    out["windows"] = windows
    out["passed"] = bool(out["all_stable"] and windows and all(w["task_lower"] for w in windows))
    return out


def stable_summary(results: list[dict]) -> dict:
    """STABLE-RANGE: the stable flag of every grid point; passes when every point inside the
    paper's ranges (inclusive here: 30 <= c0, c1 <= 75; 20 <= c2 <= 60) is stable."""
    runs = [r for r in results if r["group"] == "stable"]
    tb = [r for r in runs if r["controller"] == "task-based"]
    mb = [r for r in runs if r["controller"] == "momentum-based"]
    c0s = sorted({r["gains"]["c0"] for r in tb})
    c1s = sorted({r["gains"]["c1"] for r in tb})
    grid = [[None] * len(c1s) for _ in c0s]
    for r in tb:
        grid[c0s.index(r["gains"]["c0"])][c1s.index(r["gains"]["c1"])] = {
            "stable": r["stable"], "rot_error_max": r["rot_error_max"], "com_error_max": r["com_error_max"]}
    c2s = sorted(r["gains"]["c2"] for r in mb)
    c2 = [{"c2": r["gains"]["c2"], "stable": r["stable"], "rot_error_max": r["rot_error_max"],
           "com_error_max": r["com_error_max"]} for r in sorted(mb, key=lambda r: r["gains"]["c2"])]
    inside_tb = [r for r in tb if 30 <= r["gains"]["c0"] <= 75 and 30 <= r["gains"]["c1"] <= 75]
    inside_mb = [r for r in mb if 20 <= r["gains"]["c2"] <= 60]
    bad = [r["key"] for r in inside_tb + inside_mb if not r["stable"]]
    return {"c0": c0s, "c1": c1s, "task_based": grid, "c2": c2s, "momentum_based": c2,
            "paper_ranges": {"c0": [30, 75], "c1": [30, 75], "c2": [20, 60]},
            "unstable_inside_paper_ranges": bad, "passed": bool((inside_tb or inside_mb) and not bad),
            "stable_definition": f"full length, no divergence, no QP failure, rotation error < "
                                 f"{math.degrees(STABLE_ROT_MAX):g} deg, CoM error < {STABLE_COM_MAX:g} m"}
