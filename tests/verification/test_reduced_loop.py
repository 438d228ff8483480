"""The reduced attitude loop (17)+(18) of Lemma 1 and its checks (verification/lemma1/{model,cases,checks}.py),
on the shipped control-law functions (controller.algebra), scipy's DOP853 and the analytic Task 1
reference. Every check here can fail: the "power" tests show a failing case for each."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller import frames as fr
from controller.frames import quat_xyzw_to_R, skew
from verification.lemma1 import cases as rc
from verification.lemma1 import checks as rk
from verification.lemma1 import eq18a
from verification.lemma1 import model as rm
from verification.search.explore import replay, run_explore
from verification.search.strategies import reduced_cases


def test_quaternion_rate_is_the_body_kinematics_17a():
    """d/dt R(q) = R S(ω) for q̇ = quat_rate(q, ω) (central difference), and q·q̇ = 0 (|q| conserved)."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        w = rng.standard_normal(3)
        qd = fr.quat_rate(q, w)
        tau = 1e-6
        dR = (quat_xyzw_to_R(q + tau * qd) - quat_xyzw_to_R(q - tau * qd)) / (2 * tau)
        np.testing.assert_allclose(dR, quat_xyzw_to_R(q) @ skew(w), atol=1e-8)
        assert abs(q @ qd) < 1e-15


@pytest.mark.parametrize("reference", rm.REFERENCES)
def test_run_stays_on_SO3_and_keeps_eq15(reference, I_ROBOT):
    case = rc.random_case(np.random.default_rng(3), I_ROBOT, math.radians(120.0), reference)
    run = rm.simulate(case, 2.5, 0.1)
    assert run.quat_norm_drift < 1e-9
    for t in run.t:
        y = run.state_at(float(t))
        R = quat_xyzw_to_R(y[:4])
        assert np.abs(R.T @ R - np.eye(3)).max() < 1e-14
    # the piecewise integration splits Task 1 at its ramp end (2 s)
    assert len(run.segments) == (2 if reference == "task1" else 1)


@given(st.deferred(lambda: reduced_cases(rc.robot_inertia())))
def test_L1_REDUCED_property(case):
    """L1-REDUCED for any drawn case (I_0 near the robot's, c0, c1 in [30, 75], errors up to 120°,
    tracked or constant R_d), over 1.5 s."""
    run = rm.simulate(case, 1.5, 0.02)
    m, arrays = rk.l1_margins(run)
    assert rk.l1_violations(run, arrays, 0) == []
    assert m.n_dvdt > 50


def test_check_l1_reduced_quick_passes_and_is_deterministic(I_ROBOT):
    a = rk.check_l1_reduced(np.random.default_rng(11), quick=True, G_B_I_ref=I_ROBOT)
    assert a.passed, a.violations[:3]
    m = a.measured
    assert m["worst_vdot_ratio"] <= rk.VDOT_TOL and m["worst_eq22_23_rel"] <= rk.EQ22_23_RTOL
    assert m["worst_dvdt_rel"] <= rk.DVDT_RTOL
    json.dumps(a.to_dict())
    b = rk.check_l1_reduced(np.random.default_rng(11), quick=True, G_B_I_ref=I_ROBOT)
    assert json.dumps(a.to_dict()) == json.dumps(b.to_dict())  # bit for bit
    c = rk.check_l1_reduced(np.random.default_rng(12), quick=True, G_B_I_ref=I_ROBOT, n_cases=1)
    assert c.measured["cases"][0]["c0"] != a.measured["cases"][0]["c0"]


def test_L1_checks_have_power_with_the_papers_printed_c1_term(I_ROBOT):
    """With ^{G[B]}I⁻¹ ≠ I_0⁻¹ in the c1 term (the paper's print) the quadratic form of V̇ can be
    indefinite (eq18a_form_min_eig < 0); started on its negative direction, V̇ > 0 and (22) ≠ (23):
    l1_violations reports both, while (22) still equals the numerical dV/dt (the chain rule)."""
    c0, c1 = 30.0, 75.0
    I1 = rc.inertia_near(I_ROBOT, np.array([0.3, 1.0, 1.0]), np.zeros(3))  # the light axis 70 % lighter
    assert eq18a.eq18a_form_min_eig(I_ROBOT, I1, c0, c1) < 0
    P, P1 = np.linalg.inv(I_ROBOT), np.linalg.inv(I1)
    X = -0.5 * c1 * (P - P1)
    lam, vec = np.linalg.eigh(np.block([[c0 * P, X], [X.T, c1 * P1]]))
    a, b = vec[:3, 0], vec[3:, 0]  # a = h̃̇ + skv (skv = 0 at E0 = 1), b = h̃
    case = rm.ReducedCase(G_B_I0=I_ROBOT, c0=c0, c1=c1, omega_tilde0=P @ b, h_tilde_dot0=a, reference="constant")
    run = rm.simulate(case, 0.5, 0.01, inertia=rm.InertiaPath(np.array([0.0, 10.0]), np.array([I1, I1])))
    assert run.Vdot[0] > 0
    m, arrays = rk.l1_margins(run)
    kinds = {v.quantity for v in rk.l1_violations(run, arrays, 0)}
    assert kinds == {"(22) vs (23): relative difference", "Vdot(22) <= 1e-9 max(1, V)"}
    assert m.dvdt <= rk.DVDT_RTOL
    # and the same state with the proof's I_0⁻¹ has no violation
    run0 = rm.simulate(case, 0.5, 0.01)
    assert rk.l1_violations(run0, rk.l1_margins(run0)[1], 0) == []


def test_l1_local_small_configs_pass_and_fail(I_ROBOT):
    """Constant R_d from 60°, c0 = c1 = 52.5: the error falls below 1° at about the time the linear
    rate (0.5 1/s) predicts, within the 1.5× bound; from 178° (far outside the linear region) it
    takes 2.5× the prediction: the rate requirement fails. Along Task 1's R_d(t) the Floquet rate
    (0.13 1/s) is the prediction, and the loop meets it."""
    ok = rk.check_l1_local(np.random.default_rng(0), G_B_I_ref=I_ROBOT, required_deg=(60.0,), gains=((52.5, 52.5),),
                           references=("constant",), scan_deg=())
    assert ok.passed and ok.measured["largest_converged_initial_error_deg"] == 60.0
    run = ok.measured["runs"][0]
    assert run["linear_rate"] == pytest.approx(0.5, rel=1e-9) and run["predicted_time_s"] == pytest.approx(
        math.log(60.0) / 0.5, rel=1e-9)
    assert run["convergence_time_s"] <= 1.5 * run["predicted_time_s"]
    bad = rk.check_l1_local(np.random.default_rng(0), G_B_I_ref=I_ROBOT, required_deg=(178.0,), gains=((52.5, 52.5),),
                            references=("constant",), scan_deg=())
    assert not bad.passed
    v = bad.violations[0]
    assert v.value > v.bound == bad.measured["runs"][0]["bound_s"]
    run = bad.measured["runs"][0]
    assert not run["within_bound"] and (run["convergence_time_s"] is None or run["convergence_time_s"] > v.bound)
    tr = rk.check_l1_local(np.random.default_rng(0), G_B_I_ref=I_ROBOT, required_deg=(30.0,), gains=((52.5, 52.5),),
                           references=("task1",), scan_deg=())
    assert tr.passed and tr.measured["runs"][0]["linear_rate"] == pytest.approx(0.1297, abs=1e-3)


def test_local_tolerance_is_tight_enough_for_a_1_degree_criterion(I_ROBOT):
    case = rm.ReducedCase(G_B_I0=I_ROBOT, c0=40.0, c1=60.0, E0=fr.axis_angle_to_R(np.array([0.0, 1.0, 1.0]), 1.0),
                          reference="constant")
    a = rm.simulate(case, 10.0, 1.0, rtol=rm.LOCAL_TOL, atol=rm.LOCAL_TOL)
    b = rm.simulate(case, 10.0, 1.0, rtol=1e-11, atol=1e-11)
    assert np.degrees(np.abs(a.rot_error - b.rot_error)).max() < 1e-8


def test_inertia_drift_has_the_requested_size_and_stays_spd(I_ROBOT):
    d = rm.InertiaDrift(I_ROBOT, rc.random_symmetric_unit(np.random.default_rng(2)), 0.4, 8.0)
    ts = np.linspace(0.0, 8.0, 801)
    ratios = [np.linalg.norm(d(t) - I_ROBOT) / np.linalg.norm(I_ROBOT) for t in ts]
    assert abs(max(ratios) - 0.4) < 1e-9 and ratios[0] < 1e-15
    assert min(np.linalg.eigvalsh(d(t)).min() for t in ts) > 0


def test_inertia_path_interpolates_and_feeds_eq18a(I_ROBOT):
    ts = np.linspace(0.0, 4.0, 41)
    drift = rm.InertiaDrift(I_ROBOT, np.diag([1.0, -1.0, 0.5]), 0.1, 4.0)
    path = rm.InertiaPath(ts, np.array([drift(t) for t in ts]))
    for t in ts:
        np.testing.assert_allclose(path(t), drift(t), atol=1e-12)
    np.testing.assert_allclose(path(1.05), drift(1.05), rtol=1e-4)
    r = eq18a.check_eq18a_inertia(np.random.default_rng(1), G_B_I_ref=I_ROBOT, inertia_path=path, ratios=(0.1,),
                               n_per=1, t_final=1.0)
    assert set(r.measured["by_variant"]) == {"drift 0.1", "robot inertia path"}
    assert abs(r.measured["robot_path_max_drift_ratio"] - 0.1) < 1e-3
    json.dumps(r.to_dict())


def test_explore_writes_cases_and_replays_the_worst_bit_for_bit(tmp_path):
    s = run_explore(3, tmp_path, seed=1, horizon=0.5)
    lines = (tmp_path / "cases.jsonl").read_text().splitlines()
    assert len(lines) >= 6
    for prop in ("L1-REDUCED", "RANK"):
        info = s["properties"][prop]
        assert not info["falsified"], info["error"]
        w = info["worst"]
        assert w["command"].endswith(f"--line {w['index']}")
        out = replay(tmp_path / "cases.jsonl", w["index"])
        assert out["identical_to_recorded"]
    assert json.loads((tmp_path / "summary.json").read_text())["properties"].keys() == {"L1-REDUCED", "RANK"}
