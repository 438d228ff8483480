"""Inputs for the report tests, made by the real closed loop (DART plant, pinocchio model, OSQP);
the fixtures that use them are in conftest.py.

Short horizons keep the whole reports suite well under 90 s: Task 1 (task-based) and hover
(momentum-based) for 1 s each, four 1 s chirp runs for Fig. 2. Where the Trace does not (yet)
record what the MCAP evidence needs (^{G[B]}h_ω and its rate, ω̇_d, ^{G[B]}I_0, the per-step
"assumptions hold" flag), :func:`with_lemma1_inputs` adds them — computed here from the
Trace's own state with pinocchio (controller.model) and from the reference, exactly as the
controller does, and cross-checked against the controller's own h̃ rows.
"""

from __future__ import annotations

import copy

import numpy as np

from reports.trace import Trace

I_P_G0 = np.array([0.0, 0.0, 5.0])


def fly(scenario: str, duration: float, kind: str = "task-based", **gains) -> tuple[Trace, object]:
    from controller.params import ControllerParams
    from controller.references import make_reference
    from verification.loops.closed_loop import run_closed_loop
    from verification.robot.urdf import urdf_path

    ref = make_reference(scenario, I_P_G0)
    return run_closed_loop(urdf_path(), ref, ControllerParams(kind=kind, **gains), duration), ref


def with_lemma1_inputs(trace: Trace, reference) -> Trace:
    """A copy of ``trace`` with rows G_B_h_w, G_B_h_w_dot, omega_d_dot, assumptions_hold and meta
    G_B_I0, each added only if missing (closed_loop records some of them in later versions)."""
    from controller.model import RobotModel
    from verification.robot.urdf import urdf_path

    tr = Trace(meta=copy.deepcopy(trace.meta), rows=dict(trace.rows))
    rows = tr.rows
    model = None
    if not all(k in rows for k in ("G_B_h_w", "G_B_h_w_dot")) or "G_B_I0" not in tr.meta:
        model = RobotModel(urdf_path())
        h_B, hdot_B, I0 = [], [], None
        for k in range(rows["t"].size):
            R = rows["I_R_B"][k]
            nu = np.concatenate([rows["I_v_B"][k], rows["I_omega_B"][k], rows["ds"][k]])
            kin = model.evaluate(rows["I_p_B"][k], R, rows["s"][k], nu, rows["T"][k])
            if I0 is None:
                I0 = kin.G_B_Ilock  # (15): ^{G[B]}I_0 = ^{G[B]}I(t = 0)
            omega = R.T @ rows["I_omega_B"][k]
            hb = R.T @ kin.G_I_h[3:]
            h_B.append(hb)
            hdot_B.append(R.T @ (kin.A[3:] @ rows["T"][k]) - np.cross(omega, hb))
        rows.setdefault("G_B_h_w", np.array(h_B))
        rows.setdefault("G_B_h_w_dot", np.array(hdot_B))
        tr.meta.setdefault("G_B_I0", np.asarray(I0).tolist())
    if "omega_d_dot" not in rows:
        rows["omega_d_dot"] = np.array([reference.sample(float(t)).d_omega_d_dot for t in rows["t"]])
    if "assumptions_hold" not in rows:
        # stand-in for the verification layer's flag: QP bounds inactive and the (20) residual small
        rows["assumptions_hold"] = ~rows["bounds_active"] & (rows["residual"] < 1e-2)
    # the filled-in momentum must reproduce the controller's own h̃ (17a) where it has one
    I0 = np.asarray(tr.meta["G_B_I0"])
    ht = rows["G_B_h_w"] - rows["omega_d"] @ I0.T
    ok = np.isfinite(rows["h_tilde_w"]).all(axis=1)
    np.testing.assert_allclose(ht[ok], rows["h_tilde_w"][ok], rtol=1e-9, atol=1e-9)
    return tr


def make_verdicts(task1: Trace, hover: Trace) -> dict:
    com_peak = float(np.abs(task1["com_error"]).max())
    sv3 = float(task1["sv_Jw"][:, 2].min())
    doc = {
        "suite_version": "0.1.0-test",
        "passed": False, "exit_code": 1, "outputs_failed": [],
        "requirements": [
            {"id": "TASK1-COM", "title": "Task 1 CoM error stays below 0.06 m", "source": "Sec. IV C, Fig. 7",
             "threshold": 0.06, "measured": com_peak, "status": "pass" if com_peak < 0.06 else "fail",
             "evidence": ["task1.npz", "task1.mcap"]},
            {"id": "SV-JW", "title": "J̄ω^s full rank (σ3 ≥ 0.1)", "source": "Sec. IV E",
             "threshold": 0.1, "measured": {"sigma3_min": sv3, "paper_mean": [1.2, 1.15, 0.45]},
             "status": "pass" if sv3 >= 0.1 else "fail", "evidence": ["task1.npz"]},
            {"id": "HOVER-DRIFT", "title": "Hover holds the CoM (momentum-based)", "source": "Sec. II",
             "threshold": "< 1 mm", "measured": float(np.abs(hover["com_error"]).max()), "status": "info",
             "evidence": ["hover-momentum.npz"]},
            {"id": "STABLE-RANGE", "title": "The paper's gain ranges are stable", "source": "Sec. IV B",
             "threshold": "all stable", "measured": "1 unstable grid point in range", "status": "fail",
             "evidence": ["results.json"]},
        ],
        "provenance": {"git_commit": "0123456789abcdef0123456789abcdef01234567",
                       "packages": {"numpy": np.__version__, "jetcub": "0.1.0"},
                       "fmu_sha256": {"controller.fmu": "ab" * 32}, "seed": 1234,
                       "started": "2026-01-01T00:00:00Z", "duration_s": 12.5},
    }
    for r in doc["requirements"]:
        r["value"] = r["measured"] if isinstance(r["measured"], float) else None
    doc["summary"] = {s: sum(r["status"] == s for r in doc["requirements"]) for s in ("pass", "fail", "info", "error",
                                                                                      "n/a")}
    return doc


STABLE_RANGE = {
    "task_based": {"c0": [20, 30, 40, 50, 60, 75, 90], "c1": [20, 30, 45, 60, 75, 90],
                   "stable": [[j > 0 for j in range(6)] for _ in range(7)],
                   "margin": [[None if j == 0 else 10.0 * i + j for j in range(6)] for i in range(7)],
                   "margin_label": "max rotation error [deg]"},
    "momentum_based": {"c2": [10, 20, 30, 40, 50, 60, 70], "stable": [False, True, True, True, True, True, False]},
}
STABLE_RANGE["task_based"]["stable"][3][3] = False  # one unstable cell inside the paper's range (c0=50, c1=60)

EXPLORATION = {
    "examples_run": 1200, "profile": "explore", "seed": 7, "command": "jetcub explore --examples 1200",
    "worst_cases": [{"property": "L1-REDUCED", "target": "min Lemma 1 margin", "value": -3.5e-10,
                     "inputs": {"angle_deg": 118.2, "c0": 31.0, "c1": 74.0},
                     "reproduce": "HYPOTHESIS_PROFILE=explore pytest tests/verification -k l1_reduced "
                                  "--hypothesis-seed=7", "trace": "task1"}],
}
FMU_VALIDATION = {"controller": {"path": "fmus/build/controller.fmu", "sha256": "ab" * 32, "problems": []},
                  "plant": {"path": "fmus/build/plant.fmu", "sha256": None,
                            "problems": ["modelDescription.xml: variable 'T' has no unit"]}}


def tiled(trace: Trace, copies: int) -> Trace:
    """``trace`` repeated ``copies`` times end to end (time shifted to stay increasing): real samples in
    the volume of a long run, for the size, thinning and interrupted-write tests."""
    t = trace["t"]
    period = float(t[1] - t[0])
    rows = {k: np.concatenate([v] * copies) for k, v in trace.rows.items()}
    rows["t"] = np.concatenate([t + i * (t[-1] - t[0] + period) for i in range(copies)])
    return Trace(meta=copy.deepcopy(trace.meta), rows=rows)
