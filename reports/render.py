"""Re-render a report from saved results, without simulating (``jetcub report DIR``).

:func:`render_from_dir` reads ``DIR/results.json`` (the bundle, :mod:`reports.verdicts`, :mod:`reports.bundle`), the
verdicts file it names (default ``DIR/verdicts.json``) and the Trace ``.npz`` files it lists,
and writes ``DIR/report.html``. Without a results.json, it renders the verdicts with every
``DIR/*.npz`` Trace (label = file stem) and no extra figures.
"""

from __future__ import annotations

from pathlib import Path

from .bundle import ReportBundle, load_bundle
from .html import MAX_POINTS, render_report
from .verdicts import load_verdicts


def load_results_dir(directory: str | Path, results_name: str = "results.json",
                     verdicts_name: str = "verdicts.json") -> ReportBundle:
    """The bundle saved in ``directory`` (see module docstring)."""
    d = Path(directory)
    if not d.is_dir():
        raise FileNotFoundError(f"results folder {str(d)!r} does not exist")
    if (d / results_name).is_file():
        return load_bundle(d / results_name)
    if not (d / verdicts_name).is_file():
        raise FileNotFoundError(f"{str(d)!r} holds neither {results_name} nor {verdicts_name}: nothing to render "
                                f"(run `jetcub verify --out {d}` first)")
    verdicts = load_verdicts(d / verdicts_name)
    traces = {p.stem: p.relative_to(d) for p in sorted(d.glob("*.npz"))}
    mcap = {p.stem: p.name for p in sorted(d.glob("*.mcap")) if p.stem in traces}
    return ReportBundle(verdicts=verdicts, traces=dict(traces), mcap=mcap, base_dir=d)


def render_from_dir(directory: str | Path, *, out_dir: str | Path | None = None,
                    max_points: int = MAX_POINTS) -> Path:
    """Re-render ``report.html`` from the results saved in ``directory`` (into ``out_dir``,
    default the same folder); returns its path. Raises FileNotFoundError for a missing folder
    or file, :class:`~reports.validation.SchemaError` for malformed content."""
    bundle = load_results_dir(directory)
    return render_report(bundle, Path(out_dir) if out_dir is not None else Path(directory), max_points=max_points)
