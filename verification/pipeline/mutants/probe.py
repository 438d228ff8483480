"""Probes: the short runs or calls that show a mutant changes behaviour (no equivalent mutants).

    python -m verification.pipeline.mutants.probe --out FILE.npz PROBE [PROBE ...]

runs each probe in this interpreter (so, run in a mutated copy of the packages, it runs the
mutated code) and saves every output array as ``PROBE/NAME`` in FILE.npz (a probe that raised
saves ``PROBE/error``: its exception text — a changed behaviour too). :func:`differences` compares
two such files exactly (NaN equal to NaN). Probes (the catalog's ``probe`` field):

- ``loop:SCENARIO:SECONDS``: the closed loop in one process (task-based, direct call), every
  numeric Trace row but the OSQP wall time;
- ``cosim:SCENARIO:SECONDS``: the same with the controller FMU built from these sources in the
  loop (fmpy master);
- ``reference:SCENARIO``: the reference sampled every 10 ms over its duration;
- ``fmu-state``: the controller FMU flown, saved, stepped, restored and stepped again
  (verification.requirements.fmu_checks.state_rollback), quick lengths;
- ``fmu-xml``: the controller FMU's variables (name, type, causality, variability, initial) and
  fmpy's validation problems;
- ``reduced``: two reduced-loop (17)+(18) runs of 1 s (a constant R_d and Task 1's R_d(t)).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

#: Trace rows that are measured, not computed (excluded from the comparison)
NOT_DETERMINISTIC = ("qp_solve_time_s",)


def _numeric(rows: dict) -> dict[str, np.ndarray]:
    out = {}
    for k, v in rows.items():
        if k in NOT_DETERMINISTIC:
            continue
        a = np.asarray(v)
        if a.dtype.kind in "biuf":
            out[k] = a.astype(float)
    return out


def _controller_fmu(tmp: Path) -> Path:
    from fmus.build import build_fmu
    from verification.robot.urdf import urdf_path

    return Path(build_fmu("controller", urdf_path(), tmp))


def _loop(scenario: str, seconds: float, fmu: bool) -> dict[str, np.ndarray]:
    from controller.params import ControllerParams
    from controller.references import make_reference
    from verification.loops.closed_loop import run_closed_loop
    from verification.robot.urdf import urdf_path

    ref = make_reference(scenario)
    if not fmu:
        tr = run_closed_loop(urdf_path(), ref, ControllerParams(), seconds, record_links=False)
    else:
        from verification.loops.cosim import run_cosim

        with tempfile.TemporaryDirectory(prefix="jetcub-probe-") as tmp:
            tr = run_cosim(urdf_path(), ref, ControllerParams(), seconds, record_links=False,
                           controller_fmu=_controller_fmu(Path(tmp)))
    return _numeric(tr.rows)


def _reference(scenario: str) -> dict[str, np.ndarray]:
    from controller.references import make_reference

    ref = make_reference(scenario)
    ts = np.arange(0.0, ref.duration + 1e-9, 0.01)
    samples = [ref.sample(t) for t in ts]
    keys = ("I_p_G", "I_v_G", "I_a_G", "I_j_G", "rpy", "I_R_d", "d_omega_d", "d_omega_d_dot", "d_omega_d_ddot")
    return {k: np.array([getattr(s, k) for s in samples], dtype=float) for k in keys}


def _fmu_state() -> dict[str, np.ndarray]:
    from verification.requirements.fmu_checks import state_rollback
    from verification.robot.urdf import urdf_path

    with tempfile.TemporaryDirectory(prefix="jetcub-probe-") as tmp:
        r = state_rollback(_controller_fmu(Path(tmp)), urdf_path(), quick=True)
    return {"first": r["first"], "again": r["again"], "fresh": r["fresh"]}


def _fmu_xml() -> dict[str, np.ndarray]:
    import xml.etree.ElementTree as ET
    import zipfile

    from fmpy.validation import validate_fmu

    with tempfile.TemporaryDirectory(prefix="jetcub-probe-") as tmp:
        path = _controller_fmu(Path(tmp))
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
        problems = validate_fmu(str(path))
    rows = []
    for v in root.iter("ScalarVariable"):
        kind = next((c.tag for c in v if c.tag in ("Real", "Integer", "Boolean", "String", "Enumeration")), "?")
        rows.append("|".join([v.get("name", ""), kind, v.get("causality", ""), v.get("variability", ""),
                              v.get("initial", "")]))
    return {"variables": np.array(rows), "problems": np.array([str(p) for p in problems] or [""])}


def _reduced() -> dict[str, np.ndarray]:
    from controller.frames import axis_angle_to_R
    from verification.lemma1.model import ReducedCase, simulate

    out = {}
    I0 = np.diag([1.2, 2.5, 3.1])
    for ref in ("constant", "task1"):
        case = ReducedCase(G_B_I0=I0, c0=40.0, c1=55.0, E0=axis_angle_to_R(np.array([0.6, 0.0, 0.8]), 0.5),
                           omega_tilde0=np.array([0.1, -0.2, 0.05]), reference=ref)
        run = simulate(case, 1.0, 0.05)
        for k in ("rot_error", "V", "Vdot", "Vdot_closed"):
            out[f"{ref}.{k}"] = np.asarray(getattr(run, k), dtype=float)
    return out


def probe(name: str) -> dict[str, np.ndarray]:
    """The outputs of one probe (module docstring)."""
    kind, _, rest = name.partition(":")
    if kind in ("loop", "cosim"):
        scenario, _, secs = rest.partition(":")
        return _loop(scenario, float(secs), kind == "cosim")
    if kind == "reference":
        return _reference(rest)
    if kind == "fmu-state":
        return _fmu_state()
    if kind == "fmu-xml":
        return _fmu_xml()
    if kind == "reduced":
        return _reduced()
    raise ValueError(f"unknown probe {name!r}")


def run_probes(names: list[str], out: str | Path) -> Path:
    arrays: dict[str, Any] = {}  # np.savez's **kwds (Any: its stub would match them against allow_pickle)
    for name in names:
        try:
            res = probe(name)
        except Exception as exc:  # noqa: BLE001 - a probe that raises is a behaviour too
            res = {"error": np.array(f"{type(exc).__name__}: {exc}")}
        arrays.update({f"{name}/{k}": v for k, v in res.items()})
    out = Path(out)
    np.savez(out, **arrays)
    return out


def load(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def differences(a: dict[str, np.ndarray], b: dict[str, np.ndarray], prefix: str = "") -> list[str]:
    """What differs between two probe outputs restricted to keys starting with ``prefix``: keys
    present in one only, shapes, values (NaN equal to NaN). Empty: identical."""
    ka = {k for k in a if k.startswith(prefix)}
    kb = {k for k in b if k.startswith(prefix)}
    out = [f"{k}: only in the first" for k in sorted(ka - kb)] + [f"{k}: only in the second" for k in sorted(kb - ka)]
    for k in sorted(ka & kb):
        x, y = a[k], b[k]
        if x.shape != y.shape:
            out.append(f"{k}: shapes {x.shape} vs {y.shape}")
        elif x.dtype.kind in "fc":
            if not np.array_equal(x, y, equal_nan=True):
                out.append(f"{k}: values differ (max {float(np.nanmax(np.abs(x - y), initial=0.0)):.3g})")
        elif not np.array_equal(x, y):
            out.append(f"{k}: values differ")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m verification.pipeline.mutants.probe")
    p.add_argument("--out", required=True)
    p.add_argument("probes", nargs="+")
    args = p.parse_args(argv)
    run_probes(args.probes, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
