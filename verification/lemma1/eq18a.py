"""EQ18A-INERTIA (informational): (18a) as printed, with ^{G[B]}I(t)⁻¹ in the c1 term, measured on
the reduced loop (:mod:`verification.lemma1.model`) with a drifting inertia or the robot's own
along a closed-loop run; the quadratic form of V̇ that decides whether Lemma 1's proof holds.

As the checks of :mod:`verification.lemma1.checks` (whose VDOT_TOL bounds V̇ here too): an
injected ``numpy.random.Generator``, ``quick``, a :class:`~verification.lemma1.checks.CheckResult`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controller.references import make_reference
from verification.lemma1.cases import random_case, random_symmetric_unit, robot_inertia
from verification.lemma1.checks import LOCAL_GAINS, VDOT_TOL, CheckResult, MapFn, Violation, case_summary
from verification.lemma1.model import (
    LOCAL_TOL,
    REFERENCES,
    InertiaPath,
    ReducedCase,
    inertia_path_from_trace,
    replace_case,
    simulate,
)

#: one EQ18A-INERTIA run: (index, case, label, t_final [s], inertia path or None)
Eq18aJob = tuple[int, ReducedCase, str, float, InertiaPath | None]

#: drift ratios max_t |^{G[B]}I − I_0|_F / |I_0|_F scanned (the robot's along Task 1: ~0.1, measured
#: by :func:`robot_inertia_path`)
DRIFT_RATIOS = (0.02, 0.05, 0.1, 0.2, 0.4)


def eq18a_form_min_eig(G_B_I0: np.ndarray, G_B_I: np.ndarray, c0: float, c1: float) -> float:
    """With ^{G[B]}I⁻¹ =: P1 in the c1 term, V̇ (22) along (17)+(18a) is the quadratic form

        V̇ = −c0 aᵀPa − c1 bᵀP1 b + c1 bᵀ(P − P1) a = −zᵀ Q z,  z = (a, b), a = h̃̇ + skv, b = h̃,
        Q = [[c0 P, −c1 (P − P1)/2], [−c1 (P − P1)/2, c1 P1]],  P = I_0⁻¹

    (a and b are free coordinates of the state). Returns λ_min(Q)/λ_max(Q): < 0 iff some state
    has V̇ > 0, i.e. Lemma 1's proof fails for that ^{G[B]}I; = the proof's margin for P1 = P."""
    P = np.linalg.inv(np.asarray(G_B_I0, dtype=float))
    P1 = np.linalg.inv(np.asarray(G_B_I, dtype=float))
    X = -0.5 * c1 * (P - P1)
    Q = np.block([[c0 * P, X], [X.T, c1 * P1]])
    lam = np.linalg.eigvalsh(0.5 * (Q + Q.T))
    return float(lam[0] / lam[-1])


def eq18a_job(job: Eq18aJob) -> tuple[dict, list[Violation]]:
    """(index, case, label, t_final, inertia or None) -> (measures, violations) for EQ18A-INERTIA."""
    i, case, label, t_final, inertia = job
    run = simulate(case, t_final, 0.02, rtol=LOCAL_TOL, atol=LOCAL_TOL, inertia=inertia)
    r = run.Vdot / np.maximum(1.0, run.V)
    k = int(np.argmax(r))
    viol = [Violation(float(run.t[j]), float(run.Vdot[j]), float(VDOT_TOL * max(1.0, run.V[j])), i,
                      f"Vdot(22) with the paper's c1 term ({label})") for j in np.flatnonzero(r > VDOT_TOL)]
    assert run.loop is not None and run.loop.inertia is not None, "an EQ18A-INERTIA run has an inertia drift or path"
    inertia_t = run.loop.inertia
    form = min(eq18a_form_min_eig(case.G_B_I0, inertia_t(float(t)), case.c0, case.c1) for t in run.t)
    row = case_summary(i, case)
    row.update(variant=label, drift_ratio=case.drift_ratio, form_min_eig_ratio=form, max_vdot=float(run.Vdot.max()),
               max_vdot_ratio=float(r[k]), at_t=float(run.t[k]), n_positive=int((r > VDOT_TOL).sum()),
               n_samples=int(r.size), max_gap_to_eq23=float(np.abs(run.Vdot - run.Vdot_closed).max()),
               final_error_deg=math.degrees(run.rot_error[-1]))
    return row, viol


def robot_inertia_path(duration: float = 10.0, urdf: str | Path | None = None) -> InertiaPath:
    """The robot's ^{G[B]}I(s(t)) along a closed-loop Task 1 run (task-based controller, default
    parameters, ``verification.loops.closed_loop.run_closed_loop``) of ``duration`` seconds."""
    from controller.model import RobotModel
    from controller.params import ControllerParams
    from verification.loops.closed_loop import run_closed_loop
    from verification.robot.urdf import urdf_path

    urdf = urdf_path() if urdf is None else urdf
    trace = run_closed_loop(urdf, make_reference("task1"), ControllerParams(), duration,
                            record_links=False)
    return inertia_path_from_trace(trace, RobotModel(urdf))


def check_eq18a_inertia(rng: np.random.Generator, quick: bool = False, G_B_I_ref: np.ndarray | None = None,
                        inertia_path: InertiaPath | None = None, ratios: Sequence[float] | None = None,
                        n_per: int | None = None, t_final: float | None = None, map_fn: MapFn = map) -> CheckResult:
    """EQ18A-INERTIA (informational): (18a) as printed, ^{G[B]}I(t)⁻¹ in the c1 term, in the reduced
    loop (17) (which keeps I_0: (15) is enforced by (16)). ^{G[B]}I(t) is an :class:`InertiaDrift`
    of relative size ``ratios`` (default DRIFT_RATIOS; quick: 0.1), random direction, period 8 s,
    and — if given — the robot's own ^{G[B]}I(s(t)) along a closed-loop run (``inertia_path``,
    e.g. :func:`robot_inertia_path`; then I_0 = inertia_path(0)). Cases: random (initial errors up
    to 60°, gains in [30, 75], both references). Reports the worst V̇ (22, along the flow) and
    V̇/max(1, V); a violation is a sample where V̇ > 1e-9·max(1, V) (Lemma 1's conclusion fails)."""
    G_B_I_ref = robot_inertia() if G_B_I_ref is None else np.asarray(G_B_I_ref, dtype=float)
    ratios = ((0.1,) if quick else DRIFT_RATIOS) if ratios is None else tuple(ratios)
    n_per = (2 if quick else 4) if n_per is None else int(n_per)
    t_final = (4.0 if quick else 10.0) if t_final is None else float(t_final)
    jobs: list[Eq18aJob] = []
    for ratio in ratios:
        for j in range(n_per):
            base = random_case(rng, G_B_I_ref, math.radians(60.0), REFERENCES[j % 2])
            case = replace_case(base, drift_ratio=float(ratio), drift_D=random_symmetric_unit(rng))
            jobs.append((len(jobs), case, f"drift {ratio:g}", t_final, None))
    if inertia_path is not None:
        I0 = inertia_path(0.0)
        for j in range(n_per):
            base = random_case(rng, I0, math.radians(60.0), REFERENCES[j % 2])
            jobs.append((len(jobs), replace_case(base, G_B_I0=I0), "robot inertia path", t_final, inertia_path))
    rows: list[dict[str, Any]] = []
    violations: list[Violation] = []
    for row, viol in map_fn(eq18a_job, jobs):
        rows.append(row)
        violations += viol
    by_variant: dict[str, dict[str, Any]] = {}
    for r in rows:
        v = by_variant.setdefault(r["variant"], dict(worst_vdot=-math.inf, worst_vdot_ratio=-math.inf, n_positive=0,
                                                     min_form_eig_ratio=math.inf))
        v["worst_vdot"] = max(v["worst_vdot"], r["max_vdot"])
        v["worst_vdot_ratio"] = max(v["worst_vdot_ratio"], r["max_vdot_ratio"])
        v["n_positive"] += r["n_positive"]
        v["min_form_eig_ratio"] = min(v["min_form_eig_ratio"], r["form_min_eig_ratio"])
    # worst case over states (not only the visited ones): the robot's path at the gain corners
    path_form = None
    if inertia_path is not None:
        I0 = inertia_path.G_B_I[0]
        path_form = {f"c0={c0:g},c1={c1:g}": min(eq18a_form_min_eig(I0, M, c0, c1) for M in inertia_path.G_B_I)
                     for c0, c1 in LOCAL_GAINS}
    positive = [r["drift_ratio"] for r in rows if r["variant"].startswith("drift") and r["n_positive"]]
    measured = dict(
        worst_vdot=max(r["max_vdot"] for r in rows), worst_vdot_ratio=max(r["max_vdot_ratio"] for r in rows),
        smallest_drift_ratio_with_positive_vdot=min(positive) if positive else None,
        robot_path_max_drift_ratio=(None if inertia_path is None else float(max(
            np.linalg.norm(M - inertia_path.G_B_I[0]) for M in inertia_path.G_B_I)
            / np.linalg.norm(inertia_path.G_B_I[0]))),
        robot_path_form_min_eig_ratio=path_form,
        horizon_s=t_final, by_variant=by_variant, runs=rows,
    )
    return CheckResult(measured, violations)
