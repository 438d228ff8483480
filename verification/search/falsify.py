"""Closed-loop falsification: search for the initial attitude and gains that
bring the flying robot closest to breaking Lemma 1 and the rank conditions.

One case: hover (``make_reference("hover")``, level attitude R_d; or another scenario that starts
level at the home posture, ``SCENARIOS``) flown for ``horizon``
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
that replays it); the worst case of each target is flown again with every link recorded and saved
as a Trace, ``<out>/falsify_worst_<slug>.npz`` (slug: lemma1, rank, sv3, bounded, rho-<id>; the
file stem is the trace label in the report bundle). :func:`run_falsify` returns the report's
``exploration`` schema (reports.bundle.Exploration). :func:`exploration_bundle` runs the
reduced-loop exploration (verification.search.explore) and this search and writes both as
``<out>/exploration.json``.

Split searches (verification.search.split): the budget ``n`` (closed-loop runs) is divided among
``shards`` independent hypothesis searches (default ceil(n / SHARD_CASES)), shard i seeded with
``split.shard_seed(seed, i)``; they run through ``map_fn`` (in this process by default, an
executor's ``mapper`` on a pool or a Dask cluster) and merge in shard order, so the cases, their
line numbers and the worst cases depend on (n, seed, shards) only, not on where they ran.

Falsification on robustness (``stl``, :class:`verification.search.robustness.StlTarget`): the
targets are then the STL requirements of a spec file (paper.toml or a user's), each case's
measures carry ρ of each (``measures["stl"][id]``: rho, rho_text, status, the clause and the time
attaining it) and hypothesis ``target()`` maximises −ρ: the search drives every selected
requirement towards its violation (ρ < 0). ``engine="psy-taliro"`` runs psy-taliro's dual
annealing over the same inputs and budget instead (when it is installed; see the README for which
finds lower ρ).

Found with 60 cases, seed 0, one search (direct loop, 48 s): Lemma 1 margin 1.2e-13 (at zero
offset: rounding; no increase anywhere else the premises hold, which is in 27 of 60 cases); min
σ_6/σ_1 = 0.0099 (26.6°), min σ_3 = 0.479 (30°); 17 of 60 runs unbounded — the robot tumbles
(overshoot up to 153°) from 26.6°–30° offsets; 6 of 60 runs have an OSQP failure (iteration
limit), one from a 1.8° tilt. A grid over 24 horizontal axes found tumbling from 15° about
(±1, −1, 0)/√2 too. tests/verification/test_closed_loop_properties.py pins both findings.

Commands (``jetcub`` is the one command line; printed into the summaries with absolute paths and
this interpreter as ``python -m verification.cli``)::

    jetcub falsify [--cases N] [--out DIR] [--seed S] [--horizon H] [--fmu F] [--shards K]
                   [--spec FILE.toml [--requirement ID ...] [--scenario hover|task1|chirp]]
                   [--executor local|dask] [--scheduler ADDRESS] [--jobs N] ...
    jetcub falsify replay DIR/falsify_cases.jsonl --line K   # one case, bit for bit
    jetcub falsify bundle --out DIR [--seed S] [--quick]      # exploration + falsification
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reports.atomic import atomic_write_text
from verification.search.explore import RANK_RATIO_MIN, SV_JW_MIN, python_command, read_case_line
from verification.search.robustness import StlTarget, rho_value, stl_measures, target_score
from verification.search.split import MapFn, check_shards, serial_map, shard_seed, shard_sizes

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
#: closed-loop runs per shard when the caller does not choose the split (the budget alone decides it)
SHARD_CASES = 20
#: scenarios a case can fly: those that start level at the home posture (the offset perturbs that start)
SCENARIOS = ("hover", "task1", "chirp")
#: search engines: hypothesis (every target at once) or psy-taliro's dual annealing (one cost: min ρ)
ENGINES = ("hypothesis", "psy-taliro")


# ---------------------------------------------------------------------------------------------
# One case
# ---------------------------------------------------------------------------------------------


_MODEL = {}


def _urdf_and_model():
    if not _MODEL:
        from controller.model import RobotModel
        from verification.robot.urdf import urdf_path

        urdf = urdf_path()
        _MODEL["urdf"], _MODEL["model"] = urdf, RobotModel(urdf)
    return _MODEL["urdf"], _MODEL["model"]


def case_inputs(axis, angle: float, c0: float, c1: float, horizon: float = 2.0, controller_fmu=None,
                reference: str = "hover") -> dict:
    """The JSON-able inputs of one case: offset ``axis`` (unit 3-vector, frame I) and ``angle``
    [rad], gains c0, c1 [1/s], ``horizon`` [s], loop (``direct`` or ``fmu`` with its path), the
    scenario flown (``reference``, one of SCENARIOS).
    I_0 is frozen at t = 0 (``I0_refreeze`` False, Lemma 1's (15) as printed): at hover the desired
    attitude is at rest, so the default re-freeze would redefine I_0 — and V — at every step and
    leave no control period Lemma 1 can be checked on."""
    return dict(axis=[float(a) for a in np.asarray(axis, dtype=float)], angle_rad=float(angle),
                angle_deg=math.degrees(float(angle)), c0=float(c0), c1=float(c1), horizon_s=float(horizon),
                reference=reference, I0_refreeze=False, loop="direct" if controller_fmu is None else "fmu",
                controller_fmu=None if controller_fmu is None else str(Path(controller_fmu).resolve()))


def start_attitude(inputs: dict, I_R_d: np.ndarray) -> np.ndarray:
    """I_R_B(0) = R_off I_R_d, R_off = exp(angle S(axis)) (offset in the inertial frame)."""
    from controller.frames import axis_angle_to_R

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


def evaluate_case(inputs: dict, record_links: bool = True, stl: StlTarget | None = None):
    """(measures, Trace) of one case; with ``stl`` the measures carry ρ of its requirements
    (``measures["stl"]``, :func:`verification.search.robustness.stl_measures`)."""
    trace = run_case(inputs, record_links)
    m = closed_loop_measures(trace)
    if stl is not None:
        m["stl"] = json.loads(json.dumps(stl_measures(stl, trace)))
    return m, trace


# ---------------------------------------------------------------------------------------------
# The search, split into shards
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FalsifyShard:
    """One independent search of a falsification: ``n_cases`` closed-loop runs seeded with ``seed``
    (``index`` of ``n_shards``); the inputs' ranges (``max_offset`` [rad], gains [30, 75]), the
    scenario and horizon [s], the loop (``controller_fmu``), the targets (``stl``: STL requirements,
    None: TARGETS) and the ``engine``."""

    index: int
    n_shards: int
    seed: int | None
    n_cases: int
    horizon: float = 2.0
    controller_fmu: str | None = None
    max_offset: float = MAX_OFFSET
    reference: str = "hover"
    stl: StlTarget | None = None
    engine: str = "hypothesis"

    @property
    def group(self) -> str:  # the executor's progress lines name a job "<group> <key>"
        return "falsify"

    @property
    def key(self) -> str:
        return f"search {self.index + 1}/{self.n_shards} ({self.n_cases} cases)"


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def target_table(stl: StlTarget | None) -> dict:
    """The targets of a falsification: key -> (property, description, sense, slug, hypothesis label);
    TARGETS, or ``rho:<id>`` per STL requirement (minimised)."""
    if stl is None:
        return TARGETS
    name = Path(stl.spec).name
    return {f"rho:{r}": (r, f"closed loop: STL robustness rho of {r} ({name}) (minimised; < 0 violates)", "min",
                         f"rho-{_slug(r)}", f"-rho {r}") for r in stl.requirements}


def measure(m: dict, key: str) -> float | None:
    """The value of target ``key`` in a case's measures (ρ with ±inf; None: not measured)."""
    if key.startswith("rho:"):
        return rho_value(m.get("stl", {}).get(key[4:]))
    return m[key]


def _better(sense: str, value, best) -> bool:
    if value is None:
        return False
    if best is None:
        return True
    return value > best if sense == "max" else value < best


def plan_falsify(n_cases: int, seed: int | None = 0, horizon: float = 2.0, controller_fmu=None,
                 max_offset: float = MAX_OFFSET, *, shards: int | None = None, stl: StlTarget | None = None,
                 reference: str = "hover", engine: str = "hypothesis") -> list[FalsifyShard]:
    """The shards of a falsification of ``n_cases`` closed-loop runs (see the module docstring);
    raises ValueError naming a bad argument."""
    if not isinstance(n_cases, int) or isinstance(n_cases, bool) or n_cases < 1:
        raise ValueError(f"run_falsify: n_examples = {n_cases!r}; expected >= 1")
    if not 0.0 <= max_offset <= math.pi:
        raise ValueError(f"run_falsify: max_offset = {max_offset!r}; expected a value in [0, pi] rad")
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"--horizon = {horizon!r}; expected a positive number of seconds")
    if reference not in SCENARIOS:
        raise ValueError(f"--scenario {reference!r}; expected one of {', '.join(SCENARIOS)} (a level start at the home "
                         "posture)")
    if engine not in ENGINES:
        raise ValueError(f"--engine {engine!r}; expected one of {', '.join(ENGINES)}")
    if engine == "psy-taliro" and stl is None:
        raise ValueError("--engine psy-taliro minimises one cost, the STL robustness: it needs --spec")
    k = check_shards(shards, n_cases, SHARD_CASES)
    fmu = None if controller_fmu is None else str(Path(controller_fmu).resolve())
    return [FalsifyShard(i, k, shard_seed(seed, i), n, float(horizon), fmu, float(max_offset), reference, stl, engine)
            for i, n in enumerate(shard_sizes(n_cases, k))]


def falsify_shard(shard: FalsifyShard) -> dict:
    """Run one shard's search in this process (no files): ``{"index", "records": [{"inputs",
    "measures"}...] in the order flown, "seconds", "engine"}``. The runs record no link poses (the
    worst cases are flown again with them)."""
    t0 = time.perf_counter()
    if shard.engine == "psy-taliro":
        records = _psy_taliro_search(shard)
    else:
        records = _hypothesis_search(shard)
    return dict(index=shard.index, seed=shard.seed, records=records, seconds=time.perf_counter() - t0,
                engine=shard.engine)


def _hypothesis_search(shard: FalsifyShard) -> list[dict]:
    from hypothesis import HealthCheck, Phase, given, settings, target
    from hypothesis import seed as hseed
    from hypothesis import strategies as st

    from verification.search.strategies import gains, process_independent_draws, unit_vectors

    targets = target_table(shard.stl)
    cfg = settings(max_examples=shard.n_cases, deadline=None, database=None, derandomize=False, print_blob=False,
                   phases=[Phase.generate, Phase.target], suppress_health_check=list(HealthCheck))
    records: list[dict] = []

    @cfg
    @given(unit_vectors(), st.floats(0.0, shard.max_offset, allow_nan=False), gains())
    def search(axis, angle, g):
        inputs = case_inputs(axis, angle, g[0], g[1], shard.horizon, shard.controller_fmu, shard.reference)
        m, _ = evaluate_case(inputs, record_links=False, stl=shard.stl)
        for key, (_, _, sense, _, label) in targets.items():
            v = measure(m, key)
            if v is not None:  # None: not measured in this case (no target; counted as unmeasured)
                target(target_score(v) if key.startswith("rho:") else (v if sense == "max" else -v), label=label)
        records.append(dict(inputs=inputs, measures=m))

    with process_independent_draws():
        (hseed(shard.seed)(search) if shard.seed is not None else search)()
    return records


def _psy_taliro_search(shard: FalsifyShard) -> list[dict]:
    """psy-taliro's dual annealing (scipy's, no local search) over (u, v) -> the offset axis
    (cases.unit_vector_from's map), the angle and the gains, minimising min over the requirements
    of ρ (clipped to ±1e12); exactly ``n_cases`` runs."""
    try:
        import staliro
        from staliro.optimizers import DualAnnealing
    except ImportError as exc:
        raise RuntimeError("--engine psy-taliro needs the psy-taliro package (pip install psy-taliro)") from exc
    from verification.lemma1.cases import GAIN_RANGE, unit_vector_from

    records: list[dict] = []

    class Budget(Exception):
        pass

    @staliro.costfunc
    def cost(inputs):
        if len(records) >= shard.n_cases:
            raise Budget
        x = inputs.static
        case = case_inputs(unit_vector_from(x["u"], x["v"]), x["angle"], x["c0"], x["c1"], shard.horizon,
                           shard.controller_fmu, shard.reference)
        m, _ = evaluate_case(case, record_links=False, stl=shard.stl)
        records.append(dict(inputs=case, measures=m))
        rhos = [measure(m, k) for k in target_table(shard.stl)]
        rhos = [r for r in rhos if r is not None]
        return -target_score(min(rhos)) if rhos else 1e12

    options = staliro.TestOptions(static_inputs={"u": (0.0, 1.0), "v": (0.0, 1.0), "angle": (0.0, shard.max_offset),
                                                 "c0": GAIN_RANGE, "c1": GAIN_RANGE},
                                  iterations=shard.n_cases, runs=1, seed=0 if shard.seed is None else shard.seed)
    try:
        staliro.staliro(cost, DualAnnealing(), options)
    except Budget:
        pass
    return records


def run_shard(shard) -> dict:
    """Run one shard of either search (a falsification or an exploration shard): the function the
    executors map."""
    if isinstance(shard, FalsifyShard):
        return falsify_shard(shard)
    from verification.search.explore import explore_shard

    return explore_shard(shard)


def fly_worst(job: tuple) -> tuple:
    """(measures, Trace with every link) of one case: ``job`` = (inputs, StlTarget or None)."""
    inputs, stl = job
    return evaluate_case(inputs, record_links=True, stl=stl)


def _replay_command(cases_path: Path, line: int) -> str:
    return python_command("-m", "verification.cli", "falsify", "replay", cases_path, "--line", line)


def _run_command(plan: list[FalsifyShard], out: Path, seed) -> str:
    s = plan[0]
    args = ["-m", "verification.cli", "falsify", "--cases", sum(x.n_cases for x in plan), "--out", out,
            "--horizon", repr(s.horizon), "--shards", s.n_shards]
    args += ["--seed", seed] if seed is not None else ["--no-seed"]
    if s.max_offset != MAX_OFFSET:
        args += ["--max-offset", repr(math.degrees(s.max_offset))]
    if s.reference != "hover":
        args += ["--scenario", s.reference]
    if s.controller_fmu is not None:
        args += ["--fmu", s.controller_fmu]
    if s.stl is not None:
        args += ["--spec", s.stl.spec] + [a for r in s.stl.requirements for a in ("--requirement", r)]
    if s.engine != "hypothesis":
        args += ["--engine", s.engine]
    return python_command(*args)


def merge_falsify(out_dir, plan: list[FalsifyShard], results: list[dict], seed, *, map_fn: MapFn | None = None,
                  quick: bool = False, t0: float | None = None) -> dict:
    """Merge the shards' results (in shard order; a worst case is replaced only by a strictly worse
    one), write ``falsify_cases.jsonl``, fly the worst cases again with every link (through
    ``map_fn``) and save their Traces, write ``falsify_summary.json``; return the summary."""
    map_fn = map_fn or serial_map
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cases_path = out / "falsify_cases.jsonl"
    stl = plan[0].stl
    targets = target_table(stl)
    records = []
    for shard, res in zip(plan, results):
        for r in res["records"]:
            k = len(records) + 1
            rec = dict(index=k, inputs=r["inputs"], measures=r["measures"], shard=shard.index,
                       command=_replay_command(cases_path, k))
            if stl is not None:
                rec["stl"] = {"spec": stl.spec, "requirements": list(stl.requirements)}
            records.append(rec)
    atomic_write_text(cases_path, "".join(json.dumps(r) + "\n" for r in records))
    worst: dict = {}
    for rec in records:
        for key, (_, _, sense, _, _) in targets.items():
            if _better(sense, measure(rec["measures"], key), worst.get(key, {}).get("value")):
                worst[key] = dict(value=measure(rec["measures"], key), rec=rec)
    for old in out.glob("falsify_worst_*.npz"):
        old.unlink()
    lines = sorted({w["rec"]["index"] for w in worst.values()})
    flown = dict(zip(lines, map_fn(fly_worst, [(records[i - 1]["inputs"], stl) for i in lines])))
    worst_cases, identical = [], {}
    for key, (prop, text, _, slug, _) in targets.items():
        w = worst.get(key)
        if w is None:
            continue
        rec, label = w["rec"], f"falsify_worst_{slug}"
        measures, trace = flown[rec["index"]]
        identical[label] = measures == rec["measures"]
        trace.meta["falsify_target"] = key
        trace.save(out / f"{label}.npz")
        value = w["value"] if w["value"] is None or math.isfinite(w["value"]) else None
        worst_cases.append(dict(property=prop, target=text, value=value, inputs=rec["inputs"],
                                reproduce=rec["command"], trace=label))
    engine = plan[0].engine
    profile = (f"falsify{'-quick' if quick else ''} ({engine}, {len(records)} cases in {len(plan)} search(es), "
               + ("no example database, generate+target)" if engine == "hypothesis" else "dual annealing)"))
    summary = dict(examples_run=len(records), profile=profile, seed=seed, command=_run_command(plan, out, seed),
                   observations=str(cases_path), worst_cases=worst_cases)
    ms = [r["measures"] for r in records]
    stats = dict(duration_s=None if t0 is None else time.time() - t0, horizon_s=plan[0].horizon,
                 max_offset_deg=math.degrees(plan[0].max_offset), scenario=plan[0].reference,
                 loop="direct" if plan[0].controller_fmu is None else "fmu", engine=engine,
                 shards=[dict(index=s.index, seed=s.seed, cases=s.n_cases, seconds=r.get("seconds"))
                         for s, r in zip(plan, results)],
                 violations={k: sum(m[k] is False for m in ms) for k in ("bounded", "qp_ok", "lemma1_ok", "rank_ok",
                                                                           "sv_ok")},
                 unmeasured={k: sum(m[k] is None for m in ms) for k in ("lemma1_ok",)},
                 cases_with_holding_steps=sum(m["n_hold"] > 0 for m in ms),
                 trace_files={wc["trace"]: f"{wc['trace']}.npz" for wc in worst_cases},
                 worst_replayed_identically=identical)
    if stl is not None:
        stats["stl"] = dict(stl.describe(),
                            by_requirement={r: requirement_summary(records, r) for r in stl.requirements})
    atomic_write_text(out / "falsify_summary.json", json.dumps(dict(summary, details=stats), indent=1))
    return summary


def requirement_summary(records: list[dict], req: str) -> dict:
    """Over the cases: how many violate / pass / could not measure STL requirement ``req``, and the
    lowest ρ (its case and the clause attaining it)."""
    ms = [(r["index"], r["measures"]["stl"][req]) for r in records]
    rated = [(rho_value(m), i, m) for i, m in ms if rho_value(m) is not None]
    out = dict(cases=len(ms), violated=sum(m["status"] == "fail" for _, m in ms),
               passed=sum(m["status"] == "pass" for _, m in ms),
               not_measured=sum(m["status"] == "error" for _, m in ms))
    if rated:
        _, i, m = min(rated, key=lambda x: (x[0], x[1]))
        out.update(min_rho=m["rho"], min_rho_text=m["rho_text"], min_rho_case=i, min_rho_spec=m["spec"],
                   min_rho_t=m["t_worst"], min_rho_component=m["component"])
    else:
        errs = [m["reason"] for _, m in ms if m.get("reason")]
        out.update(min_rho=None, min_rho_text="not measured", reason=errs[0] if errs else "no case")
    return out


def run_falsify(n_examples: int, out_dir, seed: int | None = 0, horizon: float = 2.0, controller_fmu=None,
                quick: bool = False, max_offset: float = MAX_OFFSET, *, map_fn: MapFn | None = None,
                shards: int | None = None, stl: StlTarget | None = None, reference: str = "hover",
                engine: str = "hypothesis") -> dict:
    """Search ``n_examples`` closed-loop runs (offset axis, angle ≤ ``max_offset`` [rad], c0, c1) in
    ``shards`` independent searches run through ``map_fn`` (default: one after the other in this
    process), with ``target()`` on each target (TARGETS, or ρ of ``stl``'s requirements); write
    ``falsify_cases.jsonl``, the worst cases' Traces and ``falsify_summary.json`` (with counts)
    under ``out_dir``; return the exploration summary (reports.bundle ``Exploration`` form).
    ``seed`` (None: hypothesis' own randomness) fixes the search: no example database is used, so
    a rerun with the same seed and shards gives the same cases on any executor. ``quick`` only
    names the profile (the budget is ``n_examples``)."""
    t0 = time.time()
    plan = plan_falsify(n_examples, seed, horizon, controller_fmu, max_offset, shards=shards, stl=stl,
                        reference=reference, engine=engine)
    results = (map_fn or serial_map)(run_shard, plan)
    return merge_falsify(out_dir, plan, results, seed, map_fn=map_fn, quick=quick, t0=t0)


def replay(cases_path, line: int, record_links: bool = True) -> dict:
    """Re-run the case on line ``line`` (1-based, its ``index``) of a falsify_cases.jsonl (with the
    STL requirements it was measured on: the spec file named in the record)."""
    rec = read_case_line(cases_path, line)
    stl = None
    if rec.get("stl"):
        stl = StlTarget.from_file(rec["stl"]["spec"], rec["stl"]["requirements"])
    measures, _ = evaluate_case(rec["inputs"], record_links, stl=stl)
    return dict(index=rec["index"], inputs=rec["inputs"], measures=measures,
                identical_to_recorded=measures == rec["measures"])


# ---------------------------------------------------------------------------------------------
# Both explorations, one summary
# ---------------------------------------------------------------------------------------------


def exploration_bundle(out_dir, quick: bool, seed: int | None = 0, *, jobs: int | None = None,
                       n_explore: int | None = None, n_falsify: int | None = None, controller_fmu=None,
                       map_fn: MapFn | None = None, shards: int | None = None) -> dict:
    """The reduced-loop exploration (verification.search.explore: L1-REDUCED and the rank conditions at
    random states, in ``out_dir/explore``) and the closed-loop falsification (:func:`run_falsify`,
    files in ``out_dir``), their worst cases merged into one reports.bundle ``Exploration`` dict,
    written atomically to ``out_dir/exploration.json`` and returned.

    Budgets: QUICK_BUDGET when ``quick``, FULL_BUDGET otherwise; ``n_explore`` (per property) and
    ``n_falsify`` override them. Every shard of both searches goes to ``map_fn`` in one call, so
    they run side by side on an executor (default: in this process); ``shards`` fixes the
    falsification's split (default from its budget); ``jobs`` is ignored (the executor decides).
    No example database: the same seed gives the same cases. The worst cases' ``trace`` labels
    name ``out_dir/<label>.npz`` (see :func:`exploration_traces`). ``observations`` is a path
    relative to ``out_dir`` (where exploration.json and the report's results.json live) of a
    JSONL joining both case files (each line with its ``source``)."""
    from verification.search.explore import merge_explore, plan_explore

    t0 = time.time()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    ne, nf = QUICK_BUDGET if quick else FULL_BUDGET
    ne, nf = n_explore or ne, n_falsify or nf
    explore_dir = out / "explore"
    ex_plan = plan_explore(ne, seed, database=None)
    fal_plan = plan_falsify(nf, seed, controller_fmu=controller_fmu, shards=shards)
    results = (map_fn or serial_map)(run_shard, ex_plan + fal_plan)
    ex = merge_explore(explore_dir, ex_plan, results[:len(ex_plan)], ne, seed)
    fal = merge_falsify(out, fal_plan, results[len(ex_plan):], seed, map_fn=map_fn, quick=quick, t0=t0)
    from verification.search.explore import worst_cases as explore_worst

    ex_worst = explore_worst(ex)
    obs = out / "exploration_cases.jsonl"
    text = []
    for source, path in (("explore", Path(ex["cases"])), ("falsify", Path(fal["observations"]))):
        for line in path.read_text().splitlines():
            text.append(json.dumps(dict(json.loads(line), source=source)))
    atomic_write_text(obs, "\n".join(text) + "\n")
    args = ["-m", "verification.cli", "falsify", "bundle", "--out", out]
    args += ["--seed", seed] if seed is not None else ["--no-seed"]
    if quick:
        args.append("--quick")
    if n_explore:
        args += ["--n-explore", n_explore]
    if n_falsify:
        args += ["--n-falsify", n_falsify]
    if shards:
        args += ["--shards", shards]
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
