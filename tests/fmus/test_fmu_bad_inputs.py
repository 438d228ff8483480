"""Bad inputs through the FMI interface (real FMUs via fmpy): each is fmi2Error (status 3) with a
logged message naming the variable, the value and what was expected; the host survives, the
rejected call changes nothing and a next valid instance works."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.params import ControllerParams
from verification.loops.closed_loop import loop_setup
from verification.loops.cosim import ControllerFmu, PlantFmu
from verification.loops.fmu_instance import FmuError, FmuInstance

FMI2_ERROR = 3
H = 0.01


@pytest.fixture(scope="module")
def setup(urdf, task1_module):
    return loop_setup(urdf, task1_module, ControllerParams(), 0.1, record_links=False)


@pytest.fixture(scope="module")
def task1_module():
    from controller.references import make_reference

    return make_reference("task1")


def controller(fmu_paths, setup, reference, **extra):
    return ControllerFmu(fmu_paths["controller"], setup.model, setup.params, reference, extra=extra or None)


def assert_fmi_error(exc_info, *fragments):
    err = exc_info.value
    assert err.status == FMI2_ERROR, str(err)
    for f in fragments:
        assert f in str(err), f"{f!r} not in: {err}"


def valid_steps(ctrl, setup, n=3):
    """n control steps on the start state: the QP solves."""
    ps = setup.plant.state()
    for k in range(n):
        u1, u2, d = ctrl.step(k * H, ps)
        assert d.qp_status == 0 and np.all(np.isfinite(u1)) and np.all(np.isfinite(u2))


@pytest.mark.parametrize("name, value, unit", [("I_p_B_y", math.nan, "[m]"), ("ds_l_elbow", math.inf, "[rad/s]"),
                                               ("T_right_foot", -math.inf, "[N]")])
def test_non_finite_input_is_rejected_naming_it(fmu_paths, setup, task1_module, name, value, unit):
    with controller(fmu_paths, setup, task1_module) as ctrl:
        valid_steps(ctrl, setup, 1)
        ctrl.set_inputs(setup.plant.state())
        ctrl.set_values({name: value})
        with pytest.raises(FmuError) as exc:
            ctrl.do_step(H, H)
        assert_fmi_error(exc, f"input '{name}' = {value!r}", "expected a finite number", unit)
        # nothing changed: with valid inputs the same step is accepted
        u1, u2, d = ctrl.step(H, setup.plant.state())
        assert d.qp_status == 0


def test_wrong_step_size_and_drifted_communication_point(fmu_paths, setup, task1_module):
    with controller(fmu_paths, setup, task1_module) as ctrl:
        ctrl.set_inputs(setup.plant.state())
        with pytest.raises(FmuError) as exc:
            ctrl.do_step(0.0, 0.02)
        assert_fmi_error(exc, "communicationStepSize = 0.02 s", "expected 0.01 s")
        ctrl.do_step(0.0, H)
        with pytest.raises(FmuError) as exc:
            ctrl.do_step(0.0105, H)
        assert_fmi_error(exc, "currentCommunicationPoint = 0.0105 s drifted from the expected 0.01 s")
        with pytest.raises(FmuError) as exc:
            ctrl.do_step(0.0, H)  # a step back in time without fmi2SetFMUstate
        assert_fmi_error(exc, "drifted from the expected 0.01 s")
        ctrl.do_step(H, H)  # the expected point is still accepted


@pytest.mark.parametrize("values, fragments", [
    ({"kind": "lqr"}, ["parameter 'kind' = 'lqr'", "expected one of task-based, momentum-based"]),
    ({"reference": "task9"}, ["parameter 'reference' = 'task9'", "expected one of"]),
    ({"orientation_input": "euler"}, ["parameter 'orientation_input' = 'euler'", "quaternion, matrix"]),
    ({"c0": math.nan}, ["parameter 'c0' = nan; expected a finite number [1/s]"]),
])
def test_unknown_parameter_value_is_rejected_at_set(fmu_paths, setup, task1_module, values, fragments):
    with FmuInstance(fmu_paths["controller"]) as fmu:
        with pytest.raises(FmuError) as exc:
            fmu.set_values(values)
        assert_fmi_error(exc, *fragments)
    with controller(fmu_paths, setup, task1_module) as ctrl:  # the next instance works
        valid_steps(ctrl, setup)


def test_out_of_range_parameter_fails_initialization_then_refuses_steps(fmu_paths, setup, task1_module):
    with pytest.raises(FmuError) as exc:
        controller(fmu_paths, setup, task1_module, c0=-1.0)
    assert_fmi_error(exc, "fmi2ExitInitializationMode", "field 'c0' = -1.0", "> 0")
    fmu = FmuInstance(fmu_paths["controller"])
    with fmu:
        fmu.set_values({"K_D_auto": False, "K_D_12": 3.0})  # K_D no longer symmetric
        fmu.fmu.setupExperiment(startTime=0.0)
        fmu.fmu.enterInitializationMode()
        with pytest.raises(FmuError) as exc:
            fmu._call("fmi2ExitInitializationMode", fmu.fmu.exitInitializationMode)
        assert_fmi_error(exc, "field 'K_D' is not symmetric")
        with pytest.raises(FmuError) as exc:
            fmu.do_step(0.0, H)
        assert_fmi_error(exc, "called in state 'failed'")


def test_fixed_parameter_output_and_unknown_reference_cannot_be_set(fmu_paths, setup, task1_module):
    with controller(fmu_paths, setup, task1_module) as ctrl:
        with pytest.raises(FmuError) as exc:
            ctrl.set_values({"kind": "momentum-based"})
        assert_fmi_error(exc, "parameter 'kind' is fixed", "before fmi2ExitInitializationMode")
        with pytest.raises(FmuError) as exc:
            ctrl.set_values({"u1_left_arm": 1.0})
        assert_fmi_error(exc, "'u1_left_arm' is an output")
        with pytest.raises(FmuError) as exc:
            ctrl._call("fmi2SetReal", ctrl.fmu.setReal, [99999], [1.0])
        assert_fmi_error(exc, "valueReference 99999 is not a Real variable")
        with pytest.raises(FmuError) as exc:
            ctrl._call("fmi2GetReal", ctrl.fmu.getReal, [99999])
        assert_fmi_error(exc, "valueReference 99999")
        assert ctrl.get_value("kind") == "task-based"
        valid_steps(ctrl, setup)


def test_degenerate_quaternion_is_rejected(fmu_paths, setup, task1_module):
    with ControllerFmu(fmu_paths["controller"], setup.model, setup.params, task1_module,
                       orientation_input="quaternion") as ctrl:
        ctrl.set_inputs(setup.plant.state())
        ctrl.set_values({"I_q_B_x": 0.0, "I_q_B_y": 0.0, "I_q_B_z": 0.0, "I_q_B_w": 0.0})
        with pytest.raises(FmuError) as exc:
            ctrl.do_step(0.0, H)
        assert_fmi_error(exc, "input I_q_B = [0.0, 0.0, 0.0, 0.0] has norm 0.0", "unit quaternion")
        valid_steps(ctrl, setup)


def test_plant_rejects_bad_steps_inputs_and_start_states(fmu_paths, setup):
    joints, jets = setup.model.joint_names, [j.name for j in setup.model.jets]
    plant = PlantFmu(fmu_paths["plant"], setup.start, setup.plant.config, joints, jets)
    with plant:
        with pytest.raises(FmuError) as exc:
            plant.do_step(0.0, 0.0105)
        assert_fmi_error(exc, "communicationStepSize = 0.0105 s", "positive integer multiple of 0.001 s")
        plant.put(plant._in, np.r_[np.nan, np.zeros(len(jets) + len(joints) - 1)])
        with pytest.raises(FmuError) as exc:
            plant.do_step(0.0, H)
        assert_fmi_error(exc, "input 'u1_left_arm' = nan", "[N/s]")
        plant.advance(np.zeros(len(jets)), np.zeros(len(joints)), 0.0, H, 10)  # still usable
    start = dict(setup.start, T=np.array([500.0, 0.0, 0.0, 0.0]))
    with pytest.raises(FmuError) as exc:
        PlantFmu(fmu_paths["plant"], start, setup.plant.config, joints, jets)
    assert_fmi_error(exc, "fmi2ExitInitializationMode", "jet 'left_arm' = 500.0 N", "expected within")
    start = dict(setup.start, I_R_B=2.0 * np.eye(3))
    with pytest.raises(FmuError) as exc:
        PlantFmu(fmu_paths["plant"], start, setup.plant.config, joints, jets)
    assert_fmi_error(exc, "'I_R_B'", "rotation matrix")
    with FmuInstance(fmu_paths["plant"]) as fmu:
        with pytest.raises(FmuError) as exc:
            fmu.set_values({"joint_mode": "servo"})
        assert_fmi_error(exc, "parameter 'joint_mode' = 'servo'", "expected one of ideal, torque")
    with PlantFmu(fmu_paths["plant"], setup.start, setup.plant.config, joints, jets) as plant:  # next one works
        plant.advance(np.zeros(len(jets)), np.zeros(len(joints)), 0.0, H, 10)
        assert np.abs(plant.state().I_p_B - setup.start["I_p_B"]).max() < 1e-3
