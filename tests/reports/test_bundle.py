"""reports.schema: the verdicts and results bundle load, round-trip, and bad input is named."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from report_inputs import EXPLORATION, FMU_VALIDATION, STABLE_RANGE

from reports.bundle import bundle_from_dict, bundle_problems, load_bundle, trace_problems, write_results
from reports.trace import Trace
from reports.validation import SchemaError
from reports.verdicts import validate_verdicts, verdicts_problems


@pytest.fixture(scope="module")
def verdicts(results_dir):
    return json.loads((results_dir / "verdicts.json").read_text())


@pytest.fixture(scope="module")
def results(results_dir):
    return json.loads((results_dir / "results.json").read_text())


def test_saved_results_load(results_dir, verdicts):
    b = load_bundle(results_dir / "results.json")
    assert b.verdicts.to_dict() == verdicts
    assert set(b.traces) == {"task1", "hover-momentum"}
    assert b.trace("task1")["t"].size == 101 and isinstance(b.trace("task1"), Trace)
    assert [r.label for r in b.fig2.runs["task-based"]][0].startswith("task-based")
    assert b.stable_range.task_based.stable.shape == (7, 6) and b.stable_range.paper["c2"] == (20.0, 60.0)
    assert b.exploration.worst_cases[0].reproduce.startswith("HYPOTHESIS_PROFILE=explore")
    assert {f.name: len(f.problems) for f in b.fmu_validation} == {"controller": 0, "plant": 1}


def test_write_results_round_trip(tmp_path, results_dir, task1_full):
    b = load_bundle(results_dir / "results.json")
    b.traces["task1-copy"] = task1_full  # an in-memory Trace is saved as <label>.npz
    path = write_results(b, tmp_path)
    again = load_bundle(path)
    assert again.verdicts == b.verdicts
    assert (tmp_path / "task1-copy.npz").is_file()
    np.testing.assert_array_equal(again.trace("task1-copy")["V"], task1_full["V"])
    np.testing.assert_array_equal(again.trace("task1")["T"], b.trace("task1")["T"])
    for ctrl, runs in b.fig2.runs.items():
        for r0, r1 in zip(runs, again.fig2.runs[ctrl]):
            np.testing.assert_array_equal(r0.rot_error_norm, r1.rot_error_norm)
    np.testing.assert_array_equal(again.stable_range.task_based.margin, b.stable_range.task_based.margin)
    assert again.exploration == b.exploration and again.fmu_validation == b.fmu_validation


def _bad_verdicts(base, edit):
    v = copy.deepcopy(base)
    edit(v)
    return v


VERDICT_CASES = {
    "status": (lambda v: v["requirements"][0].update(status="maybe"),
               "verdicts.requirements[0] (TASK1-COM).status: expected one of 'pass', 'fail', 'info', 'error', "
               "'n/a', got str 'maybe'"),
    "passed-inconsistent": (lambda v: v.update(passed=True),
                            "verdicts.passed: is true but requirement(s) STABLE-RANGE have status 'fail' or 'error'"),
    "error-without-reason": (lambda v: v["requirements"][2].update(status="error"),
                             "verdicts.requirements[2] (HOVER-DRIFT).reason: missing "
                             "(required when status is 'error')"),
    "exit-code": (lambda v: v.update(exit_code=0), "verdicts.exit_code: expected 1 (from the statuses"),
    "seed-missing": (lambda v: v["provenance"].pop("seed"), "verdicts.provenance.seed: missing"),
    "duration": (lambda v: v["provenance"].update(duration_s=-1.0),
                 "verdicts.provenance.duration_s: expected a number >= 0.0, got float -1.0"),
    "evidence": (lambda v: v["requirements"][1].update(evidence="task1.npz"),
                 "verdicts.requirements[1] (SV-JW).evidence: expected a list of file paths (strings), "
                 "got str 'task1.npz'"),
    "nan": (lambda v: v["requirements"][0].update(measured=float("nan")),
            "verdicts.requirements[0] (TASK1-COM).measured: expected a JSON value"),
    "duplicate": (lambda v: v["requirements"][1].update(id="TASK1-COM"),
                  "verdicts.requirements[1] (TASK1-COM).id: duplicate requirement id 'TASK1-COM'"),
    "unknown": (lambda v: v.update(verdict="ok"), "verdicts.verdict: unknown field"),
    "packages": (lambda v: v["provenance"].update(packages=3),
                 "verdicts.provenance.packages: expected an object {name: version string} or a list of strings, "
                 "got int 3"),
}


@pytest.mark.parametrize("case", sorted(VERDICT_CASES))
def test_bad_verdicts_are_named(verdicts, case):
    edit, message = VERDICT_CASES[case]
    bad = _bad_verdicts(verdicts, edit)
    assert any(p.startswith(message) for p in verdicts_problems(bad)), verdicts_problems(bad)
    with pytest.raises(SchemaError) as e:
        validate_verdicts(bad)
    assert message in str(e.value)


def test_valid_verdicts_have_no_problems(verdicts):
    assert verdicts_problems(verdicts) == []
    assert validate_verdicts(verdicts).passed is False


def _set(path, value):
    def edit(d):
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = value
    return edit


BUNDLE_CASES = {
    "t-decreasing": (_set(["fig2", "runs", "task-based", 0, "t"], [0.0, 0.02, 0.01]),
                     "results.fig2.runs['task-based'][0].t: expected a strictly increasing list of at least 2 numbers"),
    "err-length": (_set(["fig2", "runs", "task-based", 1, "rot_error_norm"], [0.1, 0.2]),
                   "results.fig2.runs['task-based'][1].rot_error_norm: expected 101 values (one per sample of t)"),
    "err-negative": (_set(["fig2", "runs", "momentum-based", 0, "rot_error_norm"], [-1.0] * 101),
                     "results.fig2.runs['momentum-based'][0].rot_error_norm: expected norms >= 0, got float -1.0"),
    "times-differ": (_set(["fig2", "runs", "task-based", 1, "t"], [0.005 + 0.01 * i for i in range(101)]),
                     "results.fig2.runs['task-based'][1].t: expected the sample times of "
                     "results.fig2.runs['task-based'][0].t"),
    "grid-shape": (_set(["stable_range", "task_based", "stable"], [[True] * 6] * 6),
                   "results.stable_range.task_based.stable: expected shape (7, 6) (len(c0) rows x len(c1) columns)"),
    "grid-order": (_set(["stable_range", "momentum_based", "c2"], [10, 20, 30, 30, 50, 60, 70]),
                   "results.stable_range.momentum_based.c2: expected a strictly increasing list"),
    "grid-bool": (_set(["stable_range", "momentum_based", "stable"], [1, 0, 1, 1, 1, 1, 0]),
                  "results.stable_range.momentum_based.stable: expected a list of booleans"),
    "paper-range": (_set(["stable_range", "paper"], {"c0": [75, 30]}),
                    "results.stable_range.paper.c0: expected [low, high] with low < high, got list [75, 30]"),
    "examples": (_set(["exploration", "examples_run"], "many"),
                 "results.exploration.examples_run: expected an integer, got str 'many'"),
    "worst-trace": (_set(["exploration", "worst_cases", 0, "trace"], "task9"),
                    "results.exploration.worst_cases[0].trace: expected one of the trace labels "
                    "(hover-momentum, task1), got 'task9'"),
    "reproduce": (_set(["exploration", "worst_cases", 0, "reproduce"], ""),
                  "results.exploration.worst_cases[0].reproduce: expected a non-empty string, got str ''"),
    "fmu-problems": (_set(["fmu_validation", "plant", "problems"], "none"),
                     "results.fmu_validation['plant'].problems: expected a list of strings "
                     "(empty when the FMU is valid)"),
    "trace-missing": (_set(["traces", "task2"], "task2.npz"), "results.traces['task2']: trace file "),
    "schema": (_set(["schema"], "jetcub-results/9"),
               "results.schema: expected 'jetcub-results/1', got str 'jetcub-results/9'"),
    "unknown": (_set(["figures"], {}), "results.figures: unknown field"),
    "verdicts-file": (_set(["verdicts"], "nope.json"), "results.verdicts: file "),
}


@pytest.mark.parametrize("case", sorted(BUNDLE_CASES))
def test_bad_bundles_are_named(results, results_dir, case):
    edit, message = BUNDLE_CASES[case]
    bad = copy.deepcopy(results)
    edit(bad)
    problems = bundle_problems(bad, base_dir=results_dir)
    assert any(p.startswith(message) for p in problems), problems
    with pytest.raises(SchemaError, match="invalid results"):
        bundle_from_dict(bad, base_dir=results_dir)


def test_every_problem_is_reported_at_once(results, results_dir):
    bad = copy.deepcopy(results)
    bad["exploration"]["examples_run"] = -3
    bad["stable_range"]["task_based"]["c1"] = [3, 2, 1, 0, -1, -2]
    bad["fig2"]["runs"]["task-based"][0]["frequency_hz"] = "fast"
    problems = bundle_problems(bad, base_dir=results_dir)
    assert len(problems) == 3, problems
    assert bundle_problems(results, base_dir=results_dir) == []


def test_sections_are_optional(results, results_dir):
    slim = {"verdicts": results["verdicts"]}
    b = bundle_from_dict(slim, base_dir=results_dir)
    assert b.fig2 is None and b.stable_range is None and b.traces == {}
    only_c2 = bundle_from_dict({**slim, "stable_range": {"momentum_based": STABLE_RANGE["momentum_based"]}},
                               base_dir=results_dir)
    assert only_c2.stable_range.task_based is None
    assert bundle_from_dict({**slim, "exploration": EXPLORATION, "traces": {"task1": "task1.npz"},
                             "fmu_validation": FMU_VALIDATION}, base_dir=results_dir).exploration.examples_run == 1200


def test_trace_problems_name_the_row(task1_trace):
    assert trace_problems(task1_trace) == []
    bad = Trace(meta={}, rows={**task1_trace.rows, "V": task1_trace["V"][:50]})
    assert trace_problems(bad, "traces['task1']") == [
        "traces['task1'].rows.V: expected first dimension 101 (one entry per sample of t), got array of shape (50,)"]
    assert trace_problems(Trace(meta={}, rows={"V": np.zeros(3)})) == [
        "trace.rows.t: missing (required: the sample time of every control step [s])"]
    assert "strictly increasing" in trace_problems(Trace(meta={}, rows={"t": np.array([0.0, 0.0])}))[0]
