"""Robustness margins: the search on synthetic problems (a known threshold, a non-monotone axis,
an evaluation that raised), a real short margin search with its rows (info, and error for a run
that raised), the results bundle's margins section, and the imperfect loop (a k-period delay,
a command delay, a flame-out judged against the bounds in force, the nominal start posture of a
mismatched plant, nothing changed with every imperfection at zero). Real DART, pinocchio, OSQP."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.laws import FlightController
from controller.params import ControllerParams
from controller.references import make_reference
from controller.signals import Measurement
from plant.dart_plant import PlantConfig
from plant.sensors import InterfaceConfig
from verification.loops.closed_loop import loop_setup, run_closed_loop, scheduled_s_r, to_refpoint
from verification.loops.imperfections import AXES, loop_config, parse_spec, spec_text
from verification.pipeline import robustness as rb
from verification.pipeline import robustness_plan as rp
from verification.pipeline import robustness_rows as rr
from verification.requirements.figures import scenario_figures
from verification.search.margins import MarginSearch, bisect_margin, run_searches

# --- the search on synthetic problems ----------------------------------------------------------


def test_bisection_finds_a_known_threshold_deterministically():
    """passes(x) = x < 0.3712 on [0, 1], tolerance 1e-3: the margin brackets the threshold within
    the tolerance, after the grid (4 points) and ceil(log2((1/3)/1e-3)) = 9 bisection steps."""
    threshold = 0.3712
    calls = []

    def passes(x):
        calls.append(x)
        return x < threshold

    r = bisect_margin(passes, hi=1.0, tol=1e-3, grid=3)
    assert r["status"] == "margin"
    assert r["margin"] < threshold <= r["first_fail"] and r["width"] <= 1e-3
    assert len(calls) == len(set(calls)) == 4 + math.ceil(math.log2((1 / 3) / 1e-3))
    assert bisect_margin(lambda x: x < threshold, hi=1.0, tol=1e-3, grid=3) == r  # deterministic
    # an integer axis: every value flown, no bisection
    k = bisect_margin(lambda x: x < 2, hi=3, tol=1, values=(0, 1, 2, 3))
    assert (k["status"], k["margin"], k["first_fail"]) == ("margin", 1.0, 2.0)
    assert [x for x, _ in k["samples"]] == [0.0, 1.0, 2.0, 3.0]
    held = bisect_margin(lambda x: True, hi=0.5, tol=0.01)
    assert (held["status"], held["margin"], held["first_fail"]) == ("holds", 0.5, None)
    none = bisect_margin(lambda x: False, hi=0.5, tol=0.01)
    assert (none["status"], none["margin"], none["first_fail"]) == ("fails-at-zero", None, 0.0)


def test_a_non_monotone_axis_is_reported_as_such():
    """passes fails on [0.2, 0.5) only: the grid sees pass, fail, pass, pass; the result names the
    first failure (bisected) and the magnitudes that pass again above it — not a margin."""
    r = bisect_margin(lambda x: not (0.2 <= x < 0.5), hi=1.0, tol=0.01, grid=3)
    assert r["status"] == "non-monotone"
    assert r["margin"] < 0.2 <= r["first_fail"] and r["width"] <= 0.01
    assert r["passes_above"] == [2 / 3, 1.0]


def test_a_run_that_raised_makes_the_search_an_error():
    def passes(x):
        if x > 0.6:
            raise RuntimeError("plant diverged")
        return True

    r = bisect_margin(passes, hi=1.0, tol=0.01, grid=3)
    assert r["status"] == "error" and r["margin"] is None
    assert "plant diverged" in r["error"]["info"] and r["error"]["magnitude"] > 0.6
    with pytest.raises(ValueError, match="tol"):
        MarginSearch(1.0, 0.0)


def test_searches_run_in_lockstep_rounds():
    """run_searches evaluates every search's pending magnitudes together (one executor map per round)."""
    rounds = []

    def evaluate(ask):
        rounds.append(len(ask))
        return [(x < {"a": 0.3, "b": 0.7}[k], None) for k, x in ask]

    out = run_searches({"a": MarginSearch(1.0, 0.1, 1), "b": MarginSearch(1.0, 0.1, 1)}, evaluate)
    assert rounds[0] == 4 and all(n == 2 for n in rounds[1:]) and len(rounds) == 1 + 4
    assert out["a"]["margin"] < 0.3 <= out["a"]["first_fail"] and out["b"]["margin"] < 0.7 <= out["b"]["first_fail"]


def test_imperfection_specs_round_trip_and_bad_ones_are_named():
    spec = {"jet-lag": 0.05, "meas-delay": 1.0, "flameout": ("left_arm", 5.0)}
    assert parse_spec(spec_text(spec)) == spec
    with pytest.raises(ValueError, match="unknown axis 'lag'"):
        parse_spec("lag=0.1")
    with pytest.raises(ValueError, match="expected one of \\(0, 1, 2, 3\\)"):
        loop_config({"meas-delay": 1.5})
    assert {a.rid for a in AXES} >= {"MARGIN-JET-LAG", "MARGIN-MEAS-DELAY", "MARGIN-WEAK-JET"}


# --- a real short campaign ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def mass_campaign():
    """The mass axis only, Task 1's first 3 s, the task-based controller: bracket [0, 2] %,
    tolerance 0.5 %: 4 runs (the failing ones stop at their first violation)."""
    plan = rp.RobustnessPlan(axes=("mass",), controllers=("task-based",), tasks=("task1",), duration=3.0, grid=1,
                             combos=0, fault_jets=(), brackets={"mass": (2.0, 0.5)})
    return rb.run_robustness(plan, seed=7)


def test_a_real_margin_search_on_one_axis(mass_campaign):
    doc = mass_campaign
    ch = doc["axes"]["mass"]["chains"]["task-based/task1"]
    assert ch["status"] == "margin" and ch["first_fail"] - ch["margin"] <= 0.5
    assert 0.0 <= ch["margin"] < ch["first_fail"] <= 2.0
    assert "TASK1-COM" in ch["failing"] and "--replay 'mass=" in ch["replay"]
    assert [s["x"] for s in ch["samples"]][:1] == [0.0] and doc["runs"] == len(ch["samples"])
    rows = {v.id: v for v in rr.margin_verdicts(doc)}
    v = rows["MARGIN-MASS"]
    assert v.status == "info" and "Task 1 up to Δm" in v.measured and "replay: jetcub robustness" in v.measured
    assert v.value == ch["margin"]
    assert rows["MARGIN-JET-LAG"].status == "n/a" and rows["FAULT-FLAMEOUT"].status == "n/a"


def test_the_replay_flies_the_failing_run_to_its_end(mass_campaign, tmp_path):
    ch = mass_campaign["axes"]["mass"]["chains"]["task-based/task1"]
    res = rb.replay(f"mass={ch['first_fail']!r}", "task1", "task-based", 3.0, 7, tmp_path)
    figs = {f["id"]: f for f in res["figures"]}
    assert figs["TASK1-COM"]["status"] == "fail" and res["simulated_s"] == pytest.approx(3.0)
    assert (tmp_path / "replay.npz").is_file() and (tmp_path / "replay.json").is_file()


def test_a_margin_row_is_an_error_when_a_run_raised():
    """A thrust noise of 150 % is not a valid PlantConfig: the run at the bracket's end raises, the
    search and its MARGIN row are errors naming it (never a margin)."""
    plan = rp.RobustnessPlan(axes=("thrust-noise",), controllers=("task-based",), tasks=("task1",), duration=0.3,
                             grid=1, combos=0, fault_jets=(), brackets={"thrust-noise": (1.5, 0.5)})
    doc = rb.run_robustness(plan, seed=7)
    v = {r.id: r for r in rr.margin_verdicts(doc)}["MARGIN-THRUST-NOISE"]
    assert v.status == "error" and "thrust_noise_std" in v.reason and v.value is None


def test_the_margins_section_validates_and_renders(mass_campaign, tmp_path):
    from reports.bundle import bundle_from_dict, bundle_to_dict
    from reports.html.figures import _Figures
    from reports.html.margins import _margins_section
    from reports.validation import SchemaError
    from verification.requirements.registry import verdicts_document

    doc = mass_campaign
    verdicts = verdicts_document(rr.margin_verdicts(doc), {"git_commit": "x", "packages": {}, "fmu_sha256": {},
                                                           "seed": 7, "started": "now", "duration_s": 1.0}, "0",
                                 registered=False)
    section = rr.margins_bundle(doc)
    b = bundle_from_dict({"schema": "jetcub-results/1", "verdicts": verdicts, "margins": section}, tmp_path)
    assert b.margins.axes[0].chains[0].status == "margin"
    assert bundle_to_dict(b)["margins"]["axes"][0]["chains"][0]["margin"] == section["axes"][0]["chains"][0]["margin"]
    html = _margins_section(b.margins, _Figures(200))
    assert "MARGIN-MASS" in html and "worst figure" in html and html.count("Plotly.newPlot") == 1
    bad = {**section, "axes": [{**section["axes"][0], "chains": [{**section["axes"][0]["chains"][0],
                                                                  "status": "great"}]}]}
    with pytest.raises(SchemaError, match=r"results\.margins\.axes\[0\]\.chains\[0\]\.status"):
        bundle_from_dict({"schema": "jetcub-results/1", "verdicts": verdicts, "margins": bad}, tmp_path)


# --- the imperfect loop ---------------------------------------------------------------------------

def _run(urdf, duration=0.3, scenario="hover", **kw):
    return run_closed_loop(urdf, make_reference(scenario), ControllerParams(), duration, record_links=False, **kw)


def test_every_imperfection_at_zero_is_the_perfect_loop_bit_for_bit(urdf):
    a = _run(urdf)
    b = _run(urdf, plant_config=PlantConfig(), interface=InterfaceConfig(), controller_urdf=urdf)
    assert set(a.rows) == set(b.rows) and set(a.meta) == set(b.meta) and "imperfections" not in b.meta
    for k in sorted(set(a.rows) - {"qp_solve_time_s"}):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("k", [1, 3])
def test_a_k_period_measurement_delay_shifts_the_controllers_view_by_k_periods(urdf, k):
    """The controller sees the plant state of k control periods earlier (the first reading during
    the first k steps): a fresh controller fed the plant's own states shifted by k periods
    computes the same commands, bit for bit."""
    ref = make_reference("hover")
    tr = _run(urdf, interface=InterfaceConfig(measurement_delay=k))
    assert tr.meta["imperfections"] == {"interface": {"measurement_delay": k}}
    src = np.maximum(np.arange(len(tr["t"])) - k, 0)
    np.testing.assert_array_equal(tr["meas_I_p_B"], tr["I_p_B"][src])
    np.testing.assert_allclose(tr["meas_t"], tr["t"][src], rtol=0, atol=1e-12)  # when each reading was taken
    setup = loop_setup(urdf, ref, ControllerParams(), 0.3, record_links=False)
    ctrl = FlightController(setup.model, setup.params)
    state = ctrl.initial_state()
    for j, i in enumerate(src):
        meas = Measurement(tr["I_p_B"][i], tr["I_R_B"][i], tr["I_v_B"][i], tr["I_omega_B"][i], tr["s"][i],
                           tr["ds"][i], tr["T"][i])
        u1, u2, state, _ = ctrl.step(state, meas, to_refpoint(ref.sample(tr["t"][j]),
                                                              scheduled_s_r(setup.schedule, ref, tr["t"][j])))
        np.testing.assert_array_equal(u1, tr["u1"][j])
        np.testing.assert_array_equal(u2, tr["u2"][j])
    assert np.abs(tr["I_p_B"][-1] - _run(urdf)["I_p_B"][-1]).max() > 0  # the delay changes the flight


def test_a_command_delay_applies_the_previous_command(urdf):
    tr = _run(urdf, interface=InterfaceConfig(command_delay=1))
    np.testing.assert_array_equal(tr["u1_applied"][0], 0.0)
    np.testing.assert_array_equal(tr["u1_applied"][1:], tr["u1"][:-1])
    np.testing.assert_array_equal(tr["u2_applied"][1:], tr["u2"][:-1])
    # the plant integrated the applied command: T_cmd(k+1) = T_cmd(k) + u1_applied(k) h
    h = tr.meta["period_s"]
    np.testing.assert_allclose(tr["T_cmd"][1:], tr["T_cmd"][:-1] + tr["u1_applied"][:-1] * h, atol=1e-9)


def test_a_flame_out_is_judged_against_the_bounds_in_force(urdf):
    """After the left arm jet's flame-out at 0.5 s its actual-thrust bound is 0 N: the Trace records
    it, THRUST-MAX fails from the hold that ends at the fault (the controller, not told, keeps
    commanding thrust), the actual thrust is 0 and the plant's bound clips are counted."""
    tr = _run(urdf, 1.0, plant_config=PlantConfig(fault_jet="left_arm", fault_jet_t=0.5))
    t = tr["t"]
    np.testing.assert_array_equal(tr["T_hi"][t < 0.5 - 1e-9, 0], 130.0)
    np.testing.assert_array_equal(tr["T_hi"][t >= 0.5 - 1e-9, 0], 0.0)
    np.testing.assert_array_equal(tr["T"][t >= 0.5 - 1e-9, 0], 0.0)
    assert tr["T_cmd"][-1, 0] > 0 and tr["plant_thrust_bound_clips"][-1, 0] > 0
    figs = {f.id: f for f in scenario_figures(tr)}
    assert figs["THRUST-MAX"].status == "fail" and figs["THRUST-MAX"].violations[0][0] == pytest.approx(0.49)
    assert figs["PLANT-CLIP"].status == "fail"
    nominal = {f.id: f for f in scenario_figures(_run(urdf, 1.0))}
    assert nominal["THRUST-MAX"].status == "pass" and nominal["PLANT-CLIP"].status == "pass"


def test_a_mismatched_plant_starts_in_the_posture_the_controller_knows(urdf):
    """A tilted arm jet makes the plant's home-posture trim inexact, but the start posture is the
    controller's (nominal) one: Task 1 starts at home, like the matched run, untrimmed."""
    cfg = loop_config({"jet-tilt": 2.0})
    assert cfg.controller_urdf == urdf and cfg.urdf != urdf
    mm = run_closed_loop(cfg.urdf, make_reference("task1"), ControllerParams(), 0.05, record_links=False,
                         controller_urdf=cfg.controller_urdf)
    ok = run_closed_loop(urdf, make_reference("task1"), ControllerParams(), 0.05, record_links=False)
    assert mm.meta["posture_trimmed"] is False and mm.meta["trim_residual"] > 1e-3
    np.testing.assert_array_equal(mm["s"][0], ok["s"][0])
    assert mm.meta["imperfections"]["controller_urdf"] == urdf.name


def test_the_cli_replays_and_rejects_a_bad_spec(tmp_path, capsys):
    from verification.cli import main

    assert main(["robustness", "--replay", "lag=1", "--out", str(tmp_path)]) == 2
    assert "unknown axis 'lag'" in capsys.readouterr().err
    # 2.2 s: Task 1's rotation RMS is judged from t = 2 s (a shorter replay is an error, exit 3)
    assert main(["robustness", "--replay", "jet-lag=0.05", "--duration", "2.2", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "replay.mcap").is_file()


def test_a_flame_out_after_the_run_already_left_the_bounds_is_not_judged_bounded():
    """A run that is outside the bounds before the fault (the momentum-based baseline's rotation
    error passes 90° in Task 1 on the perfect loop too) is not called bounded, nor "bounded for a
    negative time": bounded is null and the finding says why; after the fault it is judged."""
    from verification.pipeline import robustness as rb
    from verification.search.margins import make_job

    plan = rp.FULL
    job = make_job("task1", "momentum-based", {"flameout": ("left_arm", plan.fault_t)}, seed=1)

    def res(bounded_until):
        return {"figures": [], "bounded_until": bounded_until, "simulated_s": 20.0, "diverged": None}

    before = rb._fault(plan, "momentum-based", "left_arm", job, res(plan.fault_t - 0.83), None)
    after = rb._fault(plan, "momentum-based", "left_arm", job, res(plan.fault_t + 0.5), None)
    never = rb._fault(plan, "momentum-based", "left_arm", job, res(None), None)
    assert before["bounded"] is None and before["bounded_for_s"] is None
    assert after["bounded"] is False and after["bounded_for_s"] == pytest.approx(0.5)
    assert never["bounded"] is True and never["bounded_for_s"] == pytest.approx(20.0 - plan.fault_t)
    doc = {"plan": {"controllers": ["momentum-based"]}, "faults": [before, after]}
    text = rr.fault_verdict(doc).measured
    assert "not judged: outside the bounds already at t = 4.17 s, before the fault" in text
    assert "bounded for 0.50 s" in text and "bounded for -" not in text
