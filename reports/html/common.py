"""Shared pieces of the report page: thinning, value formatting, anchors, status badges."""

from __future__ import annotations

import html
import json
import math
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

#: default number of plotted points per series (thinning keeps bucket minima and maxima)
MAX_POINTS = 1000
SCENARIO_ORDER = ("hover", "task1", "task2", "task3", "chirp")
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf", "#e377c2")
SHADE = "rgba(255, 140, 0, 0.18)"
PLOT_CONFIG = {"displaylogo": False, "responsive": True,
               "modeBarButtonsToRemove": ["lasso2d", "select2d", "autoScale2d"]}



# --------------------------------------------------------------------------------------------
# data thinning and small helpers
# --------------------------------------------------------------------------------------------

def thin_indices(y: np.ndarray, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of ``y`` to plot: all when ``y.size <= max_points``; else the first and last
    sample and, in each of max_points/2 equal buckets, the minimum and maximum (and the first
    non-finite sample, so gaps stay gaps). Every returned index is a real sample."""
    y = np.asarray(y, dtype=float)
    n = y.size
    if n <= max_points:
        return np.arange(n)
    nb = max(1, max_points // 2)
    edges = np.linspace(0, n, nb + 1).astype(int)
    finite = np.isfinite(y)
    lo, hi = np.where(finite, y, np.inf), np.where(finite, y, -np.inf)
    idx = [0, n - 1]
    for a, b in zip(edges[:-1], edges[1:]):
        if b <= a:
            continue
        f = finite[a:b]
        if not f.all():
            idx.append(a + int(np.argmin(f)))
        if f.any():
            idx.append(a + int(np.argmin(lo[a:b])))
            idx.append(a + int(np.argmax(hi[a:b])))
    return np.unique(np.asarray(idx, dtype=int))


def _nanreduce(fn, a, axis=None):
    with warnings.catch_warnings():  # all-NaN slices (quantities that do not apply) give NaN, quietly
        warnings.simplefilter("ignore", RuntimeWarning)
        return fn(a, axis=axis)


def _nanmax(a, axis=None):
    return _nanreduce(np.nanmax, a, axis)


def _nanmin(a, axis=None):
    return _nanreduce(np.nanmin, a, axis)


def _nanmean(a, axis=None):
    return _nanreduce(np.nanmean, a, axis)


def _xy(t: np.ndarray, y: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    i = thin_indices(y, max_points)
    return np.asarray(t, dtype=float)[i].astype(np.float32), np.asarray(y, dtype=float)[i].astype(np.float32)


def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _fmt_num(v: float) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if not math.isfinite(v):
        return str(v)
    return f"{v:.6g}"


def fmt_value(v: Any, limit: int = 240) -> str:
    """HTML for a JSON value as given (numbers to 6 significant digits, full value on hover;
    long values folded into a <details>)."""
    def plain(x: Any) -> str:
        if x is None:
            return "—"
        if isinstance(x, (bool, int, float)):
            return _fmt_num(x)
        if isinstance(x, str):
            return x
        if isinstance(x, Mapping):
            return "; ".join(f"{k}: {plain(y)}" for k, y in x.items())
        if isinstance(x, (list, tuple)):
            return "[" + ", ".join(plain(y) for y in x) + "]"
        return str(x)

    text = plain(v)
    full = json.dumps(v, allow_nan=True, default=str)
    if len(text) <= limit:
        return f'<span title="{_esc(full)}">{_esc(text)}</span>'
    return (f"<details><summary>{_esc(text[:limit])}…</summary><pre>{_esc(json.dumps(v, indent=1, default=str))}"
            f"</pre></details>")


def _anchor(kind: str, label: str) -> str:
    return f"{kind}-" + "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in label)


def _order(labels) -> list[str]:
    def key(lbl: str):
        for i, s in enumerate(SCENARIO_ORDER):
            if lbl == s or lbl.startswith(s + "-") or lbl.startswith(s + "_"):
                return (i, lbl)
        return (len(SCENARIO_ORDER), lbl)
    return sorted(labels, key=key)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[(first, last)] index ranges where ``mask`` is True."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(int))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))

def _caption(text: str) -> str:
    return f'<p class="caption">{text}</p>'
