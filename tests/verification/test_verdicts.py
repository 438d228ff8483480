"""Every verdict can fail: for each requirement, a real run (or controller variant) that makes it
fail or error and one that makes it pass — real DART, pinocchio, OSQP, short horizons, no mocks.

The checks are pure functions of run summaries and Traces (verification.requirements.tasks,
verification.requirements.campaigns); the runs here are the real closed loop with variants of the
controller, the start state or the robot description.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from controller.params import PAPER_AS_PRINTED, ControllerParams
from controller.references import make_reference
from verification.loops.closed_loop import run_closed_loop
from verification.pipeline.campaign import Job, run_job, summarize
from verification.pipeline.verify_checks import guarded
from verification.pipeline.verify_outputs import write_junit
from verification.requirements import campaigns as cc
from verification.requirements import tasks as checks
from verification.requirements.registry import REQUIREMENTS, Verdict, error, verdicts_document

PROV = {"git_commit": "x", "packages": {}, "fmu_sha256": {}, "seed": 1, "started": "now", "duration_s": 1.0}


def fly(urdf, scenario, duration, initial=None, controller_urdf=None, save=None, **params):
    """(run summary, Trace) of one direct closed-loop run."""
    kind = params.pop("kind", "task-based")
    trace = run_closed_loop(urdf, make_reference(scenario), ControllerParams(kind=kind, **params),
                            duration, initial=initial, record_links=False, controller_urdf=controller_urdf)
    res = summarize(trace, Job("task", scenario, scenario, kind, duration, params, save=save))
    return res, trace


@pytest.fixture(scope="module")
def nominal(urdf, tmp_path_factory):
    """Tasks 1 and 3 for 4 s, Task 2 full length (its recovery window starts at 12 s)."""
    d = tmp_path_factory.mktemp("nominal")
    runs = {n: fly(urdf, n, T, save=str(d / f"{n}.npz")) for n, T in (("task1", 4.0), ("task2", 18.0), ("task3", 4.0))}
    return {n: r for n, (r, _) in runs.items()}, {n: tr for n, (_, tr) in runs.items()}


def ev(names):
    return {n: [f"{n}.npz"] for n in names}


def status(v):
    return v.status if isinstance(v, Verdict) else [x.status for x in v]


# --- the task requirements -----------------------------------------------------------------------

def test_nominal_tasks_pass_every_task_requirement(nominal):
    tasks, traces = nominal
    com = checks.check_task_com(tasks, ev(tasks))
    assert status(com) == ["pass", "pass", "pass"], [v.measured for v in com]
    for fn in (checks.check_task_attitude, checks.check_input_bounds, checks.check_thrust_limits):
        v = fn(tasks, ev(tasks))
        assert v.status == "pass", (v.id, v.measured, v.reason)
    assert status(checks.check_rank_and_sv(traces, ev(traces))) == ["pass", "pass"]
    v = checks.check_l1_closed_loop(traces, ev(traces))
    assert v.status == "pass" and v.n_violations == 0, v.measured
    for fn in (checks.check_thrust_saturation, checks.check_joint_saturation, checks.check_inertia_drift,
               checks.check_l1_coverage):
        v = fn(traces, ev(traces))
        assert v.status == "info" and v.value is not None, (v.id, v.measured)
    assert "%" in checks.check_thrust_saturation(traces, {}).measured


def test_a_start_moving_at_1_m_s_fails_the_com_requirements(urdf, nominal):
    """TASK1-COM / TASK3-COM: the robot starts moving at 1 m/s while the reference does not: the
    CoM error exceeds 6 cm — a real failing run."""
    tasks, _ = nominal
    bad = {}
    for name in ("task1", "task3"):
        ref0 = make_reference(name).sample(0.0)
        bad[name], _ = fly(urdf, name, 2.0, initial={"I_v_B": ref0.I_v_G + np.array([1.0, 0.0, 0.0])})
    com = {v.id: v for v in checks.check_task_com(dict(tasks, **bad), {})}
    assert com["TASK1-COM"].status == "fail" and com["TASK3-COM"].status == "fail"
    assert com["TASK1-COM"].value > 0.06 and com["TASK1-COM"].violations[0][1] >= 0.06
    assert com["TASK2-COM"].status == "pass"


def test_task2_with_the_printed_frozen_I0_fails_and_a_short_task2_is_an_error(urdf, nominal):
    """TASK2-COM: the paper's frozen I_0 breaks Task 2 at the yaw turn (fail); a 4 s Task 2 does
    not reach the recovery window (error: never a pass on nothing)."""
    tasks, _ = nominal
    frozen, _ = fly(urdf, "task2", 18.0, I0_refreeze=False)
    v = next(x for x in checks.check_task_com(dict(tasks, task2=frozen), {}) if x.id == "TASK2-COM")
    assert v.status == "fail", v.measured
    short, _ = fly(urdf, "task2", 4.0)
    v = next(x for x in checks.check_task_com(dict(tasks, task2=short), {}) if x.id == "TASK2-COM")
    assert v.status == "error" and "not simulated" in v.reason, v.measured


def test_a_missing_task_is_an_error_for_every_task_requirement(nominal):
    tasks, traces = nominal
    partial = {k: v for k, v in tasks.items() if k != "task3"}
    assert status(checks.check_task_com(partial, {}))[2] == "error"
    for fn in (checks.check_task_attitude, checks.check_input_bounds, checks.check_thrust_limits):
        assert fn(partial, {}).status == "error"
    for fn in (checks.check_thrust_saturation, checks.check_joint_saturation, checks.check_inertia_drift,
               checks.check_l1_closed_loop, checks.check_l1_coverage):
        assert fn({}, {}).status == "error"
    assert status(checks.check_rank_and_sv({}, {})) == ["error", "error"]


def test_a_slow_attitude_loop_from_a_20deg_tilt_fails_TASK_ATTITUDE(urdf, nominal):
    tasks, _ = nominal
    from controller.frames import axis_angle_to_R

    R0 = axis_angle_to_R(np.array([1.0, 0.0, 0.0]), math.radians(20.0)) @ make_reference("task1") \
        .sample(0.0).I_R_d
    slow, _ = fly(urdf, "task1", 3.0, initial={"I_R_B": R0}, c0=0.5, c1=0.5)
    v = checks.check_task_attitude(dict(tasks, task1=slow), {})
    assert v.status == "fail" and v.value > math.radians(5.0), v.measured


def test_input_bounds_are_judged_on_the_qp_solution_against_the_paper(urdf, nominal):
    """INPUT-BOUNDS fails for a controller whose QP allows 300 N/s (the paper's bound is 100 N/s,
    whatever the controller's parameters say), and for a QP that cannot solve (safe input)."""
    tasks, _ = nominal
    ref0 = make_reference("task1").sample(0.0)
    loose, tr = fly(urdf, "task1", 1.0, initial={"I_v_B": ref0.I_v_G + np.array([2.0, 0.0, 0.0])}, u1_max=300.0)
    assert np.nanmax(np.abs(tr["u1_qp"])) > 100.0
    v = checks.check_input_bounds(dict(tasks, task1=loose), {})
    assert v.status == "fail" and "largest |u1|" in v.measured, v.measured
    stuck, _ = fly(urdf, "task1", 0.3, qp_max_iter=1)
    v = checks.check_input_bounds(dict(tasks, task1=stuck), {})
    assert v.status == "fail" and "safe input" in v.measured and "0 safe input" not in v.measured


def test_thrust_limits_fail_for_a_controller_that_believes_in_stronger_arm_jets(urdf, nominal):
    """THRUST-LIMITS: the controller's model says the arm jets give 200 N, the plant's give 130 N;
    in Task 3 the arm jets saturate, the commanded thrust passes the plant's T_max and the plant clips."""
    from verification.robot.spec import DEFAULT_JETS, RobotSpec
    from verification.robot.urdf import urdf_path

    tasks, _ = nominal
    strong = RobotSpec(jets=tuple(dataclasses.replace(j, T_max=200.0) if "arm" in j.name else j for j in DEFAULT_JETS))
    res, tr = fly(urdf, "task3", 5.0, controller_urdf=urdf_path(strong))
    figs = {f["id"]: f for f in res["figures"]}
    assert figs["THRUST-MAX"]["status"] == "fail" and figs["PLANT-CLIP"]["status"] == "fail"
    v = checks.check_thrust_limits(dict(tasks, task3=res), {})
    assert v.status == "fail" and v.value > 0, v.measured


def test_rank_and_sv_error_on_a_trace_without_the_singular_values(nominal):
    _, traces = nominal
    tr = dataclasses.replace(traces["task1"], rows=dict(traces["task1"].rows))
    tr.rows["sv_A_B"] = np.full_like(tr.rows["sv_A_B"], np.nan)
    del tr.rows["sv_Jw"]
    assert status(checks.check_rank_and_sv({"task1": tr}, {})) == ["error", "error"]


def test_rank_fails_for_a_start_with_the_engines_at_idle(urdf):
    """RANK-A-BBAR: Λ ∝ T, so with every thrust at 0 the joint columns of [A B̄] lose their angular
    part and σ6/σ1 falls to 4e-4 < 1e-3: a run that starts with the engines at idle fails."""
    res, tr = fly(urdf, "hover", 0.05, initial={"T": np.zeros(4)})
    rank, sv = checks.check_rank_and_sv({"hover": tr}, {})
    assert rank.status == "fail" and rank.value < 1e-3 and rank.violations[0][1] == 0.0, rank.measured
    assert sv.status == "pass"  # J̄ω^s does not depend on the thrusts


def test_sv_jw_fails_when_the_smallest_singular_value_drops_below_its_bound(nominal):
    """SV-JW: σ3(J̄ω^s) at one control step of Task 1 set below the 0.1 bound (a posture where the
    joints lose an angular direction) fails the requirement at that step; RANK-A-BBAR is unaffected."""
    _, traces = nominal
    tr = dataclasses.replace(traces["task1"], rows=dict(traces["task1"].rows))
    sv = np.array(tr.rows["sv_Jw"], dtype=float, copy=True)
    k = len(sv) // 2
    sv[k, -1] = 0.05
    tr.rows["sv_Jw"] = sv
    rank, sv_jw = checks.check_rank_and_sv({"task1": tr}, {})
    assert rank.status == "pass"
    assert sv_jw.status == "fail" and sv_jw.value == pytest.approx(0.05), sv_jw.measured
    assert sv_jw.violations[0][0] == "task1" and sv_jw.violations[0][1] == pytest.approx(float(tr.rows["t"][k]))


def test_lemma1_closed_loop_fails_with_the_printed_mapping_and_errors_without_V(urdf, nominal):
    """L1-CLOSED-LOOP: with the Remark's ^{G[I]}ḧ* = R ^{G[B]}ḧ* (mapping="paper") V rises far
    beyond what the residuals allow; the momentum-based controller has no V: error."""
    _, traces = nominal
    _, paper = fly(urdf, "task1", 6.0, mapping="paper")
    v = checks.check_l1_closed_loop(dict(traces, task1=paper), {})
    assert v.status == "fail" and v.n_violations > 10, v.measured
    _, mom = fly(urdf, "task1", 0.5, kind="momentum-based")
    assert checks.check_l1_closed_loop({"task1": mom}, {}).status == "error"
    assert checks.check_l1_coverage({"task1": mom}, {}).status == "error"


# --- campaigns -----------------------------------------------------------------------------------

def _chirps(duration, tb_gains, mb_gains, n=1):
    out = []
    for i in range(n):
        for label, kind, g in (("task-based", "task-based", tb_gains), ("momentum-based", "momentum-based", mb_gains),
                               ("momentum-based+ff", "momentum-based", dict(mb_gains, momentum_angular_ff=True))):
            out.append(run_job(Job("fig2", f"{label}/{i}", "chirp", kind, duration, g, label=label)))
    return out


def test_fig2_passes_with_the_paper_gains_and_fails_with_a_sluggish_task_based_controller():
    good = _chirps(10.0, {"c0": 50.0, "c1": 50.0}, {"c2": 40.0})
    v = cc.check_fig2(cc.fig2_summary(good))
    assert v.status == "pass", v.measured
    bad = [r for r in good if r["controller"] != "task-based"] + \
        [run_job(Job("fig2", "task-based/0", "chirp", "task-based", 10.0, {"c0": 0.05, "c1": 0.05},
                     label="task-based"))]
    v = cc.check_fig2(cc.fig2_summary(bad))
    assert v.status == "fail" and v.n_violations > 0, v.measured
    v = cc.check_fig2(cc.fig2_summary([r for r in good if r["controller"] != "momentum-based+ff"]))
    assert v.status == "error"
    broken = good + [run_job(Job("fig2", "task-based/9", "chirp", "task-based", 10.0, {"c0": -1.0},
                                 label="task-based"))]
    v = cc.check_fig2(cc.fig2_summary(broken))
    assert v.status == "error" and "raised" in v.reason


def test_stable_range_fails_for_an_unstable_point_inside_the_ranges():
    inside = [run_job(Job("stable", f"task-based/{c:g}/{c:g}", "chirp", "task-based", 2.0, {"c0": c, "c1": c}))
              for c in (45.0, 60.0)] + [run_job(Job("stable", "momentum-based/40", "chirp", "momentum-based", 2.0,
                                                    {"c2": 40.0}))]
    assert cc.check_stable(cc.stable_summary(inside)).status == "pass"
    inside.append(run_job(Job("stable", "task-based/50/50", "chirp", "task-based", 2.0,
                              {"c0": 50.0, "c1": 50.0, "qp_max_iter": 1})))
    v = cc.check_stable(cc.stable_summary(inside))
    assert v.status == "fail" and "task-based/50/50" in v.measured
    outside = [run_job(Job("stable", "task-based/10/10", "chirp", "task-based", 1.0, {"c0": 10.0, "c1": 10.0}))]
    assert cc.check_stable(cc.stable_summary(outside)).status == "error"


def test_paper_as_printed_and_ablation_report_runs_and_error_on_a_crashed_run():
    printed = [run_job(Job("printed", n, n, "task-based", 1.0, dict(PAPER_AS_PRINTED))) for n in ("task1", "task2")]
    printed.append(run_job(Job("printed", "task3", "task3", "task-based", 1.0, dict(PAPER_AS_PRINTED, c0=-1.0))))
    vs = {v.id: v for v in cc.check_paper_as_printed(printed)}
    assert vs["PAPER-AS-PRINTED-TASK1"].status == "info" and "of 1 s" in vs["PAPER-AS-PRINTED-TASK1"].measured
    assert vs["PAPER-AS-PRINTED-TASK3"].status == "error" and "c0" in vs["PAPER-AS-PRINTED-TASK3"].reason
    from controller.params import PRINTED_OPTIONS

    abl = [run_job(Job("ablation", f"task1/{o}", "task1", "task-based", 0.5, dict(f)))
           for o, f in PRINTED_OPTIONS.items()]
    assert cc.check_ablation(abl).status == "info"
    assert cc.check_ablation(abl[:-1]).status == "error"  # an option missing
    assert cc.check_ablation([]).status == "error"


# --- analyses and FMUs ---------------------------------------------------------------------------

def test_plant_oracle_fails_when_pinocchio_loads_a_different_robot(urdf):
    from verification.pipeline.verify_checks import oracle_verdict
    from verification.robot.spec import DEFAULT_JETS, RobotSpec
    from verification.robot.urdf import urdf_path

    assert oracle_verdict(2, 0).status == "pass"
    heavy = RobotSpec(jets=tuple(dataclasses.replace(j, mass=j.mass + 0.5) for j in DEFAULT_JETS))
    v = oracle_verdict(2, 0, urdf_path(heavy))
    assert v.status == "fail" and v.value > 1e-6, v.measured


def test_fmu_equivalence_fails_for_an_fmu_with_other_gains(urdf, tmp_path):
    from fmus.build import build_fmu
    from verification.loops.cosim import run_cosim
    from verification.requirements.fmu_checks import equivalence_verdict

    fmu = build_fmu("controller", urdf, tmp_path)
    ref, params = make_reference("task1"), ControllerParams()
    direct = run_closed_loop(urdf, ref, params, 0.3, record_links=False)
    same = run_cosim(urdf, ref, params, 0.3, record_links=False, controller_fmu=fmu)
    assert equivalence_verdict(direct, same, 0.3, []).status == "pass"
    other = run_cosim(urdf, ref, dataclasses.replace(params, c0=50.0 + 1e-6), 0.3, record_links=False,
                      controller_fmu=fmu)
    v = equivalence_verdict(direct, other, 0.3, [])
    assert v.status == "fail" and v.value > 0, v.measured


def test_fmu_validity_fails_for_a_broken_model_description_and_errors_when_a_validator_raises(urdf, tmp_path):
    import zipfile

    from fmus.build import build_fmu
    from verification.requirements.fmu_checks import check_all, valid_verdict

    fmu = build_fmu("controller", urdf, tmp_path)
    info = {fmu.name: {"path": fmu.name}}
    assert valid_verdict([fmu, fmu], check_all([fmu]), info).status == "pass"
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'causality="output"', b'causality="outptu"', 1)
            dst.writestr(item, data)
    problems = check_all([broken])
    assert problems["Broken.fmu"], problems
    assert valid_verdict([broken, fmu], problems, {}).status == "fail"
    not_a_zip = tmp_path / "NotAZip.fmu"
    not_a_zip.write_text("this is no FMU")
    vs = guarded(("FMU-VALID",), lambda: valid_verdict([not_a_zip], check_all([not_a_zip]), {}))
    assert status(vs) == ["error"] and "BadZipFile" in vs[0].reason  # fmpy's validator raises


def test_l1_reduced_fails_for_the_printed_c1_term_and_l1_local_for_a_start_near_pi():
    """L1-REDUCED's (22) = (23) breaks when (18a) uses ^{G[B]}I⁻¹ (as printed) with a drifting
    inertia; L1-LOCAL's rate fails from 178° (far outside the linear region)."""
    from verification.lemma1 import checks as rk
    rng = np.random.default_rng(3)
    r = rk.check_l1_reduced(rng, quick=True)
    assert r.passed
    r = rk.check_l1_reduced(np.random.default_rng(3), quick=True, law={"drift_ratio": 0.3})
    assert not r.passed and r.violations
    ok = rk.check_l1_local(np.random.default_rng(3), required_deg=(30.0,), gains=((52.5, 52.5),),
                           references=("constant",), scan_deg=())
    assert ok.passed, ok.measured["runs"]
    far = rk.check_l1_local(np.random.default_rng(3), required_deg=(178.0,), gains=((52.5, 52.5),),
                            references=("constant",), scan_deg=())
    assert not far.passed, far.measured["runs"]


# --- statuses, documents and exit codes ----------------------------------------------------------

def test_a_crashing_check_is_an_error_not_a_failure():
    def broken(*_):
        raise KeyError("sv_A_B")

    vs = guarded(("RANK-A-BBAR", "SV-JW"), broken, {}, {})
    assert status(vs) == ["error", "error"] and "KeyError" in vs[0].reason and "traceback" in vs[0].details
    doc = verdicts_document(vs, PROV, "test")
    assert doc["exit_code"] == 3 and not doc["passed"]


def test_the_document_lists_every_requirement_and_its_exit_code(tmp_path):
    doc = verdicts_document([], PROV, "test")
    assert [r["id"] for r in doc["requirements"]] == [r.id for r in REQUIREMENTS]
    assert all(r["status"] == "error" and r["reason"] for r in doc["requirements"]) and doc["exit_code"] == 3
    passing = [Verdict(r.id, "info" if r.informational else "pass", "measured", 1.0) for r in REQUIREMENTS]
    assert verdicts_document(passing, PROV, "t")["exit_code"] == 0
    passing[0] = Verdict(REQUIREMENTS[0].id, "fail", "measured", 1.0)
    d = verdicts_document(passing, PROV, "t")
    assert d["exit_code"] == 1 and d["summary"]["fail"] == 1
    assert verdicts_document(passing, PROV, "t", outputs_failed=["x.mcap: OSError"])["exit_code"] == 3
    passing[1] = error(REQUIREMENTS[1].id, "the window was not simulated")
    d = verdicts_document(passing, PROV, "t")
    assert d["exit_code"] == 3
    from reports.verdicts import validate_verdicts

    v = validate_verdicts(json.loads(json.dumps(d)))
    assert v.exit_code == 3 and not v.passed
    write_junit(d, tmp_path / "j.xml")
    text = (tmp_path / "j.xml").read_text()
    assert text.count("<failure") == 1 and text.count("<error") == 1


def test_an_informational_row_never_passes():
    assert Verdict("INERTIA-DRIFT", "pass", "x").status == "info"
    with pytest.raises(ValueError, match="status"):
        Verdict("TASK1-COM", "ok", "x")
    with pytest.raises(ValueError, match="registered"):
        Verdict("NO-SUCH-ID", "pass", "x")
