"""The loop as an SSP file run by an external co-simulator, libcosim (libcosimpy, the Open
Simulation Platform), against our fmpy master with the same coupling scheme (Jacobi: libcosim's
fixed-step algorithm steps every component from t_k with the inputs of t_k)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from controller.params import ControllerParams
from verification.loops.cosim import run_cosim
from verification.loops.ssp import loop_connections, run_ssp_libcosim, write_loop_ssp

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
TOL = 1e-9
STEPS = 100  # 1 s at 100 Hz


@pytest.fixture(scope="module")
def ssp(urdf, fmu_paths, tmp_path_factory):
    from controller.references import make_reference

    ref = make_reference("task1")
    return write_loop_ssp(fmu_paths["controller"], fmu_paths["plant"], urdf, ref, duration=STEPS * 0.01,
                          out=tmp_path_factory.mktemp("ssp") / "JetcubLoop.ssp"), ref


def test_ssp_has_both_fmus_every_connection_with_both_ends_and_ssv_parameters(ssp, model):
    path, _ = ssp
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        ssd = ET.fromstring(z.read("SystemStructure.ssd"))
        ssv = {n: ET.fromstring(z.read(f"resources/{n}.ssv")) for n in ("controller", "plant")}
    assert {"resources/JetcubController.fmu", "resources/JetcubPlant.fmu"} <= names
    components = {c.get("name"): c for c in ssd.iter(f"{{{NS['ssd']}}}Component")}
    assert set(components) == {"controller", "plant"}
    connectors = {(name, c.get("name")): c.get("kind") for name, comp in components.items()
                  for c in comp.iter(f"{{{NS['ssd']}}}Connector")}
    connections = list(ssd.iter(f"{{{NS['ssd']}}}Connection"))
    expected = loop_connections(model.joint_names, [j.name for j in model.jets])
    assert len(connections) == len(expected) == (3 + 4 + 9 + 3 + 3 + 25 + 25 + 4) + (4 + 25)
    ends = set()
    for c in connections:
        a, ca, b, cb = (c.get(k) for k in ("startElement", "startConnector", "endElement", "endConnector"))
        assert None not in (a, ca, b, cb)
        assert connectors[(a, ca)] == "output" and connectors[(b, cb)] == "input"
        assert (b, cb) not in ends  # one source per input
        ends.add((b, cb))
    for name, comp in components.items():
        binding = comp.find("ssd:ParameterBindings/ssd:ParameterBinding", NS)
        assert binding.get("source") == f"resources/{name}.ssv"
    ctrl = {p.get("name"): p[0].get("value") for p in ssv["controller"].iter(f"{{{NS['ssv']}}}Parameter")}
    plant = {p.get("name"): p[0].get("value") for p in ssv["plant"].iter(f"{{{NS['ssv']}}}Parameter")}
    assert ctrl["reference"] == "task1" and ctrl["orientation_input"] == "matrix" and ctrl["kind"] == "task-based"
    assert float(ctrl["c0"]) == ControllerParams().c0
    assert float(plant["dt"]) == 0.001 and float(plant["I_p_B0_z"]) > 4.9 and float(plant["T0_left_foot"]) > 0


def test_libcosim_runs_the_ssp_like_our_jacobi_master(urdf, fmu_paths, ssp):
    """The state (every plant output) and the command after each of 100 steps agree within 1e-9
    (measured: 0) with run_cosim(coupling='jacobi') on the same FMUs."""
    path, ref = ssp
    joints = [f"s_{j}" for j in ("l_elbow", "torso_pitch", "r_knee")]
    plant_vars = ["I_p_B_x", "I_p_B_y", "I_p_B_z", "I_R_B_11", "I_R_B_23", "I_v_B_z", "I_omega_B_x",
                  "T_left_arm", "T_right_foot"] + joints
    ctrl_vars = ["u1_left_arm", "u1_right_foot", "u2_l_elbow", "u2_torso_pitch"]
    lc = run_ssp_libcosim(path, STEPS, {"plant": plant_vars, "controller": ctrl_vars})
    ours = run_cosim(urdf, ref, ControllerParams(), STEPS * 0.01, controller_fmu=fmu_paths["controller"],
                     plant_fmu=fmu_paths["plant"], coupling="jacobi")
    J = list(ours.meta["joint_names"])
    jets = list(ours.meta["jet_names"])
    column = {"I_p_B_x": ours["I_p_B"][:, 0], "I_p_B_y": ours["I_p_B"][:, 1], "I_p_B_z": ours["I_p_B"][:, 2],
              "I_R_B_11": ours["I_R_B"][:, 0, 0], "I_R_B_23": ours["I_R_B"][:, 1, 2], "I_v_B_z": ours["I_v_B"][:, 2],
              "I_omega_B_x": ours["I_omega_B"][:, 0], "T_left_arm": ours["T"][:, 0], "T_right_foot": ours["T"][:, 3]}
    column.update({n: ours["s"][:, J.index(n[2:])] for n in joints})
    worst = 0.0
    for name in plant_vars:  # libcosim's value after step k = the state at t_k = our row k
        worst = max(worst, float(np.abs(lc["plant"][name] - column[name][1:]).max()))
    # the controller's output after libcosim's step k is its step k-1 command: our row k's input
    u = {"u1_left_arm": ours["u1"][:, jets.index("left_arm")], "u1_right_foot": ours["u1"][:, jets.index("right_foot")],
         "u2_l_elbow": ours["u2"][:, J.index("l_elbow")], "u2_torso_pitch": ours["u2"][:, J.index("torso_pitch")]}
    for name in ctrl_vars:
        worst = max(worst, float(np.abs(lc["controller"][name] - u[name][1:]).max()))
    assert worst <= TOL, worst
    assert np.ptp(lc["plant"]["s_l_elbow"]) > 1e-4  # the loop moves: the comparison is not of constants
