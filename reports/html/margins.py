"""The report's robustness section (bundle ``margins``, :mod:`reports.margins_bundle`): the margins
table (one row per imperfection axis, one column per controller and task), one figure per axis
(the worst figure/bound ratio of every run against the magnitude, the threshold at 1), the random
combinations and the flame-outs."""

from __future__ import annotations

from ..margins_bundle import MarginAxis, MarginChain, Margins
from .common import COLORS, _anchor, _caption, _esc, _fmt_num

#: ratios above this are drawn at it (an unstable run's CoM error can be 1e4 × its bound)
RATIO_CLIP = 3.0
TASK_NAMES = {"task1": "Task 1", "task2": "Task 2", "task3": "Task 3"}


def _mag(a: MarginAxis, x: float | None) -> str:
    if x is None:
        return "—"
    return f"{_fmt_num(float(x))} {a.unit}".strip()


def _cell(a: MarginAxis, ch: MarginChain | None) -> str:
    if ch is None:
        return "<td>—</td>"
    s = ch.status
    tip = _esc(ch.failing or "")
    if s == "margin":
        text = f"{_mag(a, ch.margin)}" + (f" <small>(fails at {_esc(_mag(a, ch.first_fail))})</small>")
    elif s == "holds":
        text = f"≥ {_mag(a, ch.margin)} <small>(whole bracket)</small>"
    elif s == "fails-at-zero":
        text = f"fails at {_mag(a, ch.first_fail)}"
    elif s == "non-monotone":
        again = ", ".join(_mag(a, x.x) for x in ch.samples if x.passed and ch.first_fail is not None
                          and x.x > ch.first_fail)
        text = (f'<span class="status fail">not monotone</span> first fails at {_mag(a, ch.first_fail)}, passes '
                f"again at {_esc(again)}")
    elif s == "nothing-to-keep":
        text = "— <small>(misses its figures without imperfection)</small>"
    else:
        text = '<span class="status error">error</span>'
    judged = ""
    if ch.missed or "STABLE" not in ch.need:
        judged = f'<br><small>judged on {_esc(", ".join(x for x in ch.need if x != "STABLE") or "nothing")}' + (
            "" if "STABLE" in ch.need else " (not stable without imperfection)") + "</small>"
    return f'<td title="{tip}">{text}{judged}</td>'


def _table(m: Margins) -> str:
    cols = [(c, t) for c in m.controllers for t in m.tasks]
    head = "".join(f"<th>{_esc(c)}<br>{_esc(TASK_NAMES.get(t, t))}</th>" for c, t in cols)
    rows = []
    for a in m.axes:
        by = {(ch.controller, ch.task): ch for ch in a.chains}
        bracket = (f"[0, {_fmt_num(a.hi)}] {a.unit}, tol. {_fmt_num(a.tol)}" if a.tol is not None else
                   "{" + ", ".join(_fmt_num(v) for v in (a.values or ())) + "} " + a.unit)
        rows.append(f'<tr><td><a href="#{_anchor("margin", a.name)}">{_esc(a.rid)}</a><br>{_esc(a.title)}'
                    f"<br><small>{_esc(a.symbol)} ∈ {_esc(bracket)}</small></td>"
                    + "".join(_cell(a, by.get(k)) for k in cols) + "</tr>")
    return f'<table class="margins"><thead><tr><th>axis</th>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def _axis_figure(a: MarginAxis, F) -> str:
    import plotly.graph_objects as go

    from .figures import _figure, _hline

    fig = _figure(1, height=300)
    dashes = ("solid", "dot", "dash")
    for ci, ctrl in enumerate(sorted({ch.controller for ch in a.chains})):
        for ti, ch in enumerate(c for c in a.chains if c.controller == ctrl):
            pts = [s for s in ch.samples if s.ratio is not None or s.passed is False]
            if not pts:
                continue
            x = [s.x for s in pts]
            y = [min(RATIO_CLIP, s.ratio) if s.ratio is not None else RATIO_CLIP for s in pts]
            sym = ["circle" if s.passed else ("triangle-up" if (s.ratio is None or s.ratio > RATIO_CLIP) else "x")
                   for s in pts]
            text = [f"{'pass' if s.passed else 'FAIL' if s.passed is False else 'error'}; worst figure/bound "
                    f"{'n/a' if s.ratio is None else _fmt_num(s.ratio)}" for s in pts]
            fig.add_trace(go.Scatter(x=x, y=y, mode="lines+markers", text=text,
                                     name=f"{ctrl} {TASK_NAMES.get(ch.task, ch.task)}",
                                     line=dict(color=COLORS[(2 * ci + ti) % len(COLORS)], width=1.3,
                                               dash=dashes[ti % 3]),
                                     marker=dict(symbol=sym, size=8)))
    _hline(fig, 1.0, "bound (figure = its threshold)", "#d62728")
    fig.update_layout(title=f"{a.rid}: {a.title}")
    fig.update_xaxes(title_text=f"{a.symbol} [{a.unit}]" if a.unit else a.symbol)
    fig.update_yaxes(title_text="worst figure / bound", range=[0, RATIO_CLIP * 1.05])
    return F.html(fig, f"fig-{_anchor('margin', a.name)}")


def _combined(m: Margins) -> str:
    cm = m.combined
    if not cm:
        return ""
    per = ", ".join(f"{_esc(c)} {int(cm['passed'].get(c, 0))}/{sum(r['controller'] == c for r in cm['rows'])}"
                    for c in m.controllers)
    rows = "".join(
        f"<tr><td>{_esc(r['controller'])}</td>"
        f"<td>{_esc(', '.join(f'{k} = {_fmt_num(v)}' for k, v in r['magnitudes'].items()))}"
        f"</td><td>{'pass' if r['passed'] else 'FAIL' if r['passed'] is False else 'error'}</td>"
        f"<td>{_esc(r.get('failing') or '')}</td></tr>" for r in cm["rows"])
    return (f"<h3>Random combinations (MARGIN-COMBINED)</h3><p>{cm['n']} draws of {cm['axes_per_combo']} axes, each "
            f"magnitude within that axis's smallest margin for the controller; meeting every task's figures: {per}.</p>"
            f'<table class="margins"><thead><tr><th>controller</th><th>magnitudes</th><th>all tasks</th>'
            f"<th>what failed</th></tr></thead><tbody>{rows}</tbody></table>")


def _faults(m: Margins) -> str:
    if not m.faults:
        return ""
    rows = []
    for f in m.faults:
        if f.get("error"):
            rows.append(f"<tr><td>{_esc(f['controller'])}</td><td>{_esc(f['jet'])}</td><td colspan=3>"
                        f'<span class="status error">error</span> {_esc(f["error"])}</td></tr>')
            continue
        bounded = ("to the end" if f.get("bounded") else
                   f"not judged (outside the bounds at t = {_fmt_num(f['bounded_until'])} s, before the fault)"
                   if f.get("bounded") is None and f.get("bounded_until") is not None else
                   f"until t = {_fmt_num(f['bounded_until'])} s" if f.get("bounded_until") is not None else "—")
        first = (f"{_esc(f.get('first_requirement'))} ({_esc(f.get('first_figure'))}, t = {_fmt_num(f['first_t'])} s)"
                 if f.get("first_figure") else "none")
        task = (f"{_esc(f['first_task_figure'])} at t = {_fmt_num(f['first_task_t'])} s"
                if f.get("first_task_figure") else "none")
        rows.append(f"<tr><td>{_esc(f['controller'])}</td><td>{_esc(f['jet'])}</td><td>{bounded}</td><td>{first}</td>"
                    f"<td>{task}</td></tr>")
    f0 = m.faults[0]
    return (f"<h3>Flame-outs (FAULT-FLAMEOUT)</h3><p>Each jet's thrust limit drops to 0 N at t = "
            f"{_fmt_num(f0['t_fault'])} s in {_esc(TASK_NAMES.get(f0['task'], f0['task']))}; the controller is not "
            "told. Bounded: rotation error &lt; 90° and CoM error &lt; 1 m.</p>"
            '<table class="margins"><thead><tr><th>controller</th><th>jet</th><th>bounded</th>'
            "<th>first requirement to fail</th><th>first task figure to fail</th></tr></thead>"
            f"<tbody>{''.join(rows)}</tbody></table>")


def _margins_section(m: Margins, F) -> str:
    """The section's HTML (one plotly figure per axis through ``F``)."""
    intro = (f"<p>{'Quick plan' if m.quick else 'Plan'}: {_esc(m.plan)} (seed {m.seed}). Per axis and controller, "
             "the largest magnitude for which each task still meets the figures it meets without imperfection "
             "(TASKn-COM, TASK-ATTITUDE, stability), by a grid then a bisection; the plant flies the imperfect robot, "
             "the controller the nominal model. Hover a cell for what failed just past the margin.</p>")
    figs = "".join(f'<div id="{_anchor("margin", a.name)}">{_axis_figure(a, F)}</div>' for a in m.axes)
    cap = _caption(f"One figure per axis: every magnitude flown, y = the worst measured/bound over the judged figures "
                   f"(≤ 1 passes; drawn at most {RATIO_CLIP:g}: ▲ above it or unstable, × a failure, ● a pass).")
    return intro + _table(m) + figs + cap + _combined(m) + _faults(m)
