"""Every campaign on the one executor interface, with real processes (a process pool, Dask
LocalClusters, a separately started ``dask scheduler`` with a ``dask worker``; no mocks):

- the command line: ``--executor``, ``--scheduler``, ``--jobs``, ``--job-timeout``, ``--retries``
  on verify, explore and falsify; a bad option exits 2 naming it; a lost scheduler exits 3 saying
  to re-run the same command, and the re-run resumes from the stored searches;
- split searches: the same seed gives the same merged cases and worst cases on local(1),
  local(2) and a LocalCluster of 2 processes; the shards' seeds are distinct;
- the falsification on STL robustness: a deliberately strict user spec is violated (ρ < 0, exit
  1), a lenient one is not (ρ > 0, exit 0), the worst case replays bit for bit.

The end-to-end ``jetcub verify --quick`` on both back-ends (and after a SIGKILL) is in
test_verify_backends.py."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller import numerics
from verification.cli import main
from verification.pipeline.executor import DaskExecutor, LocalExecutor, WorkerEnvironmentError
from verification.search import explore, falsify, falsify_case
from verification.search.split import shard_seed, shard_sizes

HERE = Path(__file__).resolve().parent

STRICT = """
format = 1
description = "deliberately strict: the attitude never leaves half a degree"
[constants]
TIGHT = { value = 0.0087, unit = "rad", doc = "half a degree" }
LOOSE = { value = 3.2, unit = "rad", doc = "more than any rotation error" }
[[requirement]]
id = "STRICT-ATTITUDE"
title = "hover: the rotation error stays below half a degree"
source = "test"
  [[requirement.spec]]
  name = "always"
  scenarios = ["hover"]
  signals = { rot_error = "rad" }
  formula = "always (rot_error < TIGHT)"
[[requirement]]
id = "LOOSE-ATTITUDE"
title = "hover: the rotation error stays below 3.2 rad"
source = "test"
  [[requirement.spec]]
  name = "always"
  scenarios = ["hover"]
  signals = { rot_error = "rad" }
  formula = "always (rot_error < LOOSE)"
[[requirement]]
id = "TASK1-ONLY"
title = "only for task1"
source = "test"
  [[requirement.spec]]
  name = "always"
  scenarios = ["task1"]
  signals = { rot_error = "rad" }
  formula = "always (rot_error < LOOSE)"
"""


def quiet(msg):
    pass


def records(path: Path) -> list[dict]:
    """A cases file's (inputs, measures, shard) — what does not depend on the output directory."""
    out = []
    for line in path.read_text().splitlines():
        r = json.loads(line)
        out.append({k: r[k] for k in ("index", "inputs", "measures", "shard")})
    return out


def worst(summary: dict) -> list:
    return [(w["property"], w["value"], w["inputs"]) for w in summary["worst_cases"]]


# --- options and exit codes ---------------------------------------------------------------------

@pytest.mark.parametrize(("argv", "named"), [
    (["verify", "--scheduler", "tcp://127.0.0.1:8786"], "--scheduler"),  # needs --executor dask
    (["verify", "--executor", "dask", "--scheduler", "not an address"], "--scheduler"),
    (["verify", "--jobs", "0"], "--jobs"),
    (["verify", "--job-timeout", "-5"], "--job-timeout"),
    (["verify", "--retries", "-1"], "--retries"),
    (["explore", "--examples", "0"], "--examples"),
    (["explore", "replay"], "replay needs FILE"),
    (["falsify", "--cases", "0"], "--cases"),
    (["falsify", "--shards", "9", "--cases", "4"], "--shards"),
    (["falsify", "--requirement", "X"], "--requirement needs --spec"),
    (["falsify", "--spec", "/nonexistent/spec.toml"], "--spec"),
    (["falsify", "--engine", "psy-taliro"], "--engine psy-taliro"),
    (["falsify", "--horizon", "-1"], "--horizon"),
])
def test_a_bad_option_exits_2_naming_it(argv, named, tmp_path, capsys):
    assert main(argv + ["--out", str(tmp_path / "out")]) == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / "out" / ".jobs").exists()  # nothing ran


def test_argparse_choices_exit_2_too(capsys):
    with pytest.raises(SystemExit) as info:
        main(["falsify", "--executor", "slurm"])
    assert info.value.code == 2 and "--executor" in capsys.readouterr().err


def test_a_requirement_of_another_scenario_is_a_usage_error(tmp_path, capsys):
    spec = tmp_path / "strict.toml"
    spec.write_text(STRICT)
    assert main(["falsify", "--spec", str(spec), "--requirement", "TASK1-ONLY", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "--requirement TASK1-ONLY" in err and "'hover'" in err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_cluster(port: int, tmp: Path, **worker_env: str) -> list[subprocess.Popen]:
    """`dask scheduler` on 127.0.0.1:port and one `dask worker` (process groups of their own;
    ``worker_env``: variables the worker's environment has besides the test process's)."""
    from distributed import Client

    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED="False")
    sched = subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                              "--no-dashboard"], env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    worker = subprocess.Popen([sys.executable, "-m", "dask", "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1",
                               "--nworkers", "1", "--host", "127.0.0.1", "--no-dashboard"], env=dict(env, **worker_env),
                              start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while True:
        try:
            with Client(f"tcp://127.0.0.1:{port}", timeout=5, set_as_default=False) as c:
                c.wait_for_workers(1, timeout=60)
            return [sched, worker]
        except (OSError, TimeoutError):
            assert time.monotonic() < deadline, "the dask scheduler did not start"
            time.sleep(0.5)


def _kill(procs) -> None:
    for p in procs:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass


def test_a_lost_scheduler_exits_3_and_the_same_command_resumes(tmp_path):
    """``jetcub falsify`` on an external scheduler that is killed mid-campaign: exit 3 with "re-run
    the same command to resume"; the same command on a restarted scheduler (same address) computes
    only the searches that were not stored, and its cases equal a local run's."""
    port = _free_port()
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "verification.cli", "falsify", "--cases", "8", "--shards", "8", "--horizon", "1.0",
           "--seed", "4", "--executor", "dask", "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(out),
           "--no-progress"]
    for _attempt in range(3):
        cluster = _start_cluster(port, tmp_path)
        try:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    start_new_session=True)
            deadline = time.monotonic() + 120
            while len(list((out / ".jobs").glob("*.pkl"))) < 2 and proc.poll() is None:
                assert time.monotonic() < deadline, "no search finished in time"
                time.sleep(0.05)
            _kill(cluster[:1])  # the scheduler
            _, err = proc.communicate(timeout=60)
        finally:
            _kill(cluster)
        if "only the sources differ" not in err:
            break
        # a source file of this working tree was edited between the worker's start and the client's
        # (others at work in it): the executor rightly refused; start again
        shutil.rmtree(out, ignore_errors=True)
    assert proc.returncode == 3, err
    assert "re-run the same command to resume" in err and "lost the Dask scheduler" in err
    stored = len(list((out / ".jobs").glob("*.pkl")))
    assert 2 <= stored < 8

    cluster = _start_cluster(port, tmp_path)
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    finally:
        _kill(cluster)
    assert res.returncode == 0, res.stderr
    details = json.loads((out / "falsify_summary.json").read_text())["details"]
    assert len(details["shards"]) == 8
    # the same cases as one process computing everything
    alone = falsify.run_falsify(8, tmp_path / "local", seed=4, horizon=1.0, shards=8)
    assert records(out / "falsify_cases.jsonl") == records(tmp_path / "local" / "falsify_cases.jsonl")
    assert worst(json.loads((out / "falsify_summary.json").read_text())) == worst(alone)


# --- split searches: deterministic merge on every back-end ------------------------------------------

def test_split_searches_merge_the_same_on_every_backend(tmp_path):
    """Falsification (6 runs in 3 searches) and exploration (4 examples per property in 2 searches):
    the same seed gives the same merged cases and worst cases in this process, on a pool of 2 and
    on a LocalCluster of 2 processes."""
    assert shard_sizes(6, 3) == [2, 2, 2] and shard_sizes(7, 3) == [3, 2, 2]
    plan = falsify.plan_falsify(6, seed=9, horizon=0.4, shards=3)
    assert len({s.seed for s in plan}) == 3 and plan[0].seed == shard_seed(9, 0) != 9
    runs = {}
    executors = {"local1": lambda: LocalExecutor(1, log=quiet),
                 "local2": lambda: LocalExecutor(2, timeout=120, log=quiet),
                 "localcluster2": lambda: DaskExecutor(None, 2, timeout=120, log=quiet)}
    for name, make in executors.items():
        with make() as ex:
            fal = falsify.run_falsify(6, tmp_path / name, seed=9, horizon=0.4, shards=3, map_fn=ex.mapper("falsify"))
            exp = explore.run_explore(4, tmp_path / name / "explore", seed=9, horizon=0.3, database=False, shards=2,
                                      map_fn=ex.mapper("explore"))
            if name == "localcluster2":
                assert len(ex.client.scheduler_info()["workers"]) == 2
        cases = [json.loads(x) for x in (tmp_path / name / "explore" / "cases.jsonl").read_text().splitlines()]
        runs[name] = dict(fal_cases=records(tmp_path / name / "falsify_cases.jsonl"), fal_worst=worst(fal),
                          exp_cases=[(c["property"], c["index"], c["case"], c["measures"]) for c in cases],
                          exp_worst={p: (i["worst"]["index"], i["worst"]["score"],
                                         {k: (w["index"], w["value"], w["case"])
                                          for k, w in i["worst_by_target"].items()})
                                     for p, i in exp["properties"].items()})
    ref = runs["local1"]
    assert len(ref["fal_cases"]) == 6 and [r["shard"] for r in ref["fal_cases"]] == [0, 0, 1, 1, 2, 2]
    assert len(ref["exp_cases"]) == 8
    assert len({json.dumps(r["inputs"]) for r in ref["fal_cases"]}) > 3  # the searches do not repeat each other
    for name, r in runs.items():
        for key in r:
            assert r[key] == ref[key], (name, key)
    # the merge keeps the first of equal worst cases and is the extreme over every case
    lines = ref["fal_cases"]
    for prop, value, _ in ref["fal_worst"]:
        key = next(k for k, t in falsify_case.TARGETS.items() if t[0] == prop)
        vals = [x["measures"][key] for x in lines if x["measures"][key] is not None]
        assert value == (max(vals) if falsify_case.TARGETS[key][2] == "max" else min(vals))


# --- falsification on STL robustness ---------------------------------------------------------------

def test_robustness_falsification_of_a_user_spec(tmp_path, capsys):
    """A deliberately strict user requirement (rotation error below 0.5° throughout, from starts up
    to 30° off) is falsified: exit 1, ρ < 0 reported with the case, the clause and the time; the
    lenient one of the same file is not (ρ > 0); the worst case replays bit for bit."""
    spec = tmp_path / "strict.toml"
    spec.write_text(STRICT)
    out = tmp_path / "out"
    argv = ["falsify", "--spec", str(spec), "--requirement", "STRICT-ATTITUDE", "--requirement", "LOOSE-ATTITUDE",
            "--cases", "8", "--shards", "2", "--horizon", "0.3", "--seed", "1", "--jobs", "1", "--no-progress",
            "--out", str(out)]
    assert main(argv) == 1
    text = capsys.readouterr().out
    assert "FAIL  STRICT-ATTITUDE" in text and "PASS  LOOSE-ATTITUDE" in text and "min rho -" in text
    summary = json.loads((out / "falsify_summary.json").read_text())
    by = summary["details"]["stl"]["by_requirement"]
    strict, loose = by["STRICT-ATTITUDE"], by["LOOSE-ATTITUDE"]
    assert strict["violated"] >= 1 and strict["min_rho"] < 0 and strict["min_rho_spec"] == "STRICT-ATTITUDE.always"
    assert loose["violated"] == 0 and loose["min_rho"] > 0
    cases = [json.loads(x) for x in (out / "falsify_cases.jsonl").read_text().splitlines()]
    rhos = [c["measures"]["stl"]["STRICT-ATTITUDE"]["rho"] for c in cases]
    assert strict["min_rho"] == min(rhos) and len(cases) == 8
    # ρ of the strict spec is TIGHT minus the largest rotation error: the search reports it exactly
    c = cases[strict["min_rho_case"] - 1]
    assert math.isclose(c["measures"]["stl"]["STRICT-ATTITUDE"]["rho"],
                        0.0087 - math.radians(c["measures"]["rot_error_max_deg"]), rel_tol=0, abs_tol=1e-12)
    w = next(w for w in summary["worst_cases"] if w["property"] == "STRICT-ATTITUDE")
    assert w["value"] == strict["min_rho"] and (out / f"{w['trace']}.npz").is_file()
    res = subprocess.run(w["reproduce"], shell=True, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    replayed = json.loads(res.stdout[res.stdout.index("{"):])
    assert replayed["identical_to_recorded"]
    assert replayed["measures"]["stl"]["STRICT-ATTITUDE"]["rho"] == strict["min_rho"]
    # a re-run reuses the stored searches and gives the same file
    before = (out / "falsify_cases.jsonl").read_text()
    assert main(argv) == 1
    assert (out / "falsify_cases.jsonl").read_text() == before


@pytest.mark.skipif(not numerics.pinned_env(), reason="the floating-point pin is for x86-64 only")
def test_a_worker_with_other_blas_kernels_is_refused_naming_the_fix(tmp_path):
    """A `dask worker` started with other OpenBLAS kernels rounds differently (tests/controller/
    test_numerics.py): the campaign refuses it at connect time, naming the worker, the two
    environments and the variables to start it with."""
    port = _free_port()
    procs = _start_cluster(port, tmp_path, OPENBLAS_CORETYPE="Sandybridge")
    try:
        with pytest.raises(WorkerEnvironmentError) as info:
            DaskExecutor(f"tcp://127.0.0.1:{port}", log=lambda *_: None).start()
        msg = str(info.value)
        assert "floating-point environment" in msg and "OPENBLAS_CORETYPE=Haswell" in msg, msg
        assert "Sandybridge" in msg and "numpy.libs:Haswell" in msg, msg
    finally:
        _kill(procs)
