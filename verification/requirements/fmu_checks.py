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
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from reports.trace import Trace
    from verification.requirements.registry import Verdict

_FMUTOOL = ("import sys; from fmu_manipulation_toolbox.cli.fmutool import fmutool; "
            "sys.argv[0] = 'fmutool'; fmutool()")


def fmpy_problems(path: str | Path) -> list[str]:
    from fmpy.validation import validate_fmu

    return [f"fmpy: {p}" for p in validate_fmu(str(path))]


def fmutool_problems(path: str | Path) -> list[str]:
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


def check_fmu(path: str | Path) -> list[str]:
    """Problems of one FMU found by both validators (a missing file is a problem too)."""
    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such file; build it with fmus.build.build_all"]
    return fmpy_problems(path) + fmutool_problems(path)


def check_all(paths: Iterable[str | Path]) -> dict[str, list[str]]:
    """{FMU file name: problems} for every path."""
    return {Path(p).name: check_fmu(p) for p in paths}


def build(out_dir: str | Path | None = None) -> list[Path]:
    """``jetcub fmu build``: JetcubController.fmu, JetcubPlant.fmu and JetcubLoop.ssp in
    ``out_dir`` (default fmus/build), built from the working tree."""
    from verification.loops.ssp import build_loop

    return build_loop(out_dir=out_dir)


def check(out_dir: str | Path | None = None) -> dict[str, list[str]]:
    """``jetcub fmu check``: both validators on the two FMUs in ``out_dir`` (default fmus/build)."""
    from fmus.build import DEFAULT_OUT

    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT
    return check_all([out / "JetcubController.fmu", out / "JetcubPlant.fmu"])


#: wall time of the OSQP call: measured, not computed (excluded from the equivalence)
NOT_DETERMINISTIC = {"qp_solve_time_s"}


def max_row_difference(a: Trace, b: Trace) -> tuple[float, str]:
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


def valid_verdict(fmus: list[Path], problems: dict, info: dict) -> Verdict:
    """FMU-VALID from the validators' problem lists ({fmu name: [problem, ...]})."""
    from verification.requirements.registry import Verdict

    n_prob = sum(len(v) for v in problems.values())
    names = ", ".join(p.name for p in fmus)
    ok = n_prob == 0 and len(fmus) == 2
    return Verdict("FMU-VALID", "pass" if ok else "fail",
                   f"{n_prob} problem(s) in {len(fmus)} FMU(s) ({names}) by fmpy validate_fmu and fmutool -check",
                   float(n_prob), [(name, pr, "no problem") for name, prs in problems.items() for pr in prs], n_prob,
                   [info[p.name]["path"] for p in fmus if p.name in info], {"problems": problems})


def equivalence_verdict(direct: Trace, fmu: Trace, duration: float, evidence: list[str]) -> Verdict:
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


def verdicts(out: Path, quick: bool, info: dict) -> list[Verdict]:
    """FMU-VALID and FMU-EQUIVALENT for ``jetcub verify``: build both FMUs into ``out/fmus``, run
    both validators, and fly Task 1 (5 s; quick 1 s) with the controller FMU in the loop and with
    the direct call. ``info`` receives {fmu name: {path, sha256, problems}}. A validator or run
    that raises makes its verdict an error (with the exception)."""
    import hashlib

    from controller.params import ControllerParams
    from controller.references import make_reference
    from verification.loops.closed_loop import run_closed_loop
    from verification.loops.cosim import run_cosim
    from verification.requirements.registry import error
    from verification.robot.urdf import urdf_path

    out = Path(out)
    try:
        paths = build(out / "fmus")
    except Exception as exc:  # noqa: BLE001 - the verdict carries the error
        why = f"the FMU build raised {type(exc).__name__}: {exc}"
        return [error("FMU-VALID", why), error("FMU-EQUIVALENT", why)]
    fmus = [p for p in paths if str(p).endswith(".fmu")]
    for p in fmus:
        info[p.name] = {"path": str(Path(p).relative_to(out)),
                        "sha256": hashlib.sha256(Path(p).read_bytes()).hexdigest(), "problems": []}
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


# --- FMU-STATE: fmi2GetFMUstate / fmi2SetFMUstate / fmi2(De)SerializeFMUstate -------------------------

#: FMU-STATE: steps flown before the state is saved, and steps compared after it (quick, full)
STATE_STEPS = {True: (50, 50), False: (100, 100)}


def _output_row(u1, u2, d):
    """Every output of one controller FMU step as one vector: u1, u2 and every diagnostic but the
    wall time of the OSQP call (NOT_DETERMINISTIC)."""
    import dataclasses

    import numpy as np

    parts = [np.asarray(u1, dtype=float).ravel(), np.asarray(u2, dtype=float).ravel()]
    for f in dataclasses.fields(d):
        v = getattr(d, f.name)
        if f.name in NOT_DETERMINISTIC or isinstance(v, str):
            continue
        parts.append(np.asarray(v, dtype=float).ravel())
    return np.concatenate(parts)


def _state_content(blob: bytes) -> dict:
    """What our controller FMU's serialized state says it carries (empty for another format)."""
    import json

    try:
        doc = json.loads(blob.decode("utf-8"))
        cs = doc["slave"]["controller_state"]
    except (ValueError, KeyError, TypeError, UnicodeDecodeError):
        return {}

    def arr(v):
        return v.get("array") if isinstance(v, dict) else v

    lin = arr(cs.get("I_lin")) or []
    return {"I_lin_norm": float(sum(x * x for x in lin) ** 0.5), "steps": cs.get("steps"),
            "warm_start_x": len(arr(cs.get("qp_x")) or []), "warm_start_y": len(arr(cs.get("qp_y")) or []),
            "warm_start_rho": cs.get("qp_rho"), "I0_saved": cs.get("G_B_I0") is not None,
            "qp_history": len(doc["slave"].get("qp_history", []))}


def state_rollback(controller_fmu: str | Path, urdf: str | Path, quick: bool = True) -> dict:
    """Task 1 flown with the controller FMU and the in-process plant for k0 + n steps, recording the
    plant state fed to every step; the FMU state saved (and serialized) at step k0. Then: restore
    it in the same instance and step the same n steps again with the same inputs; and deserialize
    it into a fresh instance and do the same. Returns the three output blocks (n rows each: every
    output of the step, ``_output_row``) and the serialized state's content."""
    import numpy as np

    from controller.params import ControllerParams
    from controller.references import make_reference
    from verification.loops.closed_loop import loop_setup
    from verification.loops.cosim import ControllerFmu

    k0, n = STATE_STEPS[bool(quick)]
    ref = make_reference("task1")
    params = ControllerParams()
    setup = loop_setup(urdf, ref, params, (k0 + n) * params.period, record_links=False)
    plant, h = setup.plant, setup.params.period
    states, first = [], []
    with ControllerFmu(controller_fmu, setup.model, setup.params, ref) as ctrl:
        for k in range(k0 + n):
            ps = plant.state()
            states.append(ps)
            if k == k0:
                saved = ctrl.get_state()
                blob = ctrl.serialize(saved)
            u1, u2, d = ctrl.step(k * h, ps)
            if k >= k0:
                first.append(_output_row(u1, u2, d))
            plant.advance(u1, u2, setup.n_sub)
        ctrl.set_state(saved)
        again = [_output_row(*ctrl.step(k * h, states[k])) for k in range(k0, k0 + n)]
        ctrl.free_state(saved)
    with ControllerFmu(controller_fmu, setup.model, setup.params, ref, instance_name="restored") as fresh_ctrl:
        fresh_ctrl.set_state(fresh_ctrl.deserialize(blob))
        fresh = [_output_row(*fresh_ctrl.step(k * h, states[k])) for k in range(k0, k0 + n)]
    return {"k0": k0, "n": n, "first": np.array(first), "again": np.array(again), "fresh": np.array(fresh),
            "content": _state_content(blob), "period_s": h}


def _first_difference(a, b) -> tuple[int, int, float] | None:
    """(step, output index, |difference|) of the first element where ``a`` and ``b`` differ (NaN
    equal to NaN), or None when they are identical bit for bit."""
    import numpy as np

    same = (a == b) | (np.isnan(a) & np.isnan(b))
    if same.all():
        return None
    i, j = (int(x) for x in np.argwhere(~same)[0])
    return i, j, float(abs(a[i, j] - b[i, j]))


def state_verdict(out: Path, quick: bool, urdf: str | Path | None = None) -> Verdict:
    """FMU-STATE: save, step, restore, step reproduces the run bit for bit — in the same instance
    and in a fresh one from the serialized state — and the state carries the integral (4a) and the
    QP warm start. A missing controller FMU is an error."""
    import numpy as np

    from verification.requirements.registry import Verdict, error
    from verification.robot.urdf import urdf_path

    cfmu = controller_fmu_path(out)
    if not cfmu.is_file():
        return error("FMU-STATE", f"no controller FMU at {cfmu}")
    r = state_rollback(cfmu, urdf or urdf_path(), quick)
    k0, n, t = r["k0"], r["n"], r["period_s"]
    viol: list[tuple[str, float, float | str, float | str]] = []  # (what, t, found, expected)
    parts: list[str] = []
    for what, block in (("restored in the same instance", r["again"]), ("deserialized into a fresh instance",
                                                                         r["fresh"])):
        diff = _first_difference(r["first"], block)
        if diff is None:
            parts.append(f"{what}: bit-identical")
        else:
            i, j, d = diff
            n_diff = int(np.sum(np.any(~((r["first"] == block) | (np.isnan(r["first"]) & np.isnan(block))), axis=1)))
            parts.append(f"{what}: differs from step {k0 + i} (t = {(k0 + i) * t:.2f} s, output {j}, by {d:.3g}) on "
                         f"{n_diff} of {n} steps")
            viol.append((what, (k0 + i) * t, d, 0.0))
    c = r["content"]
    carried = []
    if c:
        missing = [name for name, ok in (("the integral I_lin (4a)", c["I_lin_norm"] > 0),
                                         ("the QP warm start", c["warm_start_x"] > 0 and c["warm_start_y"] > 0
                                          and c["warm_start_rho"] is not None),
                                         ("I_0", c["I0_saved"])) if not ok]
        carried = [f"|I_lin| = {c['I_lin_norm']:.3g} kg m",
                   (f"warm start x[{c['warm_start_x']}], y[{c['warm_start_y']}], rho = {c['warm_start_rho']}"),
                   f"{c['qp_history']} QPs of solver history"]
        for m in missing:
            viol.append(("state content", k0 * t, m, "carried"))
        if missing:
            parts.append("the saved state lacks " + ", ".join(missing))
    measured = (f"saved at step {k0} of Task 1 (t = {k0 * t:g} s), {n} steps compared (every output but the "
                f"OSQP wall time): " + "; ".join(parts)
                + (f"; the state carries {', '.join(carried)}" if carried else ""))
    worst = max((v[2] for v in viol if isinstance(v[2], float)), default=0.0)
    return Verdict("FMU-STATE", "pass" if not viol else "fail", measured, worst, viol, len(viol),
                   [str(cfmu.relative_to(out))], {"k0": k0, "steps": n, "content": c})
