"""Requirements as STL (verification.requirements.stl, verification/specs/*.toml) on real runs (DART,
pinocchio, OSQP): spec loading and its errors, rtamt's robustness against the independent numpy
one, the statuses against the Python figures (passing and failing runs), windows without samples,
the running robustness."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import json
import math
import re

import numpy as np
import pytest

from controller.params import ControllerParams
from controller.references import make_reference
from reports.trace import Trace
from verification.loops.closed_loop import run_closed_loop
from verification.requirements import registry as requirements
from verification.requirements import stl
from verification.requirements import tasks as checks
from verification.requirements.figures import scenario_figures

EXAMPLE = stl.SPEC_DIR / "example_user.toml"


def _run(urdf, scenario, duration, params=None, velocity_offset=None):
    ref = make_reference(scenario)
    initial = None if velocity_offset is None else {"I_v_B": ref.sample(0).I_v_G + np.asarray(velocity_offset)}
    return run_closed_loop(urdf, ref, params or ControllerParams(), duration, initial=initial, record_links=False)


@pytest.fixture(scope="module")
def runs(urdf):
    """Real runs: Task 1 (3 s) passing, and failing TASK1-COM from a 1 m/s start offset; a full
    Task 2 passing, and failing with I_0 frozen at t = 0 (the QP fails from t ≈ 11 s, the plant
    diverges); Task 3 over its turn; a short hover."""
    return {
        "task1": _run(urdf, "task1", 3.0),
        "task1-offset": _run(urdf, "task1", 3.0, velocity_offset=[1.0, 0.0, 0.0]),
        "task2": _run(urdf, "task2", 18.0),
        "task2-frozen-I0": _run(urdf, "task2", 18.0, ControllerParams(I0_refreeze=False)),
        "task3": _run(urdf, "task3", 7.0),
        "hover": _run(urdf, "hover", 1.0),
    }


@pytest.fixture(scope="module")
def paper_specs():
    return stl.load_specs()


@pytest.fixture(scope="module")
def results(runs, paper_specs):
    return {name: stl.evaluate_all(paper_specs, tr) for name, tr in runs.items()}


def _copy(tr: Trace, n: int | None = None, **meta) -> Trace:
    rows = {k: np.array(v[:n] if n is not None else v) for k, v in tr.rows.items()}
    return Trace(meta={**tr.meta, **meta}, rows=rows)


def _by_id(specs):
    return {s.id: s for s in specs}


# --- the spec file --------------------------------------------------------------------------------

def test_paper_specs_state_the_registry_requirements(paper_specs):
    """Every time-domain requirement of the registry is stated, with the registry's title and
    source; spec ids are unique; every threshold is rendered with its numbers."""
    ids = {s.requirement for s in paper_specs}
    assert ids == {"TASK1-COM", "TASK2-COM", "TASK3-COM", "TASK-ATTITUDE", "INPUT-BOUNDS", "THRUST-LIMITS",
                   "RANK-A-BBAR", "SV-JW"}
    assert len({s.id for s in paper_specs}) == len(paper_specs)
    for s in paper_specs:
        r = requirements.BY_ID[s.requirement]
        assert (s.title, s.source) == (r.title, r.source), s.id
        for c in s.constants.values():
            assert f"{c.value:.6g}" in s.threshold, (s.id, s.threshold)
    assert _by_id(paper_specs)["TASK2-COM.recovery"].threshold == \
        "always[RECOVERY_START (12 s), T] (com_error_norm < COM_BOUND (0.06 m))"
    # what a monitor must rebuild from a recording, through the derived signals
    assert _by_id(paper_specs)["THRUST-LIMITS.max"].reads == (("T", "t", "u1", "u1_qp_tol"),
                                                             ("T_max", "duration_s", "period_s", "plant_T_max"))


def _unit_comment(module, attr: str) -> str | None:
    src = inspect.getsource(module)
    m = re.search(rf"^{attr}\s*(?::[^=\n]*)?=[^\n#]*#\s*\[([^\]]+)\]", src, re.MULTILINE)
    return m.group(1) if m else None


def test_constants_have_one_home(paper_specs):
    """paper.toml states no number: every constant names a Python constant, resolves to its
    value, and carries the unit its Python definition documents (``# [unit]``, none = 1)."""
    consts = {c.name: c for s in paper_specs for c in s.file.constants.values()}
    assert consts and all(c.origin != "value" for c in consts.values())
    for c in consts.values():
        module, attr = c.origin.rsplit(".", 1)
        mod = importlib.import_module(module)
        assert c.value == getattr(mod, attr), c.name
        documented = _unit_comment(mod, attr)
        assert c.unit == stl.parse_unit(documented or "1"), (c.name, documented)


def test_a_changed_python_constant_changes_the_spec(monkeypatch, runs):
    """The loader reads the Python constant (its one home): patch it, and the threshold text and
    the robustness follow; the file itself holds no copy that could drift."""
    import controller.paper

    monkeypatch.setattr(controller.paper, "COM_ERROR_BOUND", 0.07)
    spec = _by_id(stl.load_specs())["TASK1-COM.throughout"]
    assert spec.threshold == "always[0, T] (com_error_norm < COM_BOUND (0.07 m))"
    tr = runs["task1"]
    r = stl.evaluate(spec, tr)
    assert r.robustness == pytest.approx(0.07 - np.linalg.norm(tr["com_error"], axis=1).max(), abs=1e-15)
    assert "0.06" not in stl.PAPER_SPECS.read_text().split("[constants]")[1].split("[signals]")[0]


_QUANTITY = re.compile(r"(?<![\w.])\d+(?:\.\d+)?\s*(?:mm|cm|m|ms|s|N/s|N|deg|°|rad|rad/s|kg)(?![\w/])")


def test_no_threshold_in_prose(paper_specs):
    """The file's own prose (description, docs, clause sources) states no quantity: thresholds
    are rendered from the constants. (Titles and sources are the registry's, checked above.)"""
    sfile = paper_specs[0].file
    prose = [sfile.description] + [c.doc for c in sfile.constants.values()] + \
        [sd.doc for sd in sfile.signals.values()] + [t for s in paper_specs for t in (s.doc, s.clause_source)]
    hits = [(p, _QUANTITY.findall(p)) for p in prose if _QUANTITY.search(p)]
    assert not hits, hits


BASE = '''format = 1
[constants]
B = { from = "controller.paper.COM_ERROR_BOUND", unit = "m" }
S = { value = 2.0, unit = "s" }
[signals]
com_error_norm = { from = "norm(com_error)", unit = "m" }
[[requirement]]
id = "USER-1"
title = "a user's requirement"
source = "ours"
  [[requirement.spec]]
  name = "a"
  scenarios = ["task1"]
  signals = { com_error_norm = "m" }
  formula = "always[0, T] (com_error_norm < B)"
'''


def test_a_good_user_file_loads():
    (spec,) = stl.loads_specs(BASE, "user.toml")
    assert spec.id == "USER-1.a" and spec.scenarios == ("task1",) and spec.signals == {"com_error_norm": "m"}
    assert spec.threshold == "always[0, T] (com_error_norm < B (0.06 m))"
    specs = stl.load_specs(EXAMPLE)
    assert {s.requirement for s in specs} == {"USER-HOVER-COM", "USER-TASK1-ATTITUDE", "USER-THRUST-HEADROOM"}


@pytest.mark.parametrize("old,new,line,expected", [
    ("(com_error_norm < B)", "(com_eror_norm < B)", 15,
     "unknown signal or constant 'com_eror_norm' (did you mean com_error_norm?)"),
    ("(com_error_norm < B)", "(rot_error < B)", 15, "the formula reads 'rot_error', which this spec's 'signals'"),
    ('signals = { com_error_norm = "m" }', 'signals = { com_err = "m" }', 14, "unknown signal 'com_err'"),
    ('signals = { com_error_norm = "m" }', 'signals = { com_error_norm = "rad" }', 14,
     "unit mismatch: signal com_error_norm is m, 'signals' says rad"),
    ("(com_error_norm < B)", "(com_error_norm < S)", 15, "unit mismatch in 'com_error_norm < S': m vs s"),
    ('unit = "m" }\n[[', 'unit = "N" }\n[[', 6, "unit mismatch: 'from' = 'norm(com_error)' gives m, 'unit' says N"),
    ("always[0, T]", "always[0, B]", 15, "a window bound is a time in s, got m"),
    ("(com_error_norm < B)", "(com_error_norm < B", 15, "expected ')' closing the parenthesis, found the end"),
    ("always[0, T]", "always[0 T]", 15, "expected ',' between the window's start and end"),
    ("always[0, T] (com_error_norm < B)", "always[0, T] com_error_norm", 15, "'always' needs a formula"),
    ("(com_error_norm < B)", "(com_error_norm < B) and", 15, "the expression ends too early"),
    ("(com_error_norm < B)", "(com_error_norm == B)", 15, "'==' has no useful robustness in a formula"),
    ("always[0, T]", "always[3, 1]", 15, "empty window [3, 1] s: the start is after the end"),
    ("always[0, T]", "always[S, 1]", 15, "empty window [S, 1] = [2, 1] s"),
    ("(com_error_norm < B)", "(com_error_norm < T)", 15, "T (a time of the run) is for windows only"),
    ("controller.paper.COM_ERROR_BOUND", "controller.paper.COM_ERROR_BOUN", 3,
     "controller.paper has no constant 'COM_ERROR_BOUN' (did you mean 'COM_ERROR_BOUND'?)"),
    ("controller.paper.COM_ERROR_BOUND", "os.sep", 3, "'from' must name a constant of the project"),
    ('S = { value = 2.0, unit = "s" }', 'S = { value = 2.0, unit = "deg" }', 4, "unknown unit 'deg'"),
    ("norm(com_error)", "nrm(com_error)", 6, "unknown function 'nrm'"),
    ("norm(com_error)", "norm(com_eror)", 6, "unknown signal 'com_eror'"),
    ('["task1"]', '["task9"]', 13, "unknown scenario 'task9'"),
    ("formula =", "formla =", 15, "unknown key 'formla' (did you mean 'formula'?)"),
    ('name = "a"', 'name = "a', 12, "not valid TOML"),
])
def test_bad_files_name_the_line_the_requirement_and_what_was_expected(tmp_path, old, new, line, expected):
    assert old in BASE
    path = tmp_path / "user.toml"
    path.write_text(BASE.replace(old, new))
    with pytest.raises(stl.SpecError) as exc:
        stl.load_specs(path)
    e = exc.value
    assert e.line == line, str(e)
    assert expected in e.message, str(e)
    assert str(path) in str(e)
    if line >= 12:  # inside the requirement: named
        assert "USER-1" in e.where or e.where == "TOML", str(e)


def test_missing_file_is_a_spec_error(tmp_path):
    with pytest.raises(stl.SpecError, match="cannot read the spec file"):
        stl.load_specs(tmp_path / "nope.toml")


def test_command_line_checks_a_file(tmp_path, capsys):
    assert stl.main([str(stl.PAPER_SPECS)]) == 0
    assert "TASK2-COM.recovery" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace("(com_error_norm < B)", "(com_error_norm < S)"))
    assert stl.main([str(bad)]) == 2
    assert "line 15" in capsys.readouterr().err


# --- evaluation on real runs ------------------------------------------------------------------------

def test_rtamt_equals_numpy_on_real_runs(runs, results):
    """rtamt's discrete-time offline ρ equals the plain-numpy ρ on every spec of both files (the
    user file nests temporal operators) on every run, to 1e-12; the numpy functions alone agree."""
    finite = 0
    user = stl.load_specs(EXAMPLE)
    for name, tr in runs.items():
        for r in results[name] + stl.evaluate_all(user, tr):
            if math.isnan(r.robustness):
                assert r.status in ("error", "fail") and r.reason, (name, r.spec)
                continue
            assert r.status != "error", (name, r.spec, r.reason)
            if math.isinf(r.robustness):
                assert r.robustness == r.robustness_numpy, (name, r.spec)
            else:
                finite += 1
                assert abs(r.robustness - r.robustness_numpy) <= 1e-12 * max(1.0, abs(r.robustness)), (name, r.spec)
    assert finite > 80
    spec = _by_id(user)["USER-TASK1-ATTITUDE.settles"]
    assert stl.rtamt_robustness(spec, runs["task1"]) == stl.numpy_robustness(spec, runs["task1"])


SHAPES = '''format = 1
[constants]
NEG = { value = -0.5, unit = "rad" }
SMALL = { value = 1e-7, unit = "N/s" }
W = { value = 0.25, unit = "s" }
[[requirement]]
id = "USER-SHAPES"
title = "every operator at once"
source = "ours"
  [[requirement.spec]]
  name = "mixed"
  scenarios = ["*"]
  signals = { rpy = "rad", u1 = "N/s", u1_qp = "N/s" }
  formula = """always[W, T - W] ((-rpy[1] > NEG * 2 / 4) and not (abs(u1 - u1_qp) > SMALL * 1000))
               or eventually[0, W * 2] (rpy[0] >= 0.1)"""
  [[requirement.spec]]
  name = "nested"
  scenarios = ["*"]
  signals = { rpy = "rad" }
  formula = "not eventually[0, T] ((rpy[0] > 0.01) -> always[0, W] (rpy[0] < 0.02))"
'''


@pytest.mark.parametrize("name", ["task1", "task2-frozen-I0"])
def test_rtamt_equals_numpy_on_every_operator(runs, name):
    """Negation, ->, nested windows, columns, arithmetic, negative constants, and NaN operands
    (the QP's solution where it failed) under a negation: both evaluators agree."""
    for spec in stl.loads_specs(SHAPES):
        r = stl.evaluate(spec, runs[name])
        assert r.status in ("pass", "fail"), (spec.id, r.reason)
        assert r.robustness == r.robustness_numpy or \
            abs(r.robustness - r.robustness_numpy) <= 1e-12 * max(1.0, abs(r.robustness)), spec.id


def _combined(statuses: list[str]) -> str:
    return "error" if "error" in statuses else ("fail" if "fail" in statuses else "pass")


@pytest.mark.parametrize("name", ["task1", "task1-offset", "task2", "task2-frozen-I0", "task3"])
def test_statuses_equal_the_python_figures(runs, results, paper_specs, name):
    """Every figure of verification.requirements.figures for the run is expressed, and the STL status of its
    specs equals the figure's status; ρ is the figure's own margin."""
    tr = runs[name]
    figs = {f.id: f for f in scenario_figures(tr)}
    by_spec = _by_id(paper_specs)
    expressed: dict[str, list[str]] = {}
    for r in results[name]:
        for fid in by_spec[r.spec].figures:
            if fid in figs:
                expressed.setdefault(fid, []).append(r.status)
    assert set(expressed) == set(figs), set(figs) ^ set(expressed)
    for fid, statuses in expressed.items():
        assert _combined(statuses) == figs[fid].status, (fid, statuses, figs[fid])
    res = {r.spec: r for r in results[name]}
    com = res.get(f"{name.split('-')[0].upper()}-COM.throughout")
    if com is not None and math.isfinite(com.robustness):
        fig = figs[f"{name.split('-')[0].upper()}-COM"]
        assert com.robustness == pytest.approx(fig.bound - fig.measured, abs=1e-15)
        assert com.n_violations == fig.n_violations
        assert [v["t"] for v in com.violations] == [v[0] for v in fig.violations]
    for r in results[name]:
        if r.spec.endswith("-rms") and r.status in ("pass", "fail"):
            fig = next(figs[f] for f in by_spec[r.spec].figures if f in figs)
            assert r.robustness == pytest.approx(fig.bound - fig.measured, abs=1e-15), r.spec


def test_failing_runs_fail_what_they_should(runs, results, paper_specs):
    st = {name: {r.spec: r for r in rs} for name, rs in results.items()}
    assert st["task1"]["TASK1-COM.throughout"].status == "pass"
    off = st["task1-offset"]["TASK1-COM.throughout"]
    assert off.status == "fail" and off.robustness < 0 and off.t_worst is not None and off.unit == "m"
    bad = st["task2-frozen-I0"]
    for sid in ("TASK2-COM.recovery", "INPUT-BOUNDS.no-safe-input", "THRUST-LIMITS.qp-ok"):
        assert bad[sid].status == "fail", (sid, bad[sid])
    # the QP failed: its NaN solution at those steps is excused by the premise, not a violation
    assert bad["INPUT-BOUNDS.u1"].status == "pass" and math.isfinite(bad["INPUT-BOUNDS.u1"].robustness)
    # a run whose plant diverged (where the frozen-I_0 run leaves the flight envelope, it diverges
    # on some machines' rounding and not on others': the trace is cut there and marked, as the loop does)
    frozen = runs["task2-frozen-I0"]
    n = int(np.searchsorted(frozen["t"], 12.0))
    cut = _copy(frozen, n, diverged={"t": float(frozen["t"][n - 1]), "reason": "velocity above 1e4"})
    full = {r.spec: r for r in stl.evaluate_all(paper_specs, cut)}["THRUST-LIMITS.full-length"]
    assert full.status == "fail" and "diverged" in full.reason, full
    whole = bad["THRUST-LIMITS.full-length"]
    if frozen.meta["diverged"] is None:
        assert whole.status == "pass"
    else:
        assert whole.status == "fail" and "diverged" in whole.reason
    doc = json.loads(json.dumps([r.as_dict() for r in results["task2-frozen-I0"]], allow_nan=False))
    safe = next(d for d in doc if d["spec"] == "INPUT-BOUNDS.no-safe-input")
    assert safe["robustness"] is None and safe["robustness_text"].startswith("-inf") and safe["n_violations"] > 0
    # the worst component is named: a joint of the run
    assert st["task2"]["INPUT-BOUNDS.u2"].component in runs["task2"].meta["joint_names"]
    assert st["task2"]["THRUST-LIMITS.max"].component in runs["task2"].meta["jet_names"]


def test_registry_statuses_agree(runs, results):
    """The registry's verdicts (verification.requirements.tasks on the Python figures) and the STL
    requirement statuses agree, for a passing and a failing set of task runs."""
    for names in (("task1", "task2", "task3"), ("task1-offset", "task2-frozen-I0", "task3")):
        tasks = {}
        for n in names:
            tr = runs[n]
            scen = tr.meta["scenario"]
            tasks[scen] = {"figures": [f.as_dict() for f in scenario_figures(tr)], "diverged": tr.meta["diverged"],
                           "simulated_s": float(tr["t"][-1])}
        traces = {runs[n].meta["scenario"]: runs[n] for n in names}
        verdicts = {v.id: v for v in checks.check_task_com(tasks, {}) + [checks.check_task_attitude(tasks, {}),
                    checks.check_input_bounds(tasks, {}), checks.check_thrust_limits(tasks, {})]
                    + checks.check_rank_and_sv(traces, {})}
        stl_results = [r for n in names for r in results[n]]
        for rid, parts in stl.by_requirement(stl_results).items():
            assert stl.requirement_status(parts) == verdicts[rid].status, (names, rid, [(p.spec, p.status)
                                                                                        for p in parts])


def test_nonfinite_values(runs, paper_specs):
    """A NaN violates the predicate it enters (ρ = −inf, at its time) — as the figure fails; with
    nonfinite = "error" (the rank conditions) it makes the spec unmeasurable, as the check does."""
    specs = _by_id(paper_specs)
    tr = _copy(runs["task1"])
    tr.rows["com_error"][100] = np.nan
    tr.rows["sv_A_B"][50, 5] = np.nan
    r = stl.evaluate(specs["TASK1-COM.throughout"], tr)
    fig = next(f for f in scenario_figures(tr) if f.id == "TASK1-COM")
    assert (r.status, fig.status) == ("fail", "fail")
    assert r.robustness == -math.inf and r.t_worst == pytest.approx(1.0)
    rank = stl.evaluate(specs["RANK-A-BBAR.every-step"], tr)
    assert rank.status == "error" and "non-finite" in rank.reason
    assert checks.check_rank_and_sv({"task1": tr}, {})[0].status == "error"


def test_boundary_strictness(runs):
    """ρ = 0 exactly: `<` fails (the bound reached is a violation), `<=` passes (reached, not
    exceeded) — the Python figures' strictness."""
    tr = runs["task1"]
    peak = float(np.linalg.norm(tr["com_error"], axis=1).max())
    text = BASE.replace('S = { value = 2.0, unit = "s" }', f"P = {{ value = {peak!r}, unit = \"m\" }}")
    strict = stl.loads_specs(text.replace("(com_error_norm < B)", "(com_error_norm < P)"))[0]
    loose = stl.loads_specs(text.replace("(com_error_norm < B)", "(com_error_norm <= P)"))[0]
    a, b = stl.evaluate(strict, tr), stl.evaluate(loose, tr)
    assert a.robustness == b.robustness == 0.0
    assert (a.status, b.status) == ("fail", "pass")


def test_a_window_without_samples_is_never_a_pass(runs, paper_specs):
    """Task 2's recovery window on the first 5 s of Task 2: error (not simulated), as the Python
    figure — though rtamt alone pads it with +inf; a fail if the run diverged before it."""
    spec = _by_id(paper_specs)["TASK2-COM.recovery"]
    short = _copy(runs["task2"], 501, duration_s=5.0)
    assert stl.rtamt_robustness(spec, short) == math.inf
    r = stl.evaluate(spec, short)
    assert r.status == "error" and "not simulated" in r.reason and math.isnan(r.robustness)
    fig = next(f for f in scenario_figures(short) if f.id == "TASK2-COM-RECOVERY")
    assert fig.status == "error"
    div = _copy(runs["task2"], 501, diverged={"t": 5.0, "reason": "test"})
    r = stl.evaluate(spec, div)
    fig = next(f for f in scenario_figures(div) if f.id == "TASK2-COM-RECOVERY")
    assert (r.status, fig.status) == ("fail", "fail") and "diverged at t = 5.00 s" in r.reason
    rms = stl.evaluate(_by_id(paper_specs)["TASK-ATTITUDE.task1-rms"], _copy(runs["task1"], 150, duration_s=1.49))
    assert rms.status == "error" and "not simulated" in rms.reason


def test_missing_row_and_wrong_scenario(runs, paper_specs):
    specs = _by_id(paper_specs)
    tr = _copy(runs["task1"])
    del tr.rows["com_error"]
    r = stl.evaluate(specs["TASK1-COM.throughout"], tr)
    assert r.status == "error" and "no row 'com_error'" in r.reason
    assert stl.evaluate(specs["TASK2-COM.peak"], runs["task1"]).status == "n/a"


def test_running_robustness_ends_at_the_offline_value(runs, results, paper_specs):
    """The running (prefix) robustness ends at the offline ρ for every spec; for always-only specs
    it never rises; where rtamt's online monitor defines the same quantity (windows from 0 to the
    run's end) it is equal sample by sample, and rtamt's online value at the horizon is the offline ρ."""
    specs = _by_id(paper_specs)
    for name in ("task1", "task2-frozen-I0"):
        tr = runs[name]
        t, series = stl.running_robustness_all(paper_specs, tr)
        assert t.shape == tr["t"].shape
        for r in results[name]:
            rho = series[r.spec]
            if math.isnan(r.robustness):
                assert np.isnan(rho).all()
                continue
            assert rho[-1] == r.robustness_numpy, (name, r.spec)
            if "eventually" not in specs[r.spec].formula and "T_END" not in specs[r.spec].formula:
                assert np.all(rho[1:] <= rho[:-1]), (name, r.spec)
    tr = runs["task1"]
    for sid in ("TASK1-COM.throughout", "INPUT-BOUNDS.u1", "THRUST-LIMITS.max"):
        _, online = stl.rtamt_online(specs[sid], tr)
        _, rho = stl.running_robustness(specs[sid], tr)
        np.testing.assert_array_equal(online, rho, err_msg=sid)
    for sid in ("TASK-ATTITUDE.task1-bounded", "TASK-ATTITUDE.task1-rms"):
        _, online = stl.rtamt_online(specs[sid], tr)
        assert online[-1] == stl.evaluate(specs[sid], tr).robustness, sid


def test_running_robustness_is_the_robustness_of_each_prefix(runs):
    """The running series at sample k is rtamt's offline ρ of the run cut after sample k (nested
    operators: the general path)."""
    tr = runs["task1"]
    for spec in [s for s in stl.load_specs(EXAMPLE) if s.requirement == "USER-TASK1-ATTITUDE"]:
        _, rho = stl.running_robustness(spec, tr)
        for k in (1, 60, 149, 230, len(tr["t"]) - 1):
            assert rho[k] == stl.rtamt_robustness(spec, _copy(tr, k + 1)), (spec.id, k)


def test_evaluation_is_fast_enough(results):
    """Measured, not a benchmark: evaluating every paper spec on a full Task 2 (1801 samples)."""
    total = sum(r.seconds for r in results["task2"])
    assert total < 20.0, total


# --- the package, the registry's threshold text, results as JSON --------------------------------------

def test_the_package_keeps_the_public_api_in_small_modules():
    """stl is a package of modules of at most ~500 lines; the names callers use are its own."""
    from pathlib import Path

    pkg = Path(stl.__file__).parent
    sizes = {p.name: len(p.read_text().splitlines()) for p in pkg.glob("*.py")}
    assert len(sizes) >= 8 and max(sizes.values()) <= 520, sizes
    for name in stl.__all__:
        assert hasattr(stl, name), name
    assert stl.PAPER_SPECS.is_file() and stl.PAPER_SPECS.parent == stl.SPEC_DIR


def test_the_registry_threshold_is_rendered_from_the_spec(paper_specs):
    """Every requirement the suite's file states has its registry threshold rendered from the
    formulas and the constants' values (no number typed twice); informational specs do not count."""
    assert set(requirements.STL_REQUIREMENTS) == {s.requirement for s in paper_specs}
    for rid in requirements.STL_REQUIREMENTS:
        thr = requirements.BY_ID[rid].threshold
        assert stl.requirement_threshold(paper_specs, rid) in thr, rid
        for s in paper_specs:
            if s.requirement == rid and not s.informational:
                assert s.threshold in thr and all(f"{c.value:.6g}" in thr for c in s.constants.values()), s.id
    assert "task1-bounded" not in requirements.BY_ID["TASK-ATTITUDE"].threshold
    assert requirements.BY_ID["TASK1-COM"].threshold == (
        "throughout: always[0, T] (com_error_norm < COM_BOUND (0.06 m)); full-length: always[T, T] (plant_alive > 0)")
    with pytest.raises(KeyError):
        stl.requirement_threshold(paper_specs, "L1-CLOSED-LOOP")


def test_a_result_survives_its_json_form(results):
    """SpecResult.as_dict -> JSON -> from_dict keeps status, ρ (±inf and NaN included), unit and time."""
    rs = results["task2-frozen-I0"]
    assert {math.isinf(r.robustness) for r in rs} == {True, False}
    for r in rs:
        back = stl.SpecResult.from_dict(json.loads(json.dumps(r.as_dict(), allow_nan=False)))
        assert (back.spec, back.status, back.unit, back.t_worst, back.n_violations) == \
            (r.spec, r.status, r.unit, r.t_worst, r.n_violations)
        assert back.robustness == r.robustness or (math.isnan(back.robustness) and math.isnan(r.robustness))


def test_the_robustness_summary_is_the_worst_spec(results):
    """The worst status first (error, fail, pass), then the smallest ρ; informational and n/a
    results do not count; None when nothing was judged."""
    fail = [r for r in results["task2-frozen-I0"] if r.requirement == "INPUT-BOUNDS"]
    s = stl.robustness_summary(fail)
    worst = next(r for r in fail if r.spec == s["spec"])
    assert worst.status == "fail" and s["task"] == "task2" and s["text"].startswith("-inf") and s["value"] is None
    ok = [r for r in results["task1"] if r.requirement == "TASK1-COM"]
    s = stl.robustness_summary(ok)
    assert s["spec"] == "TASK1-COM.throughout" and s["unit"] == "m" and s["value"] > 0 and s["t"] is not None
    errored = dataclasses.replace(ok[0], status="error", robustness=math.nan, reason="no row 'com_error'")
    s = stl.robustness_summary(ok + [errored])
    assert s["value"] is None and s["text"] == "not measured: no row 'com_error'"
    info = [r for r in results["task1"] if r.informational]
    assert info and stl.robustness_summary(info) is None


# --- the verdicts: the STL evaluation authoritative, the Python figures the cross-check ----------------

def _summaries(runs, names, sources=()):
    """Run summaries as the worker makes them (figures and STL results), and the Traces."""
    from verification.pipeline.campaign import Job, summarize

    tasks, traces = {}, {}
    for n in names:
        tr = _copy(runs[n])
        scen = tr.meta["scenario"]
        tasks[scen] = summarize(tr, Job("task", scen, scen, duration=float(tr.meta["duration_s"]), specs=sources))
        traces[scen] = tr
    return tasks, traces


def _python_verdicts(tasks, traces):
    return (checks.check_task_com(tasks, {})
            + [checks.check_task_attitude(tasks, {}), checks.check_input_bounds(tasks, {}),
               checks.check_thrust_limits(tasks, {})]
            + checks.check_rank_and_sv(traces, {}))


@pytest.fixture(scope="module")
def summaries(runs):
    return {"passing": _summaries(runs, ("task1", "task2", "task3")),
            "failing": _summaries(runs, ("task1-offset", "task2-frozen-I0", "task3"))}


@pytest.mark.parametrize("which", ["passing", "failing"])
def test_the_move_to_stl_changed_no_status(summaries, which):
    """The verdicts jetcub verify gives (stl_verdicts.merge: the STL status) equal the statuses
    the Python figures give, requirement by requirement, on real passing and failing runs; each
    carries the robustness of its worst spec, with the sign of its verdict."""
    from reports.verdicts import validate_verdicts
    from verification.requirements import stl_verdicts

    tasks, traces = summaries[which]
    python = _python_verdicts(tasks, traces)
    merged = stl_verdicts.merge(python, tasks)
    assert [v.id for v in merged] == [v.id for v in python]
    statuses = {}
    for p, m in zip(python, merged):
        assert m.status == p.status == m.details["stl_status"], (m.id, p.status, m.reason)
        rob = m.robustness
        assert rob["spec"].split(".")[0] == m.id and rob["task"] in tasks, rob
        assert rob["value"] is None or (rob["value"] >= 0 if m.status == "pass" else rob["value"] <= 0), (m.id, rob)
        statuses[m.id] = m.status
    if which == "passing":
        assert set(statuses.values()) == {"pass"}
    else:
        assert {k for k, s in statuses.items() if s == "fail"} == {"TASK1-COM", "TASK2-COM", "TASK-ATTITUDE",
                                                                    "INPUT-BOUNDS", "THRUST-LIMITS"}
        com = next(v for v in merged if v.id == "TASK1-COM").robustness
        fig = next(f for f in tasks["task1"]["figures"] if f["id"] == "TASK1-COM")
        assert com["value"] == pytest.approx(fig["bound"] - fig["measured"], abs=1e-15) and com["t"] is not None
    doc = requirements.verdicts_document(merged, PROV, "test")
    validate_verdicts(json.loads(json.dumps(doc, allow_nan=False)))  # the schema accepts the robustness fields


PROV = {"git_commit": "x", "packages": {}, "fmu_sha256": {}, "seed": 1, "started": "now", "duration_s": 1.0}


def test_a_disagreement_or_a_missing_evaluation_is_an_error(summaries):
    """If the Python figures and the STL evaluation disagree, the verdict is an error naming both;
    a run summary without STL results makes every STL requirement it concerns an error."""
    import copy

    from verification.requirements import stl_verdicts

    tasks, traces = summaries["passing"]
    bad = copy.deepcopy(tasks)
    next(f for f in bad["task1"]["figures"] if f["id"] == "TASK1-COM")["status"] = "fail"
    merged = {v.id: v for v in stl_verdicts.merge(_python_verdicts(bad, traces), bad)}
    v = merged["TASK1-COM"]
    assert v.status == "error" and "the STL evaluation says pass" in v.reason and "Python figures say fail" in v.reason
    assert merged["TASK3-COM"].status == "pass"
    del bad["task3"]["stl"]
    merged = {v.id: v for v in stl_verdicts.merge(_python_verdicts(tasks, traces), bad)}
    assert merged["TASK3-COM"].status == "error" and "no STL results" in merged["TASK3-COM"].reason
    assert merged["THRUST-LIMITS"].status == "error" and merged["TASK2-COM"].status == "pass"


def test_user_requirements_become_rows_of_their_own(runs, tmp_path):
    """A user's spec file: its requirements are verdicts with their own ids (the registry's id
    check accepts them through extra_requirement), judged in the worker beside the suite's; one
    that applies to no run of jetcub verify is an error, never a pass."""
    from verification.requirements import stl_verdicts

    specs, sources = stl_verdicts.read_spec_files([EXAMPLE])
    tasks, _ = _summaries(runs, ("task1", "task2", "task3"), sources)
    vs = {v.id: v for v in stl_verdicts.spec_verdicts(specs, tasks, {"task1": ["traces/task1.npz"]})}
    assert set(vs) == {"USER-HOVER-COM", "USER-TASK1-ATTITUDE", "USER-THRUST-HEADROOM"}
    assert vs["USER-HOVER-COM"].status == "error" and "nothing to judge" in vs["USER-HOVER-COM"].reason
    att = vs["USER-TASK1-ATTITUDE"]
    direct = {r.spec: r for r in stl.evaluate_all(specs, runs["task1"])}
    assert att.status == stl.requirement_status([direct["USER-TASK1-ATTITUDE.settles"],
                                                 direct["USER-TASK1-ATTITUDE.recovers"]])
    assert att.evidence == ["traces/task1.npz"] and "settles" in att.measured and "ρ = " in att.measured
    head = vs["USER-THRUST-HEADROOM"]
    assert head.robustness["task"] in ("task1", "task2", "task3") and head.robustness["unit"] == "N"
    d = head.as_dict()
    assert d["threshold"] == "always (thrust_headroom >= HEADROOM (5 N))" and d["title"].startswith("Every jet")
    doc = requirements.verdicts_document(list(vs.values()), PROV, "test")
    assert [r["id"] for r in doc["requirements"][-3:]] == list(vs)  # after the registry's, in the file's order
    with pytest.raises(ValueError, match="registered"):
        requirements.Verdict("USER-HOVER-COM", "pass", "x")  # not without its requirement
    with pytest.raises(ValueError, match="suite's own"):
        requirements.extra_requirement("TASK1-COM", "t", "s", "x")


@pytest.mark.parametrize("text,expected,line", [
    (BASE + BASE.split("[[requirement]]")[1].join(["\n[[requirement]]", ""]), "is stated twice", 18),
    (BASE.replace('id = "USER-1"', 'id = "TASK1-COM"'), "TASK1-COM is one of the suite's own requirements", 8),
])
def test_user_files_cannot_reuse_ids(tmp_path, text, expected, line):
    """An id names one requirement: stated twice (in a file or across files) or one of the
    suite's is a SpecError naming the file and the line."""
    from verification.requirements import stl_verdicts

    path = tmp_path / "u.toml"
    path.write_text(text)
    with pytest.raises(stl.SpecError) as exc:
        stl_verdicts.read_spec_files([path])
    assert expected in exc.value.message and exc.value.line == line, str(exc.value)
    other = tmp_path / "v.toml"
    other.write_text(BASE)
    with pytest.raises(stl.SpecError, match="also stated in"):
        stl_verdicts.read_spec_files([other, other])
    with pytest.raises(stl.SpecError, match="evaluates the suite's spec file anyway"):
        stl_verdicts.read_spec_files([stl.PAPER_SPECS])
    assert stl_verdicts.read_spec_files([stl.PAPER_SPECS], reserved=False)[0]


def test_rows_the_controller_does_not_output_are_not_applicable(runs):
    """A spec reading a row the controller under test does not output (Trace meta absent_rows,
    a foreign controller FMU) is n/a, naming the output; a requirement whose every spec is n/a is
    n/a — as the Python figures say — and never a pass; a row missing for any other reason stays
    an error."""
    from verification.pipeline.campaign import Job, summarize
    from verification.requirements import stl_verdicts

    tr = _copy(runs["task1"])
    qp_rows = ("u1_qp", "u2_qp", "u1_qp_tol", "u2_qp_tol", "qp_status")
    for row in qp_rows:
        del tr.rows[row]
    tr.meta["absent_rows"] = {row: f"{row}_out" for row in qp_rows}
    res = [r for r in stl.evaluate_all(stl.load_specs(), tr) if r.requirement == "INPUT-BOUNDS"]
    assert {r.status for r in res} == {"n/a"} and "the controller under test has no output" in res[0].reason
    assert stl.requirement_status(res) == "n/a" and stl.robustness_summary(res) is None
    summary = summarize(tr, Job("task", "task1", "task1", duration=3.0))
    python = checks.check_input_bounds({"task1": summary, "task2": summary, "task3": summary}, {})
    assert python.status == "n/a"
    (merged,) = stl_verdicts.merge([python], {"task1": summary}, expected=("task1",))
    assert merged.status == "n/a" and merged.reason and merged.robustness is None
    del tr.meta["absent_rows"]
    res = [r for r in stl.evaluate_all(stl.load_specs(), tr) if r.requirement == "INPUT-BOUNDS"]
    assert stl.requirement_status(res) == "error" and "no row" in res[0].reason


def test_or_zero_reads_a_row_or_zeros_where_the_controller_states_none(runs):
    """or_zero(row, like): the row; zeros shaped like ``like`` where the Trace meta says the
    controller does not output it (a controller without a QP states no tolerance: THRUST-LIMITS
    is judged with 0, as the Python figures do); a row missing otherwise is an error; the first
    argument must be a Trace row."""
    spec = _by_id(stl.load_specs())["THRUST-LIMITS.max"]
    tr = _copy(runs["task1"])
    base = stl.evaluate(spec, tr)
    del tr.rows["u1_qp_tol"]
    assert stl.evaluate(spec, tr).status == "error"
    tr.meta["absent_rows"] = {"u1_qp_tol": "qp_u1_tol_<jet>"}
    r = stl.evaluate(spec, tr)
    T_cmd = tr["T"] + tr["u1"] * tr.meta["period_s"]
    assert r.status == base.status == "pass"
    assert r.robustness == pytest.approx(float(np.min(np.asarray(tr.meta["plant_T_max"]) - T_cmd)), abs=1e-12)
    bad = BASE.replace('com_error_norm = { from = "norm(com_error)", unit = "m" }',
                       'com_error_norm = { from = "or_zero(norm(com_error), T)", unit = "m" }')
    with pytest.raises(stl.SpecError, match=r"or_zero\(row, like\): the first argument is a Trace row"):
        stl.loads_specs(bad)
