"""Closed-loop falsification (issue 5, Sec. 3): search for the initial attitude and gains that
bring the flying robot closest to breaking Lemma 1 and the rank conditions.

One case: hover (``make_reference("hover")``, level attitude R_d) flown for ``horizon``
seconds by the task-based controller with gains (c0, c1) ∈ [30, 75]², the plant starting at
rest, rotated by an offset R_off = exp(angle S(axis)) in the inertial frame,
``I_R_B(0) = R_off R_d`` with angle ≤ MAX_OFFSET (30°), at the home posture (``s = home``, so
loop_setup trims the thrusts at that attitude but not the posture: a tilted robot at home
posture does not hover exactly, which a short run tolerates). The loop is
:func:`verification.loops.closed_loop.run_closed_loop` (direct, default) or
:func:`verification.loops.cosim.run_cosim` with the controller FMU (``controller_fmu``); both give the
same Trace to the last bit (Gauss-Seidel coupling).

Measures of a case (:func:`closed_loop_measures`, from the Trace only) and hypothesis targets
(TARGETS; ``target()`` maximises, so minima are negated):

- ``lemma1_margin``: max over the checked control periods (verification.lemma1.sampled) of
  ΔV_k − allowance_k — L1-CLOSED-LOOP's quantity (> 0: V rose more than the measured premise
  residuals allow); None when no period could be checked (then ``lemma1_ok`` is None: not
  measured, never counted as ok);
- ``rank_ratio_min``: min over steps of σ_6/σ_1 of [A B̄] (RANK-A-BBAR, bound 1e-3);
- ``sv3_min``: min over steps of σ_3(J̄_ω^s) (SV-JW, bound 0.1);
- ``rot_overshoot_deg``: max over steps of the rotation error minus the initial one [deg]
  (boundedness: the loop should not turn further away than 5° beyond where it started).

Recorded too (not targeted): ``bounded`` (no divergence, finite, overshoot <= 5°, CoM error
< 0.5 m), QP failures (``qp_failures``: OSQP did not solve, the controller held a safe input)
and the largest OSQP iteration count. ``falsify_summary.json`` counts the cases that violate each.

Every case is a line of ``<out>/falsify_cases.jsonl`` (index, inputs, measures, the command
that replays it); the worst case of each target is saved as a Trace,
``<out>/falsify_worst_<slug>.npz`` (slug: lemma1, rank, sv3, bounded; the file stem is the trace
label in the report bundle). :func:`run_falsify` returns the report's ``exploration`` schema
(reports.bundle.Exploration). :func:`exploration_bundle` runs the reduced-loop exploration
(verification.search.explore) and this search and writes both as ``<out>/exploration.json``.

Found with ``run --examples 60 --seed 0`` (direct loop, 48 s): Lemma 1 margin 1.2e-13 (at zero
offset: rounding; no increase anywhere else the premises hold, which is in 27 of 60 cases); min
σ_6/σ_1 = 0.0099 (26.6°), min σ_3 = 0.479 (30°); 17 of 60 runs unbounded — the robot tumbles
(overshoot up to 153°) from 26.6°–30° offsets; 6 of 60 runs have an OSQP failure (iteration
limit), one from a 1.8° tilt. A grid over 24 horizontal axes found tumbling from 15° about
(±1, −1, 0)/√2 too. tests/verification/test_closed_loop_properties.py pins both findings.

Commands (printed into the summaries with absolute paths and this interpreter)::

    python -m verification.search.falsify run --examples N --out DIR [--seed S] [--horizon H] [--fmu F]
    python -m verification.search.falsify replay DIR/falsify_cases.jsonl --line K   # one case, bit for bit
    python -m verification.search.falsify bundle --out DIR [--seed S] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from verification.search.explore import RANK_RATIO_MIN, SV_JW_MIN, python_command, read_case_line
from verification.robot.description import atomic_write_text

#: largest initial attitude offset of the search [rad]
MAX_OFFSET = math.radians(30.0)
#: CoM start position of the hover reference [m]
#: boundedness of a run: rotation error <= initial + ROT_OVERSHOOT_MAX, CoM error < COM_ERROR_MAX
ROT_OVERSHOOT_MAX = 5.0  # [deg]
COM_ERROR_MAX = 0.5  # [m]

#: key of the measure -> (property (requirement probed), target description, sense, slug, hypothesis label)
TARGETS = {
    "lemma1_margin": ("L1-CLOSED-LOOP", "closed loop: max over the checked control periods of the rise of V "
                      "beyond what the premise residuals allow (maximised; bound 0)", "max", "lemma1",
                      "max (dV - allowance) over checked periods"),
    "rank_ratio_min": ("RANK-A-BBAR", "closed loop: min over steps of sigma6/sigma1 of [A Bbar] "
                       "(minimised; bound 1e-3)", "min", "rank", "-min sigma6/sigma1 [A Bbar]"),
    "sv3_min": ("SV-JW", "closed loop: min over steps of sigma3(Jbar_w^s) (minimised; bound 0.1)", "min", "sv3",
                "-min sigma3(Jbar_w_s)"),
    "rot_overshoot_deg": ("CL-BOUNDED", "closed loop: max rotation error minus the initial one [deg] "
                          "(maximised; bound 5 deg)", "max", "bounded", "max rotation error - initial [deg]"),
}

#: budgets of :func:`exploration_bundle`: (reduced-loop explore examples per property, falsify examples)
QUICK_BUDGET = (8, 12)
FULL_BUDGET = (40, 60)


# ---------------------------------------------------------------------------------------------
# One case
# ---------------------------------------------------------------------------------------------


_MODEL = {}


def _urdf_and_model():
    if not _MODEL:
        from controller.model import RobotModel

        from verification.robot.description import urdf_path

        urdf = urdf_path()
        _MODEL["urdf"], _MODEL["model"] = urdf, RobotModel(urdf)
    return _MODEL["urdf"], _MODEL["model"]


def case_inputs(axis, angle: float, c0: float, c1: float, horizon: float = 2.0, controller_fmu=None) -> dict:
    """The JSON-able inputs of one case: offset ``axis`` (unit 3-vector, frame I) and ``angle``
    [rad], gains c0, c1 [1/s], ``horizon`` [s], loop (``direct`` or ``fmu`` with its path).
    I_0 is frozen at t = 0 (``I0_refreeze`` False, Lemma 1's (15) as printed): at hover the desired
    attitude is at rest, so the default re-freeze would redefine I_0 — and V — at every step and
    leave no control period Lemma 1 can be checked on."""
    return dict(axis=[float(a) for a in np.asarray(axis, dtype=float)], angle_rad=float(angle),
                angle_deg=math.degrees(float(angle)), c0=float(c0), c1=float(c1), horizon_s=float(horizon),
                reference="hover", I0_refreeze=False, loop="direct" if controller_fmu is None else "fmu",
                controller_fmu=None if controller_fmu is None else str(Path(controller_fmu).resolve()))


def start_attitude(inputs: dict, I_R_d: np.ndarray) -> np.ndarray:
    """I_R_B(0) = R_off I_R_d, R_off = exp(angle S(axis)) (offset in the inertial frame)."""
    from verification.lemma1.reduced_loop import axis_angle_to_R

    return axis_angle_to_R(np.asarray(inputs["axis"], dtype=float), inputs["angle_rad"]) @ I_R_d


def run_case(inputs: dict, record_links: bool = True):
    """Fly one case; returns its Trace (meta['falsify_inputs'] = inputs)."""
    from controller.params import ControllerParams
    from controller.references import make_reference

    urdf, model = _urdf_and_model()
    ref = make_reference(inputs["reference"])
    initial = {"I_R_B": start_attitude(inputs, ref.sample(0.0).I_R_d), "s": model.home.copy()}
    params = ControllerParams(c0=inputs["c0"], c1=inputs["c1"], I0_refreeze=inputs.get("I0_refreeze", True))
    if inputs["loop"] == "fmu":
        from verification.loops.cosim import run_cosim

        trace = run_cosim(urdf, ref, params, inputs["horizon_s"], initial=initial, record_links=record_links,
                          controller_fmu=inputs["controller_fmu"])
    else:
        from verification.loops.closed_loop import run_closed_loop

        trace = run_closed_loop(urdf, ref, params, inputs["horizon_s"], initial=initial, record_links=record_links)
    trace.meta["falsify_inputs"] = inputs
    from verification.lemma1.sampled import annotate

    return annotate(trace)


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def closed_loop_measures(trace) -> dict:
    """The measures of one closed-loop Trace (JSON-able; non-finite numbers are None)."""
    from verification.lemma1.sampled import lemma1_steps

    t = np.asarray(trace["t"], dtype=float)
    L = lemma1_steps(trace)
    excess = L.dV - L.allowance
    hold = L.checked
    i_hold = int(np.argmax(np.where(hold, excess, -np.inf))) if hold.any() else None
    sv = np.asarray(trace["sv_A_B"], dtype=float)
    ratio = sv[:, -1] / sv[:, 0]
    sv3 = np.asarray(trace["sv_Jw"], dtype=float)[:, -1]
    rot = np.degrees(np.asarray(trace["rot_error"], dtype=float))
    com = np.linalg.norm(np.asarray(trace["com_error"], dtype=float), axis=1)
    i_r, i_s = int(np.nanargmin(ratio)), int(np.nanargmin(sv3))
    finite = all(np.all(np.isfinite(np.asarray(trace[k], dtype=float)))
                 for k in ("I_p_B", "I_R_B", "T", "u1", "u2", "s", "V"))
    diverged = trace.meta.get("diverged")
    qp_failures = int(np.sum(np.asarray(trace["qp_status"]) != 0))
    qp_it = np.asarray(trace["qp_iterations"])
    overshoot = float(np.nanmax(rot) - rot[0])
    m = dict(
        lemma1_margin=None if i_hold is None else _num(excess[i_hold]),
        lemma1_margin_t=None if i_hold is None else float(L.t[i_hold]),
        n_steps=int(L.t.size), n_hold=int(hold.sum()), n_informative=int(L.informative.sum()),
        hold_share=float(hold.mean()) if L.t.size else 0.0,
        rank_ratio_min=_num(ratio[i_r]), rank_ratio_t=float(t[i_r]),
        sv3_min=_num(sv3[i_s]), sv3_t=float(t[i_s]),
        rot_error0_deg=_num(rot[0]), rot_error_max_deg=_num(np.nanmax(rot)), rot_overshoot_deg=_num(overshoot),
        rot_error_end_deg=_num(rot[-1]), com_error_max_m=_num(np.nanmax(com)),
        duration_s=float(t[-1]), diverged=diverged, finite=bool(finite), qp_failures=qp_failures,
        qp_failure_t=[float(x) for x in t[np.asarray(trace["qp_status"]) != 0][:5]],
        qp_iterations_max=int(qp_it.max()),
    )
    m["bounded"] = bool(diverged is None and finite and overshoot <= ROT_OVERSHOOT_MAX
                        and m["com_error_max_m"] is not None and m["com_error_max_m"] < COM_ERROR_MAX)
    m["qp_ok"] = qp_failures == 0
    m["lemma1_ok"] = None if m["lemma1_margin"] is None else m["lemma1_margin"] <= 0.0
    m["rank_ok"] = m["rank_ratio_min"] is not None and m["rank_ratio_min"] >= RANK_RATIO_MIN
    m["sv_ok"] = m["sv3_min"] is not None and m["sv3_min"] >= SV_JW_MIN
    return json.loads(json.dumps(m))  # plain JSON types, exactly as a replay reads them back


def evaluate_case(inputs: dict, record_links: bool = True):
    """(measures, Trace) of one case."""
    trace = run_case(inputs, record_links)
    return closed_loop_measures(trace), trace


# ---------------------------------------------------------------------------------------------
# The search
# ---------------------------------------------------------------------------------------------


def _replay_command(cases_path: Path, line: int) -> str:
    return python_command("-m", "verification.search.falsify", "replay", cases_path, "--line", line)


def _run_command(n_examples: int, out: Path, seed, horizon: float, controller_fmu) -> str:
    args = ["-m", "verification.search.falsify", "run", "--examples", n_examples, "--out", out, "--horizon", repr(horizon)]
    args += ["--seed", seed] if seed is not None else ["--no-seed"]
    if controller_fmu is not None:
        args += ["--fmu", Path(controller_fmu).resolve()]
    return python_command(*args)


def _better(key: str, value, best) -> bool:
    if value is None:
        return False
    if best is None:
        return True
    return value > best if TARGETS[key][2] == "max" else value < best


def run_falsify(n_examples: int, out_dir, seed: int | None = 0, horizon: float = 2.0, controller_fmu=None,
                quick: bool = False, max_offset: float = MAX_OFFSET) -> dict:
    """Search ``n_examples`` hypothesis examples (offset axis, angle ≤ ``max_offset`` [rad], c0,
    c1) with ``target()`` on each of TARGETS; write ``falsify_cases.jsonl``, the worst cases'
    Traces and ``falsify_summary.json`` (with counts) under ``out_dir``; return the exploration
    summary (reports.bundle ``Exploration`` form). ``seed`` (None: hypothesis' own randomness)
    fixes the search: no example database is used, so a rerun with the same seed gives the same
    cases. ``quick`` only names the profile (the budget is ``n_examples``)."""
    from hypothesis import HealthCheck, Phase, given, settings, target
    from hypothesis import seed as hseed
    from hypothesis import strategies as st

    from verification.search.strategies import gains, unit_vectors

    if n_examples < 1:
        raise ValueError(f"run_falsify: n_examples = {n_examples!r}; expected >= 1")
    if not 0.0 <= max_offset <= math.pi:
        raise ValueError(f"run_falsify: max_offset = {max_offset!r}; expected a value in [0, pi] rad")
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cases_path = out / "falsify_cases.jsonl"
    cases_path.write_text("")
    for old in out.glob("falsify_worst_*.npz"):
        old.unlink()
    cfg = settings(max_examples=n_examples, deadline=None, database=None, derandomize=False, print_blob=False,
                   phases=[Phase.generate, Phase.target], suppress_health_check=list(HealthCheck))
    worst: dict = {}
    lines = [0]
    t0 = time.time()

    @cfg
    @given(unit_vectors(), st.floats(0.0, max_offset, allow_nan=False), gains())
    def search(axis, angle, g):
        inputs = case_inputs(axis, angle, g[0], g[1], horizon, controller_fmu)
        m, trace = evaluate_case(inputs)
        for key, (_, _, sense, _, label) in TARGETS.items():
            v = m[key]
            if v is not None:  # None: not measured in this case (no target; counted as unmeasured)
                target(v if sense == "max" else -v, label=label)
        lines[0] += 1
        rec = dict(index=lines[0], inputs=inputs, measures=m, command=_replay_command(cases_path, lines[0]))
        with cases_path.open("a") as f:
            f.write(json.dumps(rec) + "\n")
        for key in TARGETS:
            if _better(key, m[key], worst.get(key, {}).get("value")):
                worst[key] = dict(value=m[key], index=lines[0], inputs=inputs, command=rec["command"], trace=trace)

    (hseed(seed)(search) if seed is not None else search)()
    worst_cases = []
    for key, (prop, text, _, slug, _) in TARGETS.items():
        w = worst.get(key)
        if w is None:
            continue
        label = f"falsify_worst_{slug}"
        w["trace"].meta["falsify_target"] = key
        w["trace"].save(out / f"{label}.npz")
        worst_cases.append(dict(property=prop, target=text, value=w["value"], inputs=w["inputs"],
                                reproduce=w["command"], trace=label))
    summary = dict(examples_run=lines[0], profile=f"falsify{'-quick' if quick else ''} (hypothesis, "
                   f"max_examples={n_examples}, no example database, generate+target)", seed=seed,
                   command=_run_command(n_examples, out, seed, horizon, controller_fmu),
                   observations=str(cases_path), worst_cases=worst_cases)
    records = [json.loads(x) for x in cases_path.read_text().splitlines()]
    stats = dict(duration_s=time.time() - t0, horizon_s=horizon, max_offset_deg=math.degrees(max_offset),
                 loop="direct" if controller_fmu is None else "fmu",
                 violations={k: sum(r["measures"][k] is False for r in records)
                             for k in ("bounded", "qp_ok", "lemma1_ok", "rank_ok", "sv_ok")},
                 unmeasured={k: sum(r["measures"][k] is None for r in records) for k in ("lemma1_ok",)},
                 cases_with_holding_steps=sum(r["measures"]["n_hold"] > 0 for r in records),
                 trace_files={wc["trace"]: f"{wc['trace']}.npz" for wc in worst_cases})
    atomic_write_text(out / "falsify_summary.json", json.dumps(dict(summary, details=stats), indent=1))
    return summary


def replay(cases_path, line: int, record_links: bool = True) -> dict:
    """Re-run the case on line ``line`` (1-based, its ``index``) of a falsify_cases.jsonl."""
    rec = read_case_line(cases_path, line)
    measures, _ = evaluate_case(rec["inputs"], record_links)
    return dict(index=rec["index"], inputs=rec["inputs"], measures=measures,
                identical_to_recorded=measures == rec["measures"])


# ---------------------------------------------------------------------------------------------
# Both explorations, one summary
# ---------------------------------------------------------------------------------------------


def _explore_job(n: int, out: str, seed, database: bool):
    from verification.search.explore import run_explore, worst_cases

    s = run_explore(n, out, seed=seed, database=database)
    return s, worst_cases(s)


def exploration_bundle(out_dir, quick: bool, seed: int | None = 0, *, jobs: int = 2, n_explore: int | None = None,
                       n_falsify: int | None = None, controller_fmu=None) -> dict:
    """The reduced-loop exploration (verification.search.explore: L1-REDUCED and the rank conditions at
    random states, in ``out_dir/explore``) and the closed-loop falsification (:func:`run_falsify`,
    files in ``out_dir``), their worst cases merged into one reports.bundle ``Exploration`` dict,
    written atomically to ``out_dir/exploration.json`` and returned.

    Budgets: QUICK_BUDGET when ``quick`` (measured 10 s on 2 cores with ``jobs=2``), FULL_BUDGET
    otherwise (60 s); ``n_explore`` (per property) and ``n_falsify`` override them. ``jobs`` >= 2 runs the
    reduced-loop exploration in a second process while the falsification runs here (results do
    not depend on ``jobs``). No example database: the same seed gives the same cases. The
    worst cases' ``trace`` labels name ``out_dir/<label>.npz`` (see :func:`exploration_traces`).
    ``observations`` is a path relative to ``out_dir`` (where exploration.json and the report's
    results.json live) of a JSONL joining both case files (each line with its ``source``)."""
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    ne, nf = QUICK_BUDGET if quick else FULL_BUDGET
    ne, nf = n_explore or ne, n_falsify or nf
    explore_dir = out / "explore"
    if jobs >= 2:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
            fut = pool.submit(_explore_job, ne, str(explore_dir), seed, False)
            fal = run_falsify(nf, out, seed=seed, controller_fmu=controller_fmu, quick=quick)
            ex, ex_worst = fut.result()
    else:
        ex, ex_worst = _explore_job(ne, str(explore_dir), seed, False)
        fal = run_falsify(nf, out, seed=seed, controller_fmu=controller_fmu, quick=quick)
    obs = out / "exploration_cases.jsonl"
    text = []
    for source, path in (("explore", Path(ex["cases"])), ("falsify", Path(fal["observations"]))):
        for line in path.read_text().splitlines():
            text.append(json.dumps(dict(json.loads(line), source=source)))
    atomic_write_text(obs, "\n".join(text) + "\n")
    args = ["-m", "verification.search.falsify", "bundle", "--out", out]
    args += ["--seed", seed] if seed is not None else ["--no-seed"]
    if quick:
        args.append("--quick")
    if n_explore:
        args += ["--n-explore", n_explore]
    if n_falsify:
        args += ["--n-falsify", n_falsify]
    if controller_fmu is not None:
        args += ["--fmu", Path(controller_fmu).resolve()]
    n_ex = sum(p["n_tried"] for p in ex["properties"].values())
    summary = dict(examples_run=n_ex + fal["examples_run"],
                   profile=f"explore ({ne} examples/property, reduced loop + states near home) + {fal['profile']}",
                   seed=seed, command=python_command(*args), observations=str(obs.relative_to(out)),
                   worst_cases=ex_worst + fal["worst_cases"])
    atomic_write_text(out / "exploration.json", json.dumps(summary, indent=1))
    return summary


def exploration_traces(out_dir) -> dict[str, str]:
    """{trace label: file name relative to ``out_dir``} of the worst cases' Traces named in
    ``out_dir/exploration.json`` (for the results bundle's ``traces``)."""
    out = Path(out_dir)
    s = json.loads((out / "exploration.json").read_text())
    labels = {w["trace"] for w in s["worst_cases"] if w.get("trace")}
    return {lab: f"{lab}.npz" for lab in sorted(labels) if (out / f"{lab}.npz").is_file()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m verification.search.falsify", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="closed-loop falsification search")
    r.add_argument("--examples", type=int, default=50)
    r.add_argument("--out", required=True)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--no-seed", action="store_true", help="hypothesis' own randomness")
    r.add_argument("--horizon", type=float, default=2.0)
    r.add_argument("--fmu", default=None, help="controller FMU (default: the controller in-process)")
    p = sub.add_parser("replay", help="re-run one recorded case")
    p.add_argument("cases")
    p.add_argument("--line", type=int, required=True)
    b = sub.add_parser("bundle", help="reduced-loop exploration + falsification -> exploration.json")
    b.add_argument("--out", required=True)
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--no-seed", action="store_true")
    b.add_argument("--quick", action="store_true")
    b.add_argument("--n-explore", type=int, default=None)
    b.add_argument("--n-falsify", type=int, default=None)
    b.add_argument("--fmu", default=None)
    b.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    if a.cmd == "replay":
        res = replay(a.cases, a.line)
        print(json.dumps(res, indent=1))
        return 0 if res["identical_to_recorded"] else 1
    seed = None if a.no_seed else a.seed
    if a.cmd == "run":
        s = run_falsify(a.examples, a.out, seed, a.horizon, a.fmu)
    else:
        s = exploration_bundle(a.out, a.quick, seed, jobs=a.jobs, n_explore=a.n_explore, n_falsify=a.n_falsify,
                               controller_fmu=a.fmu)
    print(json.dumps(s, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
