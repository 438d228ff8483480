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

The parser and the dispatch are here; the commands are in verification/cli_commands.py (with the
exit codes and UsageError) and verification/cli_simulate.py (model info, simulate).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from verification.cli_commands import (
    DEFAULT_SEED,
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    UsageError,
    fmu_command,
    monitor_command,
    report_command,
    robot_spec,
    robustness_command,
    verify_command,
)
from verification.cli_simulate import model_command, simulate_command
from verification.pipeline import searches
from verification.pipeline.executor import (
    ExecutorError,
    OptionError,
    SchedulerLostError,
    add_executor_arguments,
)
from verification.pipeline.mutants import command as mutants_command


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
    ver.add_argument("--seed", type=int, default=DEFAULT_SEED,
                     help=f"seed of every random draw (default {DEFAULT_SEED})")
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
    rob.add_argument("--seed", type=int, default=DEFAULT_SEED,
                     help=f"seed of every noise and draw (default {DEFAULT_SEED})")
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


def _log_path(args: argparse.Namespace) -> Path:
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
    """``jetcub``: parse ``argv`` (default: sys.argv), run the command; its exit code (module docstring)."""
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


def _run(args: argparse.Namespace) -> int:
    """Dispatch the parsed command line; its exit code."""
    spec = robot_spec(args)
    if args.command == "model":
        return model_command(args, spec)
    if args.command == "simulate":
        return simulate_command(args, spec)
    if args.command == "verify":
        return verify_command(args)
    if args.command == "monitor":
        return monitor_command(args)
    if args.command == "robustness":
        return robustness_command(args)
    if args.command == "report":
        return report_command(args)
    if args.command == "mutants":
        return mutants_command.run(args)
    if args.command in ("explore", "falsify"):
        return searches.run(args)
    if args.command == "fmu":
        return fmu_command(args)
    raise UsageError(f"unknown command {args.command!r}")


if __name__ == "__main__":
    sys.exit(main())
