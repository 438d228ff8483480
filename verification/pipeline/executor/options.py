"""Executors from command-line options: one set of options for every campaign.

Every command that runs a campaign (``jetcub verify``, ``jetcub explore``, ``jetcub falsify``, and
any new one) adds the same options and builds its executor the same way::

    from verification.pipeline.executor import add_executor_arguments, executor_from_args

    p = sub.add_parser("mutants", ...)
    add_executor_arguments(p)                 # --executor, --scheduler, --jobs, --job-timeout, --retries
    ...
    with executor_from_args(args, out_dir=args.out) as ex:   # results stored under OUT/.jobs
        results = ex.map(run_mutant, jobs, label="mutants")  # one live progress line, resumable
        # or: map_fn = ex.mapper("mutants")  -- a drop-in for the built-in map

A bad value raises :class:`ExecutorOptionError` naming the option (``jetcub`` exits 2); a lost
scheduler raises :class:`SchedulerLostError` (``jetcub`` exits 3 and says to re-run the same
command, which resumes from the stored results).
"""

from __future__ import annotations

import argparse
import os
import re
from collections.abc import Callable
from pathlib import Path

from verification.pipeline.executor.base import (
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT,
    Executor,
)
from verification.pipeline.executor.dask_cluster import DaskExecutor
from verification.pipeline.executor.errors import ExecutorOptionError
from verification.pipeline.executor.local import LocalExecutor

#: what ``--scheduler`` accepts: [PROTOCOL://]HOST:PORT (e.g. tcp://10.0.0.5:8786)
_ADDRESS = re.compile(r"^(?:[a-z][a-z0-9+.-]*://)?[^\s/:]+(?::\d{1,5})$|^(?:[a-z][a-z0-9+.-]*://)\[[0-9a-fA-F:]+\]:\d{1,5}$")


def default_jobs() -> int:
    """Worker processes when ``--jobs`` is not given: the cores, at most 8."""
    return max(1, min(os.cpu_count() or 1, 8))


def make_executor(executor: str = "local", scheduler: str | None = None, jobs: int | None = None,
                  timeout: float | None = DEFAULT_TIMEOUT, retries: int = DEFAULT_RETRIES,
                  out_dir: str | os.PathLike | None = None, progress: Callable | bool = False,
                  log: Callable[[str], None] | None = None) -> Executor:
    """An executor from the command line's options: ``--executor local|dask``, ``--scheduler ADDR``
    (dask only; without it a LocalCluster of ``jobs`` processes), ``--jobs N`` (default: the cores,
    at most 8), ``--job-timeout`` [s] per job (None: no limit), ``--retries`` after a worker died;
    results stored under ``OUT/.jobs`` when ``out_dir`` is given. Raises
    :class:`ExecutorOptionError` (a ValueError) naming the bad option."""
    if executor not in ("local", "dask"):
        raise ExecutorOptionError(f"--executor must be 'local' or 'dask', got {executor!r}")
    if scheduler is not None and executor != "dask":
        raise ExecutorOptionError(f"--scheduler {scheduler} needs --executor dask")
    if scheduler is not None and not (isinstance(scheduler, str) and _ADDRESS.match(scheduler)):
        raise ExecutorOptionError(f"--scheduler {scheduler!r}: expected the address of a running `dask scheduler`, "
                                  "[PROTOCOL://]HOST:PORT, e.g. tcp://127.0.0.1:8786")
    if jobs is not None and (not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1):
        raise ExecutorOptionError(f"--jobs must be an integer >= 1, got {jobs!r}")
    if timeout is not None and not (isinstance(timeout, (int, float)) and not isinstance(timeout, bool)
                                    and timeout > 0 and timeout < float("inf")):
        raise ExecutorOptionError(f"--job-timeout must be a positive number of seconds, got {timeout!r}")
    if not isinstance(retries, int) or isinstance(retries, bool) or retries < 0:
        raise ExecutorOptionError(f"--retries must be an integer >= 0, got {retries!r}")
    n = jobs or default_jobs()
    store_dir = None if out_dir is None else Path(out_dir) / ".jobs"
    if executor == "local":
        return LocalExecutor(n, timeout=timeout, retries=retries, progress=progress, log=log, store_dir=store_dir)
    return DaskExecutor(scheduler, n, timeout=timeout, retries=retries, progress=progress, log=log,
                        store_dir=store_dir)


def _timeout(text: str) -> float | None:
    if text.strip().lower() in ("none", "0", "inf"):
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds (or none), got {text!r}") from None


def add_executor_arguments(parser: argparse.ArgumentParser, *, what: str = "jobs") -> argparse.ArgumentParser:
    """Add ``--executor``, ``--scheduler``, ``--jobs``, ``--job-timeout``, ``--retries`` to a
    (sub)command's parser; ``what`` names its jobs in the help texts."""
    g = parser.add_argument_group("where the campaign runs")
    g.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local: a process pool on this machine (default); dask: Dask's distributed scheduler")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="with --executor dask: the address of a running `dask scheduler` (tcp://HOST:8786) whose "
                        "`dask worker` processes run the jobs; without it a LocalCluster is started for the run")
    g.add_argument("--jobs", type=int, default=None, metavar="N",
                   help=f"worker processes running the {what} (default: the cores, at most 8; 1: in this process; "
                        "with --scheduler: the cluster's workers)")
    g.add_argument("--job-timeout", type=_timeout, default=DEFAULT_TIMEOUT, metavar="S",
                   help=f"stop a job after S seconds, an error result (default {DEFAULT_TIMEOUT:g}; none: no limit)")
    g.add_argument("--retries", type=int, default=DEFAULT_RETRIES, metavar="N",
                   help=f"re-runs of a job whose worker process died (default {DEFAULT_RETRIES})")
    return parser


def executor_from_args(args: argparse.Namespace, *, out_dir: str | os.PathLike | None = None,
                       progress: bool = True, log: Callable[[str], None] | None = None) -> Executor:
    """The executor of a command line parsed with :func:`add_executor_arguments`; results stored
    under ``out_dir/.jobs`` (None: not stored); one progress line per campaign on stderr unless
    ``progress`` is False. Not started yet: use it as a context manager."""
    return make_executor(args.executor, args.scheduler, args.jobs, args.job_timeout, args.retries, out_dir=out_dir,
                         progress=progress, log=log)
