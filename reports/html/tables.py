"""The report's tables: requirements (with evidence links), exploration worst cases, FMU
validation, provenance."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from ..bundle import ReportBundle
from ..bundle_sections import Exploration, FmuCheck
from ..trace import Trace
from .common import _anchor, _esc, _fmt_num, fmt_value

# --------------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------------

def _status_class(status: str) -> str:
    """A CSS class name for a verdict status ('n/a' -> 'na')."""
    return "na" if status == "n/a" else status


def _status_badge(status: str) -> str:
    return f'<span class="badge {_status_class(status)}">{_esc(status.upper())}</span>'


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


def _robustness_cell(rob) -> str:
    """The STL robustness of a verdict's worst spec: ρ with its unit, when (t) and where (run,
    spec); — where no spec states the requirement."""
    if not rob:
        return "—"
    value = rob.get("value")
    unit = rob.get("unit", "") if rob.get("unit") != "1" else ""
    rho = f"{value:+.4g} {unit}".rstrip() if value is not None else rob.get("text") or "not measured"
    when = f" at t = {rob['t']:.2f} s" if rob.get("t") is not None else ""
    where = ", ".join(x for x in (rob.get("task"), rob.get("spec")) if x)
    return (f'<span class="rho" title="{_esc(rob.get("text", ""))}">ρ = {_esc(rho)}{_esc(when)}</span>'
            + (f'<div class="reason">{_esc(where)}</div>' if where else ""))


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
        why = f'<div class="reason">{_esc(r.reason)}</div>' if r.reason and r.reason not in str(r.measured) else ""
        rows.append(f'<tr id="{_anchor("req", r.id)}" class="{_status_class(r.status)}">'
                    f'<td class="rid">{_esc(r.id)}</td>'
                    f"<td>{_esc(r.title)}</td><td>{_esc(r.source)}</td><td>{fmt_value(r.threshold)}</td>"
                    f"<td>{fmt_value(r.measured)}{why}</td><td>{_robustness_cell(r.robustness)}</td>"
                    f"<td>{_status_badge(r.status)}</td>"
                    f'<td class="ev">{" ".join(links) or "—"}</td></tr>')
    return ('<table class="req"><thead><tr><th>ID</th><th>Statement</th><th>Paper source</th><th>Threshold</th>'
            "<th>Measured</th><th>Robustness (STL)</th><th>Verdict</th><th>Evidence</th></tr></thead><tbody>"
            + "".join(rows)
            + "</tbody></table>")


def _exploration_section(e: Exploration, bundle: ReportBundle) -> str:
    head = (f"<p>Examples run: <b>{e.examples_run}</b>"
            + (f", profile <code>{_esc(e.profile)}</code>" if e.profile else "")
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
    cf = p.extra.get("controller_fmu")  # jetcub verify --controller-fmu: the controller FMU under test
    if isinstance(cf, Mapping):
        rows += [(f"controller FMU {k}", str(cf.get(k))) for k in ("file", "modelName", "guid", "generationTool",
                                                                   "sha256") if cf.get(k) is not None]
    t = "".join(f"<tr><th>{_esc(k)}</th><td><code>{_esc(v)}</code></td></tr>" for k, v in rows)
    pk = p.packages.items() if isinstance(p.packages, Mapping) else [(x, "") for x in p.packages]
    pkg = "".join(f"<tr><td>{_esc(k)}</td><td><code>{_esc(v)}</code></td></tr>" for k, v in pk)
    fm = "".join(f"<tr><td>{_esc(k)}</td><td><code>{_esc(v)}</code></td></tr>" for k, v in p.fmu_sha256.items())
    return (f'<table class="meta">{t}</table><div class="cols"><div><h4>Packages</h4>'
            f'<table class="meta">{pkg or "<tr><td>—</td></tr>"}</table></div>'
            f'<div><h4>FMU checksums (sha256)</h4><table class="meta">{fm or "<tr><td>—</td></tr>"}</table>'
            "</div></div>")
