"""The requirements measured on the task runs (Tasks 1-3): each check is a pure function of the
runs' figures (verification.requirements.figures, computed in the worker from the Trace) and Traces, and
returns :class:`~verification.requirements.registry.Verdict` s whose measured text is a sentence with
units. A task that was not run, a figure that could not be measured, or a Trace without the
rows a check reads gives ``error`` — never a pass.

``tasks`` maps a task name to the run summary of verification.pipeline.campaign.run_job (``figures``:
Figure.as_dict() list, ``diverged``, ``simulated_s``); ``traces`` maps it to its Trace;
``evidence`` to its files.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controller.paper import SV_JW_MEAN, U1_MAX, U2_MAX
from verification.lemma1 import sampled as lemma1_loop
from verification.requirements.figures import ATTITUDE_RMS, TASK2_RECOVERY_START, absent_reason
from verification.requirements.registry import MAX_LISTED, RANK_TOL, SV3_MIN, Verdict, error, status_of_parts

TASKS = ("task1", "task2", "task3")
#: ours: a jet "sits at" T_min / T_max within this band [N]; a joint at a limit within this of the
#: controller's limit (the joint limit minus ControllerParams.joint_limit_margin) [rad]
THRUST_BAND = 1e-3
JOINT_BAND = 1e-3


def _figs(res: dict, ids) -> list[dict]:
    return [f for f in res["figures"] if f["id"] in ids]


def _evidence(evidence: dict, names) -> list[str]:
    return sorted({p for n in names for p in evidence.get(n, [])})


def _fig_errors(figs: list[dict], task: str) -> list[str]:
    return [f"{task} {f['id']}: {f['reason']}" for f in figs if f["status"] == "error"]


def _mm(x) -> str:
    return f"{1e3 * x:.3g} mm" if x is not None and math.isfinite(x) else "n/a"


def check_task_com(tasks: dict, evidence: dict) -> list[Verdict]:
    """TASK1-COM, TASK2-COM, TASK3-COM from the tasks' CoM figures."""
    out = []
    for rid, name, fids in (("TASK1-COM", "task1", ("TASK1-COM",)),
                            ("TASK2-COM", "task2", ("TASK2-COM-PEAK", "TASK2-COM-RECOVERY")),
                            ("TASK3-COM", "task3", ("TASK3-COM",))):
        res = tasks.get(name)
        if res is None:
            out.append(error(rid, f"{name} was not run"))
            continue
        figs = _figs(res, fids)
        if len(figs) != len(fids):
            out.append(error(rid, f"{name}'s run has no figures {sorted(set(fids) - {f['id'] for f in figs})}"))
            continue
        status = status_of_parts(rid, [f["status"] for f in figs] + (["fail"] if res["diverged"] else []))
        by = {f["id"]: f for f in figs}
        if name == "task2":
            pk, rc = by["TASK2-COM-PEAK"], by["TASK2-COM-RECOVERY"]
            measured = (f"peak {_mm(pk['measured'])} (bound {_mm(pk['bound'])}); largest from t = "
                        f"{TASK2_RECOVERY_START:g} s {_mm(rc['measured'])} (bound {_mm(rc['bound'])})")
            value = rc["measured"]
        else:
            f = figs[0]
            measured = (f"largest CoM error {_mm(f['measured'])} over {res['simulated_s']:.1f} s "
                        f"(bound {_mm(f['bound'])})")
            value = f["measured"]
        if res["diverged"]:
            measured += f"; the plant diverged at t = {res['diverged']['t']:.2f} s"
        errs = _fig_errors(figs, name)
        out.append(Verdict(rid, status, measured + (f"; {'; '.join(errs)}" if errs else ""), value,
                           [v for f in figs for v in f["violations"]], sum(f["n_violations"] for f in figs),
                           evidence.get(name, []), {"figures": figs, "simulated_s": res["simulated_s"]},
                           "; ".join(errs)))
    return out


def check_task_attitude(tasks: dict, evidence: dict) -> Verdict:
    rid = "TASK-ATTITUDE"
    want = {"task1": ("TASK1-ROT-RMS",), "task2": ("TASK2-PITCH-RMS", "TASK2-YAW-RMS"),
            "task3": ("TASK3-PITCH-RMS", "TASK3-YAW-RMS")}
    missing = [n for n in want if n not in tasks]
    if missing:
        return error(rid, f"tasks not run: {', '.join(missing)}")
    figs = [(n, f) for n, ids in want.items() for f in _figs(tasks[n], ids)]
    if len(figs) != sum(len(v) for v in want.values()):
        return error(rid, "a task's run lacks its attitude figures")
    parts = []
    for n, f in figs:
        what = f["id"].split("-")[1].lower()
        parts.append(f"{n} {what} {math.degrees(f['measured']):.3g}°" if math.isfinite(f["measured"]) else
                     f"{n} {what}: {f['reason'] or 'not finite'}")
    status = status_of_parts(rid, [f["status"] for _, f in figs])
    errs = [e for n, f in figs for e in _fig_errors([f], n)]
    return Verdict(rid, status, "RMS errors: " + ", ".join(parts) + f" (bound {math.degrees(ATTITUDE_RMS):g}°)",
                   max((f["measured"] for _, f in figs if math.isfinite(f["measured"])), default=None),
                   [v for _, f in figs for v in f["violations"]], sum(f["n_violations"] for _, f in figs),
                   _evidence(evidence, want), {"figures": [f for _, f in figs]}, "; ".join(errs))


def _health(tasks: dict, evidence: dict, rid: str, ids: tuple[str, ...]):
    missing = [n for n in TASKS if n not in tasks]
    if missing:
        return None, error(rid, f"tasks not run: {', '.join(missing)}")
    figs = [(n, f) for n in TASKS for f in _figs(tasks[n], ids)]
    if len(figs) != len(TASKS) * len(ids):
        return None, error(rid, f"a task's run lacks the figures {list(ids)}")
    return figs, None


def check_input_bounds(tasks: dict, evidence: dict) -> Verdict:
    """INPUT-BOUNDS: the QP's solution (before any clip) within the paper's bounds plus OSQP's
    tolerance; the applied command equal to it up to that tolerance; no safe input."""
    rid = "INPUT-BOUNDS"
    figs, err = _health(tasks, evidence, rid, ("INPUT-U1", "INPUT-U2", "INPUT-CLIP", "INPUT-SAFE"))
    if err:
        return err
    if all(f["status"] == "n/a" for _, f in figs):  # a controller FMU without the QP's outputs
        na = figs[0][1]["reason"]
        return Verdict(rid, "n/a", f"not applicable: {na}", reason=na)
    by = {(n, f["id"]): f for n, f in figs}

    def worst(fid):
        vals = [by[(n, fid)]["measured"] for n in TASKS if math.isfinite(by[(n, fid)]["measured"])]
        return max(vals) if vals else math.nan

    clips = sum(by[(n, "INPUT-CLIP")]["n_violations"] for n in TASKS)
    safe = sum(by[(n, "INPUT-SAFE")]["n_violations"] for n in TASKS)
    u1, u2 = worst("INPUT-U1"), worst("INPUT-U2")
    measured = (f"largest |u1| of the QP's solution {u1:.4g} N/s (bound {U1_MAX:g}), largest |u2| "
                f"{math.degrees(u2):.4g} deg/s (bound {math.degrees(U2_MAX):g}); {clips} clip(s) beyond OSQP's "
                f"tolerance, {safe} safe input(s)")
    errs = [e for n, f in figs for e in _fig_errors([f], n)]
    viol = [(n, f["id"], *v) for n, f in figs for v in f["violations"]]
    return Verdict(rid, status_of_parts(rid, [f["status"] for _, f in figs]), measured, max(u1 / U1_MAX, u2 / U2_MAX),
                   viol[:MAX_LISTED], sum(f["n_violations"] for _, f in figs), _evidence(evidence, TASKS),
                   {"figures": {n: [f for m, f in figs if m == n] for n in TASKS}}, "; ".join(errs))


def check_thrust_limits(tasks: dict, evidence: dict) -> Verdict:
    rid = "THRUST-LIMITS"
    ids = ("THRUST-MAX", "THRUST-MIN", "PLANT-CLIP", "NO-NAN", "QP-OK", "NO-DIVERGENCE")
    figs, err = _health(tasks, evidence, rid, ids)
    if err:
        return err
    bad = [f"{n} {f['id']}" for n, f in figs if f["status"] not in ("pass", "n/a")]
    na = sorted({f["id"] for _, f in figs if f["status"] == "n/a"})
    by = {(n, f["id"]): f for n, f in figs}
    over = max(by[(n, "THRUST-MAX")]["measured"] for n in TASKS)
    under = max(by[(n, "THRUST-MIN")]["measured"] for n in TASKS)
    clip = max(by[(n, "PLANT-CLIP")]["measured"] for n in TASKS)
    measured = (f"commanded thrust at most {over:+.3g} N beyond T_max and {under:+.3g} N beyond T_min "
                f"(negative: inside); largest plant clip {clip:.3g} N; "
                + ("every health figure met" if not bad else "not met: " + ", ".join(bad))
                + (f"; not applicable: {', '.join(na)} ({next(f['reason'] for _, f in figs if f['status'] == 'n/a')})"
                   if na else ""))
    errs = [e for n, f in figs for e in _fig_errors([f], n)]
    viol = [(n, f["id"], *v) for n, f in figs for v in f["violations"]]
    return Verdict(rid, status_of_parts(rid, [f["status"] for _, f in figs]), measured, max(over, under),
                   viol[:MAX_LISTED], sum(f["n_violations"] for _, f in figs), _evidence(evidence, TASKS),
                   {"failed": bad, "figures": {n: [f for m, f in figs if m == n] for n in TASKS}}, "; ".join(errs))


def _need(traces: dict, rid: str, rows: tuple[str, ...]) -> Verdict | None:
    if not traces:
        return error(rid, "no task trace")
    for name, tr in traces.items():
        miss = [r for r in rows if r not in tr.rows]
        na = absent_reason(tr, miss)
        if na:  # the controller FMU under test does not output them: not applicable, not an error
            return Verdict(rid, "n/a", f"not applicable: {na}", reason=na)
        if miss:
            return error(rid, f"the {name} Trace has no rows {miss}")
        if len(tr["t"]) == 0:
            return error(rid, f"the {name} Trace is empty")
    return None


def check_thrust_saturation(traces: dict, evidence: dict) -> Verdict:
    """THRUST-SATURATION (info): per task and jet, the share of control steps at T_min / T_max."""
    rid = "THRUST-SATURATION"
    err = _need(traces, rid, ("T",))
    if err:
        return err
    per, parts = {}, []
    for name, tr in traces.items():
        T = np.asarray(tr["T"], dtype=float)
        lo = np.asarray(tr.meta.get("plant_T_min", tr.meta["T_min"]), dtype=float)
        hi = np.asarray(tr.meta.get("plant_T_max", tr.meta["T_max"]), dtype=float)
        jets = tr.meta.get("jet_names", [str(i) for i in range(T.shape[1])])
        at_lo, at_hi = (T <= lo + THRUST_BAND).mean(axis=0), (T >= hi - THRUST_BAND).mean(axis=0)
        per[name] = {j: {"at_T_min": float(a), "at_T_max": float(b)} for j, a, b in zip(jets, at_lo, at_hi)}
        hits = [f"{j} at T_min {100 * a:.0f} %" for j, a in zip(jets, at_lo) if a > 0] + \
               [f"{j} at T_max {100 * b:.0f} %" for j, b in zip(jets, at_hi) if b > 0]
        parts.append(f"{name}: " + (", ".join(hits) if hits else "no jet at a limit"))
    worst = max(max(max(d.values()) for d in p.values()) for p in per.values())
    return Verdict(rid, "info", "; ".join(parts) + " (of control steps)", worst, evidence=_evidence(evidence, traces),
                   details={"per_task": per, "band_N": THRUST_BAND})


def check_joint_saturation(traces: dict, evidence: dict) -> Verdict:
    """JOINT-SATURATION (info): per task and joint, the share of steps at the controller's joint
    limit (the URDF limit minus the margin the u2 bounds keep)."""
    rid = "JOINT-SATURATION"
    err = _need(traces, rid, ("s",))
    if err:
        return err
    per, parts = {}, []
    for name, tr in traces.items():
        if "s_lower" not in tr.meta:
            return error(rid, f"the {name} Trace has no joint limits in its meta (s_lower, s_upper)")
        s = np.asarray(tr["s"], dtype=float)
        margin = float(tr.meta.get("joint_limit_margin", 0.0))
        lo = np.asarray(tr.meta["s_lower"]) + margin
        hi = np.asarray(tr.meta["s_upper"]) - margin
        at = ((s <= lo + JOINT_BAND) | (s >= hi - JOINT_BAND)).mean(axis=0)
        names = tr.meta.get("joint_names", [str(i) for i in range(s.shape[1])])
        per[name] = {j: float(a) for j, a in zip(names, at)}
        hits = sorted(((a, j) for j, a in zip(names, at) if a > 0), reverse=True)
        parts.append(f"{name}: " + (", ".join(f"{j} {100 * a:.0f} %" for a, j in hits[:4]) +
                                    (f" (+{len(hits) - 4} more)" if len(hits) > 4 else "") if hits else
                                    "no joint at a limit"))
    worst = max(max(p.values()) for p in per.values())
    return Verdict(rid, "info", "; ".join(parts) + " (of control steps)", worst, evidence=_evidence(evidence, traces),
                   details={"per_task": per, "band_rad": JOINT_BAND})


def check_inertia_drift(traces: dict, evidence: dict) -> Verdict:
    """INERTIA-DRIFT (info): max_t |^{G[B]}I − I_0|_F / |I_0|_F, with the I_0 in use at t
    (re-frozen or not) and with the first step's I_0."""
    rid = "INERTIA-DRIFT"
    err = _need(traces, rid, ("G_B_I", "G_B_I0"))
    if err:
        return err
    per, parts = {}, []
    for name, tr in traces.items():
        I = np.asarray(tr["G_B_I"], dtype=float)
        I0 = np.asarray(tr["G_B_I0"], dtype=float)
        ref = np.linalg.norm(I0[0])
        in_use = float(np.max(np.linalg.norm(I - I0, axis=(1, 2)) / np.linalg.norm(I0, axis=(1, 2))))
        first = float(np.max(np.linalg.norm(I - I0[0], axis=(1, 2))) / ref)
        per[name] = {"vs_I0_in_use": in_use, "vs_first_I0": first}
        parts.append(f"{name} {100 * first:.1f} % of |I_0(0)| ({100 * in_use:.1f} % of the I_0 in use)")
    return Verdict(rid, "info", "largest |^{G[B]}I − I_0|_F: " + "; ".join(parts),
                   max(p["vs_first_I0"] for p in per.values()), evidence=_evidence(evidence, traces),
                   details={"per_task": per})


def check_rank_and_sv(traces: dict, evidence: dict) -> list[Verdict]:
    """RANK-A-BBAR and SV-JW from the task traces (every control step)."""
    out = []
    for rid, row in (("RANK-A-BBAR", "sv_A_B"), ("SV-JW", "sv_Jw")):
        err = _need(traces, rid, (row,))
        if err:
            out.append(err)
            continue
        viol, per_task, worst = [], {}, math.inf
        nonfinite = [n for n, tr in traces.items() if not np.all(np.isfinite(np.asarray(tr[row], dtype=float)))]
        if nonfinite:  # the controller did not report them at every step: not measurable there
            out.append(error(rid, f"non-finite singular values ({row}) in {', '.join(nonfinite)}"))
            continue
        for name, tr in traces.items():
            sv = np.asarray(tr[row], dtype=float)
            t = tr["t"]
            val = sv[:, -1] / sv[:, 0] if rid == "RANK-A-BBAR" else sv[:, 2]
            bound = RANK_TOL if rid == "RANK-A-BBAR" else SV3_MIN
            for i in np.flatnonzero(~(val >= bound)):
                viol.append((name, float(t[i]), float(val[i]), bound))
            worst = min(worst, float(val.min()))
            per_task[name] = {"min": float(val.min()), "mean": sv.mean(axis=0).tolist(), "lo": sv.min(axis=0).tolist(),
                              "hi": sv.max(axis=0).tolist()}
        if rid == "RANK-A-BBAR":
            mins = ", ".join(f"{n} {d['min']:.3g}" for n, d in per_task.items())
            measured = f"smallest σ6/σ1 of [A B̄] per task: {mins} (bound {RANK_TOL:g})"
            details: dict[str, Any] = {"per_task_min_ratio": {n: d["min"] for n, d in per_task.items()}}
        else:
            means = "; ".join(f"{n} [{', '.join(f'{x:.2f}' for x in d['mean'])}]" for n, d in per_task.items())
            measured = (f"smallest σ3 {worst:.3g} (bound {SV3_MIN:g}); means {means} vs the paper's "
                        f"[{', '.join(str(x) for x in SV_JW_MEAN)}]")
            details = {"per_task": per_task, "paper_means": list(SV_JW_MEAN)}
        out.append(Verdict(rid, "pass" if not viol else "fail", measured, worst, viol[:MAX_LISTED], len(viol),
                           _evidence(evidence, traces), details))
    return out


def check_l1_closed_loop(traces: dict, evidence: dict) -> Verdict:
    """L1-CLOSED-LOOP: over every checked control period of every task, V's rise is within the
    allowance its measured premise residuals give (verification.lemma1.sampled). Error: a task
    without a checked period, or a Trace without Lemma 1's rows."""
    rid = "L1-CLOSED-LOOP"
    err = _need(traces, rid, lemma1_loop.ROWS)
    if err:
        return err
    per, viol, parts, empty = {}, [], [], []
    for name, tr in traces.items():
        s = lemma1_loop.summary(tr)
        per[name] = s
        if s["checked"] == 0:
            empty.append(f"{name}: no checked control period ({s['not_checked']})")
        viol += [(name, *v) for v in lemma1_loop.first_violations(tr, MAX_LISTED)]
        parts.append(f"{name} {s['violations']} of {s['checked']} periods above the allowance"
                     + (f" (worst by {s['worst_excess']:.3g})" if s["violations"] else ""))
    n_viol = sum(s["violations"] for s in per.values())
    if empty:
        return error(rid, "; ".join(empty), {"per_task": per})
    jumps = "; ".join(f"{n} {100 * s['jumps']['positive_share']:.0f} % of control instants raise V, by "
                      f"{s['jumps']['sum']:.3g} in all vs {s['jumps']['continuous_sum']:.3g} over the holds"
                      for n, s in per.items())
    measured = ("V's rise over each held control period vs the residual allowance: " + "; ".join(parts)
                + f". Not judged, the jumps at the control instants: {jumps}")
    return Verdict(rid, "pass" if n_viol == 0 else "fail", measured, float(n_viol), viol[:MAX_LISTED], n_viol,
                   _evidence(evidence, traces), {"per_task": per})


def check_l1_coverage(traces: dict, evidence: dict, tradeoff: list[dict] | None = None) -> Verdict:
    """L1-COVERAGE (info): per task and phase the share of checked periods where Lemma 1 predicts
    a decrease its residuals cannot mask; ``tradeoff``: run summaries of Task 1 with other λ_m
    (coverage and tracking figures), from verification.pipeline.campaign."""
    rid = "L1-COVERAGE"
    err = _need(traces, rid, lemma1_loop.ROWS)
    if err:
        return err
    per, parts = {}, []
    for name, tr in traces.items():
        s = lemma1_loop.summary(tr)
        if s["checked"] == 0:
            return error(rid, f"{name}: no checked control period ({s['not_checked']})")
        per[name] = {"coverage": s["coverage"], "informative": s["informative"], "checked": s["checked"],
                     "not_checked": s["not_checked"], "phases": s["phases"]}
        ph = ", ".join(f"{p} {100 * d['coverage']:.0f} %" for p, d in s["phases"].items() if d["checked"])
        parts.append(f"{name} {100 * s['coverage']:.1f} % of {s['checked']} checked periods ({ph}; "
                     f"{s['not_checked']['I0_change']} I_0 changes and {s['not_checked']['qp_failure']} QP "
                     "failures not checked)")
    measured = "coverage: " + "; ".join(parts)
    if tradeoff:
        measured += ". λ_m trade-off on Task 1: " + ", ".join(
            f"λ_m = {r['lambda_m']:g}: coverage {100 * r['coverage']:.1f} %, CoM max {_mm(r['com_error_max'])}, "
            f"rot. RMS {math.degrees(r['rot_rms']):.3g}°" for r in tradeoff)
    return Verdict(rid, "info", measured, min(p["coverage"] for p in per.values()),
                   evidence=_evidence(evidence, traces),
                   details={"per_task": per, "lambda_m_tradeoff": tradeoff or []})
