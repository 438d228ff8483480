"""``jetcub verify``: compute every requirement, write the evidence and the verdicts.

Output directory layout (every file written to a temporary name and renamed):

  verdicts.json       the verdicts (schema: Verification issue §5; reports/schema.py)
  requirement_details.json  per requirement: violations (time, value, bound) and the measured details
  results.json        the bundle the report renders (traces, Fig. 2, stable range, exploration, FMUs)
  traces/<task>.npz   the full Trace of each task (evidence of TASK*, RANK, SV, L1-CLOSED-LOOP)
  <task>.mcap         one Foxglove MCAP per task run (reports/mcap_writer.py)
  report.html         the self-contained report (reports/html.py)
  junit.xml           the requirements as JUnit test cases (with --junit)

Exit code (CLI): 0 every requirement passes, 1 one fails, 2 usage/configuration error.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import subprocess
import sys
import time
import traceback
from importlib import metadata
from pathlib import Path

import numpy as np

from .campaign import fig2_summary, plan, run_jobs, stable_summary
from .requirements import (REQUIREMENTS, Verdict, check_health, check_rank_and_sv, check_task_attitude,
                           check_task_com, from_check_result, l1_closed_loop, not_measured, verdicts_document)
from .robot_model import atomic_write_text

SUITE_VERSION = "0.3.0"
PACKAGES = ("jetcub", "dartpy", "pin", "icub-models", "numpy", "scipy", "osqp", "fmpy", "pythonfmu", "control",
            "mcap", "foxglove-sdk", "hypothesis", "plotly")


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).resolve().parent)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, timeout=10, cwd=Path(__file__).resolve().parent).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _packages() -> dict:
    out = {"python": sys.version.split()[0]}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = "not installed"
    return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(f"not JSON-serialisable: {type(o)}")


def _clean(o):
    """NaN/inf -> None so the JSON is standard."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def write_json(path: Path, obj) -> None:
    atomic_write_text(Path(path), json.dumps(_clean(json.loads(json.dumps(obj, default=_json_default))),
                                             indent=1, allow_nan=False) + "\n")


class Progress:
    """One-line progress on stderr (a bar when stderr is a terminal, plain lines otherwise)."""

    def __init__(self, enabled: bool = True):
        self.enabled, self.t0 = enabled, time.perf_counter()
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int, what: str) -> None:
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        if self.tty:
            w = 30
            bar = "#" * int(w * done / total) + "-" * (w - int(w * done / total))
            sys.stderr.write(f"\r[{bar}] {done}/{total} {el:6.0f} s  {what[:40]:<40}")
            if done == total:
                sys.stderr.write("\n")
        else:
            sys.stderr.write(f"[{done}/{total}] {el:.0f} s {what}\n")
        sys.stderr.flush()

    def note(self, msg: str) -> None:
        if self.enabled:
            sys.stderr.write(("\n" if self.tty else "") + f"[{time.perf_counter() - self.t0:.0f} s] {msg}\n")
            sys.stderr.flush()


def _guard(rid: str, fn, *args, **kw):
    """Run one check; a crash becomes a failing verdict with the error, never a lost requirement."""
    try:
        return fn(*args, **kw)
    except Exception as exc:  # noqa: BLE001 - the verdict carries the error
        v = not_measured(rid, f"{type(exc).__name__}: {exc}")
        v.details["traceback"] = traceback.format_exc()
        return v


def run_verify(out_dir: str | Path, quick: bool = False, jobs: int = 2, seed: int = 20261213,
               progress: bool = True, junit: str | Path | None = None) -> dict:
    """Compute every requirement; write the files above; return the verdicts document."""
    from reports.trace import Trace

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    t_start = time.perf_counter()
    prog = Progress(progress)
    rng = np.random.default_rng(seed)
    verdicts: list[Verdict] = []

    # 0. the FMUs (validated, and checked equivalent to the direct call) fly the tasks
    prog.note("building and checking the FMUs")
    fmu_info: dict = {}
    fmu_verdicts = _fmu_verdicts(out, quick, fmu_info)
    verdicts += fmu_verdicts
    from .fmu_check import controller_fmu_path

    cfmu = controller_fmu_path(out)
    use_fmu = cfmu.is_file() and all(v.status == "pass" for v in fmu_verdicts)
    if not use_fmu:
        prog.note("the controller FMU is not usable: tasks fly with the direct call (see FMU-VALID/FMU-EQUIVALENT)")

    # 1. closed-loop runs (tasks, FIG2, STABLE-RANGE) on the process pool
    job_list = plan(out, quick, seed, str(cfmu) if use_fmu else None)
    prog.note(f"{len(job_list)} closed-loop runs on {jobs} worker(s)")
    results = run_jobs(job_list, jobs, lambda d, n, j: prog(d, n, f"{j.group} {j.key}"))
    tasks = {r["key"]: r for r in results if r["group"] == "task"}
    traces = {name: Trace.load(r["trace"]) for name, r in tasks.items() if r.get("trace")}
    evidence = {name: [str(Path(r["trace"]).relative_to(out))] for name, r in tasks.items() if r.get("trace")}

    # 2. MCAP per task run (evidence files)
    mcaps = {}
    try:
        from reports.mcap_writer import write_mcap

        from .robot_model import urdf_path

        for name, tr in traces.items():
            p = write_mcap(tr, out / f"{name}.mcap", urdf_path=urdf_path())
            mcaps[name] = p.name
            evidence[name].append(p.name)
    except Exception as exc:  # noqa: BLE001
        prog.note(f"MCAP writing failed: {type(exc).__name__}: {exc}")

    # 3. requirements from the task runs
    verdicts += check_task_com(tasks, evidence)
    verdicts.append(check_task_attitude(tasks, evidence))
    verdicts += check_health(tasks, evidence)
    verdicts += check_rank_and_sv(traces, evidence)
    verdicts.append(l1_closed_loop(traces, evidence))
    fig2 = fig2_summary(results)
    verdicts.append(_fig2_verdict(fig2))
    stable = stable_summary(results)
    verdicts.append(_stable_verdict(stable))

    # 4. the reduced loop, linear analysis, oracle, FMUs
    prog.note("reduced-loop Lemma 1 checks, linear analysis, oracle")
    verdicts += _reduced_loop_verdicts(rng, quick, jobs, traces.get("task1"))
    verdicts.append(_guard("LINEAR-ANALYSIS", _linear_verdict, quick))
    verdicts.append(_guard("PLANT-ORACLE", _oracle_verdict, 5 if quick else 20, seed))

    # 4b. property-based exploration: reduced loop and closed-loop falsification (worst cases
    # with the commands that reproduce them; informational, shown in the report)
    prog.note("property-based exploration and closed-loop falsification")
    exploration, exploration_traces = None, {}
    try:
        from . import falsify

        exploration = falsify.exploration_bundle(out, quick, seed, jobs=jobs)
        exploration_traces = falsify.exploration_traces(out)
    except Exception as exc:  # noqa: BLE001
        prog.note(f"exploration failed: {type(exc).__name__}: {exc}")

    # 5. documents
    duration = time.perf_counter() - t_start
    provenance = {"git_commit": _git_commit(), "packages": _packages(),
                  "fmu_sha256": {k: v.get("sha256") for k, v in fmu_info.items()}, "seed": seed,
                  "started": started, "duration_s": duration}
    for v in verdicts:
        v.evidence = list(v.evidence) + ["requirement_details.json"]
    doc = verdicts_document(verdicts, provenance, SUITE_VERSION)
    write_json(out / "verdicts.json", doc)
    write_json(out / "requirement_details.json", {"requirements": [v.details_dict() for v in verdicts],
                                                  "run": {"quick": quick, "workers": jobs, "tasks_via_fmu": use_fmu}})
    bundle = {
        "schema": "jetcub-results/1", "verdicts": "verdicts.json",
        "traces": {name: str(Path(r["trace"]).relative_to(out)) for name, r in tasks.items() if r.get("trace")},
        "mcap": mcaps,
        "fig2": _fig2_bundle(results),
        "stable_range": _stable_bundle(stable),
        "fmu_validation": {k: {"path": v.get("path", ""), "sha256": v.get("sha256"), "problems": v.get("problems", [])}
                           for k, v in fmu_info.items()},
    }
    if exploration is not None:
        bundle["exploration"] = exploration
        bundle["traces"].update(exploration_traces)
    write_json(out / "results.json", bundle)
    write_json(out / "campaign.json", {"fig2": fig2, "stable_range": stable,
                                        "runs": [{k: v for k, v in r.items() if k not in ("t", "rot_error")}
                                                 for r in results]})
    try:
        from reports.render import render_from_dir

        render_from_dir(out)
    except Exception as exc:  # noqa: BLE001
        prog.note(f"report rendering failed: {type(exc).__name__}: {exc}")
    if junit:
        write_junit(doc, Path(junit))
    return doc


# --- verdict builders -------------------------------------------------------------------------

def _fig2_verdict(fig2: dict) -> Verdict:
    rid = "FIG2-COMPARISON"
    if fig2["n_runs"] == 0:
        return not_measured(rid, "no FIG2 run")
    lower = sum(w["task_lower"] for w in fig2["windows"])
    n_stable = fig2["n_runs"] - len(fig2["unstable"])
    measured = (f"{n_stable}/{fig2['n_runs']} stable; task-based lower in {lower}/{len(fig2['windows'])} "
                f"windows of {5:g} s")
    viol = [(w["t0"], w["task_based"], w["momentum_based"]) for w in fig2["windows"] if not w["task_lower"]]
    viol += [(k, "unstable", "stable") for k in fig2["unstable"]]
    return Verdict(rid, measured, "pass" if fig2["passed"] else "fail", viol, len(viol), ["results.json"],
                   {"windows": fig2["windows"], "unstable": fig2["unstable"]})


def _stable_verdict(stable: dict) -> Verdict:
    rid = "STABLE-RANGE"
    tb = [c for row in stable["task_based"] for c in row if c is not None]
    n_tb = sum(c["stable"] for c in tb)
    n_mb = sum(c["stable"] for c in stable["momentum_based"])
    measured = (f"task-based {n_tb}/{len(tb)} grid points stable, momentum-based {n_mb}/"
                f"{len(stable['momentum_based'])}; unstable inside the paper's ranges: "
                f"{stable['unstable_inside_paper_ranges'] or 'none'}")
    return Verdict(rid, measured, "pass" if stable["passed"] else "fail",
                   [(k, "unstable", "stable") for k in stable["unstable_inside_paper_ranges"]],
                   len(stable["unstable_inside_paper_ranges"]), ["results.json"], stable)


def _reduced_loop_verdicts(rng, quick: bool, jobs: int, task1_trace=None) -> list[Verdict]:
    try:
        from . import reduced_loop as rl
    except Exception as exc:  # noqa: BLE001
        return [not_measured(r, f"reduced loop unavailable: {exc}") for r in ("L1-REDUCED", "L1-LOCAL", "EQ18A-INERTIA")]
    from concurrent.futures import ProcessPoolExecutor

    out = []
    pool = ProcessPoolExecutor(max_workers=jobs) if jobs > 1 else None
    kw = {"map_fn": pool.map} if pool is not None else {}
    try:
        return _reduced_loop_run(rl, rng, quick, kw, out, task1_trace)
    finally:
        if pool is not None:
            pool.shutdown()


def _reduced_loop_run(rl, rng, quick, kw, out, task1_trace=None) -> list[Verdict]:
    """The three reduced-loop checks (cases drawn here from rng; ``kw`` may carry a pool's map);
    EQ18A-INERTIA also along the robot's own ^{G[B]}I(s(t)) of this run's Task 1 trace."""
    r1 = _guard("L1-REDUCED", rl.check_l1_reduced, rng, quick=quick, **kw)
    if isinstance(r1, Verdict):
        out.append(r1)
    else:
        m = r1.measured
        out.append(from_check_result("L1-REDUCED", r1, summary=(
            f"{m['n_cases']} cases: worst V̇/max(1,V) = {m['worst_vdot_ratio']:.3g}, |(22)-(23)| rel. "
            f"{m['worst_eq22_23_rel']:.3g}, |V̇ - dV/dt| rel. {m['worst_dvdt_rel']:.3g}")))
    r2 = _guard("L1-LOCAL", rl.check_l1_local, rng, quick=quick, **kw)
    out.append(r2 if isinstance(r2, Verdict) else from_check_result("L1-LOCAL", r2, summary=_summary(r2.measured, (
        "largest_converged_initial_error_deg", "n_required", "n_required_failed",
        "worst_required_convergence_time_s"))))
    path = None
    if task1_trace is not None:
        from controller.model import RobotModel

        from .robot_model import urdf_path

        path = _guard("EQ18A-INERTIA", rl.inertia_path_from_trace, task1_trace, RobotModel(urdf_path()))
        path = None if isinstance(path, Verdict) else path
    r3 = _guard("EQ18A-INERTIA", rl.check_eq18a_inertia, rng, quick=quick, inertia_path=path, **kw)
    if isinstance(r3, Verdict):
        out.append(r3)
    else:
        m = r3.measured
        form = m.get("robot_path_form_min_eig_ratio")
        drift = m.get("robot_path_max_drift_ratio")
        txt = (f"worst V̇ = {m['worst_vdot']:.3g} (V̇/max(1,V) {m['worst_vdot_ratio']:.3g}); first synthetic drift "
               f"with V̇ > 0: {m.get('smallest_drift_ratio_with_positive_vdot')}")
        if drift is not None:
            txt += f"; robot's Task 1 inertia drift {100 * drift:.1f} % of |I_0|"
        if form:
            txt += f", V̇-form min eigenvalue ratio {min(form.values()):.3g} (>= 0: V̇ <= 0 at every state)"
        out.append(from_check_result("EQ18A-INERTIA", r3, summary=txt))
    return out


def _summary(measured: dict, keys) -> str:
    parts = [f"{k} = {measured[k]:.4g}" if isinstance(measured.get(k), (int, float)) else f"{k} = {measured.get(k)}"
             for k in keys if k in measured]
    return "; ".join(parts) if parts else json.dumps({k: v for k, v in measured.items() if not isinstance(v, list)},
                                                     default=str)[:300]


def _linear_verdict(quick: bool) -> Verdict:
    from . import linear_analysis as la

    res = la.analyse()
    pr, rm = res["summary_paper_range"], res["remark_summary"]
    summary = (f"all {res['summary_grid']['n']} grid points stable; in the paper's range min damping "
               f"ζ = {pr['min_zeta']:.3g} at {pr['min_zeta_at']}, slowest decay {pr['slowest_rate']:.3g} 1/s at "
               f"{pr['slowest_rate_at']}; with c1 = 2√c0 min ζ = {rm['min_zeta']:.3g}")
    return Verdict("LINEAR-ANALYSIS", summary, "info", [], 0, [], res)


def _oracle_verdict(n: int, seed: int) -> Verdict:
    from .oracles import plant_oracle
    from .robot_model import urdf_path

    res = plant_oracle(urdf_path(), n, seed)
    return Verdict("PLANT-ORACLE", res["worst"], "pass" if res["passed"] else "fail",
                   [(k, v, res["tolerance"]) for k, v in res["max_abs_difference"].items() if v > res["tolerance"]],
                   0 if res["passed"] else 1, [], res)


def _fmu_verdicts(out: Path, quick: bool, info: dict) -> list[Verdict]:
    try:
        from . import fmu_check
    except Exception as exc:  # noqa: BLE001
        return [not_measured("FMU-VALID", f"FMU tools unavailable: {exc}"),
                not_measured("FMU-EQUIVALENT", f"FMU tools unavailable: {exc}")]
    return fmu_check.verdicts(out, quick, info)


def _fig2_bundle(results: list[dict]) -> dict:
    from controller.references import chirp_frequency

    runs = {}
    for r in results:
        if r["group"] != "fig2":
            continue
        t = np.asarray(r["t"], dtype=float)
        e = np.asarray(r["rot_error"], dtype=float)
        e = np.where(e < 0, np.nan, e)
        runs.setdefault(r["controller"], []).append({
            "label": r["key"], "gains": r["gains"], "t": t.tolist(),
            "frequency_hz": [float(chirp_frequency(x)) for x in t], "rot_error_norm": e.tolist()})
    return {"runs": runs, "note": "rot_error_norm: geodesic angle between I_R_B and R_d [rad]; thinned"}


def _stable_bundle(stable: dict) -> dict:
    tb = stable["task_based"]
    return {
        "task_based": {"c0": stable["c0"], "c1": stable["c1"],
                       "stable": [[bool(c and c["stable"]) for c in row] for row in tb],
                       "margin": [[(c["rot_error_max"] if c else None) for c in row] for row in tb],
                       "margin_label": "max rotation error [rad]"},
        "momentum_based": {"c2": stable["c2"], "stable": [bool(c["stable"]) for c in stable["momentum_based"]],
                           "margin": [c["rot_error_max"] for c in stable["momentum_based"]],
                           "margin_label": "max rotation error [rad]"},
        "paper": stable["paper_ranges"],
    }


def write_junit(doc: dict, path: Path) -> None:
    """The requirements as JUnit XML test cases (failures carry the measured value)."""
    from xml.sax.saxutils import escape, quoteattr

    reqs = doc["requirements"]
    n_fail = sum(r["status"] == "fail" for r in reqs)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<testsuites name="jetcub verify" tests="{len(reqs)}" failures="{n_fail}">',
             f'<testsuite name="requirements" tests="{len(reqs)}" failures="{n_fail}" '
             f'time="{doc["provenance"]["duration_s"]:.1f}">']
    for r in reqs:
        name = quoteattr(f"{r['id']}: {r['title']}")
        lines.append(f'<testcase classname="jetcub.requirements" name={name}>')
        msg = quoteattr(f"measured {r['measured']}; threshold {r['threshold']}")
        if r["status"] == "fail":
            lines.append(f"<failure message={msg}>{escape(json.dumps(r.get('violations', [])[:10], default=str))}</failure>")
        else:
            lines.append(f"<system-out>{escape(str(r['status']))}: {escape(str(r['measured']))}</system-out>")
        lines.append("</testcase>")
    lines += ["</testsuite>", "</testsuites>", ""]
    atomic_write_text(path, "\n".join(lines))


def print_summary(doc: dict) -> None:
    print(f"jetcub verify {doc['suite_version']}: {'PASSED' if doc['passed'] else 'FAILED'} "
          f"({doc['provenance']['duration_s']:.0f} s, commit {doc['provenance']['git_commit'][:12]})")
    for r in doc["requirements"]:
        m = r["measured"]
        m = f"{m:.4g}" if isinstance(m, float) else str(m)
        print(f"  {r['status'].upper():<4}  {r['id']:<16} {m[:150]}")


__all__ = ["run_verify", "write_junit", "print_summary", "REQUIREMENTS"]
