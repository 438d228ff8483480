"""Files you can trust: an interrupted writer leaves nothing under the final name.

A separate Python process writes a long MCAP (real Task 1 samples repeated end to end); the test
SIGKILLs it once its temporary file holds data, then checks the final name: absent, or still the
previous complete file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap_read import read_mcap

from reports.html import render_report
from reports.mcap_writer import write_mcap
from reports.validation import SchemaError

REPO = Path(__file__).resolve().parents[2]

CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from report_inputs import tiled
    from reports.mcap_writer import write_mcap
    from reports.trace import Trace
    trace = tiled(Trace.load({npz!r}), 40)
    print("writing", flush=True)
    write_mcap(trace, {out!r})
    print("done", flush=True)
""")


def _kill_midway(tmp_path: Path, npz: Path, out: Path) -> int:
    """Start the writer, SIGKILL it when its temporary file has data; return the bytes seen in it."""
    code = CHILD.format(tests=str(Path(__file__).parent), npz=str(npz), out=str(out))
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    seen = 0
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            tmps = list(out.parent.glob(f".{out.name}.*.tmp"))
            sizes = [p.stat().st_size for p in tmps if p.exists()]
            if sizes and max(sizes) > 100_000:
                seen = max(sizes)
                os.kill(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.002)
    finally:
        if proc.poll() is None and not seen:
            os.kill(proc.pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=30)
    assert seen, f"the writer finished or failed before it could be interrupted: {err.decode()[-2000:]}"
    assert proc.returncode == -signal.SIGKILL
    return seen


def test_killed_mcap_writer_leaves_no_file_under_the_final_name(tmp_path, task1_trace):
    npz = task1_trace.save(tmp_path / "task1.npz")
    out = tmp_path / "out" / "task1.mcap"
    out.parent.mkdir()
    _kill_midway(tmp_path, npz, out)
    assert not out.exists()
    assert not (out.parent / "task1.layout.json").exists()


def test_killed_rewrite_keeps_the_previous_complete_file(tmp_path, task1_trace):
    npz = task1_trace.save(tmp_path / "task1.npz")
    out = tmp_path / "task1.mcap"
    write_mcap(task1_trace, out)
    before = out.read_bytes()
    _kill_midway(tmp_path, npz, out)
    assert out.read_bytes() == before
    assert len(read_mcap(out).json["/state/base"]) == task1_trace["t"].size  # still complete and valid


def test_failed_render_leaves_no_report_and_no_temporary(tmp_path, results_dir):
    import json

    bad = json.loads((results_dir / "results.json").read_text())
    bad["traces"] = {"task1": str(results_dir / "task1.npz")}
    bad["verdicts"] = str(results_dir / "verdicts.json")
    bad["stable_range"]["task_based"]["stable"] = [[True]]
    with pytest.raises(SchemaError):
        render_report(bad, tmp_path)
    assert list(tmp_path.iterdir()) == []
