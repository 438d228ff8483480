"""The Dask back-end: an existing ``dask scheduler`` or a LocalCluster started for the run."""

from __future__ import annotations

import queue
import time
import traceback
import uuid
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Self

from verification.pipeline.executor.base import _TICK, Executor, _Item
from verification.pipeline.executor.errors import (
    ExecutorError,
    SchedulerLostError,
    SchedulerUnreachableError,
    WorkerEnvironmentError,
)
from verification.pipeline.executor.progress import _Tracker
from verification.pipeline.executor.versions import environment_versions
from verification.pipeline.executor.worker import _died, _execute

if TYPE_CHECKING:
    from distributed import Client, Future, LocalCluster

#: Dask settings of the LocalCluster started here: an idle LocalCluster of 2 workers takes ~10 % of a
#: core with Dask's defaults (statistical profiler at 100 Hz, event-loop ticks every 20 ms, memory
#: and system monitors at 100/500 ms), ~2 % with these — on 2 cores that is the difference between
#: ~1.15x and ~1.05x the local pool's time. The dashboard's profile page stays empty. For
#: ``dask worker`` processes the same keys can be set in their Dask config (e.g.
#: ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``).
QUIET_DASK = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "500ms",
              "distributed.worker.memory.monitor-interval": "1s", "distributed.admin.system-monitor.interval": "2s"}



def _remote_versions() -> Callable[[], dict]:
    """A function that reports a worker's environment, pickled by value (it is nested), so that it
    runs on a worker even where jetcub cannot be imported. The worker reads it once (the value its
    jobs compare with later): the check at connect time and the jobs see the same sources."""

    def collect() -> dict:
        import platform as _platform

        try:
            from verification.pipeline.executor.versions import _worker_environment as _env
        except Exception as exc:  # noqa: BLE001 - reported as the mismatch
            return {"python": _platform.python_version(), "jetcub": f"not importable ({type(exc).__name__}: {exc})"}
        return _env()

    return collect


def check_worker_versions(client: Client, expected: dict[str, str] | None = None) -> dict[str, dict[str, str]]:
    """Collect every worker's :func:`environment_versions` with ``client.run`` and compare it with
    ``expected`` (default: the client's own; only the keys of ``expected`` are compared). Returns
    ``{worker: versions}``; raises :class:`WorkerEnvironmentError` naming each worker and package
    that differ, or a worker that could not answer."""
    expected = environment_versions() if expected is None else dict(expected)
    got = client.run(_remote_versions(), on_error="return")
    problems = []
    for w in sorted(got):
        v = got[w]
        if isinstance(v, BaseException):
            problems.append((w, "(the version check)", "a report", f"{type(v).__name__}: {v}"))
            continue
        problems += [(w, k, e, v.get(k, "not reported")) for k, e in expected.items() if v.get(k) != e]
    if problems:
        raise WorkerEnvironmentError(problems)
    return got


class DaskExecutor(Executor):
    """Dask's distributed scheduler: an existing one at ``scheduler`` (``tcp://host:port``), or a
    :class:`distributed.LocalCluster` of ``workers`` processes (one thread each) started here."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int = 2, *, connect_timeout: float = 30.0,
                 **kw: Any):
        super().__init__(**kw)
        if not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        self.scheduler, self.workers, self.connect_timeout = scheduler, workers, connect_timeout
        self.client: Client | None = None
        self.cluster: LocalCluster | None = None
        self._env: dict[str, str] = {}

    def describe(self) -> str:
        where = self.scheduler or f"LocalCluster of {self.workers} processes"
        n = len(self.client.scheduler_info()["workers"]) if self.client is not None else "?"
        return f"dask, {where}, {n} workers"

    def start(self) -> Self:
        if self.client is not None:
            return self
        from distributed import Client, LocalCluster

        try:
            if self.scheduler:
                try:
                    self.client = Client(self.scheduler, timeout=self.connect_timeout, set_as_default=False)
                except (OSError, TimeoutError) as exc:
                    raise SchedulerUnreachableError(f"--scheduler {self.scheduler}: cannot connect to the Dask "
                                                    f"scheduler at {self.scheduler!r} within "
                                                    f"{self.connect_timeout:g} s ({type(exc).__name__}: {exc}); is "
                                                    "`dask scheduler` running there?") from exc
                try:
                    self.client.wait_for_workers(1, timeout=self.connect_timeout)
                except TimeoutError as exc:
                    raise SchedulerUnreachableError(f"--scheduler {self.scheduler}: no Dask worker joined the "
                                                    f"scheduler at {self.scheduler} within "
                                                    f"{self.connect_timeout:g} s: start `dask worker {self.scheduler} "
                                                    "--nthreads 1` on each worker machine") from exc
                try:
                    allowed = self.client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.allowed_failures)
                except Exception:  # noqa: BLE001 - e.g. a scheduler that refuses pickled functions
                    allowed = self.retries
                if allowed != self.retries:
                    self.log(f"note: the scheduler re-runs a job whose worker died up to {allowed} times (its "
                             f"distributed.scheduler.allowed-failures), not {self.retries}")
            else:
                import dask

                with dask.config.set(QUIET_DASK):
                    self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                                host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                                scheduler_kwargs={"allowed_failures": self.retries})
                    self.client = Client(self.cluster, set_as_default=False)
            self._env = environment_versions()
            expected = self._env if self.expected_versions is None else self.expected_versions
            versions = check_worker_versions(self.client, expected)
            services = self.client.scheduler_info().get("services", {})
            dash = self.client.dashboard_link if "dashboard" in services else "none (the scheduler serves none)"
            self.log(f"Dask: {len(versions)} worker(s) at {self.client.scheduler.address}; dashboard: {dash}")
        except BaseException:
            self.close()
            raise
        return self

    def _environment(self) -> dict[str, str]:
        """The environment read when the workers were checked (they live as long as the client)."""
        return self._env

    def close(self) -> None:
        client, cluster = self.client, self.cluster
        self.client = self.cluster = None
        for what in (client, cluster):
            if what is not None:
                try:
                    what.close()
                except Exception as exc:  # noqa: BLE001 - closing is best effort; say so
                    self.log(f"closing the Dask {type(what).__name__} failed: {type(exc).__name__}: {exc}")

    def _run(self, fn: Callable, items: list[_Item], deliver: Callable[[_Item, dict], None], tracker: _Tracker,
             env: dict[str, str]) -> None:
        client = self.client
        if client is None:
            raise ExecutorError("the Dask executor is not started (start() connects it)")
        run = uuid.uuid4().hex[:8]
        topic = f"jetcub-executor-{run}"
        news: queue.Queue = queue.Queue()
        by_index = {it.index: it for it in items}
        client.subscribe_topic(topic, lambda event: news.put(("start", event[1].get("i"))))
        futures: dict = {}
        finished: set[int] = set()
        starts: dict[int, int] = {}  # start events per job: more than one = re-runs after a worker died
        no_workers_since: float | None = None
        try:
            for rank, it in enumerate(items):
                slug = "".join(c if c.isalnum() or c in "-_." else "-" for c in it.label)[:48]
                f = client.submit(_execute, fn, it.job, self.timeout, env, topic, it.index,
                                  key=f"jetcub-{slug}-{it.hash[:12]}-{run}", pure=False, retries=self.retries,
                                  priority=len(items) - rank)
                futures[f.key] = (f, it)
                f.add_done_callback(lambda fut: news.put(("done", fut.key)))
            remaining = set(futures)
            while remaining:
                try:
                    kind, x = news.get(timeout=_TICK)
                except queue.Empty:
                    tracker.tick()
                    no_workers_since = self._check_cluster(client, remaining, no_workers_since)
                    continue
                if kind == "start":
                    if x in by_index and x not in finished:
                        starts[x] = starts.get(x, 0) + 1
                        self.stats.retried += starts[x] > 1
                        tracker.started(x)
                    continue
                if x not in remaining:
                    continue
                f, it = futures[x]
                if f.status in ("lost", "pending"):  # its worker died before the result was fetched:
                    f.add_done_callback(lambda fut: news.put(("done", fut.key)))  # Dask recomputes it
                    continue
                remaining.discard(x)
                finished.add(it.index)
                outcome = self._outcome(f, x, remaining)
                if outcome.get("stuck"):
                    self._replace_worker(client, outcome["where"], it.label)
                deliver(it, outcome)
        except BaseException:
            live = [f for f, _ in futures.values() if not f.done()]
            if live and client.status == "running":
                try:
                    client.cancel(live)
                except Exception:  # noqa: BLE001, S110 - best effort on the way out: the original error matters
                    pass
            raise
        finally:
            try:
                client.unsubscribe_topic(topic)
            except Exception:  # noqa: BLE001, S110 - the client may be gone already
                pass

    def _check_cluster(self, client: Client, remaining: set, no_workers_since: float | None) -> float | None:
        """Between results: raise when the client lost its scheduler or no worker has been connected
        for ``connect_timeout``; return since when no worker is connected (None: some are)."""
        if client.status not in ("running", "connecting", "newly-created"):
            raise SchedulerLostError(self._lost(f"the Dask client is {client.status}", remaining)) from None
        if client.scheduler_info().get("workers"):
            return None
        if no_workers_since is None:
            return time.monotonic()
        if time.monotonic() - no_workers_since > self.connect_timeout:
            raise ExecutorError(self._lost(f"no worker has been connected for {self.connect_timeout:g} s",
                                           remaining, head="no Dask worker left")) from None
        return no_workers_since

    def _outcome(self, f: Future, x: str, remaining: set) -> dict:
        """The envelope of the done future ``f`` (key ``x``, just taken off ``remaining``): its
        result, a died/raised envelope for a job the workers could not run; raises
        :class:`SchedulerLostError` when the result cannot be had."""
        from distributed import KilledWorker

        if f.status == "finished":
            try:
                return f.result()
            except Exception as exc:  # the result could not be fetched
                raise SchedulerLostError(self._lost(f"fetching a result failed ({type(exc).__name__}: {exc})",
                                                    remaining | {x})) from exc
        if f.status == "error":
            err = f.exception()
            if isinstance(err, KilledWorker):
                return _died(f"the worker running the job died {err.allowed_failures + 1} times, the last one "
                             f"{err.last_worker.address}: KilledWorker: {err}", err.last_worker.address)
            tb = "".join(traceback.format_exception(type(err), err, f.traceback()))
            return {"ok": False, "kind": "raised", "where": "dask", "pid": None, "traceback": tb,
                    "message": f"the job could not be run on a Dask worker: {type(err).__name__}: {err}"}
        # cancelled: the scheduler is gone (or dropped the job)
        raise SchedulerLostError(self._lost(f"the client's connection ended (a job's future is "
                                            f"{f.status!r})", remaining | {x}))

    def _lost(self, why: str, remaining: set, head: str = "lost the Dask scheduler") -> str:
        where = self.scheduler or "the LocalCluster"
        store = f"; the finished jobs are stored in {self.store.root}, re-run to compute the rest" if self.store else ""
        return f"{head} at {where}: {why}; {len(remaining)} job(s) unfinished{store}"

    def _replace_worker(self, client: Client, address: str, label: str) -> None:
        """Restart (through its nanny) a worker whose timed-out job's thread could not be stopped."""
        try:
            status = client.restart_workers([address], timeout=60, raise_for_error=False)
            self.log(f"{label}: timed out and stuck; restarted its worker {address}: {status.get(address)}")
        except Exception as exc:  # noqa: BLE001 - e.g. a worker without a nanny
            self.log(f"warning: {label} timed out and is stuck on {address}, which could not be restarted "
                     f"({type(exc).__name__}: {exc}): that worker keeps running it")
