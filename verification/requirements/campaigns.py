"""The requirements measured on campaigns of runs: FIG2-COMPARISON, STABLE-RANGE, the paper as
printed and the ablation, and the λ_m trade-off rows of L1-COVERAGE. Pure functions of the job
results of verification.pipeline.campaign (``results``: list of run_job dicts); a job that raised, or a
group with no run, makes the verdicts that need it ``error``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from controller.paper import STABLE_RANGES
from verification.requirements.figures import FIG2_WINDOW
from verification.requirements.registry import Verdict, error

#: ours: a run is "stable" when it reaches its end without divergence or QP failure and neither
#: tumbles (rotation error >= STABLE_ROT_MAX) nor flies away (CoM error >= 1 m) — a definition of
#: stability, not of accuracy (the paper gives none). FIG2 also reports the stricter 20° bound.
STABLE_ROT_MAX = math.radians(90.0)  # [rad]
STABLE_ROT_STRICT = math.radians(20.0)  # [rad]
STABLE_COM_MAX = 1.0  # [m]
#: the controllers of FIG2 (label -> kind, ControllerParams fields): the paper's two, and our
#: baseline variant with the angular feed-forward
FIG2_CONTROLLERS = {"task-based": ("task-based", {}), "momentum-based": ("momentum-based", {}),
                    "momentum-based+ff": ("momentum-based", {"momentum_angular_ff": True})}
PAPER_BASELINE, FF_BASELINE, HOLD = "momentum-based", "momentum-based+ff", "hold R_d(0)"
#: the paper's two controllers: Fig. 2 claims every one of their runs stable (our baseline variant's
#: stability is reported, not required)
PAPER_CONTROLLERS = ("task-based", PAPER_BASELINE)
#: the controller FIG2 and STABLE-RANGE judge: jetcub's task-based law, or a controller FMU under
#: test in its place (``jetcub verify --controller-fmu``: its label, against the same baselines)
SUBJECT = "task-based"


def _group(results: list[dict], group: str) -> tuple[list[dict], list[dict]]:
    rs = [r for r in results if r["group"] == group]
    return [r for r in rs if "error" not in r], [r for r in rs if "error" in r]


def _errors_text(bad: list[dict]) -> str:
    return ("; ".join(f"{r['key']}: {r['error']}" for r in bad[:3])
            + (f" (+{len(bad) - 3} more)" if len(bad) > 3 else ""))


def fig2_summary(results: list[dict], subject: str = SUBJECT) -> dict:
    """Per controller label (FIG2_CONTROLLERS, with ``subject`` in the task-based law's place) the
    mean and variance of the rotation-error norm over its runs at every (thinned) sample, the
    hold-R_d(0) line, and per 5 s window the means."""
    runs, bad = _group(results, "fig2")
    labels = (subject,) + tuple(k for k in FIG2_CONTROLLERS if k != SUBJECT)
    paper = [r for r in runs if r["controller"] in (subject, PAPER_BASELINE)]
    out: dict[str, Any] = {"n_runs": len(paper), "n_runs_all": len(runs),
           "errors": [{"key": r["key"], "error": r["error"]} for r in bad],
           "unstable": [r["key"] for r in paper if not r["stable"]],
           "unstable_strict": [r["key"] for r in paper if not r["stable_strict"]],
           "unstable_ff": [r["key"] for r in runs if r["controller"] == FF_BASELINE and not r["stable"]],
           "first_tumble_ff": [r["first_tumble_t"] for r in runs if r["controller"] == FF_BASELINE
                               and r.get("first_tumble_t") is not None],
           "controllers": {}, "windows": [], "subject": subject}
    for label in labels:
        rs = [r for r in runs if r["controller"] == label]
        if not rs:
            continue
        n = min(len(r["rot_error"]) for r in rs)
        E = np.array([r["rot_error"][:n] for r in rs], dtype=float)
        E[E < 0] = np.nan  # non-finite samples were stored as -1
        out["controllers"][label] = {"t": rs[0]["t"][:n], "mean": np.nanmean(E, axis=0).tolist(),
                                     "var": np.nanvar(E, axis=0).tolist(), "gains": [r["gains"] for r in rs],
                                     "stable": [r["stable"] for r in rs], "n": len(rs)}
    if len(out["controllers"]) == len(labels):
        n = min(len(c["mean"]) for c in out["controllers"].values())
        t = np.asarray(out["controllers"][subject]["t"][:n], dtype=float)
        hold = hold_still_error(t)
        out["hold"] = {"t": t.tolist(), "error": hold.tolist()}
        series = {label: np.asarray(c["mean"][:n]) for label, c in out["controllers"].items()}
        series[HOLD] = hold
        t_end, w0 = (float(t[-1]) if n else 0.0), 0.0
        while w0 < t_end - 1e-9:
            m = (t >= w0) & (t < w0 + FIG2_WINDOW)
            out["windows"].append({"t0": w0, "t1": w0 + FIG2_WINDOW,
                                   "means": {k: float(np.mean(v[m])) if m.any() else math.nan
                                             for k, v in series.items()}})
            w0 += FIG2_WINDOW
        out["variance"] = {k: float(np.nanmean(c["var"][:n])) for k, c in out["controllers"].items()}
        out["variance_statement_reproduced"] = bool(out["variance"][subject] > out["variance"][PAPER_BASELINE])
    return out


def _lower(windows, a: str, b: str) -> list[bool]:
    return [w["means"][a] < w["means"][b] for w in windows]


def check_fig2(fig2: dict) -> Verdict:
    """FIG2-COMPARISON: every run of the paper's two controllers stable (our 90° definition; the 20°
    one reported); the task-based mean below the paper's baseline (h_d,ω = 0) in every window; and
    the comparison means something: the baseline it beats tracks — it is below holding R_d(0) in
    every window (the paper's baseline, or failing that ours with the angular feed-forward, which
    the task-based controller must then beat too, and whose runs must then all be stable).
    Otherwise: fail, with the windows that break it."""
    rid = "FIG2-COMPARISON"
    sub = fig2.get("subject", SUBJECT)
    labels = (sub,) + tuple(k for k in FIG2_CONTROLLERS if k != SUBJECT)
    if fig2["errors"]:
        return error(rid, f"{len(fig2['errors'])} chirp run(s) raised: {_errors_text(fig2['errors'])}", fig2)
    if len(fig2["controllers"]) != len(labels) or not fig2["windows"]:
        return error(rid, f"chirp runs missing: have {sorted(fig2['controllers'])}, need {sorted(labels)}")
    W = fig2["windows"]
    tb_vs_mb = _lower(W, sub, PAPER_BASELINE)
    tb_vs_ff = _lower(W, sub, FF_BASELINE)
    mb_vs_hold = _lower(W, PAPER_BASELINE, HOLD)
    ff_vs_hold = _lower(W, FF_BASELINE, HOLD)
    n_runs, unstable, strict, ff_bad = fig2["n_runs"], fig2["unstable"], fig2["unstable_strict"], fig2["unstable_ff"]
    meaningful = all(mb_vs_hold) or (all(ff_vs_hold) and all(tb_vs_ff) and not ff_bad)
    ok = not unstable and all(tb_vs_mb) and meaningful
    nw = len(W)
    per = {k: fig2["controllers"][k]["n"] for k in labels}

    def rng(key):
        v = [w["means"][key] for w in W]
        return f"{math.degrees(min(v)):.2g}–{math.degrees(max(v)):.2g}°"

    var = fig2["variance"]
    n_ff = per[FF_BASELINE]
    tumble = (f", {len(ff_bad)} of its {n_ff} runs tumble (first at t = {min(fig2['first_tumble_ff']):.1f} s)"
              if ff_bad and fig2["first_tumble_ff"]
              else (f", {len(ff_bad)} of its {n_ff} runs unstable" if ff_bad else ""))
    who = "the paper's two controllers" if sub == SUBJECT else f"{sub} and the paper's baseline"
    runs_per = (f"{per[sub]} runs per controller" if per[sub] == per[PAPER_BASELINE] else
                f"{per[sub]} run(s) of {sub}, {per[PAPER_BASELINE]} per baseline")
    measured = (f"{n_runs - len(unstable)}/{n_runs} runs of {who} stable (< 90°; "
                f"{n_runs - len(strict)}/{n_runs} under a 20° bound); window means: {sub} {rng(sub)}, "
                f"paper's baseline {rng(PAPER_BASELINE)}, "
                f"baseline with angular feed-forward {rng(FF_BASELINE)}, holding R_d(0) {rng(HOLD)}; {sub} lower "
                f"than the paper's baseline in {sum(tb_vs_mb)}/{nw} windows and than the feed-forward baseline in "
                f"{sum(tb_vs_ff)}/{nw}; the paper's baseline below holding R_d(0) in {sum(mb_vs_hold)}/{nw}, the "
                f"feed-forward baseline in {sum(ff_vs_hold)}/{nw}{tumble}. Variance over the runs (time mean): {sub} "
                f"{var[sub]:.2g}, paper's baseline {var[PAPER_BASELINE]:.2g} rad² — the paper's \"variance "
                f"wider for the task-based controller\" is {'' if fig2['variance_statement_reproduced'] else 'not '}"
                f"reproduced ({runs_per})")
    if not meaningful:
        measured += (". The comparison proves nothing: no baseline that "
                     f"{'the task-based controller' if sub == SUBJECT else sub} "
                     "beats tracks better than holding still in every window")
    viol = [(w["t0"], w["means"][sub], w["means"][PAPER_BASELINE]) for w, ok_ in zip(W, tb_vs_mb) if not ok_]
    viol += [(w["t0"], w["means"][PAPER_BASELINE], w["means"][HOLD]) for w, ok_ in zip(W, mb_vs_hold) if not ok_]
    viol += [(k, "unstable", "stable") for k in unstable]
    return Verdict(rid, "pass" if ok else "fail", measured, float(sum(tb_vs_mb)) / nw, viol, len(viol),
                   ["results.json"], {"windows": W, "unstable": unstable, "unstable_strict": strict,
                                      "variance": var, "meaningful": meaningful})


def stable_summary(results: list[dict], subject: str = SUBJECT) -> dict:
    """STABLE-RANGE: the stable flag of every grid point (``subject``'s c0 x c1 grid: the task-based
    law's, or a controller FMU's in its place) and which points inside and outside the paper's
    ranges (inclusive here) are stable."""
    runs, bad = _group(results, "stable")
    tb = [r for r in runs if r["controller"] == subject]
    mb = [r for r in runs if r["controller"] == "momentum-based"]
    c0s = sorted({r["gains"]["c0"] for r in tb})
    c1s = sorted({r["gains"]["c1"] for r in tb})
    grid: list[list[dict | None]] = [[None] * len(c1s) for _ in c0s]
    for r in tb:
        grid[c0s.index(r["gains"]["c0"])][c1s.index(r["gains"]["c1"])] = {
            "stable": r["stable"], "rot_error_max": r["rot_error_max"], "com_error_max": r["com_error_max"]}
    c2 = [{"c2": r["gains"]["c2"], "stable": r["stable"], "rot_error_max": r["rot_error_max"],
           "com_error_max": r["com_error_max"]} for r in sorted(mb, key=lambda r: r["gains"]["c2"])]
    (lo0, hi0), (lo1, hi1), (lo2, hi2) = STABLE_RANGES["c0"], STABLE_RANGES["c1"], STABLE_RANGES["c2"]

    def inside(r):
        g = r["gains"]
        return lo0 <= g["c0"] <= hi0 and lo1 <= g["c1"] <= hi1 if "c0" in g else lo2 <= g["c2"] <= hi2

    return {"c0": c0s, "c1": c1s, "task_based": grid, "c2": [c["c2"] for c in c2], "momentum_based": c2,
            "paper_ranges": {k: list(v) for k, v in STABLE_RANGES.items()},
            "n_inside": sum(inside(r) for r in runs),
            "unstable_inside_paper_ranges": [r["key"] for r in runs if inside(r) and not r["stable"]],
            "stable_outside_paper_ranges": [r["key"] for r in runs if not inside(r) and r["stable"]],
            "unstable_outside_paper_ranges": [r["key"] for r in runs if not inside(r) and not r["stable"]],
            "duration_s": max((r["duration_s"] for r in runs), default=0.0),
            "errors": [{"key": r["key"], "error": r["error"]} for r in bad], "subject": subject,
            "stable_definition": f"full length, no divergence, no QP failure, rotation error < "
                                 f"{math.degrees(STABLE_ROT_MAX):g} deg, CoM error < 1 m"}


def check_stable(stable: dict) -> Verdict:
    rid = "STABLE-RANGE"
    if stable["errors"]:
        return error(rid, f"{len(stable['errors'])} scan run(s) raised: {_errors_text(stable['errors'])}", stable)
    if stable["n_inside"] == 0:
        return error(rid, "no grid point inside the paper's ranges was flown")
    bad = stable["unstable_inside_paper_ranges"]
    sub = stable.get("subject", SUBJECT)
    tb = [c for row in stable["task_based"] for c in row if c is not None]
    n_tb, n_mb = sum(c["stable"] for c in tb), sum(c["stable"] for c in stable["momentum_based"])
    lo_tb = [c for c in stable["stable_outside_paper_ranges"] if c.startswith(f"{sub}/")]
    lo_mb = [c for c in stable["stable_outside_paper_ranges"] if c.startswith("momentum-based/")]
    c0min = min(stable["c0"], default=None)
    c2min = min(stable["c2"], default=None)
    below = []
    if c0min is not None and f"{sub}/{c0min:g}/{min(stable['c1']):g}" in lo_tb:
        below.append(f"c0 = c1 = {c0min:g}")
    if c2min is not None and f"momentum-based/{c2min:g}" in lo_mb:
        below.append(f"c2 = {c2min:g}")
    mb_text = f", momentum-based {n_mb}/{len(stable['momentum_based'])}" if stable["momentum_based"] else ""
    measured = (f"{stable['duration_s']:g} s chirp: {sub} {n_tb}/{len(tb)} grid points stable{mb_text}; "
                f"unstable inside the paper's ranges: {', '.join(bad) or 'none'}; "
                f"stable outside them: {len(lo_tb) + len(lo_mb)} points; unstable outside: "
                f"{', '.join(stable['unstable_outside_paper_ranges']) or 'none'}")
    if below:
        measured += (f". The paper's lower bounds are not reproduced: {' and '.join(below)} are stable here")
    return Verdict(rid, "pass" if not bad else "fail", measured, float(len(bad)),
                   [(k, "unstable", "stable") for k in bad], len(bad), ["results.json"], stable)


def _first_failure(r: dict) -> str:
    """'every figure met' / 'fails X from t = ..' / and the figures not measured in this run."""
    fails = [f for f in r["figures"] if f["status"] == "fail"]
    errs = [f["id"] for f in r["figures"] if f["status"] == "error"]
    parts = []
    for f in fails[:3]:
        t = f" from t = {f['violations'][0][0]:.2f} s" if f["violations"] and isinstance(f["violations"][0][0], float) \
            else ""
        parts.append(f"{f['id']}{t}")
    text = ("fails " + ", ".join(parts) + (f" (+{len(fails) - 3} more)" if len(fails) > 3 else "")) if fails else \
        "every measured figure met"
    return text + (f" ({', '.join(errs)} not measured: window not simulated)" if errs else "")


def _run_sentence(r: dict) -> str:
    s = f"{r['simulated_s']:.1f} of {r['duration_s']:g} s"
    if r["diverged"]:
        s += f", the plant diverged at t = {r['diverged']['t']:.2f} s"
    if r.get("first_tumble_t") is not None:
        s += f", tumbles (rotation error >= 90°) at t = {r['first_tumble_t']:.2f} s"
    if r["rot_error_max"] is not None:
        s += f", largest rotation error {math.degrees(r['rot_error_max']):.3g}°"
    if r["com_error_max"] is not None:
        s += f", largest CoM error {r['com_error_max']:.3g} m"
    return s + "; " + _first_failure(r)


def check_paper_as_printed(results: list[dict]) -> list[Verdict]:
    """PAPER-AS-PRINTED-TASKn (info): the task flown with every option as printed."""
    out = []
    by = {r["key"]: r for r in results if r["group"] == "printed"}
    for name in ("task1", "task2", "task3"):
        rid = f"PAPER-AS-PRINTED-{name.upper()}"
        r = by.get(name)
        if r is None:
            out.append(error(rid, f"the printed-options run of {name} is missing"))
        elif "error" in r:
            out.append(error(rid, f"the run raised: {r['error']}", {"traceback": r.get("traceback", "")}))
        else:
            out.append(Verdict(rid, "info", _run_sentence(r), r["rot_error_max"], evidence=["results.json"],
                               details={"run": {k: v for k, v in r.items() if k not in ("t", "rot_error")}}))
    return out


def ablation_table(results: list[dict]) -> dict:
    """{task: {option: {passed, summary, ...}}} of the ablation runs."""
    table: dict = {}
    for r in results:
        if r["group"] != "ablation":
            continue
        task, opt = r["key"].split("/", 1)
        if "error" in r:
            table.setdefault(task, {})[opt] = {"error": r["error"]}
            continue
        table.setdefault(task, {})[opt] = {
            "passed": not any(f["status"] == "fail" for f in r["figures"]), "summary": _run_sentence(r),
            "failing": [f["id"] for f in r["figures"] if f["status"] == "fail"],
            "not_measured": [f["id"] for f in r["figures"] if f["status"] == "error"], "duration_s": r["duration_s"],
            "rot_error_max": r["rot_error_max"], "com_error_max": r["com_error_max"]}
    return table


def check_ablation(results: list[dict]) -> Verdict:
    """ABLATION (info): each of our options alone switched to the print, per task."""
    from controller.params import PRINTED_OPTIONS

    rid = "ABLATION"
    table = ablation_table(results)
    if not table:
        return error(rid, "no ablation run")
    errs = [f"{t}/{o}: {d['error']}" for t, opts in table.items() for o, d in opts.items() if "error" in d]
    missing = [f"{t}/{o}" for t in table for o in PRINTED_OPTIONS if o not in table[t]]
    if errs or missing:
        return error(rid, "; ".join(errs + [f"{m} missing" for m in missing]), {"table": table})
    parts = []
    for task, opts in table.items():
        broken = [f"{o} ({', '.join(d['failing'][:2])})" for o, d in opts.items() if not d["passed"]]
        parts.append(f"{task} ({next(iter(opts.values()))['duration_s']:g} s): "
                     + (f"breaks with {'; '.join(broken)}" if broken else "every option alone passes"))
    return Verdict(rid, "info", "each option alone as printed — " + " | ".join(parts),
                   float(sum(not d["passed"] for opts in table.values() for d in opts.values())),
                   evidence=["results.json"], details={"table": table})


def tradeoff_rows(results: list[dict], task1: dict | None) -> list[dict]:
    """The λ_m trade-off: coverage and tracking of Task 1 at the default λ_m (``task1``: its run
    summary) and at LAMBDA_M_TRADEOFF."""
    from controller.params import ControllerParams

    rows = []
    runs = ([("default", task1)] if task1 and "lemma1" in task1 else []) + \
        [(r["key"], r) for r in results if r["group"] == "tradeoff" and "error" not in r and "lemma1" in r]
    for _key, r in runs:
        lm = r["gains"].get("lambda_m", ControllerParams().lambda_m)
        rms = next((f["measured"] for f in r["figures"] if f["id"] == "TASK1-ROT-RMS"), math.nan)
        rows.append({"lambda_m": lm, "duration_s": r["duration_s"], "coverage": r["lemma1"]["coverage"],
                     "informative": r["lemma1"]["informative"], "checked": r["lemma1"]["checked"],
                     "com_error_max": r["com_error_max"], "rot_rms": rms})
    return sorted(rows, key=lambda x: x["lambda_m"])


def hold_still_error(t: Iterable[float]) -> np.ndarray:
    """The rotation-error norm [rad] of a robot that holds R_d(0) while the chirp moves R_d(t)
    (FIG2's "does the baseline track at all" line), at the times ``t`` [s]."""
    from controller.frames import rotation_error_angle
    from controller.references import make_reference

    ref = make_reference("chirp")
    R0 = ref.sample(0.0).I_R_d
    return np.array([rotation_error_angle(R0, ref.sample(float(x)).I_R_d) for x in t])
