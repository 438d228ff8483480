"""Back-to-back (baseline) verdicts: the figures of a reviewed run, committed, compared on every run.

``verification/baselines/quick.json`` (``jetcub verify --quick``) and ``full.json`` (``jetcub
verify``) hold the figures of a reviewed run of the default seed — CoM and attitude errors per
task, input and thrust extremes, thrust/joint limit shares, σ minima and means, Lemma 1's coverage
and the reduced-loop worst cases, FIG2's window means, the stable-range margins, the paper-as-
printed and ablation runs, the linear analysis, the oracle's differences — each with a declared
tolerance: a figure matches when

    |new − baseline| <= abs_tol + rel_tol · |baseline|        (both non-finite: a match)

Every run of ``jetcub verify`` compares its figures with the file of its mode, one requirement per
group (BASELINE_GROUPS): a figure that differs fails its group's row, naming the figure, the
baseline value, the new value and the tolerance; a figure of the baseline the run did not produce
is an error (not measured); a figure the run produced that the baseline lacks fails (unreviewed:
update the baseline). Another seed than the baseline's: n/a. ``jetcub verify --update-baseline``
rewrites the file from the run (atomically; the reviewed, committed act), keeping the declared
tolerances of figures it already has.

Tolerances (TOLERANCES, by the kind of figure). The suite is deterministic: re-running on the
same machine gives every figure bit for bit (measured: 0 spread over repeated runs). What the
tolerance must cover is platform round-off, and the closed loop amplifies round-off: OSQP stops at
a tolerance, so a last-bit change anywhere moves the next QP solution by up to ~1e-6 and the
flight diverges from its twin at that level. Measured here by perturbing the runs at round-off
level (a start velocity of 1e-15 m/s along x or y; the QP in its u3 form, the same minimiser with
other rounding, README "Controllers"): Tasks 1-3 figures moved by up to 2.4e-3 relative (Task 1
rotation RMS under the u3 form; CoM errors up to 7.1e-4, σ minima 2e-3, thrust-at-T_max shares
1.5e-2 relative = 0.1 percentage point), the chirp window means by up to 3e-3. Hence closed-loop
figures: rel 1e-2 (4x the largest measured spread); shares: abs 0.01 (1 percentage point);
counts of steps: abs 0.5 (must be equal) unless they count closed-loop events (abs 2 % of the steps).
Figures at round-off level (the oracle's differences, |(22) − (23)|, thrust beyond a limit
~1e-23 N) get an absolute tolerance at least 100x above their value. The reduced-loop ODE and
the linear analysis are not chaotic: rel 1e-6.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from verification.requirements.registry import Verdict

#: the committed baselines, one per mode
BASELINE_DIR = Path(__file__).resolve().parents[1] / "baselines"
SCHEMA = "jetcub-baseline/1"
BASELINE_GROUPS = {
    "BASELINE-TASKS": "Tasks 1-3: CoM and attitude errors, input and thrust extremes, limit shares, inertia drift",
    "BASELINE-LEMMA1": "σ minima and means of [A B̄] and J̄_ω^s, Lemma 1's closed-loop coverage, the reduced loop",
    "BASELINE-CAMPAIGNS": "FIG2 window means and variances, stable-range margins, paper-as-printed, ablation, λ_m",
    "BASELINE-ANALYSES": "linear analysis, plant oracle, FMU equivalence",
}
#: (rel_tol, abs_tol) by kind of figure (module docstring)
TOLERANCES: dict[str, tuple[float, float]] = {
    "closed-loop": (1e-2, 1e-6),    # figures of closed-loop flights [m, rad, N/s, rad/s, N, ratio]
    "share": (0.0, 1e-2),           # a share of control steps in [0, 1]
    "count": (0.0, 0.5),            # an exact count (health counters: 0 clips, 0 NaN, ...)
    "event-count": (2e-2, 2.5),     # a count of closed-loop events (premise-holding steps, violations)
    "flag": (0.0, 0.5),             # a boolean (stable or not) as 0 / 1
    "round-off": (0.0, 1e-9),       # a figure that is round-off (a limit overshoot ~1e-23 N, a clip ~1e-13 N)
    "oracle": (0.0, 1e-11),         # DART vs pinocchio differences (~1e-14..1e-12)
    "analysis": (1e-6, 1e-12),      # the reduced-loop ODE, the linear analysis: not chaotic
    "analysis-round-off": (0.0, 1e-12),  # |(22) − (23)|, quaternion drift: rounding
    "sampled-time": (0.0, 0.5),     # a time read off samples [s] (L1-LOCAL's convergence times)
    "duration": (0.0, 1e-9),        # a simulated duration [s]
}
JUSTIFICATION = (
    "deterministic: repeated runs on one machine are bit-identical (spread 0). Round-off perturbations "
    "(start velocity +1e-15 m/s along x or y; the QP's u3 form) move the closed-loop figures by up to 2.4e-3 "
    "relative (tasks; chirp window means 3e-3): closed-loop rel 1e-2 (4x); shares abs 0.01; exact counts abs 0.5; "
    "round-off figures abs >= 100x their value; the reduced loop and the linear analysis (not chaotic) rel 1e-6.")
_FLOAT_TYPES = (int, float)


class VerdictLike(Protocol):
    """What :func:`collect_figures` reads of a verdict (a registry Verdict, or one read back from a
    verify output folder by :func:`saved_run`)."""

    @property
    def id(self) -> str: ...

    @property
    def status(self) -> str: ...

    @property
    def value(self) -> float | None: ...

    @property
    def details(self) -> dict: ...


class BaselineRun(Protocol):
    """What :func:`verify_stage` reads of a ``jetcub verify`` run (verification.pipeline.verify.VerifyRun)."""

    @property
    def verdicts(self) -> Sequence[VerdictLike]: ...

    @property
    def results(self) -> list[dict]: ...

    @property
    def quick(self) -> bool: ...

    @property
    def seed(self) -> int: ...

    def provenance(self) -> dict: ...


def baseline_path(quick: bool) -> Path:
    return BASELINE_DIR / ("quick.json" if quick else "full.json")


def _num(v):
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, _FLOAT_TYPES):
        return float(v)
    return None


class _Figures:
    def __init__(self) -> None:
        self.out: dict[str, dict] = {}

    def add(self, group: str, name: str, value, unit: str, kind: str) -> None:
        v = _num(value)
        if v is None and value is not None:
            return
        self.out[name] = {"group": group, "value": v if v is None or math.isfinite(v) else None, "unit": unit,
                          "kind": kind}


_FIGURE_KINDS = {"m": "closed-loop", "rad": "closed-loop", "N/s": "closed-loop", "rad/s": "closed-loop",
                 "N": "closed-loop", "steps": "count", "s": "duration"}
_ROUND_OFF_FIGURES = ("THRUST-MAX", "THRUST-MIN", "PLANT-CLIP")


def collect_figures(verdicts: Sequence[VerdictLike], results: list[dict]) -> dict[str, dict]:
    """{name: {group, value, unit, kind}} of a verify run, from its job results
    (verification.pipeline.campaign.run_job summaries) and its verdicts' details, in that order."""
    F = _Figures()
    for r in results:
        if "error" not in r:
            _run_figures(F, r)
    by = {v.id: v for v in verdicts}
    _task_figures(F, by)
    _campaign_figures(F, by)
    return F.out


def _run_figures(F: _Figures, r: dict) -> None:
    """The figures of one job result (a task run, a campaign run)."""
    T, C = "BASELINE-TASKS", "BASELINE-CAMPAIGNS"
    if r["group"] == "task":
        n = r["key"]
        for f in r.get("figures", []):
            if f.get("status") == "error":
                continue
            kind = "round-off" if f["id"] in _ROUND_OFF_FIGURES else _FIGURE_KINDS.get(f["unit"], "closed-loop")
            F.add(T, f"{n}.{f['id']}", f["measured"], f["unit"], kind)
        F.add(T, f"{n}.rot_error_max", r.get("rot_error_max"), "rad", "closed-loop")
        F.add(T, f"{n}.com_error_max", r.get("com_error_max"), "m", "closed-loop")
    elif r["group"] in ("printed", "ablation", "tradeoff"):
        F.add(C, f"{r['group']}.{r['key']}.rot_error_max", r.get("rot_error_max"), "rad", "closed-loop")
        F.add(C, f"{r['group']}.{r['key']}.com_error_max", r.get("com_error_max"), "m", "closed-loop")
        F.add(C, f"{r['group']}.{r['key']}.stable", r.get("stable"), "1", "flag")
        if r.get("lemma1"):
            F.add(C, f"{r['group']}.{r['key']}.lemma1_informative", r["lemma1"].get("informative"), "steps",
                  "event-count")
    elif r["group"] == "stable":
        F.add(C, f"stable.{r['key']}.stable", r.get("stable"), "1", "flag")
        # the margin of a stable point (none for an unstable one: a tumble's maximum is no figure)
        F.add(C, f"stable.{r['key']}.rot_error_max", r.get("rot_error_max") if r.get("stable") else None, "rad",
              "closed-loop")
    elif r["group"] == "fig2":
        F.add(C, f"fig2.{r['key']}.stable", r.get("stable"), "1", "flag")


def _details(by: Mapping[str, VerdictLike], rid: str) -> dict:
    """The details of the verdict of ``rid`` ({} when there is none or it is an error)."""
    return by[rid].details if rid in by and by[rid].status != "error" else {}


def _task_figures(F: _Figures, by: Mapping[str, VerdictLike]) -> None:
    """The figures of the task and Lemma 1 verdicts' details."""
    T, L = "BASELINE-TASKS", "BASELINE-LEMMA1"

    def d(rid: str) -> dict:
        return _details(by, rid)

    for task, per in d("THRUST-SATURATION").get("per_task", {}).items():
        for jet, s in per.items():
            F.add(T, f"{task}.{jet}.at_T_min", s.get("at_T_min"), "share", "share")
            F.add(T, f"{task}.{jet}.at_T_max", s.get("at_T_max"), "share", "share")
    for task, per in d("JOINT-SATURATION").get("per_task", {}).items():
        for joint, s in per.items():
            F.add(T, f"{task}.{joint}.at_limit", s, "share", "share")
    for task, per in d("INERTIA-DRIFT").get("per_task", {}).items():
        F.add(T, f"{task}.inertia_drift", per.get("vs_first_I0"), "1", "closed-loop")
    for task, v in d("RANK-A-BBAR").get("per_task_min_ratio", {}).items():
        F.add(L, f"{task}.sv_A_B_min_ratio", v, "1", "closed-loop")
    for task, per in d("SV-JW").get("per_task", {}).items():
        F.add(L, f"{task}.sv_Jw_min", per.get("min"), "kg m2", "closed-loop")
        for i, m in enumerate(per.get("mean", [])):
            F.add(L, f"{task}.sv_Jw_mean_{i + 1}", m, "kg m2", "closed-loop")
    for task, per in d("L1-CLOSED-LOOP").get("per_task", {}).items():
        F.add(L, f"{task}.lemma1_violations", per.get("violations"), "steps", "event-count")
        F.add(L, f"{task}.lemma1_checked", per.get("checked"), "steps", "event-count")
    for task, per in d("L1-COVERAGE").get("per_task", {}).items():
        F.add(L, f"{task}.lemma1_coverage", per.get("coverage"), "share", "share")
        F.add(L, f"{task}.lemma1_informative", per.get("informative"), "steps", "event-count")
    m = d("L1-REDUCED").get("measured", {})
    F.add(L, "l1_reduced.worst_vdot_ratio", m.get("worst_vdot_ratio"), "1", "analysis")
    F.add(L, "l1_reduced.worst_eq22_23_rel", m.get("worst_eq22_23_rel"), "1", "analysis-round-off")
    F.add(L, "l1_reduced.worst_dvdt_rel", m.get("worst_dvdt_rel"), "1", "analysis")
    m = d("L1-LOCAL").get("measured", {})
    for run in m.get("runs", []):
        key = f"l1_local.{run.get('group')}.{run.get('case')}"
        F.add(L, f"{key}.convergence_time_s", run.get("convergence_time_s"), "s", "sampled-time")
        F.add(L, f"{key}.final_error_deg", run.get("final_error_deg"), "deg", "analysis")
    m = d("EQ18A-INERTIA").get("measured", {})
    F.add(L, "eq18a.worst_vdot", m.get("worst_vdot"), "1", "analysis")
    F.add(L, "eq18a.robot_path_max_drift_ratio", m.get("robot_path_max_drift_ratio"), "1", "closed-loop")


def _campaign_figures(F: _Figures, by: Mapping[str, VerdictLike]) -> None:
    """The figures of the campaign and analysis verdicts (FIG2, paper as printed, linear analysis,
    oracle, FMU equivalence)."""
    C, A = "BASELINE-CAMPAIGNS", "BASELINE-ANALYSES"
    fig2 = _details(by, "FIG2-COMPARISON")
    for w in fig2.get("windows", []):
        for label, v in w.get("means", {}).items():
            F.add(C, f"fig2.window_{w['t0']:g}s.{label}", v, "rad", "closed-loop")
    for label, v in fig2.get("variance", {}).items():
        F.add(C, f"fig2.variance.{label}", v, "rad2", "closed-loop")
    for rid in ("PAPER-AS-PRINTED-TASK1", "PAPER-AS-PRINTED-TASK2", "PAPER-AS-PRINTED-TASK3"):
        if rid in by and by[rid].status != "error":
            F.add(C, f"{rid.lower()}.value", by[rid].value, "1", "closed-loop")
    s = _details(by, "LINEAR-ANALYSIS").get("summary_paper_range", {})
    for k in ("min_zeta", "slowest_rate", "max_zeta_of_min", "fastest_slowest_rate", "max_t_60_to_1_deg"):
        F.add(A, f"linear.{k}", s.get(k), "1", "analysis")
    for q, v in _details(by, "PLANT-ORACLE").get("max_abs_difference", {}).items():
        F.add(A, f"oracle.{q}", v, "", "oracle")
    if "FMU-EQUIVALENT" in by and by["FMU-EQUIVALENT"].status != "error":
        F.add(A, "fmu_equivalent.worst_difference", by["FMU-EQUIVALENT"].value, "", "round-off")


def matches(base: float | None, new: float | None, rel_tol: float, abs_tol: float) -> bool:
    """|new − base| <= abs_tol + rel_tol·|base|; both non-finite (None, NaN) counts as a match."""
    b = None if base is None or not math.isfinite(base) else float(base)
    n = None if new is None or not math.isfinite(new) else float(new)
    if b is None or n is None:
        return b is None and n is None
    return abs(n - b) <= abs_tol + rel_tol * abs(b)


def load_baseline(path: Path) -> dict:
    """The baseline file (checked: schema, figures with value, group and tolerances); ValueError
    naming the problem."""
    doc = json.loads(Path(path).read_text(encoding="utf-8"))
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ValueError(f"{path}: schema {doc.get('schema') if isinstance(doc, dict) else doc!r}; expected {SCHEMA!r}")
    figs = doc.get("figures")
    if not isinstance(figs, dict) or not figs:
        raise ValueError(f"{path}: 'figures' must be a non-empty object")
    for name, f in figs.items():
        ok = (isinstance(f, dict) and f.get("group") in BASELINE_GROUPS and
              (f.get("value") is None or isinstance(f.get("value"), _FLOAT_TYPES)) and
              all(isinstance(f.get(k), _FLOAT_TYPES) and f[k] >= 0 for k in ("rel_tol", "abs_tol")))
        if not ok:
            raise ValueError(f"{path}: figure {name!r}: expected {{group: one of {sorted(BASELINE_GROUPS)}, "
                             f"value: number or null, rel_tol >= 0, abs_tol >= 0}}, got {f!r}")
    return doc


def compare(baseline: dict, figures: dict[str, dict], where: str = "the baseline") -> list[Verdict]:
    """One verdict per BASELINE_GROUPS row (module docstring)."""
    from verification.requirements.registry import MAX_LISTED, Verdict, error

    out = []
    bf = baseline["figures"]
    for rid in BASELINE_GROUPS:
        names = sorted(n for n, f in bf.items() if f["group"] == rid)
        new_names = sorted(n for n, f in figures.items() if f["group"] == rid and n not in bf)
        missing = [n for n in names if n not in figures]
        if not names and not new_names:
            out.append(error(rid, f"{where} has no figure of this group"))
            continue
        if missing:
            out.append(error(rid, f"{len(missing)} figure(s) of {where} not produced by this run: "
                                  + ", ".join(missing[:8]) + (" ..." if len(missing) > 8 else ""),
                             {"missing": missing}))
            continue
        viol, rows = [], []
        for n in names:
            b, f = bf[n], figures[n]
            ok = matches(b["value"], f["value"], b["rel_tol"], b["abs_tol"])
            rows.append({"figure": n, "baseline": b["value"], "new": f["value"], "rel_tol": b["rel_tol"],
                         "abs_tol": b["abs_tol"], "unit": b.get("unit", ""), "match": ok})
            if not ok:
                viol.append((n, b["value"], f["value"], f"±({b['abs_tol']:g} + {b['rel_tol']:g}·|baseline|)"))
        for n in new_names:
            viol.append((n, None, figures[n]["value"], "not in the baseline (unreviewed figure)"))
        shown = "; ".join(f"{n}: baseline {_fmt(b)}, now {_fmt(v)} (tolerance {t})" for n, b, v, t in viol[:4])
        n_bad = sum(not r["match"] for r in rows)
        measured = (f"{len(names) - n_bad} of {len(names)} figures within tolerance of {where}"
                    + (f"; {len(new_names)} figure(s) not in the baseline" if new_names else "")
                    + (f"; {len(viol)} differ: {shown}" + (" ..." if len(viol) > 4 else "") if viol else ""))
        worst = max((abs(r["new"] - r["baseline"]) / (r["abs_tol"] + r["rel_tol"] * abs(r["baseline"]))
                     for r in rows if r["new"] is not None and r["baseline"] is not None
                     and (r["abs_tol"] + r["rel_tol"] * abs(r["baseline"])) > 0), default=0.0)
        out.append(Verdict(rid, "pass" if not viol else "fail", measured, worst, viol[:MAX_LISTED], len(viol), [],
                           {"figures": rows, "unreviewed": new_names, "value": "largest |new − baseline| / tolerance"}))
    return out


def _fmt(v) -> str:
    return "none" if v is None else f"{v:.6g}"


def baseline_verdicts(verdicts: Sequence[VerdictLike], results: list[dict], quick: bool, seed: int,
                      path: Path | None = None) -> list[Verdict]:
    """The BASELINE rows of a verify run: its figures against the committed file of its mode
    (n/a for another seed than the baseline's; error without a readable file)."""
    from verification.requirements.registry import Verdict, error

    path = baseline_path(quick) if path is None else Path(path)
    if not path.is_file():
        return [error(rid, f"no baseline file {path.name} (write it with jetcub verify{' --quick' if quick else ''} "
                      "--update-baseline, review it, commit it)") for rid in BASELINE_GROUPS]
    try:
        base = load_baseline(path)
    except (ValueError, OSError) as exc:
        return [error(rid, f"the baseline file is not readable: {exc}") for rid in BASELINE_GROUPS]
    if base.get("seed") != seed:
        why = f"the baseline is the run of seed {base.get('seed')}; this run has seed {seed}"
        return [Verdict(rid, "n/a", f"not compared: {why}", reason=why) for rid in BASELINE_GROUPS]
    commit = str(base.get("reviewed", {}).get("git_commit", "?"))[:12]
    return compare(base, collect_figures(verdicts, results), f"the baseline ({path.name}, commit {commit})")


def baseline_document(figures: dict[str, dict], quick: bool, seed: int, provenance: dict,
                      previous: dict | None = None) -> dict:
    """The baseline file's content for ``figures``: each with its tolerance — the previous file's
    for a figure it has (a reviewed tolerance stays), else TOLERANCES[kind]."""
    prev = (previous or {}).get("figures", {})
    out = {}
    for name in sorted(figures):
        f = figures[name]
        rel, ab = (prev[name]["rel_tol"], prev[name]["abs_tol"]) if name in prev else TOLERANCES[f["kind"]]
        out[name] = {"group": f["group"], "value": f["value"], "unit": f["unit"], "kind": f["kind"], "rel_tol": rel,
                     "abs_tol": ab}
    return {"schema": SCHEMA, "mode": "quick" if quick else "full", "seed": seed,
            "reviewed": {"git_commit": provenance.get("git_commit"), "suite_version": provenance.get("suite_version"),
                         "run_started": provenance.get("started"),
                         "written": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")},
            "comparison": "|new - baseline| <= abs_tol + rel_tol * |baseline|; both null: a match",
            "tolerances": {k: {"rel_tol": r, "abs_tol": a} for k, (r, a) in TOLERANCES.items()},
            "justification": JUSTIFICATION, "figures": out}


def write_baseline(path: Path, doc: dict) -> Path:
    """Write the baseline file atomically (temporary name in the same folder, then rename)."""
    from reports.atomic import atomic_write_text

    return atomic_write_text(Path(path), json.dumps(doc, indent=1, sort_keys=False, allow_nan=False) + "\n")


def verify_stage(run: BaselineRun, update: bool = False) -> list[Verdict]:
    """The BASELINE rows of a ``jetcub verify`` run (a VerifyRun: its ``verdicts``, ``results``,
    ``quick``, ``seed`` and ``provenance()``). With ``update`` the baseline file of its mode is
    first rewritten from this run (atomically; the tolerances of figures it already had are kept),
    so the rows then compare the run with itself."""
    if update:
        path = baseline_path(run.quick)
        previous = None
        if path.is_file():
            try:
                previous = load_baseline(path)
            except (ValueError, OSError):
                previous = None
        prov = dict(run.provenance())
        try:
            from importlib.metadata import version

            prov["suite_version"] = version("jetcub")
        except Exception:  # noqa: BLE001 - provenance only
            prov["suite_version"] = "unknown"
        write_baseline(path, baseline_document(collect_figures(run.verdicts, run.results), run.quick, run.seed, prov,
                                               previous))
    return baseline_verdicts(run.verdicts, run.results, run.quick, run.seed)


class _SavedVerdict:
    """A verdict as saved in a verify output folder (id, status, value, details)."""

    def __init__(self, rid: str, status: str, value: float | None, details: dict):
        self.id, self.status, self.value, self.details = rid, status, value, details


def saved_run(out: str | Path) -> tuple[list[_SavedVerdict], list[dict]]:
    """(verdicts, results) of a finished ``jetcub verify`` output folder — verdicts.json,
    requirement_details.json and campaign.json — for :func:`collect_figures` without re-running."""
    out = Path(out)
    doc = json.loads((out / "verdicts.json").read_text(encoding="utf-8"))
    det = {r["id"]: r.get("details", {}) for r in
           json.loads((out / "requirement_details.json").read_text(encoding="utf-8"))["requirements"]}
    verdicts = [_SavedVerdict(r["id"], r["status"], r.get("value"), det.get(r["id"], {})) for r in doc["requirements"]]
    results = json.loads((out / "campaign.json").read_text(encoding="utf-8"))["runs"]
    return verdicts, results
