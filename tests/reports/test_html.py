"""reports.html: one self-contained page, verdict first, every displayed number from the inputs."""

from __future__ import annotations

import base64
import copy
import json
import re

import numpy as np
import pytest
from report_inputs import tiled

from reports.bundle import ReportBundle, load_bundle
from reports.html import MAX_POINTS, render_report, thin_indices
from reports.trace import Trace
from reports.validation import SchemaError
from reports.verdicts import validate_verdicts


@pytest.fixture(scope="module")
def report(results_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    bundle = load_bundle(results_dir / "results.json")
    path = render_report(bundle, out)
    return path, path.read_text(encoding="utf-8"), bundle


def figure(page: str, div_id: str) -> tuple[list, dict]:
    """(data, layout) of the plotly figure in div ``div_id`` (parsed from the page's script)."""
    m = re.search(r'Plotly\.newPlot\(\s*"' + re.escape(div_id) + r'",\s*', page)
    assert m, f"no figure {div_id}"
    dec = json.JSONDecoder()
    data, end = dec.raw_decode(page, m.end())
    end = re.compile(r"\s*,\s*").match(page, end).end()
    layout, _ = dec.raw_decode(page, end)
    return data, layout


def values(a) -> np.ndarray:
    """A plotly array: typed ({dtype, bdata}) or a plain list."""
    if isinstance(a, dict):
        return np.frombuffer(base64.b64decode(a["bdata"]), dtype=np.dtype(a["dtype"]).newbyteorder("<"))
    return np.asarray(a, dtype=float)


def test_self_contained_single_file_under_10_MB(report):
    path, page, _ = report
    from plotly.offline import get_plotlyjs

    assert path.name == "report.html" and path.stat().st_size < 10 * 2**20
    js = get_plotlyjs()
    assert page.count(js[:300]) == 1 and js in page  # plotly.js inlined, exactly once
    rest = page.replace(js, "")
    # nothing fetched
    assert not re.search(r'<script[^>]+src=|<link[^>]+href=|<img[^>]+src=|https?://(?!www\.w3\.org/)', rest)
    assert [p.name for p in path.parent.iterdir()] == ["report.html"]  # no temporary left


def test_overall_verdict_first_then_requirement_table(report):
    path, page, bundle = report
    body = page[page.index("<body>"):]
    assert body.index('class="verdict fail"') < body.index('<table class="req"') < body.index('id="runs"')
    assert "FAIL: 1 requirement(s) fail" in body and "2 pass · 1 fail · 0 error · 1 informational · 0 n/a" in body
    for r in bundle.verdicts.requirements:
        row = re.search(r'<tr id="req-' + re.escape(r.id) + r'".*?</tr>', body, re.S).group(0)
        assert r.source in row and f'badge {r.status}' in row
        if isinstance(r.measured, float):
            assert f"{r.measured:.6g}" in row
    task1 = re.search(r'<tr id="req-TASK1-COM".*?</tr>', body, re.S).group(0)
    assert 'href="#run-task1"' in task1
    for name in ("task1.npz", "task1.mcap"):  # relative to the report's folder, pointing at the results folder
        href = re.search(r'href="([^"#]*' + re.escape(name) + ')"', task1).group(1)
        assert (path.parent / href).resolve() == (bundle.base_dir / name).resolve()


def test_every_run_has_the_paper_figures(report):
    _, page, _ = report
    for fig in ("attitude", "com", "thrust", "inputs", "lyapunov", "sigma-ab", "sigma-jw", "residuals"):
        figure(page, f"fig-task1-{fig}")
    assert 'id="run-hover-momentum"' in page and "Momentum-based Lyapunov candidate V_m" in page


def test_plotted_points_are_samples_of_the_trace(report):
    _, page, bundle = report
    tr = bundle.trace("task1")
    data, layout = figure(page, "fig-task1-thrust")
    for k, series in enumerate(data[:4]):
        x, y = values(series["x"]), values(series["y"])
        i = np.searchsorted(tr["t"].astype(np.float32), x)
        np.testing.assert_array_equal(x, tr["t"][i].astype(np.float32))
        np.testing.assert_array_equal(y, tr["T"][i, k].astype(np.float32))
    limits = sorted({round(s["y0"], 9) for s in layout["shapes"]})
    assert limits == sorted(set(tr.meta["T_max"]) | set(tr.meta["T_min"]))


def test_assumption_failure_intervals_are_shaded(tmp_path, task1_trace, results_dir):
    rows = dict(task1_trace.rows)
    rows["assumptions_hold"] = ~rows["bounds_active"] & (rows["residual"] < 1e-2)  # a flag with both values
    tr = Trace(meta=task1_trace.meta, rows=rows)
    page = render_report(ReportBundle(verdicts=load_bundle(results_dir / "results.json").verdicts,
                                      traces={"task1": tr}), tmp_path).read_text()
    hold = rows["assumptions_hold"]
    assert hold.any() and not hold.all()
    _, layout = figure(page, "fig-task1-lyapunov")
    shapes = [s for s in layout.get("shapes", []) if s.get("fillcolor")]
    fail = ~hold
    starts = tr["t"][[k for k in range(hold.size) if fail[k] and (k == 0 or hold[k - 1])]]
    ends = [k for k in range(hold.size) if fail[k] and (k == hold.size - 1 or hold[k + 1])]
    assert len(starts) > 0 and len(shapes) == 2 * len(starts)  # on both subplots (V and V̇)
    np.testing.assert_allclose(sorted({s["x0"] for s in shapes}), starts)
    period = tr["t"][1] - tr["t"][0]
    np.testing.assert_allclose(sorted({s["x1"] for s in shapes}), tr["t"][ends] + period)  # [t_k, t_k+1)
    assert {s["yref"] for s in shapes} == {"y domain", "y2 domain"}
    assert f"hold at {int(hold.sum())} of {hold.size} control steps" in page


def test_no_shading_without_the_assumptions_row(tmp_path, task1_trace, results_dir):
    rows = {k: v for k, v in task1_trace.rows.items() if k != "assumptions_hold"}
    b = ReportBundle(verdicts=load_bundle(results_dir / "results.json").verdicts,
                     traces={"task1": Trace(meta=task1_trace.meta, rows=rows)})
    page = render_report(b, tmp_path).read_text()
    _, layout = figure(page, "fig-task1-lyapunov")
    assert not layout.get("shapes")
    assert "has no row <code>assumptions_hold</code>: no intervals shaded" in page


def test_singular_value_reference_lines_are_the_papers(report):
    _, page, _ = report
    _, layout = figure(page, "fig-task1-sigma-jw")
    assert sorted(s["y0"] for s in layout["shapes"]) == [0.45, 1.15, 1.2]


def test_fig2_mean_and_variance_of_the_runs(report, results_dir):
    _, page, bundle = report
    data, _ = figure(page, "fig-fig2")
    raw = json.loads((results_dir / "results.json").read_text())["fig2"]["runs"]
    by_name = {d["name"]: d for d in data if d.get("name")}
    for ctrl, runs in raw.items():
        E = np.degrees(np.array([r["rot_error_norm"] for r in runs]))
        f = np.array(runs[0]["frequency_hz"])
        mean = by_name[f"{ctrl}: mean of {len(runs)} runs"]
        x, y = values(mean["x"]), values(mean["y"])
        i = np.searchsorted(f.astype(np.float32), x)
        np.testing.assert_allclose(y, E.mean(axis=0)[i], rtol=1e-6, atol=1e-9)
        lower = by_name[f"{ctrl}: mean ± variance"]
        np.testing.assert_allclose(values(lower["y"]), (E.mean(axis=0) - E.var(axis=0))[i], rtol=1e-6, atol=1e-9)


def test_stable_gain_map_outlines_the_papers_ranges(report):
    _, page, _ = report
    svg = page[page.index('id="fig-stable-task"'):page.index('id="fig-stable-momentum"')]
    assert svg.count("<rect") >= 7 * 6 and svg.count('class="paper-range"') == 1
    assert "c0 = 50, c1 = 60: UNSTABLE" in svg and "c0 = 40, c1 = 45: stable, max rotation error [deg] = 22" in svg
    assert "strictly inside the paper&#x27;s range: 6, of which unstable: 1" in svg or \
        "strictly inside the paper's range: 6, of which unstable: 1" in svg
    assert "paper: 30.0 &lt; c0 &lt; 75.0, 30.0 &lt; c1 &lt; 75.0" in svg
    strip = page[page.index('id="fig-stable-momentum"'):]
    assert "c2 = 10: UNSTABLE" in strip and "paper: 20.0 &lt; c2 &lt; 60.0" in strip


def test_exploration_fmu_and_provenance_tables(report):
    _, page, bundle = report
    w = bundle.exploration.worst_cases[0]
    assert "HYPOTHESIS_PROFILE=explore pytest tests/verification -k l1_reduced --hypothesis-seed=7" in page
    assert "Examples run: <b>1200</b>" in page and "-3.5e-10" in page and 'href="#run-task1">trajectory' in page
    assert w.inputs["angle_deg"] == 118.2 and "118.2" in page
    assert "modelDescription.xml: variable &#x27;T&#x27; has no unit" in page
    p = bundle.verdicts.provenance
    for text in (p.git_commit, p.started, "12.5", "1234", "controller.fmu", np.__version__):
        assert text in page


def test_thinning_keeps_extremes_and_only_real_samples():
    rng = np.random.default_rng(0)
    y = rng.standard_normal(20_000)
    y[12_345] = 50.0
    y[777] = -60.0
    y[5000:5010] = np.nan
    i = thin_indices(y, 400)
    assert i.size <= 400 + 2 + 200 and np.all(np.diff(i) > 0)
    assert {0, 19_999, 12_345, 777} <= set(i.tolist()) and np.isnan(y[i]).any()
    assert np.array_equal(thin_indices(y[:300], 400), np.arange(300))


def test_long_runs_are_thinned_and_the_report_stays_small(tmp_path, task1_full, results_dir):
    long = tiled(task1_full, 40)  # 4040 samples per row: a 40 s run's volume
    verdicts = load_bundle(results_dir / "results.json").verdicts
    labels = ["hover", "task1", "task2", "task3", "chirp"]
    b = ReportBundle(verdicts=verdicts, traces={lbl: long for lbl in labels})
    path = render_report(b, tmp_path)
    page = path.read_text()
    data, _ = figure(page, "fig-task2-attitude")
    assert max(values(d["x"]).size for d in data) <= MAX_POINTS + 2
    assert path.stat().st_size < 10 * 2**20, path.stat().st_size


def test_bad_bundle_is_rejected_with_the_field_named(tmp_path, results_dir):
    d = json.loads((results_dir / "results.json").read_text())
    d["verdicts"] = str(results_dir / "verdicts.json")
    d["traces"] = {}
    d["exploration"] = copy.deepcopy(d["exploration"])
    d["exploration"]["worst_cases"][0]["value"] = "low"
    d["exploration"]["worst_cases"][0]["trace"] = None
    with pytest.raises(SchemaError, match=r"results\.exploration\.worst_cases\[0\]\.value: expected a finite number, "
                                          r"got str 'low'"):
        render_report(d, tmp_path)
    assert not (tmp_path / "report.html").exists()


def test_missing_rows_are_said_not_crashed(tmp_path, task1_trace, results_dir):
    rows = {k: v for k, v in task1_trace.rows.items() if k not in ("sv_Jw", "rpy_ref")}
    meta = {"diverged": {"t": 0.42, "reason": "plant state not finite"}}
    b = ReportBundle(verdicts=validate_verdicts(json.loads((results_dir / "verdicts.json").read_text())),
                     traces={"task1": Trace(meta=meta, rows=rows)})
    page = render_report(b, tmp_path).read_text()
    assert "the Trace has no row rpy_ref" in page and "the Trace has no row sv_Jw" in page
    assert "<b>This run diverged</b> at t = 0.42 s: plant state not finite" in page


def test_all_nan_rows_render_quietly(tmp_path, task1_trace, results_dir):
    """Quantities that do not apply (NaN) render as gaps: no warning (RuntimeWarning is an error here)."""
    rows = dict(task1_trace.rows)
    for k in ("com_error", "u2", "sv_Jw", "sv_A_B", "rpy", "T", "u1", "V", "Vdot", "residual", "eq15_residual"):
        rows[k] = np.full(rows[k].shape, np.nan)
    b = ReportBundle(verdicts=load_bundle(results_dir / "results.json").verdicts,
                     traces={"task1": Trace(meta=task1_trace.meta, rows=rows)})
    page = render_report(b, tmp_path).read_text()
    assert "rows V, Vdot are NaN" in page or "V_m" in page
    figure(page, "fig-task1-thrust")


def test_malformed_in_memory_trace_is_named(tmp_path, task1_trace, results_dir):
    bad = Trace(meta={}, rows={**task1_trace.rows, "T": task1_trace["T"][:10]})
    b = ReportBundle(verdicts=load_bundle(results_dir / "results.json").verdicts, traces={"task1": bad})
    with pytest.raises(SchemaError, match=r"traces\['task1'\]\.rows\.T: expected first dimension 101"):
        render_report(b, tmp_path)
    assert not (tmp_path / "report.html").exists()
