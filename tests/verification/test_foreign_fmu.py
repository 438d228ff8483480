"""``jetcub verify --controller-fmu`` and ``jetcub fmu check --interface``: a controller FMU the
suite did not build (examples/pd_hover_controller) flown against the suite's plant through
verification.loops.foreign, every requirement its outputs allow judged, the rest n/a with the
missing output named; a non-conforming FMU rejected with its problems; the shipped controller
FMU through the foreign master bit-identical to the suite's own master. Real pythonfmu builds,
fmpy, DART, pinocchio and OSQP: no mocks."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from jetcub_test_helpers import fmu_variant

from reports.trace import Trace
from reports.verdicts import validate_verdicts
from verification.cli import main
from verification.requirements import fmu_interface as fi

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "pd_hover_controller"
#: white-box checks of the shipped law: n/a for any controller FMU
SHIPPED_LAW = ("FMU-EQUIVALENT", "L1-REDUCED", "L1-LOCAL", "EQ18A-INERTIA", "LINEAR-ANALYSIS", "PAPER-AS-PRINTED-TASK1",
               "PAPER-AS-PRINTED-TASK2", "PAPER-AS-PRINTED-TASK3", "ABLATION")


@pytest.fixture(scope="module")
def example_fmu(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("example")
    res = subprocess.run([sys.executable, str(EXAMPLE / "build.py"), "--out", str(out)], capture_output=True,
                         text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    return out / "PdHoverController.fmu"


@pytest.fixture(scope="module")
def shipped_fmu(urdf, tmp_path_factory) -> Path:
    from fmus.build import build_fmu

    return build_fmu("controller", urdf, tmp_path_factory.mktemp("shipped"))


@pytest.fixture(scope="module")
def foreign_run(example_fmu, tmp_path_factory):
    """``jetcub verify --quick --controller-fmu PdHoverController.fmu``: (exit code, out dir, stdout)."""
    out = tmp_path_factory.mktemp("verify-foreign")
    code = main(["verify", "--quick", "--no-progress", "--jobs", "2", "--controller-fmu", str(example_fmu),
                 "--out", str(out), "--junit", str(out / "junit.xml")])
    return code, out


def _by_id(out: Path) -> dict:
    return {r["id"]: r for r in json.loads((out / "verdicts.json").read_text())["requirements"]}


def _var(root, name):
    return root.find(f"ModelVariables/ScalarVariable[@name='{name}']")


def _missing_input(root):
    _var(root, "ds_l_knee").set("name", "ds_left_knee")


def _wrong_unit(root):
    _var(root, "u1_right_arm")[0].set("unit", "N")


def _step_size(root):
    root.find("DefaultExperiment").set("stepSize", "0.02")


NON_CONFORMING = {
    "missing input": (_missing_input, "missing required input ds_l_knee"),
    "wrong unit": (_wrong_unit, "required output u1_right_arm has unit 'N' = kg.m.s-2; expected 'N/s' = kg.m.s-3"),
    "step size": (_step_size, "DefaultExperiment stepSize = 0.02 s; the suite steps every controller FMU with 0.01 s"),
}


# --- the example through jetcub verify --controller-fmu --quick -------------------------------------------

def test_the_example_is_verified_and_the_task_figures_are_measured(foreign_run):
    code, out = foreign_run
    doc = json.loads((out / "verdicts.json").read_text())
    v = validate_verdicts(doc)
    assert doc["outputs_failed"] == [] and doc["summary"]["error"] == 0, [
        (r["id"], r.get("reason")) for r in doc["requirements"] if r["status"] == "error"]
    # the PD controller cannot fly the paper's manoeuvres: its task figures fail (measured), exit 1
    assert code == v.exit_code == 1
    by = _by_id(out)
    for rid in ("TASK1-COM", "TASK2-COM", "TASK3-COM", "TASK-ATTITUDE", "THRUST-LIMITS", "FIG2-COMPARISON"):
        assert by[rid]["status"] in ("pass", "fail") and by[rid]["value"] is not None, (rid, by[rid])
    assert by["FMU-VALID"]["status"] == "pass" and by["PLANT-ORACLE"]["status"] == "pass"
    assert by["THRUST-SATURATION"]["status"] == by["JOINT-SATURATION"]["status"] == "info"
    assert "PdHoverController" in by["FIG2-COMPARISON"]["measured"]
    for name in ("report.html", "results.json", "campaign.json", "junit.xml", "task1.mcap", "task3.mcap", "hover.mcap",
                 "traces/hover.npz", "traces/task2.npz"):
        assert (out / name).is_file(), name
    assert not list(out.glob("**/*.tmp"))


def test_the_example_hovers(foreign_run):
    _, out = foreign_run
    hover = [r for r in json.loads((out / "campaign.json").read_text())["runs"] if r["group"] == "hover"]
    assert len(hover) == 1 and hover[0]["simulated_s"] == pytest.approx(10.0)
    figs = {f["id"]: f for f in hover[0]["figures"]}
    assert figs["HOVER-COM"]["status"] == "pass" and figs["HOVER-COM"]["measured"] < 1e-3  # measured 6.0e-6 m
    assert figs["HOVER-ROT-RMS"]["status"] == "pass"
    assert figs["QP-OK"]["status"] == "n/a" and "qp_status" in figs["QP-OK"]["reason"]  # no QP: n/a, never a pass


def test_what_the_example_lacks_is_n_a_with_the_missing_outputs_named(foreign_run, example_fmu):
    _, out = foreign_run
    by = _by_id(out)
    for rid in ("L1-CLOSED-LOOP", "L1-COVERAGE"):
        r = by[rid]
        assert r["status"] == "n/a" and "V_plus" in r["reason"] and "eq15_residual" in r["reason"], r
        assert "no parameters c0, c1" in r["reason"]
    assert by["INPUT-BOUNDS"]["status"] == "n/a" and "qp_u1_<jet>" in by["INPUT-BOUNDS"]["reason"]
    assert by["RANK-A-BBAR"]["status"] == "n/a" and "sv_A_B_{1,2,3,4,5,6}" in by["RANK-A-BBAR"]["reason"]
    assert by["STABLE-RANGE"]["status"] == "n/a" and "c0, c1" in by["STABLE-RANGE"]["reason"]
    for rid in SHIPPED_LAW:
        assert by[rid]["status"] == "n/a" and "jetcub's shipped control law" in by[rid]["reason"], rid
    # the THRUST-LIMITS part that needs qp_status is n/a; the rest is judged
    assert "not applicable: QP-OK" in by["THRUST-LIMITS"]["measured"]
    # every n/a is what the contract says from the modelDescription alone, and JUnit skips each
    na = fi.not_applicable(example_fmu)
    assert {rid for rid, r in by.items() if r["status"] == "n/a"} == set(na)
    junit = (out / "junit.xml").read_text()
    assert junit.count("<skipped") == len(na) and 'errors="0"' in junit


def test_the_runs_record_the_plant_and_the_suites_reference_never_the_fmus_self_report(foreign_run):
    _, out = foreign_run
    tr = Trace.load(out / "traces" / "task3.npz")
    assert tr.meta["foreign"] is True and tr.meta["reference_inputs"] is True
    assert tr.meta["controller"] == "PdHoverController"
    assert tr.meta["c0"] is None and tr.meta["c1"] is None and tr.meta["u1_max"] == 100.0
    # absent rows stay absent, each named by the outputs the FMU lacks
    for row, outputs in (("V", "V"), ("qp_status", "qp_status"), ("u1_qp", "qp_u1_<jet>"), ("G_B_I0", "G_B_I0_{")):
        assert row not in tr.rows and tr.meta["absent_rows"][row].startswith(outputs), row
    # the CoM error is DART's CoM minus the suite's reference; the FMU's own (from the reference inputs it was
    # fed) agrees to rounding: pinocchio in the FMU vs DART here
    assert np.array_equal(tr["com_error"], tr["I_p_G"] - tr["I_p_G_ref"])
    assert np.max(np.abs(tr["com_error_controller"] - tr["com_error"])) < 1e-9


def test_provenance_identifies_the_fmu(foreign_run, example_fmu):
    from fmpy import read_model_description

    _, out = foreign_run
    p = json.loads((out / "verdicts.json").read_text())["provenance"]
    md = read_model_description(str(example_fmu))
    sha = hashlib.sha256(example_fmu.read_bytes()).hexdigest()
    c = p["controller_fmu"]
    assert (c["sha256"], c["guid"], c["generationTool"]) == (sha, md.guid, md.generationTool)
    assert p["fmu_sha256"] == {"PdHoverController.fmu": sha} and p["foreign_controller"] is True
    assert (out / c["path"]).read_bytes() == example_fmu.read_bytes()  # the file that flew, in the output


# --- the contract's checks on the command line -------------------------------------------------------------

def test_fmu_check_interface_lists_the_optional_outputs_and_the_n_a_requirements(example_fmu, capsys):
    assert main(["fmu", "check", "--interface", str(example_fmu)]) == 0
    text = capsys.readouterr().out
    assert "conforms to the controller-FMU contract" in text and "validators" in text
    assert "optional output rows present (1): com_error_controller" in text
    assert "L1-CLOSED-LOOP" in text and "the reference inputs" in text


@pytest.mark.parametrize("case", sorted(NON_CONFORMING))
def test_a_non_conforming_fmu_is_rejected_by_both_commands(case, example_fmu, tmp_path, capsys):
    edit, problem = NON_CONFORMING[case]
    bad = fmu_variant(example_fmu, tmp_path / "PdHoverController.fmu", edit)
    assert main(["fmu", "check", "--interface", str(bad)]) == 1
    assert problem in capsys.readouterr().out
    out = tmp_path / "out"
    assert main(["verify", "--quick", "--controller-fmu", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "does not conform to the controller-FMU contract" in err and problem in err
    assert not (out / "verdicts.json").exists()  # rejected before anything ran


# --- the foreign master against the suite's own -----------------------------------------------------------

@pytest.mark.parametrize("scenario,duration,orientation", [("task1", 20.0, "auto"), ("task2", 2.0, "auto"),
                                                            ("task1", 1.0, "quaternion")])
def test_the_shipped_fmu_through_the_foreign_master_equals_the_suites_master(scenario, duration, orientation, urdf,
                                                                            shipped_fmu):
    """JetcubController.fmu flown as a foreign FMU (only the contract's parameters set, the reference
    from its built-in one, the suite's reference rows): every Trace row and every figure of the run
    bit for bit those of verification.loops.cosim (Task 1 full length; Task 2's trimmed, scheduled
    start; the quaternion input)."""
    from controller.params import ControllerParams
    from controller.references import make_reference
    from verification.loops.cosim import run_cosim
    from verification.loops.foreign import run_foreign
    from verification.requirements.figures import scenario_figures

    ref = make_reference(scenario)
    own = run_cosim(urdf, ref, ControllerParams(), duration, record_links=False, controller_fmu=shipped_fmu,
                    orientation_input="matrix" if orientation == "auto" else orientation)
    foreign = run_foreign(urdf, ref, duration, record_links=False, controller_fmu=shipped_fmu,
                          orientation_input=orientation)
    assert foreign.meta["absent_rows"] == {} and foreign.meta["reference_inputs"] is False
    assert set(own.rows) == set(foreign.rows)
    differ = [k for k in sorted(own.rows) if k != "qp_solve_time_s"  # wall time: not deterministic
              and not np.array_equal(np.asarray(own[k]), np.asarray(foreign[k]), equal_nan=True)]
    assert differ == []
    assert [f.as_dict() for f in scenario_figures(own)] == [f.as_dict() for f in scenario_figures(foreign)]
    assert {k: foreign.meta[k] for k in ("c0", "c1", "c2", "u1_max", "u2_max", "joint_limit_margin")} == \
        {k: own.meta[k] for k in ("c0", "c1", "c2", "u1_max", "u2_max", "joint_limit_margin")}


def test_checks_degrade_to_n_a_only_for_rows_the_fmu_lacks(foreign_run):
    """A row absent because the FMU lacks its output makes the check n/a; the same row missing from a
    Trace that does not say so is an error (a broken run, never passed off as n/a)."""
    from verification.requirements import tasks
    from verification.requirements.figures import run_health

    _, out = foreign_run
    traces = {n: Trace.load(out / "traces" / f"{n}.npz") for n in ("task1", "task2", "task3")}
    assert [v.status for v in tasks.check_rank_and_sv(traces, {})] == ["n/a", "n/a"]
    assert tasks.check_l1_closed_loop(traces, {}).status == "n/a"
    assert {f.id: f.status for f in run_health(traces["task1"])}["QP-OK"] == "n/a"
    for tr in traces.values():
        tr.meta["absent_rows"] = {}
    assert [v.status for v in tasks.check_rank_and_sv(traces, {})] == ["error", "error"]
    assert {f.id: f.status for f in run_health(traces["task1"])}["QP-OK"] == "error"
