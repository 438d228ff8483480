"""The paper's scenarios and the figures each must reach (Controllers issue §8, paper Sec. IV).

Every check returns a :class:`Figure`: the measured value, the bound, and the violations (time,
value, bound) — so a failure already says where and by how much. Figures are computed from the
Trace only (the run they report).

- Task 1 (Sec. IV C): CoM error norm < 0.06 m throughout; rotation-error RMS <= 5° after 2 s.
- Task 2 (Sec. IV D): CoM error peak <= 0.3 m; back under 0.06 m within 5 s after the stop ends
  (stop from t = 2 s to 7 s, so from t = 12 s on); pitch and yaw error RMS <= 5°.
- Task 3 (Sec. IV D): CoM error < 0.06 m throughout; pitch and yaw error RMS <= 5°.
- Always: |u1| <= 100 N/s, |u2| <= 45°/s, 0 <= T <= T_max, no NaN, no QP failure, no divergence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controller.references import MANOEUVRE_START

#: full-length durations [s] (Controllers issue §6)
DURATIONS = {"hover": 3.0, "task1": 20.0, "task2": 18.0, "task3": 12.0, "chirp": 40.0}
SCENARIOS = tuple(DURATIONS)
COM_BOUND = 0.06  # [m]
TASK2_PEAK = 0.3  # [m]
TASK2_RECOVERY = 5.0  # [s] after the stop ends
STOP_DURATION = 5.0  # [s] (task2's stop, task3's turn)
ATTITUDE_RMS = math.radians(5.0)  # [rad]
ATTITUDE_SETTLE = 2.0  # [s] task1's rotation RMS is taken after this
MAX_VIOLATIONS = 20  # violations listed per figure (the count is always complete)


@dataclass
class Figure:
    """One figure of a run: id, statement, measured value, bound, unit, violations (t, value, bound)."""

    id: str
    statement: str
    measured: float
    bound: float
    unit: str
    violations: list = field(default_factory=list)
    n_violations: int = 0

    @property
    def passed(self) -> bool:
        return self.n_violations == 0 and math.isfinite(self.measured)

    def as_dict(self) -> dict:
        return {"id": self.id, "statement": self.statement, "measured": self.measured, "bound": self.bound,
                "unit": self.unit, "passed": self.passed, "n_violations": self.n_violations,
                "violations": self.violations}


def _violations(t: np.ndarray, value: np.ndarray, bad: np.ndarray, bound: float) -> tuple[list, int]:
    idx = np.flatnonzero(bad)
    return [(float(t[i]), float(value[i]), bound) for i in idx[:MAX_VIOLATIONS]], int(idx.size)


def _max_figure(fid, statement, t, value, bound, unit, strict=True) -> Figure:
    value = np.asarray(value, dtype=float)
    if value.size == 0:  # a short run that ends before the window starts
        return Figure(fid, statement + " (window empty: run too short)", 0.0, bound, unit, [], 0)
    bad = ~np.isfinite(value) | ((value >= bound) if strict else (value > bound))
    v, n = _violations(t, value, bad, bound)
    measured = float(np.max(value)) if value.size and np.all(np.isfinite(value)) else math.nan
    return Figure(fid, statement, measured, bound, unit, v, n)


def _rms_figure(fid, statement, t, err, bound, unit) -> Figure:
    err = np.asarray(err, dtype=float)
    if err.size == 0:  # a short run that ends before the window starts
        return Figure(fid, statement + " (window empty: run too short)", 0.0, bound, unit, [], 0)
    rms = float(np.sqrt(np.mean(err**2)))
    n = 0 if math.isfinite(rms) and rms <= bound else 1
    v = [] if n == 0 else [(float(t[-1]) if len(t) else math.nan, rms, bound)]
    return Figure(fid, statement, rms, bound, unit, v, n)


def wrapped(a: np.ndarray) -> np.ndarray:
    """Angle differences wrapped to (−π, π]."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def run_health(trace) -> list[Figure]:
    """Figures every run must meet: bounds, thrust limits, finiteness, QP, divergence, full length."""
    t = trace["t"]
    meta = trace.meta
    u1_max, u2_max = meta["u1_max"], meta["u2_max"]
    T_max, T_min = np.array(meta["T_max"]), np.array(meta["T_min"])
    out = [
        _max_figure("INPUT-U1", "|u1| <= u1_max (7b)", t, np.abs(trace["u1"]).max(axis=1), u1_max * (1 + 1e-9), "N/s", False),
        _max_figure("INPUT-U2", "|u2| <= u2_max (7b)", t, np.abs(trace["u2"]).max(axis=1), u2_max * (1 + 1e-9), "rad/s", False),
        _max_figure("THRUST-MAX", "T <= T_max per jet", t, (trace["T"] - T_max).max(axis=1), 1e-9, "N", False),
        _max_figure("THRUST-MIN", "T >= T_min per jet", t, (T_min - trace["T"]).max(axis=1), 1e-9, "N", False),
    ]
    finite = np.array([all(np.all(np.isfinite(np.asarray(trace[k][i], dtype=float)))
                           for k in ("I_p_B", "I_R_B", "T", "u1", "u2", "s")) for i in range(len(t))])
    v, n = _violations(t, (~finite).astype(float), ~finite, 0.0)
    out.append(Figure("NO-NAN", "state and inputs finite at every control step", float(n), 0.0, "steps", v, n))
    qp = np.asarray(trace["qp_status"])
    v, n = _violations(t, qp.astype(float), qp != 0, 0.0)
    out.append(Figure("QP-OK", "the QP solved at every control step", float(n), 0.0, "steps", v, n))
    div = meta.get("diverged")
    planned = meta.get("duration_s", float(t[-1]))
    reached = float(t[-1]) if len(t) else 0.0
    n = 0 if div is None and reached >= planned - 1e-9 else 1
    v = [] if n == 0 else [(reached, reached, planned)]
    out.append(Figure("NO-DIVERGENCE", "the run reaches its full length without the plant diverging",
                      reached, planned, "s", v, n))
    return out


def scenario_figures(trace) -> list[Figure]:
    """The paper's figures for the trace's scenario (meta['scenario']), plus :func:`run_health`."""
    name = trace.meta.get("scenario")
    t = trace["t"]
    com = np.linalg.norm(trace["com_error"], axis=1)
    att = wrapped(trace["rpy"] - trace["rpy_ref"])
    figs: list[Figure] = []
    if name in ("task1", "hover", "chirp"):
        figs.append(_max_figure(f"{name.upper()}-COM", "CoM error norm < 0.06 m throughout", t, com, COM_BOUND, "m"))
        settle = 0.0 if name == "hover" else ATTITUDE_SETTLE
        m = t >= settle
        figs.append(_rms_figure(f"{name.upper()}-ROT-RMS", f"rotation-error norm RMS <= 5 deg after t = {settle:g} s",
                                t[m], trace["rot_error"][m], ATTITUDE_RMS, "rad"))
    elif name == "task2":
        figs.append(_max_figure("TASK2-COM-PEAK", "CoM error peak <= 0.3 m", t, com, TASK2_PEAK, "m", False))
        t_back = MANOEUVRE_START + STOP_DURATION + TASK2_RECOVERY
        m = t >= t_back
        figs.append(_max_figure("TASK2-COM-RECOVERY", f"CoM error < 0.06 m from t = {t_back:g} s (5 s after the stop)",
                                t[m], com[m], COM_BOUND, "m"))
        figs.append(_rms_figure("TASK2-PITCH-RMS", "pitch error RMS <= 5 deg", t, att[:, 1], ATTITUDE_RMS, "rad"))
        figs.append(_rms_figure("TASK2-YAW-RMS", "yaw error RMS <= 5 deg", t, att[:, 2], ATTITUDE_RMS, "rad"))
    elif name == "task3":
        figs.append(_max_figure("TASK3-COM", "CoM error norm < 0.06 m throughout", t, com, COM_BOUND, "m"))
        figs.append(_rms_figure("TASK3-PITCH-RMS", "pitch error RMS <= 5 deg", t, att[:, 1], ATTITUDE_RMS, "rad"))
        figs.append(_rms_figure("TASK3-YAW-RMS", "yaw error RMS <= 5 deg", t, att[:, 2], ATTITUDE_RMS, "rad"))
    return figs + run_health(trace)


#: stated tolerances for Lemma 1's premises in the closed loop: |(20) residual| [N, N m/s]
#: (the QP trades the task against its regularisation, so it is never exactly 0) and |(15)
#: residual| |^{G[B]}h_ω − I_0 ^Bω_B| [kg m²/s]
EQ20_TOL = 0.05
EQ15_TOL = 0.01


def lemma1_assumptions(trace, eq20_tol: float = EQ20_TOL, eq15_tol: float = EQ15_TOL) -> np.ndarray:
    """Per control step: do Lemma 1's premises hold? QP solved, no QP bound active (nonzero
    dual), (20) residual <= eq20_tol and (15) residual <= eq15_tol."""
    ok = np.asarray(trace["qp_status"]) == 0
    ok &= ~np.asarray(trace["bounds_active"], dtype=bool)
    ok &= np.asarray(trace["residual"]) <= eq20_tol
    ok &= np.asarray(trace["eq15_residual"]) <= eq15_tol
    return ok
