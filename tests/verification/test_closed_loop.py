"""The closed loop in one process (real DART, pinocchio, OSQP): hover and a short Task 1."""

from __future__ import annotations

import numpy as np
import pytest

from controller.params import ControllerParams
from controller.references import make_reference
from plant.dart_plant import PlantConfig
from verification.loops.closed_loop import run_closed_loop


@pytest.mark.parametrize("mode", ["ideal", "torque"])
@pytest.mark.parametrize("kind", ["task-based", "momentum-based"])
def test_hover_3s(urdf, kind, mode):
    trace = run_closed_loop(urdf, make_reference("hover"), ControllerParams(kind=kind), 3.0,
                            PlantConfig(joint_mode=mode))
    com = np.linalg.norm(trace["com_error"], axis=1)
    assert com.max() < 0.01, com.max()
    assert np.degrees(trace["rot_error"]).max() < 1.0
    assert trace["qp_status"].sum() == 0


def test_short_task1_meets_task1_figures(urdf):
    """Task 1 over its first 3 s: CoM error < 0.06 m throughout, rotation-error RMS <= 5° after
    2 s, bounds |u1| <= 100 N/s, |u2| <= 45 °/s, 0 <= T <= T_max, no NaN, no QP failure."""
    params = ControllerParams()
    trace = run_closed_loop(urdf, make_reference("task1"), params, 3.0)
    com = np.linalg.norm(trace["com_error"], axis=1)
    rot = np.degrees(trace["rot_error"])
    assert com.max() < 0.06, com.max()
    assert np.sqrt(np.mean(rot[trace["t"] > 2.0] ** 2)) <= 5.0
    assert np.abs(trace["u1"]).max() <= params.u1_max + 1e-9
    assert np.abs(trace["u2"]).max() <= params.u2_max + 1e-12
    assert trace["T"].min() >= 0 and np.all(trace["T"] <= np.array([130.0, 130.0, 220.0, 220.0]))
    assert trace["qp_status"].sum() == 0
    # every row finite; the held command's residual has no value at the first step (no command held yet)
    assert all(np.all(np.isfinite(v)) for k, v in trace.rows.items() if k != "eq20_residual_w_held")
    assert np.isnan(trace["eq20_residual_w_held"][0]) and np.all(np.isfinite(trace["eq20_residual_w_held"][1:]))
    # (23) V̇ = −c1 bᵀPb − c0 aᵀPa <= 0 at every step. (22) with the measured ω̃ differs from
    # (23) by the closed-loop residual of (15) (relative gap 2e-6 .. 1e-4 here); checking V along
    # trajectories against the residual allowance is L1-CLOSED-LOOP (verification.lemma1.sampled).
    assert np.all(trace["Vdot_closed"] <= 0)
    assert np.all(np.isfinite(trace["V"])) and np.all(trace["eq15_residual"] < 1e-2)


@pytest.mark.parametrize("scenario", ["hover", "task1", "task2", "task3", "chirp"])
@pytest.mark.parametrize("kind", ["task-based", "momentum-based"])
def test_closed_loop_is_deterministic(urdf, scenario, kind):
    """Every scenario, both controllers: the same configuration gives the same numbers, bit for
    bit, in every row (but the measured OSQP wall time)."""
    a = run_closed_loop(urdf, make_reference(scenario), ControllerParams(kind=kind), 0.3, record_links=False)
    b = run_closed_loop(urdf, make_reference(scenario), ControllerParams(kind=kind), 0.3, record_links=False)
    assert set(a.rows) == set(b.rows)
    for key in sorted(set(a.rows) - {"qp_solve_time_s"}):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_period_must_be_a_multiple_of_dt(urdf):
    with pytest.raises(ValueError, match="integer multiple"):
        run_closed_loop(urdf, make_reference("hover"), ControllerParams(period=0.0105), 0.1)
