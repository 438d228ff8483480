"""Property-based exploration (hypothesis).

:func:`run_explore` runs two properties with many examples and hypothesis ``target()`` steering
the search towards the worst cases:

- ``L1-REDUCED``: a reduced-loop case (verification.search.strategies.reduced_cases) simulated over
  ``horizon`` seconds; the property is the L1-REDUCED check of verification.lemma1.checks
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
the report's worst-case entries (reports.bundle_sections ``WorstCase``). Hypothesis' example database lives
in ``<out_dir>/hypothesis-db`` (reused by the next run) unless ``database=False``, which makes a
run depend on its seed only.

Commands are written with this interpreter's absolute path and absolute file paths. Reproduce one
case (bit for bit: the case JSON stores every float exactly)::

    python -m verification.cli explore replay <out_dir>/cases.jsonl --line N   # = jetcub explore replay ...

Split searches (verification.search.split): each property's budget is divided among shards
(default ceil(n / SHARD_EXAMPLES)), independent hypothesis searches seeded with
``split.shard_seed(seed, property, i)``, each with its own example database
(``<out_dir>/hypothesis-db/<property>-<i>``); :func:`run_explore` runs them through ``map_fn``
(in this process by default, an executor's ``mapper`` on a pool or a Dask cluster) and merges
them in order: the cases, their line numbers and the worst cases do not depend on where they ran.

Run: ``jetcub explore [--examples N] [--out DIR] [--seed S] [--horizon H] [--property P]
[--no-database] [--shards K] [--executor local|dask ...]``.
"""

from __future__ import annotations

import json
import math
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from reports.atomic import atomic_write_text
from verification.lemma1.cases import robot_inertia
from verification.lemma1.checks import l1_margins, l1_violations, rounding_floors
from verification.lemma1.model import ReducedCase, simulate

# the bounds of RANK-A-BBAR (σ_6/σ_1 of [A B̄]) and SV-JW (σ_3 of J̄_ω^s): one home, the registry
from verification.requirements.registry import RANK_TOL as RANK_RATIO_MIN
from verification.requirements.registry import SV3_MIN as SV_JW_MIN
from verification.search.split import MapFn, check_shards, serial_map, shard_seed, shard_sizes

if TYPE_CHECKING:
    from controller.laws import FlightController
    from controller.model import RobotModel

PROPERTIES = ("L1-REDUCED", "RANK")
#: examples per shard (per property) when the caller does not choose the split
SHARD_EXAMPLES = 25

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


def python_command(*args: object) -> str:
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
    # checks.rounding_floors); scale-free, so a zero-error case (V ≡ 0 to rounding) is not
    # mistaken for the worst one. -1e9 when no sample is resolved.
    dV, _, _ = rounding_floors(run)
    res = run.V > 1e3 * dV
    rel = float((run.Vdot[res] / run.V[res]).max()) if res.any() else -1e9
    return dict(vdot_over_V=rel, vdot_ratio=m.vdot_ratio, vdot_ratio_t=m.vdot_ratio_t, eq22_23=m.eq22_23, dvdt=m.dvdt,
                n_violations=len(viol), first_violation=viol[0].to_dict() if viol else None,
                passed=not viol)


_CTRL: dict[str, Any] = {}


def _controller() -> tuple[RobotModel, FlightController]:
    """The robot model and a task-based FlightController (created once per process)."""
    if not _CTRL:
        from controller.laws import FlightController
        from controller.model import RobotModel
        from controller.params import ControllerParams
        from verification.robot.urdf import urdf_path

        model = RobotModel(urdf_path())
        _CTRL["model"], _CTRL["ctrl"] = model, FlightController(model, ControllerParams())
    return _CTRL["model"], _CTRL["ctrl"]


def evaluate_rank(state: dict) -> dict:
    """σ_6/σ_1 of [A B̄] (``Diagnostics.sv_A_B``) and σ(J̄_ω^s) (``Diagnostics.sv_Jw``) at a state
    (dict of ``Measurement`` fields), from one step of the task-based FlightController."""
    from controller.signals import Measurement, RefPoint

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
    return python_command("-m", "verification.cli", "explore", "replay", Path(path).resolve(), "--line", line)


@dataclass(frozen=True)
class ExploreShard:
    """One independent search of one property: ``n_examples`` hypothesis examples seeded with
    ``seed`` (``index`` of ``n_shards``), reduced-loop ``horizon`` [s], example ``database``
    directory (None: none)."""

    prop: str
    index: int
    n_shards: int
    seed: int | None
    n_examples: int
    horizon: float = 2.0
    database: str | None = None

    @property
    def group(self) -> str:  # the executor's progress lines name a job "<group> <key>"
        return "explore"

    @property
    def key(self) -> str:
        return f"{self.prop} search {self.index + 1}/{self.n_shards} ({self.n_examples} examples)"


def plan_explore(n_examples: int, seed: int | None = 0, horizon: float = 2.0, properties: Sequence[str] = PROPERTIES,
                 database: str | Path | None = None, shards: int | None = None) -> list[ExploreShard]:
    """The shards of an exploration: for each property, ``n_examples`` split over ``shards``
    searches (default from the budget); ``database``: the directory under which each shard keeps
    its own example database (None: no database)."""
    if not isinstance(n_examples, int) or isinstance(n_examples, bool) or n_examples < 1:
        raise ValueError(f"run_explore: n_examples = {n_examples!r}; expected >= 1")
    unknown = [p for p in properties if p not in PROPERTIES]
    if unknown or not properties:
        raise ValueError(f"--property {', '.join(unknown) or '(none)'}; expected some of {', '.join(PROPERTIES)}")
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"--horizon = {horizon!r}; expected a positive number of seconds")
    k = check_shards(shards, n_examples, SHARD_EXAMPLES)
    out = []
    for prop in properties:
        for i, n in enumerate(shard_sizes(n_examples, k)):
            db = None if database is None else str(Path(database).resolve() / f"{prop}-{i}")
            out.append(ExploreShard(prop, i, k, shard_seed(seed, PROPERTIES.index(prop), i), n, float(horizon), db))
    return out


def explore_shard(shard: ExploreShard) -> dict:
    """Run one shard's search in this process (no files but its example database): ``{"prop",
    "index", "records": [{"case", "measures", "score"}...] in the order tried, "result": {falsified,
    status, error}, "seconds"}``."""
    from hypothesis import HealthCheck, Phase, given, settings, target
    from hypothesis import seed as hseed
    from hypothesis.database import DirectoryBasedExampleDatabase

    from verification.search.strategies import flight_states, process_independent_draws, reduced_cases

    t0 = time.perf_counter()
    db = DirectoryBasedExampleDatabase(shard.database) if shard.database else None
    cfg = settings(max_examples=shard.n_examples, deadline=None, database=db, print_blob=True, derandomize=False,
                   phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink],
                   suppress_health_check=list(HealthCheck))
    records: list[dict] = []

    def decorate(fn: Callable[[], None]) -> Callable[[], None]:
        return hseed(shard.seed)(fn) if shard.seed is not None else fn

    if shard.prop == "L1-REDUCED":
        @cfg
        @given(reduced_cases(robot_inertia()))
        def test(case):
            m = evaluate_lemma1(case, shard.horizon)
            # Lemma 1 margin: max V̇/V (resolved samples) — V̇ ≤ 0 holds iff it is ≤ 0
            target(m["vdot_over_V"], label="max Vdot/V")
            target(m["vdot_ratio"], label="max Vdot/max(1,V)")
            target(math.log10(m["eq22_23"] + 1e-300), label="log10 |Vdot22-Vdot23| rel")
            records.append(dict(case=case.to_dict(), measures=m, score=m["vdot_over_V"]))
            assert m["passed"], m["first_violation"]
    else:
        model, _ = _controller()

        @cfg
        @given(flight_states(model))
        def test(state):
            m = evaluate_rank(state)
            target(-m["ratio"], label="-sigma6/sigma1 [A Bbar]")
            target(-m["sv3"], label="-sigma3(Jbar_w_s)")
            records.append(dict(case=_state_json(state), measures=m,
                                score=-min(m["ratio"] / RANK_RATIO_MIN, m["sv3"] / SV_JW_MIN)))
            assert m["passed"], m

    with process_independent_draws():
        result = _run(decorate(test))
    return dict(prop=shard.prop, index=shard.index, seed=shard.seed, records=records, result=result,
                seconds=time.perf_counter() - t0)


def merge_explore(out_dir: str | Path, plan: list[ExploreShard], results: list[dict], n_examples: int,
                  seed: int | None) -> dict:
    """Merge the shards' results (property by property, shards in order), write ``cases.jsonl`` and
    ``summary.json`` under ``out_dir`` and return the summary."""
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cases_path = out / "cases.jsonl"
    properties = tuple(dict.fromkeys(s.prop for s in plan))
    horizon, database = plan[0].horizon, plan[0].database is not None
    lines: list[str] = []
    summary: dict[str, Any] = dict(n_examples=n_examples, seed=seed, horizon_s=horizon, cases=str(cases_path),
                                   database=database, shards=plan[0].n_shards, command=None, properties={})
    for prop in properties:
        worst: dict[str, Any] | None = None
        by_target: dict[str, dict[str, Any]] = {}
        n = 0
        statuses, errors = [], []
        for shard, res in zip(plan, results):
            if shard.prop != prop:
                continue
            statuses.append(res["result"]["status"])
            if res["result"]["error"]:
                errors.append(res["result"]["error"])
            for r in res["records"]:
                k = len(lines) + 1
                n += 1
                rec = dict(property=prop, index=k, case=r["case"], measures=r["measures"],
                           passed=r["measures"]["passed"], score=r["score"], command=_command(cases_path, k))
                if prop == "L1-REDUCED":
                    rec["horizon_s"] = horizon
                lines.append(json.dumps(rec) + "\n")
                if worst is None or rec["score"] > worst["score"]:
                    worst = rec
                for key, (_, _, sense) in TARGETS[prop].items():
                    v, best = r["measures"][key], by_target.get(key)
                    if not isinstance(v, (int, float)) or not math.isfinite(v):
                        continue
                    if best is None or (v > best["value"] if sense == "max" else v < best["value"]):
                        by_target[key] = dict(index=k, value=v, case=r["case"], command=rec["command"])
        status = "error" if "error" in statuses else ("fail" if "fail" in statuses else "pass")
        info = dict(falsified=status == "fail", status=status, error=errors[0] if errors else None, n_tried=n)
        if n == 0 and status == "pass":  # nothing was tried: nothing was shown
            info.update(status="error", error="no example was evaluated")
        info["worst"] = None if worst is None else dict(index=worst["index"], score=worst["score"],
                                                       measures=worst["measures"], case=worst["case"],
                                                       command=worst["command"])
        info["worst_by_target"] = by_target
        summary["properties"][prop] = info
    atomic_write_text(cases_path, "".join(lines))
    if seed is not None:
        run_args = ["-m", "verification.cli", "explore", "--examples", n_examples, "--out", out, "--seed", seed,
                    "--horizon", repr(horizon), "--shards", plan[0].n_shards]
        run_args += [a for p in properties for a in ("--property", p)]
        if not database:
            run_args.append("--no-database")
        summary["command"] = python_command(*run_args)
    summary["duration_s"] = sum(r.get("seconds", 0.0) for r in results)
    statuses = [p["status"] for p in summary["properties"].values()]
    summary["status"] = "error" if "error" in statuses or not statuses else ("fail" if "fail" in statuses else "pass")
    summary["passed"] = summary["status"] == "pass"
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    return summary


def run_explore(n_examples: int, out_dir: str | Path, seed: int | None = 0, horizon: float = 2.0,
                properties: Sequence[str] = PROPERTIES, database: bool = True, *, map_fn: MapFn | None = None,
                shards: int | None = None) -> dict:
    """Explore ``properties`` with ``n_examples`` hypothesis examples each, split into ``shards``
    searches per property run through ``map_fn`` (default: in this process); write
    ``cases.jsonl`` and ``summary.json`` under ``out_dir`` and return the summary (JSON-able;
    ``duration_s`` is the searches' summed time).

    ``seed`` fixes hypothesis' random choices (None: hypothesis' own randomness); with
    ``database`` each shard's example database under ``out_dir/hypothesis-db`` is replayed first,
    so a second run also revisits the failures and targets of the first; without it a run depends
    on the seed (and the split) only."""
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    plan = plan_explore(n_examples, seed, horizon, tuple(properties),
                        database=out / "hypothesis-db" if database else None, shards=shards)
    results = (map_fn or serial_map)(explore_shard, plan)
    return merge_explore(out, plan, results, n_examples, seed)


def worst_cases(summary: dict) -> list[dict]:
    """The worst case of every target of a :func:`run_explore` summary, as the report's
    worst-case entries (reports.bundle_sections ``WorstCase``: property, target, value, inputs,
    reproduce, trace = None)."""
    out = []
    for prop, info in summary["properties"].items():
        for key, w in info.get("worst_by_target", {}).items():
            req, text, _ = TARGETS[prop][key]
            inputs = dict(w["case"], horizon_s=summary["horizon_s"]) if prop == "L1-REDUCED" else dict(w["case"])
            out.append(dict(property=req, target=text, value=w["value"], inputs=inputs, reproduce=w["command"],
                            trace=None))
    return out


def _run(test: Callable[[], None]) -> dict:
    """Run a hypothesis test; a falsified property (its assertion failed, after shrinking) is
    reported as ``fail``, an exception of the checker itself as ``error`` — never as a failure."""
    try:
        test()
        return dict(falsified=False, status="pass", error=None)
    except AssertionError as e:
        return dict(falsified=True, status="fail", error=f"{type(e).__name__}: {e}"[:2000])
    except Exception as e:  # noqa: BLE001 - the checker crashed: not a finding about the controller
        return dict(falsified=False, status="error", error=f"{type(e).__name__}: {e}"[:2000])


def read_case_line(cases_path: str | Path, line: int) -> dict:
    """The JSON record on line ``line`` (1-based) of a cases .jsonl file (explore's or falsify's)."""
    with Path(cases_path).open() as f:
        for k, text in enumerate(f, start=1):
            if k == line:
                return json.loads(text)
    raise ValueError(f"{cases_path}: no line {line}")


def replay(cases_path: str | Path, line: int) -> dict:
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
