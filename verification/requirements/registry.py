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
from dataclasses import dataclass, field

from controller.paper import COM_ERROR_BOUND, JETCAT_MODELS, TASK2_COM_PEAK, U1_MAX, U2_MAX

from verification.requirements.figures import ATTITUDE_RMS, TASK2_RECOVERY, TASK2_RECOVERY_START

STATUSES = ("pass", "fail", "info", "error", "n/a")
#: ours: σ6/σ1 of [A B̄] below this counts as rank-deficient (the paper states rank 6, no margin)
RANK_TOL = 1e-3
#: ours: σ3 of J̄_ω^s below this counts as rank-deficient (Sec. IV E reports σ3 ∈ (0.35, 0.55))
SV3_MIN = 0.1
#: FMU-EQUIVALENT: every Trace row of the FMU run within this of the direct run
EQUIVALENCE_TOL = 1e-12
#: PLANT-ORACLE: DART vs pinocchio
ORACLE_TOL = 1e-9
MAX_LISTED = 50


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


def _mm(x: float) -> str:
    return f"{1e3 * x:g} mm"


_DEG = math.degrees

REQUIREMENTS = [
    Requirement("FMU-VALID", "Both FMUs pass fmpy's validate_fmu and fmutool -check with no problem",
                "FMI 2.0 standard (two independent validators: ours)", "0 problems"),
    Requirement("FMU-EQUIVALENT", "The controller FMU in the loop equals the direct controller call on Task 1",
                "ours (FMI 2.0 co-simulation: the FMU must not change the controller)",
                f"every Trace row within {EQUIVALENCE_TOL:g} (5 s; 1 s quick)"),
    Requirement("TASK1-COM", "Task 1: CoM error norm below the bound throughout", "Sec. IV C, Fig. 7",
                f"< {_mm(COM_ERROR_BOUND)}"),
    Requirement("TASK2-COM", "Task 2: CoM error peak bounded, and back under the bound after the stop",
                f"Sec. IV D, Fig. 7 (the {TASK2_RECOVERY:g} s recovery delay is ours: \"after few seconds stability is "
                "recovered\")",
                f"peak <= {_mm(TASK2_COM_PEAK)}; < {_mm(COM_ERROR_BOUND)} from t = {TASK2_RECOVERY_START:g} s"),
    Requirement("TASK3-COM", "Task 3: CoM error norm below the bound throughout", "Sec. IV D, Fig. 7",
                f"< {_mm(COM_ERROR_BOUND)}"),
    Requirement("TASK-ATTITUDE", "Task 1 rotation-error RMS after the ramp-in; Tasks 2-3 pitch and yaw error RMS",
                "Sec. IV C-D, Figs. 3, 4, 6 (the RMS bound is ours: the paper shows \"good tracking\")",
                f"<= {_DEG(ATTITUDE_RMS):g} deg"),
    Requirement("INPUT-BOUNDS", "The QP's solution respects |u1| and |u2| before any clip, and is applied as solved",
                "eq. (7b), Sec. IV B",
                f"|u1| <= {U1_MAX:g} N/s, |u2| <= {_DEG(U2_MAX):g} deg/s, each + OSQP's stated tolerance; no clip "
                "beyond that tolerance; no safe input", needs=("u1_qp", "u2_qp", "u1_qp_tol", "u2_qp_tol")),
    Requirement("THRUST-LIMITS", "The commanded thrust stays within the jets' limits; no NaN, QP failure or "
                "divergence", "Sec. IV D (" + ", ".join(f"{name} {t:g} N" for t, name in JETCAT_MODELS.items()) + ")",
                "T_min <= T_k + u1·Δt <= T_max (± QP tolerance·Δt); the plant clips nothing beyond it"),
    Requirement("THRUST-SATURATION", "Share of control steps each jet sits at T_min or T_max",
                "ours (the paper reports the thrusts of Task 2 in Fig. 5)", "informational", informational=True),
    Requirement("JOINT-SATURATION", "Share of control steps each joint sits at a position limit",
                "ours (Sec. III assumes the joints barely move)", "informational", informational=True),
    Requirement("INERTIA-DRIFT", "Largest drift of the locked inertia ^{G[B]}I from I_0 per task",
                "Sec. III (\"the inertia rate of change is ≈ 0\", eq. 15)", "informational", informational=True),
    Requirement("RANK-A-BBAR", "[A B̄] keeps rank 6 at every control step of every task", "eq. (20)",
                f"σ6/σ1 >= {RANK_TOL:g} (ours)", needs=("sv_A_B",)),
    Requirement("SV-JW", "J̄_ω^s is full rank at every control step", "eq. (16), Sec. IV E",
                f"σ3 >= {SV3_MIN:g} (ours); means compared with the paper's", needs=("sv_Jw",)),
    Requirement("L1-CLOSED-LOOP", "Along Tasks 1-3, V (21) rises over no held control period more than the "
                "measured premise residuals allow", "Lemma 1, eqs. (15), (17c), (20)-(23) in the sampled loop",
                "ΔV_k <= Δt·[(c0+c1)|I_0⁻¹||r15||skv| + |h̃̇+skv+h̃|·(|r20| + |h_B||I_0⁻¹||ṙ15|)] + 64ε|V| "
                "(every term measured)", needs=("V", "V_plus", "V3", "V3_plus", "eq20_residual_w")),
    Requirement("L1-COVERAGE", "Share of control periods where Lemma 1's premises hold well enough that it "
                "predicts a decrease, per task and phase; the λ_m trade-off", "ours (Lemma 1's premises)",
                "informational; a task with no checked period is an error", informational=True,
                needs=("V", "V_plus")),
    Requirement("L1-REDUCED", "Along the reduced loop (17)+(18), V̇ <= 0; (22) equals (23); V̇ matches dV/dt",
                "Lemma 1, eqs. (17), (18), (21)-(23)",
                "V̇ <= 1e-9·max(1,V); |(22)-(23)| <= 1e-9 rel.; |V̇ - dV/dt| <= 1e-3 rel.; errors up to 120°"),
    Requirement("L1-LOCAL", "In the reduced loop the rotation error falls below 1° no later than the linear "
                "analysis predicts for that gain, with margin", "ours: a rate from the linearised loop (Lemma 1 "
                "states local convergence, no rate)", "t(1°) <= 1.5 × ln(θ0/1°)/λ_slow(c0, c1), θ0 up to 60°"),
    Requirement("EQ18A-INERTIA", "Reduced loop with ^{G[B]}I in the c1 term of (18a), as printed: worst V̇",
                "eq. (18a) as printed", "informational", informational=True),
    Requirement("LINEAR-ANALYSIS", "Eigenvalues and damping of the linearised attitude loop over c0 x c1",
                "eqs. (17)-(18); the remark on c1 = 2√c0 (Sec. IV B)", "informational", informational=True),
    Requirement("FIG2-COMPARISON", "Chirp experiments with random gains: all stable; the task-based controller "
                "beats the baseline, and the baseline beats holding R_d(0), in every window", "Sec. IV B, Fig. 2",
                "every run stable; mean rotation error lower in every 5 s window, both comparisons"),
    Requirement("STABLE-RANGE", "The paper's gain ranges are stable over the whole chirp", "Sec. IV B",
                "every grid point inside 30 <= c0, c1 <= 75 and 20 <= c2 <= 60 stable (40 s chirp)"),
    Requirement("PAPER-AS-PRINTED-TASK1", "Task 1 flown with every option as printed", "Sec. III as printed",
                "informational", informational=True),
    Requirement("PAPER-AS-PRINTED-TASK2", "Task 2 flown with every option as printed", "Sec. III as printed",
                "informational", informational=True),
    Requirement("PAPER-AS-PRINTED-TASK3", "Task 3 flown with every option as printed", "Sec. III as printed",
                "informational", informational=True),
    Requirement("ABLATION", "Each of our options alone switched back to the print, per task",
                "ours (what each deviation from the print is needed for)", "informational", informational=True),
    Requirement("PLANT-ORACLE", "DART and pinocchio agree on CoM, momentum, A(q) and the mass matrix",
                "eqs. (1)-(3)", f"<= {ORACLE_TOL:g}"),
]
BY_ID = {r.id: r for r in REQUIREMENTS}


@dataclass
class Verdict:
    """One requirement's verdict: ``status`` (STATUSES), ``measured`` (a sentence with units),
    ``value`` (the headline number, or None), violations (capped; the count is complete),
    evidence files, a JSON-able ``details`` dict, and ``reason`` (why error / n/a)."""

    id: str
    status: str
    measured: str
    value: float | None = None
    violations: list = field(default_factory=list)
    n_violations: int = 0
    evidence: list = field(default_factory=list)
    details: dict = field(default_factory=dict)
    reason: str = ""

    def __post_init__(self) -> None:
        if self.id not in BY_ID:
            raise ValueError(f"Verdict: id {self.id!r} is not a registered requirement")
        if self.status not in STATUSES:
            raise ValueError(f"Verdict {self.id}: status {self.status!r}; expected one of {STATUSES}")
        if self.status == "pass" and BY_ID[self.id].informational:
            self.status = "info"

    def as_dict(self) -> dict:
        """The verdicts.json entry."""
        r = BY_ID[self.id]
        d = {"id": r.id, "title": r.title, "source": r.source, "threshold": r.threshold,
             "measured": self.measured, "value": _finite_or_none(self.value), "status": self.status,
             "evidence": self.evidence}
        if self.reason:
            d["reason"] = self.reason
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


def error(rid: str, reason: str, details: dict | None = None) -> Verdict:
    """A requirement that could not be measured: status error, the reason as its measured text."""
    return Verdict(rid, "error", f"not measured: {reason}", None, details=dict(details or {}), reason=reason)


def judged(rid: str, ok: bool) -> str:
    """pass/fail, or info for an informational row."""
    return "info" if BY_ID[rid].informational else ("pass" if ok else "fail")


def status_of_parts(rid: str, parts: list[str]) -> str:
    """The status of a verdict made of several figures: error if any is error, else fail if any
    fails, else pass (info for an informational row)."""
    if "error" in parts:
        return "error"
    return judged(rid, "fail" not in parts)


def passed(statuses) -> bool:
    return all(s not in ("fail", "error") for s in statuses)


def verdicts_document(verdicts: list[Verdict], provenance: dict, suite_version: str,
                      outputs_failed: list[str] | None = None) -> dict:
    """The verdicts.json document. A registered requirement without a verdict is listed as an
    error (nothing is skipped silently); ``outputs_failed`` names evidence files that could not be
    written. ``summary`` counts the statuses; ``exit_code`` is what ``jetcub verify`` returns:
    0 all pass, 1 a requirement failed, 3 any error or failed output."""
    reqs = [v.as_dict() for v in verdicts]
    seen = {v.id for v in verdicts}
    for r in REQUIREMENTS:
        if r.id not in seen:
            reqs.append(error(r.id, "no check produced a result").as_dict())
    order = {r.id: i for i, r in enumerate(REQUIREMENTS)}
    reqs.sort(key=lambda r: order[r["id"]])
    counts = {s: sum(r["status"] == s for r in reqs) for s in STATUSES}
    outputs_failed = list(outputs_failed or [])
    code = 3 if counts["error"] or outputs_failed else (1 if counts["fail"] else 0)
    return {"suite_version": suite_version, "passed": code == 0, "exit_code": code, "summary": counts,
            "outputs_failed": outputs_failed, "requirements": reqs, "provenance": provenance}
