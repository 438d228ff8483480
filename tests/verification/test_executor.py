"""verification/pipeline/executor/ (the package) with real processes: a process pool, Dask
LocalClusters and a separately started ``dask scheduler`` with two ``dask worker`` processes
(subprocesses on 127.0.0.1, always terminated). Same results on every back-end, resumption after a
SIGKILL of the client and after a lost scheduler, a killed worker, jobs that raise, hang or kill
their worker, version checks.

The tests that replace worker processes several times pass ``expected_versions=NO_CHECK``: a new
worker reads the sources again, and a source file edited meanwhile in a working tree (correctly)
stops the campaign; the check itself is tested on its own."""

from __future__ import annotations

import io
import json
import os
import pickle
import signal
import struct
import subprocess
import sys
import textwrap
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from verification.pipeline.campaign import Job, run_job
from verification.pipeline.executor import (
    DaskExecutor,
    LocalExecutor,
    ProgressLine,
    SchedulerLostError,
    WorkerEnvironmentError,
    canonical,
    check_worker_versions,
    environment_versions,
    job_key,
    make_executor,
    saved_files_exist,
    source_digest,
)

HERE = Path(__file__).resolve().parent
NO_CHECK: dict = {}  # expected_versions that compare nothing


# --- job functions (module level: picklable by reference; the workers import this module) ------

def square(x):
    return {"x": x, "y": x * x, "third": x / 3, "nan": float("nan")}


def slow_square(spec):
    """spec = (x, seconds, log file or None): logs "x pid" when it starts, sleeps, returns square(x)."""
    x, seconds, log = spec
    if log:
        with open(log, "a") as f:
            f.write(f"{x} {os.getpid()}\n")
    time.sleep(seconds)
    return square(x)


def fail_on_3(x):
    if x == 3:
        raise ValueError(f"job {x} is bad")
    return square(x)


def spin_or_sleep(spec):
    """(x, mode): "spin" and "sleep" hang for a minute (Python loop / inside C), "ok" returns."""
    x, mode = spec
    if mode == "spin":
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            pass
    elif mode == "sleep":
        time.sleep(60)
    return square(x)


def die_once(spec):
    """(x, marker dir): the first call for x kills its own process, the next ones return."""
    x, marker_dir = spec
    marker = Path(marker_dir) / f"died-{x}"
    if x == 2 and not marker.exists():
        marker.write_text("1")
        os.kill(os.getpid(), signal.SIGKILL)
    return square(x)


def die_always(job: Job):
    if job.key == "doomed":
        os.kill(os.getpid(), signal.SIGKILL)
    return {"key": job.key}


# --- helpers ---------------------------------------------------------------------------------

def same(a, b) -> bool:
    """Bit-identical: same types, dict keys in the same order, floats with the same bits (NaN too)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


def without_wall(results):
    """run_job's results without ``wall_s``, the one field that is a measurement of the machine."""
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in results]


def chirp_jobs(n=6):
    return [Job("stable", f"task-based/{30 + 5 * i}/{45 - 3 * i}", "chirp", "task-based", 0.3,
                {"c0": 30.0 + 5 * i, "c1": 45.0 - 3 * i}) for i in range(n)]


def _env_with_tests():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pass


@contextmanager
def dask_processes(tmp_path: Path, n_workers: int = 2):
    """A ``dask scheduler`` (free port, via its scheduler file) and ``n_workers`` ``dask worker``
    processes (one thread each) on 127.0.0.1; yields (address, scheduler process, worker processes);
    all killed after."""
    from distributed import Client

    tmp_path.mkdir(parents=True, exist_ok=True)
    sched_file = tmp_path / "scheduler.json"
    env = _env_with_tests()
    procs = []
    try:
        sched = subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file)],
                                 env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        procs.append(sched)
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert sched.poll() is None, "dask scheduler exited"
            assert time.monotonic() < deadline, "dask scheduler did not start"
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for i in range(n_workers):
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--nthreads", "1",
                                           "--nworkers", "1", "--host", "127.0.0.1", "--no-dashboard",
                                           "--name", f"test-worker-{i}"],
                                          env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        with Client(address, timeout=30, set_as_default=False) as c:
            c.wait_for_workers(n_workers, timeout=60)
        yield address, sched, procs[1:]
    finally:
        for p in procs:
            _kill_group(p)


def quiet(msg):  # executor log lines: not needed in the tests' output
    pass


def assert_pool_processes_gone(timeout=10.0):
    """No process-pool worker is left (they are the forkserver's children, our grandchildren)."""
    import psutil

    me = psutil.Process()
    deadline = time.monotonic() + timeout
    while True:
        left = [p for p in me.children(recursive=True) if p.is_running() and p.status() != psutil.STATUS_ZOMBIE
                and p.ppid() != me.pid]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert not left, f"pool processes left behind: {[p.pid for p in left]}"


# --- results --------------------------------------------------------------------------------

def test_same_results_on_every_backend(tmp_path):
    """Six real closed-loop runs: bit-identical (but wall_s) on local(1) in-process without a timeout,
    local(2), a LocalCluster of 2 processes and an external scheduler with 2 worker processes."""
    jobs = chirp_jobs()
    runs = {}
    with LocalExecutor(1, timeout=None, log=quiet) as ex:
        runs["local1"] = ex.map(run_job, jobs)
    with LocalExecutor(2, timeout=120, log=quiet) as ex:
        runs["local2"] = ex.map(run_job, jobs)
    with DaskExecutor(None, 2, timeout=120, log=quiet) as ex:
        assert len(ex.client.scheduler_info()["workers"]) == 2
        runs["localcluster2"] = ex.map(run_job, jobs)
    with dask_processes(tmp_path) as (address, _, _), DaskExecutor(address, timeout=120, log=quiet) as ex:
        assert len(ex.client.scheduler_info()["workers"]) == 2
        runs["scheduler+2workers"] = ex.map(run_job, jobs)
    ref = runs["local1"]
    assert [r["key"] for r in ref] == [j.key for j in jobs]
    assert all("error" not in r for r in ref), [r.get("error") for r in ref]
    for name, res in runs.items():
        assert same(without_wall(res), without_wall(ref)), name


def test_store_reuses_finished_jobs_and_never_stores_errors(tmp_path):
    jobs = [0, 1, 2, 3, 4, 3]  # 3 twice: computed once
    with LocalExecutor(1, store_dir=tmp_path / ".jobs", log=quiet) as ex:
        first = ex.map(fail_on_3, jobs)
        assert ex.stats.computed == 5 and ex.stats.stored == 0 and ex.stats.failed == 2
        assert len(list((tmp_path / ".jobs").glob("*.pkl"))) == 4  # the error is not stored
        again = ex.map(fail_on_3, jobs)
        assert ex.stats.computed == 1 and ex.stats.stored == 4  # only the failed job runs again
    assert same([r for r in first if "error" not in r], [r for r in again if "error" not in r])
    assert first[3]["error"] == again[5]["error"] == "ValueError: job 3 is bad"
    assert same(first[0], square(0)) and same(first[4], square(4))


def test_cache_key_covers_job_code_and_robot(tmp_path):
    j = Job("stable", "a", "chirp", "task-based", 0.3, {"c0": 30.0, "c1": 45.0})
    k = job_key(run_job, j, "code1", "urdf1")
    assert k == job_key(run_job, Job("stable", "a", "chirp", "task-based", 0.3, {"c1": 45.0, "c0": 30.0}),
                        "code1", "urdf1")  # the order of a dict's items does not matter
    assert k != job_key(run_job, Job("stable", "a", "chirp", "task-based", 0.3, {"c0": 30.000000001, "c1": 45.0}),
                        "code1", "urdf1")
    assert k != job_key(run_job, j, "code2", "urdf1")
    assert k != job_key(run_job, j, "code1", "urdf2")
    assert k != job_key(square, j, "code1", "urdf1")
    assert canonical(1) != canonical(1.0)
    with pytest.raises(ValueError, match="keys="):
        canonical(object())
    # a changed source file changes the code version; caches and installation paths do not
    pkg = tmp_path / "src" / "verification"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"1")
    d0 = source_digest({"verification": pkg})
    (pkg / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"2")
    assert source_digest({"verification": pkg}) == d0
    moved = tmp_path / "elsewhere" / "verification"
    moved.mkdir(parents=True)
    (moved / "a.py").write_text("x = 1\n")
    assert source_digest({"verification": moved}) == d0
    (pkg / "a.py").write_text("x = 2\n")
    assert source_digest({"verification": pkg}) != d0
    env = environment_versions()
    assert set(env) >= {"python", "jetcub", "numpy", "dartpy", "pin", "osqp", "scipy", "fmpy", "pythonfmu",
                        "jetcub sources"}
    # a stored run_job result whose trace file is gone is not reusable
    assert saved_files_exist(j, {"trace": str(tmp_path / "missing.npz")}) is False
    assert saved_files_exist(j, {"key": "a"}) is True


RESUME_SCRIPT = textwrap.dedent("""
    import os, pickle, sys, time
    from verification.pipeline.executor import make_executor

    def slow_square(x):
        with open(os.environ["JOB_LOG"], "a") as f:
            f.write(f"{x}\\n")
        time.sleep(0.25)
        return {"x": x, "y": x * x, "third": x / 3}

    if __name__ == "__main__":
        backend, out, result_file = sys.argv[1:4]
        with make_executor(executor=backend, jobs=2, out_dir=out, timeout=60, log=lambda m: None) as ex:
            res = ex.map(slow_square, list(range(14)))
        with open(result_file, "wb") as f:
            pickle.dump({"results": res, "computed": ex.stats.computed, "stored": ex.stats.stored}, f)
""")


@pytest.mark.slow
@pytest.mark.parametrize(("backend", "sig"), [("local", signal.SIGKILL), ("dask", signal.SIGKILL),
                                                ("local", signal.SIGINT), ("dask", signal.SIGINT)],
                         ids=["local-SIGKILL", "dask-SIGKILL", "local-Ctrl-C", "dask-Ctrl-C"])
def test_resume_after_the_client_is_interrupted(tmp_path, backend, sig):
    """The campaign's process is killed (SIGKILL) or interrupted (SIGINT, as Ctrl-C) after some jobs
    are stored: the re-run computes only the missing ones, and the results equal a clean run's."""
    script = tmp_path / "campaign.py"
    script.write_text(RESUME_SCRIPT)
    log = tmp_path / "executions.log"
    env = dict(os.environ, JOB_LOG=str(log))
    out = tmp_path / "out"
    store = out / ".jobs"

    def run(out_dir, result_file):
        return subprocess.Popen([sys.executable, str(script), backend, str(out_dir), str(result_file)], env=env,
                                start_new_session=True)

    proc = run(out, tmp_path / "never.pkl")
    try:
        deadline = time.monotonic() + 90
        while len(list(store.glob("*.pkl"))) < 4:
            assert proc.poll() is None, "the campaign ended before it could be killed"
            assert time.monotonic() < deadline, "no job finished in time"
            time.sleep(0.02)
        os.kill(proc.pid, sig)
        assert proc.wait(timeout=30) != 0  # Ctrl-C stops it too, promptly
    finally:
        _kill_group(proc)  # the client's pool or cluster processes too
    stored_before = len(list(store.glob("*.pkl")))
    assert 4 <= stored_before < 14
    assert not (tmp_path / "never.pkl").exists()
    executed_before = len(log.read_text().split())

    proc = run(out, tmp_path / "resumed.pkl")
    try:
        assert proc.wait(timeout=120) == 0
    finally:
        _kill_group(proc)
    resumed = pickle.loads((tmp_path / "resumed.pkl").read_bytes())
    assert resumed["stored"] == stored_before
    assert resumed["computed"] == 14 - stored_before
    assert len(log.read_text().split()) - executed_before == 14 - stored_before  # only the missing jobs ran

    if sig == signal.SIGKILL and backend == "local":  # a clean run (the other cases: its known results)
        proc = run(tmp_path / "clean", tmp_path / "clean.pkl")
        try:
            assert proc.wait(timeout=120) == 0
        finally:
            _kill_group(proc)
        clean = pickle.loads((tmp_path / "clean.pkl").read_bytes())
        assert clean["computed"] == 14
        assert same(resumed["results"], clean["results"])
    assert same(resumed["results"], [{"x": x, "y": x * x, "third": x / 3} for x in range(14)])


@pytest.mark.slow
def test_resume_after_the_scheduler_died(tmp_path):
    """The external scheduler is killed mid-campaign: SchedulerLostError (no hang); a re-run on a new
    scheduler computes only the jobs that were not stored, and the results equal a clean run's."""
    store = tmp_path / ".jobs"
    jobs = [(x, 0.3, None) for x in range(10)]
    with dask_processes(tmp_path / "c1") as (address, sched, _):
        def kill_scheduler(p):
            if p.done >= 3 and sched.poll() is None:
                sched.kill()

        with DaskExecutor(address, timeout=60, store_dir=store, log=quiet) as ex:
            t0 = time.monotonic()
            with pytest.raises(SchedulerLostError, match="re-run to compute the rest"):
                ex.map(slow_square, jobs, progress=kill_scheduler)
            assert time.monotonic() - t0 < 30
    stored = len(list(store.glob("*.pkl")))
    assert 3 <= stored < 10
    with dask_processes(tmp_path / "c2", n_workers=1) as (address, _, _), \
            DaskExecutor(address, timeout=60, store_dir=store, log=quiet) as ex:
        res = ex.map(slow_square, jobs)
        assert ex.stats.stored == stored and ex.stats.computed == 10 - stored
    with LocalExecutor(1, log=quiet) as ex:
        assert same(res, ex.map(slow_square, [(x, 0.0, None) for x in range(10)]))


def test_no_worker_left_is_an_error_not_a_hang(tmp_path):
    """Every worker process of an external cluster is gone (nannies too): the campaign stops with a
    clear error after connect_timeout instead of waiting forever; what finished is stored."""
    from verification.pipeline.executor import ExecutorError

    store = tmp_path / ".jobs"
    with dask_processes(tmp_path / "c", n_workers=1) as (address, _, workers):
        def kill_the_workers(p):
            if p.done >= 2 and workers[0].poll() is None:
                for proc in workers:  # `dask worker` (the nanny) with its worker process
                    _kill_group(proc)

        with DaskExecutor(address, timeout=60, store_dir=store, connect_timeout=3, log=quiet) as ex:
            t0 = time.monotonic()
            with pytest.raises(ExecutorError, match="no Dask worker left at .*no worker has been connected for 3 s"):
                ex.map(slow_square, [(x, 0.3, None) for x in range(8)], progress=kill_the_workers)
            assert time.monotonic() - t0 < 30
    assert 2 <= len(list(store.glob("*.pkl"))) < 8


# --- failures ---------------------------------------------------------------------------------

def test_worker_killed_mid_run_localcluster_completes(tmp_path):
    log = tmp_path / "executions.log"
    jobs = [(x, 0.4, str(log)) for x in range(8)]
    killed = []
    with DaskExecutor(None, 2, timeout=60, log=quiet, expected_versions=NO_CHECK) as ex:
        pids = ex.client.run(os.getpid)

        def kill_a_busy_worker(p):
            if not killed and p.done >= 2 and p.running == 2:  # both workers have started a job
                pid = next(iter(pids.values()))
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        res = ex.map(slow_square, jobs, progress=kill_a_busy_worker)
    assert killed
    assert same(res, [square(x) for x in range(8)])
    started = [line.split() for line in log.read_text().splitlines()]
    assert len(started) > 8  # the job of the killed worker ran again
    assert any(pid == str(killed[0]) for _, pid in started)


@pytest.mark.parametrize("backend", ["local2", "localcluster2"])
def test_a_dying_worker_is_retried_then_reported(tmp_path, backend):
    def make(retries):
        kw = {"timeout": 60, "retries": retries, "log": quiet, "expected_versions": NO_CHECK}
        return LocalExecutor(2, **kw) if backend == "local2" else DaskExecutor(None, 2, **kw)

    with make(2) as ex:  # dies once, then succeeds on a retry
        res = ex.map(die_once, [(x, str(tmp_path)) for x in range(5)])
    assert_pool_processes_gone()
    assert same(res, [square(x) for x in range(5)])
    assert (tmp_path / "died-2").exists()

    jobs = [Job("g", "fine-1", "chirp"), Job("g", "doomed", "chirp"), Job("g", "fine-2", "chirp")]
    with make(1) as ex:  # dies every time: an error result after 1 + 1 attempts, the others complete
        t0 = time.monotonic()
        res = ex.map(die_always, jobs)
        assert time.monotonic() - t0 < 60
    assert res[0] == {"key": "fine-1"} and res[2] == {"key": "fine-2"}
    err = res[1]
    assert {"group", "key", "scenario", "controller", "gains", "error", "traceback"} <= set(err)
    assert err["group"] == "g" and err["key"] == "doomed"
    assert "died" in err["error"] and "2 times" in err["error"]
    if backend == "localcluster2":
        assert "KilledWorker" in err["error"] and "tcp://127.0.0.1:" in err["error"]
    assert_pool_processes_gone()


@pytest.mark.parametrize("backend", ["local1", "local2", "localcluster2"])
def test_a_job_that_raises_carries_its_traceback(backend):
    ex = {"local1": lambda: LocalExecutor(1, log=quiet), "local2": lambda: LocalExecutor(2, timeout=30, log=quiet),
          "localcluster2": lambda: DaskExecutor(None, 2, timeout=30, log=quiet)}[backend]()
    with ex:
        res = ex.map(fail_on_3, range(5))
    assert [r.get("y") for r in res] == [0, 1, 4, None, 16]
    err = res[3]
    assert err["error"] == "ValueError: job 3 is bad"
    assert "in fail_on_3" in err["traceback"] and 'raise ValueError(f"job {x} is bad")' in err["traceback"]
    assert err["worker"]
    assert ex.stats.failed == 1


@pytest.mark.parametrize("backend", ["local1", "local2", "localcluster2"])
def test_a_hung_job_times_out(backend):
    """A job spinning in Python is stopped at the deadline; a job sleeping inside C cannot be stopped:
    its worker process is killed (pool) or restarted (Dask); both are errors, the rest completes."""
    modes = ["ok", "spin", "ok", "sleep", "ok"] if backend != "local1" else ["ok", "spin", "ok"]
    kw = {"timeout": 1.0, "log": quiet, "expected_versions": NO_CHECK}
    ex = {"local1": lambda: LocalExecutor(1, **kw), "local2": lambda: LocalExecutor(2, **kw),
          "localcluster2": lambda: DaskExecutor(None, 2, **kw)}[backend]()
    t0 = time.monotonic()
    with ex:
        res = ex.map(spin_or_sleep, list(enumerate(modes)))
    assert time.monotonic() - t0 < 45
    assert_pool_processes_gone()  # the killed worker's pool did not leave its other workers behind
    for i, mode in enumerate(modes):
        if mode == "ok":
            assert same(res[i], square(i)), (i, res[i])
        else:
            assert res[i]["error"].startswith("JobTimeout: the job did not finish within its 1 s limit"), res[i]
            assert "spin_or_sleep" in res[i]["traceback"]  # the job's stack at the deadline
    assert "(stopped)" in res[1]["error"]
    if backend != "local1":
        assert "cannot be interrupted" in res[3]["error"] and "time.sleep" in res[3]["traceback"]


def test_version_mismatch_names_the_worker_and_the_package():
    with DaskExecutor(None, 2, log=quiet) as ex:
        versions = check_worker_versions(ex.client)  # the real check passes: same environment
        assert len(versions) == 2
        assert all(v == environment_versions() for v in versions.values())
        wrong = dict(environment_versions(), numpy="0.0.1", pin="9.9.9")
        with pytest.raises(WorkerEnvironmentError) as info:
            check_worker_versions(ex.client, wrong)
        msg = str(info.value)
        for w in versions:
            assert f"worker {w}: numpy is '{environment_versions()['numpy']}', the client has '0.0.1'" in msg
            assert f"worker {w}: pin is" in msg
        assert {(w, p) for w, p, *_ in info.value.problems} == {(w, p) for w in versions for p in ("numpy", "pin")}
        # each job re-checks its worker (a worker that joins later): the campaign stops with the same error
        ex.expected_versions = {"jetcub sources": "0" * 64}
        with pytest.raises(WorkerEnvironmentError, match="(?s)jetcub sources is .*only the sources differ"):
            ex.map(square, range(3))
    # at connect time
    with pytest.raises(WorkerEnvironmentError, match="scipy is"):
        DaskExecutor(None, 1, log=quiet, expected_versions={"scipy": "0.1"}).start()


# --- progress and options ----------------------------------------------------------------------

class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_lines_for_a_tty_and_a_pipe():
    seen = []
    pipe, tty = io.StringIO(), _Tty()
    line_pipe, line_tty = ProgressLine(pipe, label="fig2"), ProgressLine(tty, label="fig2", min_interval=0.0)

    def both(p):
        seen.append(p)
        line_pipe(p)
        line_tty(p)

    with LocalExecutor(2, timeout=30, log=quiet) as ex:
        ex.map(fail_on_3, range(6), progress=both)
    last = seen[-1]
    assert last.finished and last.done == last.total == 6 and last.failed == 1 and last.running == 0
    assert max(p.running for p in seen) >= 1
    assert any(p.eta is not None and not p.finished for p in seen)
    lines = pipe.getvalue().splitlines()
    assert lines[-1].startswith("fig2: 6/6 done, 0 running, 1 failed")
    assert "\r" not in pipe.getvalue() and len(lines) == len({p.done for p in seen})
    out = tty.getvalue()
    assert out.count("\n") == 1 and out.endswith("\n") and out.count("\r") >= 6 and "ETA" in out


def test_make_executor_options():
    assert isinstance(make_executor(), LocalExecutor)
    ex = make_executor("dask", jobs=3, timeout=10, retries=1, out_dir="somewhere")
    assert isinstance(ex, DaskExecutor) and ex.workers == 3 and ex.scheduler is None and ex.client is None
    assert ex.store.root == Path("somewhere") / ".jobs" and ex.timeout == 10 and ex.retries == 1
    assert make_executor("dask", scheduler="tcp://127.0.0.1:8786").scheduler == "tcp://127.0.0.1:8786"
    for kw, msg in [({"executor": "slurm"}, "--executor must be 'local' or 'dask', got 'slurm'"),
                    ({"scheduler": "tcp://x:1"}, "--scheduler tcp://x:1 needs --executor dask"),
                    ({"jobs": 0}, "--jobs must be an integer >= 1, got 0"),
                    ({"timeout": -1}, "--job-timeout must be a positive number"),
                    ({"retries": -1}, "--retries must be an integer >= 0")]:
        with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace(")", r"\)")):
            make_executor(**kw)


def test_unreachable_scheduler_is_a_clear_error():
    import socket

    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    from verification.pipeline.executor import ExecutorError

    with pytest.raises(ExecutorError, match=f"cannot connect to the Dask scheduler at 'tcp://127.0.0.1:{port}'"):
        DaskExecutor(f"tcp://127.0.0.1:{port}", connect_timeout=2, log=quiet).start()
