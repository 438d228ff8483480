"""The report's plotly figures: the per-run figures (the paper's Figs. 3-7, Lemma 1, feasibility,
residuals) and Fig. 2 (mean ± variance over the chirp runs, the hold-R_d(0) line)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..bundle_sections import Fig2Data
from ..paper import JETCAT_MODELS, PAPER_FIGURES, SV_JW_MEAN, SV_JW_RANGE
from ..trace import Trace
from .common import (
    COLORS,
    PLOT_CONFIG,
    SHADE,
    _anchor,
    _caption,
    _esc,
    _fmt_num,
    _nanmax,
    _nanmean,
    _nanmin,
    _runs,
    _xy,
    fmt_value,
    thin_indices,
)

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


def _time(trace: Trace) -> np.ndarray:
    """The row ``t`` [s] (every checked Trace has it: reports.bundle.trace_problems)."""
    return np.asarray(trace.rows["t"])


def _missing(rows: list[str]) -> str:
    return f'<p class="note">Not shown: the Trace has no row {", ".join(_esc(r) for r in rows)}.</p>'




def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def _fig_attitude(tr: Trace, F: _Figures, label: str) -> str:
    t, rpy, ref = _time(tr), _row(tr, "rpy"), _row(tr, "rpy_ref")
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
    t, e = _time(tr), _row(tr, "com_error")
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
    t, T = _time(tr), _row(tr, "T")
    if T is None:
        return _missing(["T"])
    names = list(tr.meta.get("jet_names") or [f"jet {k}" for k in range(T.shape[1])])
    fig = _figure(1, height=360)
    for k in range(T.shape[1]):
        _line(fig, *_xy(t, T[:, k], F.max_points), names[k] if k < len(names) else f"jet {k}", COLORS[k % 8])
    tmax, tmin = tr.meta.get("T_max"), tr.meta.get("T_min")
    drawn: set[tuple[str, float]] = set()
    for kind, given in (("max", tmax), ("min", tmin)):
        vals = given or []
        for k, v in enumerate(vals):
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
    t, u1, u2 = _time(tr), _row(tr, "u1"), _row(tr, "u2")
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

    t, V, Vd = _time(tr), _row(tr, "V"), _row(tr, "Vdot")
    if V is None or Vd is None or not np.isfinite(V).any():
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
    t, sab, sjw = _time(tr), _row(tr, "sv_A_B"), _row(tr, "sv_Jw")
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
    t = _time(tr)
    series = [(n, lbl) for n, lbl in (("residual", "|σ̄ + A u1 + B̄ u3| (20) [N m/s]"),
                                       ("eq15_residual", "|h_ω − I_0 ω| (15) [kg m²/s]")) if n in tr.rows]
    if not series:
        return ""
    fig = _figure(1, height=300)
    for i, (n, lbl) in enumerate(series):
        y = np.abs(np.asarray(tr.rows[n]).astype(float))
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
    t = _time(tr)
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
    if fig2.hold is not None:
        from controller.paper import CHIRP_F0, CHIRP_K

        ht, he = fig2.hold
        idx = thin_indices(he, F.max_points)
        fig.add_trace(go.Scatter(x=(CHIRP_F0 + CHIRP_K * ht[idx]).astype(np.float32),
                                 y=np.degrees(he[idx]).astype(np.float32), mode="lines",
                                 line=dict(color="#555555", width=1.5, dash="dash"), name="holding R_d(0)"))
        notes.append(f"dashed: the error of holding R_d(0) (time-mean {_fmt_num(float(np.degrees(he).mean()))} deg): "
                     "a baseline that does not beat it does not track")
    fig.update_layout(title="Fig. 2: norm of the rotation tracking error against chirp frequency")
    fig.update_xaxes(title_text="chirp frequency f0 + k t [Hz]")
    fig.update_yaxes(title_text="|rotation error| [deg]")
    cap = ("Bundle <code>fig2</code>: per run the rotation-error norm [rad, shown in deg] at each sample. Solid: "
           "mean over the runs at each sample; band: mean ± variance (in deg², as in the paper's Fig. 2). "
           + "; ".join(notes) + "." + (f" {_esc(fig2.note)}" if fig2.note else ""))
    return F.html(fig, "fig-fig2") + _caption(cap)
