"""The requirement registry: what ``jetcub verify`` checks, where each comes from in the paper,
its threshold, and how it is measured.

A requirement's check returns a :class:`Verdict`: the measured value (a number or a short
string), pass / fail / info, the violations (time, value, bound — capped, the count is always
complete), the evidence files and a JSON-able ``details`` dict for the report. A requirement
that could not be measured (a component missing or crashed) FAILS with the reason as its
measured value: nothing is skipped silently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .scenarios import lemma1_assumptions, wrapped

#: Sec. IV E of the paper: mean singular values of J̄_ω^s reported for the tasks
PAPER_SV_JW = (1.2, 1.15, 0.45)
RANK_TOL = 1e-3  # σ6/σ1 of [A B̄]
SV3_MIN = 0.1  # σ3 of J̄_ω^s
L1_CL_TOL = 1e-6  # V_{k+1} − V_k <= L1_CL_TOL·max(1, V_k)
MAX_LISTED = 50


@dataclass(frozen=True)
class Requirement:
    id: str
    title: str
    source: str
    threshold: str
    informational: bool = False


REQUIREMENTS = [
    Requirement("L1-REDUCED", "Along the reduced loop (17)+(18), V̇ <= 0; (22) equals (23); V̇ matches dV/dt",
                "Lemma 1, eqs. (17), (18), (21)-(23)",
                "V̇ <= 1e-9·max(1,V); |(22)-(23)| <= 1e-9 rel.; |V̇ - dV/dt| <= 1e-3 rel.; errors up to 120°"),
    Requirement("L1-LOCAL", "In the reduced loop the rotation error falls below 1° within 30 s",
                "Lemma 1 (local convergence)", "initial errors up to 60°"),
    Requirement("L1-CLOSED-LOOP", "Along co-simulated Tasks 1-3, V at the control rate does not increase where "
                "Lemma 1's assumptions hold", "Lemma 1 in the full loop; eqs. (15), (20)",
                "V_{k+1} - V_k <= 1e-6·max(1, V_k) at assumption-holding steps"),
    Requirement("RANK-A-BBAR", "[A B̄] keeps rank 6 at every control step of every task", "eq. (20)",
                "σ6/σ1 >= 1e-3"),
    Requirement("SV-JW", "J̄_ω^s is full rank at every control step", "eq. (16), Sec. IV E", "σ3 >= 0.1"),
    Requirement("TASK1-COM", "Task 1: CoM error norm < 0.06 m throughout", "Sec. IV C, Fig. 3", "< 0.06 m"),
    Requirement("TASK2-COM", "Task 2: CoM error peak <= 0.3 m and under 0.06 m within 5 s after the stop",
                "Sec. IV D, Fig. 4", "peak <= 0.3 m; < 0.06 m from t = 12 s"),
    Requirement("TASK3-COM", "Task 3: CoM error norm < 0.06 m throughout", "Sec. IV D, Fig. 6", "< 0.06 m"),
    Requirement("TASK-ATTITUDE", "Task 1 rotation-error RMS after 2 s; Tasks 2-3 pitch and yaw error RMS",
                "Sec. IV C-D, Figs. 3, 4, 6", "<= 5°"),
    Requirement("INPUT-BOUNDS", "|u1| <= 100 N/s and |u2| <= 45°/s at every control step of every task",
                "eq. (7b), Sec. II C", "100 N/s; 45°/s"),
    Requirement("THRUST-LIMITS", "0 <= T <= T_max (130 N arm jets, 220 N foot jets), no NaN, no QP failure, "
                "no divergence", "Sec. IV D (JetCat P130-RX / P220-RXi)", "0 <= T <= T_max"),
    Requirement("FIG2-COMPARISON", "30 chirp experiments per controller, random gains: all stable; task-based "
                "mean rotation error lower in every 5 s window", "Sec. IV B, Fig. 2",
                "60/60 stable; lower in every window"),
    Requirement("STABLE-RANGE", "The paper's gain ranges are stable (30 < c0, c1 < 75; 20 < c2 < 60)",
                "Sec. IV B", "every grid point inside the ranges stable"),
    Requirement("FMU-VALID", "Both FMUs pass fmpy's validate_fmu and fmutool -check with no problem",
                "FMI 2.0 standard", "0 problems"),
    Requirement("FMU-EQUIVALENT", "FMU in the loop equals the direct controller call over Task 1's first 5 s",
                "FMI issue §5", "every state within 1e-12"),
    Requirement("PLANT-ORACLE", "DART and pinocchio agree on CoM, momentum, A(q) and the mass matrix",
                "eqs. (1)-(3)", "<= 1e-9"),
    Requirement("EQ18A-INERTIA", "Reduced loop with ^{G[B]}I in the c1 term of (18a), as printed: worst V̇",
                "eq. (18a) as printed", "informational", informational=True),
    Requirement("LINEAR-ANALYSIS", "Eigenvalues and damping of the linearised attitude loop over c0 x c1",
                "eqs. (17)-(18); remark on c1 = 2√c0", "informational", informational=True),
]
BY_ID = {r.id: r for r in REQUIREMENTS}


@dataclass
class Verdict:
    id: str
    measured: object
    status: str  # "pass" | "fail" | "info"
    violations: list = field(default_factory=list)
    n_violations: int = 0
    evidence: list = field(default_factory=list)
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The verdicts.json entry (exactly the schema's fields)."""
        r = BY_ID[self.id]
        return {"id": r.id, "title": r.title, "source": r.source, "threshold": r.threshold,
                "measured": self.measured, "status": self.status, "evidence": self.evidence}

    def details_dict(self) -> dict:
        """The requirement_details.json entry: violations (capped, with the full count) and details."""
        return {"id": self.id, "n_violations": self.n_violations, "violations": self.violations[:MAX_LISTED],
                "details": self.details}


def not_measured(rid: str, reason: str) -> Verdict:
    """A requirement that could not be measured fails, with the reason."""
    return Verdict(rid, f"not measured: {reason}", "info" if BY_ID[rid].informational else "fail")


def _status(ok: bool, rid: str) -> str:
    return "info" if BY_ID[rid].informational else ("pass" if ok else "fail")


# --- from the task traces -----------------------------------------------------------------------

def _figs(task_results: dict, fid: str) -> list[tuple[str, dict]]:
    out = []
    for name, res in task_results.items():
        for f in res["figures"]:
            if f["id"] == fid:
                out.append((name, f))
    return out


def check_task_com(task_results: dict, evidence: dict) -> list[Verdict]:
    out = []
    for rid, name, fids in (("TASK1-COM", "task1", ["TASK1-COM"]),
                            ("TASK2-COM", "task2", ["TASK2-COM-PEAK", "TASK2-COM-RECOVERY"]),
                            ("TASK3-COM", "task3", ["TASK3-COM"])):
        res = task_results.get(name)
        if res is None:
            out.append(not_measured(rid, f"{name} was not run"))
            continue
        figs = [f for f in res["figures"] if f["id"] in fids]
        ok = all(f["passed"] for f in figs) and res["diverged"] is None
        measured = "; ".join(f"{f['id']}: {f['measured']:.4g} m" for f in figs)
        if res["diverged"]:
            measured += f"; diverged at t = {res['diverged']['t']:.2f} s"
        viol = [v for f in figs for v in f["violations"]]
        out.append(Verdict(rid, measured, _status(ok, rid), viol, sum(f["n_violations"] for f in figs),
                           evidence.get(name, []), {"figures": figs, "simulated_s": res["simulated_s"]}))
    return out


def check_task_attitude(task_results: dict, evidence: dict) -> Verdict:
    rid = "TASK-ATTITUDE"
    ids = ("TASK1-ROT-RMS", "TASK2-PITCH-RMS", "TASK2-YAW-RMS", "TASK3-PITCH-RMS", "TASK3-YAW-RMS")
    figs = [(n, f) for fid in ids for n, f in _figs(task_results, fid)]
    if not figs:
        return not_measured(rid, "no task was run")
    ok = all(f["passed"] for _, f in figs)
    measured = "; ".join(f"{f['id']}: {math.degrees(f['measured']):.3g}°" for _, f in figs)
    ev = sorted({p for n, _ in figs for p in evidence.get(n, [])})
    return Verdict(rid, measured, _status(ok, rid), [v for _, f in figs for v in f["violations"]],
                   sum(f["n_violations"] for _, f in figs), ev, {"figures": [f for _, f in figs]})


def check_health(task_results: dict, evidence: dict) -> list[Verdict]:
    out = []
    for rid, ids, unit_fmt in (("INPUT-BOUNDS", ("INPUT-U1", "INPUT-U2"), None),
                               ("THRUST-LIMITS", ("THRUST-MAX", "THRUST-MIN", "NO-NAN", "QP-OK", "NO-DIVERGENCE"), None)):
        figs = [(n, f) for fid in ids for n, f in _figs(task_results, fid)]
        if not figs:
            out.append(not_measured(rid, "no task was run"))
            continue
        ok = all(f["passed"] for _, f in figs)
        bad = [f"{n}:{f['id']}" for n, f in figs if not f["passed"]]
        if rid == "INPUT-BOUNDS":
            u1 = max(f["measured"] for _, f in figs if f["id"] == "INPUT-U1")
            u2 = max(f["measured"] for _, f in figs if f["id"] == "INPUT-U2")
            measured = f"max |u1| = {u1:.4g} N/s, max |u2| = {math.degrees(u2):.4g}°/s"
        else:
            measured = "all met" if ok else "failed: " + ", ".join(bad)
        ev = sorted({p for n, _ in figs for p in evidence.get(n, [])})
        out.append(Verdict(rid, measured, _status(ok, rid), [v for _, f in figs for v in f["violations"]],
                           sum(f["n_violations"] for _, f in figs), ev, {"failed": bad}))
    return out


def check_rank_and_sv(traces: dict, evidence: dict) -> list[Verdict]:
    """RANK-A-BBAR and SV-JW from the task traces (every control step)."""
    if not traces:
        return [not_measured("RANK-A-BBAR", "no task trace"), not_measured("SV-JW", "no task trace")]
    rank_viol, sv_viol, worst_rank, worst_sv3, per_task = [], [], math.inf, math.inf, {}
    for name, tr in traces.items():
        t = tr["t"]
        sv = np.asarray(tr["sv_A_B"], dtype=float)
        ratio = sv[:, -1] / sv[:, 0]
        for i in np.flatnonzero(~(ratio >= RANK_TOL)):
            rank_viol.append((f"{name}", float(t[i]), float(ratio[i]), RANK_TOL))
        worst_rank = min(worst_rank, float(np.nanmin(ratio)))
        sj = np.asarray(tr["sv_Jw"], dtype=float)
        for i in np.flatnonzero(~(sj[:, 2] >= SV3_MIN)):
            sv_viol.append((f"{name}", float(t[i]), float(sj[i, 2]), SV3_MIN))
        worst_sv3 = min(worst_sv3, float(np.nanmin(sj[:, 2])))
        per_task[name] = {"mean": np.nanmean(sj, axis=0).tolist(), "min": np.nanmin(sj, axis=0).tolist(),
                          "max": np.nanmax(sj, axis=0).tolist(), "rank_ratio_min": float(np.nanmin(ratio))}
    ev = sorted({p for n in traces for p in evidence.get(n, [])})
    return [
        Verdict("RANK-A-BBAR", worst_rank, "pass" if not rank_viol else "fail", rank_viol[:MAX_LISTED], len(rank_viol),
                ev, {"per_task_min_ratio": {n: d["rank_ratio_min"] for n, d in per_task.items()}}),
        Verdict("SV-JW", worst_sv3, "pass" if not sv_viol else "fail", sv_viol[:MAX_LISTED], len(sv_viol), ev,
                {"per_task": per_task, "paper_means": list(PAPER_SV_JW)}),
    ]


def l1_closed_loop(traces: dict, evidence: dict) -> Verdict:
    """L1-CLOSED-LOOP: V at the control rate where Lemma 1's premises hold at both ends of the step."""
    rid = "L1-CLOSED-LOOP"
    if not traces:
        return not_measured(rid, "no task trace")
    viol, per_task = [], {}
    worst_hold, worst_not = -math.inf, -math.inf
    n_hold = n_all = 0
    for name, tr in traces.items():
        V = np.asarray(tr["V"], dtype=float)
        t = tr["t"]
        ok = lemma1_assumptions(tr)
        if V.size < 2:
            continue
        dV = V[1:] - V[:-1]
        scale = np.maximum(1.0, np.abs(V[:-1]))
        rel = dV / scale
        hold = ok[1:] & ok[:-1] & np.isfinite(rel)
        n_hold += int(hold.sum())
        n_all += int(rel.size)
        if hold.any():
            worst_hold = max(worst_hold, float(np.max(rel[hold])))
        if (~hold).any():
            worst_not = max(worst_not, float(np.nanmax(np.where(~hold, rel, -np.inf))))
        for i in np.flatnonzero(hold & (rel > L1_CL_TOL)):
            viol.append((name, float(t[i + 1]), float(rel[i]), L1_CL_TOL))
        per_task[name] = {"steps": int(rel.size), "assumptions_hold": int(hold.sum()),
                          "share": float(hold.mean()) if rel.size else 0.0,
                          "worst_increase_where_hold": float(np.max(rel[hold])) if hold.any() else None,
                          "worst_increase_where_not": float(np.nanmax(rel[~hold])) if (~hold).any() else None}
    share = n_hold / n_all if n_all else 0.0
    measured = (f"assumptions hold at {100 * share:.1f} % of steps; worst rel. increase there "
                f"{worst_hold:.3g}, elsewhere {worst_not:.3g}")
    ev = sorted({p for n in traces for p in evidence.get(n, [])})
    return Verdict(rid, measured, "pass" if not viol and n_hold > 0 else "fail", viol[:MAX_LISTED], len(viol), ev,
                   {"per_task": per_task, "share": share, "worst_where_hold": worst_hold,
                    "worst_where_not": worst_not, "tolerance": L1_CL_TOL})


def from_check_result(rid: str, res, measured_key: str | None = None, summary: str | None = None) -> Verdict:
    """A verification.reduced_loop.CheckResult as a Verdict."""
    d = res.to_dict()
    measured = summary if summary is not None else d["measured"].get(measured_key) if measured_key else d["measured"]
    return Verdict(rid, measured, _status(res.passed, rid), d["violations"], d["n_violations"], [],
                   {"measured": d["measured"]})


def verdicts_document(verdicts: list[Verdict], provenance: dict, suite_version: str) -> dict:
    """The verdicts.json document (FMI/Verification issue §5 schema)."""
    reqs = [v.as_dict() for v in verdicts]
    seen = {v.id for v in verdicts}
    for r in REQUIREMENTS:
        if r.id not in seen:  # nothing is skipped silently
            reqs.append(not_measured(r.id, "no check produced a result").as_dict())
    passed = all(r["status"] != "fail" for r in reqs)
    return {"suite_version": suite_version, "passed": passed, "requirements": reqs, "provenance": provenance}


def wrap_deg(x) -> np.ndarray:  # small helper for reports of attitude errors
    return np.degrees(wrapped(np.asarray(x)))
