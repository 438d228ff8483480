"""Back-to-back (baseline) verdicts (verification/requirements/baselines.py): an identical run
passes, a shifted figure fails naming the figure, the values and the tolerance, the tolerance's
edges, missing and unreviewed figures, another seed, the committed files, and an atomic
``--update-baseline``."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from verification.requirements import baselines as B

SEED = 20261213


def _figures():
    return {
        "task1.TASK1-COM": {"group": "BASELINE-TASKS", "value": 0.005, "unit": "m", "kind": "closed-loop"},
        "task1.left_arm.at_T_max": {"group": "BASELINE-TASKS", "value": 0.06, "unit": "share", "kind": "share"},
        "task1.sv_A_B_min_ratio": {"group": "BASELINE-LEMMA1", "value": 0.0536, "unit": "1", "kind": "closed-loop"},
        "fig2.window_0s.task-based": {"group": "BASELINE-CAMPAIGNS", "value": 2.4e-4, "unit": "rad",
                                      "kind": "closed-loop"},
        "stable.task-based/150/150.stable": {"group": "BASELINE-CAMPAIGNS", "value": 0.0, "unit": "1", "kind": "flag"},
        "oracle.CoM [m]": {"group": "BASELINE-ANALYSES", "value": 1e-14, "unit": "", "kind": "oracle"},
        "linear.min_zeta": {"group": "BASELINE-ANALYSES", "value": None, "unit": "1", "kind": "analysis"},
    }


def _doc(figs=None):
    return B.baseline_document(figs or _figures(), True, SEED, {"git_commit": "abc", "started": "now"})


def _by(vs):
    return {v.id: v for v in vs}


def test_an_identical_run_passes_every_group():
    vs = _by(B.compare(_doc(), _figures()))
    assert set(vs) == set(B.BASELINE_GROUPS) and {v.status for v in vs.values()} == {"pass"}
    assert vs["BASELINE-TASKS"].measured.startswith("2 of 2 figures within tolerance")


def test_a_shifted_figure_fails_naming_figure_values_and_tolerance():
    figs = _figures()
    figs["task1.TASK1-COM"] = dict(figs["task1.TASK1-COM"], value=0.005 * 1.02)  # 2 % > rel 1e-2
    v = _by(B.compare(_doc(), figs))["BASELINE-TASKS"]
    assert v.status == "fail" and v.n_violations == 1
    name, base, new, tol = v.violations[0]
    assert (name, base, new) == ("task1.TASK1-COM", 0.005, 0.005 * 1.02) and "0.01" in tol and "1e-06" in tol
    assert "task1.TASK1-COM: baseline 0.005, now 0.0051" in v.measured and "tolerance" in v.measured
    assert _by(B.compare(_doc(), figs))["BASELINE-LEMMA1"].status == "pass"  # the other groups are not affected


@pytest.mark.parametrize("base,new,rel,ab,ok", [
    (1.0, 1.75, 0.5, 0.25, True),                  # exactly at abs + rel·|base| (exact in binary)
    (1.0, float(np.nextafter(1.75, 2.0)), 0.5, 0.25, False),  # one ulp beyond
    (1.0, 0.25, 0.5, 0.25, True),                  # below the baseline too
    (-2.0, -2.5, 0.25, 0.0, True),                 # the relative part scales with |base|
    (-2.0, -2.5000001, 0.25, 0.0, False),
    (0.0, 1e-9, 1e-2, 1e-9, True),                 # a zero baseline: the absolute part only
    (0.0, 2e-9, 1e-2, 1e-9, False),
    (None, None, 1e-2, 1e-6, True),                # both not finite: a match
    (None, 0.0, 1e-2, 1e-6, False),
    (0.0, float("nan"), 1e-2, 1e-6, False),
    (float("nan"), None, 1e-2, 1e-6, True),
])
def test_tolerance_edges(base, new, rel, ab, ok):
    assert B.matches(base, new, rel, ab) is ok


def test_the_tolerance_of_the_file_is_used_not_the_code_default():
    doc = _doc()
    doc["figures"]["task1.TASK1-COM"]["rel_tol"] = 0.05  # a reviewed, wider tolerance
    figs = _figures()
    figs["task1.TASK1-COM"] = dict(figs["task1.TASK1-COM"], value=0.005 * 1.04)
    assert _by(B.compare(doc, figs))["BASELINE-TASKS"].status == "pass"


def test_a_missing_figure_is_an_error_and_an_unreviewed_one_fails():
    figs = _figures()
    del figs["task1.sv_A_B_min_ratio"]
    v = _by(B.compare(_doc(), figs))["BASELINE-LEMMA1"]
    assert v.status == "error" and "task1.sv_A_B_min_ratio" in v.reason
    figs = _figures()
    figs["task1.new_figure"] = {"group": "BASELINE-TASKS", "value": 1.0, "unit": "m", "kind": "closed-loop"}
    v = _by(B.compare(_doc(), figs))["BASELINE-TASKS"]
    assert v.status == "fail" and "unreviewed" in v.violations[0][3] and "not in the baseline" in v.measured


def test_no_file_is_an_error_another_seed_is_not_applicable(tmp_path):
    vs = B.baseline_verdicts([], [], True, SEED, path=tmp_path / "quick.json")
    assert {v.status for v in vs} == {"error"} and "--update-baseline" in vs[0].reason
    B.write_baseline(tmp_path / "quick.json", _doc())
    vs = B.baseline_verdicts([], [], True, SEED + 1, path=tmp_path / "quick.json")
    assert {v.status for v in vs} == {"n/a"} and "seed" in vs[0].reason
    (tmp_path / "bad.json").write_text(json.dumps({"schema": "other"}))
    assert {v.status for v in B.baseline_verdicts([], [], True, SEED, path=tmp_path / "bad.json")} == {"error"}


class _Run:
    """What verify_stage reads of a VerifyRun (the verdicts, the job results, the mode)."""

    quick, seed = True, SEED

    def __init__(self, verdicts, results):
        self.verdicts, self.results = verdicts, results

    def provenance(self):
        return {"git_commit": "abc123", "started": "2026-01-01T00:00:00+00:00"}


def _saved_run():
    from verification.requirements.registry import Verdict

    verdicts = [Verdict("RANK-A-BBAR", "pass", "x", 0.05, details={"per_task_min_ratio": {"task1": 0.05}}),
                Verdict("LINEAR-ANALYSIS", "info", "x", 0.1, details={"summary_paper_range": {"min_zeta": 0.149}}),
                Verdict("PLANT-ORACLE", "pass", "x", 1e-14, details={"max_abs_difference": {"CoM [m]": 1e-14}})]
    results = [{"group": "task", "key": "task1", "rot_error_max": 0.01, "com_error_max": 0.005,
                "figures": [{"id": "TASK1-COM", "measured": 0.005, "unit": "m", "status": "pass"}]},
               {"group": "fig2", "key": "task-based/0", "stable": True}]
    return _Run(verdicts, results)


def test_update_baseline_writes_atomically_and_keeps_reviewed_tolerances(tmp_path, monkeypatch):
    monkeypatch.setattr(B, "BASELINE_DIR", tmp_path)
    run = _saved_run()
    vs = _by(B.verify_stage(run, update=True))
    assert {v.status for v in vs.values()} == {"pass"}
    path = tmp_path / "quick.json"
    doc = json.loads(path.read_text())
    assert doc["seed"] == SEED and doc["reviewed"]["git_commit"] == "abc123"
    assert doc["figures"]["task1.TASK1-COM"]["value"] == 0.005 and doc["figures"]["task1.TASK1-COM"]["rel_tol"] == 1e-2
    doc["figures"]["task1.TASK1-COM"]["rel_tol"] = 0.2  # reviewed by hand
    path.write_text(json.dumps(doc))
    B.verify_stage(run, update=True)
    assert json.loads(path.read_text())["figures"]["task1.TASK1-COM"]["rel_tol"] == 0.2
    # a write that fails midway leaves the old file whole and no temporary file behind
    before = path.read_bytes()

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        B.verify_stage(run, update=True)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["quick.json"]


def test_a_saved_run_folder_gives_the_same_figures(tmp_path):
    run = _saved_run()
    (tmp_path / "verdicts.json").write_text(json.dumps({"requirements": [
        {"id": v.id, "status": v.status, "value": v.value} for v in run.verdicts]}))
    (tmp_path / "requirement_details.json").write_text(json.dumps({"requirements": [
        {"id": v.id, "details": v.details} for v in run.verdicts]}))
    (tmp_path / "campaign.json").write_text(json.dumps({"runs": run.results}))
    assert B.collect_figures(*B.saved_run(tmp_path)) == B.collect_figures(run.verdicts, run.results)


@pytest.mark.parametrize("name", ["quick.json", "full.json"])
def test_the_committed_baselines_are_valid(name):
    path = B.BASELINE_DIR / name
    doc = B.load_baseline(path)
    assert doc["seed"] == SEED and doc["mode"] == name.split(".")[0]
    groups = {f["group"] for f in doc["figures"].values()}
    assert groups == set(B.BASELINE_GROUPS)
    for n, f in doc["figures"].items():
        assert f["rel_tol"] <= 0.05 and f["abs_tol"] <= 2.5, n  # tolerances cover round-off, not behaviour
    assert doc["justification"]


def test_every_figure_kind_has_a_declared_tolerance():
    figs = B.collect_figures(_saved_run().verdicts, _saved_run().results)
    assert figs and all(f["kind"] in B.TOLERANCES for f in figs.values())
    assert all(r >= 0 and a >= 0 for r, a in B.TOLERANCES.values())
    assert Path(B.baseline_path(True)).name == "quick.json" and Path(B.baseline_path(False)).name == "full.json"
