"""The ``jetcub`` command line.

Exit codes: 0 success / every check passed, 1 a check failed, 2 usage or configuration error
(the message names the field, the value and what was expected), 3 a check could not be measured
(status ``error``), an output could not be written, or jetcub itself failed: an uncaught
exception prints one line and leaves its traceback in a log file (``verify.log`` in the output
directory of ``jetcub verify``, ``jetcub-error.log`` in the output directory of the others, or a
temporary file when the command has none); 130 interrupted (Ctrl-C).

  jetcub model info [--robot FILE.toml] [--json]
  jetcub simulate SCENARIO [--controller task-based|momentum-based|none] [--fmu] [--joint-mode ideal|torque]
                  [--duration S] [--out DIR] [--robot FILE.toml]
      SCENARIO: hover, task1, task2, task3, chirp. ``--controller none`` (hover only) is the
      open-loop check: trim thrusts, joints held.
  jetcub verify [--quick] [--out DIR] [--jobs N] [--junit FILE] [--seed N]
                [--executor local|dask] [--scheduler ADDRESS] [--job-timeout S] [--retries N]
                [--spec FILE.toml ...]   a user's STL requirements as rows of their own (a bad file: exit 2)
                [--controller-fmu FILE.fmu]   fly that controller FMU (docs/fmu-interface.md) instead of
                               jetcub's; one that does not conform: exit 2 with every problem
  jetcub monitor FILE.mcap [--spec FILE.toml ...] [--scenario NAME] [--out DIR]   STL requirements
                               (default: the suite's) judged on a recorded MCAP (docs/mcap-schema.md)
  jetcub robustness [--quick] [--out DIR] [--seed N] [executor options]   robustness margins per imperfection
                               axis, random combinations, flame-outs (verification/pipeline/robustness.py)
  jetcub robustness --replay 'AXIS=M,...' [--task T] [--controller C] [--duration S] [--out DIR]   one run again
  jetcub verify ... --update-baseline   rewrite verification/baselines/quick.json (--quick) or full.json from
                               this run (the reviewed figures BASELINE-* compares with; review and commit it)
  jetcub mutants [--quick] [--only NAME,...] [--out DIR] [--list] [executor options]   the suite on every seeded
                               fault: mutants.json, the kill matrix in report.html (exit 1: a mutant survived)
  jetcub report DIR [--markdown [--brief]]   re-render DIR/report.html from saved results (no simulation), or
                               print the verdicts as a Markdown table
  jetcub explore [--examples N] [--out DIR] [--seed N] [--shards K] [executor options] | explore replay FILE --line K
  jetcub falsify [--cases N] [--spec FILE.toml --requirement ID] [executor options] | falsify replay FILE --line K
      (verification/pipeline/searches.py; executor options as verify's)
  jetcub fmu build [--out DIR] | jetcub fmu check [--out DIR] | jetcub fmu check --interface FILE.fmu
      (--interface: a controller FMU against the contract and both validators; exit 1 if it does not
      conform; its optional outputs and the requirements that will be n/a)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from verification.pipeline import searches
from verification.pipeline.executor import (
    ExecutorError,
    OptionError,
    SchedulerLostError,
    add_executor_arguments,
    executor_from_args,
)
from verification.pipeline.mutants import command as mutants_command

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
STATUS_EXIT = {"pass": EXIT_OK, "fail": EXIT_FAIL, "error": EXIT_ERROR}


class UsageError(ValueError):
    """A bad command line or configuration: exit 2 with the message (never a traceback)."""


def _spec(args):
    from verification.robot.spec import RobotSpec, spec_from_toml

    robot = getattr(args, "robot", None)
    try:
        return spec_from_toml(robot) if robot else RobotSpec()
    except (ValueError, FileNotFoundError, OSError) as exc:
        raise UsageError(f"--robot {robot}: {exc}") from None


def model_info(spec) -> dict:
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


def _print_model_info(info: dict) -> None:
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


def simulate_hover(spec, duration: float, joint_mode: str) -> dict:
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


def simulate_scenario(spec, scenario: str, controller: str, joint_mode: str, duration: float | None,
                      out: Path | None, fmu: bool = False) -> dict:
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


def _print_figures(result: dict) -> None:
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


def _write_json(path: Path, obj: dict) -> None:
    from reports.atomic import atomic_write_text

    atomic_write_text(path, json.dumps(obj, indent=2) + "\n")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="jetcub", description="Co-simulation and verification of the jet-powered iCub's flight controller.")
    sub = p.add_subparsers(dest="command", required=True)

    model = sub.add_parser("model", help="the robot model").add_subparsers(dest="action", required=True)
    info = model.add_parser("info", help="mass, joints, jets and the home-posture trim")
    info.add_argument("--robot", metavar="FILE.toml",
                      help="override jets/home posture (see verification/robot/spec.py)")
    info.add_argument("--json", action="store_true", help="print JSON instead of tables")

    sim = sub.add_parser("simulate", help="simulate a scenario")
    sim.add_argument("scenario", choices=["hover", "task1", "task2", "task3", "chirp"], help="scenario name")
    sim.add_argument("--controller", choices=["task-based", "momentum-based", "none"], default="task-based",
                     help="flight controller (none: open-loop hover check)")
    sim.add_argument("--duration", type=float, default=None, help="simulated time [s] (default: the scenario's)")
    sim.add_argument("--joint-mode", choices=["ideal", "torque"], default="ideal")
    sim.add_argument("--fmu", action="store_true", help="fly the controller FMU through the fmpy master")
    sim.add_argument("--robot", metavar="FILE.toml")
    sim.add_argument("--out", metavar="DIR", help="write DIR/<scenario>.json, the trace DIR/<scenario>.npz and "
                     "the Foxglove MCAP DIR/<scenario>.mcap")
    ver = sub.add_parser("verify", help="compute every requirement; write verdicts.json, report.html, MCAPs")
    ver.add_argument("--quick", action="store_true", help="short horizons and fewer experiments (CI)")
    ver.add_argument("--out", metavar="DIR", default="out/verify", help="output directory (default out/verify)")
    add_executor_arguments(ver, what="closed-loop runs, reduced-loop checks and searches")
    ver.add_argument("--junit", metavar="FILE", help="also write the requirements as JUnit XML")
    ver.add_argument("--seed", type=int, default=20261213, help="seed of every random draw (default 20261213)")
    ver.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    ver.add_argument("--update-baseline", action="store_true", help="rewrite verification/baselines/quick.json "
                     "(with --quick) or full.json from this run's figures, then compare (review and commit the file)")
    ver.add_argument("--spec", action="append", metavar="FILE.toml", default=[],
                     help="also judge the STL requirements of FILE.toml (repeatable; the format of "
                     "verification/requirements/specs/example_user.toml)")
    ver.add_argument("--controller-fmu", metavar="FILE.fmu", help="verify this controller FMU (the contract of "
                     "docs/fmu-interface.md) in jetcub's controller's place")
    mon = sub.add_parser("monitor", help="judge STL requirements on a recorded MCAP (docs/mcap-schema.md)")
    mon.add_argument("mcap", metavar="FILE.mcap")
    mon.add_argument("--spec", action="append", metavar="FILE.toml", default=[],
                     help="spec file (repeatable; default: the suite's verification/requirements/specs/paper.toml)")
    mon.add_argument("--scenario", choices=["hover", "task1", "task2", "task3", "chirp"],
                     help="the recording's scenario (default: its metadata's)")
    mon.add_argument("--out", metavar="DIR", help="output directory (default: <FILE>.monitor beside the MCAP)")

    rep = sub.add_parser("report", help="re-render DIR/report.html from DIR/results.json (no simulation)")
    rep.add_argument("dir", metavar="DIR")
    rep.add_argument("--markdown", action="store_true", help="print DIR/verdicts.json as a Markdown table instead")
    rep.add_argument("--brief", action="store_true", help="with --markdown: ID, title, the measured text shortened "
                     "and the verdict (the README's table)")

    rob = sub.add_parser("robustness", help="robustness margins under imperfections and faults (or --replay one run)")
    rob.add_argument("--quick", action="store_true", help="three axes, Task 1's first 5 s, short bisections")
    rob.add_argument("--out", metavar="DIR", default="out/robustness", help="output directory (default out/robustness)")
    add_executor_arguments(rob, what="imperfect closed-loop runs")
    rob.add_argument("--seed", type=int, default=20261213, help="seed of every noise and draw (default 20261213)")
    rob.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    rob.add_argument("--replay", metavar="SPEC", help="fly one run again: 'AXIS=MAGNITUDE,...' (axes of "
                     "verification/loops/imperfections.py; flameout=JET@T) and write DIR/replay.npz, .mcap, .json")
    rob.add_argument("--task", choices=["task1", "task2", "task3"], default="task1", help="--replay: the task")
    rob.add_argument("--controller", choices=["task-based", "momentum-based"], default="task-based",
                     help="--replay: the controller")
    rob.add_argument("--duration", type=float, default=None, help="--replay: simulated time [s] (default: the task's)")

    searches.add_parsers(sub)  # explore, falsify
    mutants_command.add_parser(sub)

    fmu = sub.add_parser("fmu", help="build or check the FMUs").add_subparsers(dest="action", required=True)
    fb = fmu.add_parser("build", help="write JetcubController.fmu and JetcubPlant.fmu")
    fb.add_argument("--out", metavar="DIR", default="fmus/build")
    fc = fmu.add_parser("check", help="fmpy validate_fmu and fmutool -check on both FMUs")
    fc.add_argument("--out", metavar="DIR", default="fmus/build")
    fc.add_argument("--interface", metavar="FILE.fmu", help="check a controller FMU against the controller-FMU "
                    "contract (docs/fmu-interface.md) and both validators")
    return p


def _positive_int(name: str, v: int | None) -> None:
    if v is not None and v < 1:
        raise UsageError(f"{name} = {v!r}; expected an integer >= 1")


def _log_path(args) -> Path:
    """Where an uncaught exception's traceback goes (see the module docstring)."""
    import os
    import tempfile

    out = getattr(args, "out", None) or getattr(args, "dir", None)
    if out:
        return Path(out) / ("verify.log" if args.command == "verify" else "jetcub-error.log")
    fd, name = tempfile.mkstemp(prefix="jetcub-error-", suffix=".log")
    os.close(fd)
    return Path(name)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except (UsageError, OptionError) as exc:
        print(f"jetcub: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except SchedulerLostError as exc:
        print(f"jetcub: {exc}\njetcub: re-run the same command to resume (finished jobs are stored)", file=sys.stderr)
        return EXIT_ERROR
    except ExecutorError as exc:  # e.g. a worker's environment differs, no worker left
        print(f"jetcub: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("jetcub: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # noqa: BLE001 - never Python's default exit code 1 (it means "a check failed")
        import traceback

        log = _log_path(args)
        try:
            if not (args.command == "verify" and log.is_file()):  # run_verify already wrote its log
                log.parent.mkdir(parents=True, exist_ok=True)
                log.write_text(traceback.format_exc())
            where = f"; traceback in {log}"
        except OSError:
            where = ""
        print(f"jetcub: internal error: {type(exc).__name__}: {exc}{where}", file=sys.stderr)
        return EXIT_ERROR


def _user_specs(files) -> None:
    """Check the --spec files before anything runs: a bad one is a usage error (exit 2) naming the
    file, the line, the requirement and what was expected."""
    from verification.requirements.stl import SpecError
    from verification.requirements.stl_verdicts import read_spec_files

    try:
        read_spec_files(files)
    except SpecError as exc:
        raise UsageError(f"--spec {exc}") from None


def _verify_foreign(args) -> int:
    """``jetcub verify --controller-fmu FILE``: a non-conforming FMU is a usage error (exit 2)."""
    from verification.pipeline.foreign import NonConformingFmu, check_conforms, hover_summary, run_verify_foreign
    from verification.pipeline.verify_outputs import print_summary

    try:
        check_conforms(args.controller_fmu)
    except NonConformingFmu as exc:
        raise UsageError(f"--controller-fmu {exc}") from None
    with executor_from_args(args, out_dir=args.out, progress=not args.no_progress) as ex:
        doc = run_verify_foreign(args.controller_fmu, args.out, quick=args.quick, jobs=ex.workers, seed=args.seed,
                                 progress=not args.no_progress, junit=args.junit, executor=ex, specs=args.spec)
    print_summary(doc)
    line = hover_summary(args.out)
    if line:
        print(f"  {line}")
    print(f"wrote {Path(args.out) / 'verdicts.json'}, {Path(args.out) / 'report.html'}")
    return doc["exit_code"]


def _monitor(args) -> int:
    from reports.validation import SchemaError
    from verification.pipeline.monitor import default_out, print_monitor, run_monitor
    from verification.requirements.stl import SpecError

    out = Path(args.out) if args.out else default_out(args.mcap)
    try:
        doc = run_monitor(args.mcap, args.spec, out, scenario=args.scenario)
    except SpecError as exc:
        raise UsageError(f"--spec {exc}") from None
    except (SchemaError, FileNotFoundError) as exc:
        raise UsageError(f"{args.mcap}: {exc}") from None
    print_monitor(doc, out)
    return doc["exit_code"]


def _run(args) -> int:
    """Dispatch the parsed command line; its exit code."""
    spec = _spec(args)
    if args.command == "model":
        info = model_info(spec)
        if args.json:
            print(json.dumps(info, indent=2))
        else:
            _print_model_info(info)
        return EXIT_OK
    if args.command == "simulate":
        if args.duration is not None and (not np.isfinite(args.duration) or args.duration <= 0):
            raise UsageError(f"--duration = {args.duration!r}; expected a positive number of seconds")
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
            _print_figures(result)
        if out is not None:
            _write_json(out / f"{args.scenario}.json", result)
            print(f"wrote {out / (args.scenario + '.json')}")
        return STATUS_EXIT[result.get("status", "pass" if result["passed"] else "fail")]
    if args.command == "verify":
        from verification.pipeline.verify import run_verify
        from verification.pipeline.verify_outputs import print_summary

        _positive_int("--jobs", args.jobs)
        _user_specs(args.spec)
        if args.controller_fmu:
            return _verify_foreign(args)
        if args.update_baseline and args.seed != build_parser().parse_args(["verify"]).seed:
            raise UsageError(f"--update-baseline with --seed {args.seed}: the baseline is the run of the default "
                             "seed; drop --seed")
        with executor_from_args(args, out_dir=args.out, progress=not args.no_progress) as ex:
            doc = run_verify(args.out, quick=args.quick, jobs=ex.workers, seed=args.seed,
                             progress=not args.no_progress, junit=args.junit, executor=ex, specs=args.spec,
                             update_baseline=args.update_baseline)
        print_summary(doc)
        print(f"wrote {Path(args.out) / 'verdicts.json'}, {Path(args.out) / 'report.html'}")
        return doc["exit_code"]
    if args.command == "monitor":
        return _monitor(args)
    if args.command == "robustness":
        from verification.loops.imperfections import parse_spec
        from verification.pipeline.robustness import cli_robustness

        if args.replay is not None:
            try:
                parse_spec(args.replay)
            except ValueError as exc:
                raise UsageError(f"--replay: {exc}") from None
        if args.duration is not None and (not np.isfinite(args.duration) or args.duration <= 0):
            raise UsageError(f"--duration = {args.duration!r}; expected a positive number of seconds")
        _positive_int("--jobs", args.jobs)
        return cli_robustness(args)
    if args.command == "report":
        from reports.render import render_from_dir

        d = Path(args.dir)
        if args.brief and not args.markdown:
            raise UsageError("--brief shortens the Markdown table; expected it with --markdown")
        if args.markdown:
            from reports.markdown import verdicts_table

            if not (d / "verdicts.json").is_file():
                raise UsageError(f"{d / 'verdicts.json'} does not exist; expected the output directory of "
                                 "'jetcub verify'")
            print(verdicts_table(json.loads((d / "verdicts.json").read_text()), brief=args.brief), end="")
            return EXIT_OK
        if not (d / "results.json").is_file():
            raise UsageError(f"{d / 'results.json'} does not exist; expected the output directory of "
                             "'jetcub verify'")
        path = render_from_dir(d)
        print(f"wrote {path}")
        return EXIT_OK
    if args.command == "mutants":
        return mutants_command.run(args)
    if args.command in ("explore", "falsify"):
        return searches.run(args)
    if args.command == "fmu":
        from verification.requirements import fmu_checks as fmu_check
        if args.action == "build":
            for path in fmu_check.build(Path(args.out)):
                print(f"wrote {path}")
            return EXIT_OK
        if args.interface:
            from verification.pipeline.foreign import interface_report, print_interface

            rep = interface_report(args.interface)
            print_interface(rep)
            return EXIT_OK if rep["conforms"] else EXIT_FAIL
        problems = fmu_check.check(Path(args.out))
        for name, probs in problems.items():
            print(f"{name}: {'no problems' if not probs else str(len(probs)) + ' problem(s)'}")
            for pr in probs:
                print(f"  - {pr}")
        return EXIT_OK if not any(problems.values()) else EXIT_FAIL
    raise UsageError(f"unknown command {args.command!r}")


if __name__ == "__main__":
    sys.exit(main())
