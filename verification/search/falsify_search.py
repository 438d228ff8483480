"""The search of one shard of a closed-loop falsification (verification.search.falsify):
:class:`FalsifyShard`, the targets (:func:`target_table`, :func:`measure`) and the engines
(hypothesis, psy-taliro) that fly its cases (verification.search.falsify_case).

Falsification on robustness (``stl``, :class:`verification.search.robustness.StlTarget`): the
targets are then the STL requirements of a spec file (paper.toml or a user's), each case's
measures carry ρ of each (``measures["stl"][id]``: rho, rho_text, status, the clause and the time
attaining it) and hypothesis ``target()`` maximises −ρ: the search drives every selected
requirement towards its violation (ρ < 0). ``engine="psy-taliro"`` runs psy-taliro's dual
annealing over the same inputs and budget instead (when it is installed; see the README for which
finds lower ρ).
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path

from verification.search.falsify_case import MAX_OFFSET, TARGETS, case_inputs, evaluate_case
from verification.search.robustness import StlTarget, rho_value, target_score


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
        import staliro  # type: ignore[import-not-found]  # optional (psy-taliro), no stubs
        from staliro.optimizers import DualAnnealing  # type: ignore[import-not-found]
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
