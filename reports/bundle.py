"""The results bundle (``results.json``) the report renders besides the verdicts: its typed record
(:class:`ReportBundle`; the sections' records and their parsers are in :mod:`reports.bundle_sections`),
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
from .bundle_sections import (
    Exploration,
    Fig2Data,
    FmuCheck,
    StableRange,
    _parse_exploration,
    _parse_fig2,
    _parse_fmus,
    _parse_stable_range,
)
from .margins_bundle import Margins, margins_to_dict, parse_margins
from .mutants import KillMatrix, mutants_to_dict, parse_mutants
from .trace import Trace
from .validation import SchemaError, _Checker, _read_json
from .verdicts import Verdicts, _parse_verdicts

SCHEMA_ID = "jetcub-results/1"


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

    def __post_init__(self) -> None:
        self._checked: set[int] = set()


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
    traces: dict[str, str] = {}
    for k, p in bundle.traces.items():
        if isinstance(p, Trace):
            raise ValueError("bundle.traces holds in-memory Traces: use write_results() to save them first")
        traces[k] = Path(p).as_posix()
    out["traces"] = traces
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
            g1 = s.momentum_based
            sd["momentum_based"] = {"c2": g1.c2, "stable": g1.stable, "margin": g1.margin,
                                    "margin_label": g1.margin_label}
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
