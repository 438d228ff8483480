"""The local back-end: a process pool on this machine, or this process."""

from __future__ import annotations

import multiprocessing
import os
import signal
import traceback
from collections import deque
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from verification.pipeline.executor.base import _TICK, Executor, _Item
from verification.pipeline.executor.progress import _Tracker
from verification.pipeline.executor.versions import environment_versions
from verification.pipeline.executor.worker import _died, _execute


class LocalExecutor(Executor):
    """This machine: a process pool of ``workers`` processes, or this process when ``workers`` = 1."""

    name = "local"

    def __init__(self, workers: int = 1, *, mp_context: str | None = None, **kw: Any):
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

    def _run(self, fn: Callable, items: list[_Item], deliver: Callable[[_Item, dict], None], tracker: _Tracker,
             env: dict[str, str]) -> None:
        if self.workers == 1:
            for it in items:
                tracker.started(it.index)
                envelope = _execute(fn, it.job, self.timeout, index=it.index)
                if envelope.get("stuck"):
                    self.log(f"warning: {it.label} timed out and its thread could not be stopped: it keeps running in "
                             "this process (use 2 or more workers to have such jobs' processes killed)")
                deliver(it, envelope)
            return
        self._run_pool(fn, items, deliver, tracker, env)

    def _run_pool(self, fn: Callable, items: list[_Item], deliver: Callable[[_Item, dict], None], tracker: _Tracker,
                  expected: dict[str, str]) -> None:
        ctx = multiprocessing.get_context(self.mp_context)
        todo: deque[_Item] = deque(items)
        suspects: deque[_Item] = deque()  # were running when a worker died: re-run one at a time
        attempts: dict[str, int] = {}
        inflight: dict[Future, _Item] = {}

        def submit(pool: ProcessPoolExecutor, it: _Item) -> None:
            inflight[pool.submit(_execute, fn, it.job, self.timeout, expected, None, it.index)] = it
            tracker.started(it.index)

        try:
            while todo or suspects or inflight:
                if self._pool is None:
                    self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
                pool = self._pool
                broken: list[_Item] = []
                kill: list[int] = []
                try:
                    if suspects:
                        if not inflight:
                            submit(pool, suspects.popleft())
                    else:
                        while todo and len(inflight) < self.workers:
                            submit(pool, todo.popleft())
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
                if broken or kill:
                    self._recover(pool, inflight, broken, kill, deliver)
                    self._requeue(broken, bool(kill), todo, suspects, attempts, deliver)
        except BaseException:  # Ctrl-C, a worker environment error: stop, drop the queued jobs
            live, self._pool = self._pool, None
            if live is not None:
                live.shutdown(wait=False, cancel_futures=True)
            raise

    def _recover(self, pool: ProcessPoolExecutor, inflight: dict[Future, _Item], broken: list[_Item],
                 kill: list[int], deliver: Callable[[_Item, dict], None]) -> None:
        """The pool is (or is about to be) broken: kill the stuck workers ``kill``, collect every
        in-flight job (the ones lost with the pool join ``broken``), drop the pool."""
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
                probe.append(pool.submit(int, 0))
            except BrokenProcessPool:
                pass
        rest, _ = wait_futures(list(inflight) + probe, timeout=60)
        for f in list(inflight):
            it = inflight.pop(f)
            env = self._envelope(f, it, broken) if f in rest else _died("the pool did not answer")
            if env is not None:
                deliver(it, env)
        pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None

    def _requeue(self, broken: list[_Item], killed: bool, todo: deque[_Item], suspects: deque[_Item],
                 attempts: dict[str, int], deliver: Callable[[_Item, dict], None]) -> None:
        """Queue again the jobs ``broken`` lost with the pool: after a kill of stuck workers all of
        them; one that ran alone is a suspect (given up after ``retries`` re-runs); several are
        re-run one at a time."""
        if killed:  # we killed a stuck worker: the others were innocent, run them again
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

    @staticmethod
    def _envelope(f: Future, it: _Item, broken: list[_Item]) -> dict | None:
        try:
            return f.result()
        except BrokenProcessPool:
            broken.append(it)
            return None
        except Exception as exc:  # noqa: BLE001 - e.g. the job or its result could not be pickled
            return {"ok": False, "kind": "raised", "where": "local pool", "pid": None,
                    "message": f"the job could not be run in a worker process: {type(exc).__name__}: {exc}",
                    "traceback": "".join(traceback.format_exception(exc))}
