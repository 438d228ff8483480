"""The closed loop as an SSP 1.0 system (``fmus/build/JetcubLoop.ssp``) and its run in libcosim.

``write_loop_ssp`` writes one .ssp archive (zip, written to a temporary name and renamed):

  SystemStructure.ssd            system "JetcubLoop": components ``controller`` and ``plant``, every
                                 connection with both ends (plant state outputs -> controller inputs,
                                 controller u1, u2 -> plant inputs), DefaultExperiment with the OSP
                                 annotation FixedStepAlgorithm(baseStepSize = control period)
  resources/JetcubController.fmu, resources/JetcubPlant.fmu
  resources/controller.ssv       the controller's parameters (gains, reference, ...)
  resources/plant.ssv            the plant's parameters (dt, joint mode, the trimmed start state)

The parameter values are the ones :func:`verification.loops.cosim.run_cosim` sets for the same
scenario (same functions), so a master running the .ssp flies the same loop. The connection of
the base orientation carries both I_q_B and I_R_B; ``orientation_input`` (in controller.ssv)
picks the one the controller reads ("matrix" by default: bit-exact).

``run_ssp_libcosim`` runs it in libcosim (libcosimpy, the Open Simulation Platform's master).
libcosim's fixed-step algorithm is Jacobi: every component steps from t_k with the inputs
transferred at t_k, and the outputs are transferred after all have stepped, so the plant sees
each command one control period later than with the in-process loop's Gauss-Seidel order. The
fmpy master reproduces libcosim with ``run_cosim(..., plant_fmu=..., coupling="jacobi")``.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.etree.ElementTree import Element, SubElement, tostring

import numpy as np

from controller.params import ControllerParams
from controller.references import make_reference
from plant.dart_plant import PlantConfig
from reports.atomic import atomic_path
from verification.loops.closed_loop import LoopSetup, UrdfPath, loop_setup
from verification.loops.cosim import controller_parameters
from verification.loops.fmu_instance import MAT3, QUAT, XYZ, var_names

if TYPE_CHECKING:
    from controller.references import Reference

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
ROOT = Path(__file__).resolve().parents[2]
DEFAULT_SSP = ROOT / "fmus" / "build" / "JetcubLoop.ssp"


def loop_connections(joint_names: Sequence[str], jet_names: Sequence[str]) -> list[tuple[str, str, str, str]]:
    """(startElement, startConnector, endElement, endConnector) of every connection."""
    state = (var_names("I_p_B", XYZ) + var_names("I_q_B", QUAT) + var_names("I_R_B", MAT3) + var_names("I_v_B", XYZ)
             + var_names("I_omega_B", XYZ) + var_names("s", joint_names) + var_names("ds", joint_names)
             + var_names("T", jet_names))
    command = var_names("u1", jet_names) + var_names("u2", joint_names)
    return [("plant", n, "controller", n) for n in state] + [("controller", n, "plant", n) for n in command]


def loop_parameters(urdf: UrdfPath, reference: Reference, params: ControllerParams, duration: float,
                    plant_config: PlantConfig | None = None,
                    orientation_input: str = "matrix") -> tuple[dict[str, Any], dict[str, Any], LoopSetup]:
    """(controller values, plant values, LoopSetup) exactly as run_cosim sets them."""
    from fmus.plant_fmu import start_values

    setup = loop_setup(urdf, reference, params, duration, plant_config, record_links=False)
    joints, jets = setup.model.joint_names, [j.name for j in setup.model.jets]
    ctrl = controller_parameters(setup.model, setup.params, reference, orientation_input, setup.schedule is not None)
    plant = start_values(setup.start, setup.plant.config, joints, jets)
    return ctrl, plant, setup


def _ssv(name: str, values: dict[str, Any], types: dict[str, str]) -> bytes:
    root = Element("ssv:ParameterSet", {"xmlns:ssv": SSV, "version": "1.0", "name": name})
    params = SubElement(root, "ssv:Parameters")
    for key, value in values.items():
        el = SubElement(SubElement(params, "ssv:Parameter", name=key), f"ssv:{types[key]}")
        if types[key] == "Real":
            el.set("value", repr(float(value)))
        elif types[key] == "Boolean":
            el.set("value", "true" if value else "false")
        else:
            el.set("value", str(value))
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8")


def write_loop_ssp(controller_fmu: str | os.PathLike[str], plant_fmu: str | os.PathLike[str], urdf: UrdfPath,
                   reference: Reference | None = None, params: ControllerParams | None = None,
                   duration: float = 5.0, plant_config: PlantConfig | None = None,
                   out: str | os.PathLike[str] | None = None, orientation_input: str = "matrix") -> Path:
    """Write the .ssp of the loop (default: Task 1 from (0, 0, 5) m, default gains) to ``out``
    (default fmus/build/JetcubLoop.ssp) and return its path."""
    from fmpy import read_model_description

    reference = reference or make_reference("task1")
    params = params or ControllerParams()
    out = Path(out) if out is not None else DEFAULT_SSP
    ctrl_values, plant_values, setup = loop_parameters(urdf, reference, params, duration, plant_config,
                                                        orientation_input)
    fmus = {"controller": Path(controller_fmu), "plant": Path(plant_fmu)}
    md = {k: {v.name: v for v in read_model_description(str(p)).modelVariables} for k, p in fmus.items()}
    joints, jets = setup.model.joint_names, [j.name for j in setup.model.jets]
    conns = loop_connections(joints, jets)
    for a, ca, b, cb in conns:
        for el, conn, causality in ((a, ca, "output"), (b, cb, "input")):
            var = md[el].get(conn)
            if var is None or var.causality != causality:
                raise ValueError(f"write_loop_ssp: {fmus[el].name} has no {causality} '{conn}'")

    root = Element("ssd:SystemStructureDescription", {"xmlns:ssd": SSD, "xmlns:ssc": SSC, "xmlns:ssv": SSV,
                                                      "xmlns:osp": OSP, "name": "JetcubLoop", "version": "1.0"})
    system = SubElement(root, "ssd:System", name="JetcubLoop",
                        description=f"jet-powered iCub: flight controller FMU + DART plant FMU, {reference.name}")
    elements = SubElement(system, "ssd:Elements")
    for name, path in fmus.items():
        comp = SubElement(elements, "ssd:Component", name=name, source=f"resources/{path.name}",
                          type="application/x-fmu-sharedlibrary")
        connectors = SubElement(comp, "ssd:Connectors")
        used = ([(c, "output") for a, c, _, _ in conns if a == name]
                + [(c, "input") for _, _, b, c in conns if b == name])
        for conn, kind in used:
            SubElement(SubElement(connectors, "ssd:Connector", name=conn, kind=kind), f"ssc:{md[name][conn].type}")
        SubElement(SubElement(comp, "ssd:ParameterBindings"), "ssd:ParameterBinding", source=f"resources/{name}.ssv")
    connections = SubElement(system, "ssd:Connections")
    for a, ca, b, cb in conns:
        SubElement(connections, "ssd:Connection", startElement=a, startConnector=ca, endElement=b, endConnector=cb)
    experiment = SubElement(root, "ssd:DefaultExperiment", startTime="0.0", stopTime=repr(float(duration)))
    annotation = SubElement(SubElement(experiment, "ssd:Annotations"), "ssc:Annotation",
                            type="com.opensimulationplatform")
    SubElement(SubElement(annotation, "osp:Algorithm"), "osp:FixedStepAlgorithm",
               baseStepSize=repr(float(setup.params.period)))
    ssd = b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8")

    with atomic_path(out) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        for path in fmus.values():
            z.write(path, f"resources/{path.name}")
        z.writestr("resources/controller.ssv",
                   _ssv("controller", ctrl_values, {k: md["controller"][k].type for k in ctrl_values}))
        z.writestr("resources/plant.ssv", _ssv("plant", plant_values, {k: md["plant"][k].type for k in plant_values}))
    return out


def run_ssp_libcosim(ssp: str | os.PathLike[str], n_steps: int, observe: dict[str, list[str]],
                     step_size: float | None = None, log_level: str = "WARNING") -> dict[str, dict[str, np.ndarray]]:
    """Run ``ssp`` in libcosim for ``n_steps`` steps; {component: {variable: values after each
    step (n_steps,)}} of the Real variables in ``observe``. ``step_size`` [s] overrides the SSP's."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel[log_level])
    ssp = Path(ssp)
    if not ssp.is_file():
        raise ValueError(f"run_ssp_libcosim: '{ssp}' does not exist; write it with write_loop_ssp")
    ex = (CosimExecution.from_ssp_file(str(ssp)) if step_size is None
          else CosimExecution.from_ssp_file(str(ssp), step_size=int(round(step_size * 1e9))))
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    index = {info.name.decode(): info.index for info in ex.slave_infos()}
    refs = {}
    for comp, names in observe.items():
        if comp not in index:
            raise ValueError(f"run_ssp_libcosim: no component '{comp}' in {ssp.name}; has {sorted(index)}")
        by_name = {v.name.decode(): v.reference for v in ex.slave_variables(index[comp])}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise ValueError(f"run_ssp_libcosim: component '{comp}' has no variables {missing}")
        refs[comp] = [by_name[n] for n in names]
    out = {comp: np.empty((n_steps, len(names))) for comp, names in observe.items()}
    for k in range(n_steps):
        if not ex.step(1):
            status = ex.status()
            raise RuntimeError(f"libcosim step {k + 1} of {ssp.name} failed: {status}")
        for comp in observe:
            out[comp][k] = observer.last_real_values(slave_index=index[comp], variable_references=refs[comp])
    return {comp: dict(zip(names, out[comp].T)) for comp, names in observe.items()}


def build_loop(urdf: UrdfPath | None = None, out_dir: str | os.PathLike[str] | None = None) -> list[Path]:
    """``jetcub fmu build``: both FMUs and the .ssp of the loop (Task 1) in ``out_dir``
    (default fmus/build); returns [controller FMU, plant FMU, SSP]."""
    from fmus.build import build_all
    from verification.robot.urdf import urdf_path

    urdf = urdf or urdf_path()
    fmus = build_all(urdf, out_dir)
    ssp = write_loop_ssp(fmus[0], fmus[1], urdf, out=Path(fmus[0]).parent / "JetcubLoop.ssp")
    return fmus + [ssp]
