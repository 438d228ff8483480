"""The report page: :func:`render_report` assembles the sections into one self-contained file."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from ..atomic import atomic_write_text
from ..bundle import ReportBundle, bundle_from_dict
from .common import MAX_POINTS, _anchor, _esc, _order
from .figures import _fig2_section, _Figures, _run_section
from .margins import _margins_section
from .mutants import _mutants_section
from .stable_svg import _stable_section
from .tables import (
    _evidence_index,
    _exploration_section,
    _fmu_section,
    _href,
    _provenance_section,
    _requirements_table,
    _status_badge,
)


def _asset(name: str) -> str:
    """A file shipped with this package (report.css, report_errors.js, report_done.js)."""
    from importlib.resources import files

    return files(__package__).joinpath(name).read_text(encoding="utf-8")


#: the page's style sheet and its two scripts: one collects JavaScript errors (the browser test
#: reads them), one counts the rendered plots once the page has loaded
CSS = _asset("report.css")
JS_ERRORS = "<script>" + _asset("report_errors.js").strip() + "</script>"
JS_DONE = "<script>" + _asset("report_done.js").strip() + "</script>"


def build_report_html(bundle: ReportBundle, out_dir: Path, max_points: int = MAX_POINTS) -> str:
    """The report page as a string (see :func:`render_report`)."""
    from plotly.offline import get_plotlyjs

    F = _Figures(max_points)
    v = bundle.verdicts
    counts = {s: sum(r.status == s for r in v.requirements) for s in ("pass", "fail", "info", "error", "n/a")}
    code = v.exit_code
    cls, word = {0: ("pass", "PASS"), 1: ("fail", "FAIL"), 3: ("error", "ERROR")}[code]
    what = {0: "every requirement passes",
            1: f"{counts['fail']} requirement(s) fail",
            3: f"{counts['error']} requirement(s) could not be measured"
               + (f", {len(v.outputs_failed)} output(s) failed" if v.outputs_failed else "")
               + (f"; {counts['fail']} fail" if counts["fail"] else "")}[code]
    verdict = (f'<div class="verdict {cls}" id="verdict">{word}: {what}'
               f'<small>{counts["pass"]} pass · {counts["fail"]} fail · {counts["error"]} error · '
               f'{counts["info"]} informational · {counts["n/a"]} n/a · '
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
    if bundle.mutants is not None:
        sections.append(("mutants", "Mutants: the suite's own power (kill matrix)", _mutants_section(bundle.mutants)))
    if bundle.margins is not None:
        sections.append(("margins", "Robustness margins under imperfections", _margins_section(bundle.margins, F)))
    sections.append(("provenance", "Provenance", _provenance_section(bundle)))
    nav = "<nav>" + "".join(f'<a href="#{sid}">{_esc(title)}</a>' for sid, title, _ in sections) + "</nav>"
    body = "".join(f'<section id="{sid}"><h2>{_esc(title)}</h2>{content}</section>' for sid, title, content in sections)
    return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>jetcub verification report — {word}</title>"
            f"<style>{CSS}</style>{JS_ERRORS}<script>{get_plotlyjs()}</script></head><body><main>"
            f"<h1>jetcub verification report</h1>{verdict}{nav}{body}"
            f'<p class="caption">Generated from verdicts.json and the results bundle; {F.count} interactive figures '
            f"(at most {max_points} plotted samples per series: bucket minima and maxima).</p>"
            f"</main>{JS_DONE}</body></html>")


def render_report(bundle: ReportBundle | Mapping, out_dir: str | Path, *, max_points: int = MAX_POINTS,
                  name: str = "report.html") -> Path:
    """Write ``out_dir/report.html`` (atomically) and return its path.

    ``bundle``: a :class:`~reports.bundle.ReportBundle`, or a results dict as in
    :mod:`reports.verdicts`, :mod:`reports.bundle` (relative paths in it are relative to ``out_dir``; its ``verdicts``
    may be the dict itself or the path of verdicts.json). ``max_points``: plotted samples per
    series (thinning keeps the extremes). Raises :class:`~reports.validation.SchemaError` on bad
    input, naming the field, the value and what was expected."""
    out_dir = Path(out_dir)
    if not isinstance(bundle, ReportBundle):
        bundle = bundle_from_dict(bundle, base_dir=out_dir)
    if max_points < 10:
        raise ValueError(f"max_points = {max_points}: expected at least 10")
    page = build_report_html(bundle, out_dir, max_points)
    return atomic_write_text(out_dir / name, page)
