"""``jetcub verify --quick`` end to end on the local pool and on Dask (a real LocalCluster of 2
worker processes), the Dask run SIGKILLed mid-campaign and re-run with the same command: the
re-run reuses every stored job, and both runs' verdicts.json and requirement_details.json are
equal apart from provenance and timing fields. About 2 minutes on 2 cores."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

TIMING = ("duration_s", "wall_s", "seconds", "stl_s", "started", "stage_seconds")


def without_timing(obj):
    """``obj`` without provenance and the fields that measure the machine (wall times, dates)."""
    if isinstance(obj, dict):
        return {k: without_timing(v) for k, v in obj.items() if k not in TIMING and k != "provenance"}
    if isinstance(obj, list):
        return [without_timing(v) for v in obj]
    return obj


def first_difference(a, b, path="") -> str | None:
    if type(a) is not type(b):
        return f"{path}: {a!r:.200} != {b!r:.200}"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}/{k}: only in one"
            d = first_difference(a[k], b[k], f"{path}/{k}")
            if d:
                return d
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} vs {len(b)} items"
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else f"{path}: {a!r:.200} != {b!r:.200}"


@pytest.mark.slow
def test_quick_verify_same_verdicts_on_local_and_dask_and_after_a_kill(tmp_path):
    base = [sys.executable, "-m", "verification.cli", "verify", "--quick", "--no-progress", "--jobs", "2"]
    local, dask = tmp_path / "local", tmp_path / "dask"
    r = subprocess.run(base + ["--out", str(local)], capture_output=True, text=True, timeout=600)
    assert r.returncode in (0, 1, 3) and (local / "verdicts.json").is_file(), r.stderr[-3000:]

    cmd = base + ["--executor", "dask", "--out", str(dask)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while len(list((dask / ".jobs").glob("*.pkl"))) < 6:
            assert proc.poll() is None, "the dask run ended before it could be killed"
            assert time.monotonic() < deadline, "no job finished in time"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client and its LocalCluster (scheduler, nannies, workers)
        proc.wait(timeout=30)
    stored = len(list((dask / ".jobs").glob("*.pkl")))
    r2 = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r2.returncode == r.returncode, r2.stderr[-3000:]
    assert "dashboard: http://127.0.0.1:" in r2.stderr  # the Dask dashboard's address is printed

    a = json.loads((local / "verdicts.json").read_text())
    b = json.loads((dask / "verdicts.json").read_text())
    pa, pb = a["provenance"]["executor"], b["provenance"]["executor"]
    assert pa["executor"] == "local, 2 processes" and pa["totals"]["stored"] == 0
    assert pb["executor"].startswith("dask, LocalCluster of 2 processes")
    assert pb["totals"]["stored"] >= stored and pb["totals"]["failed"] == 0
    assert {c["label"] for c in pb["campaigns"]} >= {"closed-loop runs", "reduced-loop checks", "exploration"}
    diff = first_difference(without_timing(a), without_timing(b))
    assert diff is None, diff
    da = json.loads((local / "requirement_details.json").read_text())
    db = json.loads((dask / "requirement_details.json").read_text())
    diff = first_difference(without_timing(da), without_timing(db))
    assert diff is None, diff
    assert (Path(dask) / "report.html").is_file()
