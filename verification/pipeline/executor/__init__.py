"""One way to run a campaign of independent jobs, on this machine or on a Dask cluster, resumably.

A campaign is a list of independent jobs with picklable inputs and outputs (``jetcub verify``'s
closed-loop runs: :func:`verification.pipeline.campaign.run_job` over :class:`verification.pipeline.campaign.Job`).
Every back-end has the same interface and returns the results in job order::

    with make_executor(executor="local", jobs=2, out_dir="out/verify") as ex:
        results = ex.map(run_job, jobs, progress=ProgressLine(), label="closed-loop runs")
        map_fn = ex.mapper("reduced loop")   # a drop-in for the built-in map (raises on a failed job)

Commands take the same options (``--executor``, ``--scheduler``, ``--jobs``, ``--job-timeout``,
``--retries``): :func:`add_executor_arguments` and :func:`executor_from_args` (see
:mod:`verification.pipeline.executor.options`); :meth:`Executor.provenance` says what ran where
(for verdicts.json).

The package: ``base`` (:class:`Executor`), ``local`` and ``dask_cluster`` (the back-ends),
``worker`` (what runs on a worker), ``store`` (:class:`ResultStore`), ``versions`` (code version,
canonical jobs, store keys), ``progress``, ``options``, ``errors``.

Back-ends (:func:`make_executor` builds them from CLI-like options):

``local``   :class:`LocalExecutor`: a :class:`concurrent.futures.ProcessPoolExecutor` with N
            worker processes (start method ``forkserver``: safe in a process that already runs
            threads, e.g. a Dask client), kept across ``map`` calls until ``close``; at most N jobs
            are handed to it at a time, so the jobs in flight are the jobs running; N = 1 runs
            every job in this process.
``dask``    :class:`DaskExecutor`: Dask's distributed scheduler. With an address (``tcp://host:8786``
            of a running ``dask scheduler`` with ``dask worker`` processes) it uses that cluster;
            without one it starts a :class:`distributed.LocalCluster` for the run (N worker
            processes, one thread each) and shuts it down afterwards. The dashboard address is
            printed.

The results do not depend on the back-end or the worker count: the executor passes each job
unchanged to ``fn`` and puts each result (exactly what ``fn`` returned, pickled in transit) at
its job's index.

Nothing is lost (``out_dir`` / ``store_dir``)
    Every result is stored when the client receives it, as ``OUT/.jobs/<hash>.pkl`` (a pickle of
    ``{"hash", "label", "fn", "job", "code_version", "result", ...}``, written to a temporary name
    and renamed). ``<hash>`` is a SHA-256 of: the function's qualified name; the job's fields
    (a canonical form of dataclasses, dicts, lists, floats by ``repr``, arrays by content — or the
    caller's ``keys``); the code version, i.e. :func:`environment_versions` (a hash of every source
    file of jetcub's packages, jetcub's and its dependencies' versions, Python's); and the robot
    URDF's content. A re-run of the same campaign (after Ctrl-C, a SIGKILL of the client, a lost
    worker or a dead scheduler) reuses every stored result and computes only the rest; any edited
    source file, dependency upgrade or robot change invalidates everything. Files named in a job
    (e.g. ``Job.controller_fmu``) enter the key by name, not content. The code version is read
    when the workers start (a local pool, a Dask connection) and every job compares it with its
    worker's own (see below): a source edited while a campaign runs stops it with
    :class:`WorkerEnvironmentError` rather than store results of two code versions under one.
    Results that are errors (``{"error": ...}``, from the job or from the executor) are never
    stored: a re-run tries them again. Stale entries are never deleted (remove ``OUT/.jobs``).

Failures become error results, never a hang or a dropped job
    ``{"error": "...", "traceback": "..."}`` — the shape :func:`verification.pipeline.campaign.run_job`
    returns for a job that raised, with the same identifying fields for a ``Job`` (group, key,
    scenario, controller, gains) plus ``"worker"`` (where it ran).

    * a job that raises: its exception and traceback (not retried: jobs are deterministic);
    * a job that runs longer than ``timeout`` seconds: the job runs in a thread of its worker; at
      the deadline the worker stops it (an asynchronous ``JobTimeout`` exception, which ends
      Python code) and returns an error with the job's stack at the deadline. A job stuck in C
      code that does not return within a grace period has its worker process killed (local pool)
      or restarted (Dask, through the worker's nanny), so the stuck thread goes too; jobs that were
      running beside it on the same pool are re-run. Not retried. In-process (``local``, N = 1)
      a stuck thread cannot be killed: a warning says so.
    * a worker process that dies mid-job (a crash, the OOM killer, SIGKILL): the job is re-run on
      another worker at most ``retries`` times, then becomes an error with the worker's message.
      Dask: the scheduler's ``allowed-failures`` (the LocalCluster started here gets ``retries``;
      an external ``dask scheduler`` keeps its own ``distributed.scheduler.allowed-failures``,
      default 3, which is printed) — Dask's task ``retries`` is also set, for failures outside
      the job (e.g. a worker that cannot unpickle it). Local pool: a broken pool is rebuilt; the
      jobs that were running are re-run one at a time until the one that kills its worker is
      identified (only it is charged an attempt).
    * the Dask scheduler or the connection to it is lost: :class:`SchedulerLostError` after
      every received result is stored; re-run to compute the rest.

Workers need jetcub and the same dependencies (Dask)
    Two ways: (1) the same environment on every worker machine: ``pip install`` the same checkout
    or wheel of jetcub (``pip wheel --no-deps . -w dist``) and the same dependency versions
    (``pip freeze`` on the client, ``pip install -r`` on the workers), then start
    ``dask worker tcp://SCHEDULER:8786 --nthreads 1``; (2) ship the wheel from the client:
    ``client.register_plugin(distributed.PipInstall(["/shared/dist/jetcub-0.1.0-py3-none-any.whl"],
    restart_workers=True))`` (the dependencies must already be there: DART and pinocchio are
    binary wheels). ``client.upload_file`` of a zip does not work for jetcub: the robot model
    reads its own source file (``verification.robot.urdf.urdf_path``), which a zip import cannot. Either
    way, :class:`DaskExecutor` checks at connect time that every worker has the client's
    :func:`environment_versions` (jetcub's version and source hash, numpy, dartpy, pin, osqp,
    scipy, fmpy, pythonfmu, dask, distributed, Python) — :func:`check_worker_versions`, through
    ``client.run`` — and raises :class:`WorkerEnvironmentError` naming the worker and every
    mismatching package otherwise; each job re-checks on its worker (a worker that joins later).
    Files a job writes (``Job.save``: trace ``.npz``) land on the worker's file system: with
    workers on other machines the output directory must be shared (the same path everywhere).

Progress (``progress=``)
    A callable receiving a :class:`CampaignProgress` (done/total, cached, running, failed,
    elapsed, ETA, last finished job) after each start and finish and about once a second;
    :class:`ProgressLine` prints it as one line on stderr, updated in place on a TTY, one plain
    line per finished job otherwise.
"""

from verification.pipeline.executor.base import (
                                                   DEFAULT_RETRIES,
                                                   DEFAULT_TIMEOUT,
                                                   CampaignStats,
                                                   Executor,
)
from verification.pipeline.executor.dask_cluster import (
                                                   QUIET_DASK,
                                                   DaskExecutor,
                                                   check_worker_versions,
)
from verification.pipeline.executor.errors import (
                                                   ExecutorError,
                                                   ExecutorOptionError,
                                                   JobFailedError,
                                                   JobTimeout,
                                                   OptionError,
                                                   SchedulerLostError,
                                                   SchedulerUnreachableError,
                                                   WorkerEnvironmentError,
)
from verification.pipeline.executor.local import LocalExecutor
from verification.pipeline.executor.options import (
                                                   add_executor_arguments,
                                                   default_jobs,
                                                   executor_from_args,
                                                   make_executor,
)
from verification.pipeline.executor.progress import CampaignProgress, ProgressLine
from verification.pipeline.executor.store import ResultStore, saved_files_exist
from verification.pipeline.executor.versions import (
                                                   canonical,
                                                   code_version,
                                                   environment_versions,
                                                   job_key,
                                                   source_digest,
                                                   urdf_digest,
)
from verification.pipeline.executor.worker import error_result

__all__ = [
    "DEFAULT_RETRIES",
    "DEFAULT_TIMEOUT",
    "QUIET_DASK",
    "CampaignProgress",
    "CampaignStats",
    "DaskExecutor",
    "Executor",
    "ExecutorError",
    "ExecutorOptionError",
    "JobFailedError",
    "JobTimeout",
    "LocalExecutor",
    "OptionError",
    "ProgressLine",
    "ResultStore",
    "SchedulerLostError",
    "SchedulerUnreachableError",
    "WorkerEnvironmentError",
    "add_executor_arguments",
    "canonical",
    "check_worker_versions",
    "code_version",
    "default_jobs",
    "environment_versions",
    "error_result",
    "executor_from_args",
    "job_key",
    "make_executor",
    "saved_files_exist",
    "source_digest",
    "urdf_digest",
]
