"""The ``jetcub`` commands behind the parser of :mod:`verification.cli` (verify, monitor,
robustness, report, fmu), the exit codes and the usage error they share, and the checks of the
command line made before anything runs."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from verification.pipeline.executor import executor_from_args

if TYPE_CHECKING:
    from verification.pipeline.executor import DaskExecutor, Executor, LocalExecutor
    from verification.robot.spec import RobotSpec

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
STATUS_EXIT = {"pass": EXIT_OK, "fail": EXIT_FAIL, "error": EXIT_ERROR}
#: the seed of every random draw of jetcub verify and jetcub robustness (the baselines are its runs)
DEFAULT_SEED = 20261213


class UsageError(ValueError):
    """A bad command line or configuration: exit 2 with the message (never a traceback)."""


def robot_spec(args: argparse.Namespace) -> RobotSpec:
    """The robot of ``--robot FILE.toml`` (default: the nominal RobotSpec); a bad file is a usage error."""
    from verification.robot.spec import RobotSpec, spec_from_toml

    robot = getattr(args, "robot", None)
    try:
        return spec_from_toml(robot) if robot else RobotSpec()
    except (ValueError, FileNotFoundError, OSError) as exc:
        raise UsageError(f"--robot {robot}: {exc}") from None


def positive_int(name: str, v: int | None) -> None:
    """A usage error unless ``v`` (the value of option ``name``) is None or >= 1."""
    if v is not None and v < 1:
        raise UsageError(f"{name} = {v!r}; expected an integer >= 1")


def check_duration(duration: float | None) -> None:
    """A usage error unless ``--duration`` is None or a positive finite number of seconds."""
    if duration is not None and (not np.isfinite(duration) or duration <= 0):
        raise UsageError(f"--duration = {duration!r}; expected a positive number of seconds")


def user_specs(files: Sequence[str]) -> None:
    """Check the --spec files before anything runs: a bad one is a usage error (exit 2) naming the
    file, the line, the requirement and what was expected."""
    from verification.requirements.stl import SpecError
    from verification.requirements.stl_verdicts import read_spec_files

    try:
        read_spec_files(files)
    except SpecError as exc:
        raise UsageError(f"--spec {exc}") from None


def _workers(ex: Executor) -> int:
    """The executor's worker count (executor_from_args makes a LocalExecutor or a DaskExecutor)."""
    return cast("LocalExecutor | DaskExecutor", ex).workers


def verify_command(args: argparse.Namespace) -> int:
    """``jetcub verify``: its exit code is the run's (0 every check passed, 1 one failed, 3 one
    could not be measured)."""
    from verification.pipeline.verify import run_verify
    from verification.pipeline.verify_outputs import print_summary

    positive_int("--jobs", args.jobs)
    user_specs(args.spec)
    if args.controller_fmu:
        return _verify_foreign(args)
    if args.update_baseline and args.seed != DEFAULT_SEED:
        raise UsageError(f"--update-baseline with --seed {args.seed}: the baseline is the run of the default "
                         "seed; drop --seed")
    with executor_from_args(args, out_dir=args.out, progress=not args.no_progress) as ex:
        doc = run_verify(args.out, quick=args.quick, jobs=_workers(ex), seed=args.seed,
                         progress=not args.no_progress, junit=args.junit, executor=ex, specs=args.spec,
                         update_baseline=args.update_baseline)
    print_summary(doc)
    print(f"wrote {Path(args.out) / 'verdicts.json'}, {Path(args.out) / 'report.html'}")
    return doc["exit_code"]


def _verify_foreign(args: argparse.Namespace) -> int:
    """``jetcub verify --controller-fmu FILE``: a non-conforming FMU is a usage error (exit 2)."""
    from verification.pipeline.foreign import NonConformingFmu, check_conforms, hover_summary, run_verify_foreign
    from verification.pipeline.verify_outputs import print_summary

    try:
        check_conforms(args.controller_fmu)
    except NonConformingFmu as exc:
        raise UsageError(f"--controller-fmu {exc}") from None
    with executor_from_args(args, out_dir=args.out, progress=not args.no_progress) as ex:
        doc = run_verify_foreign(args.controller_fmu, args.out, quick=args.quick, jobs=_workers(ex), seed=args.seed,
                                 progress=not args.no_progress, junit=args.junit, executor=ex, specs=args.spec)
    print_summary(doc)
    line = hover_summary(args.out)
    if line:
        print(f"  {line}")
    print(f"wrote {Path(args.out) / 'verdicts.json'}, {Path(args.out) / 'report.html'}")
    return doc["exit_code"]


def monitor_command(args: argparse.Namespace) -> int:
    """``jetcub monitor FILE.mcap``: a bad spec file or recording is a usage error."""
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


def robustness_command(args: argparse.Namespace) -> int:
    """``jetcub robustness`` (the campaign, or --replay of one run) after checking its options."""
    from verification.loops.imperfections import parse_spec
    from verification.pipeline.robustness import cli_robustness

    if args.replay is not None:
        try:
            parse_spec(args.replay)
        except ValueError as exc:
            raise UsageError(f"--replay: {exc}") from None
    check_duration(args.duration)
    positive_int("--jobs", args.jobs)
    return cli_robustness(args)


def report_command(args: argparse.Namespace) -> int:
    """``jetcub report DIR``: re-render DIR/report.html, or print the verdicts as Markdown."""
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


def fmu_command(args: argparse.Namespace) -> int:
    """``jetcub fmu build | check [--interface FILE.fmu]``: exit 1 if a checked FMU has problems."""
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
