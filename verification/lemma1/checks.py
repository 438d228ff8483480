"""The Lemma 1 requirements measured on the reduced loop (:mod:`verification.lemma1.model`):
L1-REDUCED (V̇ ≤ 0 along (17)+(18)) and L1-LOCAL (convergence against the linear prediction);
EQ18A-INERTIA (the printed c1 term of (18a)) is in :mod:`verification.lemma1.eq18a`.

Each check takes an injected ``numpy.random.Generator`` (every random number comes from it, so a
seed reproduces a run bit for bit) and ``quick`` (few cases, short horizons), and returns a
:class:`CheckResult` = (measured: JSON-able dict, violations: list of :class:`Violation` (time,
value, bound, ...)). The thresholds are defined once, here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from controller.frames import axis_angle_to_R
from verification.lemma1.cases import (
    random_case,
    robot_inertia,
    uniform_rotation_from,
    unit_vector_from,
)
from verification.lemma1.model import (
    ATOL,
    FD_STEP,
    LOCAL_TOL,
    REFERENCES,
    RTOL,
    ReducedCase,
    ReducedRun,
    numerical_dVdt,
    replace_case,
    simulate,
)

#: L1-REDUCED: V̇ ≤ VDOT_TOL · max(1, V) at every sample
VDOT_TOL = 1e-9
#: L1-REDUCED: |V̇(22) − V̇(23)| ≤ EQ22_23_RTOL · |V̇(23)| (see ``check_l1_reduced`` for the floor)
EQ22_23_RTOL = 1e-9
#: L1-REDUCED: |V̇(22) − dV/dt (numerical)| ≤ DVDT_RTOL · |V̇(22)|
DVDT_RTOL = 1e-3
#: L1-LOCAL: rotation error below this [rad] (within a time from the linear analysis, see
#: check_l1_local) ...
LOCAL_ANGLE_TOL = math.radians(1.0)
#: ... for initial errors up to this [rad]
LOCAL_MAX_INITIAL = math.radians(60.0)
#: L1-REDUCED: initial attitude errors up to this [rad]
REDUCED_MAX_INITIAL = math.radians(120.0)

#: ``map``-like: (job function, jobs) -> results in job order (the builtin, a process pool's, an executor's mapper)
MapFn = Callable[[Callable[[Any], Any], Iterable[Any]], Iterable[Any]]


# ---------------------------------------------------------------------------------------------
# Check results
# ---------------------------------------------------------------------------------------------


class Violation(NamedTuple):
    """One sample where a bound is broken: (time [s], value, bound, case index, quantity)."""

    time: float
    value: float
    bound: float
    case: int = -1
    quantity: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dict(time=float(self.time), value=float(self.value), bound=float(self.bound), case=int(self.case),
                    quantity=self.quantity)


class CheckResult(NamedTuple):
    """(measured: JSON-able dict, violations: list of Violation); ``passed`` = no violation."""

    measured: dict[str, Any]
    violations: list[Violation]

    @property
    def passed(self) -> bool:
        return not self.violations

    def to_dict(self, max_violations: int = 50) -> dict[str, Any]:
        return dict(measured=self.measured, n_violations=len(self.violations),
                    violations=[v.to_dict() for v in self.violations[:max_violations]])


def _json_float(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


# ---------------------------------------------------------------------------------------------
# Per-run measures (shared by the checks, the property tests and the explorer)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class L1Margins:
    """Lemma 1 measures of one run (all maxima over the samples).

    vdot_ratio: max V̇/max(1, V) (must be ≤ VDOT_TOL); eq22_23: max r2, dvdt: max r3 (see
    :func:`l1_margins`) over the samples where the stencil fits; n_dvdt: how many samples that is;
    n_floor_eq22_23, n_floor_dvdt: samples where the rounding floor, not the relative term, sets the
    bound (the quantities are at rounding level there, e.g. a zero initial error)."""

    vdot_ratio: float
    vdot_ratio_t: float
    eq22_23: float
    eq22_23_t: float
    dvdt: float
    dvdt_t: float
    n_dvdt: int
    n_floor_eq22_23: int = 0
    n_floor_dvdt: int = 0


EPS = float(np.finfo(float).eps)


def rounding_floors(run: ReducedRun, h: float = FD_STEP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rounding resolution of the compared quantities at each sample (not tuning knobs):

    δV  = 16 ε (3 (c0 + c1) + V): V (21) evaluated in floating point (tr(1 − R_dᵀR) of entries of
          size 1 scaled by (c0 + c1)/2, plus terms of size V); seen: V = ±1e-14 along an exact
          zero-error trajectory with c0 = c1 = 30;
    δV̇  = δV (1 + (c0 + c1) |I_0⁻¹|₂): the same resolution times the fastest rate of the loop;
    e_FD = 1.5 δV / h: the rounding error of the 5-point difference (Σ|weights| = 18/12h) of V.

    Returns (δV, δV̇, e_FD) per sample."""
    c = run.case
    dV = 16.0 * EPS * (3.0 * (c.c0 + c.c1) + np.abs(run.V))
    dVdot = dV * (1.0 + (c.c0 + c.c1) * np.linalg.norm(np.linalg.inv(c.G_B_I0), 2))
    return dV, dVdot, 1.5 * dV / h


def l1_margins(run: ReducedRun, with_dvdt: bool = True) -> tuple[L1Margins, dict[str, np.ndarray]]:
    """Margins of one run and the per-sample arrays (for the violations):

    r1 = V̇/max(1, V); r2 = |V̇22 − V̇23| / max(|V̇23|, S, δV̇); r3 = |V̇22 − dV/dt| / (|V̇22| + e_FD/1e-3)
    — i.e. r3 ≤ 1e-3 ⟺ |V̇22 − dV/dt| ≤ 1e-3 |V̇22| + e_FD (see :func:`rounding_floors`)."""
    scale1 = np.maximum(1.0, run.V)
    r1 = run.Vdot / scale1
    _, dVdot, e_fd = rounding_floors(run)
    den2 = np.maximum(np.maximum(np.abs(run.Vdot_closed), run.Vdot_terms), dVdot)
    r2 = np.abs(run.Vdot - run.Vdot_closed) / den2
    if with_dvdt:
        ok, num = numerical_dVdt(run)
        den3 = np.abs(run.Vdot) + e_fd / DVDT_RTOL
        r3 = np.where(ok, np.abs(run.Vdot - np.where(ok, num, 0.0)) / den3, 0.0)
    else:
        ok, num, r3 = np.zeros(run.t.size, dtype=bool), np.full(run.t.size, np.nan), np.zeros(run.t.size)
    i1, i2, i3 = int(np.argmax(r1)), int(np.argmax(r2)), int(np.argmax(r3))
    m = L1Margins(float(r1[i1]), float(run.t[i1]), float(r2[i2]), float(run.t[i2]),
                  float(r3[i3]) if ok.any() else float("nan"), float(run.t[i3]), int(ok.sum()),
                  int((dVdot > np.maximum(np.abs(run.Vdot_closed), run.Vdot_terms)).sum()),
                  int((ok & (e_fd > DVDT_RTOL * np.abs(run.Vdot))).sum()))
    return m, dict(r1=r1, r2=r2, r3=r3, ok=ok, dVdt=num)


def l1_violations(run: ReducedRun, arrays: dict[str, np.ndarray], case_index: int) -> list[Violation]:
    """The samples of one run (case ``case_index``) that break a bound of L1-REDUCED; ``arrays`` from
    :func:`l1_margins`."""
    out = []
    for i in np.flatnonzero(run.Vdot > VDOT_TOL * np.maximum(1.0, run.V)):
        out.append(Violation(float(run.t[i]), float(run.Vdot[i]), float(VDOT_TOL * max(1.0, run.V[i])), case_index,
                             "Vdot(22) <= 1e-9 max(1, V)"))
    for i in np.flatnonzero(arrays["r2"] > EQ22_23_RTOL):
        out.append(Violation(float(run.t[i]), float(arrays["r2"][i]), EQ22_23_RTOL, case_index,
                             "(22) vs (23): relative difference"))
    for i in np.flatnonzero(arrays["ok"] & (arrays["r3"] > DVDT_RTOL)):
        out.append(Violation(float(run.t[i]), float(arrays["r3"][i]), DVDT_RTOL, case_index,
                             "(22) vs numerical dV/dt: relative difference"))
    return out


# ---------------------------------------------------------------------------------------------
# Jobs (module-level, picklable: a requirement registry may pass a process pool's ``map``)
# ---------------------------------------------------------------------------------------------


def case_summary(i: int, case: ReducedCase) -> dict[str, Any]:
    """The row fields every check reports for case ``i``: reference, gains, initial error, I_0's eigenvalues."""
    return dict(case=i, reference=case.reference, c0=case.c0, c1=case.c1,
                initial_error_deg=math.degrees(case.initial_error_angle),
                I0_eigenvalues=np.linalg.eigvalsh(case.G_B_I0).tolist())


def l1_reduced_job(job: tuple[int, ReducedCase, float, float]) -> tuple[dict[str, Any], list[Violation]]:
    """(index, case, t_final, sample_dt) -> (per-case measures, violations) for L1-REDUCED."""
    i, case, t_final, dt = job
    run = simulate(case, t_final, dt)
    m, arrays = l1_margins(run)
    row = case_summary(i, case)
    row.update(max_vdot_ratio=m.vdot_ratio, max_vdot_ratio_t=m.vdot_ratio_t, max_eq22_23_rel=m.eq22_23,
               max_dvdt_rel=_json_float(m.dvdt), max_dvdt_rel_t=m.dvdt_t, n_dvdt_samples=m.n_dvdt,
               n_floor_eq22_23=m.n_floor_eq22_23, n_floor_dvdt=m.n_floor_dvdt,
               V0=float(run.V[0]), V_end=float(run.V[-1]), final_error_deg=math.degrees(run.rot_error[-1]),
               quat_norm_drift=run.quat_norm_drift, nfev=run.nfev)
    return row, l1_violations(run, arrays, i)


def local_job(job: tuple[int, ReducedCase, str, float, float, float | None]) -> dict[str, Any]:
    """(index, case, group, nominal initial error [deg], horizon [s], predicted time [s] or None) ->
    convergence measures for L1-LOCAL."""
    i, case, group, angle_deg, horizon, t_pred = job
    run = simulate(case, horizon, 0.05, rtol=LOCAL_TOL, atol=LOCAL_TOL)
    tc = convergence_time(run)
    row = case_summary(i, case)
    bound = None if t_pred is None else LOCAL_RATE_MARGIN * t_pred
    row.update(initial_error_deg=angle_deg, group=group, convergence_time_s=_json_float(tc),
               predicted_time_s=t_pred, bound_s=bound,
               converged=bool(tc <= horizon), within_bound=bool(bound is not None and tc <= bound),
               final_error_deg=math.degrees(run.rot_error[-1]), horizon_s=horizon)
    return row


def _rate_job(job: tuple[np.ndarray, str, float, float]) -> float:
    I0, reference, c0, c1 = job
    return linear_decay_rate(I0, c0, c1, reference)


def linear_decay_rate(G_B_I0: np.ndarray, c0: float, c1: float, reference: str) -> float:
    """The slowest decay rate [1/s] of the loop linearised about R = R_d (verification.lemma1.linear):
    −max Re(eig A) for a constant R_d, −max Floquet exponent along Task 1's periodic R_d(t)."""
    from verification.lemma1.linear import floquet_task1, linear_A

    if reference == "task1":
        return floquet_task1(G_B_I0, c0, c1)["slowest_rate"]
    return float(-np.linalg.eigvals(linear_A(G_B_I0, c0, c1)).real.max())


def linear_time_to_1deg(rate: float, initial_error_rad: float) -> float:
    """The time [s] a mode decaying at ``rate`` [1/s] takes to bring an error of
    ``initial_error_rad`` to 1°: ln(θ0 / 1°) / rate (inf if not decaying)."""
    if rate <= 0:
        return math.inf
    return max(0.0, math.log(initial_error_rad / LOCAL_ANGLE_TOL)) / rate


# ---------------------------------------------------------------------------------------------
# L1-REDUCED
# ---------------------------------------------------------------------------------------------


def l1_reduced_cases(rng: np.random.Generator, n: int, G_B_I_ref: np.ndarray) -> list[ReducedCase]:
    """n cases, alternately tracked (Task 1's R_d(t)) and constant R_d; the first two start at the
    largest initial error (120°), the others uniform in [0, 120°] (see :func:`random_case`)."""
    return [random_case(rng, G_B_I_ref, REDUCED_MAX_INITIAL, REFERENCES[i % 2],
                        angle=REDUCED_MAX_INITIAL if i < 2 else None) for i in range(n)]


def check_l1_reduced(rng: np.random.Generator, quick: bool = False, G_B_I_ref: np.ndarray | None = None,
                     n_cases: int | None = None, t_final: float | None = None, map_fn: MapFn = map,
                     law: dict[str, Any] | None = None) -> CheckResult:
    """L1-REDUCED (Lemma 1, eqs. 17–18, 21–23) over random cases (:func:`l1_reduced_cases`: I_0
    near the robot's, c0, c1 in [30, 75], initial errors up to 120°, |ω̃(0)| ≤ 0.5 rad/s):

    1. V̇ (22) along the flow ≤ 1e-9·max(1, V) at every sample;
    2. |V̇(22) − V̇(23)| ≤ 1e-9·max(|V̇(23)|, S, δV̇), S = Σ|terms of (22)|: relative to the closed
       form, and to the size of the terms summed in (22) where they cancel (a floating-point sum
       is accurate relative to Σ|terms|, not to the sum), δV̇ the rounding resolution;
    3. |V̇(22) − dV/dt| ≤ 1e-3·|V̇(22)| + e_FD, dV/dt by a 5-point central difference of V along the
       dense output (step FD_STEP), e_FD that difference's own rounding error.
    δV̇ and e_FD (:func:`rounding_floors`) only matter where V is at rounding level (e.g. a case
    with zero initial error: V = ±1e-14); the samples where they set the bound are counted.

    Defaults: 16 cases of 6 s (quick: 4 of 2 s), samples every 0.01 s (quick: 0.02 s).
    ``map_fn``: e.g. a process pool's ``map`` (the cases are drawn here, so results do not depend
    on it). ``law``: ReducedCase fields overriding every case's, e.g. {"drift_ratio": 0.3} (the
    printed c1 term of (18a) with a drifting inertia, for which (22) and (23) differ)."""
    G_B_I_ref = robot_inertia() if G_B_I_ref is None else np.asarray(G_B_I_ref, dtype=float)
    t_final = (2.0 if quick else 6.0) if t_final is None else float(t_final)
    n = (4 if quick else 16) if n_cases is None else int(n_cases)
    dt = 0.02 if quick else 0.01
    cases = l1_reduced_cases(rng, n, G_B_I_ref)
    if law:
        cases = [replace_case(c, **law) for c in cases]
    rows, violations = [], []
    for row, viol in map_fn(l1_reduced_job, [(i, c, t_final, dt) for i, c in enumerate(cases)]):
        rows.append(row)
        violations += viol
    dv = [c["max_dvdt_rel"] for c in rows if c["max_dvdt_rel"] is not None]
    measured = dict(
        n_cases=n, horizon_s=t_final, sample_dt_s=dt, rtol=RTOL, atol=ATOL, fd_step_s=FD_STEP,
        worst_vdot_ratio=max(c["max_vdot_ratio"] for c in rows),
        worst_eq22_23_rel=max(c["max_eq22_23_rel"] for c in rows),
        worst_dvdt_rel=max(dv) if dv else None,
        max_quat_norm_drift=max(c["quat_norm_drift"] for c in rows),
        n_samples_floor_eq22_23=sum(c["n_floor_eq22_23"] for c in rows),
        n_samples_floor_dvdt=sum(c["n_floor_dvdt"] for c in rows),
        n_samples=sum(c["n_dvdt_samples"] for c in rows),
        thresholds=dict(vdot=VDOT_TOL, eq22_23=EQ22_23_RTOL, dvdt=DVDT_RTOL),
        cases=rows,
    )
    return CheckResult(measured, violations)


# ---------------------------------------------------------------------------------------------
# L1-LOCAL
# ---------------------------------------------------------------------------------------------


def convergence_time(run: ReducedRun, tol: float = LOCAL_ANGLE_TOL) -> float:
    """First sample time from which the rotation error stays below ``tol`` up to the end of the
    run [s]; inf if it is not below at the end."""
    above = np.flatnonzero(run.rot_error >= tol)
    if above.size == 0:
        return float(run.t[0])
    if above[-1] == run.t.size - 1:
        return math.inf
    return float(run.t[above[-1] + 1])


#: gains of L1-LOCAL: the corners of the paper's range and its centre
LOCAL_GAINS = ((30.0, 30.0), (30.0, 75.0), (75.0, 30.0), (75.0, 75.0), (52.5, 52.5))
#: initial errors [deg] of L1-LOCAL's requirement (the largest matters most: the time to reach 1°
#: grows with the initial error) and of the scan beyond it (informational)
LOCAL_REQUIRED_DEG = (30.0, 60.0)
LOCAL_SCAN_DEG = (90.0, 120.0, 150.0, 170.0, 178.0)
#: ours: L1-LOCAL allows the nonlinear loop this factor over the linear prediction (the linear
#: rate is the asymptotic one; from tens of degrees the loop starts nonlinear)
LOCAL_RATE_MARGIN = 1.5
#: the runs go this long past their bound, to see the error stay below 1° [s]
LOCAL_EXTRA = 5.0


def check_l1_local(rng: np.random.Generator, quick: bool = False, G_B_I_ref: np.ndarray | None = None,
                   required_deg: Sequence[float] | None = None, scan_deg: Sequence[float] | None = None,
                   gains: Sequence[tuple[float, float]] | None = None, references: Sequence[str] | None = None,
                   scan_references: Sequence[str] = ("constant",), map_fn: MapFn = map,
                   law: dict[str, Any] | None = None) -> CheckResult:
    """L1-LOCAL (ours): from rest relative to R_d (ω̃ = 0, h̃̇ = 0) and an initial attitude error θ0
    (random axis) up to 60°, the rotation error falls below 1° — and stays below — no later than
    LOCAL_RATE_MARGIN × the time the slowest mode of the loop linearised about R = R_d predicts for
    that gain and inertia, ln(θ0/1°)/λ_slow (:func:`linear_decay_rate`: the eigenvalues for a
    constant R_d; the Floquet exponents along Task 1's periodic R_d(t), whose rotation slows the
    loop: 0.13 1/s for c0 = c1 against 0.5 1/s at rest). Lemma 1 claims local asymptotic stability
    and no rate; the linearisation gives the rate the loop must reach near the equilibrium, the
    margin covers the nonlinear start from tens of degrees. I_0 is the robot's (home posture); gains:
    the corners and the centre of [30, 75]²;
    both references (constant R_d and Task 1's R_d(t)). Initial errors beyond 60° (LOCAL_SCAN_DEG,
    centre gains, ``scan_references``) are informational: whether it converges within twice the
    bound. Quick: 60° only, gains (30, 75) and the centre with constant R_d, the centre with Task
    1, and a 120° scan (constant R_d). ``law``: ReducedCase fields overriding every case's, e.g.
    {"drift_ratio": 0.4} (the printed c1 term with a drifting inertia)."""
    I0 = robot_inertia() if G_B_I_ref is None else np.asarray(G_B_I_ref, dtype=float)
    specs, k = [], 0

    def add(group, ang, c0c1, ref):
        nonlocal k
        axis = unit_vector_from(rng.uniform(), rng.uniform())
        case = ReducedCase(G_B_I0=I0, c0=c0c1[0], c1=c0c1[1], E0=axis_angle_to_R(axis, math.radians(ang)),
                           reference=ref,
                           R_d0=uniform_rotation_from(*rng.uniform(size=3)) if ref == "constant" else np.eye(3))
        if law:
            case = replace_case(case, **law)
        specs.append((k, case, group, float(ang)))
        k += 1

    if quick and required_deg is None and scan_deg is None and gains is None and references is None:
        for c in ((30.0, 75.0), (52.5, 52.5)):
            add("required", 60.0, c, "constant")
        add("required", 60.0, (52.5, 52.5), "task1")
        add("scan", 120.0, (52.5, 52.5), "constant")
    else:
        refs = REFERENCES if references is None else tuple(references)
        for ref in refs:
            for ang in (LOCAL_REQUIRED_DEG if required_deg is None else required_deg):
                for c in (LOCAL_GAINS if gains is None else gains):
                    add("required", float(ang), c, ref)
            if ref in scan_references:
                for ang in (LOCAL_SCAN_DEG if scan_deg is None else scan_deg):
                    add("scan", float(ang), (52.5, 52.5), ref)
    # the linear rate of every (reference, gains), computed once (the Floquet analysis takes ~1 s)
    keys = sorted({(c.reference, c.c0, c.c1) for _, c, _, _ in specs})
    rates = dict(zip(keys, map_fn(_rate_job, [(I0, *key) for key in keys])))
    jobs = []
    for i, case, group, ang in specs:
        t_pred = linear_time_to_1deg(rates[(case.reference, case.c0, case.c1)], math.radians(ang))
        factor = LOCAL_RATE_MARGIN if group == "required" else 2 * LOCAL_RATE_MARGIN
        jobs.append((i, case, group, ang, factor * t_pred + LOCAL_EXTRA, t_pred))
    rows = list(map_fn(local_job, jobs))
    for r in rows:
        r["linear_rate"] = rates[(r["reference"], r["c0"], r["c1"])]
    violations = [Violation(r["bound_s"], r["convergence_time_s"] if r["convergence_time_s"] is not None else math.inf,
                            r["bound_s"], r["case"],
                            f"time to 1° [s] from {r['initial_error_deg']:g} deg ({r['reference']}, c0={r['c0']:g}, "
                            f"c1={r['c1']:g}; linear prediction {r['predicted_time_s']:.3g} s)")
                  for r in rows if r["group"] == "required" and not r["within_bound"]]

    def largest(ref=None):
        a = [r["initial_error_deg"] for r in rows if r["converged"] and (ref is None or r["reference"] == ref)]
        return max(a) if a else None

    req = [r for r in rows if r["group"] == "required"]
    ratios = [(r["convergence_time_s"] if r["convergence_time_s"] is not None else math.inf) / r["predicted_time_s"]
              for r in req if r["predicted_time_s"]]
    measured = dict(
        largest_converged_initial_error_deg=largest(),
        largest_converged_by_reference={ref: largest(ref) for ref in sorted({r["reference"] for r in rows})},
        n_required=len(req), n_required_failed=len(violations),
        worst_time_over_prediction=_json_float(max(ratios)) if ratios else None,
        margin=LOCAL_RATE_MARGIN, tolerance_deg=math.degrees(LOCAL_ANGLE_TOL), runs=rows,
        linear_rates={f"{ref} c0={c0:g} c1={c1:g}": rate for (ref, c0, c1), rate in rates.items()},
    )
    return CheckResult(measured, violations)
