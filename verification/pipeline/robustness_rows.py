"""The rows of a robustness campaign document (verification.pipeline.robustness): MARGIN-<AXIS>,
MARGIN-COMBINED and FAULT-FLAMEOUT (status info: findings, not targets; error when a run they
need raised), and the document's other renderings: the results bundle's ``margins`` section,
the Markdown table and DIR/margins.json, DIR/margins.md.
"""

from __future__ import annotations

import math
from pathlib import Path

from verification.loops.imperfections import AXES, BY_NAME
from verification.pipeline.robustness_plan import TASK_NAMES
from verification.requirements.registry import Verdict
from verification.search.margins import STABLE

# --- the rows -------------------------------------------------------------------------------------

def _chain_text(ax, ch: dict) -> str:
    s = ch["status"]
    if s == "margin" and ch["margin"] == 0:
        return f"fails already at {ax.fmt(ch['first_fail'])} (margin below the tolerance)"
    if s == "margin":
        return f"up to {ax.fmt(ch['margin'])}"
    if s == "holds":
        return f"≥ {ax.fmt(ch['margin'])} (holds over the bracket)"
    if s == "fails-at-zero":
        return f"fails at the first magnitude tried, {ax.fmt(ch['first_fail'])}"
    if s == "non-monotone":
        again = ", ".join(ax.fmt(x).split(" = ")[1] for x in ch["passes_above"])
        return f"first fails at {ax.fmt(ch['first_fail'])} (passes up to {ax.fmt(ch['margin']).split(' = ')[1]}) " \
               f"but passes again at {again}: NOT MONOTONE"
    if s == "nothing-to-keep":
        return "nothing to keep (fails its figures without imperfection)"
    return "error"


def _judged_on(c: str, t: str, ch: dict) -> str:
    if not ch.get("missed") and STABLE in ch.get("need", []):
        return ""
    kept = [x for x in ch.get("need", []) if x != STABLE]
    lost = list(ch.get("missed", [])) + ([] if STABLE in ch.get("need", []) else ["stability"])
    return f"{c} {TASK_NAMES[t]} judged on {', '.join(kept) or 'nothing'} only: it misses {', '.join(lost)} " \
           "without imperfection"


def axis_verdict(axis: str, doc: dict) -> Verdict:
    """The MARGIN-<AXIS> row of one axis of a campaign document."""
    ax = BY_NAME[axis]
    d = doc["axes"][axis]
    chains = d["chains"]
    parts, notes, errs, values = [], [], [], []
    for c in doc["plan"]["controllers"]:
        items = []
        for t in doc["plan"]["tasks"]:
            ch = chains[f"{c}/{t}"]
            items.append(f"{TASK_NAMES[t]} {_chain_text(ax, ch)}")
            if ch["status"] == "error":
                errs.append(f"{c} {TASK_NAMES[t]}: {ch.get('error')}")
            elif ch.get("margin") is not None:
                values.append(ch["margin"])
            elif ch["status"] == "fails-at-zero":
                values.append(0.0)
            jo = _judged_on(c, t, ch)
            if jo and jo not in notes:
                notes.append(jo)
        parts.append(f"{c}: " + "; ".join(items))
    bracket = f"bracket {ax.symbol} ∈ [0, {d['hi']:g}] {ax.unit}".rstrip() + (
        f", tolerance {d['tol']:g} {ax.unit}".rstrip() if d["tol"] is not None else ", every value flown")
    text = " | ".join(parts) + f" ({bracket})"
    # the failing figure just past the tightest margin, and its replay command
    tight = [ch for ch in chains.values() if ch.get("first_fail") is not None]
    if tight:
        ch = min(tight, key=lambda x: (x["first_fail"], x["controller"], x["task"]))
        text += (f". Just past the tightest margin ({ch['controller']}, {TASK_NAMES[ch['task']]}, "
                 f"{ax.fmt(ch['first_fail'])}): {ch.get('failing') or 'failed'} — replay: {ch.get('replay')}")
    if notes:
        text += ". " + "; ".join(notes)
    details = {"axis": axis, "title": ax.title, "unit": ax.unit, "symbol": ax.symbol, **d,
               "plan": doc["plan"]["describe"]}
    if errs:
        return Verdict(ax.rid, "error", "not measured: " + "; ".join(errs) + " | " + text, None, details=details,
                       reason="; ".join(errs))
    return Verdict(ax.rid, "info", text, min(values) if values else None, details=details)


def combined_verdict(doc: dict) -> Verdict:
    rid = "MARGIN-COMBINED"
    cm = doc.get("combined")
    if not cm:
        return Verdict(rid, "n/a", "not measured: this plan flies no random combination", reason="no combination "
                       "planned (jetcub robustness flies them)")
    rows = cm["rows"]
    errs = [r for r in rows if r["passed"] is None]
    per = []
    for c in doc["plan"]["controllers"]:
        mine = [r for r in rows if r["controller"] == c]
        per.append(f"{c} {cm['passed'][c]}/{len(mine)}")
    fails = [r for r in rows if r["passed"] is False]
    text = (f"random combinations of {cm['axes_per_combo']} axes, each magnitude within that axis's own smallest "
            f"margin (u × margin, u ~ U(0, 1), seed {doc['seed']}), meeting every task's figures: " + ", ".join(per))
    if fails:
        r = fails[0]
        mags = ", ".join(f"{BY_NAME[a].fmt(x)}" for a, x in r["magnitudes"].items())
        text += f"; e.g. {r['controller']} fails with {mags}: {r['failing']} — replay: {r['replay']}"
    value = cm["passed"].get("task-based", 0) / max(1, sum(r["controller"] == "task-based" for r in rows))
    if errs:
        why = f"{len(errs)} combination(s) could not be judged (a run raised)"
        return Verdict(rid, "error", f"not measured: {why} | {text}", None, details=cm, reason=why)
    return Verdict(rid, "info", text, value, details=cm)


def fault_verdict(doc: dict) -> Verdict:
    rid = "FAULT-FLAMEOUT"
    fs = doc.get("faults") or []
    if not fs:
        return Verdict(rid, "n/a", "not measured: this plan flies no flame-out", reason="no flame-out planned")
    errs = [f for f in fs if f.get("error")]
    parts = []
    for c in doc["plan"]["controllers"]:
        items = []
        for f in (x for x in fs if x["controller"] == c and not x.get("error")):
            b = (f"not judged: outside the bounds already at t = {f['bounded_until']:.2f} s, before the fault"
                 if f["bounded"] is None else
                 f"bounded to the end ({f['bounded_for_s']:.1f} s after the fault)" if f["bounded"] else
                 f"bounded for {f['bounded_for_s']:.2f} s (leaves the bounds at t = {f['bounded_until']:.2f} s)")
            first = (f"first to fail {f['first_requirement']} ({f['first_figure']} at t = {f['first_t']:.2f} s)"
                     if f.get("first_figure") else "no requirement fails")
            task = (f", first task figure {f['first_task_figure']} at t = {f['first_task_t']:.2f} s"
                    if f.get("first_task_figure") and f.get("first_task_figure") != f.get("first_figure") else "")
            items.append(f"{f['jet']}: {b}; {first}{task}")
        parts.append(f"{c}: " + "; ".join(items))
    f0 = fs[0]
    text = (f"flame-out (T_max -> 0 N, the controller not told) at t = {f0['t_fault']:g} s in {TASK_NAMES[f0['task']]}"
            f" — " + " | ".join(parts) + "; bounded = rotation error < 90° and CoM error < 1 m")
    details = {"faults": fs}
    if errs:
        why = "; ".join(f"{f['controller']} {f['jet']}: {f['error']}" for f in errs)
        return Verdict(rid, "error", f"not measured: {why} | {text}", None, details=details, reason=why)
    bounded = [f for f in fs if f["bounded"]]
    return Verdict(rid, "info", text, float(len(bounded)), details=details)


def margin_verdicts(doc: dict) -> list[Verdict]:
    """The rows of a campaign document: one MARGIN-<AXIS> per axis (n/a for the axes the plan does
    not fly), MARGIN-COMBINED, FAULT-FLAMEOUT."""
    out = []
    for ax in AXES:
        if ax.name in doc["axes"]:
            out.append(axis_verdict(ax.name, doc))
        else:
            out.append(Verdict(ax.rid, "n/a", "not measured in this plan", reason=f"not flown by this plan "
                               f"({doc['plan']['describe']}); `jetcub robustness` flies every axis"))
    return out + [combined_verdict(doc), fault_verdict(doc)]



# --- the results bundle's margins section ----------------------------------------------------------

def margins_bundle(doc: dict) -> dict:
    """The ``margins`` section of results.json (reports.bundle): per axis the chains' margins and
    samples (magnitude, passed, worst figure/bound ratio), the combinations, the flame-outs."""
    axes = []
    for name, d in doc["axes"].items():
        ax = BY_NAME[name]
        chains = []
        for ch in d["chains"].values():
            chains.append({"controller": ch["controller"], "task": ch["task"], "status": ch["status"],
                           "margin": ch.get("margin"), "first_fail": ch.get("first_fail"),
                           "failing": ch.get("failing") or ch.get("error") or "", "replay": ch.get("replay") or "",
                           "need": ch["need"], "missed": ch["missed"],
                           "samples": [{"x": s["x"], "passed": s["passed"], "ratio": s["ratio"]}
                                       for s in ch["samples"]]})
        axes.append({"name": name, "rid": ax.rid, "title": ax.title, "symbol": ax.symbol, "unit": ax.unit,
                     "hi": d["hi"], "tol": d["tol"], "values": d["values"], "chains": chains})
    out = {"quick": bool(doc["plan"]["quick"]), "seed": doc["seed"], "plan": doc["plan"]["describe"],
           "controllers": list(doc["plan"]["controllers"]), "tasks": list(doc["plan"]["tasks"]), "axes": axes}
    cm = doc.get("combined")
    if cm:
        out["combined"] = {"n": cm["n"], "axes_per_combo": cm["axes_per_combo"], "passed": cm["passed"],
                           "rows": [{"controller": r["controller"], "magnitudes": r["magnitudes"],
                                     "passed": r["passed"], "failing": r["failing"]} for r in cm["rows"]]}
    out["faults"] = [{k: f.get(k) for k in ("controller", "jet", "t_fault", "task", "bounded", "bounded_until",
                                            "first_requirement", "first_figure", "first_t", "first_task_figure",
                                            "first_task_t", "replay")} | {"error": f.get("error") or ""}
                     for f in doc.get("faults") or []]
    return out


def write_robustness(out_dir: Path, doc: dict, verdicts: list[Verdict]) -> list[Path]:
    """DIR/margins.json (the campaign document) and DIR/margins.md (the rows as a table), atomically."""
    import json

    from reports.atomic import atomic_write_text

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    p1 = out_dir / "margins.json"
    atomic_write_text(p1, json.dumps(_finite(doc), indent=1, allow_nan=False) + "\n")
    p2 = out_dir / "margins.md"
    atomic_write_text(p2, margins_table(doc) + "\n" + "\n".join(
        f"- **{v.id}** ({v.status}): {v.measured}" for v in verdicts) + "\n")
    return [p1, p2]


def margins_table(doc: dict) -> str:
    """The margins as a Markdown table: one row per axis, one column per controller and task."""
    cols = [(c, t) for c in doc["plan"]["controllers"] for t in doc["plan"]["tasks"]]
    head = "| axis (bracket) | " + " | ".join(f"{c} {TASK_NAMES[t]}" for c, t in cols) + " |"
    lines = [head, "|" + "---|" * (len(cols) + 1)]
    for name, d in doc["axes"].items():
        ax = BY_NAME[name]
        cells = []
        for c, t in cols:
            ch = d["chains"][f"{c}/{t}"]
            # the chosen lambda is called at once, in this iteration: no late binding of ax, ch
            v = {"margin": lambda: ax.fmt(ch["margin"]).split(" = ")[1],  # noqa: B023
                 "holds": lambda: "≥ " + ax.fmt(ch["margin"]).split(" = ")[1],  # noqa: B023
                 "fails-at-zero": lambda: "< " + ax.fmt(ch["first_fail"]).split(" = ")[1],  # noqa: B023
                 "non-monotone": lambda: ax.fmt(ch["margin"]).split(" = ")[1] + " (not monotone)",  # noqa: B023
                 "nothing-to-keep": lambda: "—"}.get(ch["status"], lambda: "error")()
            cells.append(v)
        rng = f"[0, {d['hi']:g}]" if d["values"] is None else "{" + ", ".join(f"{x:g}" for x in d["values"]) + "}"
        lines.append(f"| {ax.title}, {ax.symbol} {rng} {ax.unit} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _finite(o):
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


__all__ = ["axis_verdict", "combined_verdict", "fault_verdict", "margin_verdicts", "margins_bundle", "margins_table",
           "write_robustness"]
