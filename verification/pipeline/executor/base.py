"""The executor interface (:class:`Executor`): store look-up, deduplication, progress and error
results around a back-end's ``_run``."""

from __future__ import annotations

import copy
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Self

from verification.pipeline.executor.errors import JobFailedError, WorkerEnvironmentError
from verification.pipeline.executor.progress import (
    CampaignProgress,
    ProgressLine,
    _Tracker,
)
from verification.pipeline.executor.store import ResultStore
from verification.pipeline.executor.versions import (
    code_version,
    environment_versions,
    function_name,
    job_key,
    urdf_digest,
)
from verification.pipeline.executor.worker import error_result

DEFAULT_TIMEOUT = 600.0  # [s] per job, for make_executor (the longest verify job, a 40 s chirp, takes ~15 s)
DEFAULT_RETRIES = 2  # re-runs of a job whose worker died
_TICK = 0.25  # [s] how often the client loop wakes up without news


@dataclass
class _Item:
    index: int  # the first job index with this hash
    hash: str
    job: Any
    label: str


@dataclass
class CampaignStats:
    """What the last :meth:`Executor.map` did."""

    total: int = 0
    stored: int = 0  # reused from the store
    computed: int = 0  # run now (the unique jobs not in the store)
    failed: int = 0  # error results
    store_failures: int = 0  # results that could not be written to the store
    retried: int = 0  # re-runs after a worker died (Dask: re-runs that the workers reported starting)
    seconds: float = 0.0
    label: str = "campaign"  # the campaign's name (progress line, provenance)

    def as_dict(self) -> dict:
        return {"label": self.label, "total": self.total, "stored": self.stored, "computed": self.computed,
                "failed": self.failed, "retried": self.retried, "store_failures": self.store_failures,
                "seconds": round(self.seconds, 3)}


def _label(job: Any, i: int) -> str:
    g, k = getattr(job, "group", None), getattr(job, "key", None)
    return f"{g} {k}" if g is not None and k is not None else f"job {i}"


class Executor:
    """Base class: :meth:`map` (store look-up, deduplication, progress, error results); the
    back-ends implement ``_run``. Use as a context manager (``close`` shuts everything down)."""

    name = "base"

    def __init__(self, *, timeout: float | None = None, retries: int = DEFAULT_RETRIES,
                 store_dir: str | os.PathLike | None = None, progress: Callable | bool = False,
                 log: Callable[[str], None] | None = None, urdf: str | os.PathLike | None = None,
                 expected_versions: dict[str, str] | None = None):
        if timeout is not None and not (timeout > 0):
            raise ValueError(f"timeout must be a positive number of seconds or None, got {timeout!r}")
        if not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries must be an integer >= 0, got {retries!r}")
        self.timeout, self.retries = timeout, retries
        self.store = ResultStore(store_dir) if store_dir is not None else None
        self.progress = ProgressLine() if progress is True else (progress or None)
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.urdf = urdf
        #: what the workers must report (None: this process's environment_versions(); {}: nothing)
        self.expected_versions = expected_versions
        self.stats = CampaignStats()
        #: every map's stats, in order (:meth:`provenance`)
        self.campaigns: list[CampaignStats] = []

    # lifecycle
    def start(self) -> Self:
        return self

    def close(self) -> None:
        pass

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> str:
        return self.name

    def provenance(self) -> dict:
        """What ran where: ``describe()``, every map's :class:`CampaignStats` (label, total, stored,
        computed, failed, retried, seconds) and their sums (JSON-able; for verdicts.json)."""
        keys = ("total", "stored", "computed", "failed", "retried", "store_failures")
        return {"executor": self.describe(), "store": None if self.store is None else str(self.store.root),
                "timeout_s": self.timeout, "retries": self.retries,
                "totals": {k: sum(getattr(c, k) for c in self.campaigns) for k in keys},
                "campaigns": [c.as_dict() for c in self.campaigns]}

    def _progress_for(self, label: str | None,
                      progress: Callable[[CampaignProgress], None] | bool | None
                      ) -> Callable[[CampaignProgress], None] | None:
        """The progress callback of one map: ``progress`` (True: a new ProgressLine named ``label``;
        False: none); None: the executor's — a fresh ProgressLine (on the same stream, named
        ``label``) when it is one, so that every campaign gets its own line."""
        if progress is True:
            return ProgressLine(label=label or "campaign")
        if progress is False:
            return None
        if progress is not None:
            return progress
        own = self.progress
        if isinstance(own, ProgressLine):
            return ProgressLine(own.stream, label=label or own.label, min_interval=own.min_interval)
        return own

    def mapper(self, label: str = "campaign", *, progress: Callable[[CampaignProgress], None] | bool | None = None,
               reusable: Callable[[Any, Any], bool] | None = None) -> Callable[[Callable, Iterable], list]:
        """A drop-in for the built-in ``map`` (``map_fn(fn, items) -> list``, e.g. the ``map_fn`` of
        verification.lemma1.checks's checks and of the searches) that runs on this executor:
        stored and resumable like :meth:`map`, one progress line per call named ``label``
        (``progress`` as :meth:`map`'s; None: the executor's choice). An error result (a job that raised, timed out or
        killed its worker) raises :class:`JobFailedError` naming the first one, as the built-in map
        would have raised."""

        def map_fn(fn: Callable, items: Iterable) -> list:
            results = self.map(fn, items, progress=progress, reusable=reusable, label=label)
            bad = [(i, r) for i, r in enumerate(results) if isinstance(r, dict) and "error" in r
                   and "traceback" in r]
            if bad:
                i, r = bad[0]
                raise JobFailedError(f"{label}: {len(bad)} of {len(results)} jobs failed; job {i} "
                                     f"({function_name(fn)}): {r['error']}\n{r.get('traceback', '')}".rstrip())
            return results

        return map_fn

    # the interface
    def map(self, fn: Callable, jobs: Iterable, *, keys: Sequence[str] | None = None,
            progress: Callable[[CampaignProgress], None] | bool | None = None,
            cost: Callable[[Any], float] | None = None,
            reusable: Callable[[Any, Any], bool] | None = None, label: str | None = None) -> list:
        """``[fn(job) for job in jobs]``, computed on this executor's workers, in job order.

        ``keys``: optional stable names of the jobs (one per job): they replace the job's fields in
        the store key and name the jobs in progress lines and errors. ``progress``: a callable
        receiving :class:`CampaignProgress` (None: the executor's, see :meth:`_progress_for`; True:
        a :class:`ProgressLine`; False: none). ``cost``: larger
        first (e.g. the simulated duration) for a better packing; the results' order is unchanged.
        ``reusable(job, result)``: whether a stored result may be reused (default: always; see
        :func:`saved_files_exist`). ``label``: the campaign's name in :attr:`campaigns` (and
        :meth:`provenance`). With a store, identical jobs are computed once."""
        jobs = list(jobs)
        if keys is not None:
            keys = [str(k) for k in keys]
            if len(keys) != len(jobs):
                raise ValueError(f"keys has {len(keys)} entries for {len(jobs)} jobs")
        cb = self._progress_for(label, progress)
        t0 = time.perf_counter()
        self.start()
        store = self.store
        env = self._environment()
        expected = dict(self.expected_versions) if self.expected_versions is not None else env
        if store is not None:
            cv, ud = code_version(env), urdf_digest(self.urdf)
            hashes = [job_key(fn, j, cv, ud, None if keys is None else keys[i]) for i, j in enumerate(jobs)]
        else:  # nothing stored: every job runs, no key needed
            cv, hashes = "", [f"job-{i}" for i in range(len(jobs))]
        labels = keys or [_label(j, i) for i, j in enumerate(jobs)]
        groups: dict[str, list[int]] = {}
        for i, h in enumerate(hashes):
            groups.setdefault(h, []).append(i)
        tracker = _Tracker(len(jobs), cb)
        stats = self.stats = CampaignStats(total=len(jobs), label=label or getattr(cb, "label", None) or "campaign")
        self.campaigns.append(stats)
        results: list = [None] * len(jobs)
        todo = self._reuse_stored(jobs, labels, groups, results, tracker, reusable)
        if cost is not None:
            todo.sort(key=lambda it: -cost(it.job))
        stats.computed = len(todo)
        tracker.emit()
        if todo:
            self._run(fn, todo, self._deliverer(fn, cv, groups, results, tracker), tracker, expected)
        stats.seconds = time.perf_counter() - t0
        tracker.emit(finished=True)
        return results

    def _reuse_stored(self, jobs: list, labels: Sequence[str], groups: dict[str, list[int]], results: list,
                      tracker: _Tracker, reusable: Callable[[Any, Any], bool] | None) -> list[_Item]:
        """Fill ``results`` with the stored results of ``groups`` (hash -> job indices) that may be
        reused; return the groups still to compute, one :class:`_Item` each, in group order."""
        store, stats = self.store, self.stats
        todo: list[_Item] = []
        for h, idxs in groups.items():
            i0 = idxs[0]
            found, value = store.get(h) if store is not None else (False, None)
            if found and (reusable is None or reusable(jobs[i0], value)):
                for n, i in enumerate(idxs):
                    results[i] = value if n == 0 else copy.deepcopy(value)
                tracker.done += len(idxs)
                tracker.cached += len(idxs)
                stats.stored += len(idxs)
            else:
                todo.append(_Item(i0, h, jobs[i0], labels[i0]))
        return todo

    def _deliverer(self, fn: Callable, cv: str, groups: dict[str, list[int]], results: list,
                   tracker: _Tracker) -> Callable[[_Item, dict], None]:
        """The ``deliver(item, envelope)`` of one map: store the value (unless an error), put it at
        every index of its group, count it and emit the progress."""
        store, stats = self.store, self.stats

        def deliver(item: _Item, env: dict) -> None:
            if env.get("kind") == "environment":
                raise WorkerEnvironmentError([(env["where"], p, e, f) for p, e, f in env["problems"]])
            if env["ok"]:
                value = env["value"]
                if store is not None and not (isinstance(value, dict) and "error" in value):
                    try:
                        store.put(item.hash, value, label=item.label, fn=function_name(fn),
                                  job=repr(item.job)[:4000], code_version=cv, seconds=env.get("seconds"),
                                  worker=env.get("where"))
                    except Exception as exc:  # noqa: BLE001 - the campaign goes on; only resuming suffers
                        stats.store_failures += 1
                        if stats.store_failures == 1:
                            self.log(f"warning: cannot store results in {store.root} ({type(exc).__name__}: {exc}): "
                                     "the campaign goes on, but an interrupted run will compute them again")
            else:
                value = error_result(item.job, env["message"], env.get("traceback", ""), env.get("where"))
            failed = isinstance(value, dict) and "error" in value
            for n, i in enumerate(groups[item.hash]):
                results[i] = value if n == 0 else copy.deepcopy(value)
            n = len(groups[item.hash])
            tracker.done += n
            tracker.failed += n if failed else 0
            stats.failed += n if failed else 0
            tracker.running.discard(item.index)
            tracker.last = item.label
            tracker.emit()

        return deliver

    def _environment(self) -> dict[str, str]:
        """The environment the workers of this map run (store keys, worker checks): read now, as a
        local pool's processes start with this map."""
        return environment_versions()

    def _run(self, fn: Callable, items: list[_Item], deliver: Callable[[_Item, dict], None], tracker: _Tracker,
             env: dict[str, str]) -> None:
        """Run every item; ``deliver(item, envelope)`` each outcome; workers compare their
        environment with ``env`` (the one the store keys are made of)."""
        raise NotImplementedError
