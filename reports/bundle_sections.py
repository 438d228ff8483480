"""The sections of the results bundle (reports.bundle: ``results.json``): their typed records
(Fig. 2's runs, the stable-range maps, the exploration's worst cases, the FMU checks) and their
parsers, which name the field, the value and what was expected (reports.validation._Checker).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .paper import STABLE_RANGES
from .validation import _Checker, _json_able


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
            if label is not None and t is not None and f is not None and e is not None:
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
                assert c0 is not None and c1 is not None and st is not None  # no problem: every field was read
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
                assert c2 is not None and st is not None  # no problem: every field was read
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
            if prop is not None and target is not None and value is not None and inputs is not None \
                    and repro is not None:
                cases.append(WorstCase(prop, target, value, dict(inputs), repro, tr))
    if len(c.problems) != n0:
        return None
    assert n is not None  # no problem: examples_run was read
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
        if p is not None and pr is not None:
            out.append(FmuCheck(str(name), p, sha, tuple(pr)))
    if len(c.problems) != n0:
        return None
    return tuple(out)

