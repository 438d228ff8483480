"""FMU in the loop vs the direct controller call (verification.loops.closed_loop.run_closed_loop):
real FMUs through fmpy, real DART, pinocchio and OSQP."""

from __future__ import annotations

import numpy as np

from controller.params import ControllerParams
from controller.references import make_reference
from verification.loops.closed_loop import run_closed_loop
from verification.loops.cosim import run_cosim

START = (0.0, 0.0, 5.0)

TOL = 1e-12
#: wall time of the OSQP call: measured, not computed
NOT_DETERMINISTIC = {"qp_solve_time_s"}


def max_row_difference(a, b, only_in_a: frozenset = frozenset()) -> tuple[float, str]:
    """Largest |a - b| over every row both traces share (NaN == NaN), and its row; the traces have
    the same rows except ``only_in_a``."""
    assert set(a.rows) - only_in_a == set(b.rows), set(a.rows) ^ set(b.rows)
    worst, where = 0.0, ""
    for key in sorted(set(b.rows) - NOT_DETERMINISTIC):
        x, y = np.asarray(a[key], dtype=float), np.asarray(b[key], dtype=float)
        assert x.shape == y.shape, (key, x.shape, y.shape)
        assert np.array_equal(np.isnan(x), np.isnan(y)), key
        d = float(np.nanmax(np.abs(x - y), initial=0.0))
        if d > worst:
            worst, where = d, key
    return worst, where


def test_controller_fmu_in_the_loop_equals_direct_call_5s_task1(urdf, fmu_paths, task1):
    """Every Trace row (states, references, inputs, diagnostics) within 1e-12 over 5 s of Task 1.
    The FMU receives I_R_B itself (orientation_input = matrix); measured difference: 0."""
    params = ControllerParams()
    direct = run_closed_loop(urdf, task1, params, 5.0, record_links=False)
    fmu = run_cosim(urdf, task1, params, 5.0, record_links=False, controller_fmu=fmu_paths["controller"])
    assert len(fmu["t"]) == len(direct["t"]) == 501
    worst, where = max_row_difference(direct, fmu)
    assert worst <= TOL, f"max |FMU - direct| = {worst:.3g} in row '{where}'"
    assert fmu.meta["coupling"] == "gauss-seidel" and fmu.meta["diverged"] is None


def test_both_fmus_in_the_loop_equal_direct_call_1s(urdf, fmu_paths, task1):
    """Controller FMU + plant FMU (start state via parameters) give the in-process loop's rows,
    the jet frames (plant FMU outputs) included."""
    params = ControllerParams()
    direct = run_closed_loop(urdf, task1, params, 1.0, record_links=True)
    both = run_cosim(urdf, task1, params, 1.0, controller_fmu=fmu_paths["controller"], plant_fmu=fmu_paths["plant"])
    assert {"jet_p", "jet_l"} <= set(both.rows)
    worst, where = max_row_difference(direct, both, only_in_a=frozenset({"link_p", "link_q"}))
    assert worst <= TOL, f"max |FMUs - direct| = {worst:.3g} in row '{where}'"


def test_posture_schedule_and_momentum_controller_through_the_fmu(urdf, fmu_paths):
    """Task 2 starts at pitch -60 deg: trimmed posture and the scheduled s_r, reproduced by the
    FMU's posture_schedule parameter; and the momentum-based law."""
    ref = make_reference("task2")
    for params in (ControllerParams(), ControllerParams(kind="momentum-based")):
        direct = run_closed_loop(urdf, ref, params, 0.3, record_links=False)
        assert direct.meta["posture_trimmed"]
        fmu = run_cosim(urdf, ref, params, 0.3, record_links=False, controller_fmu=fmu_paths["controller"])
        worst, where = max_row_difference(direct, fmu)
        assert worst <= TOL, f"{params.kind}: max |FMU - direct| = {worst:.3g} in row '{where}'"


def test_quaternion_input_matches_to_rounding(urdf, fmu_paths, task1):
    """Through the documented quaternion input I_R_B is rebuilt to ~1e-16: the first command
    matches the direct call to rounding; the loop flies (the difference then grows: the QP's
    tolerance-based termination makes the closed loop amplify last-bit changes)."""
    params = ControllerParams()
    direct = run_closed_loop(urdf, task1, params, 0.5, record_links=False)
    quat = run_cosim(urdf, task1, params, 0.5, record_links=False, controller_fmu=fmu_paths["controller"],
                     orientation_input="quaternion")
    scale = np.abs(direct["u2"][0]).max() + np.abs(direct["u1"][0]).max()
    first = max(np.abs(quat["u1"][0] - direct["u1"][0]).max(), np.abs(quat["u2"][0] - direct["u2"][0]).max())
    assert first <= 1e-9 * scale, first
    assert np.all(quat["qp_status"] == 0)
    assert np.abs(quat["com_error"]).max() < 0.01


def test_jacobi_coupling_delays_the_command_one_period(urdf, fmu_paths, task1):
    """Jacobi (libcosim's scheme): the plant gets the controller's previous output, so u = 0 over
    the first period and the trajectory differs from Gauss-Seidel's from the second step on."""
    params = ControllerParams()
    gs = run_cosim(urdf, task1, params, 0.3, record_links=False, controller_fmu=fmu_paths["controller"])
    jac = run_cosim(urdf, task1, params, 0.3, record_links=False, controller_fmu=fmu_paths["controller"],
                    coupling="jacobi")
    assert jac.meta["coupling"] == "jacobi"
    np.testing.assert_array_equal(jac["u1"][0], 0.0)
    np.testing.assert_array_equal(jac["I_p_B"][0], gs["I_p_B"][0])
    assert np.abs(jac["T"][1] - gs["T"][1]).max() > 0  # T integrates u1: the delay shows after one period
    assert np.abs(jac["com_error"]).max() < 0.01
