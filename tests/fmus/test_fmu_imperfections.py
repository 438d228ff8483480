"""The FMI master with imperfections (verification.loops.cosim.run_cosim): the interface between
plant and controller FMU and the plant's jet model give the in-process loop's rows, with the
in-process plant and with the plant FMU. Real FMUs through fmpy, DART, pinocchio, OSQP."""

from __future__ import annotations

import numpy as np

from controller.params import ControllerParams
from plant.dart_plant import PlantConfig
from plant.sensors import InterfaceConfig
from verification.loops.closed_loop import run_closed_loop
from verification.loops.cosim import run_cosim

NOT_DETERMINISTIC = {"qp_solve_time_s"}


def _same(a, b) -> None:
    assert set(a.rows) == set(b.rows), set(a.rows) ^ set(b.rows)
    assert a.meta["imperfections"] == b.meta["imperfections"]
    for key in sorted(set(a.rows) - NOT_DETERMINISTIC):
        np.testing.assert_array_equal(np.asarray(a[key], dtype=float), np.asarray(b[key], dtype=float), err_msg=key)


def test_the_master_applies_the_interface_and_the_jet_model_like_the_direct_loop(urdf, fmu_paths, task1):
    """A 2-period measurement delay, a 1-period command delay, attitude noise and a 50 ms jet lag
    over 0.5 s of Task 1: the controller FMU in the loop gives the direct loop's rows bit for bit,
    with the in-process plant and with the plant FMU (T_cmd, the bounds in force and the
    actual-thrust counters included)."""
    iface = InterfaceConfig(measurement_delay=2, command_delay=1, attitude_noise_deg=0.2, seed=3)
    cfg = PlantConfig(thrust_tau=0.05)
    params = ControllerParams()
    direct = run_closed_loop(urdf, task1, params, 0.5, cfg, record_links=False, interface=iface)
    assert {"T_cmd", "T_hi", "u1_applied", "meas_t"} <= set(direct.rows)
    fmu = run_cosim(urdf, task1, params, 0.5, cfg, record_links=False, controller_fmu=fmu_paths["controller"],
                    interface=iface)
    _same(direct, fmu)
    both = run_cosim(urdf, task1, params, 0.5, cfg, controller_fmu=fmu_paths["controller"],
                     plant_fmu=fmu_paths["plant"], interface=iface)
    assert set(both.rows) - set(direct.rows) == {"jet_p", "jet_l"}  # the plant FMU outputs its jet frames anyway
    both.rows = {k: v for k, v in both.rows.items() if k in direct.rows}
    _same(direct, both)
