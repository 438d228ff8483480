"""``jetcub model info`` and ``jetcub simulate``: the robot model's numbers, the open-loop hover
check and a paper scenario in closed loop (in process or through the controller FMU), with what
they print."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from verification.cli_commands import EXIT_OK, STATUS_EXIT, UsageError, check_duration

if TYPE_CHECKING:
    from verification.robot.spec import RobotSpec


def model_info(spec: RobotSpec) -> dict[str, Any]:
    """Mass, joints, jets and the home-posture trim, computed now from the generated URDF
    (trim by DART's kinematics; the same residual recomputed with pinocchio's A(q))."""
    from controller.model import RobotModel
    from plant.dart_plant import JetPlant
    from verification.robot.urdf import urdf_path

    urdf = urdf_path(spec)
    plant = JetPlant(urdf)
    model = RobotModel(urdf)
    trim = plant.trim()
    k = model.evaluate(np.zeros(3), np.eye(3), model.home)
    pin_residual = float(np.linalg.norm(k.A @ trim.T - model.gravity_wrench()))
    jets = []
    for jet_spec, jet, l in zip(spec.jets, plant.jets, k.I_l_jets):
        jets.append({
            "name": jet.name, "parent_frame": jet_spec.parent_frame, "link": jet.link,
            "axis_jet_frame": jet.axis.tolist(), "axis_world_at_home": l.tolist(), "mass_kg": jet_spec.mass,
            "T_min_N": jet.T_min, "T_max_N": jet.T_max, "rate_max_N_per_s": jet.rate_max,
        })
    return {
        "urdf": str(urdf),
        "mass_kg": plant.mass,
        "mass_without_jets_kg": plant.mass - sum(j.mass for j in spec.jets),
        "dart_bodies": plant.skel.getNumBodyNodes(),
        "joints": [
            {"name": n, "lower_rad": float(lo), "upper_rad": float(hi), "home_rad": float(h)}
            for n, lo, hi, h in zip(plant.joint_names, plant.s_lower, plant.s_upper, plant.home)
        ],
        "jets": jets,
        "home_trim": {
            "T_N": trim.T.tolist(),
            "T_share_of_max": (trim.T / np.array([j.T_max for j in plant.jets])).tolist(),
            "residual_dart": trim.residual,
            "residual_pinocchio": pin_residual,
            "wrench_error": trim.wrench_error.tolist(),
        },
    }


def print_model_info(info: dict[str, Any]) -> None:
    """The tables of ``jetcub model info`` (without --json)."""
    print(f"robot      iCub (icub-models iCubGazeboV2_5) with {len(info['jets'])} jets")
    print(f"urdf       {info['urdf']}")
    print(f"mass       {info['mass_kg']:.4f} kg  (robot {info['mass_without_jets_kg']:.4f} kg + jets)")
    print(f"bodies     {info['dart_bodies']} in DART;  joints {len(info['joints'])} controlled")
    print("\njoint               lower [rad]  upper [rad]  home [rad]")
    for j in info["joints"]:
        print(f"  {j['name']:<18}{j['lower_rad']:>10.4f}{j['upper_rad']:>13.4f}{j['home_rad']:>12.6f}")
    print("\njet           parent frame       axis (jet frame)   world axis at home      "
          "mass [kg]  T_max [N]  |dT| [N/s]")
    for j in info["jets"]:
        ax = " ".join(f"{x:+.0f}" for x in j["axis_jet_frame"])
        wa = " ".join(f"{x:+.3f}" for x in j["axis_world_at_home"])
        print(f"  {j['name']:<12}{j['parent_frame']:<19}{ax:<19}{wa:<24}{j['mass_kg']:>6.2f}{j['T_max_N']:>11.1f}"
              f"{j['rate_max_N_per_s']:>12.1f}")
    t = info["home_trim"]
    print("\nhome-posture trim (root_link level, at rest):  argmin |A(q) T - m g e3|, 0 <= T <= T_max")
    for j, T, share in zip(info["jets"], t["T_N"], t["T_share_of_max"]):
        print(f"  T[{j['name']:<10}] = {T:9.4f} N  ({100 * share:5.1f} % of T_max)")
    print(f"  residual |A T - m g e3| = {t['residual_dart']:.3e}  (DART)   {t['residual_pinocchio']:.3e}  (pinocchio)")


def simulate_hover(spec: RobotSpec, duration: float, joint_mode: str) -> dict[str, Any]:
    """Open loop: trim thrusts at the home posture, joints held, no controller."""
    from plant.dart_plant import JetPlant, PlantConfig
    from verification.robot.urdf import urdf_path

    plant = JetPlant(urdf_path(spec), PlantConfig(joint_mode=joint_mode))
    trim = plant.trim(I_p_B=np.array([0.0, 0.0, 5.0]))
    c0 = plant.com().copy()
    n = int(round(duration / plant.config.dt))
    t0 = time.perf_counter()
    plant.advance(np.zeros(plant.m), np.zeros(plant.n), n)
    wall = time.perf_counter() - t0
    st = plant.state()
    drift = float(np.linalg.norm(plant.com() - c0))
    return {
        "scenario": "hover (open loop, trim thrusts, joints held)", "joint_mode": joint_mode,
        "duration_s": n * plant.config.dt, "trim_T_N": trim.T.tolist(), "trim_residual": trim.residual,
        "com_drift_m": drift, "final_I_p_B": st.I_p_B.tolist(), "real_time_factor": n * plant.config.dt / wall,
        "passed": drift < 1e-3,
    }


def simulate_scenario(spec: RobotSpec, scenario: str, controller: str, joint_mode: str, duration: float | None,
                      out: Path | None, fmu: bool = False) -> dict[str, Any]:
    """Closed loop (DART 1 kHz, controller 100 Hz) on a paper scenario; the paper's figures.
    ``fmu``: the controller runs as the FMU (built into DIR/fmus, or a temporary folder) stepped by
    the fmpy master; else it is called directly. With ``out``: DIR/<scenario>.npz (the Trace) and
    DIR/<scenario>.mcap (+ its Foxglove layout)."""
    from controller.params import ControllerParams
    from controller.references import make_reference
    from plant.dart_plant import PlantConfig
    from verification.loops.closed_loop import run_closed_loop
    from verification.requirements.figures import DURATIONS, scenario_figures
    from verification.robot.urdf import urdf_path

    duration = DURATIONS[scenario] if duration is None else duration
    ref = make_reference(scenario)
    params = ControllerParams(kind=controller)
    if fmu:
        import tempfile

        from verification.loops.cosim import run_cosim
        from verification.requirements.fmu_checks import build

        fmu_dir = out / "fmus" if out is not None else Path(tempfile.mkdtemp(prefix="jetcub-fmus-"))
        controller_fmu = next(p for p in build(fmu_dir) if p.name == "JetcubController.fmu")
        t0 = time.perf_counter()
        trace = run_cosim(urdf_path(spec), ref, params, duration, PlantConfig(joint_mode=joint_mode),
                          record_links=out is not None, controller_fmu=controller_fmu)
    else:
        t0 = time.perf_counter()
        trace = run_closed_loop(urdf_path(spec), ref, params, duration, PlantConfig(joint_mode=joint_mode),
                                record_links=out is not None)
    wall = time.perf_counter() - t0
    figs = scenario_figures(trace)
    statuses = [f.status for f in figs]
    status = "error" if "error" in statuses else ("fail" if "fail" in statuses else "pass")
    result = {
        "scenario": scenario, "controller": controller, "joint_mode": joint_mode, "duration_s": duration,
        "simulated_s": float(trace["t"][-1]), "wall_s": wall, "real_time_factor": float(trace["t"][-1]) / wall,
        "diverged": trace.meta.get("diverged"), "figures": [f.as_dict() for f in figs],
        "status": status, "passed": status == "pass",
    }
    result["controller_fmu"] = bool(fmu)
    if out is not None:
        from reports.mcap_writer import write_mcap
        from verification.lemma1.sampled import annotate

        trace.meta["figures"] = result["figures"]
        annotate(trace).save(out / f"{scenario}.npz")
        result["trace"] = str(out / f"{scenario}.npz")
        # mcap_channels: what jetcub monitor reads (docs/mcap-schema.md)
        from verification.pipeline.verify_outputs import mcap_channels

        result["mcap"] = str(write_mcap(trace, out / f"{scenario}.mcap", urdf_path=urdf_path(spec),
                                        extra=mcap_channels(trace, [])))
    return result


def print_figures(result: dict[str, Any]) -> None:
    """The lines ``jetcub simulate`` prints for a closed-loop run (:func:`simulate_scenario`)."""
    print(f"{result['scenario']} ({result['controller']}, {result['joint_mode']}): {result['simulated_s']:.2f} of "
          f"{result['duration_s']:.2f} s simulated in {result['wall_s']:.1f} s "
          f"({result['real_time_factor']:.1f}x real time)")
    if result["diverged"]:
        print(f"  DIVERGED: {result['diverged']['reason']}")
    for f in result["figures"]:
        scale, unit = (180 / np.pi, "deg") if f["unit"] == "rad" else (1.0, f["unit"])
        first = f"  first violation t = {f['violations'][0][0]:.2f} s" if f["violations"] else ""
        why = f"  ({f['reason']})" if f.get("reason") else ""
        print(f"  {f['status'].upper():<5} {f['id']:<20} {f['measured'] * scale:12.5g} {unit:<6} bound "
              f"{f['bound'] * scale:.5g}  {f['statement']}{first}{why}")
    print(f"  -> {result['status'].upper()}")


def _write_json(path: Path, obj: dict[str, Any]) -> None:
    from reports.atomic import atomic_write_text

    atomic_write_text(path, json.dumps(obj, indent=2) + "\n")


def model_command(args: argparse.Namespace, spec: RobotSpec) -> int:
    """``jetcub model info``: the tables, or JSON with --json."""
    info = model_info(spec)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print_model_info(info)
    return EXIT_OK


def simulate_command(args: argparse.Namespace, spec: RobotSpec) -> int:
    """``jetcub simulate``: the open-loop hover check (--controller none) or a closed-loop scenario;
    exit 0 pass, 1 fail, 3 a figure could not be measured."""
    check_duration(args.duration)
    out = Path(args.out) if args.out else None
    if args.controller == "none":
        if args.scenario != "hover":
            raise UsageError(f"--controller none needs scenario 'hover', got {args.scenario!r}")
        result = simulate_hover(spec, args.duration or 2.0, args.joint_mode)
        print(f"hover ({args.joint_mode}): {result['duration_s']:.3f} s simulated, CoM drift "
              f"{1e3 * result['com_drift_m']:.4f} mm (bound 1 mm), "
              f"real-time factor {result['real_time_factor']:.1f}x"
              f"  -> {'PASS' if result['passed'] else 'FAIL'}")
    else:
        result = simulate_scenario(spec, args.scenario, args.controller, args.joint_mode, args.duration, out,
                                   fmu=args.fmu)
        print_figures(result)
    if out is not None:
        _write_json(out / f"{args.scenario}.json", result)
        print(f"wrote {out / (args.scenario + '.json')}")
    return STATUS_EXIT[result.get("status", "pass" if result["passed"] else "fail")]
