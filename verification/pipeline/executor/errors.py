"""The executor's exceptions."""

from __future__ import annotations


class ExecutorError(RuntimeError):
    """A campaign could not run (connection, cluster, environment)."""


class WorkerEnvironmentError(ExecutorError):
    """A worker's packages differ from the client's; ``problems`` lists (worker, package,
    expected, found)."""

    def __init__(self, problems: list[tuple[str, str, str, str]]):
        self.problems = problems
        lines = [f"  worker {w}: {p} is {found!r}, the client has {exp!r}" for w, p, exp, found in problems]
        workers = sorted({w for w, *_ in problems})
        hint = ""
        if {p for _, p, *_ in problems} == {"jetcub sources"}:
            hint = ("\n(only the sources differ: was a source file edited after the campaign started? Re-run it: "
                    "the finished jobs are stored)")
        super().__init__(
            f"{len(workers)} worker(s) do not run the client's environment (every worker needs the same "
            "jetcub sources and package versions; see verification/pipeline/executor/__init__.py):\n"
            + "\n".join(lines) + hint)


class SchedulerLostError(ExecutorError):
    """The Dask scheduler (or the connection to it) went away mid-campaign."""


class JobTimeout(Exception):
    """Raised inside a job that exceeded its time limit."""


class OptionError(ValueError):
    """A bad command-line option or configuration: the message names the option, the value and what
    was expected (the CLI exits 2 with it)."""


class ExecutorOptionError(OptionError):
    """A bad executor option (``--executor``, ``--scheduler``, ``--jobs``, ``--job-timeout``,
    ``--retries``)."""


class SchedulerUnreachableError(ExecutorError, ExecutorOptionError):
    """``--scheduler ADDRESS`` names no running ``dask scheduler`` (or one without workers): a
    configuration error (exit 2), not a lost campaign."""


class JobFailedError(RuntimeError):
    """A job of a :meth:`Executor.mapper` map returned an error result (the map's caller expects
    plain results, as from the built-in ``map``)."""
