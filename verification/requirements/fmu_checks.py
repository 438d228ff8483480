"""Two independent FMU validators, as lists of problems (empty = valid).

- fmpy's ``validate_fmu`` (FMPy: XML schema, variable names, causality/variability/initial
  combinations, start values, units, ModelStructure), and
- ``fmutool -check`` (PyPI package fmu-manipulation-toolbox: the FMI 2.0 XSD and the semantic
  rules of FMI 2.0 §2.2.7/§2.2.8), run in a subprocess: every ERROR/FATAL line it logs is a
  problem, and so is a non-zero exit without one.

``check_all(paths) -> {file name: [problem, ...]}``; ``build(out_dir)`` and ``check(out_dir)`` are
``jetcub fmu build`` and ``jetcub fmu check``.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

_FMUTOOL = ("import sys; from fmu_manipulation_toolbox.cli.fmutool import fmutool; "
            "sys.argv[0] = 'fmutool'; fmutool()")


def fmpy_problems(path) -> list[str]:
    from fmpy.validation import validate_fmu

    return [f"fmpy: {p}" for p in validate_fmu(str(path))]


def fmutool_problems(path) -> list[str]:
    res = subprocess.run([sys.executable, "-c", _FMUTOOL, "-input", str(path), "-check"], capture_output=True,
                         text=True, timeout=300)
    problems = []
    for line in (res.stdout + res.stderr).splitlines():
        level, _, message = line.partition("|")
        if level.strip() in ("ERROR", "CRITICAL", "FATAL"):
            problems.append(f"fmutool: {message.strip()}")
    if res.returncode != 0 and not problems:
        problems.append(f"fmutool: -check exited with status {res.returncode}: {(res.stdout + res.stderr)[-500:]}")
    return problems


def check_fmu(path) -> list[str]:
    """Problems of one FMU found by both validators (a missing file is a problem too)."""
    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such file; build it with fmus.build.build_all"]
    return fmpy_problems(path) + fmutool_problems(path)


def check_all(paths) -> dict[str, list[str]]:
    """{FMU file name: problems} for every path."""
    return {Path(p).name: check_fmu(p) for p in paths}


def build(out_dir=None) -> list[Path]:
    """``jetcub fmu build``: JetcubController.fmu, JetcubPlant.fmu and JetcubLoop.ssp in
    ``out_dir`` (default fmus/build), built from the working tree."""
    from verification.loops.ssp import build_loop

    return build_loop(out_dir=out_dir)


def check(out_dir=None) -> dict[str, list[str]]:
    """``jetcub fmu check``: both validators on the two FMUs in ``out_dir`` (default fmus/build)."""
    from fmus.build import DEFAULT_OUT

    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT
    return check_all([out / "JetcubController.fmu", out / "JetcubPlant.fmu"])


#: wall time of the OSQP call: measured, not computed (excluded from the equivalence)
NOT_DETERMINISTIC = {"qp_solve_time_s"}


def max_row_difference(a, b) -> tuple[float, str]:
    """Largest |a − b| over every Trace row both share (NaN equal to NaN), and the row's name."""
    import numpy as np

    worst, where = 0.0, ""
    for key in sorted((set(a.rows) & set(b.rows)) - NOT_DETERMINISTIC):
        x, y = np.asarray(a[key], dtype=float), np.asarray(b[key], dtype=float)
        if x.shape != y.shape:
            return float("inf"), f"{key}: shapes {x.shape} vs {y.shape}"
        if not np.array_equal(np.isnan(x), np.isnan(y)):
            return float("inf"), f"{key}: NaN pattern differs"
        d = float(np.nanmax(np.abs(x - y), initial=0.0))
        if d > worst:
            worst, where = d, key
    return worst, where


def valid_verdict(fmus: list[Path], problems: dict, info: dict):
    """FMU-VALID from the validators' problem lists ({fmu name: [problem, ...]})."""
    from verification.requirements.registry import Verdict

    n_prob = sum(len(v) for v in problems.values())
    names = ", ".join(p.name for p in fmus)
    ok = n_prob == 0 and len(fmus) == 2
    return Verdict("FMU-VALID", "pass" if ok else "fail",
                   f"{n_prob} problem(s) in {len(fmus)} FMU(s) ({names}) by fmpy validate_fmu and fmutool -check",
                   float(n_prob), [(name, pr, "no problem") for name, prs in problems.items() for pr in prs], n_prob,
                   [info[p.name]["path"] for p in fmus if p.name in info], {"problems": problems})


def equivalence_verdict(direct, fmu, duration: float, evidence: list[str]):
    """FMU-EQUIVALENT from two Traces of the same run (direct call, controller FMU in the loop)."""
    from verification.requirements.registry import EQUIVALENCE_TOL, Verdict, error

    if len(direct["t"]) == 0 or len(fmu["t"]) == 0:
        return error("FMU-EQUIVALENT", "a run has no step")
    if len(direct["t"]) != len(fmu["t"]):
        return Verdict("FMU-EQUIVALENT", "fail", f"the runs differ in length: {len(direct['t'])} vs {len(fmu['t'])} "
                       "control steps", math.inf, [("t", len(fmu["t"]), len(direct["t"]))], 1, evidence)
    worst, where = max_row_difference(direct, fmu)
    ok = worst <= EQUIVALENCE_TOL
    n_rows = len(set(direct.rows) & set(fmu.rows))
    measured = (f"largest difference {worst:.3g} over {n_rows} Trace rows and {len(direct['t'])} steps of Task 1 "
                f"({duration:g} s)" + (f", in row {where}" if where else " (bit-identical)"))
    return Verdict("FMU-EQUIVALENT", "pass" if ok else "fail", measured, worst,
                   [] if ok else [(where, worst, EQUIVALENCE_TOL)], 0 if ok else 1, evidence,
                   {"duration_s": duration, "worst_row": where, "rows_compared": n_rows,
                    "excluded": sorted(NOT_DETERMINISTIC), "coupling": "gauss-seidel"})


def verdicts(out: Path, quick: bool, info: dict) -> list:
    """FMU-VALID and FMU-EQUIVALENT for ``jetcub verify``: build both FMUs into ``out/fmus``, run
    both validators, and fly Task 1 (5 s; quick 1 s) with the controller FMU in the loop and with
    the direct call. ``info`` receives {fmu name: {path, sha256, problems}}. A validator or run
    that raises makes its verdict an error (with the exception)."""
    import hashlib

    import numpy as np

    from controller.params import ControllerParams
    from controller.references import make_reference

    from verification.loops.closed_loop import run_closed_loop
    from verification.loops.cosim import run_cosim
    from verification.requirements.registry import error
    from verification.robot.description import urdf_path

    out = Path(out)
    try:
        paths = build(out / "fmus")
    except Exception as exc:  # noqa: BLE001 - the verdict carries the error
        why = f"the FMU build raised {type(exc).__name__}: {exc}"
        return [error("FMU-VALID", why), error("FMU-EQUIVALENT", why)]
    fmus = [p for p in paths if str(p).endswith(".fmu")]
    for p in fmus:
        info[p.name] = {"path": str(Path(p).relative_to(out)), "sha256": hashlib.sha256(Path(p).read_bytes()).hexdigest(),
                        "problems": []}
    try:
        problems = check_all(fmus)
    except Exception as exc:  # noqa: BLE001
        valid = error("FMU-VALID", f"a validator raised {type(exc).__name__}: {exc}")
    else:
        for p in fmus:
            info[p.name]["problems"] = problems[p.name]
        valid = valid_verdict(fmus, problems, info)
    duration = 1.0 if quick else 5.0
    controller_fmu = next((p for p in fmus if "Controller" in p.name), None)
    if controller_fmu is None:
        return [valid, error("FMU-EQUIVALENT", "no controller FMU was built")]
    try:
        ref = make_reference("task1")
        params = ControllerParams()
        direct = run_closed_loop(urdf_path(), ref, params, duration, record_links=False)
        fmu = run_cosim(urdf_path(), ref, params, duration, record_links=False, controller_fmu=controller_fmu)
    except Exception as exc:  # noqa: BLE001
        return [valid, error("FMU-EQUIVALENT", f"the run raised {type(exc).__name__}: {exc}")]
    return [valid, equivalence_verdict(direct, fmu, duration, [info[controller_fmu.name]["path"]])]


def controller_fmu_path(out: Path) -> Path:
    return Path(out) / "fmus" / "JetcubController.fmu"
