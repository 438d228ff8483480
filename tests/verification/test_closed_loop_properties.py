"""Closed-loop properties with the controller FMU in the loop and the falsification
search: real DART plant, the controller FMU (pythonfmu, built once here) driven by fmpy,
pinocchio and OSQP inside it; no mocks.

A case: the hover reference (level attitude R_d) flown for 2 s by the task-based controller with
gains c0, c1 ∈ [30, 75], the plant starting at rest rotated by R_off = exp(θ S(a)), θ ≤ 15°,
I_R_B(0) = R_off R_d, at the home posture with the thrusts trimmed at that attitude.

Measured at this commit: the V property holds wherever it was checked (worst
(V_{k+1} − V_k)/max(1, V_k) over assumption-holding steps: 6.4e-14 in the property's 10 examples,
at zero offset where V is rounding; 1.2e-13 in ``python -m verification.search.falsify run --examples 60
--seed 0``, offsets up to 30°). Lemma 1's premises rarely hold at a tilted start (inputs at their
bounds, or the (20) residual above its 0.05 tolerance), so most of those steps are not checked.
One counterexample is pinned as a strict xfail (it turns into a failure once fixed): the robot
tumbles from 15° about two horizontal axes at the home posture. A second one (OSQP at its
iteration limit from a 1.8° tilt) was fixed by a cold-start retry in controller/qp.py and is now a
regression test.
"""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from controller.frames import axis_angle_to_R
from controller.params import ControllerParams
from controller.references import make_reference
from plant.trim import bounded_least_squares
from reports.bundle import bundle_from_dict
from reports.trace import Trace
from verification.lemma1.sampled import lemma1_steps
from verification.loops.cosim import run_cosim
from verification.search.falsify import (
    exploration_bundle,
    exploration_traces,
    replay,
    run_falsify,
)
from verification.search.falsify_case import TARGETS, case_inputs, closed_loop_measures
from verification.search.strategies import gains, unit_vectors

MAX_OFFSET = math.radians(15.0)
HORIZON = 2.0
ROT_MARGIN = math.radians(5.0)  # rotation error stays below the initial one + 5°
COM_MAX = 0.5  # [m]


@pytest.fixture(scope="module")
def controller_fmu(urdf, tmp_path_factory):
    """JetcubController.fmu built from the working tree (about 1 s)."""
    from fmus.build import build_fmu

    return build_fmu("controller", urdf, tmp_path_factory.mktemp("fmu"))


def fly_tilted(urdf, model, fmu, axis, angle, c0, c1):
    """(trace, I_R_B(0)) of one 2 s hover with the FMU from a start rotated by angle about axis."""
    ref = make_reference("hover")
    I_R_B0 = axis_angle_to_R(np.asarray(axis, dtype=float), angle) @ ref.sample(0.0).I_R_d
    # s = home: loop_setup trims the thrusts at this attitude but keeps the posture (without s it
    # would search a hovering posture, seconds per attitude; a tilted home posture need not hover)
    # I_0 frozen at t = 0 as Lemma 1's (15) has it (at hover the default re-freeze would redefine it every step)
    trace = run_cosim(urdf, ref, ControllerParams(c0=c0, c1=c1, I0_refreeze=False), HORIZON,
                      initial={"I_R_B": I_R_B0, "s": model.home},
                      record_links=False, controller_fmu=fmu)
    return trace, I_R_B0


def check_start_trim(trace, model, I_R_B0):
    """The run starts at I_R_B0 with the thrusts of the box-constrained least-squares trim at that
    attitude — recomputed with pinocchio's A(q) (controller.model), not DART's."""
    np.testing.assert_allclose(trace["I_R_B"][0], I_R_B0, rtol=0, atol=1e-9)  # DART round trip: ~1e-12
    np.testing.assert_array_equal(trace["s"][0], model.home)
    T0 = trace["T"][0]
    np.testing.assert_array_equal(T0, trace.meta["trim_T"])
    k = model.evaluate(trace["I_p_B"][0], I_R_B0, model.home)
    lo, hi = np.array(trace.meta["T_min"]), np.array(trace.meta["T_max"])
    T_pin = bounded_least_squares(k.A, model.gravity_wrench(), lo, hi)
    np.testing.assert_allclose(T0, T_pin, atol=1e-6)
    assert abs(np.linalg.norm(k.A @ T0 - model.gravity_wrench()) - trace.meta["trim_residual"]) < 1e-6


def test_tilted_starts_stay_bounded_and_V_decreases(urdf, model, controller_fmu):
    """Property (``ci`` profile, 8 examples + 2 explicit): every run is bounded (no divergence,
    no QP failure, finite, rotation error <= initial + 5°, CoM error < 0.5 m) and V rises over no
    checked control period more than its measured premise residuals allow (L1-CLOSED-LOOP's check,
    verification.lemma1.sampled). Across the examples some periods must be informative (Lemma 1
    predicts a decrease the residuals cannot mask: the V check is not vacuous)."""
    seen = []

    @settings(max_examples=8)
    @given(unit_vectors(), st.floats(0.0, MAX_OFFSET, allow_nan=False), gains())
    @example(np.array([0.0, 1.0, 0.0]), MAX_OFFSET, (30.0, 75.0))
    @example(np.array([1.0, 0.0, 0.0]), MAX_OFFSET, (75.0, 30.0))
    def prop(axis, angle, g):
        trace, I_R_B0 = fly_tilted(urdf, model, controller_fmu, axis, angle, *g)
        check_start_trim(trace, model, I_R_B0)
        # bounded
        assert trace.meta["diverged"] is None, trace.meta["diverged"]
        assert trace["t"].size == round(HORIZON / 0.01) + 1
        assert np.all(trace["qp_status"] == 0)
        for key in ("I_p_B", "I_R_B", "T", "u1", "u2", "s", "V"):
            assert np.all(np.isfinite(trace[key])), key
        rot = trace["rot_error"]
        assert abs(rot[0] - angle) < 1e-9
        assert rot.max() < rot[0] + ROT_MARGIN, (math.degrees(rot.max()), math.degrees(rot[0]))
        com = np.linalg.norm(trace["com_error"], axis=1)
        assert com.max() < COM_MAX, com.max()
        # V over every checked held control period: no rise beyond the residual allowance
        L = lemma1_steps(trace)
        bad = np.flatnonzero(L.violated)
        assert bad.size == 0, [(float(L.t[i]), float(L.dV[i]), float(L.allowance[i])) for i in bad[:5]]
        assert L.checked.sum() == L.t.size  # I_0 frozen, no QP failure: every period is checked
        seen.append(int(L.informative.sum()))

    prop()
    assert sum(seen) > 0, seen


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "falsified (verification.search.falsify): 15° about the horizontal axis (1, -1, 0)/√2 at the home "
    "posture, c0 = c1 = 50, FMU in the loop: the robot tumbles, rotation error 15° -> 90° at t = 1.12 s, "
    "max 179.4°, CoM error 4.25 m at 2 s. The start trim has left_arm at T = 0 (its lower limit) and an "
    "input bound is active at every step (Lemma 1's premises never hold). Also at the four corners of "
    "[30, 75]² (max 177-180°) and about (-1, -1, 0)/√2 (179.7°); 13.5° gives 0.8° of overshoot, 12° none; "
    "the other 22 of 24 horizontal axes recover at 15°. From a posture trimmed to hover at that attitude "
    "(trim_search.trim_posture) the same start recovers with no overshoot, even at 30°."))
def test_known_counterexample_15deg_tilt_tumbles(urdf, model, controller_fmu):
    axis = np.array([1.0, -1.0, 0.0]) / math.sqrt(2.0)
    trace, _ = fly_tilted(urdf, model, controller_fmu, axis, MAX_OFFSET, 50.0, 50.0)
    rot = trace["rot_error"]
    com = np.linalg.norm(trace["com_error"], axis=1)
    assert rot.max() < rot[0] + ROT_MARGIN and com.max() < COM_MAX, (math.degrees(rot.max()), com.max())


def test_former_counterexample_qp_iteration_limit_now_solves(urdf, model, controller_fmu):
    """Found by the falsification (60-example search, seed 0): 1.78° about (0.969, 0, -0.247),
    c0 = 38.8, c1 = 35.0 — OSQP stopped at its 10000-iteration limit at the second control step
    from the warm start and the controller held its safe input. Fixed in controller/qp.py: a
    non-converged warm-started solve is repeated once from a cold start (3500 iterations here)."""
    axis = np.array([0.9690754704354682, 0.0, -0.24676452865084975])
    trace, _ = fly_tilted(urdf, model, controller_fmu, axis, math.radians(1.78), 38.8, 35.0)
    assert np.all(trace["qp_status"] == 0), (trace["t"][trace["qp_status"] != 0], trace["qp_iterations"][:3])


# ---------------------------------------------------------------------------------------------
# the falsification search and the exploration bundle, on tiny budgets
# ---------------------------------------------------------------------------------------------

VERDICTS = {"suite_version": "test", "passed": True, "requirements": [],
            "provenance": {"git_commit": "0" * 40, "packages": {}, "fmu_sha256": {}, "seed": 0,
                           "started": "2024-01-01T00:00:00", "duration_s": 0.0}}


def run_command(cmd: str) -> dict:
    """Run a reproduce command exactly as written (shell), return the JSON it prints."""
    res = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    out = res.stdout
    return json.loads(out[out.index("{"):])


def check_exploration(summary: dict, out_dir) -> None:
    """Schema (reports.verdicts, reports.bundle), files and trace labels of an exploration summary."""
    assert set(summary) == {"examples_run", "profile", "seed", "command", "observations", "worst_cases"}
    traces = exploration_traces(out_dir) if (out_dir / "exploration.json").is_file() else {
        w["trace"]: f"{w['trace']}.npz" for w in summary["worst_cases"] if w["trace"]}
    b = bundle_from_dict({"schema": "jetcub-results/1", "verdicts": VERDICTS, "traces": traces,
                          "exploration": summary}, base_dir=out_dir)
    assert b.exploration.examples_run == summary["examples_run"]
    for label in traces:
        tr = b.trace(label)
        assert tr["t"][0] == 0.0 and "link_p" in tr.rows
    json.dumps(summary, allow_nan=False)


def test_run_falsify_files_schema_and_bit_for_bit_replay(tmp_path):
    s = run_falsify(3, tmp_path, seed=0)
    assert s["examples_run"] == 3 and s["seed"] == 0
    lines = [json.loads(x) for x in (tmp_path / "falsify_cases.jsonl").read_text().splitlines()]
    assert [r["index"] for r in lines] == [1, 2, 3] and s["observations"] == str(tmp_path / "falsify_cases.jsonl")
    for r in lines:
        assert {"lemma1_margin", "rank_ratio_min", "sv3_min"} <= set(r["measures"])
        assert r["measures"]["rank_ratio_min"] > 0 and r["measures"]["sv3_min"] > 0
        assert r["inputs"]["angle_rad"] <= math.radians(30.0) and 30 <= r["inputs"]["c0"] <= 75
    check_exploration(s, tmp_path)
    assert {w["property"] for w in s["worst_cases"]} == {p for p, *_ in TARGETS.values()}
    by_key = {TARGETS[k][0]: k for k in TARGETS}
    for w in s["worst_cases"]:
        key = by_key[w["property"]]
        rec = next(r for r in lines if r["command"] == w["reproduce"])
        assert rec["measures"][key] == w["value"] and rec["inputs"] == w["inputs"]
        vals = [r["measures"][key] for r in lines if r["measures"][key] is not None]
        assert w["value"] == (max(vals) if TARGETS[key][2] == "max" else min(vals))
        # the saved trace is the worst case's run: same measures from the file
        assert closed_loop_measures(Trace.load(tmp_path / f"{w['trace']}.npz")) == rec["measures"]
    # the reproduce command of the Lemma 1 worst case, run as written in a fresh process
    w = s["worst_cases"][0]
    assert w["property"] == "L1-CLOSED-LOOP"
    out = run_command(w["reproduce"])
    assert out["identical_to_recorded"] and out["measures"]["lemma1_margin"] == w["value"]
    # in-process replay of another worst case (σ6/σ1) too
    rank = next(x for x in s["worst_cases"] if x["property"] == "RANK-A-BBAR")
    line = int(rank["reproduce"].rsplit(" ", 1)[1])
    assert replay(tmp_path / "falsify_cases.jsonl", line)["measures"]["rank_ratio_min"] == rank["value"]


def test_falsify_with_the_fmu_gives_the_direct_loop_bit_for_bit(tmp_path, controller_fmu):
    inputs = case_inputs(np.array([0.6, 0.8, 0.0]), math.radians(20.0), 41.0, 63.0)
    from verification.search.falsify_case import evaluate_case

    direct, _ = evaluate_case(inputs, record_links=False)
    fmu, _ = evaluate_case(dict(inputs, loop="fmu", controller_fmu=str(controller_fmu)), record_links=False)
    assert direct == fmu and direct["n_steps"] == 200


def test_exploration_bundle_tiny(tmp_path):
    s = exploration_bundle(tmp_path, quick=True, seed=3, n_explore=2, n_falsify=2)
    doc = json.loads((tmp_path / "exploration.json").read_text())
    assert doc == s
    check_exploration(s, tmp_path)
    props = [w["property"] for w in s["worst_cases"]]
    assert {"L1-REDUCED", "RANK-A-BBAR", "SV-JW", "L1-CLOSED-LOOP", "CL-BOUNDED"} <= set(props)
    assert s["examples_run"] == 2 + 2 + 2
    obs = [json.loads(x) for x in (tmp_path / s["observations"]).read_text().splitlines()]
    assert [o["source"] for o in obs] == ["explore"] * 4 + ["falsify"] * 2
    # the reduced-loop worst case replays bit for bit from its command
    red = next(w for w in s["worst_cases"] if w["property"] == "L1-REDUCED")
    out = run_command(red["reproduce"])
    assert out["identical_to_recorded"]
    # deterministic with the seed: the bundle's falsification = a standalone run with that seed
    alone = run_falsify(2, tmp_path / "again", seed=3)
    a = [json.loads(x) for x in (tmp_path / "falsify_cases.jsonl").read_text().splitlines()]
    b = [json.loads(x) for x in (tmp_path / "again" / "falsify_cases.jsonl").read_text().splitlines()]
    assert [(r["inputs"], r["measures"]) for r in a] == [(r["inputs"], r["measures"]) for r in b]
    assert [w["value"] for w in alone["worst_cases"]] == [w["value"] for w in s["worst_cases"]
                                                          if w["trace"] is not None]
