"""One way to run a campaign of independent jobs, on this machine or on a Dask cluster, resumably.

A campaign is a list of independent jobs with picklable inputs and outputs (``jetcub verify``'s
closed-loop runs: :func:`verification.pipeline.campaign.run_job` over :class:`verification.pipeline.campaign.Job`).
Every back-end has the same interface and returns the results in job order::

    with make_executor(executor="local", jobs=2, out_dir="out/verify") as ex:
        results = ex.map(run_job, jobs, progress=ProgressLine())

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
    reads its own source file (``verification.robot.description.urdf_path``), which a zip import cannot. Either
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

from __future__ import annotations

import copy
import ctypes
import dataclasses
import hashlib
import json
import math
import multiprocessing
import os
import pickle
import platform
import queue
import signal
import sys
import threading
import time
import traceback
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from importlib import metadata
from importlib.util import find_spec
from pathlib import Path
from typing import Any, Self

#: the distributions whose versions must match between the client and every worker
VERSION_PACKAGES = ("jetcub", "numpy", "dartpy", "pin", "osqp", "scipy", "fmpy", "pythonfmu", "dask", "distributed")
#: jetcub's top-level packages when the distribution's metadata does not list them
_PACKAGES_FALLBACK = ("plant", "controller", "fmus", "verification", "reports")
#: source files that make up the code version (everything else, e.g. built FMUs, is ignored)
SOURCE_SUFFIXES = (".py", ".c", ".h", ".js", ".css", ".json", ".toml")
_SKIP_DIRS = ("__pycache__", "build")
DEFAULT_TIMEOUT = 600.0  # [s] per job, for make_executor (the longest verify job, a 40 s chirp, takes ~15 s)
DEFAULT_RETRIES = 2  # re-runs of a job whose worker died
STOP_GRACE = 2.0  # [s] a timed-out job gets this long to end after JobTimeout, then its worker goes
_TICK = 0.25  # [s] how often the client loop wakes up without news
STORE_FORMAT = "jetcub-job/1"
#: Dask settings of the LocalCluster started here: an idle LocalCluster of 2 workers takes ~10 % of a
#: core with Dask's defaults (statistical profiler at 100 Hz, event-loop ticks every 20 ms, memory
#: and system monitors at 100/500 ms), ~2 % with these — on 2 cores that is the difference between
#: ~1.15x and ~1.05x the local pool's time. The dashboard's profile page stays empty. For
#: ``dask worker`` processes the same keys can be set in their Dask config (e.g.
#: ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``).
QUIET_DASK = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "500ms",
              "distributed.worker.memory.monitor-interval": "1s", "distributed.admin.system-monitor.interval": "2s"}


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
            "jetcub sources and package versions; see verification/pipeline/executor.py):\n" + "\n".join(lines) + hint)


class SchedulerLostError(ExecutorError):
    """The Dask scheduler (or the connection to it) went away mid-campaign."""


class JobTimeout(Exception):
    """Raised inside a job that exceeded its time limit."""


# --- code version, environment, keys ----------------------------------------------------------

def package_names() -> tuple[str, ...]:
    """jetcub's top-level packages (from the installed distribution's metadata)."""
    try:
        text = metadata.distribution("jetcub").read_text("top_level.txt")
    except metadata.PackageNotFoundError:
        text = None
    names = tuple(sorted(n.strip() for n in (text or "").split() if n.strip()))
    return names or _PACKAGES_FALLBACK


def package_dirs() -> dict[str, Path]:
    """Where this interpreter imports each of jetcub's packages from (without importing them)."""
    out = {}
    for name in package_names():
        spec = find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            out[name] = Path(next(iter(spec.submodule_search_locations)))
    return out


def source_digest(dirs: dict[str, Path] | None = None) -> str:
    """SHA-256 over every source file (``SOURCE_SUFFIXES``) of jetcub's packages: relative path and
    bytes, in a fixed order; ``__pycache__``, ``build`` and hidden folders are skipped. Any edit of a
    source file changes it; where the packages are installed does not."""
    dirs = package_dirs() if dirs is None else dirs
    h = hashlib.sha256()
    for name in sorted(dirs):
        root = dirs[name]
        for path in sorted(root.rglob("*")):
            rel = path.relative_to(root)
            if (not path.is_file() or path.suffix not in SOURCE_SUFFIXES
                    or any(p in _SKIP_DIRS or p.startswith(".") for p in rel.parts[:-1])):
                continue
            data = path.read_bytes()
            h.update(f"{name}/{rel.as_posix()}\0{len(data)}\0".encode())
            h.update(data)
    return h.hexdigest()


def environment_versions() -> dict[str, str]:
    """What must be equal on the client and every worker: Python's version, each of
    ``VERSION_PACKAGES`` (``importlib.metadata``; "not installed" when absent) and
    ``"jetcub sources"`` (:func:`source_digest`)."""
    out = {"python": platform.python_version()}
    for p in VERSION_PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = "not installed"
    out["jetcub sources"] = source_digest()
    return out


_WORKER_ENV: dict | None = None


def _worker_environment() -> dict[str, str]:
    """environment_versions(), computed once per worker process."""
    global _WORKER_ENV
    if _WORKER_ENV is None:
        _WORKER_ENV = environment_versions()
    return _WORKER_ENV


def code_version(env: dict[str, str] | None = None) -> str:
    """A short hash of :func:`environment_versions` (the sources and every version)."""
    env = environment_versions() if env is None else env
    return hashlib.sha256(json.dumps(env, sort_keys=True).encode()).hexdigest()[:20]


def urdf_digest(path: str | os.PathLike | None = None) -> str:
    """SHA-256 of the robot URDF's content (default: the generated default robot)."""
    if path is None:
        from verification.robot.description import urdf_path

        path = urdf_path()
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def canonical(obj: Any) -> Any:
    """A JSON-able form of a job that is equal for equal jobs on every machine and Python run:
    dataclasses by type and fields, dicts by sorted items, floats by repr, arrays by content."""
    import numpy as np

    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return {"int": str(obj)}
    if isinstance(obj, float):
        return {"float": repr(obj)}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"dataclass": f"{type(obj).__module__}.{type(obj).__qualname__}",
                "fields": {f.name: canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if isinstance(obj, dict):
        items = [(json.dumps(canonical(k), sort_keys=True), canonical(v)) for k, v in obj.items()]
        return {"dict": sorted(items, key=lambda kv: kv[0])}
    if isinstance(obj, (list, tuple)):
        return {type(obj).__name__: [canonical(v) for v in obj]}
    if isinstance(obj, os.PathLike):
        return {"path": os.fspath(obj)}
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {"ndarray": [str(a.dtype), list(a.shape), hashlib.sha256(a.tobytes()).hexdigest()]}
    if isinstance(obj, np.generic):
        return {"numpy": [str(obj.dtype), repr(obj.item())]}
    text = repr(obj)
    if " at 0x" in text:
        raise ValueError(f"cannot derive a cache key from a {type(obj).__qualname__} (its repr {text[:60]!r} names a "
                         "memory address): make it a dataclass or pass keys=[...] to map()")
    return {"repr": [f"{type(obj).__module__}.{type(obj).__qualname__}", text]}


def function_name(fn: Callable) -> str:
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}"


def job_key(fn: Callable, job: Any, code: str, urdf: str, key: str | None = None) -> str:
    """The store key of ``fn(job)``: a hash of the function's name, the job (or the caller's
    ``key``), the code version and the URDF digest."""
    payload = {"fn": function_name(fn), "job": canonical(job) if key is None else {"key": str(key)},
               "code": code, "urdf": urdf}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:32]


# --- the store -------------------------------------------------------------------------------

class ResultStore:
    """The results of finished jobs, one pickle per job under ``root`` (``OUT/.jobs``)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)

    def path(self, h: str) -> Path:
        return self.root / f"{h}.pkl"

    def get(self, h: str) -> tuple[bool, Any]:
        """``(True, result)`` for a stored job, ``(False, None)`` otherwise (an unreadable file
        counts as absent: it is recomputed and overwritten)."""
        p = self.path(h)
        try:
            with open(p, "rb") as f:
                rec = pickle.load(f)
        except FileNotFoundError:
            return False, None
        except Exception as exc:  # noqa: BLE001 - a damaged entry is recomputed
            print(f"jetcub executor: ignoring the unreadable stored result {p} ({type(exc).__name__}: {exc})",
                  file=sys.stderr)
            return False, None
        if not isinstance(rec, dict) or rec.get("format") != STORE_FORMAT or rec.get("hash") != h:
            return False, None
        return True, rec["result"]

    def put(self, h: str, result: Any, **meta) -> Path:
        from reports._atomic import atomic_write_bytes

        rec = {"format": STORE_FORMAT, "hash": h, **meta, "stored": time.time(), "result": result}
        return atomic_write_bytes(self.path(h), pickle.dumps(rec, protocol=pickle.HIGHEST_PROTOCOL))

    def hashes(self) -> set[str]:
        return {p.stem for p in self.root.glob("*.pkl")} if self.root.is_dir() else set()


def saved_files_exist(job: Any, result: Any) -> bool:
    """A ``reusable`` check for :func:`verification.pipeline.campaign.run_job` results: a stored result that
    names a trace file is reused only while that file exists."""
    return not (isinstance(result, dict) and result.get("trace")) or Path(result["trace"]).is_file()


# --- what runs on a worker -------------------------------------------------------------------

def _where() -> str:
    if "distributed" in sys.modules:  # a Dask worker (a pool process need not import distributed)
        try:
            return sys.modules["distributed"].get_worker().address
        except ValueError:
            pass
    return f"{platform.node()} pid {os.getpid()}"


def _async_raise(thread_id: int, exc_type: type[BaseException]) -> None:
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), ctypes.py_object(exc_type))


def _execute(fn: Callable, job: Any, timeout: float | None = None, expected: dict | None = None,
             topic: str | None = None, index: int = 0) -> dict:
    """Run ``fn(job)`` on a worker and wrap the outcome in an envelope: ``{"ok": True, "value"}`` or
    ``{"ok": False, "kind": "raised"|"timeout"|"environment", "message", "traceback"}``, with
    ``where``, ``pid``, ``seconds``; ``stuck`` when a timed-out job's thread could not be ended."""
    where, pid = _where(), os.getpid()
    if expected:
        env = _worker_environment()
        bad = [(k, v, env.get(k, "not reported")) for k, v in expected.items() if env.get(k) != v]
        if bad:
            return {"ok": False, "kind": "environment", "problems": bad, "where": where, "pid": pid,
                    "message": "the worker's environment differs from the client's", "traceback": ""}
    if topic:
        try:
            from distributed import get_worker

            get_worker().log_event(topic, {"i": index})
        except Exception:  # noqa: BLE001, S110 - progress information only, the job runs regardless
            pass
    t0 = time.perf_counter()
    box: dict = {}

    def call():
        try:
            box["value"] = fn(job)
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - in the envelope (JobTimeout too); Ctrl-C propagates
            box["error"] = f"{type(exc).__name__}: {exc}"
            box["traceback"] = traceback.format_exc()

    if timeout is None:
        call()
    else:
        th = threading.Thread(target=call, name=f"jetcub-job-{index}", daemon=True)
        th.start()
        try:
            th.join(timeout)
        except KeyboardInterrupt:  # in this process's main thread (local, 1 worker): stop the job too
            _async_raise(th.ident, KeyboardInterrupt)
            raise
        if th.is_alive():
            frame = sys._current_frames().get(th.ident)
            stack = "".join(traceback.format_stack(frame)) if frame is not None else ""
            _async_raise(th.ident, JobTimeout)
            th.join(STOP_GRACE)
            stuck = th.is_alive()
            return {"ok": False, "kind": "timeout", "where": where, "pid": pid, "stuck": stuck,
                    "seconds": time.perf_counter() - t0,
                    "message": f"JobTimeout: the job did not finish within its {timeout:g} s limit on {where} "
                               + ("(stuck in code that cannot be interrupted)" if stuck
                                  else "(stopped)"),
                    "traceback": "the job's stack at the deadline (most recent call last):\n" + stack}
    seconds = time.perf_counter() - t0
    if "error" in box or "value" not in box:
        return {"ok": False, "kind": "raised", "where": where, "pid": pid, "seconds": seconds,
                "message": box.get("error", "the job ended without a result"), "traceback": box.get("traceback", "")}
    return {"ok": True, "value": box["value"], "where": where, "pid": pid, "seconds": seconds}


def _died(message: str, where: str = "") -> dict:
    return {"ok": False, "kind": "died", "where": where, "pid": None, "message": message, "traceback": ""}


def error_result(job: Any, message: str, tb: str = "", where: str | None = None) -> dict:
    """The error result of a job: ``{"error", "traceback"}`` with, for a campaign ``Job``, the same
    identifying fields as :func:`verification.pipeline.campaign.run_job`'s, and ``"worker"``."""
    out: dict = {}
    try:
        from verification.pipeline.campaign import Job
    except ImportError:  # pragma: no cover - the package is incomplete
        Job = None
    if Job is not None and isinstance(job, Job):
        out = {"group": job.group, "key": job.key, "scenario": job.scenario, "controller": job.label or job.controller,
               "gains": job.gains}
    out.update(error=message, traceback=tb)
    if where:
        out["worker"] = where
    return out


# --- progress ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class CampaignProgress:
    """A snapshot of a running campaign (``done`` counts ``cached`` and ``failed`` jobs)."""

    total: int
    done: int
    cached: int
    running: int
    failed: int
    elapsed: float  # [s]
    eta: float | None  # [s] remaining, from the throughput so far; None before the first computed job
    last: str | None  # label of the job that finished last
    finished: bool

    def line(self, label: str = "campaign") -> str:
        if self.finished or self.done == self.total:
            eta = ""
        else:
            eta = ", ETA --" if self.eta is None else f", ETA {_fmt_s(self.eta)}"
        cached = f" ({self.cached} stored)" if self.cached else ""
        last = f"  [{self.last}]" if self.last and not self.finished else ""
        return (f"{label}: {self.done}/{self.total} done{cached}, {self.running} running, {self.failed} failed, "
                f"{_fmt_s(self.elapsed)}{eta}{last}")


def _fmt_s(s: float) -> str:
    s = max(0.0, s)
    return f"{s:.1f} s" if s < 60 else f"{int(s // 60)} min {int(s % 60):02d} s"


class ProgressLine:
    """Print :class:`CampaignProgress` on ``stream`` (stderr): one line rewritten in place on a TTY
    (at most ``min_interval`` apart), one plain line per finished job otherwise."""

    def __init__(self, stream=None, label: str = "campaign", min_interval: float = 0.2):
        self.stream = stream if stream is not None else sys.stderr
        self.label, self.min_interval = label, min_interval
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_t, self._last_done = -math.inf, -1

    def __call__(self, p: CampaignProgress) -> None:
        now = time.monotonic()
        if self.tty:
            if not p.finished and now - self._last_t < self.min_interval:
                return
            self.stream.write("\r" + p.line(self.label)[:200] + "\x1b[K" + ("\n" if p.finished else ""))
        else:
            if p.done == self._last_done and not p.finished:
                return
            if p.finished and p.done == self._last_done:
                return
            self.stream.write(p.line(self.label) + "\n")
        self._last_t, self._last_done = now, p.done
        self.stream.flush()


class _Tracker:
    def __init__(self, total: int, callback: Callable[[CampaignProgress], None] | None):
        self.total, self.callback = total, callback
        self.done = self.cached = self.failed = 0
        self.running: set = set()
        self.last: str | None = None
        self.t0 = time.perf_counter()
        self._last_tick = 0.0

    def snapshot(self, finished: bool = False) -> CampaignProgress:
        el = time.perf_counter() - self.t0
        computed = self.done - self.cached
        eta = (self.total - self.done) * el / computed if computed > 0 else None
        return CampaignProgress(self.total, self.done, self.cached, len(self.running), self.failed, el,
                                0.0 if finished else eta, self.last, finished)

    def emit(self, finished: bool = False) -> None:
        self._last_tick = time.perf_counter()
        if self.callback is not None:
            self.callback(self.snapshot(finished))

    def tick(self) -> None:
        if time.perf_counter() - self._last_tick >= 1.0:
            self.emit()

    def started(self, ident) -> None:
        if ident not in self.running:
            self.running.add(ident)
            self.emit()


# --- the executors -----------------------------------------------------------------------------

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

    # lifecycle
    def start(self) -> Self:
        return self

    def close(self) -> None:
        pass

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def describe(self) -> str:
        return self.name

    # the interface
    def map(self, fn: Callable, jobs: Iterable, *, keys: Sequence[str] | None = None,
            progress: Callable[[CampaignProgress], None] | bool | None = None,
            cost: Callable[[Any], float] | None = None,
            reusable: Callable[[Any, Any], bool] | None = None) -> list:
        """``[fn(job) for job in jobs]``, computed on this executor's workers, in job order.

        ``keys``: optional stable names of the jobs (one per job): they replace the job's fields in
        the store key and name the jobs in progress lines and errors. ``progress``: a callable
        receiving :class:`CampaignProgress` (None: the executor's; False: none). ``cost``: larger
        first (e.g. the simulated duration) for a better packing; the results' order is unchanged.
        ``reusable(job, result)``: whether a stored result may be reused (default: always; see
        :func:`saved_files_exist`). With a store, identical jobs are computed once."""
        jobs = list(jobs)
        if keys is not None:
            keys = [str(k) for k in keys]
            if len(keys) != len(jobs):
                raise ValueError(f"keys has {len(keys)} entries for {len(jobs)} jobs")
        cb = self.progress if progress is None else (ProgressLine() if progress is True else (progress or None))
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
        stats = self.stats = CampaignStats(total=len(jobs))
        results: list = [None] * len(jobs)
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
        if cost is not None:
            todo.sort(key=lambda it: -cost(it.job))
        stats.computed = len(todo)
        tracker.emit()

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

        if todo:
            self._run(fn, todo, deliver, tracker, expected)
        stats.seconds = time.perf_counter() - t0
        tracker.emit(finished=True)
        return results

    def _environment(self) -> dict[str, str]:
        """The environment the workers of this map run (store keys, worker checks): read now, as a
        local pool's processes start with this map."""
        return environment_versions()

    def _run(self, fn: Callable, items: list[_Item], deliver, tracker: _Tracker, env: dict) -> None:
        """Run every item; ``deliver(item, envelope)`` each outcome; workers compare their
        environment with ``env`` (the one the store keys are made of)."""
        raise NotImplementedError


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


def _remote_versions() -> Callable[[], dict]:
    """A function that reports a worker's environment, pickled by value (it is nested), so that it
    runs on a worker even where jetcub cannot be imported."""

    def collect() -> dict:
        import platform as _platform

        try:
            from verification.pipeline.executor import environment_versions as _env  # noqa: PLW0406 - on the worker
        except Exception as exc:  # noqa: BLE001 - reported as the mismatch
            return {"python": _platform.python_version(), "jetcub": f"not importable ({type(exc).__name__}: {exc})"}
        return _env()

    return collect


def check_worker_versions(client, expected: dict[str, str] | None = None) -> dict[str, dict[str, str]]:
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

    def __init__(self, scheduler: str | None = None, workers: int = 2, *, connect_timeout: float = 30.0, **kw):
        super().__init__(**kw)
        if not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        self.scheduler, self.workers, self.connect_timeout = scheduler, workers, connect_timeout
        self.client = None
        self.cluster = None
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
                    raise ExecutorError(f"cannot connect to the Dask scheduler at {self.scheduler!r} within "
                                        f"{self.connect_timeout:g} s ({type(exc).__name__}: {exc}); is "
                                        "`dask scheduler` running there?") from exc
                try:
                    self.client.wait_for_workers(1, timeout=self.connect_timeout)
                except TimeoutError as exc:
                    raise ExecutorError(f"no Dask worker joined the scheduler at {self.scheduler} within "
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

    def _run(self, fn, items, deliver, tracker, env) -> None:
        from distributed import KilledWorker

        client = self.client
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
                    if client.status not in ("running", "connecting", "newly-created"):
                        raise SchedulerLostError(self._lost(f"the Dask client is {client.status}", remaining))
                    if client.scheduler_info().get("workers"):
                        no_workers_since = None
                    elif no_workers_since is None:
                        no_workers_since = time.monotonic()
                    elif time.monotonic() - no_workers_since > self.connect_timeout:
                        raise ExecutorError(self._lost(f"no worker has been connected for {self.connect_timeout:g} s",
                                                       remaining, head="no Dask worker left"))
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
                if f.status == "finished":
                    try:
                        env = f.result()
                    except Exception as exc:  # the result could not be fetched
                        raise SchedulerLostError(self._lost(f"fetching a result failed ({type(exc).__name__}: {exc})",
                                                            remaining | {x})) from exc
                elif f.status == "error":
                    exc = f.exception()
                    if isinstance(exc, KilledWorker):
                        env = _died(f"the worker running the job died {exc.allowed_failures + 1} times, the last one "
                                    f"{exc.last_worker.address}: KilledWorker: {exc}", exc.last_worker.address)
                    else:
                        tb = "".join(traceback.format_exception(type(exc), exc, f.traceback()))
                        env = {"ok": False, "kind": "raised", "where": "dask", "pid": None, "traceback": tb,
                               "message": f"the job could not be run on a Dask worker: {type(exc).__name__}: {exc}"}
                else:  # cancelled: the scheduler is gone (or dropped the job)
                    raise SchedulerLostError(self._lost(f"the client's connection ended (a job's future is "
                                                        f"{f.status!r})", remaining | {x}))
                if env.get("stuck"):
                    self._replace_worker(env["where"], it.label)
                deliver(it, env)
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

    def _lost(self, why: str, remaining: set, head: str = "lost the Dask scheduler") -> str:
        where = self.scheduler or "the LocalCluster"
        store = f"; the finished jobs are stored in {self.store.root}, re-run to compute the rest" if self.store else ""
        return f"{head} at {where}: {why}; {len(remaining)} job(s) unfinished{store}"

    def _replace_worker(self, address: str, label: str) -> None:
        """Restart (through its nanny) a worker whose timed-out job's thread could not be stopped."""
        try:
            status = self.client.restart_workers([address], timeout=60, raise_for_error=False)
            self.log(f"{label}: timed out and stuck; restarted its worker {address}: {status.get(address)}")
        except Exception as exc:  # noqa: BLE001 - e.g. a worker without a nanny
            self.log(f"warning: {label} timed out and is stuck on {address}, which could not be restarted "
                     f"({type(exc).__name__}: {exc}): that worker keeps running it")


def make_executor(executor: str = "local", scheduler: str | None = None, jobs: int | None = None,
                  timeout: float | None = DEFAULT_TIMEOUT, retries: int = DEFAULT_RETRIES,
                  out_dir: str | os.PathLike | None = None, progress: Callable | bool = False,
                  log: Callable[[str], None] | None = None) -> Executor:
    """An executor from the command line's options: ``--executor local|dask``, ``--scheduler ADDR``
    (dask only; without it a LocalCluster of ``jobs`` processes), ``--jobs N`` (default: the cores,
    at most 8), ``timeout`` [s] per job (None: no limit), ``retries`` after a worker died; results
    stored under ``OUT/.jobs`` when ``out_dir`` is given. Raises ValueError naming the bad option."""
    if executor not in ("local", "dask"):
        raise ValueError(f"--executor must be 'local' or 'dask', got {executor!r}")
    if scheduler is not None and executor != "dask":
        raise ValueError(f"--scheduler {scheduler} needs --executor dask")
    if jobs is not None and (not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1):
        raise ValueError(f"--jobs must be an integer >= 1, got {jobs!r}")
    if timeout is not None and not (isinstance(timeout, (int, float)) and timeout > 0):
        raise ValueError(f"--timeout must be a positive number of seconds, got {timeout!r}")
    if not isinstance(retries, int) or retries < 0:
        raise ValueError(f"--retries must be an integer >= 0, got {retries!r}")
    n = jobs or max(1, min(os.cpu_count() or 1, 8))
    kw = {"timeout": timeout, "retries": retries, "progress": progress, "log": log,
          "store_dir": None if out_dir is None else Path(out_dir) / ".jobs"}
    if executor == "local":
        return LocalExecutor(n, **kw)
    return DaskExecutor(scheduler, n, **kw)


__all__ = [
    "DEFAULT_RETRIES",
    "DEFAULT_TIMEOUT",
    "CampaignProgress",
    "CampaignStats",
    "DaskExecutor",
    "Executor",
    "ExecutorError",
    "JobTimeout",
    "LocalExecutor",
    "ProgressLine",
    "ResultStore",
    "SchedulerLostError",
    "WorkerEnvironmentError",
    "canonical",
    "check_worker_versions",
    "code_version",
    "environment_versions",
    "error_result",
    "job_key",
    "make_executor",
    "saved_files_exist",
    "source_digest",
    "urdf_digest",
]
