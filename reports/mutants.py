"""The kill matrix of ``jetcub mutants`` as a results-bundle section (``results.json`` key
``mutants``): its typed record, parsing with errors that name the field, and its JSON form.

    "mutants": {"suite": "jetcub verify --quick",
                "score": 0.95, "score_without_baseline": 0.8,     # killed / total (null: no mutant)
                "requirements": ["FMU-VALID", ...],               # the columns: passing on the unmodified code
                "kills_nothing": ["SV-JW", ...],
                "wall_s": 1234.5,                                 # the whole campaign [s]
                "rows": [{"name": str, "group": str, "file": str, "models": str,
                          "killed": bool, "run": "ran" | "timeout" | "crashed" | "setup-failed",
                          "wall_s": number | null,
                          "statuses": {requirement id: "pass" | "fail" | "error" | ...},
                          "killed_by": [{"id": str, "status": "fail" | "error", "measured": str}, ...]}, ...]}

A row's ``statuses`` has one entry per column; ``killed`` is true exactly when some column's
status is fail or error (the kill criterion of verification.pipeline.mutants.runner).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .validation import _Checker

RUNS = ("ran", "timeout", "crashed", "setup-failed")
KEYS = {"suite", "score", "score_without_baseline", "requirements", "kills_nothing", "wall_s", "rows"}
ROW_KEYS = {"name", "group", "file", "models", "killed", "run", "wall_s", "statuses", "killed_by"}


@dataclass(frozen=True)
class Kill:
    """A requirement that killed a mutant: its id, the mutant's status (fail / error) and measured text."""

    id: str
    status: str
    measured: str


@dataclass(frozen=True)
class MutantRow:
    """One mutant: what it changes and models, whether the suite killed it, how the run went, its
    wall time [s], the status of every column requirement on it, and the requirements that killed it."""

    name: str
    group: str
    file: str
    models: str
    killed: bool
    run: str
    wall_s: float | None
    statuses: Mapping[str, str]
    killed_by: tuple[Kill, ...]


@dataclass(frozen=True)
class KillMatrix:
    """The mutants × requirements matrix and the mutation score (killed / total)."""

    suite: str
    score: float | None
    score_without_baseline: float | None
    requirements: tuple[str, ...]
    kills_nothing: tuple[str, ...]
    rows: tuple[MutantRow, ...]
    wall_s: float | None = None


def _kills(c: _Checker, kb_raw: Any, rp: str, cols: list[str] | tuple[str, ...],
           st: Mapping[str, Any]) -> list[Kill]:
    """A row's ``killed_by``: each id one of the columns, with the row's status of it."""
    kills: list[Kill] = []
    if not isinstance(kb_raw, (list, tuple)):
        c.bad(f"{rp}.killed_by", kb_raw, "a list of {id, status, measured}")
        kb_raw = []
    for j, k in enumerate(kb_raw):
        kp = f"{rp}.killed_by[{j}]"
        k = c.obj(k, kp)
        if k is None:
            continue
        kid = c.string(c.key(k, "id", kp), f"{kp}.id", nonempty=True)
        kst = c.key(k, "status", kp)
        if kst not in ("fail", "error"):
            c.bad(f"{kp}.status", kst, "'fail' or 'error' (what kills a mutant)")
        meas = c.string(k.get("measured", ""), f"{kp}.measured", allow_none=True) or ""
        if kid is not None and kid not in cols:
            c.bad(f"{kp}.id", kid, "one of the column requirements")
        elif kid is not None and st.get(kid) != kst:
            c.bad(f"{kp}.status", kst, f"the row's status of {kid} ({st.get(kid)!r})")
        kills.append(Kill(kid or "", kst if kst in ("fail", "error") else "error", meas))
    return kills


def _row(c: _Checker, r: Any, rp: str, cols: list[str] | tuple[str, ...], names: set[str | None]) -> MutantRow | None:
    """One entry of ``rows`` (``names``: the names of the rows before it, for duplicates)."""
    r = c.obj(r, rp)
    if r is None:
        return None
    m0 = len(c.problems)
    c.unknown_keys(r, ROW_KEYS, rp)
    name = c.string(c.key(r, "name", rp), f"{rp}.name", nonempty=True)
    if name in names:
        c.bad(f"{rp}.name", name, "a name used by no other row")
    names.add(name)
    group = c.string(r.get("group", ""), f"{rp}.group")
    file = c.string(r.get("file", ""), f"{rp}.file")
    models = c.string(r.get("models", ""), f"{rp}.models")
    killed = c.key(r, "killed", rp)
    if not isinstance(killed, bool):
        c.bad(f"{rp}.killed", killed, "true or false")
    run = c.key(r, "run", rp)
    if run not in RUNS:
        c.bad(f"{rp}.run", run, f"one of {RUNS}")
    rw = c.number(r.get("wall_s"), f"{rp}.wall_s", allow_none=True, minimum=0.0)
    st = c.obj(c.key(r, "statuses", rp), f"{rp}.statuses") or {}
    if set(st) != set(cols):
        c.bad(f"{rp}.statuses", sorted(st), f"one status per column requirement ({len(cols)})")
    if not all(isinstance(v, str) for v in st.values()):
        c.bad(f"{rp}.statuses", st, "status strings")
    kills = _kills(c, c.key(r, "killed_by", rp), rp, cols, st)
    if isinstance(killed, bool) and killed != bool(kills):
        c.bad(f"{rp}.killed", killed, f"{bool(kills)} (killed exactly when killed_by is not empty)")
    killing = sorted(k for k, v in st.items() if v in ("fail", "error"))
    if sorted(k.id for k in kills) != killing:
        c.bad(f"{rp}.killed_by", [k.id for k in kills], f"the columns whose status is fail or error ({killing})")
    if len(c.problems) != m0:
        return None
    assert name is not None  # no problem: the name was read
    return MutantRow(name, group or "", file or "", models or "", killed, run, rw, dict(st), tuple(kills))


def parse_mutants(d: Any, c: _Checker, path: str = "results.mutants") -> KillMatrix | None:
    """The ``mutants`` section (module docstring); problems go to ``c``; None if any."""
    d = c.obj(d, path)
    if d is None:
        return None
    n0 = len(c.problems)
    c.unknown_keys(d, KEYS, path)
    suite = c.string(c.key(d, "suite", path), f"{path}.suite", nonempty=True)
    score = c.number(d.get("score"), f"{path}.score", allow_none=True, minimum=0.0)
    score_nb = c.number(d.get("score_without_baseline"), f"{path}.score_without_baseline", allow_none=True,
                        minimum=0.0)
    for name, s in (("score", score), ("score_without_baseline", score_nb)):
        if s is not None and s > 1.0:
            c.bad(f"{path}.{name}", s, "a share in [0, 1]")
    wall = c.number(d.get("wall_s"), f"{path}.wall_s", allow_none=True, minimum=0.0)
    cols = c.key(d, "requirements", path)
    if not isinstance(cols, (list, tuple)) or not all(isinstance(x, str) and x for x in cols):
        c.bad(f"{path}.requirements", cols, "a list of requirement ids")
        cols = []
    if len(set(cols)) != len(cols):
        c.bad(f"{path}.requirements", cols, "distinct requirement ids")
    nothing = d.get("kills_nothing", [])
    if not isinstance(nothing, (list, tuple)) or not all(isinstance(x, str) and x in cols for x in nothing):
        c.bad(f"{path}.kills_nothing", nothing, "a list of ids from requirements")
        nothing = []
    rows_raw = c.key(d, "rows", path)
    rows: list[MutantRow] = []
    if not isinstance(rows_raw, (list, tuple)):
        c.bad(f"{path}.rows", rows_raw, "a list of mutant rows")
        rows_raw = []
    names: set[str | None] = set()
    for i, r in enumerate(rows_raw):
        row = _row(c, r, f"{path}.rows[{i}]", cols, names)
        if row is not None:
            rows.append(row)
    if rows and len(rows) == len(rows_raw) and score is not None:
        want = sum(r.killed for r in rows) / len(rows)
        if abs(score - want) > 1e-12:
            c.bad(f"{path}.score", score, f"{want:.6g} (killed rows / rows)")
    if len(c.problems) != n0:
        return None
    assert suite is not None  # no problem: the suite was read
    return KillMatrix(suite, score, score_nb, tuple(cols), tuple(nothing), tuple(rows), wall)


def mutants_to_dict(k: KillMatrix) -> dict:
    """The JSON form of ``k`` (what :func:`parse_mutants` reads)."""
    return {"suite": k.suite, "score": k.score, "score_without_baseline": k.score_without_baseline,
            "requirements": list(k.requirements), "kills_nothing": list(k.kills_nothing), "wall_s": k.wall_s,
            "rows": [{"name": r.name, "group": r.group, "file": r.file, "models": r.models, "killed": r.killed,
                      "run": r.run, "wall_s": r.wall_s, "statuses": dict(r.statuses),
                      "killed_by": [{"id": x.id, "status": x.status, "measured": x.measured} for x in r.killed_by]}
                     for r in k.rows]}


def mutants_problems(d: Any) -> list[str]:
    """Every problem of a ``mutants`` section (empty: valid)."""
    c = _Checker()
    parse_mutants(d, c)
    return c.problems
