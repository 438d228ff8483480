"""The local back-end: a process pool on this machine, or this process."""

from __future__ import annotations

import multiprocessing
import os
import signal
import traceback
from collections import deque
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from concurrent.futures.process import BrokenProcessPool

from verification.pipeline.executor.base import _TICK, Executor, _Item
from verification.pipeline.executor.versions import environment_versions
from verification.pipeline.executor.worker import _died, _execute


class LocalExecutor(Executor):
    """This machine: a process pool of ``workers`` processes, or this process when ``workers`` = 1."""

    name = "local"

    def __init__(self, workers: int = 1, *, mp_context: str | None = None, **kw):
        super().__init__(**kw)
        if not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        self.workers = workers
        methods = multiprocessing.get_all_start_methods()
        self.mp_context = mp_context or ("forkserver" if "forkserver" in methods else "spawn")
        self._pool: ProcessPoolExecutor | None = None  # kept across maps, rebuilt when a worker dies
        self._env: dict[str, str] = {}

    def _environment(self) -> dict[str, str]:
        """Read when the pool starts (its processes import jetcub then), kept while it lives."""
        if self._pool is None or not self._env:
            self._env = environment_versions()
        return self._env

    def close(self) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            try:  # a worker that died while idle: make the pool notice it first (see _run_pool)
                pool.submit(int, 0).result(timeout=30)
            except Exception:  # noqa: BLE001, S110 - a broken pool is what the probe is for
                pass
            pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> str:
        return "local, this process" if self.workers == 1 else f"local, {self.workers} processes"

    def _run(self, fn, items, deliver, tracker, env) -> None:
        if self.workers == 1:
            for it in items:
                tracker.started(it.index)
                env = _execute(fn, it.job, self.timeout, index=it.index)
                if env.get("stuck"):
                    self.log(f"warning: {it.label} timed out and its thread could not be stopped: it keeps running in "
                             "this process (use 2 or more workers to have such jobs' processes killed)")
                deliver(it, env)
            return
        self._run_pool(fn, items, deliver, tracker, env)

    def _run_pool(self, fn, items, deliver, tracker, expected) -> None:
        ctx = multiprocessing.get_context(self.mp_context)
        todo: deque[_Item] = deque(items)
        suspects: deque[_Item] = deque()  # were running when a worker died: re-run one at a time
        attempts: dict[str, int] = {}
        inflight: dict = {}

        def submit(it: _Item) -> None:
            inflight[self._pool.submit(_execute, fn, it.job, self.timeout, expected, None, it.index)] = it
            tracker.started(it.index)

        try:
            while todo or suspects or inflight:
                if self._pool is None:
                    self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
                broken: list[_Item] = []
                kill: list[int] = []
                try:
                    if suspects:
                        if not inflight:
                            submit(suspects.popleft())
                    else:
                        while todo and len(inflight) < self.workers:
                            submit(todo.popleft())
                except BrokenProcessPool:
                    pass  # collected below with the in-flight jobs
                done, _ = wait_futures(list(inflight), timeout=_TICK, return_when=FIRST_COMPLETED)
                tracker.tick()
                for f in done:
                    it = inflight.pop(f)
                    env = self._envelope(f, it, broken)
                    if env is not None:
                        if env.get("stuck") and env.get("pid"):
                            kill.append(env["pid"])
                            self.log(f"{it.label}: timed out and stuck; killing its worker process {env['pid']}")
                        deliver(it, env)
                if not (broken or kill):
                    continue
                # the pool is (or is about to be) broken: kill stuck workers, collect every in-flight job
                probe = []
                for pid in kill:
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                if kill:
                    # an idle worker dies holding the pool's queue lock; if nothing is in flight the pool
                    # may not notice before shutdown and then waits forever for its other workers: a probe
                    # job makes it notice (it fails with BrokenProcessPool) and terminate them
                    try:
                        probe.append(self._pool.submit(int, 0))
                    except BrokenProcessPool:
                        pass
                rest, _ = wait_futures(list(inflight) + probe, timeout=60)
                for f in list(inflight):
                    it = inflight.pop(f)
                    env = self._envelope(f, it, broken) if f in rest else _died("the pool did not answer")
                    if env is not None:
                        deliver(it, env)
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
                if kill:  # we killed a stuck worker: the others were innocent, run them again
                    todo.extendleft(reversed(broken))
                elif len(broken) == 1:  # it ran alone (or was the only one running): it killed its worker
                    it = broken[0]
                    attempts[it.hash] = attempts.get(it.hash, 0) + 1
                    if attempts[it.hash] > self.retries:
                        deliver(it, _died(f"the worker process running the job alone died {attempts[it.hash]} times "
                                          f"(retries = {self.retries}): a crash, the OOM killer or a signal "
                                          "(concurrent.futures: BrokenProcessPool)", "local pool"))
                    else:
                        self.stats.retried += 1
                        self.log(f"{it.label}: its worker process died; re-running it "
                                 f"({attempts[it.hash]}/{self.retries})")
                        suspects.appendleft(it)
                elif broken:
                    self.log(f"a worker process died while {len(broken)} jobs were running; re-running them one at "
                             "a time")
                    suspects.extend(broken)
        except BaseException:  # Ctrl-C, a worker environment error: stop, drop the queued jobs
            pool, self._pool = self._pool, None
            if pool is not None:
                pool.shutdown(wait=False, cancel_futures=True)
            raise

    @staticmethod
    def _envelope(f, it: _Item, broken: list) -> dict | None:
        try:
            return f.result()
        except BrokenProcessPool:
            broken.append(it)
            return None
        except Exception as exc:  # noqa: BLE001 - e.g. the job or its result could not be pickled
            return {"ok": False, "kind": "raised", "where": "local pool", "pid": None,
                    "message": f"the job could not be run in a worker process: {type(exc).__name__}: {exc}",
                    "traceback": "".join(traceback.format_exception(exc))}
