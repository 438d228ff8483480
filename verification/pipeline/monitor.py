"""``jetcub monitor FILE.mcap [--spec FILE.toml ...] [--scenario NAME] [--out DIR]``: judge STL
requirements on a recorded run — an MCAP written by jetcub (``jetcub verify``'s ``<task>.mcap``),
or by another simulator or a flight logger writing the same channels (docs/mcap-schema.md).

The recording becomes a Trace (reports.mcap_trace.read_trace), every spec of the given files
(default: the suite's ``specs/paper.toml``) is evaluated on it (verification.requirements.stl),
one verdict per requirement (stl_verdicts.spec_verdicts). Written to DIR (default: beside the
MCAP, ``<stem>.monitor/``), each file to a temporary name and renamed:

  verdicts.json             the verdicts (reports/verdicts.py: with each requirement's robustness),
                            provenance with the MCAP's sha256, the spec files and the reader's notes
  requirement_details.json  per requirement: every spec's result (ρ, where, the violations)
  report.html               the requirement table (ρ with unit and time) and, where the recording
                            allows, the run's figures

Exit code: 0 every requirement passes, 1 one fails, 3 one could not be measured (a row the spec
reads is not in the recording, a window without samples); 2 a bad spec file or MCAP.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import os
import time
from collections.abc import Iterable
from pathlib import Path

from verification.pipeline.verify_outputs import (
    _git_commit,
    _packages,
    suite_version,
    write_json,
)
from verification.requirements import stl, stl_verdicts
from verification.requirements.registry import verdicts_document


def default_out(mcap: str | Path) -> Path:
    p = Path(mcap)
    return p.with_name(p.stem + ".monitor")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def run_monitor(mcap: str | Path, spec_files: Iterable[str | Path] = (), out_dir: str | Path | None = None,
                scenario: str | None = None) -> dict:
    """Evaluate the specs on the recording and write the files above; return the verdicts
    document. Raises stl.SpecError (a bad spec file) and reports.validation.SchemaError (a file
    that is no usable MCAP) before writing anything; OSError when the MCAP cannot be read."""
    from reports.mcap_trace import read_trace

    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    t0 = time.perf_counter()
    mcap = Path(mcap)
    files = list(spec_files) or [stl.PAPER_SPECS]
    specs, _ = stl_verdicts.read_spec_files(files, reserved=False)
    if not mcap.is_file():
        raise FileNotFoundError(f"the MCAP {str(mcap)!r} does not exist")
    trace, notes = read_trace(mcap, scenario)
    out = Path(out_dir) if out_dir is not None else default_out(mcap)
    out.mkdir(parents=True, exist_ok=True)
    run = str(trace.meta.get("scenario") or "recording")
    t_eval = time.perf_counter()
    results = [r.as_dict() for r in stl.evaluate_all(specs, trace)]
    eval_s = time.perf_counter() - t_eval
    evidence = [os.path.relpath(mcap.resolve(), out.resolve())]
    verdicts = stl_verdicts.spec_verdicts(specs, {run: {"stl": results}}, {run: evidence}, expected=(run,),
                                          unmatched="n/a")
    if all(v.status == "n/a" for v in verdicts):  # never a pass on nothing: no spec applies to the recording
        verdicts = [dataclasses.replace(v, status="error", measured=f"not measured: {v.reason}") for v in verdicts]
    for v in verdicts:
        v.evidence = list(v.evidence) + ["requirement_details.json"]
    provenance = {"git_commit": _git_commit(), "packages": _packages(), "fmu_sha256": {}, "seed": None,
                  "started": started, "duration_s": time.perf_counter() - t0, "command": "jetcub monitor",
                  "mcap": str(mcap), "mcap_sha256": _sha256(mcap), "scenario": trace.meta.get("scenario"),
                  "samples": int(trace["t"].size), "specs": [str(f) for f in files], "reader_notes": notes,
                  "stl_evaluation_s": eval_s}
    doc = verdicts_document(verdicts, provenance, suite_version(), registered=False)
    write_json(out / "requirement_details.json", {"requirements": [v.details_dict() for v in verdicts],
                                                  "reader_notes": notes})
    write_json(out / "verdicts.json", doc)
    _report(doc, trace, run, out, mcap)
    return doc


def _report(doc: dict, trace, run: str, out: Path, mcap: Path) -> None:
    """report.html: the verdicts with the run's figures; without them if the recording lacks
    what the figures need."""
    from reports.bundle import SCHEMA_ID
    from reports.html import render_report

    bundle = {"schema": SCHEMA_ID, "verdicts": doc, "traces": {run: trace},
              "mcap": {run: os.path.relpath(mcap.resolve(), out.resolve())}}
    try:
        render_report(bundle, out)
    except Exception:  # noqa: BLE001 - a foreign recording without what the figures plot: the verdicts alone
        render_report({"schema": SCHEMA_ID, "verdicts": doc}, out)


def print_monitor(doc: dict, out: Path) -> None:
    s = doc["summary"]
    verdict = {0: "PASSED", 1: "FAILED", 3: "ERROR"}[doc["exit_code"]]
    p = doc["provenance"]
    print(f"jetcub monitor {Path(p['mcap']).name} ({p['samples']} samples, scenario {p['scenario']}): {verdict} — "
          f"{s['pass']} pass, {s['fail']} fail, {s['error']} error, {s['info']} info "
          f"(STL evaluation {p['stl_evaluation_s']:.2f} s)")
    for r in doc["requirements"]:
        rob = r.get("robustness") or {}
        rho = ""
        if rob:
            at = f" at t = {rob['t']:.2f} s" if rob.get("t") is not None else ""
            rho = f"  ρ = {rob['text']}{at} ({rob['spec']})"
        print(f"  {r['status'].upper():<5} {r['id']:<24}{rho}"
              + (f"  [{r['reason'][:120]}]" if r.get("reason") else ""))
    print(f"wrote {out / 'verdicts.json'}, {out / 'report.html'}")
