"""Seen in a real browser: report.html in headless Chromium (Debian's `chromium`).

The page records JavaScript errors and, after load, how many plotly figures rendered an SVG
(attributes on <html>); --dump-dom reads them back. A screenshot must show the page: many
colours, and the plot line colour present. CI installs the browser (`apt-get install -y
chromium`); the test is skipped only when no Chromium binary exists at all."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from reports.render import render_from_dir


def chromium() -> str | None:
    for name in (os.environ.get("JETCUB_CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


BROWSER = chromium()
pytestmark = pytest.mark.skipif(BROWSER is None, reason="no Chromium binary (Debian: apt-get install -y chromium; "
                                                        ".ci/run must install it)")


def run_chromium(tmp_path: Path, url: str, *args: str) -> subprocess.CompletedProcess:
    profile = tmp_path / "profile"
    cmd = [BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-extensions", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
           "--virtual-time-budget=20000", *args, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def page(results_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("browser")
    for p in results_dir.iterdir():
        shutil.copy(p, out / p.name)
    return render_from_dir(out)


def test_report_renders_without_javascript_errors(page, tmp_path):
    res = run_chromium(tmp_path, page.as_uri(), "--dump-dom")
    assert res.returncode == 0, res.stderr[-3000:]
    m = re.search(r"<html[^>]*>", res.stdout)
    assert m, res.stdout[:500]
    attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', m.group(0)))
    assert attrs.get("data-js-errors") == "0", res.stderr[-3000:]
    expected, rendered = int(attrs["data-plots-expected"]), int(attrs["data-plots-rendered"])
    assert expected == page.read_text().count('class="plotly-graph-div"') > 10
    assert rendered == expected
    console_errors = [ln for ln in res.stderr.splitlines() if "CONSOLE" in ln and ("Uncaught" in ln or "Error" in ln)]
    assert console_errors == []


def test_screenshot_is_not_blank(page, tmp_path):
    from PIL import Image

    shot = tmp_path / "shot.png"
    res = run_chromium(tmp_path, page.as_uri(), f"--screenshot={shot}", "--window-size=1360,2200", "--hide-scrollbars")
    assert shot.is_file(), res.stderr[-3000:]
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert img.shape[:2] == (2200, 1360)
    colours = np.unique(img.reshape(-1, 3), axis=0)
    assert len(colours) > 200 and img.std() > 20
    blue = np.all(np.abs(img - np.array([31, 119, 180])) < 12, axis=2)  # the first plot colour
    red_verdict = np.all(np.abs(img - np.array([176, 42, 26])) < 12, axis=2)  # the FAIL banner text/border
    assert blue.sum() > 500 and red_verdict.sum() > 200
    if os.environ.get("JETCUB_SCREENSHOT"):
        shutil.copy(shot, os.environ["JETCUB_SCREENSHOT"])
