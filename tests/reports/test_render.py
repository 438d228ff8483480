"""reports.render: `jetcub report DIR` re-renders report.html from saved results alone."""

from __future__ import annotations

import json
import shutil

import pytest

from reports.render import load_results_dir, render_from_dir
from reports.validation import SchemaError


def _copy(src, dst):
    dst.mkdir(parents=True, exist_ok=True)
    for p in src.iterdir():
        shutil.copy(p, dst / p.name)
    return dst


def test_render_from_saved_results(results_dir, tmp_path):
    d = _copy(results_dir, tmp_path / "r")
    path = render_from_dir(d)
    assert path == d / "report.html"
    page = path.read_text()
    assert 'id="run-task1"' in page and 'id="fig-fig2"' in page and 'id="fig-stable-task"' in page
    assert 'href="task1.npz"' in page  # evidence links relative to the folder itself
    # re-rendering is deterministic: same inputs, same page
    first = page
    assert render_from_dir(d).read_text() == first


def test_moved_results_folder_still_renders(results_dir, tmp_path):
    """Paths in results.json are relative: the folder can be moved or copied (CI artifact)."""
    d = _copy(results_dir, tmp_path / "moved" / "deeper")
    assert "fig-task1-attitude" in render_from_dir(d).read_text()


def test_without_results_json_the_traces_in_the_folder_are_shown(results_dir, tmp_path):
    d = tmp_path / "plain"
    d.mkdir()
    for name in ("verdicts.json", "task1.npz"):
        shutil.copy(results_dir / name, d / name)
    b = load_results_dir(d)
    assert set(b.traces) == {"task1"} and b.fig2 is None
    page = render_from_dir(d).read_text()
    assert 'id="run-task1"' in page and 'id="fig2"' not in page


def test_missing_or_bad_inputs_are_clear(results_dir, tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        render_from_dir(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="neither results.json nor verdicts.json"):
        render_from_dir(empty)
    d = _copy(results_dir, tmp_path / "bad")
    (d / "task1.npz").unlink()
    with pytest.raises(SchemaError, match=r"results\.traces\['task1'\]: trace file .*task1\.npz' does not exist"):
        render_from_dir(d)
    d2 = _copy(results_dir, tmp_path / "bad2")
    (d2 / "verdicts.json").write_text("{not json")
    with pytest.raises(SchemaError, match=r"verdicts\.json: not valid JSON"):
        render_from_dir(d2)
    d3 = _copy(results_dir, tmp_path / "bad3")
    v = json.loads((d3 / "verdicts.json").read_text())
    v["requirements"][0]["status"] = "PASS"
    (d3 / "verdicts.json").write_text(json.dumps(v))
    with pytest.raises(SchemaError,
                       match=r"status: expected one of 'pass', 'fail', 'info', 'error', 'n/a', got str 'PASS'"):
        render_from_dir(d3)
    assert not (d3 / "report.html").exists()
