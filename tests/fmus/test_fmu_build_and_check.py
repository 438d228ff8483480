"""The built FMUs: both validators (fmpy validate_fmu, fmutool -check) report no problems, the
interface is complete and named by frame, the bundle is self-contained and reproducible."""

from __future__ import annotations

import re
import shutil
import uuid
import zipfile
from dataclasses import fields

import pytest
from fmpy import read_model_description

from controller.params import ControllerParams
from fmus.build import source_hash
from verification.requirements.fmu_checks import check_all, check_fmu


def test_both_validators_report_no_problems(fmu_paths):
    problems = check_all([fmu_paths["controller"], fmu_paths["plant"]])
    assert problems == {"JetcubController.fmu": [], "JetcubPlant.fmu": []}


def test_the_validators_do_find_problems(fmu_paths, tmp_path):
    """A model description with an Integer output left 'continuous' (pythonfmu's default) and a
    dropped Outputs entry: both validators complain."""
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(fmu_paths["controller"]) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                text = re.sub(r'(name="qp_iterations"[^>]*variability=)"discrete"', r'\1"continuous"', text)
                text = re.sub(r'\s*<Unknown index="\d+" dependencies=""/>', "", text, count=1)
                data = text.encode()
            dst.writestr(item, data)
    problems = check_fmu(broken)
    assert any(p.startswith("fmpy:") for p in problems), problems
    assert any(p.startswith("fmutool:") for p in problems), problems


@pytest.fixture(scope="module")
def descriptions(fmu_paths):
    return {k: read_model_description(str(p)) for k, p in fmu_paths.items()}


def test_every_controller_parameter_field_is_an_fmu_parameter(descriptions, model):
    """Guards against drift: a new ControllerParams field must get an FMU parameter."""
    from fmus.controller_fmu import controller_groups

    groups = [g for g in controller_groups(model.joint_names, [j.name for j in model.jets], model.home)
              if g.causality == "parameter"]
    in_fmu = {v.name for v in descriptions["controller"].modelVariables if v.causality == "parameter"}
    assert {n for g in groups for n in g.names} == in_fmu
    missing = [f.name for f in fields(ControllerParams) if f.name not in {g.prefix for g in groups}]
    assert not missing, f"ControllerParams fields without an FMU parameter: {missing}"


def test_the_two_fmus_connect_by_name(descriptions):
    c = {v.name: v for v in descriptions["controller"].modelVariables}
    p = {v.name: v for v in descriptions["plant"].modelVariables}
    for name, v in c.items():
        if v.causality == "input":
            assert name in p and p[name].causality == "output", f"controller input '{name}' is no plant output"
        if v.causality == "output" and name.startswith(("u1_", "u2_")):
            assert p[name].causality == "input"
    assert {n for n, v in p.items() if v.causality == "input"} <= {n for n, v in c.items() if v.causality == "output"}


def test_every_variable_has_a_description_with_unit_and_valid_combination(descriptions):
    for md in descriptions.values():
        for v in md.modelVariables:
            assert v.description and len(v.description) > 10, v.name
            if v.type == "Real":
                if v.unit is not None:
                    assert f"[{v.unit}]" in v.description, (v.name, v.unit, v.description)
                else:  # a quantity of mixed units says so
                    assert "mixed" in v.description or "consistent units" in v.description, (v.name, v.description)
            if v.type != "Real":
                assert v.variability != "continuous", v.name
    names = {v.name for v in descriptions["controller"].modelVariables}
    assert {"I_p_B_x", "I_q_B_w", "I_R_B_23", "I_omega_B_z", "s_l_elbow", "ds_r_knee", "T_left_foot",
            "u1_right_arm", "u2_l_elbow", "sv_A_B_6", "sv_Jw_3", "Vdot_closed", "eq20_residual",
            "qp_status"} <= names


def test_fmu_bundles_its_code_urdf_requirements_and_status_shim(fmu_paths, descriptions, urdf):
    for kind, pkg in (("controller", "controller/laws.py"), ("plant", "plant/dart_plant.py")):
        with zipfile.ZipFile(fmu_paths[kind]) as z:
            names = set(z.namelist())
            module = z.read("resources/slavemodule.txt").decode().strip()
            sha = source_hash(kind, urdf)
            assert module == f"jetcub_{kind}_{sha[:10]}"
            assert f"resources/jetcub_{kind}_lib_{sha[:10]}/{pkg}" in names
            assert {"resources/robot.urdf", "resources/requirements.txt", "resources/jetcub_bundle.json",
                    f"resources/{module}.py", "documentation/index.html"} <= names
            model = descriptions[kind].coSimulation.modelIdentifier
            assert {f"binaries/linux64/{model}.so", f"binaries/linux64/{model}_pythonfmu.so"} <= names
            assert z.read("resources/robot.urdf") == urdf.read_bytes()
        # reproducible identity: the GUID is a hash of the sources
        assert descriptions[kind].guid == str(uuid.uuid5(uuid.NAMESPACE_URL, f"jetcub:{model}:{sha}"))
    assert descriptions["controller"].coSimulation.canGetAndSetFMUstate
    assert descriptions["controller"].coSimulation.canSerializeFMUstate
    assert not descriptions["controller"].coSimulation.canHandleVariableCommunicationStepSize


def test_fmutool_is_available():
    """fmu-manipulation-toolbox is a dependency of the check (not silently skipped)."""
    assert shutil.which("fmutool") or __import__("fmu_manipulation_toolbox")


def test_every_diagnostics_field_is_an_fmu_output(descriptions):
    """Guards against drift: a new controller.signals.Diagnostics field must get an FMU output."""
    from controller.model import RobotModel
    from controller.signals import Diagnostics
    from fmus.controller_interface import DIAGNOSTICS, diagnostic_labels
    from verification.robot.urdf import urdf_path

    model = RobotModel(urdf_path())
    joints, jets = model.joint_names, [j.name for j in model.jets]

    covered = {entry[0] for entry in DIAGNOSTICS}
    missing = [f.name for f in fields(Diagnostics) if f.name not in covered | {"qp_status_text"}]
    assert not missing, f"Diagnostics fields without an FMU output: {missing}"
    outputs = {v.name for v in descriptions["controller"].modelVariables if v.causality == "output"}
    for _, prefix, labels, *_ in DIAGNOSTICS:
        labels = diagnostic_labels(labels, joints, jets)
        assert ({f"{prefix}_{x}" for x in labels} if labels else {prefix}) <= outputs, prefix


def test_jetcub_fmu_build_and_check_functions(tmp_path):
    """``jetcub fmu build`` / ``jetcub fmu check`` (verification.requirements.fmu_checks.build / check): both
    FMUs and the SSP written atomically (no temporary file left), no problems found."""
    from verification.requirements.fmu_checks import build, check

    paths = build(tmp_path)
    assert [p.name for p in paths] == ["JetcubController.fmu", "JetcubPlant.fmu", "JetcubLoop.ssp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)
    assert check(tmp_path) == {"JetcubController.fmu": [], "JetcubPlant.fmu": []}
    missing = check(tmp_path / "nowhere")
    assert all(len(v) == 1 and "no such file" in v[0] for v in missing.values())
