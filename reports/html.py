"""The self-contained HTML compliance report (issue 6 §1): :func:`render_report`.

One file, ``out_dir/report.html``, viewable with no network: CSS inline, plotly.js inlined once
in the head, every interactive figure a plotly div, the gain maps static SVG. Order: overall
verdict; requirement table (statement, paper source, threshold, measured, verdict, evidence
links); per simulated run the figures of the paper's Figs. 3–7 plus Lemma 1's V and V̇ (steps
where its assumptions fail shaded), σ_min([A B̄]) and the singular values of J̄_ω^s against the
paper's values; Fig. 2 (mean ± variance over the chirp runs); the STABLE-RANGE gain maps with
the paper's ranges outlined; the exploration's worst cases with their reproducing commands;
FMU validation; provenance.

Nothing here recomputes physics: every plotted number is a sample of a Trace row or of the
results bundle (thinned for size: per series, the first and last sample and the minimum and
maximum of each of ``max_points/2`` buckets, so peaks and bound violations survive), or a
display conversion of one (rad → deg, |·|, max over joints, mean and variance over runs).
"""

from __future__ import annotations

import html
import json
import math
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ._atomic import atomic_write_text
from .paper import JETCAT_MODELS, PAPER_FIGURES, SV_JW_MEAN, SV_JW_RANGE
from .schema import (Exploration, Fig2Data, FmuCheck, ReportBundle, StableGrid1D, StableGrid2D, StableRange,
                     bundle_from_dict)
from .trace import Trace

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


# --------------------------------------------------------------------------------------------
# plotly figures (imported lazily: only report rendering needs plotly)
# --------------------------------------------------------------------------------------------

def _template():
    import plotly.graph_objects as go

    return go.layout.Template(layout=dict(
        font=dict(family="system-ui, -apple-system, Segoe UI, Roboto, sans-serif", size=12, color="#222"),
        paper_bgcolor="white", plot_bgcolor="white", colorway=list(COLORS),
        xaxis=dict(showgrid=True, gridcolor="#e5e5e5", zeroline=False, linecolor="#888", ticks="outside",
                   exponentformat="power"),
        yaxis=dict(showgrid=True, gridcolor="#e5e5e5", zeroline=False, linecolor="#888", ticks="outside",
                   exponentformat="power"),
        title=dict(x=0.0, xanchor="left", font=dict(size=15)),
        legend=dict(x=1.01, xanchor="left", y=1.0, yanchor="top", font=dict(size=11)),
        margin=dict(l=80, r=20, t=60, b=45), hoverlabel=dict(namelength=-1)))


class _Figures:
    """Collects plotly figures as HTML fragments with unique div ids."""

    def __init__(self, max_points: int):
        self.max_points = max_points
        self.count = 0

    def html(self, fig, div_id: str) -> str:
        import plotly.io as pio

        shapes, notes = _shapes(fig)
        fig.update_layout(template=_template(), shapes=list(fig.layout.shapes) + shapes,
                          annotations=list(fig.layout.annotations) + notes)
        self.count += 1
        return pio.to_html(fig, full_html=False, include_plotlyjs=False, div_id=div_id, config=PLOT_CONFIG,
                           default_width="100%")


def _figure(rows: int = 1, titles: list[str] | None = None, height: int = 330, shared_x: bool = True, **kw):
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=rows, cols=1, shared_xaxes=shared_x, vertical_spacing=0.09 if rows > 1 else 0.0,
                        subplot_titles=titles, **kw)
    fig.update_layout(height=height)
    fig.update_xaxes(title_text="t [s]", row=rows, col=1)
    return fig


def _line(fig, x, y, name, color, row=1, dash=None, width=1.6, legendgroup=None, showlegend=True, visible=True):
    import plotly.graph_objects as go

    fig.add_trace(go.Scatter(x=x, y=y, name=name, mode="lines", line=dict(color=color, dash=dash, width=width),
                             legendgroup=legendgroup, showlegend=showlegend, visible=visible), row=row, col=1)


def _axes(row: int | None) -> tuple[str, str]:
    r = 1 if row is None else row
    return ("x" if r == 1 else f"x{r}"), ("y" if r == 1 else f"y{r}")


def _shapes(fig) -> tuple[list, list]:
    """Shapes and annotations collected for ``fig`` (set on the layout once, in _Figures.html: plotly's
    add_hline/add_vrect revalidate the whole layout per call, quadratic in the number of shapes)."""
    if not hasattr(fig, "_jc_shapes"):
        fig._jc_shapes, fig._jc_annotations = [], []
    return fig._jc_shapes, fig._jc_annotations


def _hline(fig, y: float, text: str, color: str, row: int | None = None, dash: str = "dash"):
    xa, ya = _axes(row)
    shapes, notes = _shapes(fig)
    shapes.append(dict(type="line", xref=f"{xa} domain", yref=ya, x0=0, x1=1, y0=y, y1=y,
                       line=dict(color=color, dash=dash, width=1.2)))
    notes.append(dict(xref=f"{xa} domain", yref=ya, x=0, y=y, text=text, showarrow=False, xanchor="left",
                      yanchor="bottom", font=dict(size=10, color=color)))


def _vrect(fig, x0: float, x1: float, rows: int):
    shapes, _ = _shapes(fig)
    for r in range(1, rows + 1):
        xa, ya = _axes(r)
        shapes.append(dict(type="rect", xref=xa, yref=f"{ya} domain", x0=x0, x1=x1, y0=0, y1=1, fillcolor=SHADE,
                           line=dict(width=0), layer="below"))


# --------------------------------------------------------------------------------------------
# per-run sections
# --------------------------------------------------------------------------------------------

def _row(trace: Trace, name: str) -> np.ndarray | None:
    return np.asarray(trace.rows[name]) if name in trace.rows else None


def _missing(rows: list[str]) -> str:
    return f'<p class="note">Not shown: the Trace has no row {", ".join(_esc(r) for r in rows)}.</p>'


def _caption(text: str) -> str:
    return f'<p class="caption">{text}</p>'


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def _fig_attitude(tr: Trace, F: _Figures, label: str) -> str:
    t, rpy, ref = _row(tr, "t"), _row(tr, "rpy"), _row(tr, "rpy_ref")
    if rpy is None or ref is None:
        return _missing([r for r in ("rpy", "rpy_ref") if r not in tr.rows])
    ref_deg = np.degrees(ref)
    # the same angle, on the branch nearest the (continuous) reference: yaw of task1 spins past ±180°
    act_deg = ref_deg + _wrap_deg(np.degrees(rpy) - ref_deg)
    names = ("roll", "pitch", "yaw")
    fig = _figure(3, [f"{n} [deg]" for n in names], height=620)
    for i in range(3):
        _line(fig, *_xy(t, ref_deg[:, i], F.max_points), "reference", "#444", row=i + 1, dash="dash",
              legendgroup="ref", showlegend=i == 0)
        _line(fig, *_xy(t, act_deg[:, i], F.max_points), "actual", COLORS[0], row=i + 1,
              legendgroup="act", showlegend=i == 0)
    fig.update_layout(title="Base attitude: reference vs actual")
    cap = ("Rows <code>rpy</code> (actual, from I_R_B) and <code>rpy_ref</code> [rad], shown in degrees; the "
           "actual angle is drawn on the 360° branch nearest the continuous reference.")
    return F.html(fig, _anchor("fig", f"{label}-attitude")) + _caption(cap)


def _fig_com_error(tr: Trace, F: _Figures, label: str) -> str:
    t, e = _row(tr, "t"), _row(tr, "com_error")
    if e is None:
        return _missing(["com_error"])
    fig = _figure(1, height=330)
    for i, ax in enumerate("xyz"):
        _line(fig, *_xy(t, e[:, i], F.max_points), f"{ax}", COLORS[i])
    fig.update_layout(title="CoM error I_p_G − I_p_G_ref [m]")
    fig.update_yaxes(title_text="[m]")
    peak = _nanmax(np.abs(e), axis=0)
    cap = ("Row <code>com_error</code> per axis of I. Largest |error| per axis: "
           + ", ".join(f"{ax} {_fmt_num(float(p))} m" for ax, p in zip("xyz", peak)) + ".")
    return F.html(fig, _anchor("fig", f"{label}-com")) + _caption(cap)


def _fig_thrust(tr: Trace, F: _Figures, label: str) -> str:
    t, T = _row(tr, "t"), _row(tr, "T")
    if T is None:
        return _missing(["T"])
    names = list(tr.meta.get("jet_names") or [f"jet {k}" for k in range(T.shape[1])])
    fig = _figure(1, height=360)
    for k in range(T.shape[1]):
        _line(fig, *_xy(t, T[:, k], F.max_points), names[k] if k < len(names) else f"jet {k}", COLORS[k % 8])
    tmax, tmin = tr.meta.get("T_max"), tr.meta.get("T_min")
    drawn: set[tuple[str, float]] = set()
    for kind, vals in (("max", tmax), ("min", tmin)):
        for k, v in enumerate(vals or []):
            if v is None or (kind, float(v)) in drawn:
                continue
            drawn.add((kind, float(v)))
            who = [names[j] for j, w in enumerate(vals) if w == v and j < len(names)]
            model = JETCAT_MODELS.get(float(v), "") if kind == "max" else ""
            _hline(fig, float(v), f"T_{kind} = {_fmt_num(float(v))} N{' (' + model + ')' if model else ''}: "
                   + ", ".join(who), COLORS[k % 8])
    fig.update_layout(title="Jet thrusts T [N] with their limits")
    fig.update_yaxes(title_text="[N]")
    cap = "Row <code>T</code>; limits from the Trace meta <code>T_min</code>, <code>T_max</code>."
    if tmax is None:
        cap += " (No <code>T_max</code> in the meta: limits not drawn.)"
    return F.html(fig, _anchor("fig", f"{label}-thrust")) + _caption(cap)


def _fig_inputs(tr: Trace, F: _Figures, label: str) -> str:
    t, u1, u2 = _row(tr, "t"), _row(tr, "u1"), _row(tr, "u2")
    if u1 is None or u2 is None:
        return _missing([r for r in ("u1", "u2") if r not in tr.rows])
    names = list(tr.meta.get("jet_names") or [])
    fig = _figure(2, ["|u1| thrust rates [N/s]", "max over joints |u2| [deg/s]"], height=520)
    for k in range(u1.shape[1]):
        _line(fig, *_xy(t, np.abs(u1[:, k]), F.max_points), f"|u1| {names[k] if k < len(names) else k}",
              COLORS[k % 8], row=1)
    u2max = np.degrees(_nanmax(np.abs(u2), axis=1)) if u2.ndim == 2 else np.degrees(np.abs(u2))
    _line(fig, *_xy(t, u2max, F.max_points), "max_j |u2_j|", COLORS[4], row=2)
    b1, b2 = tr.meta.get("u1_max"), tr.meta.get("u2_max")
    if b1 is not None:
        _hline(fig, float(b1), f"bound u1_max = {_fmt_num(float(b1))} N/s", "#000", row=1)
    if b2 is not None:
        _hline(fig, math.degrees(float(b2)), f"bound u2_max = {_fmt_num(math.degrees(float(b2)))} deg/s "
               f"({_fmt_num(float(b2))} rad/s)", "#000", row=2)
    fig.update_layout(title="Inputs against their bounds (QP 7b)")
    joints = tr.meta.get("joint_names") or []
    col = _nanmax(np.abs(u2), axis=0) if u2.ndim == 2 and u2.shape[1] else np.array([np.nan])
    if np.isfinite(col).any():
        j = int(np.nanargmax(col))
        who = joints[j] if j < len(joints) else f"joint {j}"
        extra = f" The largest |u2| is on {_esc(who)}: {_fmt_num(float(np.degrees(_nanmax(np.abs(u2[:, j])))))} deg/s."
    else:
        extra = ""
    cap = ("Rows <code>u1</code> [N/s] and <code>u2</code> [rad/s, shown in deg/s]; bounds from the Trace meta "
           "<code>u1_max</code>, <code>u2_max</code>." + extra)
    return F.html(fig, _anchor("fig", f"{label}-inputs")) + _caption(cap)


def _shade_intervals(fig, t: np.ndarray, hold: np.ndarray, rows: int) -> int:
    """Shade every control step where the assumptions do not hold: [t_k, t_k+1), on every subplot."""
    period = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    runs = _runs(~hold)
    for a, b in runs:
        x1 = float(t[b + 1]) if b + 1 < t.size else float(t[b]) + period
        _vrect(fig, float(t[a]), x1, rows)
    return len(runs)


def _fig_lyapunov(tr: Trace, F: _Figures, label: str) -> str:
    import plotly.graph_objects as go

    t, V, Vd = _row(tr, "t"), _row(tr, "V"), _row(tr, "Vdot")
    task = V is not None and Vd is not None and np.isfinite(V).any()
    if not task:
        Vm = _row(tr, "Vm")
        if Vm is None or not np.isfinite(Vm).any():
            return _missing(["V", "Vdot"]) if V is None else \
                '<p class="note">Lemma 1\'s V is not defined for this controller (rows V, Vdot are NaN).</p>'
        fig = _figure(1, height=330)
        _line(fig, *_xy(t, Vm, F.max_points), "V_m", COLORS[0])
        fig.update_yaxes(type="log")
        fig.update_layout(title="Momentum-based Lyapunov candidate V_m (Lemma 1's V does not apply)")
        return F.html(fig, _anchor("fig", f"{label}-lyapunov")) + _caption(
            "Row <code>Vm</code> = ½IᵀK_P I + ½|h̃|² + ½ξ̃ᵀK_O ξ̃ of the momentum-based controller; rows V, V̇ are NaN "
            "for it.")
    fig = _figure(2, ["V (21)", "V̇: (22) along the measured state, (23) closed form"], height=560)
    _line(fig, *_xy(t, V, F.max_points), "V", COLORS[0], row=1, width=2)
    for i, n in enumerate(("V1", "V2", "V3")):
        r = _row(tr, n)
        if r is not None:
            _line(fig, *_xy(t, r, F.max_points), n, COLORS[i + 2], row=1, width=1, visible="legendonly")
    _line(fig, *_xy(t, Vd, F.max_points), "V̇ (22)", COLORS[1], row=2)
    Vc = _row(tr, "Vdot_closed")
    if Vc is not None:
        _line(fig, *_xy(t, Vc, F.max_points), "V̇ (23)", "#444", row=2, dash="dot")
    fig.update_yaxes(type="log", row=1, col=1)
    hold = _row(tr, "assumptions_hold")
    if hold is not None:
        hold = hold.astype(bool)
        n_int = _shade_intervals(fig, t, hold, rows=2)
        fig.add_trace(go.Scatter(x=[None], y=[None], mode="markers", name="assumptions fail",
                                 marker=dict(size=12, symbol="square", color=SHADE.replace("0.18", "0.5"))),
                      row=1, col=1)
        share = f"Lemma 1's assumptions hold at {int(hold.sum())} of {hold.size} control steps " \
                f"({100.0 * hold.mean():.1f} %); the {n_int} interval(s) where they fail are shaded."
    else:
        share = "The Trace has no row <code>assumptions_hold</code>: no intervals shaded."
    fig.update_layout(title="Lemma 1: V and V̇")
    cap = ("Rows <code>V</code>, <code>V1</code>–<code>V3</code> (legend, hidden by default), <code>Vdot</code>, "
           "<code>Vdot_closed</code>. " + share)
    return F.html(fig, _anchor("fig", f"{label}-lyapunov")) + _caption(cap)


def _fig_feasibility(tr: Trace, F: _Figures, label: str) -> str:
    t, sab, sjw = _row(tr, "t"), _row(tr, "sv_A_B"), _row(tr, "sv_Jw")
    out = []
    if sab is None:
        out.append(_missing(["sv_A_B"]))
    else:
        fig = _figure(1, height=300)
        smin = _nanmin(sab, axis=1)
        _line(fig, *_xy(t, smin, F.max_points), "σ_min [A B̄]", COLORS[0], width=2)
        fig.update_yaxes(type="log", title_text="σ_min")
        fig.update_layout(title="Smallest singular value of [A B̄] (rank condition of (20))")
        out.append(F.html(fig, _anchor("fig", f"{label}-sigma-ab")) + _caption(
            f"Row <code>sv_A_B</code> (6 values per step), smallest; its minimum over the run is "
            f"{_fmt_num(float(_nanmin(smin)))}."))
    if sjw is None:
        out.append(_missing(["sv_Jw"]))
    else:
        fig = _figure(1, height=340)
        for i in range(sjw.shape[1]):
            _line(fig, *_xy(t, sjw[:, i], F.max_points), f"σ{i + 1}", COLORS[i], width=2)
        for i, m in enumerate(SV_JW_MEAN):
            if i < sjw.shape[1]:
                _hline(fig, m, f"paper σ{i + 1} mean {m}", COLORS[i], dash="dot")
        fig.update_layout(title="Singular values of J̄_ω^s with the paper's means (Sec. IV E)")
        fig.update_yaxes(title_text="σ")
        stats = "; ".join(f"σ{i + 1} mean {_fmt_num(float(_nanmean(sjw[:, i])))}, range "
                          f"[{_fmt_num(float(_nanmin(sjw[:, i])))}, {_fmt_num(float(_nanmax(sjw[:, i])))}]"
                          for i in range(sjw.shape[1]))
        paper = ", ".join(f"σ{i + 1}: {m} ({lo}–{hi})" for i, (m, (lo, hi)) in enumerate(zip(SV_JW_MEAN, SV_JW_RANGE)))
        out.append(F.html(fig, _anchor("fig", f"{label}-sigma-jw")) + _caption(
            f"Row <code>sv_Jw</code>. This run: {stats}. Paper means (ranges as printed, sorted): {paper}."))
    return "".join(out)


def _fig_residuals(tr: Trace, F: _Figures, label: str) -> str:
    t = _row(tr, "t")
    series = [(n, lbl) for n, lbl in (("residual", "|σ̄ + A u1 + B̄ u3| (20) [N m/s]"),
                                       ("eq15_residual", "|h_ω − I_0 ω| (15) [kg m²/s]")) if n in tr.rows]
    if not series:
        return ""
    fig = _figure(1, height=300)
    for i, (n, lbl) in enumerate(series):
        y = np.abs(_row(tr, n).astype(float))
        if np.isfinite(y).any():
            _line(fig, *_xy(t, y, F.max_points), lbl, COLORS[i])
    fig.update_yaxes(type="log")
    fig.update_layout(title="Residuals of the task equation (20) and the momentum constraint (15)")
    cap = "Rows " + ", ".join(f"<code>{n}</code>" for n, _ in series) + "."
    qs = _row(tr, "qp_status")
    if qs is not None:
        cap += f" QP failures (qp_status ≠ 0): {int(np.count_nonzero(qs))} of {qs.size} steps."
    ba = _row(tr, "bounds_active")
    if ba is not None:
        cap += f" A QP bound active: {int(np.count_nonzero(ba))} steps."
    return F.html(fig, _anchor("fig", f"{label}-residuals")) + _caption(cap)


def _meta_table(meta: Mapping) -> str:
    rows = []
    for k, v in meta.items():
        if isinstance(v, (list, tuple)) and (len(v) > 8 or any(isinstance(x, (list, dict)) for x in v)):
            continue
        if isinstance(v, Mapping):
            continue
        rows.append(f"<tr><th>{_esc(k)}</th><td>{fmt_value(v)}</td></tr>")
    return '<table class="meta">' + "".join(rows) + "</table>" if rows else ""


def _run_section(label: str, tr: Trace, F: _Figures, linked: list[str], mcap: str | None) -> str:
    t = _row(tr, "t")
    head = (f'<section class="run" id="{_anchor("run", label)}"><h3>{_esc(label)}</h3>'
            f'<p>{_esc(tr.meta.get("controller", "?"))} controller, {_esc(tr.meta.get("joint_mode", "?"))} joints, '
            f"{t.size} control steps from {_fmt_num(float(t[0]))} s to {_fmt_num(float(t[-1]))} s.")
    scen = str(tr.meta.get("scenario", label))
    if scen in PAPER_FIGURES:
        head += f" Paper: {_esc(PAPER_FIGURES[scen])}."
    if mcap:
        head += f' MCAP for Foxglove: <a href="{_esc(mcap)}">{_esc(Path(mcap).name)}</a>.'
    head += "</p>"
    div = tr.meta.get("diverged")
    if div:
        when = div.get("t") if isinstance(div, Mapping) else None
        why = div.get("reason") if isinstance(div, Mapping) else div
        head += ('<p class="note"><b>This run diverged</b>'
                 + (f" at t = {_fmt_num(float(when))} s" if isinstance(when, (int, float)) else "")
                 + f": {_esc(why)}. The figures show the steps up to it.</p>")
    if linked:
        head += "<p>Evidence for: " + ", ".join(linked) + ".</p>"
    head += f"<details><summary>Scenario configuration (Trace meta)</summary>{_meta_table(tr.meta)}</details>"
    body = "".join(f(tr, F, label) for f in (_fig_attitude, _fig_com_error, _fig_thrust, _fig_inputs,
                                               _fig_lyapunov, _fig_feasibility, _fig_residuals))
    return head + body + "</section>"


# --------------------------------------------------------------------------------------------
# Fig. 2
# --------------------------------------------------------------------------------------------

def _fig2_section(fig2: Fig2Data, F: _Figures) -> str:
    import plotly.graph_objects as go

    fig = _figure(1, height=420)
    notes = []
    for ci, (ctrl, runs) in enumerate(fig2.runs.items()):
        E = np.degrees(np.vstack([r.rot_error_norm for r in runs]))
        mean, var = E.mean(axis=0), E.var(axis=0)
        f = runs[0].frequency_hz
        upper, lower = mean + var, mean - var
        idx = np.unique(np.concatenate([thin_indices(a, F.max_points) for a in (mean, upper, lower)]))
        x = f[idx].astype(np.float32)
        color = COLORS[ci % 8]
        fig.add_trace(go.Scatter(x=x, y=upper[idx].astype(np.float32), mode="lines", line=dict(width=0),
                                 showlegend=False, legendgroup=ctrl, hoverinfo="skip"))
        rgb = tuple(int(color[i:i + 2], 16) for i in (1, 3, 5))
        fig.add_trace(go.Scatter(x=x, y=lower[idx].astype(np.float32), mode="lines", line=dict(width=0),
                                 fill="tonexty", fillcolor=f"rgba({rgb[0]},{rgb[1]},{rgb[2]},0.22)",
                                 name=f"{ctrl}: mean ± variance", legendgroup=ctrl, hoverinfo="skip"))
        fig.add_trace(go.Scatter(x=x, y=mean[idx].astype(np.float32), mode="lines", line=dict(color=color, width=2),
                                 name=f"{ctrl}: mean of {len(runs)} runs", legendgroup=ctrl))
        gains = sorted({g for r in runs for g in r.gains})
        granges = ", ".join(f"{g} ∈ [{_fmt_num(min(r.gains[g] for r in runs if g in r.gains))}, "
                            f"{_fmt_num(max(r.gains[g] for r in runs if g in r.gains))}]" for g in gains)
        notes.append(f"{_esc(ctrl)}: {len(runs)} runs, {runs[0].t.size} samples each over "
                     f"{_fmt_num(float(runs[0].t[0]))}–{_fmt_num(float(runs[0].t[-1]))} s"
                     + (f", gains {granges}" if granges else "")
                     + f"; time-mean of the mean error {_fmt_num(float(mean.mean()))} deg")
    fig.update_layout(title="Fig. 2: norm of the rotation tracking error against chirp frequency")
    fig.update_xaxes(title_text="chirp frequency f0 + k t [Hz]")
    fig.update_yaxes(title_text="|rotation error| [deg]")
    cap = ("Bundle <code>fig2</code>: per run the rotation-error norm [rad, shown in deg] at each sample. Solid: "
           "mean over the runs at each sample; band: mean ± variance (in deg², as in the paper's Fig. 2). "
           + "; ".join(notes) + "." + (f" {_esc(fig2.note)}" if fig2.note else ""))
    return F.html(fig, "fig-fig2") + _caption(cap)


# --------------------------------------------------------------------------------------------
# STABLE-RANGE: static SVG
# --------------------------------------------------------------------------------------------

_SEQ = ((0.267, 0.005, 0.329), (0.229, 0.322, 0.546), (0.128, 0.567, 0.551), (0.369, 0.789, 0.383),
        (0.993, 0.906, 0.144))  # viridis stops


def _seq_color(u: float) -> str:
    u = min(1.0, max(0.0, u)) * (len(_SEQ) - 1)
    i = min(int(u), len(_SEQ) - 2)
    a, b, w = _SEQ[i], _SEQ[i + 1], u - i
    return "#" + "".join(f"{int(round(255 * (x + (y - x) * w))):02x}" for x, y in zip(a, b))


def _value_to_pos(values: np.ndarray, v: float, x0: float, cell: float) -> float:
    """Pixel of gain value ``v`` on an axis whose cell i (width ``cell``) is centred on values[i]."""
    idx = np.arange(values.size, dtype=float)
    if values.size == 1:
        pos = 0.0 if v == values[0] else (-0.5 if v < values[0] else 0.5)
    elif v < values[0]:
        pos = (v - values[0]) / (values[1] - values[0])
    elif v > values[-1]:
        pos = values.size - 1 + (v - values[-1]) / (values[-1] - values[-2])
    else:
        pos = float(np.interp(v, values, idx))
    pos = min(max(pos, -0.5), values.size - 0.5)
    return x0 + (pos + 0.5) * cell


def _cell_fill(stable: bool, m: float, lo: float, hi: float) -> str:
    if not stable:
        return "#c0392b"
    if not math.isfinite(m) or not math.isfinite(lo):
        return "#4caf50"
    return _seq_color(0.5 if hi <= lo else (m - lo) / (hi - lo))


def _legend_svg(x: float, y: float, lo: float, hi: float, label: str, has_margin: bool, gid: str) -> str:
    parts = [f'<rect x="{x}" y="{y}" width="14" height="14" fill="#c0392b"/>'
             f'<text x="{x + 20}" y="{y + 11}">unstable (×)</text>']
    if has_margin:
        stops = "".join(f'<stop offset="{i / 4:.2f}" stop-color="{_seq_color(i / 4)}"/>' for i in range(5))
        parts.append(f'<defs><linearGradient id="{gid}">{stops}</linearGradient></defs>'
                     f'<rect x="{x + 120}" y="{y}" width="120" height="14" fill="url(#{gid})"/>'
                     f'<text x="{x + 120}" y="{y + 28}">{_esc(_fmt_num(lo))}</text>'
                     f'<text x="{x + 240}" y="{y + 28}" text-anchor="end">{_esc(_fmt_num(hi))}</text>'
                     f'<text x="{x + 250}" y="{y + 11}">stable: {_esc(label or "margin")}</text>')
    else:
        parts.append(f'<rect x="{x + 120}" y="{y}" width="14" height="14" fill="#4caf50"/>'
                     f'<text x="{x + 140}" y="{y + 11}">stable</text>')
    parts.append(f'<rect x="{x}" y="{y + 36}" width="22" height="12" fill="none" stroke="#000" stroke-width="2.5" '
                 f'stroke-dasharray="6 3"/><text x="{x + 28}" y="{y + 46}">the paper\'s stable range (Sec. IV B)</text>')
    return "".join(parts)


def svg_stable_map_2d(g: StableGrid2D, paper: Mapping[str, tuple[float, float]]) -> str:
    """Heat map of the task-based scan: c0 along x, c1 along y, the paper's rectangle outlined."""
    cell = max(14.0, min(44.0, 520.0 / max(g.c0.size, g.c1.size)))
    x0, y0 = 70.0, 20.0
    W, H = g.c0.size * cell, g.c1.size * cell
    margin = g.margin if g.margin is not None else np.full(g.stable.shape, np.nan)
    ok = g.stable & np.isfinite(margin)
    lo, hi = (float(margin[ok].min()), float(margin[ok].max())) if ok.any() else (math.nan, math.nan)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" class="heat" width="{max(x0 + W + 20, 640):.0f}" '
             f'height="{y0 + H + 130:.0f}" font-size="11" font-family="system-ui, sans-serif">']
    for i, c0 in enumerate(g.c0):
        for j, c1 in enumerate(g.c1):
            x, y = x0 + i * cell, y0 + (g.c1.size - 1 - j) * cell
            st, m = bool(g.stable[i, j]), float(margin[i, j])
            tip = f"c0 = {_fmt_num(float(c0))}, c1 = {_fmt_num(float(c1))}: {'stable' if st else 'UNSTABLE'}"
            if math.isfinite(m):
                tip += f", {g.margin_label or 'margin'} = {_fmt_num(m)}"
            parts.append(f'<rect x="{x:.1f}" y="{y:.1f}" width="{cell:.1f}" height="{cell:.1f}" '
                         f'fill="{_cell_fill(st, m, lo, hi)}" stroke="#fff" stroke-width="1"><title>{_esc(tip)}</title></rect>')
            if not st:
                parts.append(f'<text x="{x + cell / 2:.1f}" y="{y + cell / 2 + 4:.1f}" text-anchor="middle" '
                             f'fill="#fff" font-size="{min(16, cell * 0.6):.0f}">×</text>')
    step0, step1 = max(1, g.c0.size // 12), max(1, g.c1.size // 12)
    for i in range(0, g.c0.size, step0):
        parts.append(f'<text x="{x0 + (i + 0.5) * cell:.1f}" y="{y0 + H + 14:.1f}" text-anchor="middle">'
                     f'{_esc(_fmt_num(float(g.c0[i])))}</text>')
    for j in range(0, g.c1.size, step1):
        parts.append(f'<text x="{x0 - 6:.1f}" y="{y0 + (g.c1.size - 1 - j + 0.5) * cell + 4:.1f}" text-anchor="end">'
                     f'{_esc(_fmt_num(float(g.c1[j])))}</text>')
    parts.append(f'<text x="{x0 + W / 2:.1f}" y="{y0 + H + 32:.1f}" text-anchor="middle" font-size="13">c0</text>'
                 f'<text x="16" y="{y0 + H / 2:.1f}" text-anchor="middle" font-size="13" '
                 f'transform="rotate(-90 16 {y0 + H / 2:.1f})">c1</text>')
    if "c0" in paper and "c1" in paper:
        (a0, b0), (a1, b1) = paper["c0"], paper["c1"]
        xa, xb = _value_to_pos(g.c0, a0, x0, cell), _value_to_pos(g.c0, b0, x0, cell)
        # y grows downwards: c1 = b1 is the top edge
        yb = y0 + H - (_value_to_pos(g.c1, b1, 0.0, cell))
        ya = y0 + H - (_value_to_pos(g.c1, a1, 0.0, cell))
        parts.append(f'<rect class="paper-range" x="{xa:.1f}" y="{yb:.1f}" width="{xb - xa:.1f}" height="{ya - yb:.1f}" '
                     f'fill="none" stroke="#000" stroke-width="2.5" stroke-dasharray="6 3">'
                     f'<title>paper: {a0} &lt; c0 &lt; {b0}, {a1} &lt; c1 &lt; {b1}</title></rect>')
    parts.append(f'<g transform="translate(0 {y0 + H + 48:.0f})">'
                 + _legend_svg(x0, 0, lo, hi, g.margin_label, ok.any(), "jc-grad-2d") + "</g></svg>")
    return "".join(parts)


def svg_stable_map_1d(g: StableGrid1D, paper: Mapping[str, tuple[float, float]]) -> str:
    """Strip of the momentum-based scan over c2, the paper's interval outlined."""
    cell = max(14.0, min(44.0, 640.0 / g.c2.size))
    x0, y0, h = 70.0, 20.0, 34.0
    W = g.c2.size * cell
    margin = g.margin if g.margin is not None else np.full(g.stable.shape, np.nan)
    ok = g.stable & np.isfinite(margin)
    lo, hi = (float(margin[ok].min()), float(margin[ok].max())) if ok.any() else (math.nan, math.nan)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" class="heat" width="{max(x0 + W + 20, 640):.0f}" '
             f'height="{y0 + h + 130:.0f}" font-size="11" font-family="system-ui, sans-serif">']
    for i, c2 in enumerate(g.c2):
        x = x0 + i * cell
        st, m = bool(g.stable[i]), float(margin[i])
        tip = f"c2 = {_fmt_num(float(c2))}: {'stable' if st else 'UNSTABLE'}"
        if math.isfinite(m):
            tip += f", {g.margin_label or 'margin'} = {_fmt_num(m)}"
        parts.append(f'<rect x="{x:.1f}" y="{y0}" width="{cell:.1f}" height="{h}" fill="{_cell_fill(st, m, lo, hi)}" '
                     f'stroke="#fff" stroke-width="1"><title>{_esc(tip)}</title></rect>')
        if not st:
            parts.append(f'<text x="{x + cell / 2:.1f}" y="{y0 + h / 2 + 5:.1f}" text-anchor="middle" fill="#fff" '
                         f'font-size="14">×</text>')
    step = max(1, g.c2.size // 14)
    for i in range(0, g.c2.size, step):
        parts.append(f'<text x="{x0 + (i + 0.5) * cell:.1f}" y="{y0 + h + 14:.1f}" text-anchor="middle">'
                     f'{_esc(_fmt_num(float(g.c2[i])))}</text>')
    parts.append(f'<text x="{x0 + W / 2:.1f}" y="{y0 + h + 32:.1f}" text-anchor="middle" font-size="13">c2</text>')
    if "c2" in paper:
        a, b = paper["c2"]
        xa, xb = _value_to_pos(g.c2, a, x0, cell), _value_to_pos(g.c2, b, x0, cell)
        parts.append(f'<rect class="paper-range" x="{xa:.1f}" y="{y0 - 4}" width="{xb - xa:.1f}" height="{h + 8}" '
                     f'fill="none" stroke="#000" stroke-width="2.5" stroke-dasharray="6 3">'
                     f'<title>paper: {a} &lt; c2 &lt; {b}</title></rect>')
    parts.append(f'<g transform="translate(0 {y0 + h + 48:.0f})">'
                 + _legend_svg(x0, 0, lo, hi, g.margin_label, ok.any(), "jc-grad-1d") + "</g></svg>")
    return "".join(parts)


def _inside(values: np.ndarray, rng: tuple[float, float]) -> np.ndarray:
    return (values > rng[0]) & (values < rng[1])


def _stable_section(s: StableRange) -> str:
    out = []
    if s.task_based is not None:
        g = s.task_based
        txt = ""
        if "c0" in s.paper and "c1" in s.paper:
            inside = np.outer(_inside(g.c0, s.paper["c0"]), _inside(g.c1, s.paper["c1"]))
            txt = (f" Grid points strictly inside the paper's range: {int(inside.sum())}, of which unstable: "
                   f"{int((inside & ~g.stable).sum())}.")
        out.append(f'<figure id="fig-stable-task"><figcaption>Task-based controller: c0 × c1 '
                   f'({g.c0.size} × {g.c1.size} grid), {int(g.stable.sum())} of {g.stable.size} stable.{txt}'
                   f'</figcaption>{svg_stable_map_2d(g, s.paper)}</figure>')
    if s.momentum_based is not None:
        g = s.momentum_based
        txt = ""
        if "c2" in s.paper:
            inside = _inside(g.c2, s.paper["c2"])
            txt = (f" Grid points strictly inside the paper's range: {int(inside.sum())}, of which unstable: "
                   f"{int((inside & ~g.stable).sum())}.")
        out.append(f'<figure id="fig-stable-momentum"><figcaption>Momentum-based controller: c2 ({g.c2.size} values), '
                   f'{int(g.stable.sum())} stable.{txt}</figcaption>{svg_stable_map_1d(g, s.paper)}</figure>')
    ranges = ", ".join(f"{lo:g} &lt; {k} &lt; {hi:g}" for k, (lo, hi) in s.paper.items())
    return "".join(out) + _caption(f"Bundle <code>stable_range</code>. Outlined: the paper's ranges ({ranges}). "
                                   "Hover a cell for its gains and margin.")


# --------------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------------

def _status_badge(status: str) -> str:
    return f'<span class="badge {_esc(status)}">{_esc(status.upper())}</span>'


def _href(path: str, out_dir: Path, base_dir: Path | None) -> str:
    p = Path(path)
    if not p.is_absolute() and base_dir is not None and base_dir.resolve() != out_dir.resolve():
        p = base_dir / p
    if p.is_absolute():
        try:
            return Path(os.path.relpath(p, out_dir)).as_posix()
        except ValueError:
            return p.as_uri()
    return p.as_posix()


def _evidence_index(bundle: ReportBundle) -> dict[str, str]:
    """file name (and stem) -> anchor of the report section that shows it."""
    idx: dict[str, str] = {}
    for label, tr in bundle.traces.items():
        anchor = _anchor("run", label)
        idx[label] = anchor
        if not isinstance(tr, Trace):
            idx[Path(tr).name] = anchor
            idx[Path(tr).stem] = anchor
        if label in bundle.mcap:
            idx[Path(bundle.mcap[label]).name] = anchor
    return idx


def _requirements_table(bundle: ReportBundle, out_dir: Path) -> str:
    idx = _evidence_index(bundle)
    rows = []
    for r in bundle.verdicts.requirements:
        links = []
        for e in r.evidence:
            name = Path(e).name
            links.append(f'<a href="{_esc(_href(e, out_dir, bundle.base_dir))}">{_esc(name)}</a>')
            for key in (name, Path(e).stem):
                if key in idx:
                    links.append(f'<a class="inreport" href="#{idx[key]}">(figures)</a>')
                    break
        rows.append(f'<tr id="{_anchor("req", r.id)}" class="{_esc(r.status)}"><td class="rid">{_esc(r.id)}</td>'
                    f"<td>{_esc(r.title)}</td><td>{_esc(r.source)}</td><td>{fmt_value(r.threshold)}</td>"
                    f"<td>{fmt_value(r.measured)}</td><td>{_status_badge(r.status)}</td>"
                    f'<td class="ev">{" ".join(links) or "—"}</td></tr>')
    return ('<table class="req"><thead><tr><th>ID</th><th>Statement</th><th>Paper source</th><th>Threshold</th>'
            "<th>Measured</th><th>Verdict</th><th>Evidence</th></tr></thead><tbody>" + "".join(rows)
            + "</tbody></table>")


def _exploration_section(e: Exploration, bundle: ReportBundle) -> str:
    head = (f"<p>Examples run: <b>{e.examples_run}</b>" + (f", profile <code>{_esc(e.profile)}</code>" if e.profile else "")
            + (f", seed {e.seed}" if e.seed is not None else "") + ".")
    if e.command:
        head += f" Command: <code>{_esc(e.command)}</code>."
    if e.observations:
        head += f' Observations: <a href="{_esc(e.observations)}">{_esc(Path(e.observations).name)}</a>.'
    head += "</p>"
    if not e.worst_cases:
        return head + '<p class="note">No worst cases recorded.</p>'
    rows = []
    for w in e.worst_cases:
        tr = (f' <a href="#{_anchor("run", w.trace)}">trajectory</a>' if w.trace and w.trace in bundle.traces else "")
        inputs = "<br>".join(f"{_esc(k)} = {fmt_value(v, 120)}" for k, v in w.inputs.items()) or "—"
        rows.append(f"<tr><td>{_esc(w.property)}</td><td>{_esc(w.target)}</td><td>{fmt_value(w.value)}{tr}</td>"
                    f'<td class="inputs">{inputs}</td><td><code class="cmd">{_esc(w.reproduce)}</code></td></tr>')
    return head + ('<table class="explore"><thead><tr><th>Property</th><th>Target</th><th>Worst value</th>'
                   "<th>Inputs</th><th>Reproduce with</th></tr></thead><tbody>" + "".join(rows) + "</tbody></table>")


def _fmu_section(fmus: tuple[FmuCheck, ...]) -> str:
    if not fmus:
        return '<p class="note">No FMU was validated.</p>'
    rows = []
    for f in fmus:
        status = "pass" if not f.problems else "fail"
        probs = "<ul>" + "".join(f"<li>{_esc(p)}</li>" for p in f.problems) + "</ul>" if f.problems else "none"
        sha = f'<code title="{_esc(f.sha256)}">{_esc(f.sha256[:16])}…</code>' if f.sha256 else "—"
        rows.append(f"<tr><td>{_esc(f.name)}</td><td><code>{_esc(f.path)}</code></td><td>{sha}</td>"
                    f"<td>{_status_badge(status)} {len(f.problems)} problem(s)</td><td>{probs}</td></tr>")
    return ('<table class="fmu"><thead><tr><th>FMU</th><th>Path</th><th>sha256</th><th>Validation</th>'
            "<th>Problems</th></tr></thead><tbody>" + "".join(rows) + "</tbody></table>")


def _provenance_section(bundle: ReportBundle) -> str:
    p = bundle.verdicts.provenance
    rows = [("suite version", bundle.verdicts.suite_version), ("git commit", p.git_commit), ("started", p.started),
            ("run duration [s]", _fmt_num(p.duration_s)), ("seed", "—" if p.seed is None else str(p.seed))]
    t = "".join(f"<tr><th>{_esc(k)}</th><td><code>{_esc(v)}</code></td></tr>" for k, v in rows)
    pk = p.packages.items() if isinstance(p.packages, Mapping) else [(x, "") for x in p.packages]
    pkg = "".join(f"<tr><td>{_esc(k)}</td><td><code>{_esc(v)}</code></td></tr>" for k, v in pk)
    fm = "".join(f"<tr><td>{_esc(k)}</td><td><code>{_esc(v)}</code></td></tr>" for k, v in p.fmu_sha256.items())
    return (f'<table class="meta">{t}</table><div class="cols"><div><h4>Packages</h4><table class="meta">{pkg or "<tr><td>—</td></tr>"}'
            f'</table></div><div><h4>FMU checksums (sha256)</h4><table class="meta">{fm or "<tr><td>—</td></tr>"}</table>'
            "</div></div>")


# --------------------------------------------------------------------------------------------
# page
# --------------------------------------------------------------------------------------------

CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;margin:0;color:#222;background:#fafafa}
main{max-width:1280px;margin:0 auto;padding:16px 28px 60px;background:#fff}
h1{font-size:24px;margin:8px 0}h2{border-bottom:2px solid #ddd;padding-bottom:4px;margin-top:36px}
h3{margin-top:28px;font-size:19px}nav a{margin-right:14px}
.verdict{font-size:22px;font-weight:700;padding:14px 18px;border-radius:8px;margin:12px 0}
.verdict.pass{background:#e6f4ea;color:#1e7e34;border:2px solid #1e7e34}
.verdict.fail{background:#fdecea;color:#b02a1a;border:2px solid #b02a1a}
.verdict small{font-weight:400;font-size:14px;color:#333;margin-left:12px}
table{border-collapse:collapse;font-size:13px;margin:8px 0}th,td{border:1px solid #ddd;padding:4px 7px;
vertical-align:top;text-align:left}thead th{background:#f2f2f2}table.req td.rid{font-weight:600;white-space:nowrap}
tr.fail td{background:#fff5f4}.badge{display:inline-block;padding:1px 7px;border-radius:10px;font-weight:700;
font-size:11px;color:#fff}.badge.pass{background:#1e7e34}.badge.fail{background:#b02a1a}.badge.info{background:#5f6b7a}
.caption{font-size:12.5px;color:#444;margin:2px 0 18px}.note{color:#8a5a00;font-size:13px}
code{font-size:12px;background:#f4f4f4;padding:0 3px;border-radius:3px}code.cmd{white-space:pre-wrap;display:block}
.cols{display:flex;gap:40px;flex-wrap:wrap}figure{margin:10px 0}figcaption{font-size:13px;margin-bottom:4px}
table.meta th{background:#f7f7f7;font-weight:600}details{margin:4px 0 10px}section.run{border-top:1px dashed #ccc}
a.inreport{font-size:11px}
"""

JS_ERRORS = ("<script>window.jetcubErrors=[];function jetcubErr(m){window.jetcubErrors.push(String(m));"
             "document.documentElement.setAttribute('data-js-errors',String(window.jetcubErrors.length));}"
             "window.addEventListener('error',function(e){jetcubErr(e.message||e);});"
             "window.addEventListener('unhandledrejection',function(e){jetcubErr(e.reason);});</script>")
JS_DONE = ("<script>window.addEventListener('load',function(){setTimeout(function(){"
           "var d=document.querySelectorAll('.plotly-graph-div');var n=0;d.forEach(function(x){"
           "if(x.classList.contains('js-plotly-plot')&&x.querySelector('svg.main-svg'))n++;});"
           "document.documentElement.setAttribute('data-plots-expected',String(d.length));"
           "document.documentElement.setAttribute('data-plots-rendered',String(n));"
           "if(!document.documentElement.hasAttribute('data-js-errors'))"
           "document.documentElement.setAttribute('data-js-errors','0');},0);});</script>")


def build_report_html(bundle: ReportBundle, out_dir: Path, max_points: int = MAX_POINTS) -> str:
    """The report page as a string (see :func:`render_report`)."""
    from plotly.offline import get_plotlyjs

    F = _Figures(max_points)
    v = bundle.verdicts
    counts = {s: sum(r.status == s for r in v.requirements) for s in ("pass", "fail", "info")}
    cls = "pass" if v.passed else "fail"
    verdict = (f'<div class="verdict {cls}" id="verdict">{"PASS" if v.passed else "FAIL"}: '
               f'{"every requirement passes" if v.passed else str(counts["fail"]) + " requirement(s) fail"}'
               f'<small>{counts["pass"]} pass · {counts["fail"]} fail · {counts["info"]} informational · '
               f'suite {_esc(v.suite_version)} · commit <code>{_esc(v.provenance.git_commit[:12])}</code> · '
               f'{_esc(v.provenance.started)}</small></div>')
    sections: list[tuple[str, str, str]] = [("requirements", "Requirements", _requirements_table(bundle, out_dir))]
    if bundle.traces:
        idx_by_anchor: dict[str, list[str]] = {}
        evidence_index = _evidence_index(bundle)
        for r in v.requirements:
            for e in r.evidence:
                for key in (Path(e).name, Path(e).stem):
                    if key in evidence_index:
                        idx_by_anchor.setdefault(evidence_index[key], []).append(
                            f'<a href="#{_anchor("req", r.id)}">{_esc(r.id)}</a> {_status_badge(r.status)}')
                        break
        runs = []
        for label in _order(bundle.traces):
            tr = bundle.trace(label)
            anchor = _anchor("run", label)
            mcap = _href(bundle.mcap[label], out_dir, bundle.base_dir) if label in bundle.mcap else None
            runs.append(_run_section(label, tr, F, sorted(set(idx_by_anchor.get(anchor, []))), mcap))
        toc = " ".join(f'<a href="#{_anchor("run", lbl)}">{_esc(lbl)}</a>' for lbl in _order(bundle.traces))
        sections.append(("runs", "Simulated runs", f"<p>{toc}</p>" + "".join(runs)))
    if bundle.fig2 is not None:
        sections.append(("fig2", "Fig. 2: task-based vs momentum-based under a chirp", _fig2_section(bundle.fig2, F)))
    if bundle.stable_range is not None:
        sections.append(("stable", "Stable gains (STABLE-RANGE)", _stable_section(bundle.stable_range)))
    if bundle.exploration is not None:
        sections.append(("explore", "Property-based exploration", _exploration_section(bundle.exploration, bundle)))
    if bundle.fmu_validation is not None:
        sections.append(("fmu", "FMU validation", _fmu_section(bundle.fmu_validation)))
    sections.append(("provenance", "Provenance", _provenance_section(bundle)))
    nav = "<nav>" + "".join(f'<a href="#{sid}">{_esc(title)}</a>' for sid, title, _ in sections) + "</nav>"
    body = "".join(f'<section id="{sid}"><h2>{_esc(title)}</h2>{content}</section>' for sid, title, content in sections)
    return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>jetcub verification report — {'PASS' if v.passed else 'FAIL'}</title>"
            f"<style>{CSS}</style>{JS_ERRORS}<script>{get_plotlyjs()}</script></head><body><main>"
            f"<h1>jetcub verification report</h1>{verdict}{nav}{body}"
            f'<p class="caption">Generated from verdicts.json and the results bundle; {F.count} interactive figures '
            f"(at most {max_points} plotted samples per series: bucket minima and maxima).</p>"
            f"</main>{JS_DONE}</body></html>")


def render_report(bundle: ReportBundle | Mapping, out_dir: str | Path, *, max_points: int = MAX_POINTS,
                  name: str = "report.html") -> Path:
    """Write ``out_dir/report.html`` (atomically) and return its path.

    ``bundle``: a :class:`~reports.schema.ReportBundle`, or a results dict as in
    :mod:`reports.schema` (relative paths in it are relative to ``out_dir``; its ``verdicts``
    may be the dict itself or the path of verdicts.json). ``max_points``: plotted samples per
    series (thinning keeps the extremes). Raises :class:`~reports.schema.SchemaError` on bad
    input, naming the field, the value and what was expected."""
    out_dir = Path(out_dir)
    if not isinstance(bundle, ReportBundle):
        bundle = bundle_from_dict(bundle, base_dir=out_dir)
    if max_points < 10:
        raise ValueError(f"max_points = {max_points}: expected at least 10")
    page = build_report_html(bundle, out_dir, max_points)
    return atomic_write_text(out_dir / name, page)
