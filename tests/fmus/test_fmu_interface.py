"""The controller-FMU contract (verification.requirements.fmu_interface, docs/fmu-interface.md).

The shipped JetcubController.fmu and the foreign example examples/pd_hover_controller conform;
variants of the example that break the contract (a missing input, a wrong unit, another step
size, ...) are rejected with the problem named; the example hovers against the real DART plant
through fmpy's FMU2Slave (a minimal master below). Real pythonfmu builds, fmpy and DART: no mocks.
"""

from __future__ import annotations

import ast
import hashlib
import math
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from jetcub_test_helpers import fmu_variant

from verification.requirements import fmu_contract as fc
from verification.requirements import fmu_interface as fi

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "pd_hover_controller"
START = np.array([0.0, 0.0, 5.0])  # [m] the suite's hover point
H = fc.STEP_SIZE


@pytest.fixture(scope="module")
def names(model):
    return list(model.joint_names), [j.name for j in model.jets]


@pytest.fixture(scope="module")
def shipped_fmu(urdf, tmp_path_factory):
    from fmus.build import build_fmu

    return build_fmu("controller", urdf, tmp_path_factory.mktemp("shipped"))


def build_example(out, *args) -> Path:
    """``python examples/pd_hover_controller/build.py --out DIR [args]``, as a user runs it."""
    res = subprocess.run([sys.executable, str(EXAMPLE / "build.py"), "--out", str(out), *args], capture_output=True,
                         text=True, timeout=300, check=False)
    assert res.returncode == 0, f"build.py failed:\n{res.stdout}\n{res.stderr}"
    fmu = Path(out) / "PdHoverController.fmu"
    assert fmu.is_file() and res.stdout.strip().endswith("PdHoverController.fmu")
    return fmu


@pytest.fixture(scope="module")
def example_fmu(tmp_path_factory):
    return build_example(tmp_path_factory.mktemp("example"))


def scalar(root, name: str):
    el = root.find(f"ModelVariables/ScalarVariable[@name='{name}']")
    assert el is not None, name
    return el


def rename(name: str, new: str):
    def edit(root):
        scalar(root, name).set("name", new)
    return edit


# --- the contract as data -----------------------------------------------------------------------
def test_contract_covers_every_shipped_diagnostic():
    """Every diagnostic output group of the shipped controller is in the contract, with the same
    type, unit and labels; every Trace row Lemma 1 reads is an optional output row."""
    from fmus.controller_interface import DIAGNOSTICS, JETS, JOINTS
    from verification.lemma1.sampled import ROWS

    by_prefix = {s.prefix: s for s in fc.OPTIONAL_OUTPUTS}
    for _field, prefix, labels, type_, unit, _desc, _start in DIAGNOSTICS:
        spec = by_prefix.get(prefix)
        assert spec is not None, f"diagnostic output group {prefix!r} is not in the contract"
        assert (spec.type, spec.unit) == (type_, unit), prefix
        want = fc.JETS if labels == JETS else fc.JOINTS if labels == JOINTS else tuple(labels)
        assert spec.labels == want, prefix
    assert set(ROWS) - {"t"} == set(fc.L1_ROWS)
    assert set(fc.L1_ROWS) <= set(fc.ROW_OUTPUTS)
    assert fc.ROW_OUTPUTS["u1_qp"].names((), ["left_arm"]) == ["qp_u1_left_arm"]


def test_every_requirement_has_its_needs():
    """The contract says, for every registered requirement, what it needs; the registry's own
    ``needs`` (what marks it n/a) are among the rows the contract names."""
    from verification.requirements.registry import REQUIREMENTS

    assert {r.id for r in REQUIREMENTS} == set(fc.REQUIREMENT_NEEDS)
    for r in REQUIREMENTS:
        need = fc.REQUIREMENT_NEEDS[r.id]
        assert set(r.needs) <= set(need.rows) | set(need.uses), r.id
        assert set(need.rows) | set(need.uses) <= set(fc.ROW_OUTPUTS), r.id
        assert set(need.parameters) | set(need.sets) <= set(fc.PARAMETER_SPECS), r.id


# --- conformance --------------------------------------------------------------------------------
def test_shipped_controller_conforms(shipped_fmu, names):
    assert fi.check_interface(shipped_fmu, *names) == []
    available = fi.available_optional(shipped_fmu)
    assert set(available) == {row for s in fc.OPTIONAL_OUTPUTS for row in s.rows}
    assert all(available.values()), [r for r, ok in available.items() if not ok]
    assert fi.not_applicable(shipped_fmu, foreign=False) == {}


def test_example_conforms_and_is_valid(example_fmu, shipped_fmu, names):
    from verification.requirements.fmu_checks import check_fmu

    assert fi.check_interface(example_fmu, *names) == []
    assert check_fmu(example_fmu) == []  # fmpy validate_fmu and fmutool -check
    available = fi.available_optional(example_fmu)
    for group in ("lemma1", "qp", "rank", "inertia", "momentum"):
        assert not any(available[row] for row in fc.GROUPS[group]), group
    # the reference comes in as inputs (it has no built-in one and reports none); its own CoM error
    assert not any(available[row] for row in fc.GROUPS["reference"])
    assert all(available[r] for r in fc.GROUPS["tracking"])
    assert fi.has_reference_inputs(example_fmu) and not fi.has_reference_inputs(shipped_fmu)
    na = fi.not_applicable(example_fmu)
    assert "qp_u1_<jet>" in na["INPUT-BOUNDS"] and "V_plus" in na["L1-CLOSED-LOOP"]
    assert "sv_A_B_{1,2,3,4,5,6}" in na["RANK-A-BBAR"] and "FMU-EQUIVALENT" in na
    assert na["STABLE-RANGE"] == "the FMU has no parameters c0, c1"
    for rid in ("FMU-VALID", "TASK1-COM", "TASK2-COM", "TASK-ATTITUDE", "THRUST-LIMITS", "FIG2-COMPARISON",
                "PLANT-ORACLE", "REFERENCES"):
        assert rid not in na, (rid, na.get(rid))


def test_example_imports_nothing_from_jetcub():
    jetcub = {"controller", "plant", "fmus", "verification", "reports", "jetcub"}
    tree = ast.parse((EXAMPLE / "pd_hover_controller.py").read_text())
    imported = {(a.name if isinstance(n, ast.Import) else n.module).split(".")[0]
                for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) for a in getattr(n, "names", [])}
    assert not imported & jetcub, imported & jetcub


def test_provenance(example_fmu):
    from fmpy import read_model_description

    p = fi.fmu_provenance(example_fmu)
    md = read_model_description(str(example_fmu))
    assert p["sha256"] == hashlib.sha256(example_fmu.read_bytes()).hexdigest()
    assert (p["guid"], p["fmiVersion"], p["modelName"]) == (md.guid, "2.0", "PdHoverController")
    assert p["generationTool"].startswith("PythonFMU")


# --- non-conforming variants: each problem named -----------------------------------------------
def _set_unit(name: str, unit: str):
    def edit(root):
        scalar(root, name)[0].set("unit", unit)
    return edit


def _redefine_unit(unit: str, **attrs):
    def edit(root):
        base = root.find(f"UnitDefinitions/Unit[@name='{unit}']/BaseUnit")
        for k, v in attrs.items():
            base.set(k, v)
    return edit


def _causality(name: str, causality: str):
    def edit(root):
        scalar(root, name).set("causality", causality)
    return edit


def _to_integer(name: str):
    def edit(root):
        el = scalar(root, name)
        el.remove(el[0])
        ET.SubElement(el, "Integer", start="0")
    return edit


#: the contract's reference input blocks: (prefix, labels)
_REFERENCE_BLOCKS = [(spec.prefix, spec.resolved_labels()) for spec in fc.REFERENCE_INPUTS]


def _drop(*prefixes):
    """The reference input blocks ``prefixes`` renamed out of the contract (``unused_<name>``: an input
    the suite does not know, which the contract allows), as if the FMU did not declare them."""
    def edit(root):
        for prefix, labels in _REFERENCE_BLOCKS:
            if prefix in prefixes:
                for label in labels:
                    el = scalar(root, f"{prefix}_{label}")
                    el.set("name", f"unused_{prefix}_{label}")
    return edit


def _once_per_process(root):
    root.find("CoSimulation").set("canBeInstantiatedOnlyOncePerProcess", "true")


def _no_step(root):
    root.remove(root.find("DefaultExperiment"))
    scalar(root, "period").set("name", "control_period")


#: case -> (edit of the example's modelDescription, the problems check_interface must report: one
#: fragment per problem, and no other problem)
VARIANTS = {
    "missing input": (rename("ds_l_knee", "ds_left_knee"), ["missing required input ds_l_knee (ds_<joint>"]),
    "missing output": (rename("u1_right_foot", "u1_rf"), ["missing required output u1_right_foot (u1_<jet>"]),
    "wrong unit": (_set_unit("u1_right_arm", "N"),
                   ["required output u1_right_arm has unit 'N' = kg.m.s-2; expected 'N/s' = kg.m.s-3"]),
    "unit defined wrongly": (_redefine_unit("N/s", s="-2"),
                             [("required outputs u1_left_arm, u1_right_arm, u1_left_foot, u1_right_foot have unit "
                               "'N/s' = kg.m.s-2; expected 'N/s' = kg.m.s-3")]),
    "unit with a factor": (_redefine_unit("rad/s", factor="0.017453292519943295"),
                           [("required inputs I_omega_B_x, I_omega_B_y, I_omega_B_z have unit "
                             "'rad/s' = 0.0174533·rad.s-1"),
                            "required inputs ds_torso_pitch", "required outputs u2_torso_pitch",
                            "reference inputs d_omega_d_x, d_omega_d_y, d_omega_d_z have unit 'rad/s'"]),
    "undefined unit": (_set_unit("T_left_foot", "lbf"),
                       [("modelDescription.xml does not validate: Failed to validate modelDescription.xml: - The unit "
                         "\"lbf\" of variable \"T_left_foot\""),
                        ("required input T_left_foot has unit 'lbf', which the modelDescription's UnitDefinitions do "
                         "not define")]),
    "wrong causality": (_causality("I_omega_B_z", "local"),
                        ["modelDescription.xml does not validate",
                         "required input I_omega_B_z has causality 'local'; expected 'input'"]),
    "wrong type": (_to_integer("u2_l_knee"), ["required output u2_l_knee is of type Integer; expected Real"]),
    "no step size": (_no_step, [("no communication step size declared: expected DefaultExperiment stepSize=\"0.01\" "
                                 "and/or a Real parameter 'period'")]),
    "once per process": (_once_per_process, ["CoSimulation canBeInstantiatedOnlyOncePerProcess = true"]),
    "partial optional group": (rename("I_p_G_error_z", "I_p_G_error_up"),
                               [("missing optional output I_p_G_error_z (I_p_G_error_{x,y,z}, Real [m]: CoM error "
                                 "I_p_G - I_p_G^d of the controller's own model, inertial frame I); I_p_G_error_x, "
                                 "I_p_G_error_y present: an optional group is all or nothing")]),
    "partial reference input": (rename("I_j_G_d_y", "I_j_G_d_north"),
                                [("missing reference input I_j_G_d_y (I_j_G_d_{x,y,z}, Real [m/s3]: its jerk "
                                  "(RefSample.I_j_G), inertial frame I); I_j_G_d_x, I_j_G_d_z present")]),
    "reference inputs not all": (_drop("d_omega_d_ddot"),
                                 [("reference inputs are all or nothing: I_p_G_d_{x,y,z}, I_v_G_d_{x,y,z}, "
                                   "I_a_G_d_{x,y,z}, I_j_G_d_{x,y,z}, I_q_d_{x,y,z,w}, d_omega_d_{x,y,z}, "
                                   "d_omega_d_dot_{x,y,z} declared, d_omega_d_ddot_{x,y,z} missing")]),
    "wrong reference unit": (_set_unit("I_a_G_d_z", "m/s"),
                             ["reference input I_a_G_d_z has unit 'm/s' = m.s-1; expected 'm/s2' = m.s-2"]),
    "no scenario input": (_drop(*[p for p, _ in _REFERENCE_BLOCKS]),
                          [("neither the reference inputs (I_p_G_d_{x,y,z}, I_v_G_d_{x,y,z}, I_a_G_d_{x,y,z}, "
                            "I_j_G_d_{x,y,z}, I_q_d_{x,y,z,w}, d_omega_d_{x,y,z}, d_omega_d_dot_{x,y,z}, "
                            "d_omega_d_ddot_{x,y,z}) nor the String parameter 'reference' naming a built-in reference "
                            "(hover, task1, task2, task3, chirp): the suite cannot give the FMU the scenario to fly")]),
}


@pytest.mark.parametrize("case", sorted(VARIANTS))
def test_nonconforming_example_variants_are_rejected(case, example_fmu, names, tmp_path):
    edit, expected = VARIANTS[case]
    bad = fmu_variant(example_fmu, tmp_path / "PdHoverController.fmu", edit)
    problems = fi.check_interface(bad, *names)
    text = "\n".join(problems)
    for fragment in expected:
        assert fragment in text, f"{case}: {fragment!r} not in:\n{text}"
    assert len(problems) == len(expected), text  # nothing else


def test_nonconforming_step_size_build(tmp_path, names, urdf):
    """The example built with another control period: both declarations of the step are named."""
    bad = build_example(tmp_path, "--urdf", str(urdf), "--period", "0.02")
    assert fi.check_interface(bad, *names) == [
        "DefaultExperiment stepSize = 0.02 s; the suite steps every controller FMU with 0.01 s",
        "parameter period has start value 0.02 s; the suite steps every controller FMU with 0.01 s"]


def test_orientation_matrix_needs_its_parameter(shipped_fmu, names, tmp_path):
    bad = fmu_variant(shipped_fmu, tmp_path / "JetcubController.fmu", rename("orientation_input", "orientation"))
    assert fi.check_interface(bad, *names) == [
        ("inputs I_R_B_* are declared without the String parameter 'orientation_input' ('quaternion' or 'matrix'): "
         "the suite cannot tell which orientation input the FMU reads")]
    partial = fmu_variant(shipped_fmu, tmp_path / "partial.fmu", rename("qp_u1_left_arm", "qp_u1_la"))
    assert fi.available_optional(partial)["u1_qp"] is False
    assert "missing optional output qp_u1_left_arm" in "\n".join(fi.check_interface(partial, *names))


def test_a_built_in_reference_must_be_one_the_suite_flies(shipped_fmu, names, tmp_path):
    """Without the reference inputs the parameter 'reference' is the scenario: its start value must
    name one of the suite's scenarios."""
    from controller.references import REFERENCES

    def circle(root):
        scalar(root, "reference")[0].set("start", "circle")

    bad = fmu_variant(shipped_fmu, tmp_path / "JetcubController.fmu", circle)
    assert fi.check_interface(bad, *names) == [
        "parameter reference has start value 'circle'; without the reference inputs it must name a built-in reference "
        "(hover, task1, task2, task3, chirp), which the suite sets to each scenario"]
    assert fc.BUILT_IN_REFERENCES == tuple(REFERENCES)


# --- the example in the loop ------------------------------------------------------------------
class Slave:
    """A minimal fmpy master for one controller FMU: FMU2Slave, log messages collected."""

    def __init__(self, path: Path, instance: str = "controller"):
        from fmpy import calloc, extract, free, read_model_description
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[str] = []
        self.dir = tempfile.mkdtemp(prefix="fmu_interface_")
        extract(str(path), self.dir)
        self._logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: self.messages.append(msg.decode()))
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)

    def initialize(self, strings=None) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        for name, value in (strings or {}).items():
            self.fmu.setString([self.vr[name]], [value])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def fly(fmu_path: Path, urdf, duration: float, roll0: float = 0.0) -> dict:
    """The FMU against DART from the trimmed hover start at START (level, home posture), the base
    rolled by ``roll0`` [rad] after the trim; Gauss-Seidel at H, 1 kHz physics. Per control step:
    CoM error [m] and rotation error [rad]."""
    import pinocchio as pin

    from controller.frames import R_to_quat_xyzw, attitude_to_R
    from plant.dart_plant import JetPlant

    plant = JetPlant(urdf)
    J, K = plant.joint_names, [j.name for j in plant.jets]
    R0 = attitude_to_R(np.zeros(3))
    plant.reset(I_R_B=R0)
    trim = plant.trim(I_p_B=plant.state().I_p_B + START - plant.com(), I_R_B=R0)
    if roll0:
        st = plant.state()
        plant.reset(I_p_B=st.I_p_B, I_R_B=pin.exp3(np.array([1.0, 0.0, 0.0]) * roll0) @ R0, T=st.T)
    slave = Slave(fmu_path)
    try:
        slave.initialize()
        vr = slave.vr
        ins = [vr[n] for n in [f"I_p_B_{a}" for a in "xyz"] + [f"I_q_B_{a}" for a in "xyzw"]
               + [f"I_v_B_{a}" for a in "xyz"] + [f"I_omega_B_{a}" for a in "xyz"] + [f"s_{j}" for j in J]
               + [f"ds_{j}" for j in J] + [f"T_{k}" for k in K]]
        outs = [vr[f"u1_{k}"] for k in K] + [vr[f"u2_{j}"] for j in J]
        n = round(duration / H)
        com, rot = [], []
        for k in range(n + 1):
            ps = plant.state()
            slave.fmu.setReal(ins, np.concatenate([ps.I_p_B, R_to_quat_xyzw(ps.I_R_B), ps.I_v_B, ps.I_omega_B, ps.s,
                                                   ps.ds, ps.T]).tolist())
            slave.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
            u = np.array(slave.fmu.getReal(outs))
            com.append(float(np.linalg.norm(plant.com() - START)))
            rot.append(float(np.linalg.norm(pin.log3(R0.T @ ps.I_R_B))))
            if k < n:
                plant.advance(u[:len(K)], u[len(K):], round(H / plant.config.dt))
        return {"com": np.array(com), "rot": np.array(rot), "trim": trim, "messages": slave.messages,
                "rate_saturations": plant.rate_saturations, "thrust_clips": int(plant.thrust_clip_count.sum())}
    finally:
        slave.close()


def test_example_hovers_from_the_trimmed_start(example_fmu, urdf):
    run = fly(example_fmu, urdf, 3.0)
    assert run["trim"].residual < 1e-3
    assert len(run["com"]) == 301
    assert run["com"].max() < 0.05, run["com"].max()  # measured: 6e-6 m
    assert run["rot"].max() < math.radians(1.0)
    assert run["messages"] == [] and run["rate_saturations"] == 0 and run["thrust_clips"] == 0


def test_example_recovers_from_a_roll_offset(example_fmu, urdf):
    """Not a trim: 5 degrees of roll at the start. The PD brings the attitude back and the CoM
    back towards the hover point (it drifts while the thrust is tilted)."""
    run = fly(example_fmu, urdf, 8.0, roll0=math.radians(5.0))
    assert run["rot"][-1] < math.radians(0.5), math.degrees(run["rot"][-1])
    assert run["com"][-1] < 0.05 and run["com"].max() < 0.6, (run["com"][-1], run["com"].max())


def test_example_rejects_what_it_cannot_fly(example_fmu):
    """A reference it cannot read (a zero quaternion I_q_d) and a wrong step size: logged with the
    reason, the step fails."""
    from fmpy.fmi1 import FMICallException

    slave = Slave(example_fmu)
    try:
        slave.initialize()
        slave.fmu.setReal([slave.vr[f"I_q_d_{a}"] for a in "xyzw"], [0.0, 0.0, 0.0, 0.0])
        with pytest.raises(FMICallException):
            slave.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=H)
        assert any("input I_q_d = [0.0, 0.0, 0.0, 0.0]; expected a unit quaternion" in m for m in slave.messages), \
            slave.messages
    finally:
        slave.close()
    slave = Slave(example_fmu)
    try:
        slave.initialize()
        with pytest.raises(FMICallException):
            slave.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.02)
        assert any("expected the control period 0.01 s" in m for m in slave.messages), slave.messages
    finally:
        slave.close()
