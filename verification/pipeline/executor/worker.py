"""What runs on a worker: one job in an envelope (its value or its error, where it ran, how
long it took), with a time limit; the error results of failed jobs."""

from __future__ import annotations

import ctypes
import os
import platform
import sys
import threading
import time
import traceback
from collections.abc import Callable
from typing import Any, cast

from verification.pipeline.executor.errors import JobTimeout
from verification.pipeline.executor.versions import _worker_environment

STOP_GRACE = 2.0  # [s] a timed-out job gets this long to end after JobTimeout, then its worker goes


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

    def call() -> None:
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
        ident = cast(int, th.ident)  # set by start()
        try:
            th.join(timeout)
        except KeyboardInterrupt:  # in this process's main thread (local, 1 worker): stop the job too
            _async_raise(ident, KeyboardInterrupt)
            raise
        if th.is_alive():
            frame = sys._current_frames().get(ident)
            stack = "".join(traceback.format_stack(frame)) if frame is not None else ""
            _async_raise(ident, JobTimeout)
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
        is_job = False
    else:
        is_job = isinstance(job, Job)
    if is_job:
        out = {"group": job.group, "key": job.key, "scenario": job.scenario, "controller": job.label or job.controller,
               "gains": job.gains}
    out.update(error=message, traceback=tb)
    if where:
        out["worker"] = where
    return out
