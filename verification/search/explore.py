"""Property-based exploration (hypothesis, the ``explore`` use of issue 5, Sec. 2–3).

:func:`run_explore` runs two properties with many examples and hypothesis ``target()`` steering
the search towards the worst cases:

- ``L1-REDUCED``: a reduced-loop case (verification.search.strategies.reduced_cases) simulated over
  ``horizon`` seconds; the property is the L1-REDUCED check of verification.lemma1.reduced_loop
  (V̇ ≤ 1e-9·max(1, V), (22) = (23), V̇ = dV/dt); targets: the Lemma 1 margin max V̇/V over the
  samples where V is resolved (maximised: towards V̇ ≥ 0; the case's score), max V̇/max(1, V),
  and log10 of the (22)/(23) disagreement.
- ``RANK``: a robot state near home (verification.search.strategies.flight_states) through one step of
  the task-based ``FlightController``; the property: σ_6([A B̄])/σ_1 ≥ 1e-3 and σ_3(J̄_ω^s) ≥ 0.1;
  targets: −σ_6/σ_1 and −σ_3 (maximised: towards the smallest singular values).

Every tried case is appended to ``<out_dir>/cases.jsonl`` (one JSON object a line: property,
index, case, measures, passed, and the exact command that re-evaluates it); ``<out_dir>/summary.json``
holds the worst case of each property (by its score) and of each target (``worst_by_target``),
with its command, and whether a property was falsified. :func:`worst_cases` turns a summary into
the report's worst-case entries (reports.bundle ``WorstCase``). Hypothesis' example database lives
in ``<out_dir>/hypothesis-db`` (reused by the next run) unless ``database=False``, which makes a
run depend on its seed only.

Commands are written with this interpreter's absolute path and absolute file paths. Reproduce one
case (bit for bit: the case JSON stores every float exactly)::

    python -m verification.search.explore replay <out_dir>/cases.jsonl --line N

Run: ``python -m verification.search.explore run --examples N --out DIR [--seed S] [--horizon H] [--no-database]``.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from verification.lemma1.reduced_loop import ReducedCase, l1_margins, l1_violations, robot_inertia, rounding_floors, simulate
# the bounds of RANK-A-BBAR (σ_6/σ_1 of [A B̄]) and SV-JW (σ_3 of J̄_ω^s): one home, the registry
from verification.requirements.registry import RANK_TOL as RANK_RATIO_MIN
from verification.requirements.registry import SV3_MIN as SV_JW_MIN
from verification.robot.description import atomic_write_text

PROPERTIES = ("L1-REDUCED", "RANK")

#: per property: measure key -> (requirement probed, target description, "max" | "min"); the
#: report's worst cases (:func:`worst_cases`) are the extreme case of each
TARGETS = {
    "L1-REDUCED": {
        "vdot_ratio": ("L1-REDUCED", "reduced loop (17)+(18): max over samples of Vdot/max(1, V) "
                       "(maximised; bound 1e-9)", "max"),
        "vdot_over_V": ("L1-REDUCED", "reduced loop (17)+(18): max Vdot/V over the samples where V is resolved "
                        "(maximised; Lemma 1: <= 0)", "max"),
        "eq22_23": ("L1-REDUCED", "reduced loop: max relative difference of Vdot (22) and (23) "
                    "(maximised; bound 1e-9)", "max"),
    },
    "RANK": {
        "ratio": ("RANK-A-BBAR", "random states near home: sigma6/sigma1 of [A Bbar] (minimised; bound 1e-3)", "min"),
        "sv3": ("SV-JW", "random states near home: sigma3(Jbar_w^s) (minimised; bound 0.1)", "min"),
    },
}


def python_command(*args) -> str:
    """A shell command running this interpreter (absolute path) with ``args``, quoted."""
    return " ".join(shlex.quote(str(a)) for a in (sys.executable, *args))


# ---------------------------------------------------------------------------------------------
# Evaluations of one case (shared by the properties and the replay)
# ---------------------------------------------------------------------------------------------


def evaluate_lemma1(case: ReducedCase, horizon: float, sample_dt: float = 0.02) -> dict:
    """L1-REDUCED measures of one case (JSON-able)."""
    run = simulate(case, horizon, sample_dt)
    m, arrays = l1_margins(run)
    viol = l1_violations(run, arrays, 0)
    # the exploration margin: max V̇/V over the samples where V is resolved (V > 1e3 δV, see
    # reduced_loop.rounding_floors); scale-free, so a zero-error case (V ≡ 0 to rounding) is not
    # mistaken for the worst one. -1e9 when no sample is resolved.
    dV, _, _ = rounding_floors(run)
    res = run.V > 1e3 * dV
    rel = float((run.Vdot[res] / run.V[res]).max()) if res.any() else -1e9
    return dict(vdot_over_V=rel, vdot_ratio=m.vdot_ratio, vdot_ratio_t=m.vdot_ratio_t, eq22_23=m.eq22_23, dvdt=m.dvdt,
                n_violations=len(viol), first_violation=viol[0].to_dict() if viol else None,
                passed=not viol)


_CTRL = {}


def _controller():
    """The robot model and a task-based FlightController (created once per process)."""
    if not _CTRL:
        from controller.laws import FlightController
        from controller.model import RobotModel
        from controller.params import ControllerParams
        from verification.robot.description import urdf_path

        model = RobotModel(urdf_path())
        _CTRL["model"], _CTRL["ctrl"] = model, FlightController(model, ControllerParams())
    return _CTRL["model"], _CTRL["ctrl"]


def evaluate_rank(state: dict) -> dict:
    """σ_6/σ_1 of [A B̄] (``Diagnostics.sv_A_B``) and σ(J̄_ω^s) (``Diagnostics.sv_Jw``) at a state
    (dict of ``Measurement`` fields), from one step of the task-based FlightController."""
    from controller.laws import Measurement, RefPoint

    model, ctrl = _controller()
    st = {k: np.asarray(v, dtype=float) for k, v in state.items()}
    k = model.evaluate(st["I_p_B"], st["I_R_B"], st["s"])
    z = np.zeros(3)
    ref = RefPoint(k.I_p_G, z, z, z, st["I_R_B"], z, z, z)
    _, _, _, d = ctrl.step(ctrl.initial_state(), Measurement(**st), ref)
    ratio = float(d.sv_A_B[-1] / d.sv_A_B[0])
    sv3 = float(d.sv_Jw[-1])
    return dict(sv_A_B=d.sv_A_B.tolist(), ratio=ratio, sv_Jw=d.sv_Jw.tolist(), sv3=sv3,
                passed=bool(ratio >= RANK_RATIO_MIN and sv3 >= SV_JW_MIN))


def _state_json(state: dict) -> dict:
    return {k: np.asarray(v, dtype=float).tolist() for k, v in state.items()}


# ---------------------------------------------------------------------------------------------
# Exploration
# ---------------------------------------------------------------------------------------------


def _command(path: Path, line: int) -> str:
    return python_command("-m", "verification.search.explore", "replay", Path(path).resolve(), "--line", line)


def run_explore(n_examples: int, out_dir, seed: int | None = 0, horizon: float = 2.0,
                properties=PROPERTIES, database: bool = True) -> dict:
    """Explore ``properties`` with ``n_examples`` hypothesis examples each; write
    ``cases.jsonl`` and ``summary.json`` under ``out_dir`` and return the summary (JSON-able).

    ``seed`` fixes hypothesis' random choices (None: hypothesis' own randomness); with
    ``database`` the example database under ``out_dir`` is replayed first, so a second run also
    revisits the failures and targets of the first; without it a run depends on the seed only."""
    from hypothesis import HealthCheck, Phase, given, settings, target
    from hypothesis import seed as hseed
    from hypothesis.database import DirectoryBasedExampleDatabase

    from verification.search.strategies import flight_states, reduced_cases

    if n_examples < 1:
        raise ValueError(f"run_explore: n_examples = {n_examples!r}; expected >= 1")
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cases_path = out / "cases.jsonl"
    cases_path.write_text("")
    db = DirectoryBasedExampleDatabase(str(out / "hypothesis-db")) if database else None
    cfg = settings(max_examples=n_examples, deadline=None, database=db, print_blob=True, derandomize=False,
                   phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink],
                   suppress_health_check=list(HealthCheck))
    line = [0]
    worst: dict = {}
    by_target: dict = {p: {} for p in properties}
    counts: dict = {p: 0 for p in properties}

    def record(prop: str, case_json: dict, measures: dict, score: float) -> None:
        line[0] += 1
        rec = dict(property=prop, index=line[0], case=case_json, measures=measures, passed=measures["passed"],
                   score=score, command=_command(cases_path, line[0]))
        if prop == "L1-REDUCED":
            rec["horizon_s"] = horizon
        with cases_path.open("a") as f:
            f.write(json.dumps(rec) + "\n")
        counts[prop] += 1
        if prop not in worst or score > worst[prop]["score"]:
            worst[prop] = rec
        for key, (_, _, sense) in TARGETS[prop].items():
            v, best = measures[key], by_target[prop].get(key)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                continue
            if best is None or (v > best["value"] if sense == "max" else v < best["value"]):
                by_target[prop][key] = dict(index=rec["index"], value=v, case=case_json, command=rec["command"])

    def decorate(fn):
        return hseed(seed)(fn) if seed is not None else fn

    run_args = ["-m", "verification.search.explore", "run", "--examples", n_examples, "--out", out,
                "--seed", seed, "--horizon", repr(horizon)] + [a for p in properties for a in ("--property", p)]
    if not database:
        run_args.append("--no-database")
    summary = dict(n_examples=n_examples, seed=seed, horizon_s=horizon, cases=str(cases_path), database=database,
                   command=python_command(*run_args) if seed is not None else None, properties={})
    I_ref = robot_inertia()
    t0 = time.time()
    if "L1-REDUCED" in properties:
        @cfg
        @given(reduced_cases(I_ref))
        def lemma1(case):
            m = evaluate_lemma1(case, horizon)
            # Lemma 1 margin: max V̇/V (resolved samples) — V̇ ≤ 0 holds iff it is ≤ 0
            target(m["vdot_over_V"], label="max Vdot/V")
            target(m["vdot_ratio"], label="max Vdot/max(1,V)")
            target(math.log10(m["eq22_23"] + 1e-300), label="log10 |Vdot22-Vdot23| rel")
            record("L1-REDUCED", case.to_dict(), m, m["vdot_over_V"])
            assert m["passed"], m["first_violation"]

        summary["properties"]["L1-REDUCED"] = _run(decorate(lemma1))
    if "RANK" in properties:
        model, _ = _controller()

        @cfg
        @given(flight_states(model))
        def rank(state):
            m = evaluate_rank(state)
            target(-m["ratio"], label="-sigma6/sigma1 [A Bbar]")
            target(-m["sv3"], label="-sigma3(Jbar_w_s)")
            record("RANK", _state_json(state), m, -min(m["ratio"] / RANK_RATIO_MIN, m["sv3"] / SV_JW_MIN))
            assert m["passed"], m

        summary["properties"]["RANK"] = _run(decorate(rank))
    for prop, info in summary["properties"].items():
        info["n_tried"] = counts[prop]
        if counts[prop] == 0 and info["status"] == "pass":  # nothing was tried: nothing was shown
            info.update(status="error", error="no example was evaluated")
        w = worst.get(prop)
        info["worst"] = None if w is None else dict(index=w["index"], score=w["score"], measures=w["measures"],
                                                   case=w["case"], command=w["command"])
        info["worst_by_target"] = by_target[prop]
    summary["duration_s"] = time.time() - t0
    statuses = [p["status"] for p in summary["properties"].values()]
    summary["status"] = "error" if "error" in statuses or not statuses else ("fail" if "fail" in statuses else "pass")
    summary["passed"] = summary["status"] == "pass"
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    return summary


def worst_cases(summary: dict) -> list[dict]:
    """The worst case of every target of a :func:`run_explore` summary, as the report's
    worst-case entries (reports.bundle ``WorstCase``: property, target, value, inputs,
    reproduce, trace = None)."""
    out = []
    for prop, info in summary["properties"].items():
        for key, w in info.get("worst_by_target", {}).items():
            req, text, _ = TARGETS[prop][key]
            inputs = dict(w["case"], horizon_s=summary["horizon_s"]) if prop == "L1-REDUCED" else dict(w["case"])
            out.append(dict(property=req, target=text, value=w["value"], inputs=inputs, reproduce=w["command"],
                            trace=None))
    return out


def _run(test) -> dict:
    """Run a hypothesis test; a falsified property (its assertion failed, after shrinking) is
    reported as ``fail``, an exception of the checker itself as ``error`` — never as a failure."""
    try:
        test()
        return dict(falsified=False, status="pass", error=None)
    except AssertionError as e:
        return dict(falsified=True, status="fail", error=f"{type(e).__name__}: {e}"[:2000])
    except Exception as e:  # noqa: BLE001 - the checker crashed: not a finding about the controller
        return dict(falsified=False, status="error", error=f"{type(e).__name__}: {e}"[:2000])


def read_case_line(cases_path, line: int) -> dict:
    """The JSON record on line ``line`` (1-based) of a cases .jsonl file (explore's or falsify's)."""
    with Path(cases_path).open() as f:
        for k, text in enumerate(f, start=1):
            if k == line:
                return json.loads(text)
    raise ValueError(f"{cases_path}: no line {line}")


def replay(cases_path, line: int) -> dict:
    """Re-evaluate the case on line ``line`` (1-based, its ``index``) of a cases.jsonl."""
    rec = read_case_line(cases_path, line)
    if rec["property"] == "L1-REDUCED":
        measures = evaluate_lemma1(ReducedCase.from_dict(rec["case"]), rec["horizon_s"])
    elif rec["property"] == "RANK":
        measures = evaluate_rank(rec["case"])
    else:
        raise ValueError(f"{cases_path}:{line}: unknown property {rec['property']!r}")
    return dict(property=rec["property"], index=rec["index"], measures=measures,
                identical_to_recorded=measures == rec["measures"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m verification.search.explore", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="explore the properties")
    r.add_argument("--examples", type=int, default=100)
    r.add_argument("--out", required=True)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--horizon", type=float, default=2.0)
    r.add_argument("--property", action="append", choices=PROPERTIES)
    r.add_argument("--no-database", action="store_true", help="no example database (the run depends on the seed only)")
    p = sub.add_parser("replay", help="re-evaluate one recorded case")
    p.add_argument("cases")
    p.add_argument("--line", type=int, required=True)
    a = ap.parse_args(argv)
    if a.cmd == "run":
        s = run_explore(a.examples, a.out, a.seed, a.horizon, tuple(a.property or PROPERTIES),
                        database=not a.no_database)
        print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "worst"} | {"worst_command": (v["worst"] or {}).get("command")}
                          for k, v in s["properties"].items()}, indent=1))
        return 1 if any(v["falsified"] for v in s["properties"].values()) else 0
    out = replay(a.cases, a.line)
    print(json.dumps(out, indent=1))
    return 0 if out["measures"]["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
