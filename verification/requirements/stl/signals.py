"""A Trace prepared for evaluation (:class:`_Run`: times, the sample period, T and T_END, the
derived signals of the spec file, cached per run) and the evaluation of signal expressions."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from verification.requirements.figures import wrapped

from .formula import _render
from .model import SignalDef, SpecFile

if TYPE_CHECKING:
    from reports.trace import Trace


class _EvalError(Exception):
    """The spec cannot be measured on this Trace (status error)."""


class _Absent(_EvalError):
    """The spec reads a row the controller under test does not output (Trace meta
    ``absent_rows``: row -> the FMU output it would come from): status n/a."""


class _NoSample(Exception):
    """A window with no sample (error, or fail if the run diverged before it)."""

    def __init__(self, what: str, t0: float):
        super().__init__(what)
        self.what, self.t0 = what, t0


class _Run:
    """A Trace prepared for evaluation: times, the sample period, T and T_END, derived signals
    (cached across the specs of one run)."""

    def __init__(self, trace: Trace):
        self.trace = trace
        self.meta = dict(trace.meta)
        if "t" not in trace.rows:
            raise _EvalError("the Trace has no row 't'")
        t = np.asarray(trace["t"], dtype=float)
        if t.ndim != 1 or t.size == 0:
            raise _EvalError("the Trace is empty (no samples)")
        if not np.all(np.isfinite(t)):
            raise _EvalError("the Trace's times are not finite")
        self.t, self.N = t, int(t.size)
        if self.N > 1:
            d = np.diff(t)
            h = float((t[-1] - t[0]) / (self.N - 1))
            if h <= 0 or np.max(np.abs(d - h)) > 1e-6 * h:
                raise _EvalError(f"the Trace is not uniformly sampled (steps {d.min():.6g} .. {d.max():.6g} s): "
                                 "discrete-time STL needs one sample per period")
            self.h = h
        else:
            self.h = float(self.meta.get("period_s", 1.0))
        self.t0 = float(t[0])
        self.T_END = float(t[-1]) - self.t0
        self.T = float(self.meta.get("duration_s", t[-1])) - self.t0
        div = self.meta.get("diverged")
        self.diverged = div if isinstance(div, dict) else None
        self.cache: dict = {}

    @property
    def times(self) -> dict:
        return {"T": self.T, "T_END": self.T_END}

    def row(self, name: str) -> np.ndarray:
        if name not in self.trace.rows:
            absent = self.meta.get("absent_rows") or {}
            if name in absent:
                raise _Absent(f"the controller under test has no output {absent[name]} (Trace row {name!r})")
            raise _EvalError(f"the Trace has no row {name!r}")
        x = np.asarray(self.trace[name])
        if x.shape[:1] != (self.N,):
            raise _EvalError(f"row {name!r} has {x.shape[0] if x.ndim else 0} samples, the Trace {self.N}")
        if x.dtype == bool:
            return np.where(x, np.inf, -np.inf)
        try:
            return x.astype(float)
        except (TypeError, ValueError):
            raise _EvalError(f"row {name!r} is not numeric") from None

    def signal(self, name: str, sfile: SpecFile) -> np.ndarray:
        """The value of a spec signal (declared or a row), shape (N,) or (N, m)."""
        key = (id(sfile), name)
        if key not in self.cache:
            if name in sfile.signals:
                with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                    val = _sig_eval(sfile.signals[name].node, self, sfile, name)
                val = np.asarray(val, dtype=float)
                if val.ndim == 0 or val.shape[:1] != (self.N,):
                    val = np.broadcast_to(val, (self.N,) + val.shape).copy() if val.ndim <= 1 else val
            else:
                val = self.row(name)
            self.cache[key] = val
        return self.cache[key]

    def component_names(self, width: int, sd: SignalDef | None) -> list[str]:
        for key in ([sd.components] if sd is not None and sd.components else []) + ["jet_names", "joint_names"]:
            names = self.meta.get(key)
            if isinstance(names, list) and len(names) == width:
                return [str(n) for n in names]
        return [f"[{i}]" for i in range(width)]


def _sig_eval(node, run: _Run, sfile: SpecFile, self_name: str):
    """The value of a signal expression on ``run`` (``self_name``: the signal being defined)."""
    k = node.kind
    if k == "num":
        return np.float64(node.value)
    if k == "name":
        n = node.value
        if n in sfile.signals and n != self_name:
            return run.signal(n, sfile)
        if n in sfile.constants:
            return np.float64(sfile.constants[n].value)
        return run.row(n)
    if k == "index":
        x = _sig_eval(node.args[0], run, sfile, self_name)
        if np.ndim(x) < 2:
            raise _EvalError(f"{_render(node)}: the signal has no columns")
        if not -x.shape[1] <= node.value < x.shape[1]:
            raise _EvalError(f"{_render(node)}: the signal has {x.shape[1]} columns")
        return x[:, node.value]
    if k == "neg":
        return 0.0 - _sig_eval(node.args[0], run, sfile, self_name)
    if k in ("bin", "cmp"):
        a = _sig_eval(node.args[0], run, sfile, self_name)
        b = _sig_eval(node.args[1], run, sfile, self_name)
        try:
            if k == "bin":
                return {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide}[node.value](a, b)
            res = {"<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal, "==": np.equal,
                   "!=": np.not_equal}[node.value](a, b)
        except ValueError as exc:
            raise _EvalError(f"{_render(node)}: shapes do not match ({exc})") from None
        return np.where(res, np.inf, -np.inf)
    return _call_eval(node, run, sfile, self_name)


def _call_eval(node, run: _Run, sfile: SpecFile, self_name: str):
    """A signal function's value (:func:`_sig_eval` of a ``call`` node)."""
    fn = node.value
    if fn == "meta":
        for a in node.args:
            if a.value in run.meta and run.meta[a.value] is not None:
                try:
                    return np.asarray(run.meta[a.value], dtype=float)
                except (TypeError, ValueError):
                    raise _EvalError(f"meta {a.value!r} is not numeric") from None
        raise _EvalError(f"the Trace meta has no {' or '.join(repr(a.value) for a in node.args)}")
    if fn == "or_zero":  # the row, or zeros shaped like `like` where the controller does not output it
        name = node.args[0].value
        if name in run.trace.rows or name not in (run.meta.get("absent_rows") or {}):
            return run.row(name)
        return np.zeros_like(np.asarray(_sig_eval(node.args[1], run, sfile, self_name), dtype=float))
    if fn == "not_diverged":
        if run.diverged is None:
            return np.full(run.N, np.inf)
        return np.where(run.t < float(run.diverged.get("t", -np.inf)), np.inf, -np.inf)
    args = [_sig_eval(a, run, sfile, self_name) for a in node.args]
    x = args[0]
    if fn == "norm":
        x = np.asarray(x)
        if x.ndim == 1:
            return np.abs(x)
        return np.linalg.norm(x if x.ndim == 2 else x.reshape(run.N, -1), axis=1)
    if fn == "abs":
        return np.abs(x)
    if fn == "wrapped":
        return wrapped(x)
    if fn == "nan_to_zero":
        return np.nan_to_num(x, nan=0.0)
    if fn == "finite":
        ok = np.ones(run.N, dtype=bool)
        for a in args:
            a = np.asarray(a, dtype=float)
            ok &= np.all(np.isfinite(a.reshape(run.N, -1)), axis=1) if a.ndim else bool(np.isfinite(a))
        return np.where(ok, np.inf, -np.inf)
    if fn == "run_max":
        return np.float64(np.nanmax(np.asarray(x, dtype=float), initial=float(args[1]))) \
            if np.any(~np.isnan(x)) else np.float64(args[1])
    if fn == "running_rms":
        t0 = float(args[1])
        m = run.t >= run.t0 + t0
        if not m.any():
            raise _NoSample(f"running_rms from t = {t0:g} s", t0)
        i0 = int(np.argmax(m))
        x = np.asarray(x, dtype=float)
        out = np.full(x.shape, np.nan)
        for k in range(i0, run.N):  # the mean over exactly the samples the Python figure averages
            out[k] = np.sqrt(np.mean(x[i0:k + 1] ** 2, axis=0))
        return out
    raise _EvalError(f"unknown function {fn!r}")
