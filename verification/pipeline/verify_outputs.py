"""The documents of ``jetcub verify`` (verification.pipeline.verify): the run's provenance
(suite version, git commit, package versions), the JSON writer, the MCAP channels besides
write_mcap's own, the Fig. 2 and stable-range sections of results.json, the JUnit XML and the
printed summary.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from reports.atomic import atomic_write_text
from verification.requirements.registry import SUITE_SPECS

if TYPE_CHECKING:
    from reports.trace import Trace
    from verification.requirements.stl import Spec

PACKAGES = ("jetcub", "dartpy", "pin", "icub-models", "numpy", "scipy", "osqp", "fmpy", "pythonfmu", "control",
            "mcap", "foxglove-sdk", "hypothesis", "plotly")


def suite_version() -> str:
    """jetcub's version from the installed package metadata (pyproject.toml)."""
    try:
        return metadata.version("jetcub")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def _git_commit() -> str:
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, cwd=here)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, timeout=10, cwd=here).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _packages() -> dict:
    out = {"python": sys.version.split()[0]}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = "not installed"
    return out


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON-serialisable: {type(o)}")


def _clean(o):
    """NaN/inf -> None so the JSON is standard."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def write_json(path: Path, obj: Any) -> None:
    atomic_write_text(Path(path), json.dumps(_clean(json.loads(json.dumps(obj, default=_json_default))),
                                             indent=1, allow_nan=False) + "\n")


def mcap_channels(trace: Trace, user_specs: list[Spec]) -> dict:
    """The MCAP channels besides write_mcap's own (docs/mcap-schema.md): /qp/solution and
    /plant/clips (what the suite's specs read), /robustness/<spec id> (the running robustness of
    every spec, the suite's and the user's, that applies to the run)."""
    from reports.mcap_trace import monitor_channels
    from verification.requirements import stl

    return {**monitor_channels(trace), **stl.robustness_channels(list(SUITE_SPECS) + list(user_specs), trace)}

def fig2_bundle(results: list[dict], summary: dict | None) -> dict:
    """Fig. 2's runs per controller label for the report, plus the hold-R_d(0) line."""
    from controller.references import chirp_frequency

    runs: dict[str, list[dict]] = {}
    for r in results:
        if r["group"] != "fig2" or "error" in r:
            continue
        t = np.asarray(r["t"], dtype=float)
        e = np.asarray(r["rot_error"], dtype=float)
        e = np.where(e < 0, np.nan, e)
        gains = {k: v for k, v in r["gains"].items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
        runs.setdefault(r["controller"], []).append({
            "label": r["key"], "gains": gains, "t": t.tolist(),
            "frequency_hz": [float(chirp_frequency(x)) for x in t], "rot_error_norm": e.tolist()})
    out = {"runs": runs, "note": "rot_error_norm: geodesic angle between I_R_B and R_d [rad]; thinned. "
           "momentum-based: the paper's baseline (h_d,ω = 0); momentum-based+ff: with the angular feed-forward "
           "(ours); hold: the error of holding R_d(0)"}
    if summary and "hold" in summary:
        out["hold"] = summary["hold"]
    return out


def stable_bundle(stable: dict) -> dict:
    tb = stable["task_based"]
    return {
        "task_based": {"c0": stable["c0"], "c1": stable["c1"],
                       "stable": [[bool(c and c["stable"]) for c in row] for row in tb],
                       "margin": [[(c["rot_error_max"] if c else None) for c in row] for row in tb],
                       "margin_label": "max rotation error [rad]"},
        "momentum_based": {"c2": stable["c2"], "stable": [bool(c["stable"]) for c in stable["momentum_based"]],
                           "margin": [c["rot_error_max"] for c in stable["momentum_based"]],
                           "margin_label": "max rotation error [rad]"} if stable["momentum_based"] else None,
        "paper": stable["paper_ranges"],
    }


def write_junit(doc: dict, path: Path) -> None:
    """The requirements as JUnit XML test cases: fail -> <failure>, error -> <error>, n/a ->
    <skipped> (the measured value and the reason in the message)."""
    from xml.sax.saxutils import escape, quoteattr

    reqs = doc["requirements"]
    n_fail = sum(r["status"] == "fail" for r in reqs)
    n_err = sum(r["status"] == "error" for r in reqs)
    n_skip = sum(r["status"] == "n/a" for r in reqs)
    head = f'tests="{len(reqs)}" failures="{n_fail}" errors="{n_err}" skipped="{n_skip}"'
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', f'<testsuites name="jetcub verify" {head}>',
             f'<testsuite name="requirements" {head} time="{doc["provenance"]["duration_s"]:.1f}">']
    for r in reqs:
        name = quoteattr(f"{r['id']}: {r['title']}")
        lines.append(f'<testcase classname="jetcub.requirements" name={name}>')
        msg = quoteattr(f"measured {r['measured']}; threshold {r['threshold']}")
        body = escape(json.dumps(r.get("reason", ""), default=str))
        if r["status"] == "fail":
            lines.append(f"<failure message={msg}>{body}</failure>")
        elif r["status"] == "error":
            lines.append(f"<error message={msg}>{body}</error>")
        elif r["status"] == "n/a":
            lines.append(f"<skipped message={msg}/>")
        else:
            lines.append(f"<system-out>{escape(str(r['status']))}: {escape(str(r['measured']))}</system-out>")
        lines.append("</testcase>")
    lines += ["</testsuite>", "</testsuites>", ""]
    atomic_write_text(path, "\n".join(lines))


def print_summary(doc: dict) -> None:
    s = doc["summary"]
    verdict = {0: "PASSED", 1: "FAILED", 3: "ERROR"}[doc["exit_code"]]
    print(f"jetcub verify {doc['suite_version']}: {verdict} — {s['pass']} pass, {s['fail']} fail, {s['error']} error, "
          f"{s['info']} info, {s['n/a']} n/a ({doc['provenance']['duration_s']:.0f} s, commit "
          f"{doc['provenance']['git_commit'][:12]})")
    for r in doc["requirements"]:
        print(f"  {r['status'].upper():<5} {r['id']:<23} {str(r['measured'])[:160]}")
    for o in doc.get("outputs_failed", []):
        print(f"  OUTPUT FAILED  {o}")


__all__ = ["write_json", "write_junit", "print_summary", "suite_version", "mcap_channels"]
