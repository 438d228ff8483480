"""The results bundle (``results.json``) the report renders besides the verdicts: its typed records,
parsing with errors that name the field, the value and what was expected (every problem at once:
:class:`~reports.validation.SchemaError`), and writing.

``results.json`` (the bundle; :class:`ReportBundle`), every key but ``schema`` optional::

    {"schema": "jetcub-results/1",
     "verdicts": "verdicts.json",                      # path, relative to results.json
     "traces": {label: "task1.npz", ...},              # Trace.save files, one per simulated run
     "mcap":   {label: "task1.mcap", ...},             # linked from the report, not read
     "fig2": {"runs": {controller: [{"label": str, "gains": {"c0": 40.0, ...},
                                      "t": [s], "frequency_hz": [Hz], "rot_error_norm": [rad]}, ...]},
              "note": str},
     "stable_range": {"task_based": {"c0": [...], "c1": [...],
                                     "stable": [[bool]  (len(c0) rows × len(c1) columns)],
                                     "margin": [[number | null]] (same shape, optional),
                                     "margin_label": str},
                      "momentum_based": {"c2": [...], "stable": [bool], "margin": [number | null],
                                         "margin_label": str},
                      "paper": {"c0": [lo, hi], "c1": [lo, hi], "c2": [lo, hi]}},   # default: Sec. IV B
     "exploration": {"examples_run": int, "profile": str, "seed": int | null, "command": str,
                     "observations": path,
                     "worst_cases": [{"property": str, "target": str, "value": number,
                                      "inputs": {name: JSON}, "reproduce": str,
                                      "trace": label | null}, ...]},
     "fmu_validation": {fmu: {"path": str, "sha256": str | null, "problems": [str, ...]}, ...},
     "mutants": {...},                                 # jetcub mutants' kill matrix: reports/mutants.py
     "margins": {...}}                                 # robustness margins: reports/margins_bundle.py

Units: ``fig2.*.t`` [s], ``frequency_hz`` [Hz] (the chirp's instantaneous frequency f0 + k t),
``rot_error_norm`` [rad] (the norm of the roll/pitch/yaw error, paper Fig. 2); gains in the
paper's units. In memory, a bundle's traces may be :class:`~reports.trace.Trace` objects (the
CLI has them) or paths; :func:`write_results` saves in-memory traces next to results.json.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_write_text
from .margins_bundle import Margins, margins_to_dict, parse_margins
from .mutants import KillMatrix, mutants_to_dict, parse_mutants
from .paper import STABLE_RANGES
from .trace import Trace
from .validation import SchemaError, _all_set, _Checker, _json_able, _read_json, _show  # noqa: F401
from .verdicts import Verdicts, _parse_verdicts

SCHEMA_ID = "jetcub-results/1"


@dataclass(frozen=True)
class Fig2Run:
    """One chirp experiment (paper Fig. 2): sample times ``t`` [s], the chirp's instantaneous
    frequency ``frequency_hz`` [Hz] and the rotation-error norm ``rot_error_norm`` [rad] at each
    sample; ``gains`` the controller gains drawn for this run (c0, c1 or c2)."""

    label: str
    t: np.ndarray
    frequency_hz: np.ndarray
    rot_error_norm: np.ndarray
    gains: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Fig2Data:
    """Runs per controller (``task-based``, ``momentum-based``); within a controller every run
    has the same sample times, so mean and variance are taken sample by sample."""

    runs: Mapping[str, tuple[Fig2Run, ...]]
    note: str = ""
    #: the error of holding R_d(0) while the chirp moves R_d(t): (t [s], rotation-error norm [rad])
    hold: tuple[np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True)
class StableGrid2D:
    """Task-based STABLE-RANGE scan: ``stable[i, j]`` for gains (c0[i], c1[j]); ``margin`` the
    same shape (NaN where not given), described by ``margin_label`` (name and unit)."""

    c0: np.ndarray
    c1: np.ndarray
    stable: np.ndarray
    margin: np.ndarray | None = None
    margin_label: str = ""


@dataclass(frozen=True)
class StableGrid1D:
    """Momentum-based STABLE-RANGE scan: ``stable[i]`` for c2[i]; ``margin`` as in StableGrid2D."""

    c2: np.ndarray
    stable: np.ndarray
    margin: np.ndarray | None = None
    margin_label: str = ""


@dataclass(frozen=True)
class StableRange:
    """Both scans (either may be None) and the paper's ranges ``paper`` {gain: (lo, hi)}."""

    task_based: StableGrid2D | None
    momentum_based: StableGrid1D | None
    paper: Mapping[str, tuple[float, float]] = field(default_factory=lambda: dict(STABLE_RANGES))


@dataclass(frozen=True)
class WorstCase:
    """The worst example found for one property: its ``target`` (what was minimised or
    maximised), the ``value`` reached, the drawn ``inputs``, the shell command that reproduces it
    and optionally the label of its trace in the bundle."""

    property: str
    target: str
    value: float
    inputs: Mapping[str, Any]
    reproduce: str
    trace: str | None = None


@dataclass(frozen=True)
class Exploration:
    """The property-based exploration (``jetcub explore``): examples run, hypothesis profile,
    seed, the command that ran it, the observations file, and the worst cases."""

    examples_run: int
    worst_cases: tuple[WorstCase, ...]
    profile: str = ""
    seed: int | None = None
    command: str = ""
    observations: str = ""


@dataclass(frozen=True)
class FmuCheck:
    """Validation of one FMU: its path, sha256 (hex, or None) and the problems found (empty: valid)."""

    name: str
    path: str
    sha256: str | None
    problems: tuple[str, ...]


@dataclass
class ReportBundle:
    """Everything :func:`reports.html.render_report` shows. ``traces`` maps a run label (the
    scenario, e.g. ``task1``) to a Trace or to the path of its ``.npz``; ``base_dir`` is the folder
    that relative paths in the bundle are relative to (where results.json lives)."""

    verdicts: Verdicts
    traces: dict[str, Trace | Path] = field(default_factory=dict)
    mcap: dict[str, str] = field(default_factory=dict)
    fig2: Fig2Data | None = None
    stable_range: StableRange | None = None
    exploration: Exploration | None = None
    fmu_validation: tuple[FmuCheck, ...] | None = None
    base_dir: Path | None = None
    mutants: KillMatrix | None = None
    margins: Margins | None = None

    def trace(self, label: str) -> Trace:
        """The Trace of run ``label``, loaded from its .npz on first use (then kept); checked with
        :func:`trace_problems` once (SchemaError naming the row otherwise)."""
        tr = self.traces[label]
        where = f"traces[{label!r}]"
        if not isinstance(tr, Trace):
            path = Path(tr)
            if not path.is_absolute() and self.base_dir is not None:
                path = self.base_dir / path
            if not path.is_file():
                raise FileNotFoundError(f"{where}: trace file {str(path)!r} does not exist")
            tr = Trace.load(path)
            where = f"trace {str(path)!r}"
        if id(tr) not in self._checked:
            problems = trace_problems(tr, f"traces[{label!r}]")
            if problems:
                raise SchemaError(where, problems)
            self._checked.add(id(tr))
        self.traces[label] = tr
        return tr

    def __post_init__(self):
        self._checked: set[int] = set()


# --------------------------------------------------------------------------------------------
# bundle sections
# --------------------------------------------------------------------------------------------

def _parse_fig2(d: Any, c: _Checker, path: str) -> Fig2Data | None:
    d = c.obj(d, path)
    if d is None:
        return None
    c.unknown_keys(d, {"runs", "note", "hold"}, path)
    note = c.string(d.get("note", ""), f"{path}.note") or ""
    hold = None
    if d.get("hold") is not None:
        h = c.obj(d["hold"], f"{path}.hold")
        if h is not None:
            ht = c.array(c.key(h, "t", f"{path}.hold"), f"{path}.hold.t", 1)
            he = c.array(c.key(h, "error", f"{path}.hold"), f"{path}.hold.error", 1)
            if ht is not None and he is not None and ht.shape == he.shape:
                hold = (ht, he)
            elif ht is not None and he is not None:
                c.bad(f"{path}.hold.error", he, f"{ht.size} values (one per sample of hold.t)")
    runs_raw = c.obj(c.key(d, "runs", path), f"{path}.runs") if "runs" in d else None
    if runs_raw is None:
        return None
    if not runs_raw:
        c.bad(f"{path}.runs", runs_raw, "at least one controller with runs")
    out: dict[str, tuple[Fig2Run, ...]] = {}
    for ctrl, runs in runs_raw.items():
        cp = f"{path}.runs[{ctrl!r}]"
        if not isinstance(runs, (list, tuple)) or not runs:
            c.bad(cp, runs, "a non-empty list of runs")
            continue
        parsed: list[Fig2Run] = []
        for i, r in enumerate(runs):
            rp = f"{cp}[{i}]"
            r = c.obj(r, rp)
            if r is None:
                continue
            c.unknown_keys(r, {"label", "gains", "t", "frequency_hz", "rot_error_norm"}, rp)
            label = c.string(r.get("label", f"run {i}"), f"{rp}.label")
            gains_raw = r.get("gains", {})
            gains: dict[str, float] = {}
            if not isinstance(gains_raw, Mapping):
                c.bad(f"{rp}.gains", gains_raw, "an object {gain: number}")
            else:
                for g, v in gains_raw.items():
                    x = c.number(v, f"{rp}.gains[{g!r}]")
                    if x is not None:
                        gains[str(g)] = x
            t = c.increasing(c.array(c.key(r, "t", rp), f"{rp}.t", 1), f"{rp}.t", 2)
            f = c.array(c.key(r, "frequency_hz", rp), f"{rp}.frequency_hz", 1)
            e = c.array(c.key(r, "rot_error_norm", rp), f"{rp}.rot_error_norm", 1)
            if e is not None and np.any(e < 0):
                c.bad(f"{rp}.rot_error_norm", float(e.min()), "norms >= 0")
                e = None
            if t is not None and f is not None and f.shape != t.shape:
                c.bad(f"{rp}.frequency_hz", f, f"{t.size} values (one per sample of t)")
                f = None
            if t is not None and e is not None and e.shape != t.shape:
                c.bad(f"{rp}.rot_error_norm", e, f"{t.size} values (one per sample of t)")
                e = None
            if _all_set(label, t, f, e):
                parsed.append(Fig2Run(label, t, f, e, gains))
        if len(parsed) == len(runs):
            t0 = parsed[0].t
            for i, r in enumerate(parsed[1:], start=1):
                if r.t.shape != t0.shape or not np.allclose(r.t, t0, rtol=0, atol=1e-9):
                    c.bad(f"{cp}[{i}].t", r.t, f"the sample times of {cp}[0].t ({t0.size} samples "
                          f"from {t0[0]:g} s to {t0[-1]:g} s): mean and variance are taken per sample")
            out[str(ctrl)] = tuple(parsed)
    if len(out) != len(runs_raw):
        return None
    return Fig2Data(out, note, hold)


def _parse_range(v: Any, c: _Checker, path: str) -> tuple[float, float] | None:
    a = c.array(v, path, 1)
    if a is None:
        return None
    if a.size != 2 or not a[0] < a[1]:
        c.bad(path, v, "[low, high] with low < high")
        return None
    return float(a[0]), float(a[1])


def _parse_stable_range(d: Any, c: _Checker, path: str) -> StableRange | None:
    d = c.obj(d, path)
    if d is None:
        return None
    c.unknown_keys(d, {"task_based", "momentum_based", "paper"}, path)
    n0 = len(c.problems)
    paper = dict(STABLE_RANGES)
    if "paper" in d:
        pr = c.obj(d["paper"], f"{path}.paper")
        for g, v in (pr or {}).items():
            if g not in ("c0", "c1", "c2"):
                c.problems.append(f"{path}.paper.{g}: unknown gain (expected c0, c1 or c2)")
                continue
            r = _parse_range(v, c, f"{path}.paper.{g}")
            if r is not None:
                paper[g] = r
    tb = mb = None
    if d.get("task_based") is not None:
        tp = f"{path}.task_based"
        t = c.obj(d["task_based"], tp)
        if t is not None:
            c.unknown_keys(t, {"c0", "c1", "stable", "margin", "margin_label"}, tp)
            c0 = c.increasing(c.array(c.key(t, "c0", tp), f"{tp}.c0", 1), f"{tp}.c0")
            c1 = c.increasing(c.array(c.key(t, "c1", tp), f"{tp}.c1", 1), f"{tp}.c1")
            st = c.array(c.key(t, "stable", tp), f"{tp}.stable", 2, kind="bool")
            mg = c.array(t["margin"], f"{tp}.margin", 2, allow_nan=True) if t.get("margin") is not None else None
            label = c.string(t.get("margin_label", ""), f"{tp}.margin_label")
            if c0 is not None and c1 is not None:
                shape = (c0.size, c1.size)
                for name, a in (("stable", st), ("margin", mg)):
                    if a is not None and a.shape != shape:
                        c.bad(f"{tp}.{name}", a, f"shape {shape} (len(c0) rows x len(c1) columns)")
            if len(c.problems) == n0:
                tb = StableGrid2D(c0, c1, st, mg, label or "")
    if d.get("momentum_based") is not None:
        mp = f"{path}.momentum_based"
        m = c.obj(d["momentum_based"], mp)
        if m is not None:
            c.unknown_keys(m, {"c2", "stable", "margin", "margin_label"}, mp)
            c2 = c.increasing(c.array(c.key(m, "c2", mp), f"{mp}.c2", 1), f"{mp}.c2")
            st = c.array(c.key(m, "stable", mp), f"{mp}.stable", 1, kind="bool")
            mg = c.array(m["margin"], f"{mp}.margin", 1, allow_nan=True) if m.get("margin") is not None else None
            label = c.string(m.get("margin_label", ""), f"{mp}.margin_label")
            if c2 is not None:
                for name, a in (("stable", st), ("margin", mg)):
                    if a is not None and a.shape != c2.shape:
                        c.bad(f"{mp}.{name}", a, f"{c2.size} values (one per c2)")
            if len(c.problems) == n0:
                mb = StableGrid1D(c2, st, mg, label or "")
    if "task_based" not in d and "momentum_based" not in d:
        c.problems.append(f"{path}: expected task_based and/or momentum_based, got neither")
    if len(c.problems) != n0:
        return None
    return StableRange(tb, mb, paper)


def _parse_exploration(d: Any, c: _Checker, path: str) -> Exploration | None:
    d = c.obj(d, path)
    if d is None:
        return None
    c.unknown_keys(d, {"examples_run", "worst_cases", "profile", "seed", "command", "observations"}, path)
    n0 = len(c.problems)
    n = c.integer(c.key(d, "examples_run", path), f"{path}.examples_run", minimum=0)
    profile = c.string(d.get("profile", ""), f"{path}.profile")
    seed = c.integer(d.get("seed"), f"{path}.seed", allow_none=True)
    command = c.string(d.get("command", ""), f"{path}.command")
    obs = c.string(d.get("observations", ""), f"{path}.observations")
    wc_raw = d.get("worst_cases", [])
    cases: list[WorstCase] = []
    if not isinstance(wc_raw, (list, tuple)):
        c.bad(f"{path}.worst_cases", wc_raw, "a list of worst-case objects")
    else:
        for i, w in enumerate(wc_raw):
            wp = f"{path}.worst_cases[{i}]"
            w = c.obj(w, wp)
            if w is None:
                continue
            c.unknown_keys(w, {"property", "target", "value", "inputs", "reproduce", "trace"}, wp)
            prop = c.string(c.key(w, "property", wp), f"{wp}.property", nonempty=True)
            target = c.string(w.get("target", ""), f"{wp}.target")
            value = c.number(c.key(w, "value", wp), f"{wp}.value")
            inputs = w.get("inputs", {})
            if not isinstance(inputs, Mapping) or not _json_able(inputs):
                c.bad(f"{wp}.inputs", inputs, "an object {name: JSON value}")
                inputs = None
            repro = c.string(c.key(w, "reproduce", wp), f"{wp}.reproduce", nonempty=True)
            tr = c.string(w.get("trace"), f"{wp}.trace", allow_none=True)
            if _all_set(prop, target, value, inputs, repro):
                cases.append(WorstCase(prop, target, value, dict(inputs), repro, tr))
    if len(c.problems) != n0:
        return None
    return Exploration(n, tuple(cases), profile or "", seed, command or "", obs or "")


def _parse_fmus(d: Any, c: _Checker, path: str) -> tuple[FmuCheck, ...] | None:
    d = c.obj(d, path)
    if d is None:
        return None
    n0 = len(c.problems)
    out = []
    for name, f in d.items():
        fp = f"{path}[{name!r}]"
        f = c.obj(f, fp)
        if f is None:
            continue
        c.unknown_keys(f, {"path", "sha256", "problems"}, fp)
        p = c.string(c.key(f, "path", fp), f"{fp}.path")
        sha = c.string(f.get("sha256"), f"{fp}.sha256", allow_none=True)
        pr = c.key(f, "problems", fp)
        if pr is not None and (not isinstance(pr, (list, tuple)) or not all(isinstance(x, str) for x in pr)):
            c.bad(f"{fp}.problems", pr, "a list of strings (empty when the FMU is valid)")
            pr = None
        if _all_set(p, pr):
            out.append(FmuCheck(str(name), p, sha, tuple(pr)))
    if len(c.problems) != n0:
        return None
    return tuple(out)


def _label_map(v: Any, c: _Checker, path: str) -> dict[str, Any]:
    d = c.obj(v, path)
    out: dict[str, Any] = {}
    for k, p in (d or {}).items():
        if isinstance(p, Trace):
            out[str(k)] = p
        elif isinstance(p, (str, Path)) and str(p):
            out[str(k)] = Path(p) if path.endswith("traces") else str(p)
        else:
            c.bad(f"{path}[{k!r}]", p, "a file path (string)" + (" or a Trace" if path.endswith("traces") else ""))
    return out


BUNDLE_KEYS = {"schema", "verdicts", "traces", "mcap", "fig2", "stable_range", "exploration", "fmu_validation",
               "mutants", "margins"}


def bundle_problems(d: Any, base_dir: str | Path | None = None, verdicts: Any = None) -> list[str]:
    """Every problem of a results dict (see :func:`bundle_from_dict`); empty list: valid."""
    try:
        bundle_from_dict(d, base_dir, verdicts)
    except SchemaError as e:
        return e.problems
    return []


def bundle_from_dict(d: Any, base_dir: str | Path | None = None, verdicts: Any = None) -> ReportBundle:
    """Validate a results dict (module docstring) into a :class:`ReportBundle`.

    ``verdicts``: a verdicts dict or :class:`Verdicts`; if None, ``d["verdicts"]`` is used — a
    dict, or a path (relative to ``base_dir``) of verdicts.json. Trace paths are checked to
    exist (relative to ``base_dir``) but loaded only when the report needs them. Raises
    :class:`SchemaError` listing every problem."""
    c = _Checker()
    base = Path(base_dir) if base_dir is not None else None
    d = c.obj(d, "results")
    if d is None:
        raise SchemaError("results", c.problems)
    c.unknown_keys(d, BUNDLE_KEYS, "results")
    if d.get("schema", SCHEMA_ID) != SCHEMA_ID:
        c.bad("results.schema", d.get("schema"), repr(SCHEMA_ID))
    if verdicts is None:
        v = d.get("verdicts")
        if v is None:
            c.problems.append("results.verdicts: missing (a verdicts object or the path of verdicts.json)")
        elif isinstance(v, (str, Path)):
            vp = Path(v) if Path(v).is_absolute() or base is None else base / v
            try:
                verdicts = _read_json(vp, "results.verdicts")
            except (FileNotFoundError, SchemaError) as e:
                c.problems.append(str(e).replace("\n", " "))
        else:
            verdicts = v
    ver = None
    if verdicts is not None:
        vc = _Checker()
        ver = verdicts if isinstance(verdicts, Verdicts) else _parse_verdicts(verdicts, vc)
        c.problems.extend(vc.problems)
    traces = _label_map(d.get("traces", {}), c, "results.traces")
    for k, p in traces.items():
        if isinstance(p, Path):
            full = p if p.is_absolute() or base is None else base / p
            if not full.is_file():
                c.problems.append(f"results.traces[{k!r}]: trace file {str(full)!r} does not exist")
    mcaps = _label_map(d.get("mcap", {}), c, "results.mcap")
    fig2 = _parse_fig2(d["fig2"], c, "results.fig2") if d.get("fig2") is not None else None
    sr = (_parse_stable_range(d["stable_range"], c, "results.stable_range")
          if d.get("stable_range") is not None else None)
    ex = _parse_exploration(d["exploration"], c, "results.exploration") if d.get("exploration") is not None else None
    fm = _parse_fmus(d["fmu_validation"], c, "results.fmu_validation") if d.get("fmu_validation") is not None else None
    km = parse_mutants(d["mutants"], c, "results.mutants") if d.get("mutants") is not None else None
    mg = parse_margins(d["margins"], c, "results.margins") if d.get("margins") is not None else None
    if ex is not None:
        for i, w in enumerate(ex.worst_cases):
            if w.trace is not None and w.trace not in traces:
                c.problems.append(f"results.exploration.worst_cases[{i}].trace: expected one of the trace labels "
                                  f"({', '.join(sorted(traces)) or 'none given'}), got {w.trace!r}")
    if c.problems or ver is None:
        raise SchemaError("results", c.problems or ["results.verdicts: could not be read"])
    return ReportBundle(ver, traces, mcaps, fig2, sr, ex, fm, base, km, mg)


def load_bundle(path: str | Path) -> ReportBundle:
    """Read ``results.json`` (and the verdicts.json it names, default ``verdicts.json`` beside it)."""
    path = Path(path)
    d = _read_json(path, "results")
    if isinstance(d, dict) and "verdicts" not in d:
        d = {**d, "verdicts": "verdicts.json"}
    return bundle_from_dict(d, base_dir=path.parent)


# --------------------------------------------------------------------------------------------
# trace checks (what the report reads)
# --------------------------------------------------------------------------------------------

def trace_problems(trace: Trace, label: str = "trace") -> list[str]:
    """Problems that stop the report from reading ``trace``: a 1-D strictly increasing finite
    row ``t`` and every other row with one entry per sample of ``t``."""
    c = _Checker()
    if not isinstance(trace, Trace):
        c.bad(label, trace, "a reports.trace.Trace")
        return c.problems
    if "t" not in trace.rows:
        c.problems.append(f"{label}.rows.t: missing (required: the sample time of every control step [s])")
        return c.problems
    t = np.asarray(trace.rows["t"])
    if t.ndim != 1 or t.size < 1 or not np.issubdtype(t.dtype, np.number) or not np.all(np.isfinite(t)) \
            or np.any(np.diff(t) <= 0):
        c.bad(f"{label}.rows.t", t, "a 1-D strictly increasing array of finite times [s]")
        return c.problems
    for k, v in trace.rows.items():
        a = np.asarray(v)
        if a.ndim == 0 or a.shape[0] != t.size:
            c.bad(f"{label}.rows.{k}", a, f"first dimension {t.size} (one entry per sample of t)")
    if not isinstance(trace.meta, Mapping):
        c.bad(f"{label}.meta", trace.meta, "an object")
    return c.problems


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------

def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()] if v.ndim else _plain(v.item())
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return _plain(v.item())
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def bundle_to_dict(bundle: ReportBundle, verdicts_path: str = "verdicts.json") -> dict:
    """The JSON form of ``bundle`` (traces must be paths; see :func:`write_results`)."""
    out: dict[str, Any] = {"schema": SCHEMA_ID, "verdicts": verdicts_path}
    if any(isinstance(t, Trace) for t in bundle.traces.values()):
        raise ValueError("bundle.traces holds in-memory Traces: use write_results() to save them first")
    out["traces"] = {k: Path(p).as_posix() for k, p in bundle.traces.items()}
    out["mcap"] = dict(bundle.mcap)
    if bundle.fig2 is not None:
        out["fig2"] = {"note": bundle.fig2.note, "runs": {
            ctrl: [{"label": r.label, "gains": dict(r.gains), "t": r.t, "frequency_hz": r.frequency_hz,
                    "rot_error_norm": r.rot_error_norm} for r in runs] for ctrl, runs in bundle.fig2.runs.items()}}
    if bundle.stable_range is not None:
        s = bundle.stable_range
        sd: dict[str, Any] = {"paper": {k: list(v) for k, v in s.paper.items()}}
        if s.task_based is not None:
            g = s.task_based
            sd["task_based"] = {"c0": g.c0, "c1": g.c1, "stable": g.stable, "margin": g.margin,
                                "margin_label": g.margin_label}
        if s.momentum_based is not None:
            g = s.momentum_based
            sd["momentum_based"] = {"c2": g.c2, "stable": g.stable, "margin": g.margin, "margin_label": g.margin_label}
        out["stable_range"] = sd
    if bundle.exploration is not None:
        e = bundle.exploration
        out["exploration"] = {"examples_run": e.examples_run, "profile": e.profile, "seed": e.seed,
                              "command": e.command, "observations": e.observations,
                              "worst_cases": [{"property": w.property, "target": w.target, "value": w.value,
                                               "inputs": dict(w.inputs), "reproduce": w.reproduce, "trace": w.trace}
                                              for w in e.worst_cases]}
    if bundle.fmu_validation is not None:
        out["fmu_validation"] = {f.name: {"path": f.path, "sha256": f.sha256, "problems": list(f.problems)}
                                 for f in bundle.fmu_validation}
    if bundle.mutants is not None:
        out["mutants"] = mutants_to_dict(bundle.mutants)
    if bundle.margins is not None:
        out["margins"] = margins_to_dict(bundle.margins)
    return _plain(out)


def write_results(bundle: ReportBundle, out_dir: str | Path, results_name: str = "results.json",
                  verdicts_name: str = "verdicts.json") -> Path:
    """Save ``bundle`` into ``out_dir`` so :func:`reports.render.render_from_dir` can re-render it:
    ``verdicts.json``, ``results.json`` and, for in-memory traces, ``<label>.npz`` (atomic
    writes). Trace paths are made relative to ``out_dir`` where possible. Returns results.json."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    traces: dict[str, Trace | Path] = {}
    for label, tr in bundle.traces.items():
        if isinstance(tr, Trace):
            name = Path(f"{_safe_name(label)}.npz")
            tr.save(out_dir / name)
            traces[label] = name
        else:
            p = Path(tr)
            full = p if p.is_absolute() or bundle.base_dir is None else bundle.base_dir / p
            try:
                traces[label] = full.resolve().relative_to(out_dir.resolve())
            except ValueError:
                traces[label] = full.resolve()
    saved = ReportBundle(bundle.verdicts, traces, bundle.mcap, bundle.fig2, bundle.stable_range,
                         bundle.exploration, bundle.fmu_validation, out_dir, bundle.mutants, bundle.margins)
    atomic_write_text(out_dir / verdicts_name, json.dumps(bundle.verdicts.to_dict(), indent=1, allow_nan=False) + "\n")
    path = atomic_write_text(out_dir / results_name,
                             json.dumps(bundle_to_dict(saved, verdicts_name), allow_nan=False) + "\n")
    return path


def _safe_name(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label) or "trace"
