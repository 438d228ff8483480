"""The requirement registry: what ``jetcub verify`` checks, where each comes from in the paper
(or "ours"), its threshold — written from the constants the checks use, so the prose cannot drift
from the numbers — and the verdict type.

A verdict's status is one of:

- ``pass`` / ``fail``: the requirement was measured and is met / is not met;
- ``info``: an informational row (a finding, not a requirement): measured, nothing to meet;
- ``error``: it could not be measured — the check raised, a window it judges had no samples,
  the coverage it needs is zero, or a run it needs is missing. Never a pass.
- ``n/a``: not applicable to the controller under test (a foreign FMU without the diagnostic
  output the requirement reads); the reason names what is missing.

The document passes when no verdict is ``fail`` or ``error``. Checks live in
:mod:`verification.requirements.tasks` (task runs) and :mod:`verification.requirements.campaigns` (campaigns).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

from controller.paper import JETCAT_MODELS, STABLE_RANGES
from controller.references import ChirpReference
from verification.lemma1 import checks as _l1
from verification.lemma1.sampled import ROUNDING_ULPS
from verification.loops.imperfections import AXES
from verification.requirements import baselines as _baselines
from verification.requirements import references as _references
from verification.requirements import stl
from verification.requirements.figures import FIG2_WINDOW, TASK2_RECOVERY
from verification.requirements.fmu_checks import STATE_STEPS

STATUSES = ("pass", "fail", "info", "error", "n/a")
#: ours: σ6/σ1 of [A B̄] below this counts as rank-deficient (the paper states rank 6, no margin)
RANK_TOL = 1e-3
#: ours: σ3 of J̄_ω^s below this counts as rank-deficient (Sec. IV E reports σ3 ∈ (0.35, 0.55))
SV3_MIN = 0.1
#: FMU-EQUIVALENT: every Trace row of the FMU run within this of the direct run
EQUIVALENCE_TOL = 1e-12
#: PLANT-ORACLE: DART vs pinocchio
ORACLE_TOL = 1e-9
#: PLANT-ORACLE: the momentum rate of one 1 µs DART step from rest vs eq. (2) [N, N m] (O(dt²) ≈ 4e-9 measured)
ORACLE_RATE_TOL = 1e-6
MAX_LISTED = 50
#: the suite's STL specs (specs/paper.toml; they read the constants above): `jetcub verify` judges
#: the requirements they state by them, and those requirements' threshold text is rendered from them
SUITE_SPECS = stl.load_specs()
STL_REQUIREMENTS = tuple(stl.requirement_groups([s for s in SUITE_SPECS if not s.informational]))


def _stl(rid: str) -> str:
    return stl.requirement_threshold(SUITE_SPECS, rid)


def _deg(rad: float) -> str:
    return f"{math.degrees(rad):g}°"


def _range(*names: str) -> str:
    """``30 <= c0, c1 <= 75`` from controller.paper.STABLE_RANGES (the names share one range)."""
    lo, hi = STABLE_RANGES[names[0]]
    if any(STABLE_RANGES[n] != (lo, hi) for n in names):
        raise ValueError(f"STABLE_RANGES of {names} differ; give each its own range")
    return f"{lo:g} <= {', '.join(names)} <= {hi:g}"


@dataclass(frozen=True)
class Requirement:
    """A registry entry: ``id``, one-line ``title``, ``source`` (the paper's section / equation /
    figure, or "ours" with what it is based on), ``threshold`` (prose written from the constants),
    ``informational`` (an info row), ``needs`` (the controller outputs it reads, for n/a)."""

    id: str
    title: str
    source: str
    threshold: str
    informational: bool = False
    needs: tuple[str, ...] = ()


REQUIREMENTS = [
    Requirement("FMU-VALID", "Both FMUs pass fmpy's validate_fmu and fmutool -check with no problem",
                "FMI 2.0 standard (two independent validators: ours)", "0 problems"),
    Requirement("FMU-EQUIVALENT", "The controller FMU in the loop equals the direct controller call on Task 1",
                "ours (FMI 2.0 co-simulation: the FMU must not change the controller)",
                f"every Trace row within {EQUIVALENCE_TOL:g} (5 s; 1 s quick)"),
    Requirement("FMU-STATE", "The controller FMU's state (fmi2Get/SetFMUstate, serialized too) restores the run "
                "bit for bit, the integral (4a) and the QP warm start included",
                "FMI 2.0 §2.1.8 (ours: bit for bit, as FMU-EQUIVALENT)",
                f"save at step {STATE_STEPS[False][0]} of Task 1 (quick {STATE_STEPS[True][0]}), step "
                f"{STATE_STEPS[False][1]} ({STATE_STEPS[True][1]}), restore, step again: every output identical, in "
                "the same instance and in a fresh one; the state holds I_lin, I_0 and the warm start"),
    Requirement("REFERENCES", "The references flown are the paper's: Task 1 roll/pitch amplitude and frequency, "
                "yaw rate; Tasks 2-3 speed, pitch, stop, turn; the chirp's amplitude and frequency",
                "Sec. IV B-D (the printed values of controller/paper.py, measured on the Traces' reference rows)",
                f"values within {_references.VALUE_TOL:g}; durations and delays within {_references.TIME_PERIODS} "
                f"control periods; frequencies within {_references.FREQUENCY_REL:g} relative; amplitudes within "
                "the sampling bound cos(π f Δt)"),
    Requirement("TASK1-COM", "Task 1: CoM error norm below the bound throughout", "Sec. IV C, Fig. 7",
                _stl("TASK1-COM")),
    Requirement("TASK2-COM", "Task 2: CoM error peak bounded, and back under the bound after the stop",
                f"Sec. IV D, Fig. 7 (the {TASK2_RECOVERY:g} s recovery delay is ours: \"after few seconds stability is "
                "recovered\")",
                _stl("TASK2-COM")),
    Requirement("TASK3-COM", "Task 3: CoM error norm below the bound throughout", "Sec. IV D, Fig. 7",
                _stl("TASK3-COM")),
    Requirement("TASK-ATTITUDE", "Task 1 rotation-error RMS after the ramp-in; Tasks 2-3 pitch and yaw error RMS",
                "Sec. IV C-D, Figs. 3, 4, 6 (the RMS bound is ours: the paper shows \"good tracking\")",
                _stl("TASK-ATTITUDE")),
    Requirement("INPUT-BOUNDS", "The QP's solution respects |u1| and |u2| before any clip, and is applied as solved",
                "eq. (7b), Sec. IV B",
                _stl("INPUT-BOUNDS"), needs=("u1_qp", "u2_qp", "u1_qp_tol", "u2_qp_tol")),
    Requirement("THRUST-LIMITS", "The commanded thrust stays within the jets' limits; no NaN, QP failure or "
                "divergence", "Sec. IV D (" + ", ".join(f"{name} {t:g} N" for t, name in JETCAT_MODELS.items()) + ")",
                _stl("THRUST-LIMITS")),
    Requirement("THRUST-SATURATION", "Share of control steps each jet sits at T_min or T_max",
                "ours (the paper reports the thrusts of Task 2 in Fig. 5)", "informational", informational=True),
    Requirement("JOINT-SATURATION", "Share of control steps each joint sits at a position limit",
                "ours (Sec. III assumes the joints barely move)", "informational", informational=True),
    Requirement("INERTIA-DRIFT", "Largest drift of the locked inertia ^{G[B]}I from I_0 per task",
                "Sec. III (\"the inertia rate of change is ≈ 0\", eq. 15)", "informational", informational=True),
    Requirement("RANK-A-BBAR", "[A B̄] keeps rank 6 at every control step of every task", "eq. (20)",
                _stl("RANK-A-BBAR"), needs=("sv_A_B",)),
    Requirement("SV-JW", "J̄_ω^s is full rank at every control step", "eq. (16), Sec. IV E",
                _stl("SV-JW") + " (ours); means compared with the paper's", needs=("sv_Jw",)),
    Requirement("L1-CLOSED-LOOP", "Along Tasks 1-3, V (21) rises over no held control period more than the "
                "measured premise residuals allow", "Lemma 1, eqs. (15), (17c), (20)-(23) in the sampled loop",
                "ΔV_k <= Δt·[(c0+c1)|I_0⁻¹||r15||skv| + |h̃̇+skv+h̃|·(|r20| + |h_B||I_0⁻¹||ṙ15|)] + "
                f"{ROUNDING_ULPS}ε|V| "
                "(every term measured)", needs=("V", "V_plus", "V3", "V3_plus", "eq20_residual_w")),
    Requirement("L1-COVERAGE", "Share of control periods where Lemma 1's premises hold well enough that it "
                "predicts a decrease, per task and phase; the λ_m trade-off", "ours (Lemma 1's premises)",
                "informational; a task with no checked period is an error", informational=True,
                needs=("V", "V_plus")),
    Requirement("L1-REDUCED", "Along the reduced loop (17)+(18), V̇ <= 0; (22) equals (23); V̇ matches dV/dt",
                "Lemma 1, eqs. (17), (18), (21)-(23)",
                f"V̇ <= {_l1.VDOT_TOL:g}·max(1,V); |(22)-(23)| <= {_l1.EQ22_23_RTOL:g} rel.; |V̇ - dV/dt| <= "
                f"{_l1.DVDT_RTOL:g} rel.; errors up to {math.degrees(_l1.REDUCED_MAX_INITIAL):g}°"),
    Requirement("L1-LOCAL", "In the reduced loop the rotation error falls below 1° no later than the linear "
                "analysis predicts for that gain, with margin", "ours: a rate from the linearised loop (Lemma 1 "
                "states local convergence, no rate)", f"t({_deg(_l1.LOCAL_ANGLE_TOL)}) <= {_l1.LOCAL_RATE_MARGIN:g} × "
                f"ln(θ0/{_deg(_l1.LOCAL_ANGLE_TOL)})/λ_slow(c0, c1), "
                f"θ0 up to {_deg(_l1.LOCAL_MAX_INITIAL)}"),
    Requirement("EQ18A-INERTIA", "Reduced loop with ^{G[B]}I in the c1 term of (18a), as printed: worst V̇",
                "eq. (18a) as printed", "informational", informational=True),
    Requirement("LINEAR-ANALYSIS", "Eigenvalues and damping of the linearised attitude loop over c0 x c1",
                "eqs. (17)-(18); the remark on c1 = 2√c0 (Sec. IV B)", "informational", informational=True),
    Requirement("FIG2-COMPARISON", "Chirp experiments with random gains: all stable; the task-based controller "
                "beats the baseline, and the baseline beats holding R_d(0), in every window", "Sec. IV B, Fig. 2",
                f"every run stable; mean rotation error lower in every {FIG2_WINDOW:g} s window, both comparisons"),
    Requirement("STABLE-RANGE", "The paper's gain ranges are stable over the whole chirp", "Sec. IV B",
                f"every grid point inside {_range('c0', 'c1')} and {_range('c2')} stable "
                f"({ChirpReference.duration:g} s chirp)"),
    Requirement("PAPER-AS-PRINTED-TASK1", "Task 1 flown with every option as printed", "Sec. III as printed",
                "informational", informational=True),
    Requirement("PAPER-AS-PRINTED-TASK2", "Task 2 flown with every option as printed", "Sec. III as printed",
                "informational", informational=True),
    Requirement("PAPER-AS-PRINTED-TASK3", "Task 3 flown with every option as printed", "Sec. III as printed",
                "informational", informational=True),
    Requirement("ABLATION", "Each of our options alone switched back to the print, per task",
                "ours (what each deviation from the print is needed for)", "informational", informational=True),
    Requirement("PLANT-ORACLE", "DART and pinocchio agree on CoM, momentum, A(q) and the mass matrix; DART's "
                "momentum rate under the jets and gravity is eq. (2)",
                "eqs. (1)-(3)", f"<= {ORACLE_TOL:g}; one 1 µs DART step from rest: |Δh/Δt − (A T − m g e3)| <= "
                f"{ORACLE_RATE_TOL:g} N"),
]
#: the back-to-back rows: this run's figures against the reviewed, committed ones (verification/baselines/)
REQUIREMENTS += [Requirement(rid, f"Back-to-back with the reviewed run: {what}",
                             "ours (a reviewed run's figures, committed in verification/baselines/<mode>.json)",
                             "each figure |new − baseline| <= abs_tol + rel_tol·|baseline|, its tolerance in the file "
                             f"(closed loop rel {_baselines.TOLERANCES['closed-loop'][0]:g}, shares abs "
                             f"{_baselines.TOLERANCES['share'][1]:g}, "
                             f"counts abs {_baselines.TOLERANCES['count'][1]:g}, "
                             f"analyses rel {_baselines.TOLERANCES['analysis'][0]:g})")
                 for rid, what in _baselines.BASELINE_GROUPS.items()]
#: the robustness rows (verification.pipeline.robustness): findings under imperfections (info), the
#: brackets and tolerances those of verification.loops.imperfections.AXES
REQUIREMENTS += [Requirement(a.rid, f"Robustness margin, {a.title}: the largest magnitude for which each task still "
                             "meets its figures (TASKn-COM, TASK-ATTITUDE, stability), per controller",
                             "ours (robustness under realistic imperfections; the paper assumes none)",
                             f"informational; grid then bisection on {a.bracket_text()} (quick: "
                             f"{a.bracket_text(quick=True)}); a non-monotone axis is reported as such",
                             informational=True) for a in AXES]
REQUIREMENTS += [
    Requirement("MARGIN-COMBINED", "Random combinations of imperfections, each within its own axis's margin: share "
                "that still meets every task's figures", "ours (do the single-axis margins combine?)",
                "informational; seeded draws", informational=True),
    Requirement("FAULT-FLAMEOUT", "A flame-out of each jet at a stated time: bounded or not, for how long, which "
                "requirement fails first", "ours (a fault the controller is not told of; the paper assumes none)",
                "informational (a finding, not a target)", informational=True),
]
BY_ID = {r.id: r for r in REQUIREMENTS}


def extra_requirement(rid: str, title: str, source: str, threshold: str) -> Requirement:
    """A requirement of one run only (a user's spec file: ``jetcub verify --spec``, ``jetcub
    monitor``): its verdicts carry it (``Verdict(..., requirement=...)``), the registry is not
    changed. Its id must not be one of the suite's."""
    if rid in BY_ID:
        raise ValueError(f"requirement id {rid!r} is one of the suite's own requirements; give a run's own "
                         "requirement another id")
    return Requirement(rid, title, source, threshold)


@dataclass
class Verdict:
    """One requirement's verdict: ``status`` (STATUSES), ``measured`` (a sentence with units),
    ``value`` (the headline number, or None), violations (capped; the count is complete),
    evidence files, a JSON-able ``details`` dict, and ``reason`` (why error / n/a); ``robustness``
    the STL robustness of its worst spec (verification.requirements.stl.robustness_summary) or None
    where no spec states it; ``requirement`` for a run's own requirement (:func:`extra_requirement`)."""

    id: str
    status: str
    measured: str
    value: float | None = None
    violations: list = field(default_factory=list)
    n_violations: int = 0
    evidence: list = field(default_factory=list)
    details: dict = field(default_factory=dict)
    reason: str = ""
    robustness: dict | None = None
    requirement: Requirement | None = None

    def __post_init__(self) -> None:
        if self.requirement is None and self.id not in BY_ID:
            raise ValueError(f"Verdict: id {self.id!r} is not a registered requirement (a run's own requirement "
                             "comes with requirement=extra_requirement(...))")
        if self.requirement is not None and (self.requirement.id != self.id or self.id in BY_ID):
            raise ValueError(f"Verdict {self.id}: requirement= is for a run's own requirement with the same id, "
                             f"got {self.requirement.id!r}")
        if self.status not in STATUSES:
            raise ValueError(f"Verdict {self.id}: status {self.status!r}; expected one of {STATUSES}")
        if self.status == "pass" and self.entry.informational:
            self.status = "info"

    @property
    def entry(self) -> Requirement:
        """The requirement this verdict judges (the registry's, or the run's own)."""
        return self.requirement or BY_ID[self.id]

    def as_dict(self) -> dict:
        """The verdicts.json entry."""
        r = self.entry
        d = {"id": r.id, "title": r.title, "source": r.source, "threshold": r.threshold,
             "measured": self.measured, "value": _finite_or_none(self.value), "status": self.status,
             "evidence": self.evidence}
        if self.reason:
            d["reason"] = self.reason
        d["robustness"] = self.robustness
        return d

    def details_dict(self) -> dict:
        """The requirement_details.json entry: violations (capped, with the full count) and details."""
        return {"id": self.id, "status": self.status, "reason": self.reason, "n_violations": self.n_violations,
                "violations": self.violations[:MAX_LISTED], "details": self.details}


def _finite_or_none(x):
    if isinstance(x, bool) or x is None:
        return x
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def error(rid: str, reason: str, details: dict | None = None, requirement: Requirement | None = None) -> Verdict:
    """A requirement that could not be measured: status error, the reason as its measured text."""
    return Verdict(rid, "error", f"not measured: {reason}", None, details=dict(details or {}), reason=reason,
                   requirement=requirement)


def judged(rid: str, ok: bool) -> str:
    """pass/fail, or info for an informational row."""
    return "info" if BY_ID[rid].informational else ("pass" if ok else "fail")


def status_of_parts(rid: str, parts: list[str]) -> str:
    """The status of a verdict made of several figures: error if any is error, else fail if any
    fails, else pass (info for an informational row)."""
    if "error" in parts:
        return "error"
    return judged(rid, "fail" not in parts)


def passed(statuses: Iterable[str]) -> bool:
    """No status is a fail or an error."""
    return all(s not in ("fail", "error") for s in statuses)


def verdicts_document(verdicts: list[Verdict], provenance: dict, suite_version: str,
                      outputs_failed: list[str] | None = None, registered: bool = True) -> dict:
    """The verdicts.json document. With ``registered`` (jetcub verify) a registered requirement
    without a verdict is listed as an error (nothing is skipped silently); without (jetcub
    monitor) the document holds the given verdicts only. Registered requirements come in the
    registry's order, a run's own after them in the order given. ``outputs_failed`` names evidence
    files that could not be written. ``summary`` counts the statuses; ``exit_code`` is what
    ``jetcub verify`` returns: 0 all pass, 1 a requirement failed, 3 any error or failed output."""
    reqs = [v.as_dict() for v in verdicts]
    seen = {v.id for v in verdicts}
    for r in REQUIREMENTS if registered else ():
        if r.id not in seen:
            reqs.append(error(r.id, "no check produced a result").as_dict())
    order = {r.id: i for i, r in enumerate(REQUIREMENTS)}
    reqs.sort(key=lambda r: order.get(r["id"], len(order)))
    counts = {s: sum(r["status"] == s for r in reqs) for s in STATUSES}
    outputs_failed = list(outputs_failed or [])
    code = 3 if counts["error"] or outputs_failed else (1 if counts["fail"] else 0)
    return {"suite_version": suite_version, "passed": code == 0, "exit_code": code, "summary": counts,
            "outputs_failed": outputs_failed, "requirements": reqs, "provenance": provenance}
