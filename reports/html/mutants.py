"""The report's kill-matrix section (``jetcub mutants``): mutants × requirements, the score, the
survivors and the requirements that kill nothing. Made from the bundle's ``mutants`` section
(reports/mutants.py) only."""

from __future__ import annotations

from ..mutants import KillMatrix
from .common import _anchor, _caption, _esc

#: cell marks: a requirement that killed the mutant (fail / error), one that did not
_MARK = {"fail": ("✗", "fail", "failed on the mutant: killed it"),
         "error": ("E", "error", "could not be measured on the mutant: killed it")}


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f} %"


def _cell(status: str) -> str:
    mark, cls, what = _MARK.get(status, ("·", "", f"{status} on the mutant"))
    style = {"fail": "background:#fdecea;color:#b02a1a;font-weight:700",
             "error": "background:#fff3e0;color:#c76a00;font-weight:700"}.get(cls, "color:#9aa3ad")
    return f'<td style="text-align:center;{style}" title="{_esc(what)}">{mark}</td>'


def _mutants_section(k: KillMatrix) -> str:
    n = len(k.rows)
    killed = sum(r.killed for r in k.rows)
    survivors = [r for r in k.rows if not r.killed]
    head = (f"<p><b>Mutation score {_pct(k.score)}</b>: {killed} of {n} seeded faults killed by <code>"
            f"{_esc(k.suite)}</code> (a mutant is killed when a requirement that passes on the unmodified code "
            f"fails or errors on it); without the BASELINE rows {_pct(k.score_without_baseline)}"
            + (f"; the campaign took {k.wall_s / 60:.1f} min" if k.wall_s else "") + ".</p>")
    if survivors:
        head += ("<p>Survivors: " + ", ".join(f'<a href="#{_anchor("mutant", r.name)}">{_esc(r.name)}</a>'
                                             for r in survivors) + "</p>")
    if k.kills_nothing:
        head += ("<p>Requirements that kill no mutant: " + ", ".join(_esc(x) for x in k.kills_nothing) + "</p>")
    cols = k.requirements
    th = "".join(f'<th style="writing-mode:vertical-rl;transform:rotate(180deg);font-size:11px">{_esc(c)}</th>'
                 for c in cols)
    rows = []
    for r in k.rows:
        verdict = '<span class="badge pass">KILLED</span>' if r.killed else '<span class="badge fail">SURVIVED</span>'
        why = "; ".join(f"{x.id}: {x.measured}" for x in r.killed_by)
        run = "" if r.run == "ran" else f" ({_esc(r.run)})"
        wall = "—" if r.wall_s is None else f"{r.wall_s:.0f} s"
        rows.append(f'<tr id="{_anchor("mutant", r.name)}"><td class="rid" title="{_esc(r.models)}">{_esc(r.name)}'
                    f'<br><small>{_esc(r.group)} · <code>{_esc(r.file)}</code></small></td>'
                    f'<td>{verdict}{run}</td><td>{wall}</td>'
                    + "".join(_cell(r.statuses.get(c, "")) for c in cols)
                    + f'<td><small>{_esc(r.models)}</small>'
                    + (f'<details><summary>what killed it</summary><small>{_esc(why)}</small></details>' if why else "")
                    + "</td></tr>")
    counts = "".join(f'<td style="text-align:center">{sum(r.statuses.get(c) in _MARK for r in k.rows)}</td>'
                     for c in cols)
    table = (f'<div style="overflow-x:auto"><table class="req"><thead><tr><th>mutant</th><th>verdict</th>'
             f"<th>time</th>{th}<th>the mistake it models</th></tr></thead><tbody>{''.join(rows)}"
             f'<tr><td><b>mutants killed</b></td><td></td><td></td>{counts}<td></td></tr></tbody></table></div>')
    return head + table + _caption("✗: the requirement failed on the mutant; E: it could not be measured (the run "
                                   "crashed, timed out or the check raised); ·: it still passed. Columns: the "
                                   "requirements that pass on the unmodified code (only they can kill).")
