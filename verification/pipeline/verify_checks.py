"""The checks of ``jetcub verify`` (verification.pipeline.verify) beyond the task and campaign
checks of verification.requirements: :func:`guarded` (a check that raises makes its requirements
``error``), the STL merge of the task verdicts and the user's STL requirements, and the verdict
builders of the analyses (reduced-loop Lemma 1 checks, linear analysis, plant oracle).
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from verification.pipeline.executor import ExecutorError, make_executor
from verification.requirements import campaigns as cc
from verification.requirements import stl_verdicts
from verification.requirements import tasks as checks
from verification.requirements.registry import (
    STL_REQUIREMENTS,
    Verdict,
    error,
    judged,
)

if TYPE_CHECKING:
    import numpy as np

    from reports.trace import Trace
    from verification.pipeline.executor import Executor
    from verification.requirements.stl import Spec


def guarded(rids: Sequence[str], fn: Callable[..., Any], *args: Any, **kw: Any) -> list[Verdict]:
    """Run a check that returns a Verdict or a list of them; an exception makes every requirement
    in ``rids`` an ``error`` whose reason is the exception (traceback in its details)."""
    try:
        res = fn(*args, **kw)
    except ExecutorError:  # the campaign's executor is gone (e.g. a lost scheduler): the run stops, resumable
        raise
    except Exception as exc:  # noqa: BLE001 - the verdict carries the error
        tb = traceback.format_exc()
        return [error(rid, f"the check raised {type(exc).__name__}: {exc}", {"traceback": tb}) for rid in rids]
    return list(res) if isinstance(res, (list, tuple)) else [res]


# --- the STL requirements ----------------------------------------------------------------------------

def stl_merged(verdicts: list[Verdict], tasks: dict) -> list[Verdict]:
    """The task verdicts with the STL evaluation authoritative where the suite's specs state the
    requirement (stl_verdicts.merge); if that raises, those requirements are errors."""
    try:
        return stl_verdicts.merge(verdicts, tasks)
    except Exception as exc:  # noqa: BLE001 - the verdicts carry the error
        tb = traceback.format_exc()
        return [error(v.id, f"the STL evaluation raised {type(exc).__name__}: {exc}", {"traceback": tb})
                if v.id in STL_REQUIREMENTS else v for v in verdicts]


def stl_user_verdicts(user_specs: list[Spec], tasks: dict, evidence: dict) -> list[Verdict]:
    """The user's requirements (--spec), from the STL results of the task runs."""
    try:
        return stl_verdicts.spec_verdicts(user_specs, tasks, evidence)
    except Exception as exc:  # noqa: BLE001
        return [error(rid, f"the STL evaluation raised {type(exc).__name__}: {exc}", requirement=req)
                for rid, req in stl_verdicts.run_requirements(user_specs).items()]


# --- verdict builders for the analyses -----------------------------------------------------------

def _coverage(traces: dict, evidence: dict, results: list[dict], task1: dict | None) -> Verdict:
    return checks.check_l1_coverage(traces, evidence, cc.tradeoff_rows(results, task1))


def _reduced(rid: str, res, summary: str) -> Verdict:
    d = res.to_dict()
    return Verdict(rid, judged(rid, res.passed), summary, None, d["violations"], d["n_violations"], [],
                   {"measured": d["measured"]})


def reduced_loop_verdicts(rng: np.random.Generator, quick: bool, jobs: int, task1_trace: Trace | None = None,
                          executor: Executor | None = None) -> list[Verdict]:
    """The reduced-loop checks, their cases run on ``executor`` (default: a local pool of ``jobs``)."""
    own = executor is None
    executor = make_executor("local", jobs=jobs) if executor is None else executor
    try:
        return _reduced_loop_run(rng, quick, {"map_fn": executor.mapper("reduced-loop checks")}, task1_trace)
    finally:
        if own:
            executor.close()


def _l1_reduced(rng, quick, kw) -> Verdict:
    from verification.lemma1 import checks as rl
    r = rl.check_l1_reduced(rng, quick=quick, **kw)
    m = r.measured
    return _reduced("L1-REDUCED", r, (
        f"{m['n_cases']} cases: worst V̇/max(1,V) = {m['worst_vdot_ratio']:.3g} (bound 1e-9), |(22) − (23)| relative "
        f"{m['worst_eq22_23_rel']:.3g} (bound 1e-9), |V̇ − dV/dt| relative {m['worst_dvdt_rel']:.3g} (bound 1e-3)"))


def _l1_local(rng, quick, kw) -> Verdict:
    from verification.lemma1 import checks as rl
    r = rl.check_l1_local(rng, quick=quick, **kw)
    m = r.measured
    req = [x for x in m["runs"] if x["group"] == "required"]
    if not req:
        return error("L1-LOCAL", "no required run")
    worst = max(req, key=lambda x: (x["convergence_time_s"] or math.inf) / (x["bound_s"] or math.inf))
    wt = worst["convergence_time_s"]
    summary = (f"{m['n_required'] - m['n_required_failed']}/{m['n_required']} runs from up to 60° below 1° within "
               f"{rl.LOCAL_RATE_MARGIN:g}× the linear prediction; slowest relative to its bound: "
               f"{'not converged' if wt is None else f'{wt:.3g} s'} vs bound {worst['bound_s']:.3g} s "
               f"(prediction {worst['predicted_time_s']:.3g} s; {worst['reference']}, c0 = {worst['c0']:g}, "
               f"c1 = {worst['c1']:g}, from {worst['initial_error_deg']:g}°); largest converged initial error "
               f"{m['largest_converged_initial_error_deg']}°")
    return _reduced("L1-LOCAL", r, summary)


def _eq18a(rng, quick, kw, task1_trace) -> Verdict:
    from controller.model import RobotModel
    from verification.lemma1 import eq18a as rl
    from verification.lemma1.model import inertia_path_from_trace
    from verification.robot.urdf import urdf_path

    path = inertia_path_from_trace(task1_trace, RobotModel(urdf_path())) if task1_trace is not None else None
    r = rl.check_eq18a_inertia(rng, quick=quick, inertia_path=path, **kw)
    m = r.measured
    txt = (f"worst V̇ = {m['worst_vdot']:.3g} (V̇/max(1,V) {m['worst_vdot_ratio']:.3g}); first synthetic drift with "
           f"V̇ > 0: {m.get('smallest_drift_ratio_with_positive_vdot')}")
    if m.get("robot_path_max_drift_ratio") is not None:
        txt += f"; the robot's Task 1 inertia drift {100 * m['robot_path_max_drift_ratio']:.1f} % of |I_0|"
    form = m.get("robot_path_form_min_eig_ratio")
    if form:
        txt += f", V̇-form min eigenvalue ratio {min(form.values()):.3g} (>= 0: V̇ <= 0 at every state)"
    return _reduced("EQ18A-INERTIA", r, txt)


def _reduced_loop_run(rng, quick, kw, task1_trace=None) -> list[Verdict]:
    """The three reduced-loop checks (cases drawn here from rng; ``kw`` may carry a pool's map);
    EQ18A-INERTIA also along the robot's own ^{G[B]}I(s(t)) of this run's Task 1 trace."""
    return (guarded(("L1-REDUCED",), _l1_reduced, rng, quick, kw) + guarded(("L1-LOCAL",), _l1_local, rng, quick, kw)
            + guarded(("EQ18A-INERTIA",), _eq18a, rng, quick, kw, task1_trace))


def linear_verdict() -> Verdict:
    from verification.lemma1 import linear as la
    res = la.analyse()
    pr, rm = res["summary_paper_range"], res["remark_summary"]
    summary = (f"all {res['summary_grid']['n']} grid points stable; in the paper's range min damping "
               f"ζ = {pr['min_zeta']:.3g} at {pr['min_zeta_at']}, slowest decay {pr['slowest_rate']:.3g} 1/s at "
               f"{pr['slowest_rate_at']}; with c1 = 2√c0 min ζ = {rm['min_zeta']:.3g}")
    return Verdict("LINEAR-ANALYSIS", "info", summary, pr["slowest_rate"], details=res)


def oracle_verdict(n: int, seed: int, model_urdf: str | Path | None = None) -> Verdict:
    from verification.requirements.oracles import plant_oracle
    from verification.robot.urdf import urdf_path

    res = plant_oracle(urdf_path(), n, seed, model_urdf)
    tol = res.get("tolerances") or dict.fromkeys(res["max_abs_difference"], res["tolerance"])
    diff = res["max_abs_difference"]
    worst_q = max(diff, key=lambda k: diff[k] / tol[k])
    measured = (f"largest difference over {n} random states {res['worst']:.3g} (tolerance {res['tolerance']:g}); "
                f"worst relative to its tolerance: {worst_q} {diff[worst_q]:.3g} (tolerance {tol[worst_q]:g})")
    return Verdict("PLANT-ORACLE", "pass" if res["passed"] else "fail", measured, res["worst"],
                   [(k, v, tol[k]) for k, v in diff.items() if v > tol[k]],
                   sum(v > tol[k] for k, v in diff.items()), [], res)
