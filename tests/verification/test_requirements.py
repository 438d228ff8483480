"""The requirement checks and the verify documents, on real short closed-loop runs."""

from __future__ import annotations

import copy
import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from controller.params import ControllerParams
from controller.references import make_reference
from verification.campaign import fig2_gains, fig2_summary, stable_summary
from verification.closed_loop import run_closed_loop
from verification.requirements import (REQUIREMENTS, check_health, check_rank_and_sv, l1_closed_loop,
                                       verdicts_document)
from verification.scenarios import lemma1_assumptions, scenario_figures
from verification.verify import write_junit


@pytest.fixture(scope="module")
def task1_trace(urdf):
    return run_closed_loop(urdf, make_reference("task1", np.array([0.0, 0.0, 5.0])), ControllerParams(), 2.5,
                           record_links=False)


def test_task1_figures_pass_and_name_the_paper_bounds(task1_trace):
    figs = {f.id: f for f in scenario_figures(task1_trace)}
    assert figs["TASK1-COM"].passed and figs["TASK1-COM"].bound == 0.06
    assert figs["TASK1-ROT-RMS"].passed and figs["TASK1-ROT-RMS"].bound == pytest.approx(math.radians(5))
    assert all(f.passed for f in figs.values()), [f.id for f in figs.values() if not f.passed]


def test_a_tighter_bound_is_reported_with_times_and_values(task1_trace):
    """The same run against a u2 bound of 5°/s: INPUT-U2 fails and lists where, by how much."""
    tr = copy.copy(task1_trace)
    tr.meta = dict(task1_trace.meta, u2_max=math.radians(5.0))
    fig = next(f for f in scenario_figures(tr) if f.id == "INPUT-U2")
    assert not fig.passed and fig.n_violations > 0
    t, value, bound = fig.violations[0]
    assert value > bound and 0.0 <= t <= 2.5
    res = {"task1": {"figures": [f.as_dict() for f in scenario_figures(tr)], "diverged": None, "simulated_s": 2.5}}
    inputs = next(v for v in check_health(res, {}) if v.id == "INPUT-BOUNDS")
    assert inputs.status == "fail" and inputs.n_violations == fig.n_violations


def test_rank_sv_and_lemma1_closed_loop_from_the_trace(task1_trace):
    rank, sv = check_rank_and_sv({"task1": task1_trace}, {})
    ratio = task1_trace["sv_A_B"][:, -1] / task1_trace["sv_A_B"][:, 0]
    assert rank.measured == pytest.approx(ratio.min()) and rank.status == ("pass" if ratio.min() >= 1e-3 else "fail")
    assert sv.measured == pytest.approx(task1_trace["sv_Jw"][:, 2].min())
    assert sv.details["paper_means"] == [1.2, 1.15, 0.45]
    l1 = l1_closed_loop({"task1": task1_trace}, {})
    hold = lemma1_assumptions(task1_trace)
    assert l1.details["per_task"]["task1"]["assumptions_hold"] == int((hold[1:] & hold[:-1]).sum())
    # the verdict is exactly "no increase above tolerance where the assumptions hold"
    V = task1_trace["V"]
    rel = (V[1:] - V[:-1]) / np.maximum(1.0, np.abs(V[:-1]))
    worst = rel[hold[1:] & hold[:-1]].max()
    assert l1.details["worst_where_hold"] == pytest.approx(worst)
    assert (l1.status == "pass") == bool(worst <= 1e-6)


def test_verdicts_document_lists_every_requirement_and_fails_unmeasured_ones():
    doc = verdicts_document([], {"git_commit": "x", "packages": {}, "fmu_sha256": {}, "seed": 1,
                                 "started": "now", "duration_s": 0.0}, "test")
    assert [r["id"] for r in doc["requirements"]] == [r.id for r in REQUIREMENTS]
    assert not doc["passed"]
    assert all(r["status"] in ("fail", "info") and str(r["measured"]).startswith("not measured")
               for r in doc["requirements"])
    assert set(doc["requirements"][0]) == {"id", "title", "source", "threshold", "measured", "status", "evidence"}


def test_junit_has_one_case_per_requirement_and_the_failures(tmp_path):
    doc = verdicts_document([], {"git_commit": "x", "packages": {}, "fmu_sha256": {}, "seed": 1,
                                 "started": "now", "duration_s": 1.0}, "test")
    write_junit(doc, tmp_path / "j.xml")
    root = ET.parse(tmp_path / "j.xml").getroot()
    cases = root.findall(".//testcase")
    assert len(cases) == len(REQUIREMENTS)
    n_fail = sum(r["status"] == "fail" for r in doc["requirements"])
    assert len(root.findall(".//failure")) == n_fail == int(root.get("failures"))


def test_fig2_gains_are_seeded_and_in_the_paper_ranges():
    a, b = fig2_gains(7, 30), fig2_gains(7, 30)
    assert a == b and fig2_gains(8, 30) != a
    assert all(30 <= g["c0"] <= 75 and 30 <= g["c1"] <= 75 and 20 <= g["c2"] <= 60 for g in a)


def _run(controller, key, err, stable=True, gains=None):
    t = np.arange(0, 10.0, 0.05)
    return {"group": "fig2", "controller": controller, "key": key, "stable": stable, "gains": gains or {},
            "t": t.tolist(), "rot_error": (err * np.ones_like(t)).tolist()}


def test_fig2_summary_compares_every_window_and_requires_stability():
    runs = [_run("task-based", "a", 0.01), _run("momentum-based", "b", 0.1)]
    s = fig2_summary(runs)
    assert s["passed"] and len(s["windows"]) == 2 and all(w["task_lower"] for w in s["windows"])
    s = fig2_summary([_run("task-based", "a", 0.2), _run("momentum-based", "b", 0.1)])
    assert not s["passed"]
    s = fig2_summary([_run("task-based", "a", 0.01, stable=False), _run("momentum-based", "b", 0.1)])
    assert not s["passed"] and s["unstable"] == ["a"]


def test_stable_summary_judges_the_points_inside_the_paper_ranges():
    def r(c0, c1, ok):
        return {"group": "stable", "controller": "task-based", "key": f"{c0}/{c1}", "stable": ok,
                "gains": {"c0": c0, "c1": c1}, "rot_error_max": 0.01, "com_error_max": 0.01}
    runs = [r(10.0, 10.0, False), r(50.0, 50.0, True), {"group": "stable", "controller": "momentum-based",
            "key": "m", "stable": True, "gains": {"c2": 40.0}, "rot_error_max": 0.1, "com_error_max": 0.01}]
    s = stable_summary(runs)
    assert s["passed"] and s["task_based"][0][0]["stable"] is False
    runs[1]["stable"] = False
    s = stable_summary(runs)
    assert not s["passed"] and s["unstable_inside_paper_ranges"] == ["50.0/50.0"]
    json.dumps(s)
