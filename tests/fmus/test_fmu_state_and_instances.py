"""FMU state save/restore (FMI 2.0 §2.1.8) and several instances in one process, with the real
controller and plant FMUs through fmpy."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controller.params import ControllerParams
from verification.loops.closed_loop import loop_setup
from verification.loops.cosim import ControllerFmu, PlantFmu

H = 0.01


def open_loop(urdf, fmu_paths, reference, params, duration):
    """Both FMUs in the start state of the in-process loop, plus the loop's step count."""
    setup = loop_setup(urdf, reference, params, duration, record_links=False)
    joints, jets = setup.model.joint_names, [j.name for j in setup.model.jets]
    ctrl = ControllerFmu(fmu_paths["controller"], setup.model, setup.params, reference)
    plant = PlantFmu(fmu_paths["plant"], setup.start, setup.plant.config, joints, jets)
    return ctrl, plant, setup


def fly(ctrl, plant, k0: int, n: int, n_sub: int = 10) -> np.ndarray:
    """n Gauss-Seidel steps from step k0; rows = [u1, u2, plant state after the step]."""
    rows = []
    for k in range(k0, k0 + n):
        ps = plant.state()
        u1, u2, d = ctrl.step(k * H, ps)
        plant.advance(u1, u2, k * H, H, n_sub)
        s = plant.state()
        rows.append(np.concatenate([u1, u2, [d.V, d.qp_iterations], s.I_p_B, s.I_R_B.ravel(), s.I_v_B, s.I_omega_B,
                                    s.s, s.ds, s.T]))
    return np.array(rows)


def test_rollback_save_step_restore_step_is_identical(urdf, fmu_paths, task1):
    """Step 1 s, save both FMU states, step 1 s, restore, step the same 1 s again: identical
    outputs; the serialized states restored into fresh instances give them too."""
    ctrl, plant, _ = open_loop(urdf, fmu_paths, task1, ControllerParams(), 2.0)
    with ctrl, plant:
        fly(ctrl, plant, 0, 100)
        saved = (ctrl.get_state(), plant.get_state())
        blobs = (ctrl.serialize(saved[0]), plant.serialize(saved[1]))
        first = fly(ctrl, plant, 100, 100)
        ctrl.set_state(saved[0])
        plant.set_state(saved[1], steps=1000)
        again = fly(ctrl, plant, 100, 100)
        ctrl.free_state(saved[0])
        plant.free_state(saved[1])
    np.testing.assert_array_equal(again, first)
    assert np.abs(first[-1] - first[0]).max() > 0.01  # the second second is not trivially constant

    ctrl2, plant2, _ = open_loop(urdf, fmu_paths, task1, ControllerParams(), 2.0)
    with ctrl2, plant2:
        ctrl2.set_state(ctrl2.deserialize(blobs[0]))
        plant2.set_state(plant2.deserialize(blobs[1]), steps=1000)
        fresh = fly(ctrl2, plant2, 100, 100)
    np.testing.assert_array_equal(fresh, first)


def test_state_restores_a_tunable_gain_change(urdf, fmu_paths, task1):
    """The FMU state includes the parameters: change c0 (tunable) after saving, restore, and the
    steps equal those before the change."""
    ctrl, plant, _ = open_loop(urdf, fmu_paths, task1, ControllerParams(), 1.0)
    with ctrl, plant:
        fly(ctrl, plant, 0, 20)
        saved = (ctrl.get_state(), plant.get_state())
        reference = fly(ctrl, plant, 20, 20)
        ctrl.set_state(saved[0])
        plant.set_state(saved[1])
        ctrl.set_values({"c0": 35.0})
        changed = fly(ctrl, plant, 20, 20)
        assert np.abs(changed - reference).max() > 0
        ctrl.set_state(saved[0])
        plant.set_state(saved[1])
        assert ctrl.get_value("c0") == ControllerParams().c0
        np.testing.assert_array_equal(fly(ctrl, plant, 20, 20), reference)


def test_two_controller_instances_with_different_gains_in_one_process(urdf, fmu_paths, task1):
    """Two instances (different c0, c1, K_P_lin) stepped interleaved give what each gives alone."""
    gains = [ControllerParams(), ControllerParams(c0=40.0, c1=60.0, K_P_lin=4.0)]
    alone = []
    for params in gains:
        ctrl, plant, _ = open_loop(urdf, fmu_paths, task1, params, 0.5)
        with ctrl, plant:
            alone.append(fly(ctrl, plant, 0, 50))
    pairs = [open_loop(urdf, fmu_paths, task1, params, 0.5)[:2] for params in gains]
    together = [[], []]
    try:
        for k in range(50):
            for i, (ctrl, plant) in enumerate(pairs):
                together[i].append(fly(ctrl, plant, k, 1)[0])
    finally:
        for ctrl, plant in pairs:
            ctrl.close()
            plant.close()
    for i in range(2):
        np.testing.assert_array_equal(np.array(together[i]), alone[i])
    assert np.abs(alone[0] - alone[1]).max() > 1e-6  # the gains matter


def test_a_tunable_change_takes_effect_at_the_next_step(urdf, fmu_paths, task1):
    """Tunable c0 set between steps acts from the next fmi2DoStep on, as if the gain changed in
    place: the FMU equals a FlightController with the new gain that continues the same QP solver
    (its OSQP history matters at the 1e-12 level, see fmus/controller_fmu.py)."""
    from controller.laws import FlightController
    from controller.signals import Measurement
    from verification.loops.closed_loop import to_refpoint

    ctrl, plant, setup = open_loop(urdf, fmu_paths, task1, ControllerParams(), 1.0)
    direct = FlightController(setup.model, setup.params)
    state = direct.initial_state()
    with ctrl, plant:
        for k in range(10):
            ps = plant.state()
            u1, u2, d = ctrl.step(k * H, ps)
            meas = Measurement(ps.I_p_B, ps.I_R_B, ps.I_v_B, ps.I_omega_B, ps.s, ps.ds, ps.T)
            if k == 5:
                solver = direct.qp
                direct = FlightController(setup.model, replace(setup.params, c0=30.0))
                direct.qp = solver
            v1, v2, state, _ = direct.step(state, meas, to_refpoint(task1.sample(k * H)))
            np.testing.assert_array_equal(u1, v1)
            np.testing.assert_array_equal(u2, v2)
            plant.advance(u1, u2, k * H, H, 10)
            if k == 4:
                ctrl.set_values({"c0": 30.0})


@pytest.mark.parametrize("name", ["controller", "plant"])
def test_deserializing_garbage_is_an_error_not_a_crash(urdf, fmu_paths, task1, name):
    from verification.loops.fmu_instance import FmuError

    ctrl, plant, _ = open_loop(urdf, fmu_paths, task1, ControllerParams(), 0.1)
    with ctrl, plant:
        fmu = {"controller": ctrl, "plant": plant}[name]
        state = fmu.deserialize(b"not json")
        with pytest.raises(FmuError, match="not a jetcub FMU state") as err:
            fmu.set_state(state)
        assert err.value.status == 3  # fmi2Error
        fly(ctrl, plant, 0, 3)  # the instance still works
